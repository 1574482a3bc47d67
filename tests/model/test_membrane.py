"""Tests of apam_gym.model.membrane: the membrane BVP (paper eq. 6) and its tabulated model."""

from __future__ import annotations

import cmath
import contextlib
import io
import math
import warnings
from functools import cache

import numpy as np
import pytest
from scipy.integrate import simpson, solve_ivp
from scipy.interpolate import CubicSpline
from scipy.optimize import brentq, minimize_scalar, root

from apam_gym.model.actuator import Apam
from apam_gym.model.membrane import (
    MembraneApam,
    MembraneShape,
    MembraneSolveError,
    contact_onset,
    solve_membrane,
)
from apam_gym.reports.membrane_report import main

R, L0 = 0.0254, 0.0381  # the paper's geometry
ARC_CONTACT = 2 * L0 / np.pi  # 2.426 cm: the arc touches the disks below it
POINTS = 4001

# Free-arc regime of the analytic model, from just above 2 L0 / pi to just below L0.
FREE = [float(ARC_CONTACT + (L0 - ARC_CONTACT) * f)
        for f in (1e-4, 0.02, 0.05, 0.1, 0.2, 0.35, 0.5, 0.7, 0.9, 0.99, 0.9999)]
# The analytic model's contact regime (the BVP membrane touches the disks there as well).
CONTACT = [float(L0 * f) for f in (1e-4, 0.01, 0.1, 0.4, 0.6)]

_shapes: dict[tuple[float, int], MembraneShape] = {}


def shape(l: float, points: int = POINTS) -> MembraneShape:
    """Direct BVP solution, memoised within the test session."""
    key = (l, points)
    if key not in _shapes:
        _shapes[key] = solve_membrane(radius=R, membrane_length=L0, cell_length=l, points=points)
    return _shapes[key]


@pytest.fixture(scope="module")
def model() -> MembraneApam:
    return MembraneApam(radius=R, membrane_length=L0)


@pytest.fixture(scope="module")
def arc() -> Apam:
    return Apam(radius=R, membrane_length=L0)


def free_part(s: MembraneShape, points: int = POINTS) -> tuple[np.ndarray, ...]:
    """x, y, s of the free membrane (documented: the first `points` samples)."""
    return s.x[:points], s.y[:points], s.s[:points]


# -- independent references: eq. 6 by shooting, the arc by the paper's closed forms ----------
# Eq. 6 in the arc length s of the half membrane from the mid plane: x' = cos(phi),
# y' = sin(phi), phi' = y / c (c = lambda / (2 pi): the curvature is 2 pi y / lambda), and
# the half inner volume V' = pi y^2 cos(phi). Shooting from (x, y, phi) = (0, y0, 0) with
# solve_ivp and scipy root on the end conditions: a different formulation, discretisation
# and solver from membrane.py's scaled collocation problem (solve_bvp).


def _shoot(y0: float, c: float, length: float) -> np.ndarray:
    """(x, y, phi, half inner volume) at arc length ``length`` from the mid plane."""
    def rhs(_s, z):
        return [math.cos(z[2]), math.sin(z[2]), z[1] / c, math.pi * z[1] ** 2 * math.cos(z[2])]

    return solve_ivp(rhs, (0.0, length), [0.0, y0, 0.0, 0.0], method="DOP853", rtol=1e-12,
                     atol=1e-16).y[:, -1]


def _solve_shooting(equations, start: list[float]) -> np.ndarray:
    solution = root(equations, start, method="hybr", options={"xtol": 1e-13})
    assert np.max(np.abs(solution.fun)) < 1e-12, solution.message
    return solution.x


def _arc_half_angle(l: float) -> float:
    """theta of eq. 12, l = L0 sin(theta) / theta."""
    return brentq(lambda t: L0 * math.sin(t) / t - l, 1e-12, math.pi / 2, xtol=1e-300, rtol=1e-15)


