"""The pymunk world of a Scene: node bodies, APAM members, rigid members, limits.

Each node is a point mass (a pymunk body with infinite moment); grounded nodes are
points on the space's static body. Each APAM member is a ``pymunk.DampedSpring`` whose
spring force is the model's tension at the current length and chamber pressures plus the
member's axial viscous damping (``exponential_damping``; pymunk's own spring damping is
off, see below), plus a ``pymunk.SlideJoint`` that enforces its hard length limits (the
disk stack below, the taut membrane above). Rigid members are pin joints; guided nodes
slide in a groove joint. A scene's ground is a static segment under which no free node
passes: a small circle on every free node collides with it, frictionless and perfectly
inelastic (``NODE_RADIUS``); it is one more limit for the substeps, the projection and
the failure check, in units of the stroke of the node's APAMs.

Stepping: one env step of ``scene.time_step`` is split into substeps. Before each
substep the chamber pressures advance exactly (``relax_pressures``); at the substep's
first spring callback every member's force is computed at once from the model at the new
positions, and the callbacks return those values. An error there is recorded and raised
after the substep (pymunk would print and swallow it and apply zero force).

Damping: pymunk's spring damping multiplies the relative velocity by ``exp(-c h / m)``
after the spring force's kick, so it also damps the kick it did not cause: a first-order
error (the simulator converged at order 1.0 with it), and with ``c h / m >> 1`` (a light,
heavily damped node) it removes the whole kick and freezes a node that should creep at
force over damping. The world integrates the damping exactly instead, for the forces held
over the substep: in member space, with ``W = G M^-1 G^T`` the inverse mass seen by the
member elongations ``r = G v`` and ``s`` the elongation acceleration of every other force
(tensions, gravity, load and the constraints: read from the last substep's kick, see
``World._member_forces``), the damping tensions
``c^1/2 [phi(S) c^1/2 r + h chi(S) c^1/2 s]`` with ``S = h c^1/2 W c^1/2``,
``phi(x) = (1 - e^-x) / x`` and ``chi(x) = (x - 1 + e^-x) / x^2`` give the new elongation
rates ``exp(-h W c) r + h phi(h W c) s``: the exact solution of ``r' = s - W c r``. The
leapfrog stays second order (``python -m apam_gym.reports.bench convergence``), and a node with
``c h / m >> 1`` creeps at ``F / c``. The constraints themselves (rigid members, guides,
limits) are pymunk's joints, solved at the velocity level: a truss with a rigid member
converges at first order.

Length limits: a member found beyond a limit by more than ``PROJECTION_SLACK`` of its
stroke is projected back onto it after the substep (``_project_onto_limits``), and a
substep too long for stability ends the step as a numerical failure (``stability.stable_substep``).

Members' tensions come from ``member_model.MemberModel`` (the tabulated model, linearised
near the taut limit, where the SlideJoint holds the membrane length).

Substeps: ``scene.substeps > 0`` fixes their number; ``0`` chooses them four times per
env step (``World.substep_length``): ``h * omega_max <= STABILITY_MARGIN`` with
``omega_max^2`` bounded by the largest eigenvalue of the mass-normalised stiffness matrix
assembled from each member's stiffness bounds (``stability.omega_bound``; pymunk integrates
with semi-implicit Euler, stable for ``h * omega < 2``), and short enough near a length
limit that a member overshoots it by little. After an impact, a
change of substep length first takes one substep of the old length (``World.step``).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pymunk
from numpy.typing import ArrayLike

from apam_gym.model.member_model import TAUT_MARGIN, MemberModel, member_model
from apam_gym.model.pneumatics import Pneumatics, relax_pressures
from apam_gym.model.statics import member_geometry
from apam_gym.scene import Scene
from apam_gym.sim.chipmunk import state as pymunk_state
from apam_gym.sim.stability import adaptive_substep
from apam_gym.sim.substep_kernels import kick_was_impact, project_onto_limits
from apam_gym.sim.substep_kernels import phi_chi as _phi_chi
from apam_gym.sim.truss import (
    GROUND_SLOP,
    IMPACT_FLOOR,
    IMPACT_RATIO,
    JOINT_ERROR_BIAS,
    PROJECTION_ITERATIONS,
    SERIES_NORM,
    TrussTables,
    kernel_tables,
)
from apam_gym.sim.truss_world import (
    WORKSPACE,
    Contacts,
    StepReport,
    TrussWorld,
    failure_reason,
)

# MemberModel, member_model and TAUT_MARGIN live in apam_gym.model.member_model (pure numpy)
__all__ = [
    "TAUT_MARGIN",
    "Contacts",
    "MemberModel",
    "StepReport",
    "World",
    "add_ground",
    "exponential_damping",
    "member_model",
    "world_space",
]

# Iterations of pymunk's constraint solver per substep (its default is 10): coupled limits
# and rigid members (the tower locked at its taut limits) need more to converge.
SOLVER_ITERATIONS = 20
# Parts of an env step, each with its own adaptive substep.
ADAPTIVE_CHUNKS = 4
# The ground (a scene's ``ground``): a static pymunk segment this far (m) below the ground
# line and a circle of this radius on every free node, so that a node's centre stays on
# or above the line. Frictionless and perfectly inelastic (elasticity 0), as the
# reference's unilateral contact; pymunk's default collision slop (0.1, in m here!) is
# replaced by GROUND_SLOP and its position correction by the joints' rate.
NODE_RADIUS = 1e-3




def _series_damping(diagonal: list[float], off_diagonal: list[tuple[int, int, float]],
                    x: list[float], y: list[float]) -> list[float]:
    """``phi(S) x + chi(S) y`` from the series to S^2, S given by its diagonal and its
    nonzero upper entries: ``x + y/2 - S (x/2 + y/6 - S (x/6 + y/24))``, scalar code for
    the handful of members of a truss. For ``|S| <= SERIES_NORM`` the omitted terms are
    below ``|S|^3 / 24`` (4e-5) relative: far inside the second-order error of the step.
    """
    def times_s(v: list[float]) -> list[float]:
        out = [d * vi for d, vi in zip(diagonal, v, strict=True)]
        for i, j, value in off_diagonal:
            out[i] += value * v[j]
            out[j] += value * v[i]
        return out

    inner = times_s([xi / 6 + yi / 24 for xi, yi in zip(x, y, strict=True)])
    outer = times_s([xi / 2 + yi / 6 - si for xi, yi, si in zip(x, y, inner, strict=True)])
    return [xi + yi / 2 - oi for xi, yi, oi in zip(x, y, outer, strict=True)]


def exponential_damping(S: np.ndarray, rates: ArrayLike, accelerations: ArrayLike
                        ) -> np.ndarray:
    """``phi(S) rates + chi(S) accelerations`` for a symmetric positive semidefinite S.

    The member-space part of the exact damped kick (module docstring): with
    ``S = h c^1/2 W c^1/2``, ``rates = c^1/2 r`` and ``accelerations = h c^1/2 s`` it is
    ``c^-1/2`` times the damping tensions. Its eigen-decomposition applies phi and chi
    (``numpy.linalg.eigh``); one member's S is a scalar, which ``_phi_chi`` takes directly.
    """
    rates = np.asarray(rates, dtype=float)
    accelerations = np.asarray(accelerations, dtype=float)
    values, vectors = np.linalg.eigh(S)
    functions = np.array([_phi_chi(max(float(v), 0.0)) for v in values])
    return vectors @ (functions[:, 0] * (vectors.T @ rates)
                      + functions[:, 1] * (vectors.T @ accelerations))


def add_ground(space: pymunk.Space, bodies: list[pymunk.Body], height: float,
               extent: tuple[float, float] = (-WORKSPACE, WORKSPACE)) -> None:
    """A ground at ``height`` (m) under ``bodies``: a static segment ``NODE_RADIUS`` below
    the line over ``extent`` (x, m) and a circle of that radius on every body (all in one
    group, so that nodes never collide with each other), frictionless and perfectly
    inelastic, with the contact settings of the module's constants."""
    y = height - NODE_RADIUS
    shapes = [pymunk.Segment(space.static_body, (extent[0], y), (extent[1], y), 0.0)]
    nodes = pymunk.ShapeFilter(group=1)
    for body in bodies:
        circle = pymunk.Circle(body, NODE_RADIUS)
        circle.filter = nodes
        shapes.append(circle)
    for shape in shapes:
        shape.friction = 0.0
        shape.elasticity = 0.0
    space.collision_slop = GROUND_SLOP
    space.collision_bias = JOINT_ERROR_BIAS
    space.add(*shapes)


