"""Feasibility of the task: where the apex can be held, and with what stiffness, within
the chamber limits. Pure model functions (numpy, scipy), shared by the feasibility table
(``python -m apam_gym.reports.bench feasibility``) and by inverse (model-based) controllers.

For an apex target and an apex load the chain is:

1. ``inverse_kinematics``: the node positions with the apex on the target (on its guide,
    for a guided apex), and so the member lengths. Exact where the apex is the only free
    node (the single, triangle and tripod scenes); where other free nodes give the truss
    more freedom (the tower's mid nodes) it returns a witness configuration: those nodes
    at their scene positions.
2. ``inverse_statics``: the member tensions that balance gravity and the load in that
    configuration, with the rigid members' tensions and the guides' reactions, and the
    self-stresses of an over-actuated truss (the tripod has one).
3. ``stiffness_interval``: per member, at its length L and tension T, the axial
    stiffnesses the chamber limits allow. At fixed L tension and stiffness are linear in
    the pressures (``tension_coefficients``):

        T = -p_in A + g V'(L),   k = g V''(L),   g = min(p_in - p_out, 0)

    (V the outer volume of the whole actuator, V'' < 0), so with T held, ``p_in`` and
    ``p_out`` are linear in g and their limits bound g: a linear program in one variable,
    solved in closed form. With ``p_in >= p_out`` (g = 0) the stiffness is 0.

4. ``apex_stiffness_interval``: the apex stiffness along a unit direction e,
    ``k_e = 1 / (e^T K^-1 e)`` on the constraints (``Configuration.apex_stiffness``: the
    number ``statics.apex_stiffness``, and so the env, reports), grows with every
    member's axial stiffness while the tangent stiffness K is positive definite on the
    constraints (K grows in the Loewner order, so its inverse shrinks).
    At fixed tensions the achievable range is therefore from every member at its k_min to
    every member at its k_max, and every value between is reached on that segment (k_e is
    continuous on it). Where K is not positive definite at k_min (compressed members
    soften the truss sideways) the lower end is the first positive-definite point of the
    segment, where k_e falls toward 0.

``achievable_apex_stiffness`` runs the chain for one target and load. An over-actuated
truss can add any multiple of its self-stress to the tensions; the pressures, tensions
and stiffnesses allowed are then a convex set (every limit is linear in the self-stress
multiple and the members' g, and so is K), so the apex stiffnesses reached on it form one
interval, and the lowest and highest values found over a scan of the multiple bound an
achievable range. ``apam_gym.task.feasibility_grid.feasibility_grid`` evaluates it over a
grid of targets and loads.

Members are any objects with ``tension_and_stiffness(length, p_in, p_out)``: the env's
``member_model.MemberModel`` (what the simulation applies and the env's stiffness reports:
``env.unwrapped.model.members``) or the exact ``actuator.Apam``; below the member
model's ``taut_length`` the two agree to 1e-12 in V' and 2e-9 in V'' (its table).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from scipy.linalg import null_space

from apam_gym.model.statics import constraint_matrix, jacobian, member_geometry, stiffness_matrix
from apam_gym.scene import Scene

__all__ = [
    "ApexStiffness",
    "Configuration",
    "InversePressures",
    "InverseStatics",
    "StiffnessInterval",
    "TensionState",
    "Truss",
    "achievable_apex_stiffness",
    "apex_stiffness_interval",
    "configuration",
    "inverse_kinematics",
    "inverse_pressures",
    "inverse_statics",
    "stiffness_interval",
    "tension_coefficients",
    "tension_interval",
]

# Pressure (Pa) at which the linear coefficients are read off the member model.
_PROBE_PA = 1e4
# Relative residual of the force balance above which a load counts as not balanced.
_BALANCE_TOLERANCE = 1e-9
# Self-stress multiples scanned by achievable_apex_stiffness (over their allowed interval).
SELF_STRESS_SAMPLES = 9
# Axial stiffness (N/m) asked of each APAM where the request is infeasible (position first).
MODERATE_STIFFNESS = 300.0


class MemberLike(Protocol):
    def tension_and_stiffness(self, length: float, p_in: float, p_out: float) -> tuple[float, float]: ...


@dataclass(frozen=True, eq=False)
class Truss:
    """What the feasibility functions need of a scene: geometry, masses, members, limits.

    Build it with ``Truss.from_scene(scene, members)``; ``members`` are the member models
    (one per APAM, see the module docstring). ``lower`` and ``upper`` are the chamber
    limits ``(n, 2)``, columns ``[p_in, p_out]`` (Pa), as in ``Pneumatics``.
    """

    scene: Scene
    members: tuple[Any, ...]
    lower: np.ndarray
    upper: np.ndarray

    @classmethod
    def from_scene(cls, scene: Scene, members: Sequence[MemberLike]) -> Truss:
        if len(members) != len(scene.apams):
            raise ValueError(f"members must hold one model per APAM ({len(scene.apams)}), "
                             f"got {len(members)}")
        limits = [member.actuator.limits for member in scene.apams]
        return cls(scene, tuple(members), np.array([lim.lower for lim in limits]),
                   np.array([lim.upper for lim in limits]))

    @property
    def apam_nodes(self) -> np.ndarray:
        return np.array([m.nodes for m in self.scene.apams], dtype=int)

    @property
    def rigid_nodes(self) -> np.ndarray:
        return np.array([m.nodes for m in self.scene.rigid_members], dtype=int).reshape(-1, 2)

    @property
    def guides(self) -> tuple[tuple[int, np.ndarray], ...]:
        return tuple((i, np.array(node.guide)) for i, node in enumerate(self.scene.nodes)
                     if node.guide is not None)

    @property
    def min_lengths(self) -> np.ndarray:
        return np.array([m.actuator.min_length for m in self.scene.apams])

    @property
    def max_lengths(self) -> np.ndarray:
        return np.array([m.actuator.max_length for m in self.scene.apams])

    @property
    def start(self) -> np.ndarray:
        """The scene's node positions (N, 2)."""
        return np.array([node.position for node in self.scene.nodes], dtype=float)

    def weights(self) -> np.ndarray:
        """(N, 2) weight of every node (N); zero without gravity."""
        g = np.zeros(2) if self.scene.gravity is None else np.array(self.scene.gravity)
        return np.array([node.mass for node in self.scene.nodes])[:, None] * g


