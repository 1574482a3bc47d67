"""The paper's numbers for R = 2.54 cm, L0 = 3.81 cm (Figs. 5-6): the contact boundary
(2.43 cm), the critical length (2.64 cm) and the constant-length contours."""

from __future__ import annotations

import mpmath as mp
import numpy as np
import pytest

from apam_gym.model.actuator import VACUUM_PA, Apam
from tests.model.actuator_references import (
    GEOMETRIES,
    L0_PAPER,
    MP_DPS,
    R_PAPER,
    mp_arc_volume_of_theta,
    paper_apam,
    slope_scale,
)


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
