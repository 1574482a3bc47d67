"""The bending device's planar cell (apam_gym/model/bending.py) against the closed forms it
must reduce to, the symmetries of the device and the paper's Fig. 14 sign law."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from apam_gym.model.actuator import Apam
from apam_gym.model.bending import CHAMBER_ANGLES, BendingCell, planar_chambers, settled_device

R, L0, STACK = 0.0254, 0.0381, 0.005  # the shipped APAM's geometry (scene defaults)
CELL = BendingCell(radius=R, membrane_length=L0, min_cell_length=STACK)
APAM = Apam(radius=R, membrane_length=L0)


@pytest.mark.parametrize("length", [0.008, 0.02, 0.0243, 0.03, 0.037])
@pytest.mark.parametrize(("p_in", "p_out"), [(-20e3, 10e3), (5e3, 15e3), (10e3, 5e3), (0.0, 20e3)])
def test_a_straight_cell_with_equal_outer_pressures_is_the_apam(length, p_in, p_out):
    """beta = s = 0 and the three outer chambers at one pressure: the cell's tension dU/da
    is ``Apam.tension`` (paper eq. 4) to rounding (measured 1.6e-15 relative; a strip
    volume off by its 2 pi, or a sector's quadrature, misses by 1e-3 or more), and it
    neither bends nor shears (by symmetry: exactly 0 to 1e-15 N m)."""
    tension, moment, shear = CELL.generalized_forces(length, 0.0, 0.0, p_in, [p_out] * 3)
    expected = APAM.tension(length, p_in, p_out)
    assert tension == pytest.approx(expected, rel=1e-13, abs=1e-12)
    assert abs(moment) < 1e-15 and abs(shear) < 1e-15


@pytest.mark.parametrize("length", [0.01, 0.02, 0.03, 0.036])
def test_a_straight_cells_moment_is_its_closed_form_and_vanishes_at_the_critical_length(length):
    """The moment of a straight cell, ``(sqrt(3) R / 2 pi) V'_cell(l) sum_k (p_k - p_in)^+
    cos(alpha_k)`` (``straight_moment``; measured 1e-16 relative), against the quadrature of
    the strips; at L_crit, where V' = 0, it vanishes (below 1e-9 of its value a few mm
    away), and its sign is V''s: above L_crit (V' < 0) chamber 0 pulls its side shorter
    (dU/dbeta < 0: energy falls as the cell bends toward it), below it pushes."""
    p_in, chambers = 2e3, [15e3, 3e3, 1e3]
    moment = CELL.generalized_forces(length, 0.0, 0.0, p_in, chambers)[1]
    assert moment == pytest.approx(CELL.straight_moment(length, p_in, chambers), rel=1e-12)
    assert np.sign(moment) == np.sign(APAM.d_outer_volume(length))
    scale = abs(CELL.straight_moment(APAM.critical_length - 0.004, p_in, chambers))
    assert abs(CELL.generalized_forces(APAM.critical_length, 0.0, 0.0, p_in, chambers)[1]) < 1e-9 * scale


def test_the_generalized_forces_are_the_energys_gradient():
    """``generalized_forces`` (the chords' exact derivatives) against central differences
    of ``energy`` (h = 1e-7: truncation and rounding about 1e-9 relative; measured 2e-10),
    bent, sheared and at unequal pressures, inflated and under vacuum."""
    h = 1e-7
    for a, beta, s, p_in, chambers in ((0.025, 0.2, 0.001, -3e3, [12e3, 4e3, 6e3]),
                                       (0.034, -0.1, -0.0005, 6e3, [15e3, 0.0, 0.0]),
                                       (0.012, 0.35, 0.0, -20e3, [0.0, 10e3, 10e3])):
        forces = CELL.generalized_forces(a, beta, s, p_in, chambers)
        for i, step in enumerate(np.eye(3) * h):
            plus = CELL.energy(a + step[0], beta + step[1], s + step[2], p_in, chambers)
            minus = CELL.energy(a - step[0], beta - step[1], s - step[2], p_in, chambers)
            assert forces[i] == pytest.approx((plus - minus) / (2 * h), rel=1e-7, abs=1e-9)


def test_the_disk_wrenches_sum_to_zero_force_and_moment():
    """The forces and torques on the two disks of a cell in random poses balance: zero net
    force and zero net moment about the origin (to 1e-13 of the forces' scale; U depends
    on the relative pose alone, so a wrong chain-rule term leaves a moment of the force's
    size times a lever of centimetres)."""
    rng = np.random.default_rng(7)
    for _ in range(50):
        theta = rng.uniform(-np.pi, np.pi)
        beta, s, a = rng.uniform(-0.3, 0.3), rng.uniform(-1e-3, 1e-3), rng.uniform(0.012, 0.032)
        lower = (rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), theta)
        mean = theta - beta / 2
        axis, side = np.array([-math.sin(mean), math.cos(mean)]), np.array([math.cos(mean), math.sin(mean)])
        centre = np.array(lower[:2]) + a * axis + s * side
        upper = (centre[0], centre[1], theta - beta)
        p_in, chambers = rng.uniform(-20e3, 10e3), rng.uniform(0.0, 20e3, 3)
        w0, w1 = CELL.disk_wrenches(lower, upper, p_in, chambers)
        scale = max(np.abs(w0[:2]).max(), 1e-6)
        np.testing.assert_allclose(w0[:2] + w1[:2], 0.0, atol=1e-13 * scale)
        moment = (w0[2] + w1[2] + lower[0] * w0[1] - lower[1] * w0[0] + upper[0] * w1[1] - upper[1] * w1[0])
        assert abs(moment) < 1e-13 * scale
        # the generalized coordinates the wrenches come from are the pose's
        assert CELL.generalized_forces(a, beta, s, p_in, chambers)[0] == pytest.approx(
            -float(np.dot(w1[:2], axis)), rel=1e-9, abs=1e-12)


def test_the_device_is_symmetric():
    """Equal outer pressures keep a cell straight (beta below 1e-7 rad, inflated or under
    vacuum); chambers 1 and 2 cover mirror sectors, so swapping them leaves the in-plane
    energy and forces exactly as they were (their difference bends the device out of the
    plane, which the planar device ties away: ``planar_chambers``); a shear of either sign
    costs the same."""
    for p_in in (5e3, -5e3, -20e3):
        assert abs(CELL.settled_cell(p_in, [10e3] * 3).beta) < 1e-7
    args = (0.027, 0.15, 4e-4, 1e3)
    assert CELL.energy(*args, [8e3, 12e3, 3e3]) == pytest.approx(CELL.energy(*args, [8e3, 3e3, 12e3]), rel=1e-14)
    forces = np.array(CELL.generalized_forces(*args, [8e3, 12e3, 3e3]))
    np.testing.assert_allclose(CELL.generalized_forces(*args, [8e3, 3e3, 12e3]), forces, rtol=1e-13)
    a, beta, s, p_in = args
    assert CELL.energy(a, beta, -s, p_in, [8e3, 12e3, 3e3]) == pytest.approx(
        CELL.energy(a, beta, s, p_in, [8e3, 12e3, 3e3]), rel=1e-14)
    np.testing.assert_array_equal(planar_chambers(15e3, 2e3), [15e3, 2e3, 2e3])
    assert CHAMBER_ANGLES[1] == -CHAMBER_ANGLES[2]


@pytest.mark.parametrize("p_in", [-20e3, -15e3, -10e3, -5e3, -2e3, 2e3, 5e3])
def test_fig_14_the_bend_follows_the_sign_of_the_inner_pressure(p_in):
    """Fig. 14: one outer chamber at 15 kPa, the others vented. With the inner chamber
    inflated the cell is long (L > L_crit), the pressurised chamber pulls, and the cell
    bends toward it (beta > 0); under vacuum it is short, the chamber pushes, and the bend
    reverses (beta < 0). Over -20 to +5 kPa inside, away from 0 (where the bending
    stiffness vanishes) and from the deep-vacuum collapse, the bend is limit-bound: the
    far strip (x = -R) on its taut length when inflated, on the disk stack under vacuum,
    to 1e-9 m."""
    settled = CELL.settled_cell(p_in, planar_chambers(15e3, 0.0))
    assert np.sign(settled.beta) == np.sign(p_in)
    assert abs(settled.beta) > math.radians(1.0)
    if p_in > 0:
        assert settled.a > APAM.critical_length and settled.far_chord == pytest.approx(L0, abs=1e-9)
    else:
        assert settled.a < APAM.critical_length and settled.far_chord == pytest.approx(STACK, abs=1e-9)


def test_one_cells_settled_bend_is_the_issues_static_solve():
    """The one-cell static solve of the issue that specified the device (issue 30): +5.6
    degrees at p_in = +5 kPa and -18.4 degrees at -5 kPa, chamber 0 at 15 kPa (a brute-force
    grid over the feasible poses gave +5.73 and -18.33 degrees at 0.25 degree spacing; the
    bounded minimisation +5.601 and -18.364); deep vacuum (-45 kPa) collapses both sides
    onto the disk stack and leaves it within a degree of straight."""
    assert math.degrees(CELL.settled_cell(5e3, planar_chambers(15e3, 0.0)).beta) == pytest.approx(5.6, abs=0.05)
    assert math.degrees(CELL.settled_cell(-5e3, planar_chambers(15e3, 0.0)).beta) == pytest.approx(-18.4, abs=0.05)
    collapsed = CELL.settled_cell(-45e3, planar_chambers(15e3, 0.0))
    assert abs(math.degrees(collapsed.beta)) < 1.0 and collapsed.near_chord < 1.2 * STACK


def test_bad_geometry_and_pressures_are_refused_naming_the_field():
    with pytest.raises(ValueError, match="min_cell_length must be in"):
        BendingCell(radius=R, membrane_length=L0, min_cell_length=0.03)
    with pytest.raises(ValueError, match="membrane_length must be < 2 \\* radius"):
        BendingCell(radius=0.01, membrane_length=0.03, min_cell_length=0.005)
    with pytest.raises(ValueError, match="pressures must be finite"):
        CELL.energy(0.02, 0.0, 0.0, math.nan, [0.0, 0.0, 0.0])


def test_a_settled_device_chains_its_settled_cells():
    """``settled_device``: every cell of the chain has the settled cell's gap and bend and
    no shear (each pair of disks' relative pose, read back through the mean frame, to
    1e-12 m and rad), its base at the origin pointing up; the tip has turned by the cells'
    bends summed (Fig. 14's curvature: every cell alike without gravity)."""
    cells, p_in, chambers = 6, 5e3, planar_chambers(15e3, 0.0)
    settled = CELL.settled_cell(p_in, chambers)
    poses = settled_device(CELL, cells, p_in, chambers)
    assert poses.shape == (cells + 1, 3)
    np.testing.assert_array_equal(poses[0], 0.0)
    for lower, upper in itertools.pairwise(poses):
        mean = (lower[2] + upper[2]) / 2
        delta = upper[:2] - lower[:2]
        assert float(delta @ [-math.sin(mean), math.cos(mean)]) == pytest.approx(settled.a, abs=1e-12)
        assert abs(float(delta @ [math.cos(mean), math.sin(mean)])) < 1e-12
        assert lower[2] - upper[2] == pytest.approx(settled.beta, abs=1e-12)
    assert -poses[-1, 2] == pytest.approx(cells * settled.beta, abs=1e-12)
    with pytest.raises(ValueError, match="cells must be an integer >= 1"):
        settled_device(CELL, 0, p_in, chambers)