def _arc_start(l: float) -> list[float]:
    """[y0 / R, c / R] of the circular arc (the shooting's first guess)."""
    theta = _arc_half_angle(max(l, ARC_CONTACT * (1 + 1e-9)))
    r = L0 / (2 * theta)
    y0 = R - r * (1 - math.cos(theta))
    return [y0 / R, r * (R + y0) / 2 / R]


@cache
def shooting_onset() -> float:
    """Cell length where the free curve through the disk edge meets it with phi = pi / 2."""
    def equations(u):
        _, y, phi, _ = _shoot(u[0] * R, u[1] * R, L0 / 2)
        return [(y - R) / L0, phi - math.pi / 2]

    y0, c = _solve_shooting(equations, _arc_start(ARC_CONTACT)) * R
    return 2 * float(_shoot(y0, c, L0 / 2)[0])


@cache
def shooting_inner_volume(l: float) -> float:
    """Inner volume of one cell (m^3), the admissible minimiser of eq. 6 by shooting.

    Above the onset the whole half membrane is free and ends at the disk edge (l/2, R).
    Below it the free part (length sigma, a third unknown) meets the disk face x = l/2
    tangentially at y = R - (L0/2 - sigma); the rest lies flat on the disk (no volume).
    """
    if l >= shooting_onset():
        def free(u):
            x, y, _, _ = _shoot(u[0] * R, u[1] * R, L0 / 2)
            return [(x - l / 2) / L0, (y - R) / L0]

        y0, c = _solve_shooting(free, _arc_start(l)) * R
        return 2 * float(_shoot(y0, c, L0 / 2)[3])

    def contact(u):
        x, y, phi, _ = _shoot(u[0] * R, u[1] * R, u[2] * L0)
        return [(x - l / 2) / L0, (y - R + L0 / 2 - u[2] * L0) / L0, phi - math.pi / 2]

    y0, c, sigma = _solve_shooting(contact, [*_arc_start(ARC_CONTACT), 0.495]) * [R, R, L0]
    assert sigma < L0 / 2
    return 2 * float(_shoot(y0, c, sigma)[3])


def arc_volume_of_angle(theta: complex) -> complex:
    """Outer volume of one free-arc cell from eqs. 10-13, eq. 7 integrated by hand:
    int_0^a (c - sqrt(r^2 - x^2))^2 dx = (c^2 + r^2) a - a^3/3 - c (a r cos(theta) + r^2 theta)
    with r = L0 / (2 theta), a = l / 2 = r sin(theta), c = R + r cos(theta). Analytic in
    theta, so complex steps differentiate it."""
    r = L0 / (2 * theta)
    a = r * cmath.sin(theta)
    c = R + r * cmath.cos(theta)
    half = (c * c + r * r) * a - a**3 / 3 - c * (a * r * cmath.cos(theta) + r * r * theta)
    return np.pi * R**2 * 2 * a - 2 * np.pi * half


def arc_inner_volume(l: float) -> float:
    return float(np.pi * R**2 * l - arc_volume_of_angle(_arc_half_angle(l)).real)


# -- the BVP solution ------------------------------------------------------------------------
@pytest.mark.parametrize("l", FREE + CONTACT)
def test_solution_satisfies_the_boundary_conditions_and_the_length(l: float) -> None:
    s = shape(l)
    assert s.converged and s.max_residual <= 1e-10
    # end conditions: starts on the mid plane, ends at the disk edge (l/2, R)
    assert abs(s.x[0]) < 1e-15 * L0
    assert s.x[-1] == pytest.approx(l / 2, rel=1e-12, abs=0)
    assert s.y[-1] == pytest.approx(R, rel=1e-12, abs=0)
    # y'(0) = 0: one-sided second-order difference in the arc length (error ~ h^2 y''')
    _, y, arc_s = free_part(s)
    h = arc_s[1] - arc_s[0]
    assert abs((-3 * y[0] + 4 * y[1] - y[2]) / (2 * h)) < 1e-5
    # arc length of the returned profile (polyline; error ~ kappa^2 h^2 / 24 ~ 1e-9)
    polyline = np.sum(np.hypot(np.diff(s.x), np.diff(s.y)))
    assert polyline == pytest.approx(L0 / 2, rel=1e-8, abs=0)
    # admissible: between the axis and the outer cylinder, inside the cell
    assert 0 < np.min(s.y) and np.max(s.y) <= R * (1 + 1e-12)
    assert np.all(np.diff(s.x) >= -1e-15 * L0) and np.max(s.x) <= l / 2 * (1 + 1e-12)
    assert s.multiplier > 0
    assert s.inner_volume + s.outer_volume == pytest.approx(np.pi * R**2 * l, rel=1e-14, abs=0)


