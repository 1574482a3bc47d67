name: bender
kind: bending_device
description: >-
  The paper's soft bending device (section III-F, Fig. 14): one APAM of six cells whose
  outer chamber is split into three chambers along its length, clamped at its base with
  its axis up, a 10 g end effector on its tip disk.
cells: 6
# the paper's APAM geometry (m): disk radius, a cell's membrane length, the disk stack
radius: 0.0254
membrane_length: 0.0381
min_cell_length: 0.005
# masses (kg): each disk, and the end effector on the last
disk_mass: 0.005
tip_mass: 0.01
# the clamp (m) and the device's axis (rad from +y, counter-clockwise)
base: [0.0, 0.0]
base_angle: 0.0
gravity: [0.0, -9.81]
# N/m, and the damping of the cells' gap (N s/m), bend (N m s) and shear (N s/m) rates
shear_stiffness: 20000.0
gap_damping: 0.5
bend_damping: 0.005
shear_damping: 0.5
# env step (s); substeps per step, 0: the frequency bound's (sim.bending_world)
time_step: 0.02
substeps: 0
quadrature_points: 8
# pymunk's solver iterations a substep (its edge joints and disk contacts)
solver_iterations: 20
