"""The bending device's scipy reference (apam_gym/sim/bending_reference.py): its forces
against the model's per-cell wrenches, the simulator against it, and its refusal of
limits."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from apam_gym.reports.bender_accuracy import scripted_trajectory
from apam_gym.scene import BendingDevice
from apam_gym.sim.bending_reference import BendingReference, LimitReached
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


def test_the_references_accelerations_are_the_models_wrenches_over_the_masses():
    """Without damping and without shear (where the shear stiffness does nothing), every
    disk's acceleration is the sum of ``BendingCell.disk_wrenches`` of its two cells (one
    cell at a time, here) plus gravity and the tip load, over its mass and moment: to
    1e-12 of the largest."""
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
        expected = expected[1:] / np.column_stack([masses, masses, masses * device.radius**2 / 4])
        got = reference._accelerations(poses, np.zeros_like(poses), np.array(pressures), load)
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


def test_the_reference_stops_at_a_limit():
    """Full vacuum inside collapses the device onto its disk stack: the reference, which
    has no limits, says so."""
    start = BendingWorld(DEVICE).poses[0]
    with pytest.raises(LimitReached, match="reached a limit in step"):
        BendingReference(DEVICE).run(start, np.tile([-100e3, 0.0, 0.0, 0.0], (10, 1)))
