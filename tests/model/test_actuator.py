"""Tests of the analytic APAM model (`apam_gym.model.actuator.Apam`).

Every expected value here is computed independently of the module: the paper's closed
forms (eqs. 8, 9, 16) typed in from the paper, the paper's volume integral (eq. 7)
evaluated with scipy and with mpmath at 30-40 digits, derivatives of that integral by
mpmath's high-precision differentiation and by 8th-order finite differences, and the
paper's numbers for R = 2.54 cm, L0 = 3.81 cm (Figs. 5-6).
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import mpmath as mp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, optimize

from apam_gym.model import actuator
from apam_gym.model.actuator import VACUUM_PA, Apam

R_PAPER = 0.0254  # m, paper section III
L0_PAPER = 0.0381  # m
EPS = np.finfo(float).eps
MP_DPS = 40

# (radius, membrane_length): the paper's, a short membrane, one close to the L0 < 2R
# limit and a unit geometry (not SI-sized, so no accidental scale dependence hides).
GEOMETRIES = [(R_PAPER, L0_PAPER), (0.05, 0.01), (0.01, 0.0199), (1.0, 1.0)]


def paper_apam(cells: int = 1) -> Apam:
    return Apam(radius=R_PAPER, membrane_length=L0_PAPER, cells=cells)


# -- independent references ----------------------------------------------------------------


def eq8_outer_volume(l, R, L0):
    """Paper eq. 8, contact regime."""
    return -np.pi / 24 * l * (6 * L0**2 - 3 * np.pi * L0 * l - 24 * R * L0 + 4 * l**2
                              + 6 * np.pi * R * l)


def eq9_slope(l, R, L0):
    """Paper eq. 9, contact regime."""
    return np.pi / 4 * (-2 * l**2 + (L0 - 2 * R) * np.pi * l + 4 * R * L0 - L0**2)


def eq16_curvature(l, R, L0):
    """Paper eq. 16, contact regime."""
    return np.pi / 4 * (np.pi * L0 - 4 * l - 2 * np.pi * R)


def scipy_theta(l, L0):
    """Half angle of the arc from eq. 12, L = L0 sin(theta) / theta, by brentq."""
    return optimize.brentq(lambda t: L0 * np.sin(t) / t - l, 1e-9, np.pi / 2,
                           xtol=1e-300, rtol=4 * EPS)


def scipy_inner_volume(l, R, L0):
    """V_inner from eq. 7 by scipy quad (one cell)."""
    if l <= 2 * L0 / np.pi:  # contact: r = l/2, c = R - (L0 - l pi/2)/2 (paper, after eq. 7)
        r = l / 2
        c = R - (L0 - l * np.pi / 2) / 2
    else:  # free arc: eqs. 10-13
        theta = scipy_theta(l, L0)
        r = L0 / (2 * theta)
        c = R + np.sqrt(r * r - (l / 2) ** 2)
    half, _ = integrate.quad(lambda x: np.pi * (c - np.sqrt(r * r - x * x)) ** 2, 0, l / 2,
                             epsabs=0, epsrel=1e-13, limit=200)
    return 2 * half


def scipy_outer_volume(l, R, L0):
    """pi R^2 l - V_inner (eq. 7 by scipy quad), one cell."""
    return np.pi * R * R * l - scipy_inner_volume(l, R, L0)


def _mp_theta(l, L0):
    """Half angle theta with L0 sin(theta)/theta = l, at the current mpmath precision."""
    shortfall = 1 - l / L0
    guess = mp.sqrt(6 * shortfall) if shortfall < 1e-3 else scipy_theta(float(l), float(L0))
    return mp.findroot(lambda t: mp.sin(t) / t - l / L0, guess)


def mp_outer_volume(l, R, L0):
    """Eq. 7 by mpmath quadrature: pi R^2 l - 2 int_0^{l/2} pi (c - sqrt(r^2 - x^2))^2 dx,
    integrated in u with x = r sin(u) (smooth, where x has a square-root end point)."""
    l, R, L0 = mp.mpf(l), mp.mpf(R), mp.mpf(L0)
    if l <= 2 * L0 / mp.pi:
        r = l / 2
        c = R - (L0 - l * mp.pi / 2) / 2
    else:
        theta = _mp_theta(l, L0)
        r = L0 / (2 * theta)
        c = R + mp.sqrt(r**2 - (l / 2) ** 2)
    top = mp.asin(l / (2 * r))
    inner = 2 * mp.quad(lambda u: mp.pi * (c - r * mp.cos(u)) ** 2 * r * mp.cos(u), [0, top],
                        method="gauss-legendre")
    return mp.pi * R**2 * l - inner


def mp_arc_volume_of_theta(theta, R, L0):
    """Free-arc V_out as a function of theta, eq. 7 integrated by hand (an arcsin antiderivative)."""
    R, L0 = mp.mpf(R), mp.mpf(L0)
    r = L0 / (2 * theta)
    a = r * mp.sin(theta)  # l / 2, eq. 11
    c = R + r * mp.cos(theta)  # eq. 13
    # int_0^a (c - sqrt(r^2 - x^2))^2 dx = (c^2 + r^2) a - a^3/3 - c (a sqrt(r^2 - a^2)
    # + r^2 asin(a / r)), with sqrt(r^2 - a^2) = r cos(theta) and asin(a / r) = theta written
    # out, so that it stays analytic through theta = pi / 2 (mpmath.diff samples both sides)
    half = (c**2 + r**2) * a - a**3 / 3 - c * (a * r * mp.cos(theta) + r**2 * theta)
    return mp.pi * R**2 * 2 * a - 2 * mp.pi * half


def mp_arc_terms(theta, R, L0):
    """(V, dV/dl, d2V/dl2) of one free-arc cell at half angle theta, by the chain rule on
    mpmath derivatives in theta (eqs. 14, 15, 17)."""
    def length(t):
        return mp.mpf(L0) * mp.sin(t) / t

    def volume(t):
        return mp_arc_volume_of_theta(t, R, L0)

    v1, v2 = mp.diff(volume, theta, 1), mp.diff(volume, theta, 2)
    l1, l2 = mp.diff(length, theta, 1), mp.diff(length, theta, 2)
    return volume(theta), v1 / l1, (v2 * l1 - v1 * l2) / l1**3


def central_difference(f, x, h, order):
    """8th-order central difference of f at x (order 1 or 2 derivative)."""
    if order == 1:
        weights = {1: 4 / 5, 2: -1 / 5, 3: 4 / 105, 4: -1 / 280}
        return sum(w * (f(x + k * h) - f(x - k * h)) for k, w in weights.items()) / h
    weights = {1: 8 / 5, 2: -1 / 5, 3: 8 / 315, 4: -1 / 560}
    total = -205 / 72 * f(x) + sum(w * (f(x + k * h) + f(x - k * h)) for k, w in weights.items())
    return total / h**2


def slope_scale(R, L0):
    """Natural size of dV/dl terms (m^2), for absolute tolerances where dV/dl crosses 0."""
    return np.pi * R * L0


def reference_terms(length, cells=1, R=R_PAPER, L0=L0_PAPER):
    """(V, dV/dL, d2V/dL2) of a whole actuator of ``cells`` cells, independently of the
    module: the paper's eqs. 8, 9, 16 in the contact regime, the hand-integrated eq. 7 at
    40 digits (mpmath derivatives in theta) in the free-arc regime. Vectorised by a loop."""
    length = np.asarray(length, dtype=float)
    out = np.empty((3, *length.shape))
    for index, L in np.ndenumerate(length):
        l = L / cells  # the module's cell length, exactly
        if l <= 2 * L0 / np.pi:
            terms = (eq8_outer_volume(l, R, L0), eq9_slope(l, R, L0), eq16_curvature(l, R, L0))
        else:
            with mp.workdps(MP_DPS):
                theta = _mp_theta(mp.mpf(l), mp.mpf(L0))
                terms = tuple(float(x) for x in mp_arc_terms(theta, R, L0))
        out[(slice(None), *index)] = terms[0] * cells, terms[1], terms[2] / cells
    return out


# -- contact regime: the paper's closed forms ------------------------------------------------


@pytest.mark.parametrize(("R", "L0"), GEOMETRIES)
def test_contact_regime_matches_paper_eqs_8_9_16(R, L0):
    a = Apam(radius=R, membrane_length=L0)
    boundary = 2 * L0 / np.pi
    lengths = boundary * np.array([1e-6, 1e-3, 0.05, 0.2, 0.37, 0.5, 0.81, 0.99, 1 - 1e-9, 1.0])
    np.testing.assert_allclose(a.outer_volume(lengths), eq8_outer_volume(lengths, R, L0),
                               rtol=1e-14, atol=0)
    np.testing.assert_allclose(a.d_outer_volume(lengths), eq9_slope(lengths, R, L0),
                               rtol=1e-14, atol=0)
    np.testing.assert_allclose(a.d2_outer_volume(lengths), eq16_curvature(lengths, R, L0),
                               rtol=1e-14, atol=0)


def test_paper_eq8_is_eq7_for_the_contact_geometry():
    """The paper's contact-regime data (r = l/2, c = R - (L0 - l pi / 2) / 2) put into eq. 7
    give eq. 8: checks both the paper's algebra and the reference used below."""
    with mp.workdps(MP_DPS):
        for l in [0.001, 0.01, 0.02, 0.024]:
            ref = mp_outer_volume(l, R_PAPER, L0_PAPER)
            assert float(ref) == pytest.approx(eq8_outer_volume(l, R_PAPER, L0_PAPER), rel=1e-14)


