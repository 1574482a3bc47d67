"""Baseline controllers for apam_gym, run from a checkout (``python -m agents.<name>``).

Not part of the installed wheel: other distributions install a top-level module named
``agents``. Dependencies point one way: agents -> apam_gym.
"""