# -- 1. inverse kinematics -------------------------------------------------------------


def inverse_kinematics(truss: Truss, target: np.ndarray) -> np.ndarray:
    """Node positions (N, 2) with the apex at ``target`` (m).

    A guided apex goes to the point of its guide nearest the target (the guide through
    its scene position). Every other free node stays at its scene position: for a truss
    whose only free node is the apex this is the configuration; with more free nodes (the
    tower) it is one witness configuration among many. The member lengths are
    ``statics.member_geometry(positions, truss.apam_nodes)[0]``.
    """
    scene = truss.scene
    positions = truss.start
    target = np.asarray(target, dtype=float)
    guide = scene.nodes[scene.apex].guide
    if guide is not None:
        start, direction = positions[scene.apex], np.array(guide)
        target = start + np.dot(target - start, direction) * direction
    positions[scene.apex] = target
    return positions


# -- 2. inverse statics ----------------------------------------------------------------


@dataclass(frozen=True)
class InverseStatics:
    """Tensions (N, positive pulls the ends together) that balance the external forces.

    ``tensions`` (n,) of the APAMs and ``rigid_tensions`` (r,) of the rigid members are
    the least-norm solution (with the guides' reactions); the rows of ``self_stress``
    (s, n + r) span the tension states that need no external force (APAMs, then rigid
    members): any combination can be added. ``residual`` is the relative force balance
    left over, 0 to rounding unless the truss cannot carry this load (a mechanism).
    """

    tensions: np.ndarray
    rigid_tensions: np.ndarray
    self_stress: np.ndarray
    residual: float


def inverse_statics(truss: Truss, positions: np.ndarray, load: np.ndarray) -> InverseStatics:
    """The member tensions in equilibrium with gravity and ``load`` (N, at the apex).

    Force balance at the free nodes: ``-J^T T - J_r^T T_r + C_g^T mu + f = 0`` (J the
    APAMs' Jacobian, J_r the rigid members', C_g the guides' normals, f the weights and
    the load), solved by least squares; its null space gives the self-stress.
    """
    scene = truss.scene
    free = scene.free_nodes
    external = truss.weights()
    external[scene.apex] += np.asarray(load, dtype=float)
    f = external[list(free)].ravel()
    n, r = len(scene.apams), len(scene.rigid_members)
    J = jacobian(positions, truss.apam_nodes, free)
    C = constraint_matrix(positions, truss.rigid_nodes, free, truss.guides)  # rigid rows first
    system = np.hstack([J.T, C.T])  # unknowns [T, T_r, mu]; the guide's sign is immaterial
    solution, *_ = np.linalg.lstsq(system, f, rcond=None)
    residual = float(np.linalg.norm(system @ solution - f) / max(np.linalg.norm(f), 1e-300))
    basis = null_space(system).T
    stress = basis[:, : n + r] if len(basis) else np.zeros((0, n + r))
    return InverseStatics(solution[:n], solution[n : n + r], stress, residual)