# -- free-arc regime and both regimes: independent volumes ---------------------------------


@pytest.mark.parametrize(("R", "L0"), GEOMETRIES)
def test_outer_volume_matches_scipy_quadrature_of_eq7(R, L0):
    a = Apam(radius=R, membrane_length=L0)
    lengths = L0 * np.concatenate([np.linspace(0.01, 0.999, 37), [2 / np.pi, np.sin(1.0)]])
    inner = np.array([scipy_inner_volume(l, R, L0) for l in lengths])
    cylinder = np.pi * R**2 * lengths
    # V_out = pi R^2 l - V_inner cancels as V_out -> 0 (or V_inner -> 0, in the module's
    # inner_volume): bound those errors by the cylinder.
    np.testing.assert_allclose(a.outer_volume(lengths), cylinder - inner, rtol=1e-12,
                               atol=1e-13 * np.pi * R**2 * L0)
    # (quad itself is only good to ~2e-14 next to the contact boundary)
    error = np.abs(a.inner_volume(lengths) - inner)
    np.testing.assert_array_less(error, 1e-13 * inner + 4 * EPS * cylinder)


# Cell lengths as fractions of L0: both regimes, the series / closed-form switch at
# theta = 1 (l = L0 sin 1), the neighbourhood of L_crit and of the taut end.
MP_FRACTIONS = [0.02, 0.3, 0.6, 0.636, 0.64, 0.6936, 0.75, math.sin(1.0) * (1 - 1e-9),
                math.sin(1.0) * (1 + 1e-9), 0.9, 0.99, 0.9999]


def test_volume_and_derivatives_match_mpmath_of_eq7():
    """V, dV/dl and d2V/dl2 against mpmath: eq. 7 by quadrature at 30 digits, differentiated
    in l by mpmath.diff (no chain rule, no closed form shared with the module)."""
    a = paper_apam()

    def volume(x):
        return mp_outer_volume(x, R_PAPER, L0_PAPER)

    with mp.workdps(30):
        for fraction in MP_FRACTIONS:
            l = fraction * L0_PAPER
            ref_v, ref_d1, ref_d2 = (float(f) for f in (
                volume(l), mp.diff(volume, l, 1), mp.diff(volume, l, 2)))
            assert a.outer_volume(l) == pytest.approx(ref_v, rel=1e-14), fraction
            assert a.d_outer_volume(l) == pytest.approx(
                ref_d1, rel=1e-13, abs=1e-14 * slope_scale(R_PAPER, L0_PAPER)), fraction
            assert a.d2_outer_volume(l) == pytest.approx(ref_d2, rel=2e-14), fraction


@pytest.mark.parametrize(("R", "L0"), GEOMETRIES)
def test_free_arc_terms_match_mpmath_antiderivative(R, L0):
    """Across the whole free-arc stroke, 40-digit references from the hand-integrated eq. 7."""
    a = Apam(radius=R, membrane_length=L0)
    # (theta = pi / 2 is l = 2 L0 / pi, the contact side of the boundary)
    thetas = np.concatenate([np.linspace(0.01, np.pi / 2 - 1e-9, 40), [1 - 1e-12, 1.0, 1 + 1e-12],
                             [1e-2, 1e-3, 1e-4, 1e-6]])
    with mp.workdps(MP_DPS):
        for theta in thetas:
            t = mp.mpf(theta)
            l = float(mp.mpf(L0) * mp.sin(t) / t)
            # the reference at exactly this float length
            t = _mp_theta(mp.mpf(l), mp.mpf(L0)) if l < L0 else t
            v, d1, d2 = (float(x) for x in mp_arc_terms(t, R, L0))
            assert a.outer_volume(l) == pytest.approx(v, rel=1e-13), theta
            assert a.d_outer_volume(l) == pytest.approx(
                d1, rel=1e-13, abs=1e-14 * slope_scale(R, L0)), theta
            assert a.d2_outer_volume(l) == pytest.approx(d2, rel=2e-14), theta


