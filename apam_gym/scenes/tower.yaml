name: tower
description: >-
  A two-bay truss: a lower bay of two vertical APAMs, a diagonal APAM and a rigid top
  chord, and an upper bay of two APAMs meeting at the apex, which carries 200 g.
gravity: [0.0, -9.81]
ground: 0.0
# the task's default stiffness goals (N/m): feasible over the target disk for every
# load drawn (python -m apam_gym.reports.bench feasibility)
stiffness_goals: [8.0, 30.0]
apex: apex
nodes:
  - {name: base_left, position: [-0.05, 0.0], fixed: true}
  - {name: base_right, position: [0.05, 0.0], fixed: true}
  - {name: mid_left, position: [-0.05, 0.1], mass: 0.05}
  - {name: mid_right, position: [0.05, 0.1], mass: 0.05}
  - {name: apex, position: [0.0, 0.19], mass: 0.2}
apams:
  - {nodes: [base_left, mid_left]}
  - {nodes: [base_right, mid_right]}
  - {nodes: [base_right, mid_left]}
  - {nodes: [mid_left, apex]}
  - {nodes: [mid_right, apex]}
rigid_members:
  - [mid_left, mid_right]
