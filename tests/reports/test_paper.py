"""The paper's claims, asserted from the model (`apam_gym.reports.paper`, `python -m apam_gym.reports.bench paper`).

Each test checks a statement of the paper (Figs. 3, 5, 6, 10, 11, 12) against the model with
an independent computation: scipy root-finding and optimisation on the public `Apam`
methods, the paper's closed forms typed in here, the exact inverse `Apam.pressures_for`,
sampling of the pressure box, and the paper's own measured numbers. No expected value is
a snapshot of `apam_gym.reports.paper`'s output. Tolerances come from the measured agreement (given
per test) with a margin of about 100.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate, optimize

from apam_gym.model.actuator import VACUUM_PA, Apam
from apam_gym.model.pneumatics import MATERIALS, ChamberLimits
from apam_gym.reports import paper, paper_figures
from apam_gym.scene import ActuatorSpec

R = 0.0254  # m, paper section III
L0 = 0.0381  # m
EPS = np.finfo(float).eps
NYLON = MATERIALS["reinforced_nylon"]
LDPE = MATERIALS["ldpe"]
STACK = ActuatorSpec().min_cell_length  # the scenes' disk stack per cell, 5 mm


def cell() -> Apam:
    return Apam(radius=R, membrane_length=L0)


def within(limits: ChamberLimits, p_in, p_out, slack: float = 1e-6) -> np.ndarray:
    """Whether the pressures (Pa) lie within the limits, to slack Pa."""
    p_in, p_out = np.asarray(p_in), np.asarray(p_out)
    return ((p_in >= limits.inner_min - slack) & (p_in <= limits.inner_max + slack)
            & (p_out >= -slack) & (p_out <= limits.outer_max + slack))


# -- Fig. 5 ------------------------------------------------------------------------------------


def test_fig5_marks_are_the_model_contact_boundary_and_critical_length():
    """The two lengths marked on Fig. 5 are the model's: 2 L0/pi = 2.43 cm and the maximum
    of the plotted outer volume, 2.64 cm.

    Catches marks drawn at the paper's rounded numbers, at the BVP's lengths, or at a
    maximum of the wrong curve. The maximum is found independently by scipy's bounded
    minimiser on V_out (its resolution on a flat maximum is ~sqrt(eps), measured 4e-10 m
    against Apam.critical_length; tolerance 2e-8 m) and on the figure's own grid.
    """
    curves = paper.volume_curves(cell(), points=2001)
    assert curves.contact_length == pytest.approx(2 * L0 / np.pi, rel=1e-15)
    assert round(curves.contact_length * 100, 2) == 2.43
    assert round(curves.critical_length * 100, 2) == 2.64
    best = optimize.minimize_scalar(lambda L: -cell().outer_volume(L), bounds=(0.02, 0.03),
                                    method="bounded", options={"xatol": 1e-12})
    assert curves.critical_length == pytest.approx(best.x, abs=2e-8)
    step = curves.lengths[1] - curves.lengths[0]
    assert abs(curves.lengths[np.argmax(curves.outer)] - curves.critical_length) <= step
    # The plotted volumes: eq. 8 below the contact boundary (typed from the paper; measured
    # agreement 1e-16 relative), and V_in + V_out = pi R^2 L (eq. 3's premise).
    below = curves.lengths <= curves.contact_length
    L = curves.lengths[below]
    eq8 = -np.pi / 24 * L * (6 * L0**2 - 3 * np.pi * L0 * L - 24 * R * L0 + 4 * L**2
                             + 6 * np.pi * R * L)
    np.testing.assert_allclose(curves.outer[below], eq8, rtol=1e-13, atol=1e-22)
    np.testing.assert_allclose(curves.inner + curves.outer, np.pi * R**2 * curves.lengths,
                               rtol=1e-13, atol=1e-22)


# -- Fig. 6 ------------------------------------------------------------------------------------


def brentq_contour(apam: Apam, length: float, p_in: np.ndarray) -> np.ndarray:
    """p_out with rest_length(p_in, p_out) = length, by scipy brentq (bracket by doubling)."""
    values = []
    for p in p_in:
        low = max(p, 0.0) * (1 + 1e-12) + 1e-9

        def gap(q, p=p):
            return apam.rest_length(p, q) - length

        high = low + abs(p)
        while gap(high) * gap(low) > 0:
            high = low + 2 * (high - low)
        values.append(optimize.brentq(gap, low, high, xtol=1e-300, rtol=4 * EPS, maxiter=500))
    return np.array(values)


@pytest.mark.parametrize("length", [0.010, 0.025, 0.030, 0.035])
def test_fig6b_constant_length_contours_are_straight_lines(length):
    """Fig. 6b: the pressures with one zero-load length lie on a straight line, through the
    origin, with the slope that eq. 4 gives at that length: p_out / p_in = 1 - pi R^2 / V'(L).

    The contour points are found by root-finding on Apam.rest_length (scipy brentq), not
    from the closed form. Measured: residual of the fitted line <= 1e-15 of p_out, intercept
    <= 5e-16 of p_out, slope equal to the closed form to 7e-16; tolerances 1e-13. Catches a
    rest length that is not the zero of eq. 4 (the slope test) or depends on the pressures
    other than through their ratio (the line test). Both regimes, both sides of L_crit.
    """
    apam = cell()
    sign = -1.0 if length < apam.critical_length else 1.0  # p_in < 0 below L_crit
    p_in = sign * np.linspace(2e3, 50e3, 6)
    p_out = brentq_contour(apam, length, p_in)
    slope, intercept = np.polyfit(p_in, p_out, 1)
    scale = np.max(np.abs(p_out))
    assert np.max(np.abs(p_out - (slope * p_in + intercept))) <= 1e-13 * scale
    assert abs(intercept) <= 1e-13 * scale
    assert slope == pytest.approx(1 - apam.area / apam.d_outer_volume(length), rel=1e-13)
    # the command's own contour and line fit (printed in its table) agree
    ours = paper.constant_length_contour(apam, length, p_in)
    np.testing.assert_allclose(ours, p_out, rtol=1e-13)
    fit = paper.fit_line(p_in, ours)
    assert fit.max_residual <= 1e-13 * fit.scale
    assert fit.slope == pytest.approx(slope, rel=1e-13)


def test_fig6_grid_is_constant_along_rays_and_masks_the_inflated_beam():
    """The data of Fig. 6b: grid points whose pressures have the same ratio have the same
    length (contours are rays), and p_out <= p_in (no outer chamber) is left out.

    Catches a grid with swapped axes (length[i, j] must be at p_in[j], p_out[i]: the ratio
    test fails otherwise) or plotted inflated-beam values. Measured spread along a ray:
    1e-16 relative; tolerance 1e-12.
    """
    p_in = np.array([-30e3, -20e3, -10e3, 10e3, 20e3, 30e3])
    p_out = np.array([5e3, 10e3, 15e3, 20e3, 40e3, 60e3])
    grid = paper.rest_length_grid(cell(), p_in, p_out)
    assert grid.length.shape == (p_out.size, p_in.size)
    # rays p_out = -p_in / 2 (below L_crit) and p_out = 2 p_in (above it)
    along = [grid.length[0, 2], grid.length[1, 1], grid.length[2, 0]]
    np.testing.assert_allclose(along, along[0], rtol=1e-12)
    np.testing.assert_allclose([grid.length[3, 3], grid.length[4, 4], grid.length[5, 5]],
                               grid.length[3, 3], rtol=1e-12)
    assert along[0] < cell().critical_length < grid.length[3, 3]
    inner, outer = np.meshgrid(p_in, p_out)
    assert np.all(np.isnan(grid.length[outer <= inner]))
    assert np.all(np.isfinite(grid.length[outer > inner]))


# -- Fig. 10 -----------------------------------------------------------------------------------


def test_fig10_model_curves_behave_as_the_paper_says():
    """Fig. 10, section V-B: raising p_in lowers the load curve and its slope (a); raising
    p_out makes it steeper (b); the curves of (b), p_in = 0, cross at one point, the zero-load
    length, which is the length of maximum outer volume.

    The crossing is found by brentq on the difference of two curves' tensions and compared
    with Apam.critical_length (measured 1e-16 relative; tolerance 1e-12); catches Fig. 10
    drawn with the wrong pressures or sign convention (tension positive pulls).
    """
    apam = cell()
    pressures_a, pressures_b = paper.fig10_pressures()
    assert pressures_a == [(-20e3, 14e3), (-10e3, 14e3), (0.0, 14e3), (10.3e3, 14e3)]
    assert pressures_b == [(0.0, 6.9e3), (0.0, 10.3e3), (0.0, 13.7e3)]
    lengths = np.linspace(STACK, 0.99 * L0, 300)
    curves_a = paper.load_curves(apam, pressures_a, lengths)
    curves_b = paper.load_curves(apam, pressures_b, lengths)
    tension_a = np.array([c.tension for c in curves_a])
    slope_a = np.array([apam.stiffness(lengths, c.p_in, c.p_out) for c in curves_a])
    assert np.all(np.diff(tension_a, axis=0) < 0)  # "push it downwards"
    assert np.all(np.diff(slope_a, axis=0) < 0)  # "lower the slope"
    slope_b = np.array([apam.stiffness(lengths, c.p_in, c.p_out) for c in curves_b])
    assert np.all(np.diff(slope_b, axis=0) > 0)  # "makes the curve steeper"
    for first, second in ((0, 1), (1, 2), (0, 2)):
        def difference(L, first=first, second=second):
            return (apam.tension(L, *pressures_b[second]) - apam.tension(L, *pressures_b[first]))
        crossing = optimize.brentq(difference, 0.02, 0.03, xtol=1e-300, rtol=4 * EPS)
        assert crossing == pytest.approx(apam.critical_length, rel=1e-12)
        assert abs(apam.tension(crossing, *pressures_b[first])) < 1e-9  # N: zero load there


# -- Fig. 11 -----------------------------------------------------------------------------------


@pytest.mark.parametrize("limits", [NYLON, LDPE])
def test_fig11_region_boundary_is_every_edge_of_the_pressure_box(limits):
    """The reachable region's upper edge k_max(L) is the image of the pressure box's edges.

    At a fixed length the zero-load pressures form a ray from the origin; the box is convex
    and contains the origin, so every box-edge point (p_out > p_in, length above the disk
    stack) is where its ray leaves the box: its stiffness, computed with rest_length and
    stiffness, equals stiffness_range's k_max at its length, and every interior point is
    below. Measured: edge ratio 1 to 4e-14; tolerance 1e-11. Catches a wrong limit in the
    closed form (the vacuum floor, inner_max or outer_max), or a region drawn too large.
    """
    apam = cell()
    t = np.linspace(0.0, 1.0, 801)[1:-1]
    lo, hi, top = limits.inner_min, limits.inner_max, limits.outer_max
    edges = np.concatenate([
        np.column_stack([lo + (hi - lo) * t, np.full_like(t, top)]),  # p_out = outer_max
        np.column_stack([np.full_like(t, lo), top * t]),  # p_in = vacuum
        np.column_stack([np.full_like(t, hi), top * t]),  # p_in = inner_max
    ])
    rng = np.random.default_rng(12)
    inside = np.column_stack([rng.uniform(lo, hi, 4000), rng.uniform(0, top, 4000)])
    for points, on_edge in ((edges, True), (inside, False)):
        points = points[points[:, 1] > points[:, 0]]
        length = np.asarray(apam.rest_length(points[:, 0], points[:, 1]))
        keep = (length >= STACK) & (length < 0.999 * L0)
        points, length = points[keep], length[keep]
        k = np.asarray(apam.stiffness(length, points[:, 0], points[:, 1]))
        k_min, k_max, _, _ = paper.stiffness_range(apam, limits, length)
        assert np.all(k_min == 0.0)
        if on_edge:
            np.testing.assert_allclose(k, k_max, rtol=1e-11)
        else:
            assert np.all(k < k_max * (1 + 1e-11))


@pytest.mark.parametrize(("material", "limits"), [("reinforced_nylon", NYLON), ("ldpe", LDPE)])
def test_fig11_twenty_newton_per_cm_held_over_a_range_of_lengths(material, limits):
    """Fig. 11: "a stiffness of roughly 20 N/cm can be maintained while increasing length".

    Within reinforced nylon's limits (the paper's single test cell) it can be held over the
    whole stroke of one cell, from the disk stack to the taut membrane; within LDPE's too,
    except just above the contact boundary, where d2V/dL2 steps down (2.426 to 2.477 cm).
    Independent check with the exact inverse Apam.pressures_for: inside the printed
    intervals the pressures for (L, T = 0, k = 20 N/cm) are within the limits and hold that
    length and stiffness; just outside an interior end they are not within the limits.
    """
    apam = cell()
    demo = paper.demonstrations(apam, material)
    held = paper.HELD_STIFFNESS
    assert held == 2000.0  # 20 N/cm
    span = sum(high - low for low, high in demo.length_intervals)
    assert span > 0.02  # held over more than 2 cm of a 3.81 cm cell
    assert any(low <= paper.HELD_LENGTH <= high for low, high in demo.length_intervals)
    for low, high in demo.length_intervals:
        L = np.linspace(low, min(high, L0 * (1 - 1e-9)), 400)
        p_in, p_out = apam.pressures_for(L, 0.0, held)
        assert np.all(within(limits, p_in, p_out))
        np.testing.assert_allclose(apam.rest_length(p_in, p_out), L, rtol=1e-9)
        np.testing.assert_allclose(apam.stiffness(L, p_in, p_out), held, rtol=1e-9)
    ends = [e for interval in demo.length_intervals for e in interval
            if STACK < e < L0]
    for end in ends:
        inside = any(low < end * (1 - 1e-6) < high for low, high in demo.length_intervals)
        outside_point = end * (1 + 1e-6) if inside else end * (1 - 1e-6)
        assert not within(limits, *apam.pressures_for(outside_point, 0.0, held), slack=0.0)
    if material == "reinforced_nylon":
        assert demo.length_intervals == ((STACK, L0),)
    else:
        (a, b), (c, d) = demo.length_intervals
        assert (a, d) == (STACK, L0)
        assert b == pytest.approx(2 * L0 / np.pi, rel=1e-9)  # the step of d2V/dL2
        assert 0.0247 < c < 0.0248


@pytest.mark.parametrize(("material", "limits"), [("reinforced_nylon", NYLON), ("ldpe", LDPE)])
def test_fig11_length_of_3_3_cm_held_over_a_range_of_stiffnesses(material, limits):
    """Fig. 11: "a length of roughly 3.3 cm can be maintained while increasing stiffness".

    At 3.3 cm the stiffnesses reachable at zero load run from 0 to k_max, 118 N/cm with
    reinforced nylon and 47 N/cm with LDPE, both past the 20 N/cm of the other
    demonstration. Independently: scan p_out over the material's range, solve zero tension
    at 3.3 cm for p_in with brentq, keep the pressures within the limits; the largest
    stiffness is k_max (measured 1e-15 relative: outer_max binds and is a scan point;
    tolerance 1e-10), and the printed top pressures are the scan's.
    """
    apam = cell()
    demo = paper.demonstrations(apam, material)
    assert demo.held_length == 0.033
    k_min, k_max = demo.stiffness_interval
    assert k_min == 0.0
    assert k_max > 2 * paper.HELD_STIFFNESS
    best = (0.0, None)
    for p_out in np.linspace(0.0, limits.outer_max, 401)[1:]:
        p_in = optimize.brentq(lambda p, q=p_out: apam.tension(0.033, p, q), VACUUM_PA,
                               p_out * (1 - 1e-12), xtol=1e-300, rtol=4 * EPS) \
            if apam.tension(0.033, VACUUM_PA, p_out) * apam.tension(0.033, p_out * (1 - 1e-12),
                                                                    p_out) < 0 else None
        if p_in is None or not within(limits, p_in, p_out, slack=0.0):
            continue
        k = apam.stiffness(0.033, p_in, p_out)
        best = max(best, (k, (p_in, p_out)), key=lambda item: item[0])
    assert k_max == pytest.approx(best[0], rel=1e-10)
    np.testing.assert_allclose(demo.stiff_pressures, best[1], rtol=1e-10)


def test_fig11_ranges_are_the_ones_the_command_prints():
    """The command's table prints these demonstration ranges (so the README's numbers are
    the tested ones): catches a table formatted from other data than the figures'."""
    table = paper_figures.summary_table()
    for material in paper.PAPER_MATERIALS:
        demo = paper.demonstrations(cell(), material)
        assert f"{demo.stiffness_interval[1] / 100:.1f} N/cm" in table
        for low, _ in demo.length_intervals:
            assert f"{low * 100:.3f} to" in table
    assert "0.500 to 2.426, 2.477 to 3.81 (taut) cm" in table