@pytest.mark.parametrize("fraction", [0.1, 0.3, 0.5, 0.72, 0.8, 0.88])
def test_derivatives_match_8th_order_differences_of_quadrature_volume(fraction):
    """A second, float-only check: 8th-order central differences of the scipy volume (the
    stencil stays inside one regime)."""
    a = paper_apam()
    l = fraction * L0_PAPER
    h = 2.5e-3 * L0_PAPER
    assert abs(l - 2 * L0_PAPER / np.pi) > 4.5 * h  # the stencil does not cross the boundary

    def volume(x):
        return scipy_outer_volume(x, R_PAPER, L0_PAPER)

    d1 = central_difference(volume, l, h, 1)
    d2 = central_difference(volume, l, h, 2)
    assert a.d_outer_volume(l) == pytest.approx(d1, rel=1e-8, abs=1e-10 * slope_scale(
        R_PAPER, L0_PAPER))
    assert a.d2_outer_volume(l) == pytest.approx(d2, rel=1e-6)


@pytest.mark.parametrize("cells", [1, 3])
def test_volume_and_derivatives_over_the_stroke_of_several_cells(cells):
    """V, dV/dL and d2V/dL2 of a whole actuator against the independent references
    (reference_terms) over the stroke, close to the taut end included (measured: V 6e-16,
    dV/dL 2e-14 where it crosses zero, d2V/dL2 2.4e-15)."""
    a = paper_apam(cells)
    full = cells * L0_PAPER
    lengths = full * np.concatenate([np.linspace(0.02, 0.6, 12), np.linspace(0.66, 0.99, 12),
                                     [0.999, 0.99999]])
    volume, slope, curvature = reference_terms(lengths, cells)
    np.testing.assert_allclose(a.outer_volume(lengths), volume, rtol=1e-14, atol=0)
    np.testing.assert_allclose(a.d_outer_volume(lengths), slope, rtol=1e-13,
                               atol=1e-14 * slope_scale(R_PAPER, L0_PAPER))
    np.testing.assert_allclose(a.d2_outer_volume(lengths), curvature, rtol=1e-14, atol=0)


# -- the regime boundary -------------------------------------------------------------------


@pytest.mark.parametrize(("R", "L0"), GEOMETRIES)
@pytest.mark.parametrize("cells", [1, 4])
def test_volume_and_slope_continuous_at_contact_boundary(R, L0, cells):
    a = Apam(radius=R, membrane_length=L0, cells=cells)
    b = a.contact_length
    below, at, above = b * (1 - 1e-12), b, b * (1 + 1e-12)
    curvature = max(abs(a.d2_outer_volume(below)), abs(a.d2_outer_volume(above)))
    slope = max(abs(a.d_outer_volume(below)), abs(a.d_outer_volume(above)))
    for x in (below, above):
        # a jump would be O(V), O(dV/dL); continuity leaves the Taylor step only.
        assert abs(a.outer_volume(x) - a.outer_volume(at)) <= 2e-12 * b * slope + 1e-15 * (
            a.outer_volume(at))
        assert abs(a.d_outer_volume(x) - a.d_outer_volume(at)) <= (
            2e-12 * b * curvature + 1e-13 * slope_scale(R, L0))
    # both sides against independent values at l = 2 L0 / pi: eq. 9, and the free arc at
    # theta = pi / 2, where l = 2 L0 / pi
    assert a.d_outer_volume(at) == pytest.approx(eq9_slope(2 * L0 / np.pi, R, L0), rel=1e-13)
    with mp.workdps(MP_DPS):
        v_arc, d1_arc, d2_arc = (float(x) for x in mp_arc_terms(mp.pi / 2, R, L0))
    # the paper's two regimes meet with equal V and dV/dl (eq. 8 / 9 against eq. 7 / 14)
    assert eq8_outer_volume(2 * L0 / np.pi, R, L0) == pytest.approx(v_arc, rel=1e-14)
    assert eq9_slope(2 * L0 / np.pi, R, L0) == pytest.approx(d1_arc, rel=1e-14)
    step = (above - at) / cells  # cell length past the boundary
    assert a.d_outer_volume(above) == pytest.approx(d1_arc + step * d2_arc, rel=1e-14,
                                                    abs=1e-14 * slope_scale(R, L0))
    # d2V/dL2 is discontinuous there: the contact side is eq. 16, the arc side eq. 17.
    assert a.d2_outer_volume(below) * cells == pytest.approx(
        eq16_curvature(2 * L0 / np.pi, R, L0), rel=1e-11)
    assert a.d2_outer_volume(above) * cells == pytest.approx(d2_arc, rel=1e-11)
    assert abs(d2_arc - eq16_curvature(2 * L0 / np.pi, R, L0)) > 1e-3 * abs(d2_arc)


# -- the paper's numbers (Figs. 5-6) --------------------------------------------------------


def test_paper_contact_boundary_is_2_43_cm():
    a = paper_apam()
    assert a.contact_length == pytest.approx(2 * L0_PAPER / np.pi, rel=1e-15)
    assert round(a.contact_length * 100, 2) == 2.43


def test_paper_critical_length_is_2_64_cm():
    a = paper_apam()
    crit = a.critical_length
    assert isinstance(crit, float)
    assert round(crit * 100, 2) == 2.64
    # in the free-arc regime, as Fig. 5 says
    assert crit > a.contact_length
    # it is the argmax of V_out on a fine grid
    grid = np.linspace(1e-4, L0_PAPER, 200_001)
    step = grid[1] - grid[0]
    assert abs(grid[np.argmax(a.outer_volume(grid))] - crit) <= step
    assert a.outer_volume(crit) >= a.outer_volume(grid).max() * (1 - 1e-15)
    # and dV/dL = 0 there
    assert abs(a.d_outer_volume(crit)) < 1e-14 * slope_scale(R_PAPER, L0_PAPER)
    # independently: mpmath root of dV/dtheta = 0 on the hand-integrated volume
    with mp.workdps(MP_DPS):
        theta = mp.findroot(
            lambda t: mp.diff(lambda u: mp_arc_volume_of_theta(u, R_PAPER, L0_PAPER), t), 1.3)
        ref = float(mp.mpf(L0_PAPER) * mp.sin(theta) / theta)
    assert crit == pytest.approx(ref, rel=1e-13)


@pytest.mark.parametrize("cells", [1, 4])
@pytest.mark.parametrize("p_out", [100.0, 1e3, 6.9e3, 13.7e3, 1e4, 1e5])
def test_rest_length_with_zero_inner_pressure_is_critical_length(cells, p_out):
    a = paper_apam(cells)
    assert a.rest_length(0.0, p_out) == pytest.approx(a.critical_length, rel=1e-13)
    assert a.critical_length == pytest.approx(cells * paper_apam().critical_length, rel=1e-14)


