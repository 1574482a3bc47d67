"""The actuator module's series tables (theta < 1) and arc functions against mpmath and
numpy's closed forms (module internals: skipped if the module no longer has them)."""

from __future__ import annotations

import mpmath as mp
import numpy as np
import pytest

from apam_gym.model import actuator
from tests.model.actuator_references import MP_DPS, central_difference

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
