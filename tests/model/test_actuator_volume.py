"""The APAM's outer volume (paper eq. 7) and its derivatives against independent
references (actuator_references.py): the paper's contact-regime closed forms (eqs. 8, 9,
16), scipy quadrature, mpmath and 8th-order differences; continuity at the contact
boundary, concavity, and the taut end (l -> L0) and beyond."""

from __future__ import annotations

import math

import mpmath as mp
import numpy as np
import pytest
from scipy import integrate

from apam_gym.model.actuator import Apam
from tests.model.actuator_references import (
    EPS,
    GEOMETRIES,
    L0_PAPER,
    MP_DPS,
    R_PAPER,
    central_difference,
    eq8_outer_volume,
    eq9_slope,
    eq16_curvature,
    mp_arc_terms,
    mp_theta,
    paper_apam,
    reference_terms,
    scipy_theta,
    slope_scale,
)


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


def mp_outer_volume(l, R, L0):
    """Eq. 7 by mpmath quadrature: pi R^2 l - 2 int_0^{l/2} pi (c - sqrt(r^2 - x^2))^2 dx,
    integrated in u with x = r sin(u) (smooth, where x has a square-root end point)."""
    l, R, L0 = mp.mpf(l), mp.mpf(R), mp.mpf(L0)
    if l <= 2 * L0 / mp.pi:
        r = l / 2
        c = R - (L0 - l * mp.pi / 2) / 2
    else:
        theta = mp_theta(l, L0)
        r = L0 / (2 * theta)
        c = R + mp.sqrt(r**2 - (l / 2) ** 2)
    top = mp.asin(l / (2 * r))
    inner = 2 * mp.quad(lambda u: mp.pi * (c - r * mp.cos(u)) ** 2 * r * mp.cos(u), [0, top],
                        method="gauss-legendre")
    return mp.pi * R**2 * l - inner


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
            t = mp_theta(mp.mpf(l), mp.mpf(L0)) if l < L0 else t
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


@pytest.mark.parametrize(("R", "L0"), GEOMETRIES)
def test_outer_volume_is_concave(R, L0):
    a = Apam(radius=R, membrane_length=L0)
    lengths = L0 * np.concatenate([np.linspace(0, 1, 20001), 1 - np.geomspace(1e-4, 1e-15, 12)])
    lengths = np.unique(np.append(lengths, a.contact_length))
    assert np.all(np.diff(a.d_outer_volume(lengths)) < 0)
    assert np.all(a.d2_outer_volume(lengths) < 0)
    assert np.all(a.outer_volume(lengths) >= 0)


def test_taut_limit_is_the_exact_model_one_rounding_unit_short_of_L0():
    """Documented: at and above L0 the model is evaluated at 1 - l / L0 = 2**-53."""
    a = paper_apam()
    shortfall = 2.0**-53
    with mp.workdps(MP_DPS):
        theta = mp_theta(1 - mp.mpf(shortfall), mp.mpf(1))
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