@pytest.mark.parametrize(("R", "L0"), GEOMETRIES)
def test_critical_length_zeroes_the_slope_in_any_geometry(R, L0):
    a = Apam(radius=R, membrane_length=L0)
    crit = a.critical_length
    assert 2 * L0 / np.pi < crit < L0
    assert abs(a.d_outer_volume(crit)) < 1e-14 * slope_scale(R, L0)
    h = 1e-6 * L0
    assert a.d_outer_volume(crit - h) > 0 > a.d_outer_volume(crit + h)


def test_constant_length_contours_are_lines_in_the_pressures():
    """Paper Fig. 6(b): for fixed L the zero-load pressures lie on a line."""
    a = paper_apam()
    for length in [0.01, 0.02, 0.025, 0.03, 0.035]:
        slope = a.d_outer_volume(length)
        # zero tension: -p_in A + (p_in - p_out) V' = 0  =>  p_in = p_out V' / (V' - A)
        for p_out in [2e3, 1e4, 3e4, 6e4]:
            p_in = p_out * slope / (slope - a.area)
            assert p_in < p_out
            if p_in < VACUUM_PA:
                continue
            assert a.rest_length(p_in, p_out) == pytest.approx(length, rel=1e-11)


# -- tension and stiffness (eqs. 4, 5) ------------------------------------------------------


def test_tension_is_eq4_with_paper_slope_in_contact_regime():
    a = paper_apam()
    rng = np.random.default_rng(4)
    l = rng.uniform(0, a.contact_length, 200)
    p_in = rng.uniform(VACUUM_PA, 1e5, 200)
    p_out = np.maximum(p_in, 0) + rng.uniform(1e-3, 1e5, 200)
    expected = -p_in * np.pi * R_PAPER**2 + (p_in - p_out) * eq9_slope(l, R_PAPER, L0_PAPER)
    scale = np.abs(p_in) * a.area + np.abs(p_out - p_in) * np.abs(eq9_slope(l, R_PAPER, L0_PAPER))
    np.testing.assert_array_less(np.abs(a.tension(l, p_in, p_out) - expected), 1e-14 * scale)
    np.testing.assert_allclose(
        a.stiffness(l, p_in, p_out),
        (p_in - p_out) * eq16_curvature(l, R_PAPER, L0_PAPER), rtol=1e-13)


@pytest.mark.parametrize("cells", [1, 3])
def test_tension_and_stiffness_are_eqs_4_and_5(cells):
    a = paper_apam(cells)
    rng = np.random.default_rng(5 + cells)
    length = rng.uniform(0, cells * L0_PAPER, 500)
    p_in = rng.uniform(VACUUM_PA, 1e5, 500)
    p_out = np.maximum(p_in, 0) + rng.uniform(1e-3, 1e5, 500)
    _, slope, curvature = reference_terms(length, cells)  # independent of the module
    expected = -p_in * np.pi * R_PAPER**2 + (p_in - p_out) * slope
    scale = np.abs(p_in) * a.area + np.abs(p_out - p_in) * np.abs(slope)
    np.testing.assert_array_less(np.abs(a.tension(length, p_in, p_out) - expected),
                                 1e-14 * scale)  # measured 2.5e-15
    np.testing.assert_allclose(a.stiffness(length, p_in, p_out), (p_in - p_out) * curvature,
                               rtol=1e-14)  # measured 3e-15
    # stable: positive stiffness whenever p_out > p_in
    assert np.all(a.stiffness(length, p_in, p_out) > 0)


@pytest.mark.skipif(not hasattr(Apam, "tension_and_stiffness"), reason="no combined method")
def test_tension_and_stiffness_together_follow_eqs_4_and_5():
    a = paper_apam(2)
    rng = np.random.default_rng(9)
    length = rng.uniform(0, 2 * L0_PAPER, (50, 1))
    p_in = rng.uniform(VACUUM_PA, 1e5, 7)
    p_out = rng.uniform(0, 1e5, 7)
    tension, stiffness = a.tension_and_stiffness(length, p_in, p_out)
    assert tension.shape == stiffness.shape == (50, 7)
    # eqs. 4 and 5 with independent volume terms; the inflated beam where p_in >= p_out
    _, slope, curvature = reference_terms(length, 2)
    gap = np.minimum(p_in - p_out, 0.0)
    scale = np.abs(p_in) * a.area + np.abs(gap) * np.abs(slope)
    np.testing.assert_array_less(np.abs(tension - (-p_in * a.area + gap * slope)), 1e-14 * scale)
    np.testing.assert_allclose(stiffness, gap * curvature, rtol=1e-14, atol=0)
    assert np.any(gap == 0) and np.all(stiffness[:, gap == 0] == 0)
    assert all(type(x) is float for x in a.tension_and_stiffness(0.02, 0.0, 1e3))
    with pytest.raises(ValueError, match="p_out"):
        a.tension_and_stiffness(0.02, 0.0, -1.0)


@pytest.mark.parametrize("cells", [1, 4])
@pytest.mark.parametrize("fraction", [0.05, 0.3, 0.55, 0.7, 0.8, 0.95, 0.995])
def test_stiffness_is_the_length_derivative_of_tension(cells, fraction):
    a = paper_apam(cells)
    length = fraction * cells * L0_PAPER
    h = 1e-3 * cells * L0_PAPER * min(1.0, 10 * (1 - fraction))
    assert abs(length - a.contact_length) > 4.5 * h
    for p_in, p_out in [(0.0, 5e3), (-3e4, 2e4), (2e4, 9e4), (VACUUM_PA, 1e5)]:
        numeric = central_difference(lambda x, pi=p_in, po=p_out: a.tension(x, pi, po),
                                     length, h, 1)
        assert a.stiffness(length, p_in, p_out) == pytest.approx(numeric, rel=1e-7)


@pytest.mark.parametrize("length", [0.0, 0.005, 0.02, 0.0243, 0.0264, 0.03, 0.038, L0_PAPER])
@pytest.mark.parametrize("p", [0.0, 10.0, 5e3, 1e5])
def test_tension_continuous_across_equal_pressures(length, p):
    a = paper_apam()
    tiny = 1e-6
    beam = -p * np.pi * R_PAPER**2
    slope = abs(a.d_outer_volume(length))
    equal = a.tension(length, p, p)
    assert equal == pytest.approx(beam, rel=1e-15, abs=0)
    assert a.stiffness(length, p, p) == 0
    # p_in slightly below p_out: eq. 4; slightly above: the inflated beam
    assert abs(a.tension(length, p - tiny, p) - beam) <= tiny * (a.area + slope) * 1.01
    assert abs(a.tension(length, p, p + tiny) - beam) <= tiny * slope * 1.01 + 1e-15 * abs(beam)
    if p > 0:
        assert a.tension(length, p + tiny, p) == pytest.approx(-(p + tiny) * a.area, rel=1e-15)
        assert a.stiffness(length, p + tiny, p) == 0


