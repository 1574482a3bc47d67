"""Higher-fidelity membrane model: the paper's boundary value problem (eq. 6), solved with scipy.

Pure physics (numpy + scipy). The analytic model in ``apam_gym.model.actuator`` assumes that
the inner membrane of a cell is a circular arc; the paper (section III-B) derives the true
shape as the curve of fixed length ``L0`` through the disk edges that extremises the
revolved (inner-chamber) volume:

    y''(x) = 2 pi y (1 + y'^2)^(3/2) / lambda,   y'(0) = 0,   y(l/2) = R,
    integral_0^(l/2) sqrt(1 + y'^2) dx = L0 / 2                                  (eq. 6)

with ``x`` along the axis from the middle of the cell, ``y`` the distance from the axis
and ``lambda`` the Lagrange multiplier of the length constraint (m^2; times the pressure
difference it is the membrane's total tension force ``2 pi y N``, with ``N`` the tension
per unit circumference, constant along a membrane without hoop stress). Eq. 6 says that
the curvature of the membrane is ``2 pi y / lambda``: unlike the arc's, it grows towards
the disks.

Formulation. The curve is parametrised by its arc length ``s`` with the tangent angle
``phi`` (``x' = cos phi``, ``y' = sin phi``, ``phi' = 2 pi y / lambda``), so a vertical
tangent is harmless, and the outer volume is carried as an extra state. The states are
scaled so that the problem stays well conditioned up to the taut membrane: angles by the
arc's half angle ``theta``, the sag ``R - y`` by ``theta L0 / 2`` and the horizontal
shortfall ``s - x`` by ``1 - l / L0``. ``solve_membrane`` starts
``scipy.integrate.solve_bvp`` from the circular arc of the analytic model and checks
that the result is the admissible volume-minimising extremal (membrane tension
``lambda > 0``, ``0 < y <= R``, ``0 <= phi <= pi/2``, inner volume not above the arc's).

Disk contact. The circular arc reaches the disks with a vertical tangent at
``l = 2 L0 / pi``; the BVP curve, whose curvature grows towards the disks, already does so
at a longer cell length ``l_c`` (2.633 cm for the paper's R = 2.54 cm, L0 = 3.81 cm, against
2 L0 / pi = 2.43 cm). Below ``l_c`` the solution of eq. 6 with ``y(l/2) = R`` would pass
through the disks, which is not admissible: as in the paper's contact regime, the surplus
membrane lies flat on the disks, and the free part of the curve meets the disk
tangentially (``phi = pi/2``) at an unknown height ``y_c < R`` (the free length is then a
second unknown parameter). This is the same obstacle problem the arc model solves with a
half circle for ``l <= 2 L0 / pi``, so ``solve_membrane`` covers the whole stroke
``0 < l < L0``.

Exact slope. By the envelope theorem the derivative of the minimal outer volume with
respect to the cell length is a boundary term of the solution:

    dV_out/dl = pi (R^2 - y_c^2) - lambda cos(phi_end)

(the first term vanishes without contact, the second with it). At the contact onset both
vanish: ``l_c`` is also the BVP's critical length (maximum outer volume), which the arc
model puts at 2.643 cm. The identity is checked against finite differences in the tests.

Tabulation. ``MembraneApam`` is an ``apam_gym.model.actuator.Apam`` whose volume
terms come from the BVP: per geometry it solves the BVP once at ``samples`` cell lengths,
tabulates the small correction ``delta(l) = V_out_bvp(l) - V_out_arc(l)`` and its exact
slope, and interpolates it with C2 quintic Hermite polynomials on three pieces whose ends
are the kinks of the two models (``0``, ``2 L0 / pi``, ``l_c``, ``L0``); on the last piece
the variable is ``u = sqrt(1 - l / L0)``, in which ``delta`` is smooth (``delta ~ u^3``;
near ``l = 0``, ``delta ~ l^4``). The exact arc terms plus the correction give the volume
and its first two derivatives (tabulation error below 1e-10 of the inner volume with
the default 48 samples).

The arc against the BVP, paper geometry: the arc overestimates the inner volume by at most
0.434 % (at l = 2.444 cm, just above 2 L0 / pi; 0.299 % of the outer volume, at 2.486 cm);
the paper's "< 0.3 %" holds for the inner volume only for l > 2.673 cm, and for the outer
volume over the whole free-arc regime.

``python -m apam_gym.reports.membrane_report`` prints the error of the arc model against the BVP
and the run time of the three models.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.integrate import cumulative_trapezoid, solve_bvp
from scipy.interpolate import BPoly, make_interp_spline

from apam_gym.model.actuator import Apam

__all__ = [
    "MembraneApam",
    "MembraneShape",
    "MembraneSolveError",
    "contact_onset",
    "solve_membrane",
]

_TOL = 1e-10
"""Default collocation tolerance of solve_bvp (relative residual)."""
_BC_TOL = 1e-12
"""Absolute tolerance of the (scaled, order-one) boundary conditions."""
_MAX_NODES = 100_000
_GUESS_NODES = 101


_TAUT_SHORTFALL = 2.0**-53
"""1 - l / L0 at the taut limit, as in the analytic model (module docstring of actuator)."""


def _shortfall(theta: np.ndarray) -> np.ndarray:
    """1 - sin(theta) / theta without cancellation (series below theta = 0.5)."""
    theta = np.asarray(theta, dtype=float)
    t2 = theta * theta
    series, term = np.zeros_like(theta), np.ones_like(theta)
    for k in range(1, 12):  # sum_k (-1)^(k+1) theta^(2k) / (2k+1)!, 11 terms: < 1e-17 rel.
        term = term * t2 / ((2 * k) * (2 * k + 1))
        series = series + (term if k % 2 else -term)
    closed = 1 - np.sin(np.maximum(theta, 0.5)) / np.maximum(theta, 0.5)
    return np.where(theta < 0.5, series, closed)


def _half_angle(shortfall: float) -> float:
    """The arc's half angle theta in (0, pi/2]: 1 - sin(theta)/theta = shortfall."""
    theta = np.sqrt(6 * shortfall) if shortfall < 0.05 else 2.0  # Newton start
    theta = min(theta, np.pi / 2)
    for _ in range(60):
        slope = (np.sin(theta) - theta * np.cos(theta)) / theta**2 if theta > 1e-4 else theta / 3
        step = (float(_shortfall(np.array(theta))) - shortfall) / slope
        theta = float(np.clip(theta - step, theta / 2, np.pi / 2))
        if abs(step) <= 1e-16 * theta:
            break
    return theta