@pytest.mark.parametrize("l", FREE + CONTACT)
def test_solution_satisfies_eq_6_on_a_fine_grid(l: float) -> None:
    """Curvature y''/(1 + y'^2)^(3/2) = 2 pi y / lambda, by finite differences of (x, y)(s)."""
    x, y, arc_s = free_part(shape(l))
    xs, ys = np.gradient(x, arc_s, edge_order=2), np.gradient(y, arc_s, edge_order=2)
    xss, yss = np.gradient(xs, arc_s, edge_order=2), np.gradient(ys, arc_s, edge_order=2)
    curvature = (xs * yss - ys * xss) / (xs**2 + ys**2) ** 1.5
    residual = curvature * shape(l).multiplier / (2 * np.pi * y) - 1
    # Second differences of y resolve the curvature to ~ eps R / (h^2 kappa): 4e-6 for the
    # 2 um free membrane at l = 1e-4 L0 (truncation error ~ (h kappa)^2 / 12 ~ 1e-8).
    assert np.max(np.abs(residual[2:-2])) < (1e-6 if l > 0.01 * L0 else 2e-5)
    # the same in the paper's form y''(x), where the curve is not steep
    flat = xs > 0.3
    dy = ys / xs
    d2y = curvature * (1 + dy**2) ** 1.5
    rhs = 2 * np.pi * y * (1 + dy**2) ** 1.5 / shape(l).multiplier
    assert np.max(np.abs(d2y - rhs)[flat][2:-2] / rhs[flat][2:-2]) < (
        1e-6 if l > 0.01 * L0 else 2e-5)


@pytest.mark.parametrize("l", FREE + CONTACT)
def test_inner_volume_by_an_independent_quadrature(l: float) -> None:
    """Simpson's rule on the returned profile: 2 int pi y^2 dx = 2 int pi y^2 x'(s) ds,
    x'(s) from a cubic spline through the samples (x is not smooth in y at the disk)."""
    x, y, arc_s = free_part(shape(l))  # the part on the disk face encloses no volume
    dx_ds = CubicSpline(arc_s, x)(arc_s, 1)
    volume = 2 * simpson(np.pi * y**2 * dx_ds, x=arc_s)
    assert volume == pytest.approx(shape(l).inner_volume, rel=1e-11, abs=0)  # measured 2e-13