def test_inflated_beam_when_inner_pressure_not_below_outer():
    a = paper_apam(2)
    rng = np.random.default_rng(11)
    length = rng.uniform(0, 2 * L0_PAPER, 300)
    p_out = rng.uniform(0, 1e5, 300)
    p_in = p_out + rng.uniform(0, 1e5, 300)
    np.testing.assert_allclose(a.tension(length, p_in, p_out), -p_in * np.pi * R_PAPER**2,
                               rtol=1e-15)
    assert np.all(a.stiffness(length, p_in, p_out) == 0)


# -- pressures_for: the exact inverse -------------------------------------------------------


@pytest.mark.parametrize("cells", [1, 4])
def test_pressures_for_round_trip(cells):
    a = paper_apam(cells)
    full = cells * L0_PAPER
    lengths = full * np.array([0.005, 0.1, 0.3, 0.5, 2 / np.pi, 0.66, 0.6936, 0.75, 0.85,
                               0.92, 0.97, 0.995])
    checked = 0
    for length in lengths:
        slope = a.d_outer_volume(length)
        curvature = a.d2_outer_volume(length)
        for tension in [-50.0, -5.0, 0.0, 2.0, 20.0]:
            for stiffness in [0.0, 100.0, 1e3, 1e4]:
                p_in, p_out = a.pressures_for(length, tension, stiffness)
                if not (p_out >= 0 and p_in >= VACUUM_PA):
                    continue  # not reachable by any valid pressures (documented: unchecked)
                checked += 1
                # rounding of the returned pressures bounds what can come back
                t_scale = abs(p_in) * a.area + abs(p_in - p_out) * abs(slope)
                k_scale = 2 * EPS * max(abs(p_in), abs(p_out)) * abs(curvature)
                assert a.tension(length, p_in, p_out) == pytest.approx(
                    tension, rel=1e-12, abs=4 * EPS * t_scale)
                assert a.stiffness(length, p_in, p_out) == pytest.approx(
                    stiffness, rel=1e-12, abs=k_scale)
                if stiffness == 0:
                    assert p_in == p_out == pytest.approx(-tension / a.area, rel=1e-15)
                else:
                    assert p_out > p_in
    assert checked > 0.6 * lengths.size * 5 * 4


@pytest.mark.parametrize("cells", [1, 4])
def test_pressures_for_recovers_the_pressures(cells):
    a = paper_apam(cells)
    rng = np.random.default_rng(17)
    length = rng.uniform(0.001, 0.999, 400) * cells * L0_PAPER
    p_in = rng.uniform(VACUUM_PA, 1e5, 400)
    p_out = np.maximum(p_in, 0) + rng.uniform(1, 1e5, 400)
    tension, stiffness = a.tension(length, p_in, p_out), a.stiffness(length, p_in, p_out)
    p_in_back, p_out_back = a.pressures_for(length, tension, stiffness)
    scale = np.abs(p_in) + np.abs(p_out)
    np.testing.assert_array_less(np.abs(p_in_back - p_in), 1e-12 * scale)
    np.testing.assert_array_less(np.abs(p_out_back - p_out), 1e-12 * scale)


def test_pressures_for_broadcasts_and_rejects_negative_stiffness():
    a = paper_apam()
    p_in, p_out = a.pressures_for(np.full((3, 1), 0.02), np.array([-5.0, 0.0]), 100.0)
    assert p_in.shape == p_out.shape == (3, 2)
    assert all(isinstance(p, float) for p in a.pressures_for(0.02, -5.0, 100.0))
    with pytest.raises(ValueError, match="stiffness"):
        a.pressures_for(0.02, 0.0, -1.0)
    with pytest.raises(ValueError, match="stiffness"):
        a.pressures_for([0.02, 0.03], 0.0, [1.0, -1e-12])
    with pytest.raises(ValueError, match="tension"):
        a.pressures_for(0.02, np.nan, 1.0)
    with pytest.raises(ValueError, match="length"):
        a.pressures_for(-0.02, 0.0, 1.0)


# -- rest length ------------------------------------------------------------------------------


@pytest.mark.parametrize("cells", [1, 3])
def test_rest_length_zeroes_tension(cells):
    a = paper_apam(cells)
    full = cells * L0_PAPER
    rng = np.random.default_rng(23 + cells)
    p_in = rng.uniform(VACUUM_PA, 1e5, 3000)
    p_out = rng.uniform(0, 1e5, 3000)
    keep = p_out > p_in
    p_in, p_out = p_in[keep], p_out[keep]
    rest = a.rest_length(p_in, p_out)
    assert rest.shape == p_in.shape
    assert np.all((rest >= 0) & (rest <= full))
    # T increases with L (k > 0), so a root exists iff T(0) <= 0 <= T(full)
    t_short, t_long = a.tension(0.0, p_in, p_out), a.tension(full, p_in, p_out)
    root = (t_short < 0) & (t_long > 0)
    assert root.sum() > 1000
    t_rest = a.tension(rest, p_in, p_out)
    k_rest = a.stiffness(rest, p_in, p_out)
    scale = np.abs(p_in) * a.area + (p_out - p_in) * np.abs(a.d_outer_volume(rest))
    # a residual of rounding, or of one length ulp where the stiffness is huge
    tolerance = 1e-12 * scale + 4 * k_rest * np.spacing(rest)
    np.testing.assert_array_less(np.abs(t_rest[root]), tolerance[root])
    # no root: pulling everywhere collapses it, pushing everywhere extends it fully
    assert np.all(rest[t_short >= 0] == 0)
    assert np.all(rest[t_long <= 0] >= full * (1 - 1e-15))


def test_rest_length_is_monotone_in_the_pressures():
    """More inner pressure lengthens (dT/dp_in = V' - pi R^2 < 0); more outer pressure pulls
    the rest length toward L_crit from either side (paper, Fig. 6(a) text)."""
    a = paper_apam()
    crit = a.critical_length
    p_out_grid = np.linspace(1e3, 1e5, 60)
    for p_in in [-8e4, -2e4, 0.0, 500.0, 2e4]:
        p_out = p_out_grid[p_out_grid > p_in + 1]
        rest = a.rest_length(p_in, p_out)
        interior = rest > 0
        distance = np.abs(rest[interior] - crit)
        assert np.all(np.diff(distance) <= 1e-15)
        # inner vacuum: shorter than L_crit; inner pressure: longer; none: L_crit itself
        if p_in == 0:
            np.testing.assert_allclose(rest, crit, rtol=1e-14)
        else:
            assert np.all(np.sign(rest[interior] - crit) == np.sign(p_in))
    p_in_grid = np.linspace(-5e4, 4e4, 50)
    rest = a.rest_length(p_in_grid, 5e4)
    assert np.all(np.diff(rest[rest > 0]) > 0)