class MembraneSolveError(ValueError):
    """The membrane BVP did not converge, or converged to an inadmissible curve."""


@dataclass(frozen=True, eq=False)
class MembraneShape:
    """One cell's membrane from ``solve_membrane`` (SI units).

    ``x``, ``y`` and ``s`` sample the half profile from the middle of the cell (``x = 0``)
    to the disk edge ``(l/2, R)``: axial position, distance from the axis and arc length
    (``s[-1] = L0 / 2``). In contact the last points lie on the disk face, ``x = l/2``,
    from ``contact_height`` up to ``R``.
    """

    cell_length: float
    """Cell length l (m)."""
    radius: float
    """Disk radius R (m)."""
    membrane_length: float
    """Membrane length L0 (m)."""
    x: np.ndarray
    y: np.ndarray
    s: np.ndarray
    multiplier: float
    """lambda of eq. 6 (m^2), > 0: the curvature of the free membrane is 2 pi y / lambda."""
    end_angle: float
    """Tangent angle phi (rad, from the axis) where the free membrane meets the disk."""
    contact_height: float
    """y where the free membrane meets the disk (m): R without contact, < R in contact."""
    inner_volume: float
    """Inner-chamber volume of the cell, 2 int_0^(l/2) pi y^2 dx (m^3)."""
    outer_volume: float
    """Outer-chamber volume of the cell, pi R^2 l - inner_volume (m^3)."""
    d_outer_volume: float
    """dV_out/dl (m^2), exact: pi (R^2 - contact_height^2) - multiplier cos(end_angle)."""
    converged: bool
    """solve_bvp converged and every admissibility check passed (else an error is raised)."""
    nodes: int
    """Mesh nodes of the final solve_bvp collocation mesh."""
    max_residual: float
    """Largest relative collocation residual of solve_bvp (compare with its tol)."""
    message: str
    """solve_bvp's termination message."""

    @property
    def in_contact(self) -> bool:
        """True if part of the membrane lies flat on the disks."""
        return self.contact_height < self.radius