# -- Fig. 12 -----------------------------------------------------------------------------------


def test_fig12_strain_comes_from_the_model_length_limits():
    """The model's length limits are reached by the paper's pressures: vacuum inside with
    no outer pressure pulls at every length (full collapse, onto the disk stack); pressure
    inside alone pushes at every length (onto the taut membrane, cells * L0).

    So for the paper's 4-cell actuator with the scenes' 5 mm disk stack per cell the
    strain is 152.4 / 20 - 1 = 662 %, independent of the cell count. Catches a strain from
    other lengths than the limits (e.g. the contact boundary, 2 L0 / pi per cell, or
    L_crit), or limits not reached by the paper's pressures.
    """
    for cells in (1, 4):
        apam = Apam(radius=R, membrane_length=L0, cells=cells)
        lengths = np.linspace(1e-4, 0.999, 500) * apam.max_length
        assert np.all(apam.tension(lengths, VACUUM_PA, 0.0) > 0)  # pulls: collapses
        assert np.all(apam.tension(lengths, NYLON.inner_max, 0.0) < 0)  # pushes: taut
        strain = paper.strain_range(apam, NYLON)
        assert strain.min_length == pytest.approx(cells * STACK, rel=1e-15)
        assert strain.max_length == pytest.approx(cells * L0, rel=1e-15)
        assert strain.strain == pytest.approx(L0 / STACK - 1, rel=1e-13)
        assert strain.extension_ratio == pytest.approx(L0 / STACK, rel=1e-13)
    assert round(100 * paper.strain_range(paper.paper_apam(4), "ldpe").strain) == 662


