"""The stability bound and the substep choice, once for every integrator: the bound on the
largest natural frequency of a truss over one step (``step_bounds``, ``omega_bound``) and
the longest substep it is stable for (``stable_substep``: the adaptive substeps, and a
fixed count's check in the batch), and the bound over every state a scene's truss can
reach (every length between its limits, every pressure within the chamber limits:
``scene_omega_bound``), from which ``BatchWorld`` takes its one substep length per scene
(``default_substeps``)."""

from __future__ import annotations

import math

import numpy as np

from apam_gym.model.statics import stiffness_matrix
from apam_gym.scene import Scene
from apam_gym.sim.truss import PROJECTION_SLACK, TrussTables

__all__ = ["BATCH_STABILITY", "MOTION_FRACTION", "RIGID_BATCH_STABILITY", "STABILITY_MARGIN", "STABLE_FRACTION",
           "adaptive_substep", "default_substeps", "omega_bound",
           "scene_omega_bound", "stable_substep", "stable_substep_from", "step_bounds"]

# A substep longer than STABLE_FRACTION of the leapfrog's stability limit (from bounds on
# the step's stiffness, ``stable_substep``) ends the step as a numerical failure: a
# substep cap or count too low to integrate it.
STABLE_FRACTION = 0.9
# h * omega_max of the adaptive substeps (semi-implicit Euler is stable below 2; omega_max
# is a bound at the step's worst pressures, above the true frequency). Measured on the
# accuracy bench's trajectory (adaptive RMS apex error, mm) and the random-action triangle
# (substeps per step), with the Gershgorin bound this module had first: 0.05 gave single
# 0.0021, triangle 0.0017, tower 0.038 at 130 substeps; 0.2 gave 0.0054, 0.0032, 0.10 at
# 45 (tripod 0.0030); 0.5 gave triangle 0.013, tower 0.24 at 31. With the eigenvalue bound
# (``stability.omega_bound``, 1.6x to 1.9x tighter), 0.2 gives 0.0115, 0.0084, 0.045 (tripod 0.0079)
# at 24. The bound is 0.5 mm and 1 % of the motion: 0.2 keeps every scene 10x inside it.
STABILITY_MARGIN = 0.2
# Largest change of an APAM's length within one adaptive substep near a limit, as a
# fraction of its stroke (26 um for the paper's 4-cell actuator): bounds how far a member
# overshoots a length limit before its joint acts, which is the simulator's contact timing
# error. Contact-rich motion (the tower rocking on its taut limits) needs it this small: on
# the accuracy bench's trajectory, with this constant patched, the tower's adaptive RMS
# apex error was 0.58 mm at 2e-3, 0.29 mm at 5e-4 and 0.19 mm at 2e-4 (1.8x the substeps).
MOTION_FRACTION = 2e-4

# h * omega_scene of the batch's default substeps (the leapfrog is stable below 2, and
# omega_scene bounds the frequency of every state, so every truss stays below 1.8), and of
# a scene with rigid members, whose count its accuracy sets. On the accuracy bench's
# trajectory (python -m apam_gym.reports.bench accuracy, the "vector env" rows), RMS apex
# error: 1.8 gives single 0.018, triangle 0.041, tripod 0.056 mm at 19, 24 and 23 substeps
# (1.5: 0.019, 0.028, 0.020 at 22, 29, 27; 1.95: 0.026, 0.048, 0.074; 1.0: 0.008, 0.013,
# 0.015 at 1.5x the substeps of 1.5), against the bound of 0.5 mm. The tower's rigid chord
# is second order on a smooth trajectory (truss.RIGID_ERROR_BIAS), but its rocking on its
# taut limits, hundreds of impacts in the reference, is not resolved at fewer substeps:
# at margins 0.45, 0.5, 0.55, 0.6, 0.75 and 1.0 (270 to 122 substeps) its RMS apex error
# is 0.048, 0.147, 0.37, 0.36, 0.32 and 2.5 mm (max 0.21 to 15 mm), and with the chord
# first order it was 0.13 to 0.24 mm from 0.45 to 0.6 (0.10 at 0.5), 8.6 at 0.75.
BATCH_STABILITY = 1.8
RIGID_BATCH_STABILITY = 0.5
# the default substeps per (scene, taut margin): scene_omega_bound takes milliseconds, and
# every env built of a scene builds a batch of it. The _DEFAULT_SUBSTEPS_KEPT scenes used
# last are kept (a program that builds a new scene per episode must not grow it without
# bound); a use moves a scene to the end of the dict's order.
_DEFAULT_SUBSTEPS: dict[tuple[Scene, float], int] = {}
_DEFAULT_SUBSTEPS_KEPT = 64