# -- 3. member stiffness interval ------------------------------------------------------


def tension_coefficients(model: MemberLike, length: float) -> tuple[float, float, float]:
    """``(A, V', V'')`` at ``length`` (m): ``T = -p_in A + g V'``, ``k = g V''`` with
    ``g = min(p_in - p_out, 0)``. Read off the model's own ``tension_and_stiffness`` by
    linearity (at g = 0 and at p_in = 0), so they are exactly the model's."""
    length = float(length)
    t_beam, _ = model.tension_and_stiffness(length, _PROBE_PA, _PROBE_PA)  # g = 0
    t_gap, k_gap = model.tension_and_stiffness(length, 0.0, _PROBE_PA)  # g = -P
    return -float(t_beam) / _PROBE_PA, -float(t_gap) / _PROBE_PA, -float(k_gap) / _PROBE_PA


def _interval_of(offset: float, slope: float, low: float, high: float) -> tuple[float, float]:
    """The g with ``low <= offset + slope g <= high``."""
    if slope > 0:
        return (low - offset) / slope, (high - offset) / slope
    if slope < 0:
        return (high - offset) / slope, (low - offset) / slope
    return (-math.inf, math.inf) if low <= offset <= high else (math.inf, -math.inf)


@dataclass(frozen=True)
class StiffnessInterval:
    """The axial stiffnesses one APAM can have at a held length and tension.

    ``k_min``, ``k_max`` (N/m) and the chamber pressures ``(p_in, p_out)`` (Pa) that give
    them; ``pressures(k)`` gives them for any k in between (linear in k), within the
    limits to rounding (1e-11 Pa: clip before handing them to the model). ``area``,
    ``slope``, ``curvature``: ``tension_coefficients`` at ``length``.
    """

    length: float
    tension: float
    k_min: float
    k_max: float
    area: float
    slope: float
    curvature: float

    def pressures(self, stiffness: float) -> tuple[float, float]:
        """``(p_in, p_out)`` (Pa) for ``stiffness`` in [k_min, k_max] at this (L, T)."""
        if not self.k_min <= stiffness <= self.k_max:
            raise ValueError(f"stiffness must be in [{self.k_min!r}, {self.k_max!r}] N/m at this "
                             f"length and tension, got {stiffness!r}")
        g = stiffness / self.curvature
        p_in = (g * self.slope - self.tension) / self.area
        return p_in, p_in - g

    @property
    def pressures_min(self) -> tuple[float, float]:
        return self.pressures(self.k_min)

    @property
    def pressures_max(self) -> tuple[float, float]:
        return self.pressures(self.k_max)


def stiffness_interval(model: MemberLike, length: float, tension: float,
                       lower: Sequence[float], upper: Sequence[float]) -> StiffnessInterval | None:
    """Axial stiffnesses (N/m) of one APAM at ``length`` (m) carrying ``tension`` (N)
    with its chamber pressures in ``[lower, upper]`` (``[p_in, p_out]``, Pa); None if no
    pressures within the limits give that tension (in the regime p_out >= p_in, where the
    stiffness is set: it includes g = 0, k = 0, at p_in = p_out).

    With ``g = p_in - p_out <= 0``: ``p_in = (g V' - T) / A`` and ``p_out = p_in - g``;
    each limit bounds g from one side, and ``k = g V''`` with ``V'' < 0``.
    """
    area, slope, curvature = tension_coefficients(model, length)
    tension = float(tension)
    g_low, g_high = -math.inf, 0.0
    for offset, coefficient, (low, high) in (
        (-tension / area, slope / area, (lower[0], upper[0])),
        (-tension / area, (slope - area) / area, (lower[1], upper[1])),
    ):
        a, b = _interval_of(offset, coefficient, float(low), float(high))
        g_low, g_high = max(g_low, a), min(g_high, b)
    if not g_low <= g_high or not math.isfinite(g_low):
        return None
    return StiffnessInterval(float(length), tension, max(g_high * curvature, 0.0),
                             g_low * curvature, area, slope, curvature)