def test_fig12_strain_against_the_papers_1400_percent():
    """The paper: shortest 9 mm, longest 130 mm, "maximum strain calculated as 1400 %".

    The paper's own numbers give a strain (130 - 9) / 9 = 1344 % or an extension ratio
    130 / 9 = 14.4: "1400 %" is either, rounded. The model differs, for two reasons:
    (1) its shortest length is the disk stack, a parameter: 5 mm per cell in the scenes
    gives 662 %, a factor two short of the paper, whose 0.025 mm fiberglass disks collapse
    to 9 / 4 = 2.25 mm per cell; the stack that would give 1400 % is L0 / 15 = 2.54 mm,
    within 13 % of that; (2) its longest length is the taut membrane, 152.4 mm, which the
    measured 130 mm (85 %) does not reach, so with the paper's 9 mm the model's strain,
    1593 %, is an upper bound above the measured one. Catches a model longest length below
    the measured one (no inextensible membrane could do that) or a wrong disk stack.
    """
    measured = (0.130 - 0.009) / 0.009
    assert 13.0 < measured < 14.0 < 0.130 / 0.009 < 14.5
    actuator = paper.paper_apam(4)
    scenes = paper.strain_range(actuator, NYLON)
    assert scenes.strain < 0.5 * paper.PAPER_STRAIN
    with_paper_stack = paper.strain_range(actuator, NYLON, min_cell_length=0.009 / 4)
    assert with_paper_stack.max_length > 0.130
    assert with_paper_stack.strain > measured
    assert with_paper_stack.strain == pytest.approx((4 * L0 - 0.009) / 0.009, rel=1e-13)
    needed = L0 / (1 + paper.PAPER_STRAIN)  # per cell, for 1400 % with the model's longest
    assert paper.strain_range(actuator, NYLON, min_cell_length=needed).strain == pytest.approx(
        14.0, rel=1e-12)
    assert needed == pytest.approx(0.009 / 4, rel=0.15)