def test_deep_vacuum_collapses_fully():
    a = paper_apam()
    assert a.rest_length(VACUUM_PA, 0.0) == 0.0
    # the physics: with p_out = 0, T = |p_in| (pi R^2 - V') and V' <= V'(0) < pi R^2
    # because pi R^2 - pi L0 (4 R - L0) / 4 = pi (R - L0/2)^2 > 0
    lengths = np.concatenate([np.linspace(0, L0_PAPER, 2001), [a.contact_length]])
    tension = a.tension(lengths, VACUUM_PA, 0.0)
    assert np.all(tension > 0)
    assert tension.min() == pytest.approx(
        -VACUUM_PA * np.pi * (R_PAPER - L0_PAPER / 2) ** 2, rel=1e-12)
    for p_in in [-1e4, -1.0]:
        assert a.rest_length(p_in, 0.0) == 0.0


def test_rest_length_with_equal_or_higher_inner_pressure():
    a = paper_apam(3)
    assert a.rest_length(1e4, 1e4) == a.max_length == 3 * L0_PAPER
    assert a.rest_length(5e4, 0.0) == 3 * L0_PAPER
    # p_in = p_out = 0: the documented limit p_out -> 0+
    assert a.rest_length(0.0, 0.0) == pytest.approx(a.critical_length, rel=1e-14)
    assert a.tension(a.rest_length(0.0, 0.0), 0.0, 0.0) == 0.0
    # continuous as p_out -> p_in+ with p_in > 0: the rest length goes to the taut end
    assert a.rest_length(1e4, 1e4 + 1e-2) == pytest.approx(3 * L0_PAPER, rel=1e-10)
    # no root even at the taut end (it pushes at every length): fully extended
    assert a.tension(3 * L0_PAPER, 1e5, 1e5 + 1e-3) < 0
    assert a.rest_length(1e5, 1e5 + 1e-3) == pytest.approx(3 * L0_PAPER, rel=1e-15)


def test_rest_length_broadcasts_and_returns_float_for_scalars():
    a = paper_apam()
    rest = a.rest_length(np.zeros((3, 1)), np.linspace(1e3, 1e4, 4))
    assert rest.shape == (3, 4)
    assert isinstance(a.rest_length(0.0, 1e3), float)


# -- cells in series --------------------------------------------------------------------------


@settings(max_examples=30, deadline=None)
@given(
    radius=st.floats(1e-3, 1.0),
    ratio=st.floats(0.05, 1.99),
    cells=st.integers(2, 9),
    fraction=st.floats(0.0, 0.9999),
    p_in=st.floats(VACUUM_PA, 1e5),
    dp=st.floats(0.0, 1e5),
)
def test_cells_in_series_scale(radius, ratio, cells, fraction, p_in, dp):
    one = Apam(radius=radius, membrane_length=ratio * radius)
    many = Apam(radius=radius, membrane_length=ratio * radius, cells=cells)
    length = cells * fraction * one.membrane_length
    l = length / cells  # the module's cell length, exactly
    p_out = max(p_in, 0.0) + dp
    slope = slope_scale(radius, one.membrane_length)
    assert many.outer_volume(length) == pytest.approx(cells * one.outer_volume(l), rel=1e-12,
                                                      abs=1e-300)
    assert many.d_outer_volume(length) == pytest.approx(one.d_outer_volume(l), rel=1e-12,
                                                        abs=1e-14 * slope)
    assert many.d2_outer_volume(length) == pytest.approx(one.d2_outer_volume(l) / cells,
                                                         rel=1e-12)
    t_scale = abs(p_in) * one.area + (p_out - p_in) * abs(one.d_outer_volume(l)) + 1e-300
    assert many.tension(length, p_in, p_out) == pytest.approx(
        one.tension(l, p_in, p_out), rel=1e-12, abs=1e-13 * t_scale)
    assert many.stiffness(length, p_in, p_out) == pytest.approx(
        one.stiffness(l, p_in, p_out) / cells, rel=1e-12)
    assert many.critical_length == pytest.approx(cells * one.critical_length, rel=1e-14)
    assert many.contact_length == pytest.approx(cells * one.contact_length, rel=1e-15)
    assert many.max_length == pytest.approx(cells * one.max_length, rel=1e-15)


def test_cells_in_series_rest_length_scales():
    one, four = paper_apam(1), paper_apam(4)
    p_in = np.array([-5e4, -1e4, 0.0, 1e4, 3e4])
    p_out = np.array([3e4, 6e4, 2e4, 8e4, 3.1e4])
    np.testing.assert_allclose(four.rest_length(p_in, p_out), 4 * one.rest_length(p_in, p_out),
                               rtol=1e-13)


# -- concavity -------------------------------------------------------------------------------


@pytest.mark.parametrize(("R", "L0"), GEOMETRIES)
def test_outer_volume_is_concave(R, L0):
    a = Apam(radius=R, membrane_length=L0)
    lengths = L0 * np.concatenate([np.linspace(0, 1, 20001), 1 - np.geomspace(1e-4, 1e-15, 12)])
    lengths = np.unique(np.append(lengths, a.contact_length))
    assert np.all(np.diff(a.d_outer_volume(lengths)) < 0)
    assert np.all(a.d2_outer_volume(lengths) < 0)
    assert np.all(a.outer_volume(lengths) >= 0)


# -- the taut end (l -> L0) and beyond ---------------------------------------------------------


def test_taut_limit_is_the_exact_model_one_rounding_unit_short_of_L0():
    """Documented: at and above L0 the model is evaluated at 1 - l / L0 = 2**-53."""
    a = paper_apam()
    shortfall = 2.0**-53
    with mp.workdps(MP_DPS):
        theta = _mp_theta(1 - mp.mpf(shortfall), mp.mpf(1))
        v, d1, d2 = (float(x) for x in mp_arc_terms(theta, R_PAPER, L0_PAPER))
    assert a.outer_volume(L0_PAPER) == pytest.approx(v, rel=1e-12)
    assert a.d_outer_volume(L0_PAPER) == pytest.approx(d1, rel=1e-12)
    assert a.d2_outer_volume(L0_PAPER) == pytest.approx(d2, rel=1e-12)
    # near empty: the exact V_out there is ~ pi R L0^2 sqrt(6 * 2**-53) / 3, not 0
    assert 0 < a.outer_volume(L0_PAPER) < 1e-7 * a.outer_volume(a.critical_length)