def world_space(tables: TrussTables, spring_force: Callable[[int], Callable]
                ) -> tuple[pymunk.Space, list[pymunk.Body | None]]:
    """World's pymunk space of a truss, and its bodies by node (None for a fixed node): a
    body per free node; per APAM a ``DampedSpring`` of no stiffness or damping of its own,
    whose force callback is ``spring_force(i)``, and a ``SlideJoint`` of its length limits;
    a ``PinJoint`` per rigid member, a ``GrooveJoint`` per guide, and the ground's contact
    shapes (``add_ground``)."""
    scene = tables.scene
    space = pymunk.Space()
    if scene.gravity is not None:
        space.gravity = scene.gravity
    space.iterations = SOLVER_ITERATIONS
    static = space.static_body
    bodies: list[pymunk.Body | None] = []
    for node in scene.nodes:
        if node.fixed:
            bodies.append(None)
            continue
        body = pymunk.Body(node.mass, math.inf)
        body.position = node.position
        space.add(body)
        bodies.append(body)

    def attach(i: int) -> tuple[pymunk.Body, tuple[float, float]]:
        body = bodies[i]
        return (static, scene.nodes[i].position) if body is None else (body, (0.0, 0.0))

    for i, (a, b) in enumerate(tables.members):
        (body_a, anchor_a), (body_b, anchor_b) = attach(a), attach(b)
        # damping 0: the force callback applies the exactly integrated damping instead
        spring = pymunk.DampedSpring(body_a, body_b, anchor_a, anchor_b, 0.0, 0.0, 0.0)
        spring.force_func = spring_force(i)
        limit = pymunk.SlideJoint(body_a, body_b, anchor_a, anchor_b,
                                  float(tables.min_lengths[i]), float(tables.max_lengths[i]))
        limit.error_bias = JOINT_ERROR_BIAS
        space.add(spring, limit)
    for a, b in tables.rigid:
        (body_a, anchor_a), (body_b, anchor_b) = attach(a), attach(b)
        pin = pymunk.PinJoint(body_a, body_b, anchor_a, anchor_b)
        pin.error_bias = JOINT_ERROR_BIAS
        space.add(pin)
    for i, direction in tables.guides:
        start = np.array(scene.nodes[i].position)
        groove = pymunk.GrooveJoint(static, bodies[i], tuple(start - 10 * direction),
                                    tuple(start + 10 * direction), (0.0, 0.0))
        groove.error_bias = JOINT_ERROR_BIAS
        space.add(groove)
    if scene.ground is not None:
        add_ground(space, [body for body in bodies if body is not None], scene.ground)
    return space, bodies


