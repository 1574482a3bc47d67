"""The bench commands (accuracy, convergence, speed, feasibility, ...) and the paper's figures."""