def tension_interval(model: MemberLike, length: float, lower: Sequence[float],
                     upper: Sequence[float]) -> tuple[float, float]:
    """Lowest and highest tension (N) at ``length`` over the chamber limits, p_out >= p_in:
    T is linear in the pressures, so its extremes are at the vertices of that polygon (the
    box corners above the diagonal and the box's crossings of p_in = p_out)."""
    area, slope, _ = tension_coefficients(model, length)
    (in_low, out_low), (in_high, out_high) = lower, upper
    vertices = [(p, q) for p in (in_low, in_high) for q in (out_low, out_high) if q >= p]
    vertices += [(v, v) for v in (in_low, in_high, out_low, out_high)
                 if in_low <= v <= in_high and out_low <= v <= out_high]
    tensions = [-p * area + (p - q) * slope for p, q in vertices]
    return min(tensions), max(tensions)


# -- 4. apex stiffness -----------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Configuration:
    """A truss configuration and its stiffness matrices per unit member quantity.

    ``positions`` (N, 2), ``lengths`` (n,) of the APAMs; ``basis`` Z (2F, d) an
    orthonormal basis of the displacements the constraints (rigid members, guides)
    allow; ``axial`` and ``geometric`` (n + r, d, d) ``Z^T K Z`` of each member (APAMs,
    then rigid members) for a unit axial stiffness and for a unit tension, built by
    ``statics.stiffness_matrix``; ``apex`` (2, d) the apex rows of Z. The tangent
    stiffness on the constraints is ``sum_i k_i axial_i + T_i geometric_i`` (rigid
    members: k = 0), as ``TrussWorld.apex_stiffness`` builds it.
    """

    positions: np.ndarray
    lengths: np.ndarray
    basis: np.ndarray
    axial: np.ndarray
    geometric: np.ndarray
    apex: np.ndarray

    def reduced_stiffness(self, stiffness: np.ndarray, tensions: np.ndarray) -> np.ndarray:
        """``Z^T K Z`` (d, d) for APAM axial ``stiffness`` (n,) and ``tensions`` (n + r,)."""
        m, d = len(self.axial), len(self.basis.T)
        k = np.zeros(m)
        k[: len(stiffness)] = stiffness
        return (k @ self.axial.reshape(m, -1) + tensions @ self.geometric.reshape(m, -1)).reshape(d, d)

    def apex_stiffness(self, stiffness: np.ndarray, tensions: np.ndarray,
                       direction: np.ndarray) -> float:
        """``1 / (e^T Z (Z^T K Z)^-1 Z^T e)`` (N/m): ``statics.apex_stiffness`` on the
        constraints' null space instead of the saddle-point system (the same number)."""
        a = self.apex.T @ np.asarray(direction, dtype=float)
        return float(1.0 / (a @ np.linalg.solve(self.reduced_stiffness(stiffness, tensions), a)))


def configuration(truss: Truss, positions: np.ndarray) -> Configuration:
    """The ``Configuration`` of the truss at node ``positions`` (N, 2)."""
    scene = truss.scene
    free = scene.free_nodes
    C = constraint_matrix(positions, truss.rigid_nodes, free, truss.guides)
    basis = null_space(C) if len(C) else np.eye(2 * len(free))
    members = np.vstack([truss.apam_nodes, truss.rigid_nodes])
    one, zero = np.ones(1), np.zeros(1)
    axial = np.array([basis.T @ stiffness_matrix(positions, m[None], free, one, zero) @ basis
                      for m in members])
    geometric = np.array([basis.T @ stiffness_matrix(positions, m[None], free, zero, one) @ basis
                          for m in members])
    apex_dof = 2 * list(free).index(scene.apex)
    return Configuration(positions, member_geometry(positions, truss.apam_nodes)[0], basis,
                         axial, geometric, basis[apex_dof : apex_dof + 2])


# Where K is singular at the lower end of the segment, the lower end is taken this
# fraction of the segment above the singular point (a positive-definite point).
_SINGULAR_OFFSET = 1e-9