# -- Fig. 3 ------------------------------------------------------------------------------------


@pytest.mark.parametrize("length", [0.015, 2 * L0 / np.pi, 0.030, 0.037])
def test_fig3_arc_profile_is_the_arc_model_membrane(length):
    """The circular arc drawn in Fig. 3 is the arc model's membrane: it has the membrane's
    length L0 / 2 per half (its polyline length; measured 3e-6 relative with 201 points,
    tolerance 1e-4), starts flat on the axis of symmetry and ends on the disk edge (l/2, R),
    and its revolved volume is Apam.inner_volume (trapezoid rule on the profile, measured
    2e-5; tolerance 1e-3). Catches a wrong centre height c or radius r (eqs. 10-13 and the
    contact data after eq. 7)."""
    apam = cell()
    x, y = paper.arc_profile(apam, length)
    polyline = np.sum(np.hypot(np.diff(x), np.diff(y)))
    assert polyline == pytest.approx(L0 / 2, rel=1e-4)
    assert (x[0], x[-1], y[-1]) == pytest.approx((0.0, length / 2, R), abs=1e-15)
    assert (y[1] - y[0]) / (x[1] - x[0]) == pytest.approx(0.0, abs=1e-2)
    free = x < length / 2  # the part on the disk (contact) adds no volume
    free[np.flatnonzero(~free)[:1]] = True
    volume = 2 * integrate.trapezoid(np.pi * y[free] ** 2, x[free])
    assert volume == pytest.approx(apam.inner_volume(length), rel=1e-3)