def test_contact_onset_is_the_bvp_critical_length(model: MembraneApam, arc: Apam) -> None:
    """The onset against the shooting solution (measured agreement 5e-14; 1e-10 leaves room
    for both solvers' 1e-12 tolerances, while the arc's 2 L0 / pi is 8 % off and its
    L_crit 0.4 %). By the envelope theorem the BVP's outer volume peaks there: checked
    with one-sided differences of shooting volumes, which vanish at the onset (a slope
    ~ d2V/dl2 * delta / 2, 5e-7 of pi R L0) and not at the arc's critical length."""
    onset = contact_onset(radius=R, membrane_length=L0)
    reference = shooting_onset()
    assert onset == pytest.approx(reference, rel=1e-10, abs=0)
    assert onset > ARC_CONTACT
    # the peak of the BVP outer volume, from shooting volumes only
    def outer(l: float) -> float:
        return np.pi * R**2 * l - shooting_inner_volume(l)

    slope_scale = np.pi * R * L0
    delta = 1e-6 * reference
    left = (outer(reference) - outer(reference - delta)) / delta
    right = (outer(reference + delta) - outer(reference)) / delta
    assert left > 0 > right
    assert max(abs(left), abs(right)) < 1e-5 * slope_scale
    # the arc's critical length, where dV_out/dtheta = 0 (complex-step derivative of the
    # closed form; eq. 7 integrated by hand), is 0.1 mm longer
    step = 1e-30
    theta = brentq(lambda t: arc_volume_of_angle(complex(t, step)).imag / step, 0.8,
                   np.pi / 2 - 1e-9, xtol=1e-15, rtol=1e-15)
    arc_critical = L0 * math.sin(theta) / theta
    assert arc.critical_length == pytest.approx(arc_critical, rel=1e-13, abs=0)
    assert 0.09e-3 < arc_critical - reference < 0.11e-3  # 0.097 mm
    at_arc_critical = (outer(arc_critical + delta) - outer(arc_critical - delta)) / (2 * delta)
    assert at_arc_critical < -1e-3 * slope_scale  # the BVP volume falls there already
    below, above = shape(onset * (1 - 1e-6)), shape(onset * (1 + 1e-6))
    assert below.in_contact and not above.in_contact
    assert below.end_angle == pytest.approx(np.pi / 2, abs=1e-12)
    assert above.end_angle == pytest.approx(np.pi / 2, abs=1e-5)
    # the outer volume peaks there: the slope changes sign
    assert below.d_outer_volume > 0 > above.d_outer_volume
    assert model.critical_length == pytest.approx(onset, rel=1e-12, abs=0)
    assert model.contact_length == pytest.approx(onset, rel=1e-15, abs=0)


@pytest.mark.parametrize("l", [L0 * 0.002, L0 * 0.3, ARC_CONTACT, L0 * 0.66, L0 * 0.72,
                               L0 * 0.8, L0 * 0.95, L0 * 0.999])
def test_exact_slope_matches_a_finite_difference_of_bvp_volumes(l: float) -> None:
    h = 1e-5 * min(l, L0 - l)
    fd = (shape(l + h, 3).outer_volume - shape(l - h, 3).outer_volume) / (2 * h)
    assert shape(l, 3).d_outer_volume == pytest.approx(fd, rel=1e-6, abs=1e-12)


# -- the arc model against the BVP -----------------------------------------------------------
@pytest.mark.parametrize("l", FREE + CONTACT)
def test_bvp_inner_volume_is_not_above_the_arc(l: float, arc: Apam) -> None:
    """The BVP minimises the inner volume among membranes of length L0; the arc is one."""
    assert shape(l).inner_volume <= arc.inner_volume(l) * (1 + 1e-13)
    assert shape(l).inner_volume < arc.inner_volume(l) or l > 0.999 * L0 or l < 0.01 * L0