@pytest.mark.parametrize("cells", [1, 2])
def test_at_and_above_membrane_length(cells):
    a = paper_apam(cells)
    full = cells * L0_PAPER
    at = (a.outer_volume(full), a.d_outer_volume(full), a.d2_outer_volume(full))
    assert all(math.isfinite(x) for x in at)
    for longer in [np.nextafter(full, 1), 1.001 * full, 2 * full, 1e3]:
        assert (a.outer_volume(longer), a.d_outer_volume(longer),
                a.d2_outer_volume(longer)) == at
    # the straight membrane: huge pull and stiffness for any p_out > p_in
    assert a.tension(full, 0.0, 1.0) > 1e4
    assert a.tension(full, 0.0, 1e3) > 1e7
    assert a.stiffness(full, 0.0, 1.0) > 1e20 / cells
    # tension and stiffness keep growing as l -> L0 (no regularisation in the model)
    near = full * (1 - np.geomspace(1e-2, 1e-15, 14))
    near = np.append(near, [np.nextafter(full, 0), full])
    tension = a.tension(near, 0.0, 1e3)
    assert np.all(np.diff(tension) >= 0) and np.all(np.diff(tension[:-2]) > 0)
    stiffness = a.stiffness(near, 0.0, 1e3)
    assert np.all(np.diff(stiffness) >= 0) and np.all(np.diff(stiffness[:-2]) > 0)


# -- no NaN, inf or floating-point warning; types and broadcasting -----------------------------


@pytest.mark.parametrize(("R", "L0"), GEOMETRIES)
@pytest.mark.parametrize("cells", [1, 4])
def test_finite_without_floating_point_warnings(R, L0, cells):
    a = Apam(radius=R, membrane_length=L0, cells=cells)
    full = cells * L0
    lengths = np.concatenate([np.geomspace(1e-6, full, 150),
                              [a.contact_length, a.critical_length, np.nextafter(full, 0), full]])
    lengths = np.sort(lengths)[:, None, None]
    p_in = np.concatenate([[VACUUM_PA], np.linspace(VACUUM_PA, 1e5, 24), [0.0]])[None, :, None]
    p_out = np.concatenate([[0.0], np.linspace(0, 1e5, 21)])[None, None, :]
    with warnings.catch_warnings(), np.errstate(all="raise"):
        warnings.simplefilter("error")
        results = {
            "outer_volume": a.outer_volume(lengths),
            "inner_volume": a.inner_volume(lengths),
            "d_outer_volume": a.d_outer_volume(lengths),
            "d2_outer_volume": a.d2_outer_volume(lengths),
            "tension": a.tension(lengths, p_in, p_out),
            "stiffness": a.stiffness(lengths, p_in, p_out),
            "rest_length": a.rest_length(p_in[0], p_out[0]),
        }
        tension = results["tension"]
        stiffness = np.broadcast_to(results["stiffness"], tension.shape)
        ok = stiffness > 0
        p_in_b, p_out_b = a.pressures_for(np.broadcast_to(lengths, tension.shape)[ok],
                                          tension[ok], stiffness[ok])
        results["pressures_for"] = np.stack([p_in_b, p_out_b])
        critical, contact = a.critical_length, a.contact_length
    for name, value in results.items():
        assert np.all(np.isfinite(value)), name
    assert results["tension"].shape == (lengths.shape[0], p_in.shape[1], p_out.shape[2])
    assert results["rest_length"].shape == (p_in.shape[1], p_out.shape[2])
    assert np.all(results["stiffness"] >= 0)
    assert np.all(results["inner_volume"] > 0)
    assert math.isfinite(critical) and math.isfinite(contact)


def test_scalar_in_python_float_out():
    a = paper_apam()
    for value in (a.outer_volume(0.02), a.inner_volume(0.02), a.d_outer_volume(0.02),
                  a.d2_outer_volume(0.02), a.tension(0.02, 0, 1e3), a.stiffness(0.02, 0, 1e3),
                  a.rest_length(0, 1e3), a.critical_length, a.contact_length,
                  a.outer_volume(np.float64(0.03)), a.outer_volume(0), a.area, a.max_length):
        assert type(value) is float
    assert a.outer_volume(0) == 0.0


def test_arrays_broadcast():
    a = paper_apam()
    lengths = np.linspace(0.005, 0.035, 5)[:, None]
    p_in, p_out = np.linspace(-5e4, 0, 3), np.full(3, 4e4)
    tension = a.tension(lengths, p_in, p_out)
    stiffness = a.stiffness(lengths, p_in, p_out)
    assert tension.shape == stiffness.shape == (5, 3)
    # element (i, j) is eq. 4 / 5 at lengths[i] and pressures j (both regimes)
    _, slope, curvature = reference_terms(lengths)
    scale = np.abs(p_in) * a.area + np.abs(p_in - p_out) * np.abs(slope)
    np.testing.assert_array_less(np.abs(tension - (-p_in * a.area + (p_in - p_out) * slope)),
                                 1e-14 * scale)
    np.testing.assert_allclose(stiffness, (p_in - p_out) * curvature, rtol=1e-14)
    assert a.outer_volume([0.01, 0.02]).shape == (2,)
    assert a.d_outer_volume(np.zeros((2, 3))).shape == (2, 3)


# -- validation ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"radius": 0.0254, "membrane_length": 0.0508}, "membrane_length"),  # = 2 R
        ({"radius": 0.0254, "membrane_length": 0.06}, "membrane_length"),
        ({"radius": 0.0, "membrane_length": 0.0381}, "radius"),
        ({"radius": -0.0254, "membrane_length": 0.0381}, "radius"),
        ({"radius": float("nan"), "membrane_length": 0.0381}, "radius"),
        ({"radius": float("inf"), "membrane_length": 0.0381}, "radius"),
        ({"radius": 0.0254, "membrane_length": 0.0}, "membrane_length"),
        ({"radius": 0.0254, "membrane_length": -0.01}, "membrane_length"),
        ({"radius": 0.0254, "membrane_length": float("nan")}, "membrane_length"),
        ({"radius": 0.0254, "membrane_length": 0.0381, "cells": 0}, "cells"),
        ({"radius": 0.0254, "membrane_length": 0.0381, "cells": -2}, "cells"),
        ({"radius": 0.0254, "membrane_length": 0.0381, "cells": 1.5}, "cells"),
        ({"radius": 0.0254, "membrane_length": 0.0381, "cells": True}, "cells"),
        ({"radius": "0.0254", "membrane_length": 0.0381}, "radius"),
    ],
)
def test_invalid_geometry_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        Apam(**kwargs)


def test_membrane_length_message_says_why():
    with pytest.raises(ValueError, match=r"membrane_length must be < 2 \* radius"):
        Apam(radius=0.0254, membrane_length=0.0508)
    # just inside the limit is a valid geometry
    Apam(radius=0.0254, membrane_length=np.nextafter(0.0508, 0))


def test_geometry_is_keyword_only_and_frozen():
    with pytest.raises(TypeError):
        Apam(0.0254, 0.0381)  # type: ignore[misc]
    a = paper_apam()
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.radius = 0.03  # type: ignore[misc]
    assert a.cells == 1
    assert Apam(radius=0.0254, membrane_length=0.0381, cells=np.int64(2)).contact_length == (
        pytest.approx(2 * a.contact_length, rel=1e-15))


