"""Many trusses of one Scene in one pymunk space, stepped together: the engine of every
integrator (the vector env's world; ``BatchedWorld`` is one truss of it, the single env's
world, ``AdaptiveWorld`` the same at adaptive substeps).

Each node is a point mass (a pymunk body with infinite moment); grounded nodes are points
on the space's static body. Each APAM member's force (the model's tension at the current
length and chamber pressures, ``MemberModel``, plus its axial viscous damping) is
computed by the compiled loop (``substep_loop``, ``substep_kernels.member_forces``) and
applied as body forces; a ``pymunk.SlideJoint`` per member enforces its hard length
limits (the disk stack below, the taut membrane above); rigid members are pin joints;
guided nodes slide in a groove joint; a scene's ground is a joint under every free node
(``joint_table.ground_joint``), frictionless and perfectly inelastic. A member found
beyond a limit by more than ``PROJECTION_SLACK`` of its stroke is projected back onto it
after the substep.

Damping: pymunk's spring damping multiplies the relative velocity by ``exp(-c h / m)``
after the spring force's kick, so it also damps the kick it did not cause: a first-order
error, and with ``c h / m >> 1`` (a light, heavily damped node) it removes the whole kick
and freezes a node that should creep at force over damping. The engine integrates the
damping exactly instead, for the forces held over the substep: in member space, with
``W = G M^-1 G^T`` the inverse mass seen by the member elongations ``r = G v`` and ``s`` the
elongation acceleration of every other force (tensions, gravity, load and the
constraints: read from the last substep's kick), the damping tensions
``c^1/2 [phi(S) c^1/2 r + h chi(S) c^1/2 s]`` with ``S = h c^1/2 W c^1/2``,
``phi(x) = (1 - e^-x) / x`` and ``chi(x) = (x - 1 + e^-x) / x^2`` give the new elongation
rates ``exp(-h W c) r + h phi(h W c) s``: the exact solution of ``r' = s - W c r``. The
leapfrog stays second order (``python -m apam_gym.reports.bench convergence``), and a node
with ``c h / m >> 1`` creeps at ``F / c``. The constraints themselves (rigid members,
guides, limits) are pymunk's joints, solved at the velocity level. A rigid member's pin
corrects its whole length error in the next substep (``truss.RIGID_ERROR_BIAS``), and its
tension is in the free accelerations against which the damping tells a kick from an
impact (``substep_kernels._rigid_tensions``): a truss with one converges at second order
too (the tower, orders 2.1 to 2.2).

Substeps: ``step`` takes ``substeps_per_step`` equal substeps (the scene's fixed count, or
the default from ``stability.default_substeps``); ``advance`` takes any count over any
span, which ``AdaptiveWorld`` chooses.

numba caches the compiled functions by their own file: ``_substeps`` calls
``substep.member_forces`` and ``chipmunk``'s intrinsics and reads its offsets, ``_finish_step`` calls
``substep``'s ``record_kicks``, ``kick_was_impact`` and ``truss_checks``, and a cached copy does not notice
when those files change. Importing the package deletes such a copy
(``apam_gym.compiled_cache``, whose ``COMPILED_DEPENDENCIES`` names those files).

Trusses sit on a grid ``TRUSS_SPACING`` apart; positions in and out are relative to each
truss's own origin.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk

from apam_gym.model.member_model import TAUT_MARGIN
from apam_gym.model.pneumatics import Pneumatics, relaxation_factors
from apam_gym.scene import Scene
from apam_gym.sim.apex_stiffness import apex_stiffnesses
from apam_gym.sim.chipmunk import layout as chipmunk
from apam_gym.sim.chipmunk import state as pymunk_state
from apam_gym.sim.joint_table import limit_joints, truss_joints
from apam_gym.sim.stability import BATCH_STABILITY, RIGID_BATCH_STABILITY, default_substeps, stable_substep_from
from apam_gym.sim.substep_kernels import (
    ForceArguments,
    member_lengths,
    model_tensions,
    truss_checks,
)
from apam_gym.sim.substep_loop import _finish_step, _read_trusses, _substeps
from apam_gym.sim.truss import (
    IMPACT_FLOOR,
    IMPACT_RATIO,
    PROJECTION_ITERATIONS,
    PROJECTION_SLACK,
    SERIES_NORM,
    TrussTables,
    kernel_tables,
    truss_tables,
)
from apam_gym.sim.truss_world import LIMIT_TOLERANCE, WORKSPACE, apex_stiffness_arguments, failure_reason

__all__ = ["BATCH_SOLVER_ITERATIONS", "BATCH_STABILITY", "RIGID_BATCH_STABILITY", "TRUSS_SPACING", "BatchWorld",
           "grid_origins"]

# pymunk's solver iterations in the batch's space (the adaptive world takes
# adaptive_world.ADAPTIVE_SOLVER_ITERATIONS = 20).
# Each iteration visits every joint and contact of every truss: at 64 triangles pymunk took
# 0.43 us of a truss-substep at 10 iterations, 0.21 us at one. On the accuracy bench's
# trajectory (python -m apam_gym.reports.bench accuracy, the "vector env" rows) the RMS apex error
# was the same at 10 as at 20 (tower 0.102 against 0.099 mm, the others within 2 %), and
# at 7 as at 10 (single 0.0183, triangle 0.0410 against 0.0406, tripod 0.0563, tower 0.1035
# against 0.1024 mm); at 5 the triangle's was 13 % larger, at 4 up to 3.5x (tower 0.34 mm).
BATCH_SOLVER_ITERATIONS = 7
# Distance (m) between the origins of neighbouring trusses of a batch: far beyond the
# reach of any of them (the shipped strokes are 13 cm).
TRUSS_SPACING = 2.0


def grid_origins(num_trusses: int) -> np.ndarray:
    """(num_trusses, 2) a batch's truss origins (m): a square grid ``TRUSS_SPACING`` apart,
    row by row."""
    columns = math.ceil(math.sqrt(num_trusses))
    k = np.arange(num_trusses)
    return TRUSS_SPACING * np.stack([k % columns, k // columns], axis=1).astype(float)


class BatchWorld:
    """``num_trusses`` copies of a Scene's truss in one pymunk space.

    State, per truss: node positions and velocities (relative to the truss's origin) and
    chamber pressures ``(num_trusses, n, 2)`` (Pa). ``step(command, load, pneumatics)``
    advances every truss one env step toward its commanded pressures under its apex load.
    """

    def __init__(self, scene: Scene, num_trusses: int, *, taut_margin: float = TAUT_MARGIN,
                 tables: TrussTables | None = None, default_substeps: bool = True,
                 solver_iterations: int = BATCH_SOLVER_ITERATIONS, substeps: int | None = None,
                 origins: np.ndarray | None = None) -> None:
        """``tables``: the scene's truss tables (``sim.truss.truss_tables``; built here if
        None, ``BatchedWorld`` passes its own). ``default_substeps``: whether ``step`` will
        take the batch's default count, which a scene too stiff for its ``max_substeps``
        is refused for here; False for a batch stepped through ``advance`` alone
        (``AdaptiveWorld``'s). ``solver_iterations``: pymunk's constraint iterations per
        substep. ``substeps``: the count instead of the scene's bound's (``sim.robot_batch``).
        ``origins``: (num_trusses, 2) the trusses' places (m), not ``grid_origins``' (a shard's, ``sim.shards``)."""
        if not isinstance(num_trusses, int) or isinstance(num_trusses, bool) or num_trusses < 1:
            raise ValueError(f"num_trusses must be an integer >= 1, got {num_trusses!r}")
        self.scene = scene
        self.num_trusses = N = num_trusses
        self.taut_margin = taut_margin
        self.solver_iterations = solver_iterations
        self.origins = grid_origins(N) if origins is None else np.array(origins, dtype=float).reshape(N, 2)
        self.tables = t = truss_tables(scene, taut_margin) if tables is None else tables
        self.members, self.rigid, self.free = t.members, t.rigid, np.array(t.free, dtype=int)
        self.member_models = t.member_models
        self.min_lengths, self.max_lengths = t.min_lengths, t.max_lengths
        self.stroke = self.max_lengths - self.min_lengths
        n, F = len(self.members), len(self.free)
        self.start_positions = np.array([node.position for node in scene.nodes], dtype=float)
        self.positions = np.repeat(self.start_positions[None], N, axis=0)
        self.velocities = np.zeros_like(self.positions)
        self.pressures = np.zeros((N, n, 2))
        self.apex = scene.apex
        self._apex_free = int(np.flatnonzero(self.free == scene.apex)[0])
        self.gravity = np.zeros(2) if scene.gravity is None else np.array(scene.gravity, dtype=float)
        self._ground_scale = np.array(t.ground_scale)
        self._build_damping(t)
        self._build_models()
        self._build_space()
        self._kick_valid = np.zeros(N, dtype=bool)
        self._last_kick = np.zeros((N, F, 2))
        self._fresh = np.ones(N, dtype=bool)
        self._substep_length: float | None = None  # of the last substep taken
        # the last damped substep's velocities, length and damping tensions (None: none yet)
        self._previous_velocities = np.zeros_like(self.positions)
        self._previous_damping = np.zeros((N, n))
        self._previous_h: float | None = None
        self._overshoot = np.zeros(N, dtype=bool)
        self.load = np.zeros((N, 2))
        self._frozen = np.zeros(N, dtype=bool)
        self.substep_pressures = np.zeros_like(self.pressures)  # the substep's under way (Pa), written by the loop
        self._gravity_accelerations = np.zeros_like(self.positions)  # of every free node
        self._gravity_accelerations[:, self.free] = self.gravity
        self._decay_key: tuple | None = None
        self._default_substeps: int | None = substeps
        # the substep loop, ``substep_loop._substeps``, called once per ``advance`` with its
        # arguments; a caller may put another loop of the same signature in its place (the
        # tests put pymunk's own stepping there, a Python loop of Space.step, which they can
        # observe substep by substep; the speed bench a timed wrapper)
        self.substep_loop = _substeps
        self._build_force_arguments()
        c = self._kernel
        self._kick_constants = (self.min_lengths, self.max_lengths, c.ground_height,
                                IMPACT_RATIO * float(np.hypot(*self.gravity)) + IMPACT_FLOOR)
        # truss_checks' arguments after the truss's tables: its constants, the frozen marks
        # and its outputs (finite, far, beyond, below), kept for _reasons
        self._check_arguments = (self._ground_scale, WORKSPACE, self._frozen, LIMIT_TOLERANCE,
                                 np.empty(N, dtype=bool), np.empty(N, dtype=bool), np.empty(N), np.empty(N))
        self._velocities_at_forces = np.zeros((N, F, 2))  # _finish_step's scratch
        # the compiled statics' constant arguments and its held rows' outputs (apex_stiffness)
        self.statics_arguments = apex_stiffness_arguments(self._kernel, self.tables)
        R = t.constraint_rows
        self._held, self._held_reactions = np.zeros((N, R), dtype=bool), np.zeros((N, R))
        self.default_substeps = default_substeps
        if default_substeps:
            self.substeps_per_step()  # (a scene too stiff for its max_substeps is refused here)

    # -- construction ------------------------------------------------------------------
    def _build_damping(self, t: TrussTables) -> None:
        w = t.inverse_masses
        self._damping = t.damping
        self._damped = bool(np.any(self._damping > 0))
        self._root_damping = np.sqrt(self._damping)
        self._w_diagonal = w[self.members[:, 0]] + w[self.members[:, 1]]
        pairs = [(i, j, weight) for i, j, weight in t.couplings]
        self._pair_i = np.array([p[0] for p in pairs], dtype=int)
        self._pair_j = np.array([p[1] for p in pairs], dtype=int)
        self._pair_weight = np.array([p[2] for p in pairs], dtype=float)
        slack = PROJECTION_SLACK * (t.max_lengths - t.min_lengths)
        self._low_slack, self._high_slack = t.min_lengths - slack, t.max_lengths + slack
        self._ground_slack = (np.zeros(len(self.free)) if self.scene.ground is None
                              else self.scene.ground - PROJECTION_SLACK * np.array(t.ground_scale))

    def _build_models(self) -> None:
        """The truss's tables as the compiled kernels take them (``sim.truss.kernel_tables``)."""
        self._kernel = kernel_tables(self.tables)

    def _build_force_arguments(self) -> None:
        """``substep.member_forces``'s arguments that stay the same objects for the batch's
        life (constants and state arrays updated in place), prepared once for the compiled
        loop, which calls it every substep."""
        c, t = self._kernel, self.tables
        n = len(self.members)
        free_of = np.full(len(self.start_positions), -1, dtype=np.int64)  # a node's index among the free ones
        free_of[self.free] = np.arange(len(self.free))
        self._force_arguments = ForceArguments(
            self.origins, self.free, c.member_a, c.member_b, c.member_group, c.model_scalars, c.model_values,
            c.model_tangents, self._apex_free, self._low_slack, self._high_slack, self._ground_slack,
            c.has_ground, self._damped, self._damping, self._root_damping, self._w_diagonal, self._pair_i,
            self._pair_j, self._pair_weight, *c.rigid_tension_tables, np.zeros((4 + len(c.rigid_a), len(c.rigid_a))),
            IMPACT_RATIO, IMPACT_FLOOR, SERIES_NORM, c.limit_a, c.limit_b, c.limit_low, c.limit_high,
            c.limit_precision, t.inverse_masses, c.guides, c.guided, c.ground_nodes, c.ground_heights,
            c.ground_precision, PROJECTION_ITERATIONS, self._fresh, self._frozen, self._previous_velocities,
            self._previous_damping, self.positions, self.velocities, self._write_forces, self._overshoot,
            self._write_positions, self._landed, free_of, np.empty((11, n)), np.empty(len(self._pair_i)),
            np.empty((len(self.start_positions), 2)))

    def _build_space(self) -> None:
        space = pymunk.Space()
        space.gravity = tuple(self.gravity)
        space.iterations = self.solver_iterations
        if hasattr(space, "solver_mode"):  # pymunk >= 7.4: its baseline contact solver, whatever its default
            # (the accelerated one, which it may take in a step without constraints, as
            # _select_joints can leave one, orders the contacts otherwise)
            space.solver_mode = pymunk.SolverMode.BASELINE
        # per truss, its pymunk objects (``joint_table.truss_joints``): its free nodes' bodies,
        # its joints (members, rigid members, guides) and its ground joints (one per free node)
        self.bodies: list[list[pymunk.Body]] = []
        self.joints: list[list[pymunk.Constraint]] = []
        self.ground_joints: list[list[pymunk.SlideJoint]] = []
        for origin in self.origins:
            bodies, joints, ground = truss_joints(space, self.tables, origin)
            self.bodies.append(bodies)
            self.joints.append(joints)
            self.ground_joints.append(ground)
        self.space = space
        # every node body's cpBody, truss-major (record k * F + j: free node j of truss k):
        # the compiled substep loop reads and writes them in place (apam_gym.sim.chipmunk.layout)
        chipmunk.check_layout()
        self._body_addresses = chipmunk.body_addresses([body for bodies in self.bodies for body in bodies])
        self._space_address = chipmunk.address(space._space)
        self._step_address = chipmunk.space_step_address()
        self.limit_joints = limit_joints(space, self.bodies, self.joints, self.ground_joints, self.members,
                                          self.rigid, self.free, self.origins, self.start_positions,
                                          self.min_lengths, self.max_lengths, self._ground_scale)
        # per truss, the addresses of its pymunk state a reset clears (its warm starts)
        self._warm_starts = np.array([pymunk_state.warm_start_addresses(ground + joints, bodies)
                                      for ground, joints, bodies in zip(self.ground_joints, self.joints,
                                                                        self.bodies, strict=True)],
                                     dtype=np.int64)
        R = len(self._body_addresses)
        self._substep_records = np.zeros((R, 4))
        self._write_forces = np.zeros((R, 2))
        self._write_positions = np.zeros((R, 2))
        self._landed = np.zeros(R, dtype=bool)
        # per record, the guide of its node (zero and False for unguided nodes)
        self._row_guides = np.zeros((R, 2))
        self._row_guided = np.zeros(R, dtype=bool)
        guide_of = self.tables.guide_of
        for j, node in enumerate(self.free.tolist()):
            if node in guide_of:
                self._row_guides[j::len(self.free)] = guide_of[node]
                self._row_guided[j::len(self.free)] = True

    def _restore_constraints(self) -> None:
        """Point the space at its own constraint array again (the loop does, unless it
        raised)."""
        chipmunk.set_word(self.limit_joints.slot, self.limit_joints.own)

    # -- state -------------------------------------------------------------------------
    def _write(self, positions: np.ndarray, velocities: np.ndarray) -> None:
        """Write (N, F, 2) free-node positions and velocities into pymunk, every body's
        angle and spin zeroed (``chipmunk.write_bodies``)."""
        state = np.concatenate([positions + self.origins[:, None, :], velocities], axis=2)
        chipmunk.write_bodies(self._body_addresses, np.ascontiguousarray(state.reshape(-1, 4)))

    def _sync(self) -> None:
        """The full (N, nodes, 2) state arrays from pymunk."""
        _read_trusses(self._body_addresses, self.origins, self.free, self.positions, self.velocities)

    def set_state(self, trusses: np.ndarray, positions: np.ndarray, velocities: np.ndarray,
                  pressures: np.ndarray) -> None:
        """Place trusses ``trusses`` (indices) anew: node positions and velocities
        ``(len, nodes, 2)`` (fixed nodes keep their place) and pressures ``(len, n, 2)``.
        Their joints' warm starts are cleared (a fresh start); the others go on as they are."""
        trusses = np.asarray(trusses, dtype=int)
        if trusses.size == 0:
            return
        for name, value in (("positions", positions), ("velocities", velocities), ("pressures", pressures)):
            if not np.isfinite(value).all():
                raise ValueError(f"{name} must be finite, got {value!r}")
        self._sync()
        self.positions[trusses[:, None], self.free] = np.asarray(positions)[:, self.free]
        self.velocities[trusses[:, None], self.free] = np.asarray(velocities)[:, self.free]
        self.pressures[trusses] = pressures
        self._write(self.positions[:, self.free], self.velocities[:, self.free])
        chipmunk.clear_words(self._warm_starts[trusses])  # a fresh space's warm starts
        static = self.space.static_body  # (still, unless a joint the batch did not build gave it a NaN impulse)
        if not (np.isfinite(static.velocity).all() and math.isfinite(static.angular_velocity)):
            static.velocity, static.angular_velocity = (0.0, 0.0), 0.0
        self._fresh[trusses] = True
        self._kick_valid[trusses] = False
        self._frozen[trusses] = False
        self._previous_damping[trusses] = 0.0  # no damping history

    # arrays of the batch's state between steps (beyond pymunk's), restored in place: the
    # compiled loop's prepared arguments hold them
    _STATE_ARRAYS = ("positions", "velocities", "pressures", "load", "_kick_valid", "_last_kick", "_fresh",
                     "_frozen", "_overshoot", "_previous_velocities", "_previous_damping")

    def dynamic_state(self) -> dict:
        """Everything the batch carries from one step to the next, as plain data: its
        state arrays, its leapfrog's last substep lengths and pymunk's solver state
        (``pymunk_state.save``: warm starts, bias velocities, contacts). A batch built
        anew from the same scene continues bit for bit after ``restore_dynamic_state``."""
        self._sync()
        state = {name: getattr(self, name).copy() for name in self._STATE_ARRAYS}
        state["substep_lengths"] = (self._substep_length, self._previous_h)
        state["solver"] = pymunk_state.save(self.space)
        return state

    def __getstate__(self) -> dict:
        """A copy is a new batch of the same scene in the same state: pymunk's space and the
        addresses of its bodies, which the compiled loop writes through, are rebuilt."""
        return {"scene": self.scene, "num_trusses": self.num_trusses, "taut_margin": self.taut_margin,
                "default_substeps": self.default_substeps, "solver_iterations": self.solver_iterations,
                "substeps": self._default_substeps, "tables": self.tables, "origins": self.origins,
                "state": self.dynamic_state()}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["scene"], state["num_trusses"], taut_margin=state["taut_margin"],
                      default_substeps=state["default_substeps"], solver_iterations=state["solver_iterations"],
                      substeps=state["substeps"], tables=state["tables"], origins=state.get("origins"))
        self.restore_dynamic_state(state["state"])

    def restore_dynamic_state(self, state: dict) -> None:
        """Take up ``dynamic_state``'s state (of a batch of the same scene and size)."""
        for name in self._STATE_ARRAYS:
            getattr(self, name)[...] = state[name]
        self._substep_length, self._previous_h = state["substep_lengths"]
        self._write(self.positions[:, self.free], self.velocities[:, self.free])
        pymunk_state.restore(self.space, state["solver"])

    def lengths(self, positions: np.ndarray | None = None) -> np.ndarray:
        """(N, n) APAM lengths (m)."""
        if positions is None:
            positions = self.positions
        else:
            positions = np.ascontiguousarray(positions, dtype=float)
            if positions.ndim != 3 or positions.shape[1:] != self.positions.shape[1:]:
                raise ValueError(f"positions must have shape (M, nodes, 2) = (M, {self.positions.shape[1]}, 2), "
                                 f"got {positions.shape}")
        lengths = np.empty((positions.shape[0], len(self.members)))
        member_lengths(positions, self._kernel.member_a, self._kernel.member_b, lengths)
        return lengths

    def tensions(self, lengths: np.ndarray, pressures: np.ndarray) -> np.ndarray:
        """(M, n) model tensions (N) at lengths (M, n) and pressures (M, n, 2)."""
        return self.tensions_and_stiffnesses(lengths, pressures)[0]

    def tensions_and_stiffnesses(self, lengths: np.ndarray, pressures: np.ndarray
                                 ) -> tuple[np.ndarray, np.ndarray]:
        """(M, n) model tensions (N) and axial stiffnesses (N/m): ``MemberModel``'s, in
        one compiled pass (``substep.model_tensions``)."""
        lengths = np.ascontiguousarray(lengths, dtype=float)
        tensions, stiffnesses = np.empty_like(lengths), np.empty_like(lengths)
        c = self._kernel
        model_tensions(lengths, np.ascontiguousarray(pressures, dtype=float), c.member_group, c.model_scalars,
                       c.model_values, c.model_tangents, tensions, stiffnesses)
        return tensions, stiffnesses

    def apex_stiffness(self, directions: np.ndarray) -> np.ndarray:
        """(N,) model apex stiffness (N/m) of every truss along its unit direction (N, 2).

        ``TrussWorld.apex_stiffness`` for all trusses in one compiled call
        (``sim.apex_stiffness.apex_stiffnesses``, which answers for one truss too): the
        contact candidates, their reactions with the rigid members' and guides' from the
        least-squares statics (here the
        normal equations, rows of non-candidates masked out), the active set dropping the
        most wrong contact until every reaction holds; then the tangent stiffness and the
        compliance along the direction under the held constraints (``inf`` where the
        constraints alone hold the apex along it). Where those systems are exactly singular
        (dependent contacts, a mechanism), the least-squares and null-space forms.
        """
        directions = np.ascontiguousarray(directions, dtype=float)
        stiffness = np.empty(self.num_trusses)
        apex_stiffnesses(self.positions, self.pressures, np.ascontiguousarray(self.load), directions,
                         *self.statics_arguments, stiffness, self._held, self._held_reactions)
        return stiffness

    def substeps_per_step(self) -> int:
        """The batch's substeps per env step (the module docstring). The default count
        may not exceed the scene's ``max_substeps``: a scene that stiff is refused when
        the batch is built (a ValueError naming the count), rather than stepped at
        whatever count its bound asks for."""
        if self.scene.substeps > 0:
            return self.scene.substeps
        if self._default_substeps is not None:
            return self._default_substeps
        count, margin = default_substeps(self.tables, self.taut_margin)
        if count > self.scene.max_substeps:
            raise ValueError(
                f"scene {self.scene.name!r}: the batch's substeps for it are {count} per env step (h omega = "
                f"{margin} at the bound on the largest frequency of any of its states), more than max_substeps = "
                f"{self.scene.max_substeps}: raise max_substeps (an integer in [1, 100000]) or shorten time_step")
        self._default_substeps = count
        return count

    # -- stepping ----------------------------------------------------------------------
    def _decays(self, substeps: int, span: float, time_constant: np.ndarray) -> np.ndarray:
        """(substeps, n, 2) ``relax_pressures``'s factors ``exp(-t_j / tau)`` at every
        substep's end ``t_j = j span / substeps`` (the last one ``span`` exactly), per
        chamber: the pressures of substep j are ``command + (start - command) * decay[j]``,
        computed in the compiled loop. Kept for the last (substeps, span, tau)."""
        key = (substeps, span, time_constant.tobytes())
        if self._decay_key != key:
            ends = (np.arange(1, substeps + 1) * (span / substeps))[:, None, None]
            ends[-1] = span
            self._decay = relaxation_factors(ends, time_constant)
            self._decay_key = key
        return self._decay

    def step(self, command: np.ndarray, load: np.ndarray, pneumatics: Pneumatics
             ) -> tuple[int, list[str | None]]:
        """One env step of every truss toward ``command`` (N, n, 2) Pa under apex
        ``load`` (N, 2) N, at the batch's substeps (``substeps_per_step``). Returns the
        substeps taken and, per truss, why its state cannot go on (``check``; with a fixed
        ``substeps``, also a substep too long for the stability of its step), or None:
        such a truss must be placed anew."""
        command = pneumatics.clip(command)
        substeps = self.substeps_per_step()
        reasons = self.advance(command, load, pneumatics, substeps, self.scene.time_step)
        if self.scene.substeps > 0:
            for k in np.flatnonzero(self._unstable(command, self.scene.time_step / substeps)).tolist():
                reasons[k] = reasons[k] or (
                    f"substeps = {substeps} is too few to integrate this step stably")
        return substeps, reasons

    def advance(self, command: np.ndarray, load: np.ndarray, pneumatics: Pneumatics, substeps: int,
                span: float) -> list[str | None]:
        """``substeps`` equal substeps over ``span`` seconds of every truss toward
        ``command`` (N, n, 2) Pa, within the chamber limits (``Pneumatics.clip``'s), under
        apex ``load`` (N, 2) N: ``step`` is one over an env step, ``AdaptiveWorld`` takes
        several of its own lengths. The chambers relax exactly over the span from their
        pressures at its start. Returns, per truss, ``check``'s reason or None. Where the
        substep differs from the last one taken, the velocities are first re-centred by
        the last smooth kick (the leapfrog's half-step velocities)."""
        self.load = np.array(load, dtype=float).reshape(self.num_trusses, 2)  # (a copy: kept over the step)
        self.span = span  # (s: of the advance under way, or the last)
        h = span / substeps
        self._sync()
        self.step_start = (self.positions.copy(), self.velocities.copy())
        self.start_pressures = self.pressures.copy()
        self._frozen[:] = False
        external = self._external_accelerations()
        if self._substep_length is not None and self._substep_length != h:
            self._shift_velocities((h - self._substep_length) / 2 / self._substep_length)
        previous_h = -1.0 if self._previous_h is None else self._previous_h
        if self.space.sleep_time_threshold != math.inf:
            raise ValueError("a BatchWorld's space must not sleep (sleep_time_threshold must stay inf): "
                             "its substep loop leaves idle joints out of pymunk's constraint array")
        self.limit_joints.contacts[0] = bool(self.space.shapes)  # (shapes added since it was built)
        try:
            previous_h = self.substep_loop(self._step_address, self._space_address, self._body_addresses, substeps,
                                           h, self.start_pressures, command,
                                           self._decays(substeps, span, pneumatics.time_constant),
                                           self.substep_pressures, self.load, external, previous_h,
                                           self.step_start[0], self._substep_records, self._row_guides,
                                           self._row_guided, self._kick_constants, self._force_arguments,
                                           self.limit_joints)
        except BaseException:
            self._restore_constraints()
            raise
        self._previous_h = None if previous_h < 0 else previous_h
        self._fresh[:] = False
        self._substep_length = h
        self.pressures = self.substep_pressures.copy()  # the last substep's: the span's end
        c = self._kernel
        landing = h * self._kick_constants[3]
        failing = _finish_step(self._body_addresses, self.origins, self.free, self.positions, self.velocities,
                               self._velocities_at_forces, c.member_a, c.member_b, self.min_lengths,
                               self.max_lengths, c.has_ground, c.ground_height, landing, self._last_kick,
                               self._kick_valid, *self._check_arguments)
        return self._reasons(failing)

    @property
    def substep_length(self) -> float | None:
        """The length (s) of the last substep taken (None before the first)."""
        return self._substep_length

    def kick_accelerations(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, nodes, 2) every node's velocity change in the last substep over its length
        (zero for fixed nodes), and (N,) whether it was smooth: False after an impact (a
        kick in which a length limit or the ground acted along its contact) and for a
        truss placed anew that has not stepped since."""
        accelerations = np.zeros_like(self.positions)
        if self._substep_length is not None:
            accelerations[:, self.free] = self._last_kick / self._substep_length
        return accelerations, self._kick_valid & ~self._fresh

    def kick_was_impact(self) -> np.ndarray:
        """(N,) whether the last substep's kick was an impact (``kick_accelerations``' not
        smooth, on a truss that has stepped since it was placed)."""
        return ~self._kick_valid & ~self._fresh

    def _external_accelerations(self) -> np.ndarray:
        """(N, nodes, 2) every node's acceleration from gravity and the apex ``load``."""
        external = self._gravity_accelerations.copy()
        external[:, self.apex] += self.load / self.tables.masses[self.apex]
        return external

    def _shift_velocities(self, fraction: float) -> None:
        """v += fraction * (last kick) for trusses whose last kick was smooth (on the state
        ``step`` has just read)."""
        shift = fraction * np.where(self._kick_valid[:, None, None], self._last_kick, 0.0)
        self._write(self.positions[:, self.free], self.velocities[:, self.free] + shift)

    # -- checks ------------------------------------------------------------------------
    def check(self) -> list[str | None]:
        """Per truss, why its state cannot go on (``failure_reason``'s reasons), or None."""
        c = self._kernel
        return self._reasons(truss_checks(self.positions, self.velocities, self.free, c.member_a, c.member_b,
                                          self.min_lengths, self.max_lengths, c.has_ground, c.ground_height,
                                          *self._check_arguments))

    def _reasons(self, failing: int) -> list[str | None]:
        """``check``'s reasons from ``truss_checks``'s results (``_check_arguments``) and its
        count of failing trusses."""
        reasons: list[str | None] = [None] * self.num_trusses
        if failing == 0:
            return reasons
        finite, far, beyond, below = self._check_arguments[-4:]
        for k in np.flatnonzero(~finite | self._frozen | far | (beyond > LIMIT_TOLERANCE)
                                | (below > LIMIT_TOLERANCE)).tolist():
            reasons[k] = failure_reason(bool(finite[k] and not self._frozen[k]), bool(far[k]), float(beyond[k]),
                                        float(below[k]))
        return reasons

    def _unstable(self, command: np.ndarray, h: float) -> np.ndarray:
        """(N,) trusses for which ``h`` is longer than their step's stable substep
        (``stable_substep_from`` at the step's start, the fixed-count case only)."""
        out = np.zeros(self.num_trusses, dtype=bool)
        for k, (positions, start_pressures) in enumerate(zip(self.step_start[0], self.start_pressures,
                                                             strict=True)):
            out[k] = h > stable_substep_from(self.tables, command[k], positions.tolist(), start_pressures)
        return out