def test_paper_claim_below_0_3_percent(model: MembraneApam, arc: Apam) -> None:
    """The paper (section III-B): arc and BVP "revolved volumes" differ by < 0.3 %.

    Both volumes are computed here independently of apam_gym: the BVP by shooting (with
    disk contact below the onset), the arc from the paper's closed forms. Over the free-arc
    regime 2 L0 / pi < l < L0 the claim holds for the outer volume (worst 0.299 %, at
    2.486 cm) and fails for the inner, revolved volume just above 2 L0 / pi (worst
    0.434 %, at 2.444 cm; below 0.3 % only above 2.673 cm). Without the disk contact the
    BVP curve would pass through the disks and the inner difference would be larger
    still (0.50 % at 2.44 cm), so contact is not what breaks the claim. The assertions
    are the claim's honest outcome. The model's volumes must reproduce the independent
    ones: measured 2e-12 for the table (MembraneApam), 1e-16 for the arc; tolerances
    1e-10 (the table's documented accuracy) and 1e-13.
    """
    onset = shooting_onset()

    def differences(l: float) -> tuple[float, float]:
        """(arc - BVP) / BVP of the inner and of the outer volume, independently."""
        inner_bvp, inner_arc = shooting_inner_volume(l), arc_inner_volume(l)
        cylinder = np.pi * R**2 * l
        return (inner_arc / inner_bvp - 1,
                (cylinder - inner_arc) / (cylinder - inner_bvp) - 1)

    grid = ARC_CONTACT + (L0 - ARC_CONTACT) * np.array(
        [0.002, 0.01, 0.03, 0.05, 0.08, 0.12, 0.16, 0.2, 0.3, 0.45, 0.6, 0.8, 0.95, 0.999])
    inner, outer = np.array([differences(float(l)) for l in grid]).T
    assert np.all(inner > 0) and np.all(outer < 0)  # the BVP minimises the inner volume

    def worst(which: int, values: np.ndarray) -> tuple[float, float]:
        """The largest |difference| by bounded Brent between the grid's neighbours."""
        i = int(np.argmax(np.abs(values)))
        bounds = (float(grid[max(i - 1, 0)]), float(grid[min(i + 1, grid.size - 1)]))
        found = minimize_scalar(lambda l: -abs(differences(l)[which]), method="bounded",
                                bounds=bounds, options={"xatol": 1e-9})
        return float(found.x), abs(differences(float(found.x))[which])

    inner_at, inner_worst = worst(0, inner)
    outer_at, outer_worst = worst(1, outer)
    assert inner_worst >= np.max(inner) and outer_worst >= np.max(np.abs(outer))
    # the claim holds for the outer volume, the one the tension depends on (eq. 4) ...
    assert outer_worst < 0.003
    # ... and fails for the inner volume, where the BVP membrane lies on the disks
    assert inner_worst > 0.003 and ARC_CONTACT < inner_at < onset
    crossing = brentq(lambda l: differences(l)[0] - 0.003, onset, 0.9 * L0, xtol=1e-12)
    assert np.all(inner[grid > crossing] < 0.003) and np.all(inner[grid < crossing] > 0.003)
    assert ARC_CONTACT < outer_at < onset

    # the model reproduces the independent differences
    for l in (*grid, inner_at, outer_at, crossing):
        l = float(l)
        cylinder = np.pi * R**2 * l
        assert model.inner_volume(l) == pytest.approx(shooting_inner_volume(l), rel=1e-10,
                                                      abs=0)
        assert arc.inner_volume(l) == pytest.approx(arc_inner_volume(l), rel=1e-13, abs=0)
        assert model.outer_volume(l) == pytest.approx(cylinder - shooting_inner_volume(l),
                                                      abs=1e-10 * cylinder)


# -- the tabulated model ---------------------------------------------------------------------
def _between_nodes(model: MembraneApam) -> np.ndarray:
    nodes = model.table.lengths
    middles = 0.5 * (nodes[1:] + nodes[:-1])
    return np.concatenate([[0.5 * nodes[0]], middles[::3], [0.5 * (nodes[-1] + L0)]])


def test_table_matches_direct_bvp_between_nodes(model: MembraneApam) -> None:
    """Volume to 1e-9 of the inner volume, slope to 1e-12 m^2 (measured: 7e-11, 5e-14)."""
    for l in _between_nodes(model):
        direct = shape(float(l), 3)
        assert model.inner_volume(l) == pytest.approx(direct.inner_volume, rel=1e-9, abs=0)
        assert model.outer_volume(l) == pytest.approx(direct.outer_volume,
                                                      abs=1e-9 * direct.inner_volume)
        assert model.d_outer_volume(l) == pytest.approx(direct.d_outer_volume, abs=1e-12)


def test_table_derivatives_match_finite_differences_of_direct_bvp(model: MembraneApam) -> None:
    for l in _between_nodes(model)[::2]:
        l = float(l)
        h = 1e-5 * min(l, L0 - l)
        plus, minus = shape(l + h, 3), shape(l - h, 3)
        slope = (plus.outer_volume - minus.outer_volume) / (2 * h)
        curvature = (plus.d_outer_volume - minus.d_outer_volume) / (2 * h)
        # finite-difference errors ~ h^2: measured 6e-9 and 2e-8
        assert model.d_outer_volume(l) == pytest.approx(slope, rel=1e-7, abs=1e-13)
        assert model.d2_outer_volume(l) == pytest.approx(curvature, rel=1e-6, abs=0)


