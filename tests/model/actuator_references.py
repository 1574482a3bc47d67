"""Independent references for the tests of the analytic APAM model
(`apam_gym.model.actuator.Apam`, tests/model/test_actuator_*.py).

Every expected value there is computed independently of the module: the paper's closed
forms (eqs. 8, 9, 16) typed in from the paper, the paper's volume integral (eq. 7)
evaluated with scipy and with mpmath at 30-40 digits, derivatives of that integral by
mpmath's high-precision differentiation and by 8th-order finite differences, and the
paper's numbers for R = 2.54 cm, L0 = 3.81 cm (Figs. 5-6).
"""

from __future__ import annotations

import mpmath as mp
import numpy as np
from scipy import optimize

from apam_gym.model.actuator import Apam

R_PAPER = 0.0254  # m, paper section III
L0_PAPER = 0.0381  # m
EPS = np.finfo(float).eps
MP_DPS = 40

# (radius, membrane_length): the paper's, a short membrane, one close to the L0 < 2R
# limit and a unit geometry (not SI-sized, so no accidental scale dependence hides).
GEOMETRIES = [(R_PAPER, L0_PAPER), (0.05, 0.01), (0.01, 0.0199), (1.0, 1.0)]


def paper_apam(cells: int = 1) -> Apam:
    return Apam(radius=R_PAPER, membrane_length=L0_PAPER, cells=cells)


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


def mp_theta(l, L0):
    """Half angle theta with L0 sin(theta)/theta = l, at the current mpmath precision."""
    shortfall = 1 - l / L0
    guess = mp.sqrt(6 * shortfall) if shortfall < 1e-3 else scipy_theta(float(l), float(L0))
    return mp.findroot(lambda t: mp.sin(t) / t - l / L0, guess)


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
                theta = mp_theta(mp.mpf(l), mp.mpf(L0))
                terms = tuple(float(x) for x in mp_arc_terms(theta, R, L0))
        out[(slice(None), *index)] = terms[0] * cells, terms[1], terms[2] / cells
    return out