def apex_stiffness_interval(config: Configuration, tensions: np.ndarray, k_min: np.ndarray,
                            k_max: np.ndarray, direction: np.ndarray
                            ) -> tuple[float, float, float] | None:
    """Lowest and highest apex stiffness (N/m) along ``direction`` with every APAM's axial
    stiffness in ``[k_min, k_max]`` at ``tensions`` (n + r: APAMs, then rigid members),
    and the fraction t of the segment ``k_min + t (k_max - k_min)`` where the lower end
    is; None if the tangent stiffness is not positive definite (on the constraints) even
    at k_max.

    K is affine in t: ``K(t) = (1 - t) K_0 + t K_1``. With ``K_1 = L L^T`` and m_j the
    eigenvalues of ``L^-1 K_0 L^-T``, K(t) is positive definite for
    ``t > max(-m_j / (1 - m_j))`` over the negative m_j (for every t if there are none).
    Every apex stiffness between the two ends is reached on the segment. A direction the
    constraints hold completely (a guide's normal) has an infinite stiffness at every
    pressure: both ends are ``inf``.
    """
    k_min, k_max = np.asarray(k_min, dtype=float), np.asarray(k_max, dtype=float)
    direction = np.asarray(direction, dtype=float)
    if np.linalg.norm(config.apex.T @ direction) < 1e-12:
        return math.inf, math.inf, 0.0
    try:
        factor = np.linalg.cholesky(config.reduced_stiffness(k_max, tensions))
    except np.linalg.LinAlgError:
        return None
    inverse = np.linalg.inv(factor)
    m = np.linalg.eigvalsh(inverse @ config.reduced_stiffness(k_min, tensions) @ inverse.T)
    negative = m[m <= 0]
    t_low = 0.0
    if len(negative):
        singular = float(np.max(-negative / (1 - negative)))
        t_low = singular + _SINGULAR_OFFSET * (1 - singular)
    lowest = config.apex_stiffness(k_min + t_low * (k_max - k_min), tensions, direction)
    return lowest, config.apex_stiffness(k_max, tensions, direction), t_low


@dataclass(frozen=True)
class ApexStiffness:
    """The achievable apex stiffness at one target and load (``achievable_apex_stiffness``).

    ``low``, ``high``: the range (N/m), NaN if infeasible; ``reason``: why not (None if
    feasible); ``lengths`` (n,) of the configuration; ``tensions`` (n,) and
    ``rigid_tensions`` (r,) at the witness (the least-norm tensions plus the self-stress
    multiple that gives the highest stiffness); ``intervals`` the members' stiffness
    intervals there; ``positions`` the configuration; ``candidates`` every feasible
    tension state scanned (the witness among them), each with its own range
    (``TensionState``): a goal near ``low`` needs a state other than the witness.
    """

    low: float
    high: float
    reason: str | None
    positions: np.ndarray
    lengths: np.ndarray
    tensions: np.ndarray
    rigid_tensions: np.ndarray
    intervals: tuple[StiffnessInterval, ...]
    candidates: tuple[TensionState, ...] = ()

    @property
    def feasible(self) -> bool:
        return self.reason is None


@dataclass(frozen=True)
class TensionState:
    """One state of the member tensions that holds a target under a load (the least-norm
    tensions plus a multiple of the self-stress), with the apex stiffness range its
    members' stiffness intervals give (N/m, ``apex_stiffness_interval``)."""

    low: float
    high: float
    tensions: np.ndarray
    rigid_tensions: np.ndarray
    intervals: tuple[StiffnessInterval, ...]
    t_low: float  # where ``low`` is on the segment k_min -> k_max: the truss is stable above

    def log_margin(self, stiffness: float) -> float:
        """How far inside this state's range ``stiffness`` lies, in ln(N/m): positive
        inside (the distance to the nearer end), negative outside (minus the distance);
        a range whose low end is not positive has no lower bound."""
        above_low = math.inf if self.low <= 0 else math.log(stiffness / self.low)
        return min(above_low, math.log(self.high / stiffness))


def _stress_range(truss: Truss, lengths: np.ndarray, statics: InverseStatics
                  ) -> tuple[float, float] | None:
    """Multiples of the one self-stress for which every member's tension is reachable."""
    n = len(truss.members)
    stress = statics.self_stress[0]
    low, high = -math.inf, math.inf
    for i in range(n):
        t_low, t_high = tension_interval(truss.members[i], lengths[i], truss.lower[i], truss.upper[i])
        a, b = _interval_of(statics.tensions[i], stress[i], t_low, t_high)
        low, high = max(low, a), min(high, b)
    return (low, high) if low <= high and math.isfinite(low) and math.isfinite(high) else None


