"""The APAM's inverses: ``pressures_for`` (the exact inverse of tension and stiffness) and
the rest length."""

from __future__ import annotations

import numpy as np
import pytest

from apam_gym.model.actuator import VACUUM_PA
from tests.model.actuator_references import EPS, L0_PAPER, R_PAPER, paper_apam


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
