name: triangle
description: >-
  Planar analogue of the paper's grounded tetrahedron: an apex carrying 200 g held
  by two APAMs from two grounded base nodes.
gravity: [0.0, -9.81]
ground: 0.0
# the task's default stiffness goals (N/m): feasible over the target disk for every
# load drawn (python -m apam_gym.reports.bench feasibility)
stiffness_goals: [120.0, 260.0]
apex: apex
nodes:
  - {name: left, position: [-0.06, 0.0], fixed: true}
  - {name: right, position: [0.06, 0.0], fixed: true}
  - {name: apex, position: [0.0, 0.085], mass: 0.2}
apams:
  - {nodes: [left, apex]}
  - {nodes: [right, apex]}