# -- the boundary value problems ------------------------------------------------------------
# Units: lengths in a = L0 / 2 (so the half membrane has length 1), rho = R / a > 1,
# ell = l / L0 (the free end is at X = ell), t in [0, 1] the scaled arc length.
#
# Free form (no contact), scales theta (the arc's half angle) and d = 1 - ell:
#   phi = theta P,  Y = rho - theta H,  t - X = d D,  V_out(half) = a^3 theta W,
#   P' = M (rho - theta H)        (M = m / theta, m = 2 pi a^2 / lambda)
#   H' = -sin(phi) / theta
#   D' = 2 sin(phi / 2)^2 / d
#   W' = pi H (2 rho - theta H) cos(phi)
#   P(0) = D(0) = W(0) = 0,  H(1) = 0,  and D(1) = 1 (given ell) or P(1) = 1 with
#   theta = pi / 2 (the contact onset, ell_c = 1 - d D(1)).
#
# Contact form, free length sigma = S ell (unknown), scale ell; the flat part on the disk
# has length 1 - sigma, so the free end is at Y_c = rho - 1 + S ell:
#   X = ell Xh,  Y = Y_c - ell G,  V_out(half) = a^3 ell W,  N = ell m,
#   Xh' = S cos(phi),  G' = -S sin(phi),  phi' = S N Y,  W' = S pi (rho^2 - Y^2) cos(phi)
#   Xh(0) = phi(0) = W(0) = 0,  Xh(1) = 1,  phi(1) = pi / 2,  G(1) = 0.