_SAMPLES = 4001  # lengths per member on which scene_omega_bound takes the model's maximum
_GRID = 401  # lattice points per axis of a single free node's positions (scene_omega_bound)
_GRID_MARGIN = 1.05  # on omega^2, for member directions between lattice points


def _member_tables(scene: Scene, member_models, lower: np.ndarray, upper: np.ndarray
                   ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per member, on ``_SAMPLES`` lengths between its limits (and its taut length, where
    the regularised model's curvature is largest): the lengths, and bounds over the
    chamber limits ``lower``/``upper`` ((n, 2), Pa) on its axial stiffness K and on
    |tension| / L, G (N/m): tension ``-p_in A + g dV/dl`` and stiffness
    ``g d2V/dl2 / cells`` with ``g = min(p_in - p_out, 0)``, so
    ``|g| <= p_out_max - p_in_min``."""
    tables = []
    for model, spec, low, high in zip(member_models, [m.actuator for m in scene.apams], lower, upper,
                                      strict=True):
        lengths = np.union1d(np.linspace(spec.min_length, spec.max_length, _SAMPLES), [model.taut_length])
        slope, curvature = model.cell_slopes(lengths / model.apam.cells)
        gap = max(high[1] - low[0], 0.0)
        tension = max(abs(low[0]), abs(high[0])) * model.area + gap * np.abs(slope)
        tables.append((lengths, gap * np.abs(curvature) / model.apam.cells, tension / lengths))
    return tables


def _member_bounds(scene: Scene, member_models, lower: np.ndarray, upper: np.ndarray) -> list[float]:
    """Per member, the largest ``K + G`` over its lengths (``_member_tables``)."""
    return [float(np.max(axial + geometric))
            for _, axial, geometric in _member_tables(scene, member_models, lower, upper)]


def _running_max(values: np.ndarray, window: int) -> np.ndarray:
    """Each entry's largest value within ``window`` entries either side."""
    padded = np.pad(values, window, mode="edge")
    return np.lib.stride_tricks.sliding_window_view(padded, 2 * window + 1).max(axis=1)


def _single_node_omega_bound(scene: Scene, member_models, lower: np.ndarray, upper: np.ndarray,
                             grid: int = _GRID) -> float:
    """``scene_omega_bound`` for a truss whose only free node carries every member (the
    other ends fixed): over a ``grid`` x ``grid`` lattice of the node's positions where
    every member length lies within its limits, the largest eigenvalue of
    ``sum_i K_i u_i u_i^T + G_i (I - u_i u_i^T)`` over the node's mass (each member's
    tangent stiffness lies between minus and plus its block: ``omega_bound``). Each
    ``K_i``, ``G_i`` is its bound's largest value over the lengths within one lattice
    diagonal of the point's, so the lattice misses no peak in length; ``_GRID_MARGIN`` on
    omega^2 covers the members' directions between lattice points."""
    node = scene.free_nodes[0]
    anchors = np.array([scene.nodes[b if a == node else a].position for a, b in (m.nodes for m in scene.apams)])
    tables = _member_tables(scene, member_models, lower, upper)
    low_lengths = np.array([m.actuator.min_length for m in scene.apams])
    high_lengths = np.array([m.actuator.max_length for m in scene.apams])
    box_low = np.max(anchors - high_lengths[:, None], axis=0)
    box_high = np.min(anchors + high_lengths[:, None], axis=0)
    xs, ys = np.linspace(box_low[0], box_high[0], grid), np.linspace(box_low[1], box_high[1], grid)
    reach = math.hypot(xs[1] - xs[0], ys[1] - ys[0])
    points = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    valid = np.ones(len(points), dtype=bool)
    xx, xy, yy = np.zeros(len(points)), np.zeros(len(points)), np.zeros(len(points))
    for anchor, low, high, (lengths, axial, geometric) in zip(anchors, low_lengths, high_lengths, tables,
                                                             strict=True):
        offset = points - anchor
        length = np.hypot(offset[:, 0], offset[:, 1])
        valid &= (length >= low - reach) & (length <= high + reach) & (length > 0)
        window = max(math.ceil(reach / (lengths[1] - lengths[0])), 1)
        index = np.clip(np.searchsorted(lengths, length), 0, len(lengths) - 1)
        k, g = _running_max(axial, window)[index], _running_max(geometric, window)[index]
        safe = np.where(length > 0, length, 1.0)
        ux, uy = offset[:, 0] / safe, offset[:, 1] / safe
        xx += g + (k - g) * ux * ux
        xy += (k - g) * ux * uy
        yy += g + (k - g) * uy * uy
    if not np.any(valid):
        raise ValueError(f"scene {scene.name!r}: no position of its free node puts every member within its limits")
    largest = (xx + yy) / 2 + np.hypot((xx - yy) / 2, xy)
    return math.sqrt(_GRID_MARGIN * float(np.max(largest[valid])) / scene.nodes[node].mass)


def scene_omega_bound(scene: Scene, member_models, lower: np.ndarray, upper: np.ndarray) -> float:
    """A bound (rad/s) on the largest natural frequency of the scene's truss in any state.

    One free node carrying every member, the others fixed (single, triangle, tripod):
    ``_single_node_omega_bound``, the eigenvalue bound over a lattice of its positions.
    Otherwise block Gershgorin on the mass-normalised stiffness matrix with
    ``_member_bounds``, a free node's row the sum over its members of the bound over its
    mass, plus over the geometric mean of the two masses where the other end is free too."""
    free = scene.free_nodes
    if len(free) == 1 and not scene.rigid_members and all(free[0] in m.nodes for m in scene.apams):
        return _single_node_omega_bound(scene, member_models, lower, upper)
    masses = [node.mass for node in scene.nodes]
    fixed = [node.fixed for node in scene.nodes]
    rate = [0.0] * len(scene.nodes)
    for (a, b), bound in zip([m.nodes for m in scene.apams], _member_bounds(scene, member_models, lower, upper),
                             strict=True):
        for p, q in ((a, b), (b, a)):
            if not fixed[p]:
                rate[p] += bound / masses[p] + (0.0 if fixed[q] else bound / math.sqrt(masses[p] * masses[q]))
    return math.sqrt(max(rate[i] for i in scene.free_nodes))


def step_bounds(tables: TrussTables, command: np.ndarray | None, positions: list, pressures: np.ndarray
                ) -> tuple[list[float], list[float], list[tuple[float, float, float]]]:
    """Per member: bounds over the next step from ``pressures`` (n, 2) toward ``command`` on
    |tension| and on |stiffness| + |T| / L, and (L, unit vector) now. Scalar code:
    these run at every adaptive chunk, on a handful of members, where numpy's
    per-call cost would dominate.

    Tension is ``-p_in A + g dV/dl`` and stiffness ``g d2V/dl2 / cells`` with
    ``g = min(p_in - p_out, 0)``; the chambers move monotonically from their pressures
    toward the command, so |p_in| and |g| are bounded by the corners of that box.
    """
    now = np.asarray(pressures, dtype=float).tolist()
    target = now if command is None else np.asarray(command, dtype=float).tolist()
    tensions, stiffnesses, geometry = [], [], []
    for (a, b), model, (p_in, p_out), (c_in, c_out) in zip(
            tables.member_nodes, tables.member_models, now, target, strict=True):
        dx, dy = positions[b][0] - positions[a][0], positions[b][1] - positions[a][1]
        L = math.hypot(dx, dy)
        cells = model.apam.cells
        gap = min(min(p_in, c_in) - max(p_out, c_out), 0.0)
        slope, curvature = model.cell_slope(L / cells)
        tension = max(abs(p_in), abs(c_in)) * model.area + abs(gap * slope)
        tensions.append(tension)
        stiffnesses.append(abs(gap * curvature) / cells + tension / max(L, 1e-9))
        geometry.append((L, dx / L, dy / L) if L > 0 else (0.0, 0.0, 0.0))
    return tensions, stiffnesses, geometry

def omega_bound(tables: TrussTables, bounds: tuple[list[float], list[float], list[tuple[float, float, float]]],
                positions: list) -> float:
    """A bound on the largest natural frequency (rad/s), from ``step_bounds`` at
    ``positions``.

    Each member's tangent stiffness on its end is ``k u u^T + (T / L)(I - u u^T)``
    with ``|k| <= K`` and ``|T| / L <= G`` (the bounds), so it lies between ``-B`` and
    ``B`` for ``B = K u u^T + G (I - u u^T)``, and so does the assembled matrix (each
    member's incidence pattern is positive semidefinite): ``omega_max^2 <= lambda_max
    (M^-1/2 B M^-1/2)`` over the free nodes. One free node: the 2x2 eigenvalue in
    closed form (no numpy on a handful of numbers); more: ``eigvalsh``. Over random
    states it is 1.6x to 1.9x (median per scene) below the Gershgorin row sums
    ``2 (K + G) / m`` it replaced and within 7 % of the largest frequency at the
    step's pressures (tests/sim/stress/test_energy.py).
    """
    tensions, stiffnesses, geometry = bounds
    if len(tables.free) == 1:
        node = tables.free[0]
        xx = xy = yy = 0.0
        for (a, b), tension, stiffness, (length, ux, uy) in zip(tables.member_nodes, tensions, stiffnesses,
                                                                geometry, strict=True):
            if node not in (a, b):
                continue
            geometric = tension / max(length, 1e-9)
            axial = stiffness - geometric  # _step_bounds sums the two
            xx += geometric + (axial - geometric) * ux * ux
            xy += (axial - geometric) * ux * uy
            yy += geometric + (axial - geometric) * uy * uy
        inverse_mass = tables.inverse_mass_list[node]
        half_trace, half_gap = (xx + yy) / 2, (xx - yy) / 2
        return math.sqrt(max(inverse_mass * (half_trace + math.hypot(half_gap, xy)), 0.0))
    # the statics assembly, with the bounds K as axial stiffness and |T| as tension (T / L = G)
    geometric = np.array(tensions) / np.maximum([length for length, _, _ in geometry], 1e-9)
    matrix = stiffness_matrix(np.asarray(positions, dtype=float), tables.members, tables.free,
                              np.array(stiffnesses) - geometric, np.array(tensions))
    scale = np.sqrt(np.repeat(tables.inverse_masses[list(tables.free)], 2))
    return math.sqrt(max(float(np.linalg.eigvalsh(scale[:, None] * matrix * scale[None, :])[-1]), 0.0))

def stable_substep(tables: TrussTables, bounds: tuple[list[float], list[float], list[tuple[float, float, float]]],
                   omega: float) -> float:
    """Largest substep (s) the scheme is stable for, given the step's bounds
    (``step_bounds``).

    Undamped, the leapfrog is stable for ``h omega < 2``; overdamped (``c h / m >>
    1``, where the damping is integrated exactly), a node creeps at ``F / c``, which
    is forward Euler on ``c x' = -k x``, stable for ``h k / c < 2``. omega is bounded
    above (``omega_bound``, at the step's worst pressures), k / c by node sums; each
    limit is taken at ``STABLE_FRACTION`` of 2. ``omega``: ``omega_bound`` of the same
    bounds.
    """
    stiffnesses = bounds[1]
    rate = [0.0] * len(tables.scene.nodes)
    damping = [math.inf] * len(tables.scene.nodes)
    for (a, b), k, c in zip(tables.member_nodes, stiffnesses, tables.damping.tolist(),
                            strict=True):
        for node in (a, b):
            rate[node] += 2 * k
            damping[node] = min(damping[node], c)
    creep = max(rate[i] / damping[i] if damping[i] > 0 else
                (math.inf if rate[i] > 0 else 0.0) for i in tables.free)
    limit = 2 * STABLE_FRACTION
    return max(limit / max(omega, 1e-300), limit / max(creep, 1e-300))

def stable_substep_from(tables: TrussTables, command: np.ndarray | None, positions: list,
                        pressures: np.ndarray) -> float:
    """``stable_substep`` for the step from ``positions`` and ``pressures`` toward
    ``command``."""
    bounds = step_bounds(tables, command, positions, pressures)
    return stable_substep(tables, bounds, omega_bound(tables, bounds, positions))


def _arrival_substep(rate: float, acceleration: float, gap: float, motion: float,
                     span: float) -> float:
    """Longest substep (s) with which a distance ``gap`` (m) closing at ``rate`` (m/s) with
    up to ``acceleration`` (m/s^2) is crossed by at most ``motion`` (m) per substep at
    arrival, or inf if it cannot close within ``span`` (s).

    The fastest arrival is ``v^2 = rate^2 + 2 a gap``; a substep there moves it by
    ``h v + h^2 a`` past the limit (``h^2 a``: held on the limit by a force, a soft joint
    gives way by one substep's kick each substep).
    """
    if rate * span + acceleration * span * span / 2 < gap:
        return math.inf
    arrival = math.sqrt(rate * rate + 2 * acceleration * gap)
    root = math.sqrt(arrival * arrival + 4 * acceleration * motion)
    return 2 * motion / max(arrival + root, 1e-300)


def adaptive_substep(tables: TrussTables, command: np.ndarray | None, pressures: np.ndarray, span: float,
                     positions: list, velocities: list, kicks: list | None, external_force: np.ndarray
                     ) -> tuple[float, float]:
    """The adaptive substep (s) for the next ``span`` seconds from the state
    (``positions``, ``velocities``, ``pressures``; ``kicks`` the last substep's per node,
    doubled over its length, or None from rest or after an impact), and the largest stable
    substep (``stable_substep``): stable for the stiffness the step can reach
    (``h * omega_max <= STABILITY_MARGIN``), and, for every APAM (and free node, with a
    ground) that can reach a limit within ``span``, short enough that it moves at most
    ``MOTION_FRACTION`` of its stroke per substep arriving at the fastest it can."""
    bounds = step_bounds(tables, command, positions, pressures)
    tensions, _, geometry = bounds
    omega = omega_bound(tables, bounds, positions)
    stable = stable_substep(tables, bounds, omega)
    h = STABILITY_MARGIN / max(omega, 1e-12)
    inverse_mass = tables.inverse_masses.tolist()
    # From rest, after an impact, and for a member resting on a limit (whose measured
    # kick the joint cancels, while the joint gives way by h^2 times the force pressing
    # it on): the largest acceleration the forces can give, per node every member
    # tension's bound there and the load at the apex (a member pushed onto its limit
    # by the others carries their forces).
    gravity = 0.0 if tables.scene.gravity is None else math.hypot(*tables.scene.gravity)
    node_force = [0.0] * len(positions)
    for (a, b), tension in zip(tables.member_nodes, tensions, strict=True):
        node_force[a] += tension
        node_force[b] += tension
    node_force[tables.scene.apex] += math.hypot(*external_force)
    for (a, b), (L, ux, uy), low, high in zip(
            tables.member_nodes, geometry, tables.min_lengths.tolist(),
            tables.max_lengths.tolist(), strict=True):
        rate = abs(ux * (velocities[b][0] - velocities[a][0])
                   + uy * (velocities[b][1] - velocities[a][1]))
        slack = PROJECTION_SLACK * (high - low)
        resting = L <= low + slack or L >= high - slack
        if kicks is None or resting:
            acceleration = (node_force[a] * inverse_mass[a] + node_force[b] * inverse_mass[b]
                            + gravity)
        else:
            acceleration = abs(ux * (kicks[b][0] - kicks[a][0])
                               + uy * (kicks[b][1] - kicks[a][1]))
        gap = max(min(L - low, high - L), 0.0)
        h = min(h, _arrival_substep(rate, acceleration, gap, MOTION_FRACTION * (high - low),
                                    span))
    if tables.scene.ground is not None:  # the ground is one more limit of every free node
        # the vertical force bound: every member tension's bound times its vertical
        # share at the node, the load's vertical part, and gravity's
        vertical = [0.0] * len(positions)
        for (a, b), tension, (_, _, uy) in zip(tables.member_nodes, tensions, geometry,
                                               strict=True):
            vertical[a] += tension * abs(uy)
            vertical[b] += tension * abs(uy)
        vertical[tables.scene.apex] += abs(external_force[1])
        g_y = 0.0 if tables.scene.gravity is None else abs(tables.scene.gravity[1])
        for node, scale in zip(tables.free, tables.ground_scale, strict=True):
            gap = max(positions[node][1] - tables.scene.ground, 0.0)
            if kicks is None or gap <= PROJECTION_SLACK * scale:
                acceleration = vertical[node] * inverse_mass[node] + g_y
            else:
                acceleration = abs(kicks[node][1])
            h = min(h, _arrival_substep(abs(velocities[node][1]), acceleration, gap,
                                        MOTION_FRACTION * scale, span))
    return h, stable


def default_substeps(tables: TrussTables, taut_margin: float) -> tuple[int, float]:
    """The batch's default substeps per env step for the truss of ``tables`` (built at
    ``taut_margin``), ``ceil(time_step omega_scene / margin)``, and the margin
    (``BATCH_STABILITY``, ``RIGID_BATCH_STABILITY`` with rigid members); kept per scene
    (``_DEFAULT_SUBSTEPS``)."""
    scene = tables.scene
    key = (scene, taut_margin)  # (hashing a scene takes microseconds)
    margin = RIGID_BATCH_STABILITY if len(tables.rigid) else BATCH_STABILITY
    if key in _DEFAULT_SUBSTEPS:
        _DEFAULT_SUBSTEPS[key] = _DEFAULT_SUBSTEPS.pop(key)  # used last
    else:
        # the frequency bound alone suffices for stability (stable_substep also accepts
        # an overdamped node's creep criterion, which only ever allows more)
        limits = [m.actuator.limits for m in scene.apams]
        omega = scene_omega_bound(scene, tables.member_models, np.array([lim.lower for lim in limits]),
                                  np.array([lim.upper for lim in limits]))
        if len(_DEFAULT_SUBSTEPS) >= _DEFAULT_SUBSTEPS_KEPT:
            del _DEFAULT_SUBSTEPS[next(iter(_DEFAULT_SUBSTEPS))]  # the one used longest ago
        _DEFAULT_SUBSTEPS[key] = max(math.ceil(scene.time_step * omega / margin), 1)
    return _DEFAULT_SUBSTEPS[key], margin