@pytest.mark.parametrize(
    ("call", "field"),
    [
        (lambda a: a.outer_volume(-1e-9), "length"),
        (lambda a: a.outer_volume(np.nan), "length"),
        (lambda a: a.d_outer_volume([0.01, np.inf]), "length"),
        (lambda a: a.d2_outer_volume([0.01, -0.01]), "length"),
        (lambda a: a.tension(-0.01, 0.0, 1e3), "length"),
        (lambda a: a.tension(np.nan, 0.0, 1e3), "length"),
        (lambda a: a.stiffness(-0.01, 0.0, 1e3), "length"),
        (lambda a: a.tension(0.02, 0.0, -1.0), "p_out"),
        (lambda a: a.tension(0.02, 0.0, -1e-9), "p_out"),
        (lambda a: a.stiffness(0.02, 0.0, [1e3, -1.0]), "p_out"),
        (lambda a: a.rest_length(0.0, -1.0), "p_out"),
        (lambda a: a.tension(0.02, VACUUM_PA - 1, 1e3), "p_in"),
        (lambda a: a.stiffness(0.02, -2e5, 1e3), "p_in"),
        (lambda a: a.rest_length(-101325.5, 1e3), "p_in"),
        (lambda a: a.tension(0.02, np.nan, 1e3), "p_in"),
        (lambda a: a.tension(0.02, 0.0, np.inf), "p_out"),
    ],
)
def test_invalid_inputs_name_the_field(call, field):
    with pytest.raises(ValueError, match=field):
        call(paper_apam())


def test_limits_themselves_are_valid_inputs():
    a = paper_apam()
    assert VACUUM_PA == -101325.0
    assert math.isfinite(a.tension(0.0, VACUUM_PA, 0.0))
    assert a.outer_volume(0.0) == 0.0
    assert a.stiffness(0.02, VACUUM_PA, 0.0) > 0


# -- the series tables (theta < 1) ----------------------------------------------------------------

_TABLES = ("_F", "_G", "_B", "_B2", "_Q", "_D", "_arc_functions", "_arc_half_angle")
needs_tables = pytest.mark.skipif(not all(hasattr(actuator, n) for n in _TABLES),
                                  reason="the module no longer has its series tables")


def _module_shortfall(theta):
    """The module's 1 - sin(theta)/theta (its private helper has had two names)."""
    if hasattr(actuator, "_shortfall_and_slope"):
        return actuator._shortfall_and_slope(theta)[0]
    return actuator._shortfall(theta)


def _mp_reference(theta):
    """f, g, A, B, A2, B2, q, d of the module docstring, at 50 digits."""
    with mp.workdps(50):
        t = mp.mpf(theta)

        def g(u):
            return (6 * u * mp.cos(u) - 6 * mp.sin(u) + 2 * mp.sin(u) ** 3) / (3 * u**3)

        def b(u):
            return mp.diff(g, u) * u**2 / (u * mp.cos(u) - mp.sin(u))

        s, c = mp.sin(t), mp.cos(t)
        values = {
            "f": (t - s * c) / t**2,
            "g": g(t),
            "A": -2 * c / t,
            "B": b(t),
            "A2": 2 * (t * s + c) / (t * c - s),
            "B2": mp.diff(b, t) * t**2 / (t * c - s),
            "q": (s - t * c) / t**3,
            "d": 1 - s / t,
        }
        return {k: float(v) for k, v in values.items()}


# name -> (table, power of theta in front of the series in theta^2)
_SERIES = {"f": ("_F", 1), "g": ("_G", 2), "B": ("_B", 0), "B2": ("_B2", 0), "q": ("_Q", 0),
           "d": ("_D", 2)}


def _series(name, theta):
    table, power = _SERIES[name]
    coefficients = np.array(getattr(actuator, table))
    return theta**power * np.polynomial.polynomial.polyval(theta * theta, coefficients)


@needs_tables
@pytest.mark.parametrize("theta", [*np.geomspace(1e-4, 0.5, 6), 0.6, 0.75, 0.9, 0.99, 1.0])
def test_series_tables_match_mpmath(theta):
    ref = _mp_reference(theta)
    for name in _SERIES:
        assert _series(name, theta) == pytest.approx(ref[name], rel=1e-15), name


@needs_tables
def test_series_tables_match_numpy_closed_forms_at_moderate_theta():
    theta = np.linspace(0.6, 1.0, 41)
    s, c = np.sin(theta), np.cos(theta)
    closed = {
        "f": (theta - s * c) / theta**2,
        "g": (6 * theta * c - 6 * s + 2 * s**3) / (3 * theta**3),
        "q": (s - theta * c) / theta**3,
        "d": 1 - s / theta,
    }
    for name, value in closed.items():
        np.testing.assert_allclose(_series(name, theta), value, rtol=1e-13, err_msg=name)
    # dV/dl = (pi R L0 / 2) A + (pi L0^2 / 8) B implies B = g' theta^2 / (theta c - s);
    # check the B table against a 8th-order difference of the closed-form g
    def g(t):
        return (6 * t * np.cos(t) - 6 * np.sin(t) + 2 * np.sin(t) ** 3) / (3 * t**3)

    b = central_difference(g, theta, 1e-3, 1) * theta**2 / (theta * c - s)
    np.testing.assert_allclose(_series("B", theta), b, rtol=1e-10)


@needs_tables
def test_arc_functions_match_mpmath_on_both_branches():
    thetas = np.concatenate([np.geomspace(1e-6, 0.9, 8), [1 - 1e-15, 1.0, 1 + 1e-15],
                             np.linspace(1.05, np.pi / 2, 8)])
    values = actuator._arc_functions(thetas)
    for i, theta in enumerate(thetas):
        ref = _mp_reference(theta)
        for name in ("f", "g", "A", "B", "A2", "B2"):
            # the closed forms (theta >= 1) cancel a little: allow ~100 ulp there
            rel = 4e-16 * 4 if theta < 1 else 5e-14
            assert values[name][i] == pytest.approx(ref[name], rel=rel), (name, theta)
        assert _module_shortfall(np.array([theta]))[0] == pytest.approx(ref["d"], rel=2e-15)


@needs_tables
def test_arc_half_angle_inverts_the_shortfall():
    shortfall = np.concatenate([np.geomspace(2.0**-53, 1 - 2 / np.pi, 300), [1 - 2 / np.pi]])
    theta = actuator._arc_half_angle(shortfall)
    assert theta[-1] == pytest.approx(np.pi / 2, rel=1e-15)
    with mp.workdps(MP_DPS):
        for t, s in zip(theta, shortfall, strict=True):
            t = mp.mpf(t)
            # 1 - sin(theta)/theta at the returned theta, relative to the asked shortfall;
            # d(shortfall)/d(theta) * theta / shortfall <= 2, so this is ~ 2 ulp in theta
            assert float((1 - mp.sin(t) / t) / s - 1) == pytest.approx(0, abs=2e-15)
