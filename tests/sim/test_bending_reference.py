"""The bending device's scipy reference (apam_gym/sim/bending_reference.py): its forces
against the model's per-cell wrenches, the simulator against it off the limits and
through them."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from apam_gym.reports.bender_accuracy import scripted_trajectory
from apam_gym.scene import BendingDevice
from apam_gym.sim.bending_reference import BendingReference
from apam_gym.sim.bending_world import BendingWorld
from tests.sim.test_bending_world import _random_poses

DEVICE = BendingDevice(tip_mass=0.01)


def _unsheared(poses: np.ndarray) -> np.ndarray:
    """The same gaps and bends with every cell's shear removed (each upper disk on its
    cell's mean axis)."""
    out = poses.copy()
    for i in range(len(poses) - 1):
        mean = (out[i, 2] + poses[i + 1, 2]) / 2
        axis = np.array([-np.sin(mean), np.cos(mean)])
        gap = (poses[i + 1, :2] - poses[i, :2]) @ axis
        out[i + 1, :2] = out[i, :2] + gap * axis
    return out


def test_the_references_forces_are_the_models_wrenches():
    """Without damping and without shear (where the shear stiffness does nothing), every
    disk's force and torque is the sum of ``BendingCell.disk_wrenches`` of its two cells
    (one cell at a time, here) plus gravity and the tip load: to 1e-12 of the largest."""
    device = dataclasses.replace(DEVICE, gap_damping=0.0, bend_damping=0.0, shear_damping=0.0)
    reference = BendingReference(device)
    cell = device.cell
    rng = np.random.default_rng(2)
    masses = np.full(device.cells, device.disk_mass)
    masses[-1] += device.tip_mass
    for pressures in ((5e3, 15e3, 0.0, 0.0), (-12e3, 0.0, 9e3, 9e3)):
        poses = _unsheared(_random_poses(rng, device.cells))
        load = np.array([0.03, -0.02])
        expected = np.zeros_like(poses)
        for i in range(device.cells):
            lower, upper = cell.disk_wrenches(tuple(poses[i]), tuple(poses[i + 1]), pressures[0], pressures[1:])
            expected[i] += lower
            expected[i + 1] += upper
        expected[1:, :2] += masses[:, None] * np.array(device.gravity)
        expected[-1, :2] += load
        expected = expected[1:]
        got = reference._forces(poses, np.zeros_like(poses), np.array(pressures), load)[0].reshape(-1, 3)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12 * np.abs(expected).max())


def test_the_simulator_follows_the_reference_off_the_limits():
    """Eight steps of the bench's scripted trajectory (python -m apam_gym.reports.bench
    bender-accuracy): the simulator's tip within 0.02 mm of the reference's at every step
    boundary (measured 0.003 mm at most over 25 steps, 5e-5 of the RMS motion; halving the
    substeps doubles it)."""
    world = BendingWorld(DEVICE)
    start = world.poses[0]
    pressures, loads = scripted_trajectory(25)
    pressures, loads = pressures[:8], loads[:8]
    truth = BendingReference(DEVICE).run(start, pressures, loads)
    for k in range(8):
        world.step(pressures[k], loads[k])
        assert np.linalg.norm(world.poses[0, -1, :2] - truth[k + 1, -1, :2]) < 2e-5
    assert np.linalg.norm(truth[-1, -1, :2] - truth[0, -1, :2]) > 5e-3  # it moved


@pytest.mark.parametrize("kind", ["taut", "stack"])
def test_the_simulator_follows_the_reference_through_the_limits(kind):
    """Twelve steps of the bench's ``taut`` and ``stack`` trajectories (python -m
    apam_gym.reports.bench bender-accuracy): the reference's edge chords reach their
    limits (events) and stay within them at every step boundary, to a nanometre; the
    simulator's tip stays within 0.1 mm of the reference's (measured: 0.018 mm taut, 0.062
    mm once on the stack, against 0.011 before it; its joints are pymunk's, velocity-level
    and soft, the reference's limits exact unilateral constraints; a limit passed through
    costs millimetres)."""
    world = BendingWorld(DEVICE)
    start = world.poses[0]
    pressures, loads = scripted_trajectory(12, kind)
    reference = BendingReference(DEVICE)
    truth = reference.run(start, pressures, loads)
    assert reference.events > 0
    chords = np.array([[reference._contact_value(key, poses) for key in reference.contacts] for poses in truth])
    assert chords.min() >= DEVICE.min_cell_length - 1e-9 and chords.max() <= DEVICE.membrane_length + 1e-9
    at_limit = (chords <= DEVICE.min_cell_length + 1e-9) | (chords >= DEVICE.membrane_length - 1e-9)
    assert at_limit[-1].any()  # (a limit still held at the end)
    errors = []
    for k in range(12):
        world.step(pressures[k], loads[k])
        errors.append(np.linalg.norm(world.poses[0, -1, :2] - truth[k + 1, -1, :2]))
    assert max(errors) < 1e-4, np.round(np.array(errors) * 1e3, 4)