def test_fig3_bvp_and_arc_differ_as_the_membrane_module_measures():
    """Fig. 3: the BVP membrane (eq. 6) and the arc share their ends, and the arc
    overestimates the inner volume by less than 0.5 % (section III-B: "less than 0.3 %",
    which the BVP here finds true of the outer volume only: up to 0.43 % of the inner volume
    next to the contact boundary). Catches profiles of a different length or geometry."""
    apam = cell()
    for profile in paper.membrane_profiles(apam, (0.020, 0.0244, 0.033)):
        assert profile.bvp_x[-1] == pytest.approx(profile.cell_length / 2, rel=1e-12)
        assert profile.bvp_y[-1] == pytest.approx(R, rel=1e-12)
        assert 0 < profile.volume_difference < 0.005
        assert profile.arc_inner_volume == pytest.approx(apam.inner_volume(profile.cell_length),
                                                         rel=1e-15)
    near_contact = paper.membrane_profiles(apam, (0.0244,))[0]
    assert near_contact.volume_difference > 0.003


# -- bad input -----------------------------------------------------------------------------------


@pytest.mark.parametrize(("call", "field"), [
    (lambda: paper.stiffness_range(cell(), 0.0, 0.03), "p_max"),
    (lambda: paper.stiffness_range(cell(), -20e3, 0.03), "p_max"),
    (lambda: paper.stiffness_range(cell(), "steel", 0.03), "limits"),
    (lambda: paper.stiffness_range(cell(), NYLON, L0), "length"),
    (lambda: paper.reachable_region(cell(), float("nan")), "p_max"),
    (lambda: paper.demonstrations(cell(), "ldpe", stiffness=-1.0), "stiffness"),
    (lambda: paper.demonstrations(cell(), "ldpe", length=0.05), "length"),
    (lambda: paper.strain_range(cell(), NYLON, min_cell_length=0.0), "min_cell_length"),
    (lambda: paper.strain_range(cell(), NYLON, min_cell_length=0.03), "min_cell_length"),
    (lambda: paper.strain_range("cell", NYLON), "apam"),
    (lambda: paper.paper_apam(0), "cells"),
    (lambda: paper.volume_curves(cell(), points=2), "points"),
    (lambda: paper.arc_profile(cell(), 0.0), "cell_length"),
    (lambda: paper.constant_length_contour(cell(), 0.02, [0.0]), "p_in"),
    (lambda: paper.rest_length_grid(cell(), [0.0], [1.0, 2.0]), "p_in"),
])
def test_bad_input_names_the_field_and_the_range(call, field):
    with pytest.raises(ValueError, match=field) as error:
        call()
    assert "must" in str(error.value)


def test_non_positive_limit_in_chamber_limits_is_refused_with_its_range():
    with pytest.raises(ValueError, match=r"outer_max must be > 0 Pa"):
        paper.stiffness_range(cell(), ChamberLimits(outer_max=0.0), 0.03)
    with pytest.raises(ValueError, match=r"p_max \(limits\) must be a finite number in \(0.0, inf\) Pa"):
        paper.strain_range(cell(), 0.0)
