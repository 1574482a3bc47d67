"""The APAM's tension and stiffness (paper eqs. 4, 5) against independent references, and
cells in series."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apam_gym.model.actuator import VACUUM_PA, Apam
from tests.model.actuator_references import (
    L0_PAPER,
    R_PAPER,
    central_difference,
    eq9_slope,
    eq16_curvature,
    paper_apam,
    reference_terms,
    slope_scale,
)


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
