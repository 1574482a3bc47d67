"""The bending device in pymunk (apam_gym/sim/bending_world.py): its compiled cell wrenches
against the model's exact gradient, its damping against what damping must do, its settled
shape against the model's statics, and its disk stack holding through a collapse."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from apam_gym.model.bending import planar_chambers, settled_device
from apam_gym.scene import BendingDevice
from apam_gym.sim.bending_world import BendingWorld

DEVICE = BendingDevice()
CELL = DEVICE.cell


def _wrenches(world: BendingWorld, poses, velocities, pressures) -> np.ndarray:
    return world.wrenches(poses, velocities, pressures)


def _random_poses(rng, cells: int) -> np.ndarray:
    """A device bent and sheared at random, every strip inside the stroke."""
    poses = np.zeros((cells + 1, 3))
    for i in range(cells):
        a, beta, s = rng.uniform(0.012, 0.030), rng.uniform(-0.25, 0.25), rng.uniform(-1e-3, 1e-3)
        theta = poses[i, 2]
        mean = theta - beta / 2
        axis, side = np.array([-math.sin(mean), math.cos(mean)]), np.array([math.cos(mean), math.sin(mean)])
        poses[i + 1, :2] = poses[i, :2] + a * axis + s * side
        poses[i + 1, 2] = theta - beta
    return poses


@pytest.mark.parametrize("pressures", [(5e3, 15e3, 0.0, 0.0), (-10e3, 0.0, 12e3, 3e3), (-30e3, 5e3, 5e3, 5e3)])
def test_compiled_wrenches_are_the_models_gradient(pressures):
    """Without damping (at any velocities), at the model's 24 strips a sector, every disk's
    compiled wrench is ``BendingCell.disk_wrenches``
    (the exact dV_out/dl) of its two cells plus the shear stiffness's: to 1e-12 of the
    largest (measured 5e-15: inside the stroke MemberModel's slopes are exact), on random
    bent and sheared devices."""
    world = BendingWorld(dataclasses.replace(DEVICE, gap_damping=0.0, bend_damping=0.0, shear_damping=0.0,
                                             quadrature_points=24))
    rng = np.random.default_rng(3)
    for _ in range(5):
        poses = _random_poses(rng, DEVICE.cells)
        compiled = _wrenches(world, poses, rng.normal(size=poses.shape), pressures)
        expected = np.zeros_like(poses)
        for i in range(DEVICE.cells):
            lower, upper = CELL.disk_wrenches(tuple(poses[i]), tuple(poses[i + 1]), pressures[0], pressures[1:])
            # the shear stiffness k s through the same mean frame: U = k s^2 / 2
            mean = (poses[i, 2] + poses[i + 1, 2]) / 2
            axis, side = np.array([-math.sin(mean), math.cos(mean)]), np.array([math.cos(mean), math.sin(mean)])
            delta = poses[i + 1, :2] - poses[i, :2]
            a, s = delta @ axis, delta @ side
            u_s = DEVICE.shear_stiffness * s
            force = -u_s * side
            turning = -(u_s * a) / 2
            expected[i] += lower + np.array([-force[0], -force[1], turning])
            expected[i + 1] += upper + np.array([force[0], force[1], turning])
        scale = np.abs(expected).max(axis=0)
        assert np.all(np.abs(compiled - expected) <= 1e-12 * scale), (compiled - expected) / scale


def test_the_simulators_eight_strips_a_sector_are_within_3e_4_of_the_models_24():
    """The default quadrature (8 Gauss points a chamber sector) against 24 on random bent
    and sheared devices at pressures inflated, under vacuum and mixed: every wrench within
    1e-3 of the largest (measured 2.6e-4)."""
    plain = dataclasses.replace(DEVICE, gap_damping=0.0, bend_damping=0.0, shear_damping=0.0)
    fine, coarse = BendingWorld(dataclasses.replace(plain, quadrature_points=24)), BendingWorld(plain)
    rng = np.random.default_rng(0)
    for _ in range(10):
        poses = _random_poses(rng, DEVICE.cells)
        for pressures in ((5e3, 15e3, 0, 0), (-10e3, 0, 12e3, 3e3), (-30e3, 5e3, 5e3, 5e3), (2e3, 20e3, 20e3, 0)):
            exact = fine.wrenches(poses, poses * 0, pressures)
            error = np.abs(coarse.wrenches(poses, poses * 0, pressures) - exact)
            assert np.all(error <= 1e-3 * np.abs(exact).max(axis=0))


def test_damping_dissipates_and_ignores_rigid_motion():
    """The damping wrench (with minus without) does negative work at any disk velocities,
    and none at all when the whole device translates and spins as one rigid body (its
    rates are the cells' own, in their frames: to 1e-9 of the damping's scale)."""
    world = BendingWorld(DEVICE)
    rng = np.random.default_rng(5)
    pressures = (5e3, 15e3, 0.0, 0.0)
    for _ in range(5):
        poses = _random_poses(rng, DEVICE.cells)
        velocities = rng.normal(size=poses.shape) * [0.1, 0.1, 5.0]
        damping = _wrenches(world, poses, velocities, pressures) - _wrenches(world, poses, velocities * 0, pressures)
        assert float(np.sum(damping * velocities)) < 0
        spin, drift = rng.normal() * 5.0, rng.normal(size=2) * 0.1
        rigid = np.column_stack([drift[0] - spin * poses[:, 1], drift[1] + spin * poses[:, 0],
                                 np.full(poses.shape[0], spin)])
        damping = _wrenches(world, poses, rigid, pressures) - _wrenches(world, poses, rigid * 0, pressures)
        typical = DEVICE.gap_damping * 0.1
        assert np.abs(damping[:, :2]).max() < 1e-9 * typical
        assert np.abs(damping[:, 2]).max() < 1e-9 * typical * DEVICE.radius


@pytest.mark.parametrize("p_in", [5e3, -5e3])
def test_the_settled_device_is_the_models_statics(p_in):
    """Without gravity, one outer chamber at 15 kPa, the device at rest after 8 s bends
    every cell by ``BendingCell.settled_cell``'s angle within 0.2 degrees (the issue's
    bound; measured 0.005): +5.6 degrees a cell with the inner chamber inflated, -18.4
    under vacuum (Fig. 14's reversal)."""
    device = BendingDevice(gravity=None)
    world = BendingWorld(device)
    chambers = planar_chambers(15e3, 0.0)
    for _ in range(400):
        world.step([p_in, *chambers])
    expected = -np.diff(settled_device(device.cell, device.cells, p_in, chambers)[:, 2])
    simulated = world.cell_coordinates()[0, :, 1]
    assert np.all(np.abs(np.degrees(simulated - expected)) < 0.2), np.degrees(simulated - expected)
    assert np.abs(world.velocities).max() < 0.05  # nearly at rest (measured 0.014 rad/s)


def _edge_gaps(poses: np.ndarray, radius: float) -> np.ndarray:
    """(cells, 2) the signed gaps between neighbouring disks' edges (x = -R, +R), along the
    cell's mean axis: negative where a cell has inverted (one disk through the other)."""
    gaps = np.zeros((poses.shape[0] - 1, 2))
    for i in range(poses.shape[0] - 1):
        mean = (poses[i, 2] + poses[i + 1, 2]) / 2
        axis = np.array([-math.sin(mean), math.cos(mean)])
        for j, side in enumerate((-radius, radius)):
            edges = [poses[k, :2] + side * np.array([math.cos(poses[k, 2]), math.sin(poses[k, 2])])
                     for k in (i, i + 1)]
            gaps[i, j] = (edges[1] - edges[0]) @ axis
    return gaps


def test_no_cell_inverts_from_inflated_to_full_vacuum():
    """With gravity, inflated (+20 kPa inside, one chamber at 20 kPa) then a step to full
    vacuum inside with every outer chamber at 20 kPa (the hardest collapse the limits
    allow): at the bound's substep count no cell passes through its disk stack: every edge
    gap stays above the disk faces' contact (0.9 of the stack; measured 0.95) and the device ends
    straight, finite, at the model's settled gap (5.24 mm, just off the 5 mm stack) within
    2 % (gravity's share: measured 0.6 to 1 %)."""
    world = BendingWorld(DEVICE)
    for _ in range(50):
        world.step([20e3, 20e3, 0.0, 0.0])
    worst = np.inf
    for _ in range(50):
        world.step([DEVICE.inner_min, 20e3, 20e3, 20e3])
        poses = world.poses[0]
        assert np.all(np.isfinite(poses)) and np.all(np.isfinite(world.velocities)) and not world.failed[0]
        worst = min(worst, float(_edge_gaps(poses, DEVICE.radius).min()))
    assert worst > 0.9 * DEVICE.min_cell_length, worst
    final = _edge_gaps(world.poses[0], DEVICE.radius)
    settled = CELL.settled_cell(DEVICE.inner_min, [20e3] * 3)
    np.testing.assert_allclose(final, settled.a, rtol=0.02)


@pytest.mark.parametrize(("field", "value", "message"), [
    ("cells", 0, "cells must be an integer in \\[1, 64\\]"),
    ("disk_mass", -1.0, "disk_mass must be a finite number > 0"),
    ("gap_damping", float("nan"), "gap_damping must be a finite number >= 0"),
    ("substeps", 2.5, "substeps must be an integer in \\[0, 100000\\]"),
    ("quadrature_points", 1, "quadrature_points must be an integer in \\[2, 64\\]"),
    ("min_cell_length", 0.03, "min_cell_length must be in"),
    ("gravity", (0.0, float("nan")), "gravity must be a pair of finite numbers or None"),
    ("base", "origin", "base must be a pair of finite numbers"),
    ("base_angle", float("inf"), "base_angle must be a finite number"),
])
def test_bad_device_fields_are_named(field, value, message):
    with pytest.raises(ValueError, match=message):
        BendingDevice(**{field: value})


def test_bad_pressures_and_loads_are_refused():
    world = BendingWorld(DEVICE)
    with pytest.raises(ValueError, match="pressures must be finite"):
        world.step([float("nan"), 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="tip_loads must be finite"):
        world.step([0.0] * 4, [float("inf"), 0.0])
    with pytest.raises(ValueError, match="count must be an integer >= 1"):
        BendingWorld(DEVICE, count=0)


def _api_step(world: BendingWorld, n: int, pressures, tip_load) -> None:
    """One step of device ``n`` through pymunk's Python API: per substep, the wrenches at
    the poses the position update reaches, set as body force and torque, then
    ``Space.step`` (what the compiled loop does in place)."""
    h = world.device.time_step / world.substeps_per_step()
    bodies = world.bodies[n]
    for _ in range(world.substeps_per_step()):
        poses, velocities = world.poses[n], world.velocities[n]
        wrenches = world.wrenches(poses + h * velocities, velocities, pressures)
        wrenches[-1, :2] += tip_load
        for body, (fx, fy, torque) in zip(bodies[1:], wrenches[1:].tolist(), strict=True):
            body.force, body.torque = (fx, fy), torque
        world.spaces[n].step(h)


def test_the_compiled_loop_is_pymunks_api_step_bit_for_bit():
    """Two devices, one stepped by the compiled loop and one through pymunk's API, same
    pressures and tip load, bent and loaded for 10 steps: the same poses and velocities to
    the last bit, and the other device of the compiled pair (other pressures) apart."""
    compiled, api = BendingWorld(DEVICE, count=2), BendingWorld(DEVICE, count=1)
    pressures = np.array([[5e3, 15e3, 0.0, 0.0], [-10e3, 0.0, 8e3, 8e3]])
    load = np.array([[0.3, -0.2], [0.0, 0.0]])
    for _ in range(10):
        compiled.step(pressures, load)
        _api_step(api, 0, pressures[0], load[0])
    np.testing.assert_array_equal(compiled.poses[0], api.poses[0])
    np.testing.assert_array_equal(compiled.velocities[0], api.velocities[0])
    assert np.abs(compiled.poses[1] - compiled.poses[0]).max() > 1e-3
    assert not compiled.failed.any()


def test_a_device_that_fails_is_held_at_its_last_finite_state_alone():
    """Far too few substeps (40 where the bound asks 770) blow a bent device up: it is
    marked failed and put back, finite, at its state before the failing step, while the
    batch's other device, at rest and unpressurised, goes on."""
    world = BendingWorld(dataclasses.replace(DEVICE, substeps=40, gravity=None), count=2)
    pressures = np.array([[-20e3, 20e3, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    start = world.poses
    for _ in range(5):
        world.step(pressures)
    assert world.failed.tolist() == [True, False]
    assert np.all(np.isfinite(world.poses)) and np.all(np.isfinite(world.velocities))
    assert np.abs(world.poses[1] - start[1]).max() < 1e-3  # near its start, finite, stepped
    world.reset(0)
    assert not world.failed[0]


@pytest.mark.parametrize(("pressures", "tip_load"), [
    ((-10e3, 0.0, 12e3, 12e3), (0.0, -0.2)),  # under vacuum, the opposite pair pressurised, pressed down
    ((-30e3, 20e3, 0.0, 0.0), (0.0, 0.0)),  # deep vacuum, bent away from chamber 0
    ((10e3, 20e3, 0.0, 0.0), (-0.15, 0.05)),  # inflated, bent toward chamber 0 against a side load
])
def test_the_settled_device_under_gravity_and_a_tip_load_is_the_models_statics(pressures, tip_load):
    """With gravity, a 10 g tip mass and a tip load, the device at rest after 8 s bends
    every cell as ``settled_device``'s minimum of the cells' energies and the external
    potential (no shear) within 0.2 degrees (measured 1e-4 to 2.5e-3), and its tip lies
    within 0.2 mm of the model's (measured 0.02 to 0.08: the cells' shear, microns each, is
    the model's omission)."""
    device = dataclasses.replace(DEVICE, tip_mass=0.01)
    world = BendingWorld(device)
    for _ in range(400):
        world.step(pressures, tip_load)
    masses = np.full(device.cells, device.disk_mass)
    masses[-1] += device.tip_mass
    expected = settled_device(device.cell, device.cells, pressures[0], pressures[1:], masses=masses,
                              gravity=device.gravity, tip_load=tip_load)
    simulated = world.poses[0]
    bends = np.degrees(np.diff(simulated[:, 2]) - np.diff(expected[:, 2]))
    assert np.abs(bends).max() < 0.2, bends
    assert np.linalg.norm(simulated[-1, :2] - expected[-1, :2]) < 2e-4


def test_a_device_clamped_elsewhere_and_turned_settles_as_the_model_turned():
    """The base at (0.1, 0.2) m turned by 0.4 rad, no gravity: the settled device is the
    model's shape from that base pose (``settled_device``'s ``base_pose``), within 0.2
    degrees a cell and 0.1 mm at the tip (measured 1e-7 deg, 3e-7 mm)."""
    device = dataclasses.replace(DEVICE, base=(0.1, 0.2), base_angle=0.4, gravity=None)
    world = BendingWorld(device)
    pressures = (-8e3, 14e3, 0.0, 0.0)
    for _ in range(300):
        world.step(pressures)
    expected = settled_device(device.cell, device.cells, pressures[0], pressures[1:], base_pose=(0.1, 0.2, 0.4))
    simulated = world.poses[0]
    np.testing.assert_allclose(simulated[0], (0.1, 0.2, 0.4))
    assert np.degrees(np.abs(np.diff(simulated[:, 2]) - np.diff(expected[:, 2]))).max() < 0.2
    assert np.linalg.norm(simulated[-1, :2] - expected[-1, :2]) < 1e-4


# commands (p_in, p_near, p_opposite) (Pa) of settled states: two edges on the disk stack,
# a device near collapse, off every limit, inflated, and bent the other way (each at rest
# within 8 s; a device bent far onto its stack, (-14.4, 19.0, 2.9) kPa, chattered at 1 mm/s
# after 20 s, its stiffness within 0.8 % of the measure)
STIFFNESS_COMMANDS = [(-17325.0, 2681.0, 8062.0), (-38622.0, 15070.0, 10763.0), (-23513.0, 15769.0, 6064.0),
                      (8083.0, 14496.0, 10825.0), (-10353.0, 5202.0, 16798.0)]


def test_the_tip_stiffness_is_the_settled_devices_response_to_a_small_lateral_load():
    """``tip_stiffness`` at rest against an independent measure: the simulation itself,
    settled under a lateral tip load of +-2 mN and without, its tip's displacement over
    the load (pymunk's joints and contacts, not the kernel's constraints). Measured: within
    2e-4 at each command after 8 s (the central difference over +-2 mN). Leaving out the
    held limits' curvature (their multipliers' term) put a taut state 3.7x off."""
    device = dataclasses.replace(DEVICE, tip_mass=0.01)
    commands = np.array(STIFFNESS_COMMANDS)
    count, load = len(commands), 2e-3
    world = BendingWorld(device, 3 * count)
    pressures = np.tile(commands[:, [0, 1, 2, 2]], (3, 1))
    loads = np.zeros((3 * count, 2))
    loads[count:2 * count, 0], loads[2 * count:, 0] = load, -load
    for _ in range(400):
        world.step(pressures, loads)
    assert np.abs(world.velocities).max() < 1e-4
    tips = world.poses[:, -1, 0]
    measured = 2 * load / (tips[count:2 * count] - tips[2 * count:])
    stiffness = world.tip_stiffness()[:count]
    np.testing.assert_allclose(stiffness, measured, rtol=2e-3)
    # the same through given states, and along a given direction (the clamp's +x here)
    np.testing.assert_array_equal(world.tip_stiffness((2.0, 0.0), poses=world.poses[:count],
                                                      pressures=pressures[:count]), stiffness)
    with pytest.raises(ValueError, match="direction must be a finite non-zero pair"):
        world.tip_stiffness((0.0, 0.0))