def _free_system(rho: float, theta: float, d: float) -> tuple[Callable, Callable]:
    def fun(t: np.ndarray, z: np.ndarray, p: np.ndarray) -> np.ndarray:
        P, H, _, _ = z
        phi = theta * P
        return np.vstack([
            p[0] * (rho - theta * H),
            -np.sin(phi) / theta,
            2 * np.sin(phi / 2) ** 2 / d,
            np.pi * H * (2 * rho - theta * H) * np.cos(phi),
        ])

    def jac(t: np.ndarray, z: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        P, H, _, _ = z
        phi = theta * P
        s, c = np.sin(phi), np.cos(phi)
        dz = np.zeros((4, 4, t.size))
        dz[0, 1] = -p[0] * theta
        dz[1, 0] = -c
        dz[2, 0] = theta * s / d
        dz[3, 0] = -np.pi * H * (2 * rho - theta * H) * s * theta
        dz[3, 1] = 2 * np.pi * (rho - theta * H) * c
        dp = np.zeros((4, 1, t.size))
        dp[0, 0] = rho - theta * H
        return dz, dp

    return fun, jac


def _contact_system(rho: float, ell: float) -> tuple[Callable, Callable]:
    def fun(t: np.ndarray, z: np.ndarray, p: np.ndarray) -> np.ndarray:
        _, G, phi, _ = z
        N, S = p
        Y = rho - 1 + S * ell - ell * G
        c = np.cos(phi)
        return np.vstack([S * c, -S * np.sin(phi), S * N * Y, S * np.pi * (rho**2 - Y**2) * c])

    def jac(t: np.ndarray, z: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        _, G, phi, _ = z
        N, S = p
        Y = rho - 1 + S * ell - ell * G
        s, c = np.sin(phi), np.cos(phi)
        dz = np.zeros((4, 4, t.size))
        dz[0, 2] = -S * s
        dz[1, 2] = -S * c
        dz[2, 1] = -S * N * ell
        dz[3, 1] = 2 * S * np.pi * ell * Y * c
        dz[3, 2] = -S * np.pi * (rho**2 - Y**2) * s
        dp = np.zeros((4, 2, t.size))
        dp[0, 1] = c
        dp[1, 1] = -s
        dp[2, 0] = S * Y
        dp[2, 1] = N * Y + S * N * ell
        dp[3, 1] = np.pi * (rho**2 - Y**2) * c - 2 * S * np.pi * ell * Y * c
        return dz, dp

    return fun, jac


def _bc(rows: Sequence[tuple[str, int, float]], n_params: int) -> tuple[Callable, Callable]:
    """Boundary conditions z_end[index] = value, end in {'a', 'b'}, and their Jacobian."""

    def bc(za: np.ndarray, zb: np.ndarray, p: np.ndarray) -> np.ndarray:
        return np.array([(za if end == "a" else zb)[i] - v for end, i, v in rows])

    def bc_jac(za: np.ndarray, zb: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, ...]:
        dza, dzb = np.zeros((len(rows), 4)), np.zeros((len(rows), 4))
        for k, (end, i, _) in enumerate(rows):
            (dza if end == "a" else dzb)[k, i] = 1.0
        return dza, dzb, np.zeros((len(rows), n_params))

    return bc, bc_jac


def _free_guess(rho: float, theta: float, d: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The circular arc of half angle theta in the scaled free-form states."""
    t = np.linspace(0.0, 1.0, _GUESS_NODES)
    P = t
    # H = (cos(theta t) - cos(theta)) / theta^2, written without cancellation.
    H = 2 * np.sin(theta * (1 + t) / 2) * np.sin(theta * (1 - t) / 2) / theta**2
    D = t * _shortfall(np.maximum(theta * t, 1e-300)) / d
    W = cumulative_trapezoid(np.pi * H * (2 * rho - theta * H) * np.cos(theta * t), t, initial=0)
    # Arc: phi' = theta = m Y with Y ~ its mean, so M = m / theta = 1 / mean(Y).
    M = 1.0 / np.mean(rho - theta * H)
    return t, np.vstack([P, H, D, W]), np.array([M])


def _contact_guess(rho: float, ell: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A quarter circle of radius l / 2 ending on the disk, in the contact-form states."""
    t = np.linspace(0.0, 1.0, _GUESS_NODES)
    S = min(np.pi / 2, 0.999 / ell)
    phi = np.pi / 2 * t
    Xh, G = np.sin(phi), np.cos(phi)
    Y = rho - 1 + S * ell - ell * G
    W = cumulative_trapezoid(S * np.pi * (rho**2 - Y**2) * np.cos(phi), t, initial=0)
    N = np.pi / (2 * S * np.mean(Y))
    return t, np.vstack([Xh, G, phi, W]), np.array([N, S])


def _run(fun: Callable, jac: Callable, bc: tuple[Callable, Callable], guess: tuple,
         tol: float, what: str) -> Any:
    t, z, p = guess
    with np.errstate(all="ignore"):
        sol = solve_bvp(fun, bc[0], t, z, p=p, fun_jac=jac, bc_jac=bc[1], tol=tol,
                        bc_tol=_BC_TOL, max_nodes=_MAX_NODES)
    if sol.status != 0:
        raise MembraneSolveError(f"solve_bvp did not converge for {what}: {sol.message} "
                                 f"(status {sol.status}, {sol.x.size} nodes)")
    if not (np.all(np.isfinite(sol.y)) and np.all(np.isfinite(sol.p))):
        raise MembraneSolveError(f"solve_bvp returned non-finite values for {what}")
    return sol


def _validate_geometry(radius: float, membrane_length: float) -> None:
    Apam(radius=radius, membrane_length=membrane_length)  # raises ValueError with the reason


@functools.lru_cache(maxsize=64)
def _onset(radius: float, membrane_length: float) -> tuple[float, Any]:
    """(l_c, solution) of the free BVP that meets the disks with a vertical tangent."""
    rho = 2 * radius / membrane_length
    theta, d = np.pi / 2, 1 - 2 / np.pi
    fun, jac = _free_system(rho, theta, d)
    bc = _bc([("a", 0, 0.0), ("a", 2, 0.0), ("a", 3, 0.0), ("b", 0, 1.0), ("b", 1, 0.0)], 1)
    sol = _run(fun, jac, bc, _free_guess(rho, theta, d), _TOL, "the contact onset")
    return float(membrane_length * (1 - d * sol.y[2, -1])), sol


def contact_onset(*, radius: float, membrane_length: float) -> float:
    """Cell length l_c (m) below which the BVP membrane lies on the disks.

    It is where the free BVP curve meets the disks with a vertical tangent; by the slope
    identity of the module docstring it is also the BVP's critical length (maximum outer
    volume). For the circular arc the contact starts at 2 L0 / pi, shorter.
    """
    _validate_geometry(radius, membrane_length)
    return _onset(float(radius), float(membrane_length))[0]


@dataclass(frozen=True)
class _Solution:
    """A checked BVP solution in physical terms, and the raw solve_bvp result."""

    contact: bool
    sol: Any
    theta: float  # free form: the scales theta and d
    d: float
    multiplier: float
    end_angle: float
    contact_height: float
    outer_volume: float
    d_outer_volume: float

    def profile(self, R: float, L0: float, l: float, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """x, y, s, phi of the free part at scaled arc lengths t in [0, 1]."""
        a, rho, ell = L0 / 2, 2 * R / L0, l / L0
        if not self.contact:
            P, H, D, _ = self.sol.sol(t)
            return (a * (t - self.d * D), a * (rho - self.theta * H), a * t, self.theta * P)
        _, S = self.sol.p
        Xh, G, phi, _ = self.sol.sol(t)
        Yc = rho - 1 + S * ell
        return a * ell * Xh, a * (Yc - ell * G), a * S * ell * t, phi


def _solve(R: float, L0: float, l: float, tol: float, guess: _Solution | None = None
           ) -> _Solution:
    """Solve and check the BVP at cell length 0 < l < L0; guess: a neighbour's solution."""
    a, rho, ell = L0 / 2, 2 * R / L0, l / L0
    what = f"cell_length = {l!r} m (R = {R!r} m, L0 = {L0!r} m)"
    onset, _ = _onset(R, L0)
    contact = l < onset
    if guess is not None and guess.contact == contact:
        start = (guess.sol.x, guess.sol.y, guess.sol.p)
    else:
        start = None
    if not contact:
        d = (L0 - l) / L0
        theta = _half_angle(d)
        fun, jac = _free_system(rho, theta, d)
        bc = _bc([("a", 0, 0.0), ("a", 2, 0.0), ("a", 3, 0.0), ("b", 2, 1.0), ("b", 1, 0.0)], 1)
        sol = _run(fun, jac, bc, start or _free_guess(rho, theta, d), tol, what)
        m = theta * sol.p[0]
        outer = 2 * a**3 * theta * sol.y[3, -1]
        contact_y, end_angle = R, theta * sol.y[0, -1]
        phi, y = theta * sol.y[0], a * (rho - theta * sol.y[1])
        free_length = 1.0
    else:
        theta, d = np.pi / 2, 1 - 2 / np.pi
        fun, jac = _contact_system(rho, ell)
        bc = _bc([("a", 0, 0.0), ("a", 2, 0.0), ("a", 3, 0.0), ("b", 0, 1.0),
                  ("b", 2, np.pi / 2), ("b", 1, 0.0)], 2)
        sol = _run(fun, jac, bc, start or _contact_guess(rho, ell), tol, what)
        N, S = sol.p
        m = N / ell
        outer = 2 * a**3 * ell * sol.y[3, -1]
        contact_y, end_angle = a * (rho - 1 + S * ell), float(sol.y[2, -1])
        phi, y = sol.y[2], a * (rho - 1 + S * ell - ell * sol.y[1])
        free_length = S * ell
    lam = 2 * np.pi * a**2 / m
    slope = np.pi * (R**2 - contact_y**2) - lam * np.cos(end_angle)
    failures = []
    if not lam > 0:
        failures.append(f"multiplier lambda = {lam!r} m^2 is not > 0 (not the inner extremal)")
    if not free_length <= 1 + 1e-12:
        failures.append(f"the free membrane is longer than L0 / 2 (by {free_length - 1!r} L0/2)")
    if not (np.min(y) > 0 and np.max(y) <= R * (1 + 1e-12)):
        failures.append(f"y leaves (0, R]: min {np.min(y)!r}, max {np.max(y)!r} m")
    if not (np.min(phi) >= -1e-9 and np.max(phi) <= np.pi / 2 + 1e-9
            and np.all(np.diff(phi) >= -1e-12)):
        failures.append("the tangent angle is not increasing within [0, pi/2] (the curve "
                        "folds back or passes through the disk)")
    arc_outer = float(Apam(radius=R, membrane_length=L0).outer_volume(l))
    if outer < arc_outer - 1e-9 * np.pi * R**2 * l:
        failures.append(f"inner volume {np.pi * R**2 * l - outer!r} m^3 exceeds the circular "
                        f"arc's {np.pi * R**2 * l - arc_outer!r}: not the volume minimiser")
    if failures:
        raise MembraneSolveError(f"{what}: " + "; ".join(failures))
    return _Solution(contact=contact, sol=sol, theta=theta, d=d, multiplier=float(lam),
                     end_angle=float(end_angle), contact_height=float(contact_y),
                     outer_volume=float(outer), d_outer_volume=float(slope))


def solve_membrane(*, radius: float, membrane_length: float, cell_length: float,
                   tol: float = _TOL, points: int = 401) -> MembraneShape:
    """Solve eq. 6 (with disk contact where it occurs) for one cell of length l (SI units).

    ``cell_length`` must be in the open range ``(0, membrane_length)``: the free-arc
    regime ``(2 L0 / pi, L0)`` of the analytic model and its contact regime alike (see the
    module docstring: below ``contact_onset(...)`` part of the membrane lies on the
    disks). ``tol`` is solve_bvp's relative residual tolerance; ``points`` the number of
    samples of the free part of the returned profile (the part on the disk gets
    ``points // 8`` more). Raises ``MembraneSolveError`` (a ValueError) if solve_bvp
    does not converge or the result is not the admissible volume minimiser.
    """
    _validate_geometry(radius, membrane_length)
    R, L0 = float(radius), float(membrane_length)
    if isinstance(cell_length, bool) or not isinstance(cell_length, (int, float, np.floating,
                                                                     np.integer)):
        raise ValueError(f"cell_length must be a number in (0, {L0!r}) m, got {cell_length!r}")
    l = float(cell_length)
    if not (np.isfinite(l) and 0 < l < L0):
        raise ValueError(f"cell_length must be in the open range (0, membrane_length = {L0!r})"
                         f" m, got {cell_length!r}")
    if isinstance(points, bool) or not (isinstance(points, (int, np.integer)) and points >= 3):
        raise ValueError(f"points must be an integer >= 3, got {points!r}")
    if not (isinstance(tol, float) and 1e-14 <= tol < 1e-2):
        raise ValueError(f"tol must be a float in [1e-14, 1e-2), got {tol!r}")
    solution = _solve(R, L0, l, tol)
    x, y, s, _ = solution.profile(R, L0, l, np.linspace(0.0, 1.0, points))
    if solution.contact:
        flat = np.linspace(0.0, 1.0, max(points // 8, 3))[1:]
        yc = solution.contact_height
        x = np.concatenate([x, np.full(flat.size, l / 2)])
        y = np.concatenate([y, yc + (R - yc) * flat])
        s = np.concatenate([s, s[-1] + (L0 / 2 - s[-1]) * flat])
    arrays = []
    for values in (x, y, s):
        values = np.array(values, dtype=float)
        values.setflags(write=False)
        arrays.append(values)
    sol = solution.sol
    return MembraneShape(
        cell_length=l, radius=R, membrane_length=L0, x=arrays[0], y=arrays[1], s=arrays[2],
        multiplier=solution.multiplier, end_angle=solution.end_angle,
        contact_height=solution.contact_height,
        inner_volume=float(np.pi * R**2 * l - solution.outer_volume),
        outer_volume=solution.outer_volume, d_outer_volume=solution.d_outer_volume,
        converged=True, nodes=int(sol.x.size), max_residual=float(np.max(sol.rms_residuals)),
        message=str(sol.message),
    )


# -- the tabulated model --------------------------------------------------------------------
DEFAULT_SAMPLES = 48
MIN_SAMPLES = 16
_SHARES = (0.45, 0.2)  # of the samples on pieces 1 and 2 (the rest on piece 3)


def _lobatto(n: int) -> np.ndarray:
    """n + 1 Chebyshev-Lobatto points on [0, 1] (clustered at both ends)."""
    return 0.5 - 0.5 * np.cos(np.pi * np.arange(n + 1) / n)


@dataclass(frozen=True, eq=False)
class _Table:
    """The correction delta = V_out_bvp - V_out_arc of one cell on three pieces.

    Piece 1, ``0 <= l <= 2 L0 / pi`` and piece 2, ``2 L0 / pi <= l <= l_c``, in the
    variable l; piece 3, ``l_c <= l < L0``, in ``u = sqrt(1 - l / L0)``. Each piece is a
    C2 quintic Hermite interpolant (scipy BPoly) through the exact correction and its
    exact slope at the nodes; its second derivative at the nodes comes from a quintic
    spline through the slopes. At l = 0 and u = 0 the correction, slope and second
    derivative are exactly 0 (delta ~ l^4 and delta ~ u^3 there).
    """

    arc_contact: float  # 2 L0 / pi
    onset: float  # l_c
    onset_u: float
    pieces: tuple[BPoly, BPoly, BPoly]
    lengths: np.ndarray  # cell lengths where the BVP was solved, ascending
    build_seconds: float


def _hermite(x: np.ndarray, value: np.ndarray, slope: np.ndarray,
             zero_first: bool) -> BPoly:
    curvature = make_interp_spline(x, slope, k=5)(x, 1)
    if zero_first:
        curvature[0] = 0.0
    return BPoly.from_derivatives(x, np.column_stack([value, slope, curvature]))


def _build_table(radius: float, membrane_length: float, samples: int) -> _Table:
    start = time.perf_counter()
    R, L0 = radius, membrane_length
    arc = Apam(radius=R, membrane_length=L0)
    l1 = 2 * L0 / np.pi
    onset, _ = _onset(R, L0)
    uc = np.sqrt((L0 - onset) / L0)
    n1 = max(5, round(_SHARES[0] * samples))  # >= 6 nodes a piece for the quintic spline
    n2 = max(5, round(_SHARES[1] * samples))
    n3 = samples - n1 - n2 + 1
    x1 = l1 * _lobatto(n1)  # node 0 is l = 0, not solved
    x2 = l1 + (onset - l1) * _lobatto(n2)
    x2[-1] = onset
    u3 = uc * _lobatto(n3)  # node 0 is u = 0 (taut), not solved; u3[-1] is l_c
    l3 = L0 * (1 - u3**2)
    l3[-1] = onset
    lengths = np.unique(np.concatenate([x1[1:], x2, l3[1:]]))
    assert lengths.size == samples
    delta, delta_slope = {}, {}
    guess = None
    for l in lengths:
        try:
            solution = _solve(R, L0, float(l), _TOL, guess)
        except MembraneSolveError:
            solution = _solve(R, L0, float(l), _TOL)
        guess = solution
        v, dv = arc._cell_terms(np.array(l), 1)
        delta[l] = solution.outer_volume - float(v)
        delta_slope[l] = solution.d_outer_volume - float(dv)

    def data(nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (np.array([delta.get(n, 0.0) for n in nodes]),
                np.array([delta_slope.get(n, 0.0) for n in nodes]))

    d1, s1 = data(x1)
    d2, s2 = data(x2)
    d3, s3 = data(l3)
    pieces = (
        _hermite(x1, d1, s1, zero_first=True),
        _hermite(x2, d2, s2, zero_first=False),
        _hermite(u3, d3, s3 * (-2 * L0 * u3), zero_first=True),  # d/du = d/dl * dl/du
    )
    lengths.setflags(write=False)
    return _Table(arc_contact=l1, onset=onset, onset_u=float(uc), pieces=pieces,
                  lengths=lengths, build_seconds=time.perf_counter() - start)


_table = functools.lru_cache(maxsize=16)(_build_table)


@dataclass(frozen=True)
class MembraneApam(Apam):
    """An ``apam_gym.model.actuator.Apam`` whose chamber volumes come from the membrane BVP.

    Same keyword arguments as ``Apam`` plus ``samples`` (integer >= 16, default 48): the
    number of BVP solutions tabulated per geometry (cached per ``(radius,
    membrane_length, samples)``; the first use of a geometry costs one to a few seconds).
    All public methods of ``Apam`` work unchanged on top of the BVP volumes:

    * ``outer_volume``, its derivatives, ``tension``, ``stiffness``, ``pressures_for`` use
      the exact arc terms plus the tabulated correction (see the module docstring) over the
      whole stroke, the contact regime included (the BVP minimiser there differs from the
      arc's half circle as well; keeping the arc there would make the volume jump at
      2 L0 / pi);
    * ``rest_length`` and ``critical_length`` solve for the BVP model's slope (bisection);
    * ``contact_length`` is where the BVP membrane starts to lie on the disks,
      ``cells * l_c``; it equals ``critical_length`` (module docstring);
    * validation and the taut limit are those of ``Apam``.
    """

    samples: int = field(default=DEFAULT_SAMPLES, kw_only=True)

    def __post_init__(self) -> None:
        super().__post_init__()
        if isinstance(self.samples, bool) or not isinstance(self.samples, (int, np.integer)) or (
            self.samples < MIN_SAMPLES
        ):
            raise ValueError(f"samples must be an integer >= {MIN_SAMPLES}, got {self.samples!r}")

    @property
    def table(self) -> _Table:
        """The cached BVP table of this geometry (built on first use)."""
        return _table(float(self.radius), float(self.membrane_length), int(self.samples))

    @property
    def contact_length(self) -> float:
        """cells * l_c (m): below it the BVP membrane lies on the disks (= critical_length)."""
        return self.cells * self.table.onset

    def _cell_terms(self, length: ArrayLike, order: int) -> tuple[np.ndarray, ...]:
        terms = super()._cell_terms(length, order)  # validates, exact arc terms
        table = self.table
        L0 = self.membrane_length
        l = np.asarray(length, dtype=float) / self.cells
        u = np.sqrt(np.clip((L0 - l) / L0, _TAUT_SHORTFALL, 1.0))
        first = l <= table.arc_contact
        second = ~first & (l <= table.onset)
        third = ~(first | second)
        corrections = [np.zeros_like(l) for _ in range(order + 1)]
        for piece, mask, x in ((0, first, l), (1, second, l), (2, third, u)):
            if not np.any(mask):
                continue
            poly = table.pieces[piece]
            xs = x[mask]
            values = [poly(xs, nu) for nu in range(order + 1)]
            if piece == 2:  # chain rule, l = L0 (1 - u^2): d/dl = -1 / (2 L0 u) d/du
                if order >= 2:
                    values[2] = (values[2] * xs - values[1]) / (4 * L0**2 * xs**3)
                if order >= 1:
                    values[1] = -values[1] / (2 * L0 * xs)
            for k in range(order + 1):
                corrections[k][mask] = values[k]
        return tuple(t + c for t, c in zip(terms, corrections, strict=True))

    def _length_where_slope_is(self, target: np.ndarray) -> np.ndarray:
        """Whole-actuator length where dV_out/dL (BVP model) equals target; 0 if above all.

        Bisection in u = sqrt(1 - l / L0), in which the slope increases monotonically
        (d2V_out/dl2 < 0 on the whole stroke, checked by the tests).
        """
        target = np.asarray(target, dtype=float)
        L0 = self.membrane_length
        low = np.full(target.shape, np.sqrt(_TAUT_SHORTFALL))
        high = np.ones(target.shape)
        for _ in range(60):
            mid = 0.5 * (low + high)
            _, slope = self._cell_terms(self.cells * L0 * (1 - mid * mid), 1)
            above = slope > target
            high = np.where(above, mid, high)
            low = np.where(above, low, mid)
        u = 0.5 * (low + high)
        length = L0 * (1 - u * u)
        _, slope_at_zero = self._cell_terms(np.zeros(target.shape), 1)
        return self.cells * np.where(target >= slope_at_zero, 0.0, length)