class World(TrussWorld):
    """The adaptive integrator: a pymunk space built from a Scene, stepped in substeps
    chosen at every quarter step from the step's own stiffness bound and shortened near a
    limit, with the member forces in per-member force callbacks (Python).

    State: node positions and velocities (in the pymunk bodies) and the chamber
    pressures ``(n, 2)`` in Pa. ``external_force`` (N, at the apex) is held over a step.
    """

    def __init__(self, scene: Scene, *, taut_margin: float = TAUT_MARGIN, tables: TrussTables | None = None
                 ) -> None:
        """``tables``: the scene's truss tables (``sim.truss.truss_tables``), built here if None."""
        super().__init__(scene, taut_margin=taut_margin, tables=tables)
        self.pressures = np.zeros((len(scene.apams), 2))
        self._build()

    # -- construction ------------------------------------------------------------------
    def _build(self) -> None:
        """The tables' names World's hot path reads (``_build_tables``) and the pymunk space."""
        self._build_tables()
        self._build_space()

    def _build_tables(self) -> None:
        """World's names for the truss tables (``sim.truss``) of its member forces, projection
        and statics (``BatchedWorld`` takes these without World's space)."""
        t = self.tables
        self._member_nodes, self._inverse_mass_list, self._damped = t.member_nodes, t.inverse_mass_list, t.damped
        self._couplings, self._member_table = t.couplings, t.member_table
        self._limit_table, self._projected, self._guide_of = t.limit_table, t.projected, t.guide_of
        self._ground_scale, self._ground_table, self._ground_projected = (t.ground_scale, t.ground_table,
                                                                         t.ground_projected)
        # the compiled kernels' tables: the projection and the impact test are the batch's
        self._kernel, self._free_nodes = kernel_tables(t), np.array(self.free, dtype=np.int64)

    def _build_space(self) -> None:
        self._callback_errors: list[BaseException] = []  # (the force callbacks keep this list)
        self.space, self._bodies = world_space(self.tables, self._spring_force)
        self._free_bodies = [body for body in self._bodies if body is not None]
        # Pressures the callbacks read during a substep, one [p_in, p_out] list per member;
        # the substep length, the apex load, and the member forces of the substep (None
        # until its first spring callback computes them all).
        self._substep_pressures: list[list[float]] = self.pressures.tolist()
        self._substep_length = 0.0
        self._forces: list[float] | None = None
        # the last substep: node velocities at its force evaluation, its length and its
        # damping tensions (None before the first substep from a set state)
        self._previous: tuple[list, float, list[float]] | None = None
        self._overshoot = False
        self._substep_accelerations = self._external_accelerations((0.0, 0.0))
        # Leapfrog bookkeeping: the last substep (None: velocities are true velocities)
        # and the velocity change of the last substep of each body.
        self._kick_step: float | None = None
        self._last_kick: list[tuple[float, float]] | None = [(0.0, 0.0)] * len(self._free_bodies)

    def _external_accelerations(self, apex_force: tuple[float, float]) -> list[tuple[float, float]]:
        """Per node, the acceleration of gravity and the apex load (zero for fixed nodes)."""
        g = (0.0, 0.0) if self.scene.gravity is None else tuple(self.scene.gravity)
        accelerations = [(0.0, 0.0) if w == 0 else g for w in self._inverse_mass_list]
        apex = self.scene.apex
        w = self._inverse_mass_list[apex]
        accelerations[apex] = (accelerations[apex][0] + w * apex_force[0],
                               accelerations[apex][1] + w * apex_force[1])
        return accelerations

    def _member_forces(self) -> list[float]:
        """Every member's force along its axis (N, tension positive) in this substep.

        The model tension at the new positions plus the exactly integrated damping
        (module docstring). Runs once per substep, at its first spring callback, when
        pymunk has moved the positions and not yet kicked the velocities. Scalar code in
        one pass: a truss has a handful of members, where numpy's per-call cost would
        dominate.

        The elongation acceleration ``s`` the damping integrates must include the
        constraint forces (rigid members, guides, a member resting on a limit): without
        them a truss whose constraints carry load settles off its equilibrium, by a
        damping force ``c h s / 2`` that never dies out. So ``s`` is the last substep's
        measured elongation kick over its length, its own damping added back (``W D``),
        which holds every force; the free forces ``s_external - W T`` stand in where
        there is no last substep, or where the kick was an impact (it differs from them
        by more than ``IMPACT_RATIO`` times their size).
        """
        h = self._substep_length
        positions, velocities = self._node_states()
        external = self._substep_accelerations
        pressures = self._substep_pressures
        table = self._member_table
        tensions, units, rates, free, diagonal = [], [], [], [], []
        for k, (a, b, model, c, _, w) in enumerate(table):
            pa, pb = positions[a], positions[b]
            dx, dy = pb[0] - pa[0], pb[1] - pa[1]
            L = math.hypot(dx, dy)
            _, _, low, high = self._limit_table[k]
            if L < low or L > high:
                self._overshoot = True
            ux, uy = (dx / L, dy / L) if L > 0 else (0.0, 0.0)
            p_in, p_out = pressures[k]
            T = model.tension(L, p_in, p_out)
            tensions.append(T)
            va, vb, ea, eb = velocities[a], velocities[b], external[a], external[b]
            units.append((ux, uy))
            rates.append(ux * (vb[0] - va[0]) + uy * (vb[1] - va[1]))
            free.append(ux * (eb[0] - ea[0]) + uy * (eb[1] - ea[1]) - w * T)
            diagonal.append(h * c * w)
        for node, low in self._ground_table:
            if positions[node][1] < low:
                self._overshoot = True
        if not self._damped:
            return tensions
        previous = self._previous
        damping_before = [row[5] * d for row, d in zip(table, previous[2], strict=True)] if previous else None
        couplings = []
        for i, j, weight in self._couplings:
            (uxi, uyi), (uxj, uyj) = units[i], units[j]
            W_ij = (uxi * uxj + uyi * uyj) * weight
            free[i] -= W_ij * tensions[j]
            free[j] -= W_ij * tensions[i]
            if previous:
                damping_before[i] += W_ij * previous[2][j]
                damping_before[j] += W_ij * previous[2][i]
            couplings.append((i, j, W_ij))
        accelerations = free
        if previous:
            velocities_before, h_before, _ = previous
            measured = []
            for (a, b, *_), (ux, uy), wd in zip(table, units, damping_before, strict=True):
                va, vb = velocities[a], velocities[b]
                pa, pb = velocities_before[a], velocities_before[b]
                measured.append((ux * (vb[0] - pb[0] - va[0] + pa[0])
                                 + uy * (vb[1] - pb[1] - va[1] + pa[1])) / h_before + wd)
            if all(abs(m - f) <= IMPACT_RATIO * abs(f) + IMPACT_FLOOR
                   for m, f in zip(measured, free, strict=True)):
                accelerations = measured
        x = [row[4] * r for row, r in zip(table, rates, strict=True)]
        y = [h * row[4] * s for row, s in zip(table, accelerations, strict=True)]
        if len(table) == 1:
            phi, chi = _phi_chi(diagonal[0])
            damping = [phi * x[0] + chi * y[0]]
        else:
            row_sums = diagonal.copy()  # Gershgorin: |S| <= the largest absolute row sum
            off_diagonal = []
            for i, j, W_ij in couplings:
                value = h * table[i][4] * table[j][4] * W_ij
                off_diagonal.append((i, j, value))
                row_sums[i] += abs(value)
                row_sums[j] += abs(value)
            if max(row_sums) <= SERIES_NORM:
                damping = _series_damping(diagonal, off_diagonal, x, y)
            else:
                S = np.diag(diagonal)
                for i, j, value in off_diagonal:
                    S[i, j] = S[j, i] = value
                damping = exponential_damping(S, x, y).tolist()
        damping = [row[4] * d for row, d in zip(table, damping, strict=True)]
        self._previous = (velocities, h, damping)
        return [T + d for T, d in zip(tensions, damping, strict=True)]

    def _spring_force(self, index: int):
        """The pymunk force callback of member ``index``: minus its axial force.

        pymunk prints and swallows exceptions raised here and applies zero force, so the
        callback records them instead and ``step`` raises after the substep.
        """
        errors = self._callback_errors

        def force(spring: pymunk.DampedSpring, distance: float) -> float:
            try:
                if self._forces is None:
                    self._forces = self._member_forces()
                # pymunk's spring force pushes the bodies apart; tension pulls them together.
                return -self._forces[index]
            except BaseException as error:
                errors.append(error)
                return 0.0

        return force

    # -- pickling: pymunk drops custom force functions, so rebuild the space and restore
    # the solver state pymunk does not copy (apam_gym/sim/chipmunk/state.py) ----------------
    def __getstate__(self) -> dict:
        state = {k: v for k, v in self.__dict__.items()
                 if k not in ("space", "_bodies", "_free_bodies", "_substep_pressures",
                              "_callback_errors", "_kick_step", "_last_kick", "_forces",
                              "_substep_length", "_substep_accelerations", "_couplings",
                              "_member_table", "_inverse_mass_list", "_damped",
                              "_limit_table", "_projected", "_guide_of", "_overshoot",
                              "_previous", "_ground_scale", "_ground_table", "_ground_projected", "_kernel",
                              "_free_nodes")}
        state["_leapfrog"] = (self._kick_step, self._last_kick, self._previous)
        state["_node_state"] = (self.positions(), self.velocities())
        # what pymunk carries between steps beyond positions and velocities: the joints'
        # and contacts' warm starts, the bias velocities, the step counter and length
        state["_pymunk_state"] = pymunk_state.save(self.space)
        return state

    def __setstate__(self, state: dict) -> None:
        positions, velocities = state.pop("_node_state")
        leapfrog = state.pop("_leapfrog")
        solver = state.pop("_pymunk_state")
        self.__dict__.update(state)
        self._build()
        self.set_state(positions, velocities, self.pressures)
        self._kick_step, self._last_kick, self._previous = leapfrog
        pymunk_state.restore(self.space, solver)

    # -- state -------------------------------------------------------------------------
    def positions(self) -> np.ndarray:
        """(N, 2) node positions (m)."""
        return np.array([
            node.position if body is None else tuple(body.position)
            for node, body in zip(self.scene.nodes, self._bodies, strict=True)
        ], dtype=float)

    def velocities(self) -> np.ndarray:
        """(N, 2) node velocities (m/s); zero for grounded nodes."""
        return np.array([
            (0.0, 0.0) if body is None else tuple(body.velocity) for body in self._bodies
        ], dtype=float)

    def set_state(self, positions: np.ndarray, velocities: np.ndarray,
                  pressures: np.ndarray) -> None:
        """Place the nodes and set the chamber pressures (fixed nodes keep their place)."""
        for body, position, velocity in zip(self._bodies, positions, velocities, strict=True):
            if body is not None:
                body.position = tuple(position)
                body.velocity = tuple(velocity)
        self.pressures = np.array(pressures, dtype=float).reshape(-1, 2)
        self._substep_pressures = self.pressures.tolist()
        self._kick_step = None
        self._previous = None

    # -- stepping ----------------------------------------------------------------------
    def _node_states(self) -> tuple[list, list]:
        """Node positions and velocities as (x, y) pairs, read once from pymunk."""
        positions, velocities = [], []
        for node, body in zip(self.scene.nodes, self._bodies, strict=True):
            if body is None:
                positions.append(node.position)
                velocities.append((0.0, 0.0))
            else:
                positions.append(body.position)
                velocities.append(body.velocity)
        return positions, velocities

    def substep_length(self, command: np.ndarray | None = None, span: float | None = None
                       ) -> float:
        """Adaptive substep (s) for the next ``span`` seconds (default: one env step).

        Stable for the stiffness the step can reach (``h * omega_max <= STABILITY_MARGIN``),
        and, for every APAM that can reach a length limit within ``span`` (from its current
        rate and the largest acceleration the member forces at its ends, gravity and the
        load can give), short enough that, arriving at the fastest it can, it moves at most
        ``MOTION_FRACTION`` of its stroke per substep (``h v + h^2 a``): that bounds how far
        it overshoots the limit before the joint acts, and how far a soft joint holding it
        there gives way.
        """
        return self._substep_lengths(command, span)[0]

    def _substep_lengths(self, command: np.ndarray | None, span: float | None
                         ) -> tuple[float, float]:
        """``substep_length``, and the largest stable substep (``stability.stable_substep``)."""
        positions, velocities = self._node_states()
        kicks = None
        if self._kick_step is not None and self._last_kick is not None:
            # the last substep's kick, with a factor 2 for the pressures still changing
            kicks = [(0.0, 0.0)] * len(positions)
            for node, (kx, ky) in zip(self.free, self._last_kick, strict=True):
                kicks[node] = (2 * kx / self._kick_step, 2 * ky / self._kick_step)
        return adaptive_substep(self.tables, command, self.pressures, self.scene.time_step if span is None else span,
                                positions, velocities, kicks, self.external_force)

    def step(self, command: np.ndarray, pneumatics: Pneumatics) -> StepReport:
        """Advance one env step toward the commanded chamber pressures (n, 2).

        With fixed substeps the step is one run of ``scene.substeps`` equal substeps. In
        the adaptive mode it is split into ``ADAPTIVE_CHUNKS`` equal parts, each with the
        substep ``substep_length`` chooses at its start (capped so that the whole env
        step takes at most ``scene.max_substeps``).

        pymunk's step is ``x += h v`` then ``v += h a(x)``: a leapfrog whose velocities
        live half a substep ahead of the positions. The spring forces are evaluated at
        the new positions, so each substep applies the chamber pressures of its end
        time. Where the substep changes (and at the start, from a state whose velocities
        are true velocities) the velocities are shifted by ``(h_new - h_old) / 2 * a``,
        ``a`` being the last kick, which keeps the scheme second order; a kick in which a
        length limit acted may be an impact, not an acceleration, and shifts nothing.
        """
        command = pneumatics.clip(command)
        tau = pneumatics.time_constant
        adaptive = self.scene.substeps == 0
        chunks = ADAPTIVE_CHUNKS if adaptive else 1
        span = self.scene.time_step / chunks
        apex_body = self._bodies[self.scene.apex]
        force = tuple(self.external_force) if np.any(self.external_force) else None
        self._substep_accelerations = self._external_accelerations(force or (0.0, 0.0))
        start_pressures = self.pressures
        elapsed, total, failure = 0.0, 0, None
        for _ in range(chunks):
            if adaptive:
                wanted, stable = self._substep_lengths(command, span)
                cap = max(self.scene.max_substeps // chunks, 1)
                substeps = min(max(math.ceil(span / wanted), 1), cap)
            else:
                stable = self.stable_substep_from(command, self._node_states()[0])
                substeps = cap = self.scene.substeps
            h = span / substeps
            lengths = [h] * substeps
            if (adaptive and self._kick_step is not None and self._kick_step != h
                    and self._last_kick is None and self._kick_step < span and substeps > 1):
                # A length limit acted in the last substep. pymunk warm-starts every joint
                # with its last impulse times h_new / h_old: right for a resting contact's
                # force, not for an impact's impulse, which the solver then cannot take
                # back (its accumulator holds the unscaled impulse): an impact followed by
                # a 16x longer substep put 16 J into the triangle in one substep. One
                # substep at the old length first leaves the joints a force-like impulse.
                rest = min(max(math.ceil((span - self._kick_step) / h), 1), cap - 1)
                lengths = [self._kick_step] + [(span - self._kick_step) / rest] * rest
            if max(lengths) > stable:
                needed = chunks * math.ceil(span / stable)
                setting = "max_substeps" if adaptive else "substeps"
                failure = (f"{setting} = {getattr(self.scene, setting)} is too few to integrate "
                           f"this step stably: it needs at least {needed} substeps")
                break
            ends = elapsed + np.cumsum(lengths)
            ends[-1] = elapsed + span
            schedule = relax_pressures(start_pressures, command, ends[:, None, None], tau).tolist()
            for j, (h, pressures) in enumerate(zip(lengths, schedule, strict=True)):
                if self._kick_step is not None and self._kick_step != h:
                    self._shift_velocities((h - self._kick_step) / 2 / self._kick_step)
                self._substep_length = h
                self._substep_pressures = pressures
                self._forces = None
                if force is not None:
                    apex_body.force = force
                # the kick is kept where the next substep may differ in length
                record = j == len(lengths) - 1 or lengths[j + 1] != h
                if record or self._kick_step is None:
                    before = [tuple(b.velocity) for b in self._free_bodies]
                self.space.step(h)
                total += 1
                if self._overshoot:
                    self._project_onto_limits()
                if self._callback_errors:
                    error = self._callback_errors.pop()
                    self._callback_errors.clear()
                    raise RuntimeError("an APAM force callback failed inside pymunk") from error
                position = apex_body.position
                if not (math.isfinite(position.x) and math.isfinite(position.y)):
                    failure = "non-finite node state"
                    break
                if self._kick_step is None:  # the first substep from true velocities
                    self._record_kick(before, h)
                    self._start_leapfrog(h)
                elif record:
                    self._record_kick(before, h)
                self._kick_step = h
            elapsed += span
            self.pressures = np.array(schedule[-1])  # the pressures at the chunk's end
            if failure is not None:
                break
        self._substep_pressures = self.pressures.tolist()
        return StepReport(total, failure or self._check())

    def _project_onto_limits(self) -> None:
        """Move the free nodes back onto the APAM length limits (rigid members onto their
        lengths, nodes up onto the ground): the batch's projection
        (``substep_kernels.project_onto_limits``: Gauss-Seidel sweeps of mass-weighted
        projections, a guided node moving along its guide only). Velocities are left to the
        joints and contacts, which have already stopped the motion into the limit in the
        substep that found it."""
        self._overshoot = False
        positions = np.array(self._node_states()[0], dtype=float)
        k = self._kernel
        project_onto_limits(positions, k.limit_a, k.limit_b, k.limit_low, k.limit_high, k.limit_precision,
                            self.inverse_masses, k.guides, k.guided, k.ground_nodes, k.ground_heights,
                            k.ground_precision, PROJECTION_ITERATIONS)
        for body, node in zip(self._bodies, positions.tolist(), strict=True):
            if body is not None:
                body.position = (node[0], node[1])

    def _record_kick(self, before: list[tuple[float, float]], h: float) -> None:
        """Keep the velocity change of the substep ``h`` just taken, if it was smooth.

        A substep that ended with a member beyond a length limit had that limit's joint
        apply an impulse (pymunk's SlideJoint acts only while violated), and a node in
        the ground had its contact apply one: such a kick may be an impact, not h times
        an acceleration, and is then kept as ``None``: it neither re-centres velocities
        nor estimates accelerations (the next substeps come from the force bounds, as
        from rest). The contact's own direction tells an impact from a resting contact:
        an impact removes the approach speed in one kick, while a member resting on its
        limit (a node resting or sliding on the ground) keeps a rate of ~0 there, its
        joint cancelling the forces that press it on, so its kick along the contact is
        ~0 and the kick is the true acceleration (a truss standing on its disk stacks or
        on a table, the common cases, keeps its measured kicks). An impact is a kick
        along a contact of more than the velocity ``IMPACT_RATIO`` times gravity plus
        ``IMPACT_FLOOR`` gives in one substep.
        """
        positions, _ = self._node_states()
        kicks = np.zeros((len(positions), 2))
        for node, body, (bx, by) in zip(self.free, self._free_bodies, before, strict=True):
            vx, vy = body.velocity
            kicks[node] = vx - bx, vy - by
        gravity = 0.0 if self.scene.gravity is None else math.hypot(*self.scene.gravity)
        landing = h * (IMPACT_RATIO * gravity + IMPACT_FLOOR)  # m/s in one kick
        k = self._kernel
        if kick_was_impact(np.array(positions, dtype=float), kicks, self._free_nodes, k.member_a, k.member_b,
                           self.min_lengths, self.max_lengths, k.has_ground, k.ground_height, landing):
            self._last_kick = None
        else:
            self._last_kick = [tuple(kick) for kick in kicks[self._free_nodes].tolist()]

    def _shift_velocities(self, fraction: float) -> None:
        """v += fraction * (last kick): re-centre the half-step velocities."""
        if self._last_kick is None:
            return
        for body, (kx, ky) in zip(self._free_bodies, self._last_kick, strict=True):
            vx, vy = body.velocity
            body.velocity = (vx + fraction * kx, vy + fraction * ky)

    def _start_leapfrog(self, h: float) -> None:
        """After a first substep taken from true velocities: add the missing half kick.

        The first drift used v(t0) where the leapfrog needs v(t0 + h/2) = v(t0) + h/2 a,
        so the position lacks h^2/2 a and the velocity h/2 a (a ~ the kick / h).
        """
        if self._last_kick is None:
            return
        for body, (kx, ky) in zip(self._free_bodies, self._last_kick, strict=True):
            x, y = body.position
            vx, vy = body.velocity
            body.position = (x + h * kx / 2, y + h * ky / 2)
            body.velocity = (vx + kx / 2, vy + ky / 2)

    def _check(self) -> str | None:
        positions = self.positions()
        if not np.all(np.isfinite(positions)) or not np.all(np.isfinite(self.velocities())):
            return failure_reason(False)
        return failure_reason(True, bool(np.max(np.abs(positions)) > WORKSPACE),
                              self.limit_violation(member_geometry(positions, self.members)[0]),
                              self.ground_violation(positions))