@pytest.mark.parametrize("cells", [1, 3])
def test_membrane_apam_is_finite_everywhere_the_arc_is(cells: int) -> None:
    m = MembraneApam(radius=R, membrane_length=L0, cells=cells)
    full = cells * L0
    lengths = np.concatenate([np.linspace(1e-6, full, 5001),
                              [0.0, cells * ARC_CONTACT, m.contact_length,
                               np.nextafter(full, 0), full, 1.5 * full]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        values = [m.outer_volume(lengths), m.inner_volume(lengths), m.d_outer_volume(lengths),
                  m.d2_outer_volume(lengths), m.tension(lengths, -2e4, 3e4),
                  m.stiffness(lengths, -2e4, 3e4), m.rest_length(np.array([-5e4, 0, 1e4]), 2e4)]
        values += list(m.pressures_for(lengths[1:-3], 10.0, 50.0))
        scalars = [m.outer_volume(0.0), m.d_outer_volume(full), m.d2_outer_volume(full),
                   m.critical_length, m.contact_length]
    for v in values:
        assert np.all(np.isfinite(v))
    assert all(isinstance(v, float) and np.isfinite(v) for v in scalars)
    assert np.all(m.outer_volume(lengths) >= -1e-20)
    # concave outer volume, so the slope falls monotonically and rest_length is unique
    assert np.all(m.d2_outer_volume(lengths) < 0)
    assert np.all(np.diff(m.d_outer_volume(np.sort(lengths))) <= 0)


def test_membrane_apam_is_continuous_at_the_piece_ends(model: MembraneApam) -> None:
    for l in (ARC_CONTACT, model.table.onset):
        lo, hi = np.nextafter(l, 0), np.nextafter(l, 1)
        assert model.outer_volume(hi) == pytest.approx(model.outer_volume(lo), rel=1e-12, abs=0)
        assert model.d_outer_volume(hi) == pytest.approx(model.d_outer_volume(lo), rel=1e-12,
                                                         abs=1e-16)
        # both models are C2 there as well: the stiffness does not jump
        assert model.d2_outer_volume(hi) == pytest.approx(model.d2_outer_volume(lo), rel=1e-7,
                                                          abs=0)


def test_membrane_apam_matches_the_arc_where_both_are_exact(
        model: MembraneApam, arc: Apam) -> None:
    """The correction vanishes for l -> 0 (delta ~ l^4) and l -> L0 (delta ~ u^3)."""
    for l in (0.0, 1e-6, L0):
        assert model.outer_volume(l) == pytest.approx(arc.outer_volume(l), abs=1e-15)
        assert model.d_outer_volume(l) == pytest.approx(arc.d_outer_volume(l), rel=1e-9, abs=0)
    assert model.d2_outer_volume(L0) == pytest.approx(arc.d2_outer_volume(L0), rel=1e-6, abs=0)


@pytest.mark.parametrize("cells", [1, 2])
def test_membrane_apam_rest_length_and_inverse(cells: int) -> None:
    m = MembraneApam(radius=R, membrane_length=L0, cells=cells)
    assert m.critical_length == pytest.approx(cells * contact_onset(radius=R, membrane_length=L0),
                                              rel=1e-12, abs=0)
    assert m.rest_length(0.0, 2e4) == pytest.approx(m.critical_length, rel=1e-12, abs=0)
    rng = np.random.default_rng(7)
    p_out = rng.uniform(1e3, 8e4, 50)
    p_in = rng.uniform(-8e4, 1, 50) * p_out / 8e4 - 1e3
    rest = m.rest_length(p_in, p_out)
    inside = (rest > 0) & (rest < m.max_length)
    assert np.count_nonzero(inside) > 40
    tension = m.tension(rest[inside], p_in[inside], p_out[inside])
    assert np.max(np.abs(tension)) < 1e-7
    lengths = rng.uniform(0.01, 0.999, 50) * m.max_length
    t, k = m.tension(lengths, p_in, p_out), m.stiffness(lengths, p_in, p_out)
    back_in, back_out = m.pressures_for(lengths, t, k)
    np.testing.assert_allclose(back_in, p_in, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(back_out, p_out, rtol=1e-9, atol=1e-6)


def test_other_geometry_with_a_small_table() -> None:
    """A membrane close to the axis-blocking limit L0 < 2 R; the smallest table."""
    r, l0 = 0.01, 0.019
    m, a = MembraneApam(radius=r, membrane_length=l0, samples=16), Apam(radius=r,
                                                                        membrane_length=l0)
    onset = contact_onset(radius=r, membrane_length=l0)
    assert 2 * l0 / np.pi < onset < a.critical_length
    assert m.critical_length == pytest.approx(onset, rel=1e-12, abs=0)
    for l in (0.3 * l0, 0.68 * l0, 0.8 * l0, 0.97 * l0):
        direct = solve_membrane(radius=r, membrane_length=l0, cell_length=l, points=3)
        assert direct.inner_volume <= a.inner_volume(l)
        assert m.inner_volume(l) == pytest.approx(direct.inner_volume, rel=1e-6, abs=0)
    l = np.linspace(0, l0, 2001)
    assert np.all(np.isfinite(m.d2_outer_volume(l))) and np.all(m.d2_outer_volume(l) < 0)


# -- errors ----------------------------------------------------------------------------------
@pytest.mark.parametrize("bad", [0.0, -0.01, L0, 1.2 * L0, float("nan"), float("inf")])
def test_cell_length_out_of_range_is_an_error(bad: float) -> None:
    with pytest.raises(ValueError, match=r"cell_length must be in the open range \(0, "):
        solve_membrane(radius=R, membrane_length=L0, cell_length=bad)


def test_other_invalid_arguments() -> None:
    with pytest.raises(ValueError, match="membrane_length must be < 2 \\* radius"):
        solve_membrane(radius=R, membrane_length=2 * R, cell_length=0.03)
    with pytest.raises(ValueError, match="cell_length must be a number"):
        solve_membrane(radius=R, membrane_length=L0, cell_length="0.03")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="points"):
        solve_membrane(radius=R, membrane_length=L0, cell_length=0.03, points=2)
    with pytest.raises(ValueError, match="samples must be an integer >= 16"):
        MembraneApam(radius=R, membrane_length=L0, samples=15)
    with pytest.raises(ValueError, match="membrane_length must be < 2"):
        MembraneApam(radius=R, membrane_length=0.06)
    with pytest.raises(ValueError, match="length must be finite"):
        MembraneApam(radius=R, membrane_length=L0).outer_volume(float("nan"))


def test_solver_failure_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    import apam_gym.model.membrane as membrane

    # the contact onset is solved once per geometry and kept (lru_cache): solved here, at the
    # module's node budget, so that the failure below is the cell's whatever ran before in
    # this process (an xdist worker that had not solved it failed at the onset instead)
    contact_onset(radius=R, membrane_length=L0)
    monkeypatch.setattr(membrane, "_MAX_NODES", 150)  # too few for tol = 1e-10
    assert issubclass(MembraneSolveError, ValueError)
    with pytest.raises(MembraneSolveError, match=r"did not converge for cell_length = 0\.03 m"):
        solve_membrane(radius=R, membrane_length=L0, cell_length=0.03)


# -- the report ------------------------------------------------------------------------------
def test_report_prints_a_markdown_table() -> None:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        main(["--lengths", "3", "--repeats", "1"])
    lines = out.getvalue().splitlines()
    header = [i for i, line in enumerate(lines)
              if line.startswith("| l (cm) | BVP on disks | arc (cm³) | BVP (cm³) | table (cm³) |")]
    assert len(header) == 1
    rows = [line for line in lines if line.startswith("| ") and line[2].isdigit()]
    assert len(rows) == 3
    assert lines[header[0] + 1].startswith("|---:|")
    assert all(row.count("|") == 11 for row in rows)
    assert [row.split("|")[2].strip() for row in rows] == ["yes", "no", "no"]
    assert any("built once per geometry" in line for line in lines)
    assert any(line.startswith("Max arc - BVP difference") for line in lines)