def _at_tensions(truss: Truss, config: Configuration, tensions: np.ndarray,
                 rigid_tensions: np.ndarray, direction: np.ndarray) -> tuple[TensionState | None, str | None]:
    intervals = []
    for i, (model, L, T) in enumerate(zip(truss.members, config.lengths, tensions, strict=True)):
        interval = stiffness_interval(model, L, T, truss.lower[i], truss.upper[i])
        if interval is None:
            return None, f"APAM {i} cannot carry {T:.4g} N at {1e3 * L:.2f} mm within its limits"
        intervals.append(interval)
    k_min = np.array([iv.k_min for iv in intervals])
    k_max = np.array([iv.k_max for iv in intervals])
    found = apex_stiffness_interval(config, np.concatenate([tensions, rigid_tensions]),
                                    k_min, k_max, direction)
    if found is None:
        return None, "the truss is unstable at every stiffness the limits allow"
    low, high, t_low = found
    return TensionState(low, high, tensions, rigid_tensions, tuple(intervals), t_low), None


def achievable_apex_stiffness(truss: Truss, target: np.ndarray, load: np.ndarray,
                              direction: np.ndarray, config: Configuration | None = None
                              ) -> ApexStiffness:
    """The apex stiffness range along ``direction`` with the apex held at ``target``
    under ``load`` (N), within the chamber limits; its ``reason`` says why not where no
    stiffness is achievable (a length limit, a tension the limits cannot give, a load
    the truss cannot balance, an unstable truss). ``config``: the target's
    ``configuration``, if already built. A direction the constraints hold completely has
    ``low = high = inf``.

    With one self-stress (the tripod), its multiple is scanned over the interval where
    every tension is reachable (``SELF_STRESS_SAMPLES`` points, and the least-norm
    tensions): the range is from the lowest to the highest value found, which the
    convexity argument of the module docstring makes achievable. With none, the
    least-norm tensions are the only ones; with more than one, they are the witness.
    """
    positions = inverse_kinematics(truss, target)
    if config is None:
        config = configuration(truss, positions)
    lengths = config.lengths
    statics = inverse_statics(truss, positions, load)

    def result(low, high, reason, tensions=statics.tensions, rigid=statics.rigid_tensions,
               intervals=(), states=()):
        return ApexStiffness(low, high, reason, positions, lengths, tensions, rigid, intervals, states)

    nan = math.nan
    outside = (lengths < truss.min_lengths) | (lengths > truss.max_lengths)
    if np.any(outside):
        i = int(np.argmax(outside))
        return result(nan, nan, f"APAM {i} length {1e3 * lengths[i]:.2f} mm is outside its "
                      f"limits [{1e3 * truss.min_lengths[i]:.2f}, {1e3 * truss.max_lengths[i]:.2f}] mm")
    if statics.residual > _BALANCE_TOLERANCE:
        return result(nan, nan, "the truss cannot balance this load (a mechanism)")
    n = len(truss.members)
    candidates = [(statics.tensions, statics.rigid_tensions)]
    if len(statics.self_stress) == 1:
        span = _stress_range(truss, lengths, statics)
        if span is not None:
            stress = statics.self_stress[0]
            candidates += [(statics.tensions + m * stress[:n], statics.rigid_tensions + m * stress[n:])
                           for m in np.linspace(span[0], span[1], SELF_STRESS_SAMPLES)]
    reason, states = None, []
    for tensions, rigid in candidates:
        state, why = _at_tensions(truss, config, tensions, rigid, direction)
        if state is None:
            reason = reason or why
        else:
            states.append(state)
    if not states:
        return result(nan, nan, reason)
    witness = _witness(states)
    return result(min(state.low for state in states), witness.high, None, witness.tensions, witness.rigid_tensions,
                  witness.intervals, tuple(states))


def _witness(states: Sequence[TensionState]) -> TensionState:
    """The state of the highest stiffness (the first of equals)."""
    return max(states, key=lambda state: state.high)


# -- the model inverse: pressures for a target, a load and a stiffness goal -----------

