name: tripod
description: >-
  An apex carrying 200 g held by three APAMs from three grounded nodes: over-actuated,
  so the apex stiffness can be set by antagonism at a fixed position.
gravity: [0.0, -9.81]
ground: 0.0
# the task's default stiffness goals (N/m): feasible over the target disk for every
# load drawn (python -m apam_gym.reports.bench feasibility)
stiffness_goals: [100.0, 500.0]
apex: apex
nodes:
  - {name: left, position: [-0.08, 0.0], fixed: true}
  - {name: middle, position: [0.0, 0.0], fixed: true}
  - {name: right, position: [0.08, 0.0], fixed: true}
  - {name: apex, position: [0.0, 0.09], mass: 0.2}
apams:
  - {nodes: [left, apex]}
  - {nodes: [middle, apex]}
  - {nodes: [right, apex]}
