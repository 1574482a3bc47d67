name: single
description: >-
  One vertical APAM carrying the paper's 200 g mass on a vertical guide.
gravity: [0.0, -9.81]
# the task's default stiffness goals (N/m): feasible over the target disk for every
# load drawn (python -m apam_gym.reports.bench feasibility)
stiffness_goals: [30.0, 300.0]
apex: mass
nodes:
  - {name: base, position: [0.0, 0.0], fixed: true}
  - {name: mass, position: [0.0, 0.1], mass: 0.2, guide: [0.0, 1.0]}
apams:
  - {nodes: [base, mass]}