# Bisection steps for the member stiffnesses (the apex stiffness to 2^-40 of the segment).
BISECTION_STEPS = 40


@dataclass(frozen=True)
class InversePressures:
    """Chamber pressures ``(n, 2)`` (Pa) that hold the apex at a target under a load with
    an apex stiffness, from the model (``inverse_pressures``). ``stiffness``: the apex
    stiffness they give along the direction (N/m; NaN where infeasible); ``projected``:
    the goal was moved into the achievable range, or no pressures within the limits hold
    the target (``reason`` says why; the pressures then hold position first)."""

    pressures: np.ndarray
    stiffness: float
    projected: bool
    reason: str | None


def inverse_pressures(truss: Truss, target: np.ndarray, load: np.ndarray, direction: np.ndarray,
                      goal: float | None = None, config: Configuration | None = None) -> InversePressures:
    """The model inverse: inverse kinematics to ``target``, inverse statics under gravity
    and ``load``, the apex stiffness range the chamber limits allow there
    (``achievable_apex_stiffness``), the ``goal`` along ``direction`` projected into it
    (without a goal, the geometric middle of the range), the tension state whose own
    range holds it deepest (over-actuated: the self-stress multiple, ``TensionState``),
    every APAM's axial stiffness on the segment between its extremes that gives it there
    (bisection from the state's stable end, ``TensionState.t_low``: the apex stiffness
    grows along it), and each APAM's pressures for its length, tension and stiffness
    (``StiffnessInterval.pressures``, the 2x2 inverse of ``Apam.pressures_for``).

    Infeasible (a length beyond a limit, a tension the limits cannot give): position
    first, each APAM's ``Apam.pressures_for`` at its length (within the model's range) and
    least-norm tension at a moderate stiffness, for the caller to clip to the limits.
    """
    direction = np.asarray(direction, dtype=float)
    if config is None:
        config = configuration(truss, inverse_kinematics(truss, target))
    found = achievable_apex_stiffness(truss, target, load, direction, config)
    if not found.feasible:
        command = np.empty((len(truss.members), 2))
        for i, (apam, low, high) in enumerate(zip(truss.scene.apam_models, truss.min_lengths,
                                                  truss.max_lengths, strict=True)):
            length = min(max(found.lengths[i], low), 0.999 * high)
            command[i] = apam.pressures_for(length, found.tensions[i], MODERATE_STIFFNESS)
        return InversePressures(command, math.nan, True, found.reason)
    low, high = found.low, found.high
    if not math.isfinite(high):  # held rigidly along the direction: any stiffness is inf
        wanted, projected = math.inf, False
    else:
        wanted = math.sqrt(low * high) if goal is None else float(goal)
        projected = not low <= wanted <= high
        wanted = min(max(wanted, low), high)
    # the tension state whose own range holds the goal deepest (in ln): over-actuated, a
    # low goal needs less antagonism than the witness of the highest stiffness
    if math.isfinite(wanted):
        state = max(found.candidates, key=lambda c: c.log_margin(wanted))
        projected = projected or state.log_margin(wanted) < 0  # between the states' ranges
    else:
        state = _witness(found.candidates)
    intervals = state.intervals
    k_min = np.array([interval.k_min for interval in intervals])
    k_max = np.array([interval.k_max for interval in intervals])
    tensions = np.concatenate([state.tensions, state.rigid_tensions])

    def apex_stiffness(t: float) -> float:
        try:
            return config.apex_stiffness(k_min + t * (k_max - k_min), tensions, direction)
        except np.linalg.LinAlgError:  # singular: not stiff enough yet
            return -math.inf

    # from the state's stable end: below it the tangent stiffness is indefinite, where
    # 1 / (a^T K^-1 a) can be positive all the same
    lo, hi = state.t_low, 1.0
    if math.isinf(wanted):
        lo = hi = 0.5
    for _ in range(BISECTION_STEPS if lo < hi else 0):
        middle = (lo + hi) / 2
        value = apex_stiffness(middle)
        if value <= 0 or value < wanted:
            lo = middle
        else:
            hi = middle
    stiffness = k_min + (lo + hi) / 2 * (k_max - k_min)
    pressures = np.array([interval.pressures(min(max(k, interval.k_min), interval.k_max))
                          for interval, k in zip(intervals, stiffness, strict=True)])
    return InversePressures(pressures, apex_stiffness((lo + hi) / 2), projected, None)
