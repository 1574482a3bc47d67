"""Many trusses of one Scene in one pymunk space, stepped together: the vector env's world.

The physics is ``World``'s (apam_gym/sim/world.py), vectorised over trusses: the model
tensions of the tabulated ``MemberModel``, the exactly integrated member damping (its
elongation acceleration read from the last substep's kick unless that kick was an
impact), ``SlideJoint`` length limits, pin joints for rigid members, groove joints for
guides, World's frictionless, perfectly inelastic ground, and the projection of a member
found beyond a limit back onto it. What differs is how the member forces reach pymunk,
how the ground is built and how long a substep is:

- **One compiled loop per env step for the whole batch** (``_substeps``). Before each of
  pymunk's substeps it reads every node body's position, velocity and contact bias
  velocity in place (``apam_gym.sim.chipmunk.layout``), computes the positions pymunk's position
  update is about to reach, every truss's member forces there in one compiled call
  (``substep.member_forces``), and writes them as body forces; then it calls
  ``cpSpaceStep`` itself. pymunk moves every body first and sums the body forces into
  the velocities after its constraints' pre-step, so the forces are evaluated at the
  new positions, as ``World``'s per-member callbacks evaluate them, and the scheme is
  the same leapfrog: bit for bit what a force callback inside pymunk's step gives
  (tests/test_vector_env.py), without a Python call per substep. pymunk moves no
  position after that, so the same call also projects an overshooting truss onto its
  limits, and the loop writes those positions back once the substep is done.
- **An idle length limit is left out of pymunk's step.** A member's ``SlideJoint`` acts
  only while its length is outside its limits: inside them pymunk's pre-step zeroes its
  impulse and direction, and its impulses are then exactly zero, yet pymunk still pays
  its pre-step (a ``pow`` among it) and its solver iterations every substep. The loop
  hands pymunk's step an array of the space's constraints without every member joint
  that was inside its limits at the last substep and will be inside them, by more than
  ``IDLE_MARGIN`` of its stroke, at the positions this substep's pre-step reads
  (``_select_joints``): the step does the same arithmetic on every body, in the same
  order, as with all of them (tests/test_vector_env.py holds the loop to pymunk's own
  API bit for bit). Most member joints are idle most of the time.
- **The ground is a joint under every free node** (``ground_joint``), not World's
  contact shapes. pymunk's contact of a circle with a segment costs it about 0.3 us a
  node-substep (its collision detection, arbiter bookkeeping and contact solve): more
  than half of a triangle's substep when its apex rests on the ground, as it mostly does
  in training. The joint is the same constraint: a ``SlideJoint`` from an anchor
  ``GROUND_ANCHOR_DEPTH`` under the node to the node, acting while the node is below the
  ground (the contact's overlap) on its vertical velocity alone (the loop moves the anchor
  under the node's position before each substep, so the joint is vertical to the last
  bit: frictionless), without position correction of its own (``max_bias`` 0): the loop
  corrects a depth below ``GROUND_SLOP`` as the contact does, by a bias velocity that the
  next position update spends (``v_bias``, the contact's split impulse, at the collision
  bias rate). The node comes to rest a slop deep, inside the joint's reach, as on the
  contact. A joint above the ground is idle and left out of the step like a member's; a
  joint on the ground whose node no other joint acts on in the substep (its members'
  joints idle, no rigid member or guide) is left out too, and the loop stops the node's
  velocity into the ground itself, which is what pymunk's iterations do with a
  constraint alone (``_stop_lone_ground_nodes``): a grounded truss whose members are
  inside their limits, as in training they mostly are, then costs pymunk's solver
  nothing.
- **A guide alone is the loop's too.** A guide's ``GrooveJoint`` acts in every state, on
  the velocity across its groove; where no other joint acts at its node in the substep
  (its members' and ground joints idle, no rigid member, the node between the groove's
  ends) it is left out of pymunk's step, and the loop sets that velocity to the joint's
  bias velocity, which is what pymunk's iterations reach with it alone
  (``_hold_lone_guided_nodes``): the single's mass, whose member is mostly inside its
  limits, then costs pymunk's solver nothing either.
- **One substep length for the batch, fixed per scene.** ``substeps = 0`` (the default)
  takes ``ceil(time_step * omega_scene / BATCH_STABILITY)`` equal substeps per env step
  (``RIGID_BATCH_STABILITY`` with rigid members),
  ``omega_scene`` a bound on the largest natural frequency the scene can reach in any
  state (every length between its limits, every pressure within the chamber limits:
  ``scene_omega_bound``). Every truss is then stable in every state, so none makes the
  others take more substeps, and none fails for want of them. The margin was chosen on
  the accuracy bench (``python -m apam_gym.reports.bench accuracy`` prints the row): a fixed
  count leaves contact timing to the projection, where ``World``'s adaptive substeps
  shorten near a limit.
- **A failure stays with its truss.** A truss whose state turns non-finite is frozen
  at its step's start for the rest of the step (its forces zero, its bodies held), so that
  the shared space never sees a NaN, and reported failed; ``check`` names the failures of
  the others (a limit's joint or the ground given way, the workspace left), as
  ``World._check`` does.
- **A truss placed anew starts as World does**: its first substep from its true
  velocities, then the leapfrog's missing half kick from that substep's measured kick,
  the member damping integrated exactly in it (``_start_leapfrog``).

``BatchedWorld`` is one truss of this engine with World's interface: the single env's
world (``ApamEnv(integrator="batch")``, the default).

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
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pymunk
from numba import njit

from apam_gym.model.pneumatics import Pneumatics, relaxation_factors
from apam_gym.model.statics import HELD_TOLERANCE, MECHANISM_RESIDUAL, REDUCED_RCOND
from apam_gym.scene import Scene
from apam_gym.sim.apex_stiffness import apex_stiffnesses
from apam_gym.sim.chipmunk import layout as chipmunk
from apam_gym.sim.chipmunk import state as pymunk_state
from apam_gym.sim.substep_kernels import (
    MODEL_FIELDS,
    ForceArguments,
    kick_was_impact,
    member_forces,
    member_lengths,
    model_tensions,
    record_kicks,
    truss_checks,
)
from apam_gym.sim.world import (
    CONTACT_FRACTION,
    GROUND_SLOP,
    IMPACT_FLOOR,
    IMPACT_RATIO,
    JOINT_ERROR_BIAS,
    LIMIT_TOLERANCE,
    PROJECTION_ITERATIONS,
    PROJECTION_SLACK,
    REACTION_TOLERANCE,
    SERIES_NORM,
    TAUT_MARGIN,
    WORKSPACE,
    StepReport,
    World,
)

__all__ = ["BATCH_SOLVER_ITERATIONS", "BATCH_STABILITY", "GROUND_ANCHOR_DEPTH", "IDLE_MARGIN", "RIGID_BATCH_STABILITY",
           "TRUSS_SPACING", "BatchWorld", "BatchedWorld", "LimitJoints", "ground_joint", "scene_omega_bound"]

# h * omega_scene of the batch's default substeps (the leapfrog is stable below 2, and
# omega_scene bounds the frequency of every state, so every truss stays below 1.8), and of
# a scene with rigid members, whose pin joints make the scheme first order. On the accuracy
# bench's trajectory (python -m apam_gym.reports.bench accuracy, the "vector env" rows), RMS apex
# error: 1.8 gives single 0.018, triangle 0.041, tripod 0.056 mm at 19, 24 and 23 substeps
# (1.5: 0.019, 0.028, 0.020 at 22, 29, 27; 1.95: 0.026, 0.048, 0.074; 1.0: 0.008, 0.013,
# 0.015 at 1.5x the substeps of 1.5), against the bound of 0.5 mm; the tower's
# contact-rich rocking took 0.52 mm at 1.0 and 8.6 mm at 0.75 but 0.13 to 0.24 mm at every
# margin from 0.45 to 0.6 (0.10 at 0.5).
BATCH_STABILITY = 1.8
RIGID_BATCH_STABILITY = 0.5
# pymunk's solver iterations in the batch's space (World takes world.SOLVER_ITERATIONS = 20).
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
# Depth (m) of a ground joint's anchor under its node (``ground_joint``): any length beyond
# the deepest a node goes before the batch reports the ground given way (a fraction of a
# stroke: below its anchor the joint would push it down); at 1 m its length rounds to
# 1e-16 m.
GROUND_ANCHOR_DEPTH = 1.0
# Fraction of a member's stroke next to each of its limits where the loop does not count
# its SlideJoint idle (``_select_joints``): idle is strictly inside both limits by more than
# this. The loop's length of the joint differs from the one pymunk's pre-step computes from
# the same positions by rounding alone, some 1e-17 m (1e-16 of a stroke); 1e-9 of a 13 cm
# stroke is 0.13 nm. A ground joint is idle above the ground by this fraction of its
# node's ground scale (World's: the shortest stroke of its members), where its length
# rounds to 1e-16 m.
IDLE_MARGIN = 1e-9
_SAMPLES = 4001  # lengths per member on which scene_omega_bound takes the model's maximum
_GRID = 401  # lattice points per axis of a single free node's positions (scene_omega_bound)
_GRID_MARGIN = 1.05  # on omega^2, for member directions between lattice points
# the default substeps per (scene, taut margin): scene_omega_bound takes milliseconds, and
# every env built of a scene builds a batch of it. The _DEFAULT_SUBSTEPS_KEPT scenes used
# last are kept (a program that builds a new scene per episode must not grow it without
# bound); a use moves a scene to the end of the dict's order.
_DEFAULT_SUBSTEPS: dict[tuple[Scene, float], int] = {}
_DEFAULT_SUBSTEPS_KEPT = 64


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
        tension = max(abs(low[0]), abs(high[0])) * model._area + gap * np.abs(slope)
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
    tangent stiffness lies between minus and plus its block: ``World._omega_bound``). Each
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


@dataclass(frozen=True)
class _SubstepConstants:
    """A scene's constants as ``substep``'s compiled functions take them (arrays)."""

    member_a: np.ndarray  # (n,) end nodes of every APAM
    member_b: np.ndarray
    member_group: np.ndarray  # (n,) row of its MemberModel in the model tables
    model_scalars: np.ndarray  # (models, len(MODEL_FIELDS))
    model_values: np.ndarray  # (models, intervals + 1) dV/dl table
    model_tangents: np.ndarray
    limit_a: np.ndarray  # (limits,) the projected lengths: APAMs, then rigid members
    limit_b: np.ndarray
    limit_low: np.ndarray
    limit_high: np.ndarray
    limit_precision: np.ndarray
    guides: np.ndarray  # (nodes, 2) a guided node's unit direction (zero elsewhere)
    guided: np.ndarray  # (nodes,) bool
    ground_nodes: np.ndarray  # (F or 0,) the ground's projection
    ground_heights: np.ndarray
    ground_precision: np.ndarray
    rigid_a: np.ndarray  # (rigid,) end nodes of every rigid member
    rigid_b: np.ndarray
    guide_nodes: np.ndarray  # (guides,) in World.guides' order
    guide_directions: np.ndarray  # (guides, 2) their unit directions
    weights: np.ndarray  # (F, 2) every free node's weight (N)
    has_ground: bool
    ground_height: float  # (m; 0 without a ground)


def _substep_constants(world: World, models: list, member_group: np.ndarray) -> _SubstepConstants:
    """``world``'s members, models, limits, guides and ground packed for ``substep``."""
    scalars = [[model.apam.radius, model.apam.membrane_length, model._u0, model._du,
                model.intervals, model._taut_cell_length, model._taut_slope, model._taut_curvature,
                model._area, model._cells] for model in models]
    assert len(scalars[0]) == len(MODEL_FIELDS)
    limits = np.array([limit[:2] for limit in world._projected], dtype=np.int64).reshape(-1, 2)
    bounds = np.array([limit[2:] for limit in world._projected], dtype=float).reshape(-1, 3)
    guides = np.zeros((len(world.scene.nodes), 2))
    guided = np.zeros(len(world.scene.nodes), dtype=bool)
    for node, direction in world._guide_of.items():
        guides[node], guided[node] = direction, True
    ground = np.array(world._ground_projected, dtype=float).reshape(-1, 3)
    return _SubstepConstants(
        member_a=world.members[:, 0].astype(np.int64), member_b=world.members[:, 1].astype(np.int64),
        member_group=member_group, model_scalars=np.array(scalars, dtype=float),
        model_values=np.array([model._value_array for model in models]),
        model_tangents=np.array([model._tangent_array for model in models]),
        limit_a=limits[:, 0].copy(), limit_b=limits[:, 1].copy(), limit_low=bounds[:, 0].copy(),
        limit_high=bounds[:, 1].copy(), limit_precision=bounds[:, 2].copy(), guides=guides, guided=guided,
        ground_nodes=ground[:, 0].astype(np.int64), ground_heights=ground[:, 1].copy(),
        ground_precision=ground[:, 2].copy(), rigid_a=world.rigid[:, 0].astype(np.int64),
        rigid_b=world.rigid[:, 1].astype(np.int64),
        guide_nodes=np.array([node for node, _ in world.guides], dtype=np.int64),
        guide_directions=np.array([direction for _, direction in world.guides], dtype=float).reshape(-1, 2),
        weights=world.gravity_forces()[np.asarray(world.free, dtype=int)], has_ground=world.scene.ground is not None,
        ground_height=0.0 if world.scene.ground is None else float(world.scene.ground))


def ground_joint(static_body: pymunk.Body, body: pymunk.Body, height: float) -> pymunk.SlideJoint:
    """The ground at ``height`` (m) under ``body`` as a joint: a ``SlideJoint`` from an
    anchor ``GROUND_ANCHOR_DEPTH`` under the body (on ``static_body``) to the body, that
    depth its least length and no greatest. It acts while the body is below the ground,
    and with ``max_bias`` 0 only on the velocity into it: perfectly inelastic, and
    frictionless while the anchor is under the body (``BatchWorld``'s loop moves it there
    before every substep). Its ``error_bias`` is the joints' (``JOINT_ERROR_BIAS``), unused
    without a bias."""
    x = body.position.x
    joint = pymunk.SlideJoint(static_body, body, (x, height - GROUND_ANCHOR_DEPTH), (0.0, 0.0),
                              GROUND_ANCHOR_DEPTH, math.inf)
    joint.error_bias = JOINT_ERROR_BIAS
    joint.max_bias = 0.0
    return joint


class LimitJoints(NamedTuple):
    """The space's constraints as ``_select_joints`` hands them to pymunk's step: C of
    them, in the order cpSpaceStep runs them (``pymunk_state.constraint_array``)."""

    slot: int  # address of the space's constraints pointer
    own: int  # address of the space's own struct cpArray of them
    header: int  # address of ``words``: the struct cpArray the loop points the space at
    words: np.ndarray  # (2,) int64: num and max (two C ints, ``counts``), the address of ``elements``
    counts: np.ndarray  # (2,) int32 view of words[0]: num and max
    elements: np.ndarray  # (C,) int64: the constraints pymunk's next step runs
    addresses: np.ndarray  # (C,) int64: every constraint of the space
    member: np.ndarray  # (C,) bool: a member's SlideJoint (these and the ground's may be idle)
    ground: np.ndarray  # (C,) bool: a ground joint (``ground_joint``; its node is its record_b)
    record_a: np.ndarray  # (C,) int64: the body record of its first end, -1 for a fixed node
    record_b: np.ndarray
    anchor_a: np.ndarray  # (C, 2) a fixed end's position in the space (a ground joint's: its y)
    anchor_b: np.ndarray
    anchor_x: np.ndarray  # (C,) int64: the address of a ground joint's anchor x (0 for the others)
    inner_low: np.ndarray  # (C,) lengths (m) strictly between which it is idle
    inner_high: np.ndarray
    idle: np.ndarray  # (C,) bool: inside its limits at the last substep (scratch)
    partner_start: np.ndarray  # (C + 1,) int64: a ground row's member rows at its node (a guide row's,
    partner_rows: np.ndarray  # and its node's ground row) are partner_rows[partner_start[c]:partner_start[c + 1]]
    held: np.ndarray  # (C,) bool: a ground or guide row the loop never resolves: another joint always holds
    # its node (a rigid member; for a ground row, a guide too), or a guide not as the batch builds them
    accumulated: np.ndarray  # (C,) int64: the address of a ground joint's accumulated impulse, or of the x of a
    # guide's (its y follows); 0 for the others
    guide: np.ndarray  # (C,) bool: a guide's GrooveJoint (its node is its record_b)
    guide_rows: np.ndarray  # (G,) int64: the guides' rows (a scene without guides has none to visit)
    guide_normal: np.ndarray  # (C, 2) a guide's groove normal, as pymunk keeps it (grv_n)
    guide_offset: np.ndarray  # (C,) the groove's line: position . normal = offset
    guide_low: np.ndarray  # (C,) its ends: position x normal strictly between these (pymunk's clamp 0)
    guide_high: np.ndarray
    runs: np.ndarray  # (C,) bool: in the coming step (scratch)
    alone: np.ndarray  # (C,) bool: a ground or guide joint the loop resolves itself in the coming step (scratch)
    contacts: np.ndarray  # (1,) bool: the space holds shapes (none of the batch's): no joint is alone
    joint_error_bias: float  # JOINT_ERROR_BIAS: the guides' (and pymunk's contact bias per substep is
    # 1 - this ** h, which the loop gives the ground)
    ground_slop: float  # the depth (m) the ground leaves uncorrected (GROUND_SLOP)


class BatchWorld:
    """``num_trusses`` copies of a Scene's truss in one pymunk space.

    State, per truss: node positions and velocities (relative to the truss's origin) and
    chamber pressures ``(num_trusses, n, 2)`` (Pa). ``step(command, load, pneumatics)``
    advances every truss one env step toward its commanded pressures under its apex load.
    """

    def __init__(self, scene: Scene, num_trusses: int, *, taut_margin: float = TAUT_MARGIN,
                 template: World | None = None) -> None:
        """``template``: the World of the scene whose model, tables and statics the batch
        uses (built here if None; ``BatchedWorld`` passes itself)."""
        if not isinstance(num_trusses, int) or isinstance(num_trusses, bool) or num_trusses < 1:
            raise ValueError(f"num_trusses must be an integer >= 1, got {num_trusses!r}")
        self.scene = scene
        self.num_trusses = N = num_trusses
        self.taut_margin = taut_margin
        # statics, stiffness, checks
        self.template = World(scene, taut_margin=taut_margin) if template is None else template
        t = self.template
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
        self._ground_scale = np.array(t._ground_scale)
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
        self._substep_pressures = np.zeros_like(self.pressures)  # the compiled loop's, per substep
        self._gravity_accelerations = np.zeros_like(self.positions)  # of every free node
        self._gravity_accelerations[:, self.free] = self.gravity
        self._decay_key: tuple | None = None
        self._default_substeps: int | None = None
        # the substep loop (``_substeps``); the tests put pymunk's own stepping in its place
        # (a Python loop of Space.step, which they can observe substep by substep)
        self._run_substeps = _substeps
        self._build_force_arguments()
        c = self._kernel
        self._kick_constants = (self.min_lengths, self.max_lengths, c.ground_height,
                                IMPACT_RATIO * float(np.hypot(*self.gravity)) + IMPACT_FLOOR)
        # truss_checks' arguments after the truss's tables: its constants, the frozen marks
        # and its outputs (finite, far, beyond, below), kept for _reasons
        self._check_arguments = (self._ground_scale, WORKSPACE, self._frozen, LIMIT_TOLERANCE,
                                 np.empty(N, dtype=bool), np.empty(N, dtype=bool), np.empty(N), np.empty(N))
        self._velocities_at_forces = np.zeros((N, F, 2))  # _finish_step's scratch
        self.substeps_per_step()  # (a scene too stiff for its max_substeps is refused here)

    # -- construction ------------------------------------------------------------------
    def _build_damping(self, t: World) -> None:
        w = t.inverse_masses
        self._damping = t.damping
        self._damped = bool(np.any(self._damping > 0))
        self._root_damping = np.sqrt(self._damping)
        a, b = self.members[:, 0], self.members[:, 1]
        self._w_diagonal = w[a] + w[b]
        pairs = [(i, j, weight) for i, j, weight in t._couplings]
        self._pair_i = np.array([p[0] for p in pairs], dtype=int)
        self._pair_j = np.array([p[1] for p in pairs], dtype=int)
        self._pair_weight = np.array([p[2] for p in pairs], dtype=float)
        slack = PROJECTION_SLACK * (t.max_lengths - t.min_lengths)
        self._low_slack, self._high_slack = t.min_lengths - slack, t.max_lengths + slack
        self._ground_slack = (np.zeros(len(self.free)) if self.scene.ground is None
                              else self.scene.ground - PROJECTION_SLACK * np.array(t._ground_scale))

    def _build_models(self) -> None:
        """Members grouped by their MemberModel (one group when all APAMs are alike)."""
        groups: dict[int, tuple] = {}
        for i, model in enumerate(self.member_models):
            groups.setdefault(id(model), (model, []))[1].append(i)
        self._model_groups = tuple((model, np.array(index)) for model, index in groups.values())
        member_group = np.zeros(len(self.members), dtype=np.int64)
        for group, (_, index) in enumerate(self._model_groups):
            member_group[index] = group
        self._kernel = _substep_constants(self.template, [model for model, _ in self._model_groups], member_group)

    def _build_force_arguments(self) -> None:
        """``substep.member_forces``'s arguments that stay the same objects for the batch's
        life (constants and state arrays updated in place), prepared once for the compiled
        loop, which calls it every substep."""
        c, t = self._kernel, self.template
        n = len(self.members)
        free_of = np.full(len(self.start_positions), -1, dtype=np.int64)  # a node's index among the free ones
        free_of[self.free] = np.arange(len(self.free))
        self._force_arguments = ForceArguments(
            self.origins, self.free, c.member_a, c.member_b, c.member_group, c.model_scalars,
            c.model_values, c.model_tangents, self._apex_free, self._low_slack, self._high_slack,
            self._ground_slack, c.has_ground, self._damped, self._damping, self._root_damping,
            self._w_diagonal, self._pair_i, self._pair_j, self._pair_weight, IMPACT_RATIO, IMPACT_FLOOR,
            SERIES_NORM, c.limit_a, c.limit_b, c.limit_low, c.limit_high, c.limit_precision, t.inverse_masses,
            c.guides, c.guided, c.ground_nodes, c.ground_heights, c.ground_precision, PROJECTION_ITERATIONS,
            self._fresh, self._frozen, self._previous_velocities, self._previous_damping, self.positions,
            self.velocities, self._write_forces, self._overshoot, self._write_positions, self._landed,
            free_of, np.empty((11, n)), np.empty(len(self._pair_i)), np.empty((len(self.start_positions), 2)))

    def _build_space(self) -> None:
        scene, N = self.scene, self.num_trusses
        space = pymunk.Space()
        space.gravity = tuple(self.gravity)
        space.iterations = BATCH_SOLVER_ITERATIONS
        if hasattr(space, "solver_mode"):  # pymunk >= 7.4: its baseline contact solver, whatever its default
            # (the accelerated one, which it may take in a step without constraints, as
            # _select_joints can leave one, orders the contacts otherwise)
            space.solver_mode = pymunk.SolverMode.BASELINE
        static = space.static_body
        columns = math.ceil(math.sqrt(N))
        self.origins = np.array([(TRUSS_SPACING * (k % columns), TRUSS_SPACING * (k // columns))
                                 for k in range(N)], dtype=float)
        self._bodies: list[list[pymunk.Body]] = []
        self._joints: list[list[pymunk.Constraint]] = []  # per truss: members, rigid members, guides
        self._ground_joints: list[list[pymunk.SlideJoint]] = []  # per truss: one per free node
        masses = [node.mass for node in scene.nodes]
        for k in range(N):
            origin = self.origins[k]
            bodies: dict[int, pymunk.Body] = {}
            for node in self.free.tolist():
                body = pymunk.Body(masses[node], math.inf)
                body.position = tuple(origin + self.start_positions[node])
                bodies[node] = body
            space.add(*bodies.values())

            def attach(i: int, bodies=bodies, origin=origin):
                body = bodies.get(i)
                return (static, tuple(origin + self.start_positions[i])) if body is None else (body, (0.0, 0.0))

            # the ground first, as pymunk solves its contacts before its joints
            ground = ([] if scene.ground is None else
                      [ground_joint(static, body, origin[1] + scene.ground) for body in bodies.values()])
            joints: list[pymunk.Constraint] = []
            for i, (a, b) in enumerate(self.members.tolist()):
                (body_a, anchor_a), (body_b, anchor_b) = attach(a), attach(b)
                joints.append(pymunk.SlideJoint(body_a, body_b, anchor_a, anchor_b,
                                                float(self.min_lengths[i]), float(self.max_lengths[i])))
            for a, b in self.rigid.tolist():
                (body_a, anchor_a), (body_b, anchor_b) = attach(a), attach(b)
                joints.append(pymunk.PinJoint(body_a, body_b, anchor_a, anchor_b))
            for i, direction in self.template.guides:
                start = origin + self.start_positions[i]
                joints.append(pymunk.GrooveJoint(static, bodies[i], tuple(start - 10 * direction),
                                                 tuple(start + 10 * direction), (0.0, 0.0)))
            for joint in joints:
                joint.error_bias = JOINT_ERROR_BIAS
            space.add(*ground, *joints)
            self._bodies.append(list(bodies.values()))
            self._joints.append(joints)
            self._ground_joints.append(ground)
        self.space = space
        # every node body's cpBody, truss-major (record k * F + j: free node j of truss k):
        # the compiled substep loop reads and writes them in place (apam_gym.sim.chipmunk.layout)
        chipmunk.check_layout()
        self._body_addresses = chipmunk.body_addresses([body for bodies in self._bodies for body in bodies])
        self._space_address = chipmunk.address(space._space)
        self._step_address = chipmunk.space_step_address()
        self._limit_joints = self._build_limit_joints()
        # per truss, the addresses of its pymunk state a reset clears (its warm starts)
        self._warm_starts = np.array([pymunk_state.warm_start_addresses(ground + joints, bodies)
                                      for ground, joints, bodies in zip(self._ground_joints, self._joints,
                                                                        self._bodies, strict=True)],
                                     dtype=np.int64)
        R = len(self._body_addresses)
        self._substep_records = np.zeros((R, 4))
        self._write_forces = np.zeros((R, 2))
        self._write_positions = np.zeros((R, 2))
        self._landed = np.zeros(R, dtype=bool)
        # per record, the guide of its node (zero and False for unguided nodes)
        self._row_guides = np.zeros((R, 2))
        self._row_guided = np.zeros(R, dtype=bool)
        guide_of = self.template._guide_of
        for j, node in enumerate(self.free.tolist()):
            if node in guide_of:
                self._row_guides[j::len(self.free)] = guide_of[node]
                self._row_guided[j::len(self.free)] = True

    def _build_limit_joints(self) -> LimitJoints:
        """``_select_joints``'s table of the space's constraints. The batch builds every
        one of them itself, without pre- or post-solve callbacks (a left-out joint's would
        not run), and its space never sleeps (cpSpaceStep would then edit the array)."""
        slot, own, addresses = pymunk_state.constraint_array(self.space)
        addresses = np.array(addresses, dtype=np.int64)
        C = len(addresses)
        row_of = {int(address): row for row, address in enumerate(addresses.tolist())}
        member = np.zeros(C, dtype=bool)
        ground = np.zeros(C, dtype=bool)
        records = np.full((2, C), -1, dtype=np.int64)
        anchors = np.zeros((2, C, 2))
        anchor_x = np.zeros(C, dtype=np.int64)
        inner = np.zeros((2, C))
        F = len(self.free)
        record_of = {node: j for j, node in enumerate(self.free.tolist())}
        margin = IDLE_MARGIN * self.stroke
        ground_margin = IDLE_MARGIN * self._ground_scale
        n = len(self.members)
        partners: list[list[int]] = [[] for _ in range(C)]
        held = np.zeros(C, dtype=bool)
        accumulated = np.zeros(C, dtype=np.int64)
        first_guide = n + len(self.rigid)

        def partners_at(body, k: int, itself=None) -> tuple[list[int], bool]:
            """The member rows of truss k's joints at ``body``, and whether one of its rigid
            members or guides (but ``itself``) holds it (its joints: members first, then rigid
            members, guides)."""
            rows, holds = [], False
            for i, other in enumerate(self._joints[k]):
                if other is not itself and body in (other.a, other.b):
                    if i < n:
                        rows.append(row_of[chipmunk.address(other._constraint)])
                    else:
                        holds = True
            return rows, holds

        for k, joints in enumerate(self._ground_joints):
            for j, joint in enumerate(joints):
                row = row_of[chipmunk.address(joint._constraint)]
                ground[row] = True
                records[1, row] = k * F + j
                anchors[0, row] = joint.anchor_a
                anchor_x[row] = pymunk_state.anchor_address(joint)
                (accumulated[row],) = pymunk_state.warm_start_addresses([joint], [])
                # its length is the node's height over its anchor
                inner[:, row] = GROUND_ANCHOR_DEPTH + ground_margin[j], math.inf
                partners[row], held[row] = partners_at(self._bodies[k][j], k)
        guide = np.zeros(C, dtype=bool)
        guide_normal = np.zeros((C, 2))
        guide_line = np.zeros((3, C))  # offset, low and high end
        for k, joints in enumerate(self._joints):
            record_of_body = {id(body): k * F + j for j, body in enumerate(self._bodies[k])}
            for joint in joints[n:first_guide]:  # a rigid member's pin: its ends' records (-1: fixed)
                row = row_of[chipmunk.address(joint._constraint)]
                records[:, row] = record_of_body.get(id(joint.a), -1), record_of_body.get(id(joint.b), -1)
            for joint in joints[first_guide:]:
                row = row_of[chipmunk.address(joint._constraint)]
                guide[row] = True
                records[1, row] = record_of_body[id(joint.b)]
                j = records[1, row] - k * F
                # (its impulse is a cpVect: its y follows its x)
                (accumulated[row], _) = pymunk_state.warm_start_addresses([joint], [])
                nx, ny = guide_normal[row] = pymunk_state.groove_normal(joint)
                (ax, ay), (bx, by) = joint.groove_a, joint.groove_b  # (on the static body: in the space)
                guide_line[:, row] = ax * nx + ay * ny, ax * ny - ay * nx, bx * ny - by * nx
                # its node's member rows and ground row; a rigid member there holds it always, and
                # _hold_lone_guided_nodes resolves only a groove as the batch builds it (on the static
                # body, anchored at its node's centre, with the batch's settings; read here, once)
                partners[row], holds = partners_at(joint.b, k, itself=joint)
                held[row] = holds or not (joint.a is self.space.static_body and joint.anchor_b == (0.0, 0.0)
                                          and joint.max_force == math.inf and joint.max_bias == math.inf
                                          and joint.error_bias == JOINT_ERROR_BIAS)
                if self._ground_joints[k]:
                    partners[row].append(row_of[chipmunk.address(self._ground_joints[k][j]._constraint)])
        partner_start = np.cumsum([0] + [len(rows) for rows in partners]).astype(np.int64)
        partner_rows = np.array([row for rows in partners for row in rows], dtype=np.int64)
        for k, joints in enumerate(self._joints):
            for i, (ends, joint) in enumerate(zip(self.members.tolist(), joints[:len(self.members)], strict=True)):
                row = row_of[chipmunk.address(joint._constraint)]
                member[row] = True
                for side, node in enumerate(ends):
                    if node in record_of:
                        records[side, row] = k * F + record_of[node]
                    else:
                        anchors[side, row] = self.origins[k] + self.start_positions[node]
                inner[:, row] = self.min_lengths[i] + margin[i], self.max_lengths[i] - margin[i]
        for bodies in self._bodies:  # a joint's end is its body's position: no centre of gravity off it
            if any(tuple(body.center_of_gravity) != (0.0, 0.0) for body in bodies):
                raise RuntimeError("a node body's centre of gravity is off its position")
        elements = addresses.copy()
        words = np.array([0, elements.ctypes.data], dtype=np.int64)
        counts = words[:1].view(np.int32)
        counts[:] = C  # num and max
        return LimitJoints(slot, own, words.ctypes.data, words, counts, elements, addresses, member, ground,
                           records[0], records[1], anchors[0], anchors[1], anchor_x, inner[0], inner[1],
                           np.zeros(C, dtype=bool), partner_start, partner_rows, held, accumulated, guide,
                           np.flatnonzero(guide).astype(np.int64), guide_normal, guide_line[0], guide_line[1],
                           guide_line[2],
                           np.zeros(C, dtype=bool), np.zeros(C, dtype=bool), np.zeros(1, dtype=bool),
                           JOINT_ERROR_BIAS, GROUND_SLOP)

    def _restore_constraints(self) -> None:
        """Point the space at its own constraint array again (the loop does, unless it
        raised)."""
        chipmunk.set_word(self._limit_joints.slot, self._limit_joints.own)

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
        if self.template.__class__ is not World:
            raise TypeError("a BatchWorld serving a BatchedWorld is copied through the BatchedWorld")
        return {"scene": self.scene, "num_trusses": self.num_trusses, "taut_margin": self.taut_margin,
                "state": self.dynamic_state()}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["scene"], state["num_trusses"], taut_margin=state["taut_margin"])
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

        ``World.apex_stiffness`` for all trusses in one compiled call, step by step the
        same (``batch_statics.apex_stiffnesses``): the contact candidates, their reactions
        with the rigid members' and guides' from the least-squares statics (here the
        normal equations, rows of non-candidates masked out), the active set dropping the
        most wrong contact until every reaction holds; then the tangent stiffness and the
        compliance along the direction under the held constraints (``inf`` where the
        constraints alone hold the apex along it). Where those systems are exactly singular
        (dependent contacts, a mechanism), World's least-squares and null-space forms.
        """
        directions = np.ascontiguousarray(directions, dtype=float)
        c = self._kernel
        stiffness = np.empty(self.num_trusses)
        apex_stiffnesses(
            self.positions, self.pressures, np.ascontiguousarray(self.load), directions, self.free, self._apex_free,
            c.member_a, c.member_b, c.member_group, c.model_scalars, c.model_values, c.model_tangents,
            self.min_lengths, self.max_lengths, c.rigid_a, c.rigid_b, c.guide_nodes, c.guide_directions,
            c.has_ground, c.ground_height, self._ground_scale, c.weights, CONTACT_FRACTION, REACTION_TOLERANCE,
            HELD_TOLERANCE, REDUCED_RCOND, MECHANISM_RESIDUAL, stiffness)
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
        key = (self.scene, self.taut_margin)  # (hashing a scene takes microseconds)
        margin = RIGID_BATCH_STABILITY if len(self.rigid) else BATCH_STABILITY
        if key in _DEFAULT_SUBSTEPS:
            _DEFAULT_SUBSTEPS[key] = _DEFAULT_SUBSTEPS.pop(key)  # used last
        else:
            # the frequency bound alone suffices for stability (World._stable_substep also
            # accepts an overdamped node's creep criterion, which only ever allows more)
            omega = scene_omega_bound(self.scene, self.member_models, *self._chamber_limits())
            if len(_DEFAULT_SUBSTEPS) >= _DEFAULT_SUBSTEPS_KEPT:
                del _DEFAULT_SUBSTEPS[next(iter(_DEFAULT_SUBSTEPS))]  # the one used longest ago
            _DEFAULT_SUBSTEPS[key] = max(math.ceil(self.scene.time_step * omega / margin), 1)
        count = _DEFAULT_SUBSTEPS[key]
        if count > self.scene.max_substeps:
            raise ValueError(
                f"scene {self.scene.name!r}: the batch's substeps for it are {count} per env step (h omega = "
                f"{margin} at the bound on the largest frequency of any of its states), more than max_substeps = "
                f"{self.scene.max_substeps}: raise max_substeps (an integer in [1, 100000]) or shorten time_step")
        self._default_substeps = count
        return count

    def _chamber_limits(self) -> tuple[np.ndarray, np.ndarray]:
        limits = [m.actuator.limits for m in self.scene.apams]
        return np.array([lim.lower for lim in limits]), np.array([lim.upper for lim in limits])

    # -- stepping ----------------------------------------------------------------------
    def _decays(self, substeps: int, h: float, time_constant: np.ndarray) -> np.ndarray:
        """(substeps, n, 2) ``relax_pressures``'s factors ``exp(-t_j / tau)`` at every
        substep's end ``t_j`` (the last one the step's end exactly), per chamber: the
        pressures of substep j are ``command + (start - command) * decay[j]``, computed in
        the compiled loop. Kept for the last (substeps, h, tau)."""
        key = (substeps, h, time_constant.tobytes())
        if self._decay_key != key:
            ends = (np.arange(1, substeps + 1) * h)[:, None, None]
            ends[-1] = self.scene.time_step
            self._decay = relaxation_factors(ends, time_constant)
            self._decay_key = key
        return self._decay

    def step(self, command: np.ndarray, load: np.ndarray, pneumatics: Pneumatics
             ) -> tuple[int, list[str | None]]:
        """One env step of every truss toward ``command`` (N, n, 2) Pa under apex
        ``load`` (N, 2) N. Returns the substeps taken and, per truss, why its state cannot
        go on (``check``; with a fixed ``substeps``, also a substep too long for the
        stability of its step), or None: such a truss must be placed anew."""
        command = pneumatics.clip(command)
        self.load = np.array(load, dtype=float).reshape(self.num_trusses, 2)  # (a copy: kept over the step)
        substeps = self.substeps_per_step()
        span = self.scene.time_step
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
        self._limit_joints.contacts[0] = bool(self.space.shapes)  # (shapes added since it was built)
        try:
            previous_h = self._run_substeps(self._step_address, self._space_address, self._body_addresses, substeps,
                                            h, self.start_pressures, command,
                                            self._decays(substeps, h, pneumatics.time_constant),
                                            self._substep_pressures, self.load, external, previous_h,
                                            self.step_start[0], self._substep_records, self._row_guides,
                                            self._row_guided, self._kick_constants, self._force_arguments,
                                            self._limit_joints)
        except BaseException:
            self._restore_constraints()
            raise
        self._previous_h = None if previous_h < 0 else previous_h
        self._fresh[:] = False
        self._substep_length = h
        self.pressures = self._substep_pressures.copy()  # the last substep's: the step's end
        c = self._kernel
        landing = h * self._kick_constants[3]
        failing = _finish_step(self._body_addresses, self.origins, self.free, self.positions, self.velocities,
                               self._velocities_at_forces, c.member_a, c.member_b, self.min_lengths,
                               self.max_lengths, c.has_ground, c.ground_height, landing, self._last_kick,
                               self._kick_valid, *self._check_arguments)
        reasons = self._reasons(failing)
        if self.scene.substeps > 0:
            for k in np.flatnonzero(self._unstable(command, h)).tolist():
                reasons[k] = reasons[k] or (
                    f"substeps = {substeps} is too few to integrate this step stably")
        return substeps, reasons

    def _external_accelerations(self) -> np.ndarray:
        """(N, nodes, 2) every node's acceleration from gravity and the apex ``load``."""
        external = self._gravity_accelerations.copy()
        external[:, self.apex] += self.load / self.template.masses[self.apex]
        return external

    def _shift_velocities(self, fraction: float) -> None:
        """v += fraction * (last kick) for trusses whose last kick was smooth (on the state
        ``step`` has just read)."""
        shift = fraction * np.where(self._kick_valid[:, None, None], self._last_kick, 0.0)
        self._write(self.positions[:, self.free], self.velocities[:, self.free] + shift)

    # -- checks ------------------------------------------------------------------------
    def check(self) -> list[str | None]:
        """Per truss, why its state cannot go on (World._check's reasons), or None."""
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
            if not finite[k] or self._frozen[k]:
                reasons[k] = "non-finite node state"
            elif far[k]:
                reasons[k] = f"a node left the {WORKSPACE:g} m workspace"
            elif beyond[k] > LIMIT_TOLERANCE:
                reasons[k] = (f"a length limit's joint gave way: {100 * beyond[k]:.1f} % of the stroke "
                              f"beyond it (tolerance {100 * LIMIT_TOLERANCE:.0f} %)")
            else:
                reasons[k] = (f"the ground gave way: a node {100 * below[k]:.1f} % of its members' "
                              f"stroke below it (tolerance {100 * LIMIT_TOLERANCE:.0f} %)")
        return reasons

    def _unstable(self, command: np.ndarray, h: float) -> np.ndarray:
        """(N,) trusses for which ``h`` is longer than their step's stable substep
        (``World._stable_substep`` at the step's start, the fixed-count case only)."""
        t = self.template
        out = np.zeros(self.num_trusses, dtype=bool)
        for k, (positions, start_pressures) in enumerate(zip(self.step_start[0], self.start_pressures,
                                                             strict=True)):
            out[k] = h > t.stable_substep_from(command[k], positions.tolist(), start_pressures)
        return out


@njit(cache=True, error_model="numpy")
def _substeps(step_address, space_address, bodies, substeps, h, start_pressures, command, decay, pressures, load,
              external, previous_h, start_positions, records, row_guides, row_guided, kick_constants,
              force_arguments, limit_joints):
    """One env step of the batch: ``substeps`` of pymunk's steps of length ``h``, the
    member forces of each computed at its new positions (``substep.member_forces``), in
    compiled code throughout. The chambers relax exactly toward ``command`` from
    ``start_pressures`` (``relax_pressures``, its factors ``decay``): each substep applies
    the pressures of its end time, left in ``pressures`` (N, n, 2).

    pymunk's step moves every body first (``p += (v + v_bias) h``, cpBodyUpdatePosition)
    and sums the body forces into the velocities after its constraints' pre-step, so the
    forces written before the step at the positions it is about to reach are the forces
    of the leapfrog at the new positions; pymunk moves no position after that, so a truss
    projected onto its limits (``member_forces``'s ``projected``) is written back after the
    step. A node found below the ground's slack (``landed``), projected onto it, keeps no
    velocity into it (a guided node none along its guide). Before each step every ground
    joint's anchor moves under its node (``_place_ground_anchors``); after it, a node
    deeper than the slop gets the contact's bias velocity (``_correct_ground_depths``).
    A truss ``member_forces`` froze is held at its step's start, at rest. A truss placed
    anew (``fresh``) takes its first substep from its true velocities and then gets the
    leapfrog's missing half kick (``_start_leapfrog``, ``World._start_leapfrog``'s). Each
    step runs the space's
    constraints without the idle member and ground joints (``_select_joints``: the space
    points at ``limit_joints``'s array for the loop, at its own again after it), and
    resolves the ground joints and guides it left out for being alone
    (``_stop_lone_ground_nodes``, ``_hold_lone_guided_nodes``).
    Returns the damping history's substep length (``previous_h``; negative: none)."""
    a = force_arguments  # (named once here: a reference-counted read per use in the loop)
    origins, free_nodes, member_a, member_b, has_ground, damped = (a.origins, a.free_nodes, a.member_a, a.member_b,
                                                                   a.has_ground, a.damped)
    fresh, frozen, positions, velocities = a.fresh, a.frozen, a.positions, a.velocities
    forces, overshoot, projected, landed = a.forces, a.overshoot, a.projected, a.landed
    min_lengths, max_lengths, ground_height, impact_acceleration = kick_constants
    R, F = bodies.shape[0], free_nodes.shape[0]
    N, n = command.shape[0], command.shape[1]
    # only a space as the batch built it: its own array in place, holding its C constraints
    # (a constraint added since, such as the speed bench's springs, runs with all the others)
    C = limit_joints.addresses.shape[0]
    select = (chipmunk.load_word(limit_joints.slot) == limit_joints.own
              and chipmunk.load_int(limit_joints.own) == C)
    if select:
        chipmunk.store_word(limit_joints.slot, limit_joints.header)
    limit_joints.idle[:] = False  # (a state written between steps may have moved any joint)
    limit_joints.alone[:] = False  # (none without the selection: pymunk then runs every joint)
    for j in range(substeps):
        for k in range(N):
            for i in range(n):
                for c in range(2):
                    start, goal = start_pressures[k, i, c], command[k, i, c]
                    relaxed = goal + (start - goal) * decay[j, i, c]
                    pressures[k, i, c] = min(max(relaxed, min(start, goal)), max(start, goal))
        for r in range(R):
            where = bodies[r]
            vx, vy = chipmunk.load(where + chipmunk.VELOCITY), chipmunk.load(where + chipmunk.VELOCITY + 8)
            records[r, 0] = chipmunk.load(where + chipmunk.POSITION) + (
                vx + chipmunk.load(where + chipmunk.VELOCITY_BIAS)) * h
            records[r, 1] = chipmunk.load(where + chipmunk.POSITION + 8) + (
                vy + chipmunk.load(where + chipmunk.VELOCITY_BIAS + 8)) * h
            records[r, 2], records[r, 3] = vx, vy
        has_previous = previous_h > 0
        history_h = previous_h if has_previous else 1.0
        first = j == 0
        member_forces(records, pressures, load, external, h, history_h, has_previous, first, start_positions,
                      force_arguments)
        if damped:
            previous_h = h
        for r in range(R):
            chipmunk.store(bodies[r] + chipmunk.FORCE, forces[r, 0])
            chipmunk.store(bodies[r] + chipmunk.FORCE + 8, forces[r, 1])
        _place_ground_anchors(records, limit_joints)
        if select:
            _select_joints(records, limit_joints)
        chipmunk.space_step(step_address, space_address, h)
        _stop_lone_ground_nodes(records, bodies, limit_joints)
        _hold_lone_guided_nodes(records, bodies, h, limit_joints)
        if landed.any() or overshoot.any():
            for r in range(R):
                where = bodies[r]
                chipmunk.place_body(where, projected[r, 0], projected[r, 1])
                if landed[r]:
                    vx, vy = chipmunk.load(where + chipmunk.VELOCITY), chipmunk.load(where + chipmunk.VELOCITY + 8)
                    if row_guided[r]:
                        along = vx * row_guides[r, 0] + vy * row_guides[r, 1]
                        if along * row_guides[r, 1] < 0:
                            vx, vy = 0.0, 0.0
                    elif vy < 0:
                        vy = 0.0
                    chipmunk.store(where + chipmunk.VELOCITY, vx)
                    chipmunk.store(where + chipmunk.VELOCITY + 8, vy)
        _correct_ground_depths(bodies, frozen, F, h, limit_joints)
        for k in range(frozen.shape[0]):
            if frozen[k]:
                for f in range(F):
                    node, r = free_nodes[f], k * F + f
                    records[r, 0] = start_positions[k, node, 0] + origins[k, 0]
                    records[r, 1] = start_positions[k, node, 1] + origins[k, 1]
                    records[r, 2], records[r, 3] = 0.0, 0.0
                chipmunk.write_bodies(bodies[k * F:(k + 1) * F], records[k * F:(k + 1) * F])
        if j == 0:
            for k in range(N):
                if fresh[k] and not frozen[k]:
                    _start_leapfrog(bodies[k * F:(k + 1) * F], origins[k], velocities[k], free_nodes, member_a,
                                    member_b, min_lengths, max_lengths, has_ground, ground_height,
                                    h * impact_acceleration, h, positions[k].copy())
    if select:
        chipmunk.store_word(limit_joints.slot, limit_joints.own)
    return previous_h


@njit(cache=True)
def _place_ground_anchors(records, joints):
    """Every ground joint's anchor under its node's position at ``records`` (what the
    step's pre-step will read), so that the joint is vertical to the last bit. A
    non-finite position (a truss ``member_forces`` froze) leaves the anchor where it
    was: the anchor is on the static body, whose spin pymunk moves by the anchor's lever
    arm times the joint's impulse, zero or not (``0 * NaN``), and through the static
    body a NaN reaches every truss. With its node's position NaN the joint is inert."""
    for c in range(joints.addresses.shape[0]):
        if joints.ground[c]:
            x = records[joints.record_b[c], 0]
            if math.isfinite(x):
                chipmunk.store(joints.anchor_x[c], x)


@njit(cache=True)
def _stop_lone_ground_nodes(records, bodies, joints):
    """The ground joints ``_select_joints`` left to the loop (``alone``: every member joint
    at the node inside its limits by ``IDLE_MARGIN`` at ``records``, no other joint at
    it), resolved as pymunk's solver resolves one constraint on its own: where the joint
    acts (its node below the ground at ``records``, the positions its pre-step reads),
    the node's velocity into the ground stops (to rounding the same velocity pymunk's
    iterations reach: the first solves it, the others apply nothing). A resting node
    whose members are all inside their limits, as the training's grounded trusses
    mostly are, then costs pymunk nothing."""
    for c in range(joints.addresses.shape[0]):
        if joints.alone[c] and joints.ground[c]:
            r = joints.record_b[c]
            if records[r, 1] - joints.anchor_a[c, 1] < GROUND_ANCHOR_DEPTH:
                where = bodies[r] + chipmunk.VELOCITY + 8
                if chipmunk.load(where) < 0:
                    chipmunk.store(where, 0.0)


@njit(cache=True)
def _hold_lone_guided_nodes(records, bodies, h, joints):
    """The guides ``_select_joints`` left to the loop (``alone``: every member joint and the
    ground joint at the node inside their limits by ``IDLE_MARGIN`` at ``records``, no
    rigid member there, the node between the groove's ends), resolved as pymunk's solver
    resolves a GrooveJoint on its own (on the static body, anchored at its node body's
    centre): the node's velocity across the groove becomes the joint's bias velocity,
    which pulls it back onto the groove's line from where the pre-step finds it
    (``records``) at the joint's error bias, ``-(1 - joint_error_bias ** h) / h`` times its
    distance off the line; along the groove it keeps its velocity. (pymunk's first
    iteration reaches this, to rounding, from any warm start; the others apply nothing.)
    A guided node whose member is inside its limits, as the single's mostly is, then
    costs pymunk nothing."""
    if joints.guide_rows.shape[0] == 0:
        return
    rate = -(1.0 - math.pow(joints.joint_error_bias, h)) / h
    for c in joints.guide_rows:
        if joints.alone[c]:
            r = joints.record_b[c]
            nx, ny = joints.guide_normal[c, 0], joints.guide_normal[c, 1]
            bias = rate * (records[r, 0] * nx + records[r, 1] * ny - joints.guide_offset[c])
            where = bodies[r] + chipmunk.VELOCITY
            vx, vy = chipmunk.load(where), chipmunk.load(where + 8)
            change = bias - (vx * nx + vy * ny)
            chipmunk.store(where, vx + change * nx)
            chipmunk.store(where + 8, vy + change * ny)


@njit(cache=True)
def _correct_ground_depths(bodies, frozen, F, h, joints):
    """pymunk's contact position correction for the ground joints (which have none of
    their own): a node deeper than ``ground_slop`` below the ground at the end of the
    substep gets the bias velocity cpArbiterPreStep gives its contact,
    ``-(1 - joint_error_bias ** h) * (depth + slop) / h`` up (the contact's split
    impulse: the next position update spends it, no velocity keeps it), so it comes to
    rest a slop deep, inside the joint's reach. A frozen truss is held as it is."""
    bias = 1.0 - math.pow(joints.joint_error_bias, h)
    for c in range(joints.addresses.shape[0]):
        if joints.ground[c]:
            r = joints.record_b[c]
            if frozen[r // F]:
                continue
            where = bodies[r]
            depth = chipmunk.load(where + chipmunk.POSITION + 8) - (joints.anchor_a[c, 1] + GROUND_ANCHOR_DEPTH)
            if depth + joints.ground_slop < 0:
                chipmunk.store(where + chipmunk.VELOCITY_BIAS + 8, -bias * (depth + joints.ground_slop) / h)


@njit(cache=True)
def _select_joints(records, joints):
    """The constraints pymunk's coming step runs, into ``joints.elements`` in the space's
    order: all but the idle member and ground joints, those inside their limits by
    ``IDLE_MARGIN`` (a ground joint's node above the ground) at ``records``' positions
    (what the step's pre-step will read) and at the last substep's. Such a joint's last
    pre-step found it inside, so its impulse and direction are zero and stay so; the
    pre-step it skips would find it inside again; with a zero direction its cached
    impulse and its iterations apply nothing (SlideJoint's ``applyImpulse`` returns at
    once; its cached impulse adds +0.0 to the velocities,
    which changes none but a -0.0, and a node's velocity is never -0.0 unless gravity
    has a -0.0 component). What the skipped pre-step would have written besides (its
    anchors, mass and bias) is written again by the next pre-step that runs it before
    anything reads it, and ``pymunk_state`` saves only the impulse. The batch's joints
    carry no pre- or post-solve callbacks and its space does not sleep
    (``BatchWorld._build_limit_joints``), the two other things a left-out joint would
    miss.

    A ground joint that would run is left out too where nothing else acts at its node in
    the coming step (``alone``: every member joint there inside its limits by
    ``IDLE_MARGIN`` at ``records``, which its pre-step then finds inactive; no rigid
    member or guide there; no shapes in the space, whose contacts could act on it, as
    the batch builds none): the loop resolves it (``_stop_lone_ground_nodes``), and its
    accumulated impulse is zeroed, so that the step that next runs it starts it without a
    warm start from before the loop took it over. So is a guide where nothing else acts
    at its node (its member joints and its ground joint there inside their limits by
    ``IDLE_MARGIN`` at ``records``, no rigid member there, its node strictly between its
    groove's ends at ``records``, where pymunk's pre-step finds the groove unclamped):
    ``_hold_lone_guided_nodes`` resolves it. A rigid member's pin or a guide with an end
    whose state is not finite is left out altogether (its truss is frozen and written
    back after the step): those joints have no inactive branch, and the NaN would reach
    the static body."""
    C = joints.addresses.shape[0]
    for c in range(C):
        run = True
        if not (joints.member[c] or joints.ground[c]):
            # a rigid member's pin or a guide: left out where an end's state is not finite (its
            # truss is frozen, and written back after the step), for unlike a SlideJoint it has
            # no inactive branch, and its NaN impulse on the static body (times a zero inverse
            # mass, 0 * NaN) would reach every truss
            for r in (joints.record_a[c], joints.record_b[c]):
                if r >= 0 and not (math.isfinite(records[r, 0]) and math.isfinite(records[r, 1])):
                    run = False
        else:
            a, b = joints.record_a[c], joints.record_b[c]
            if joints.ground[c]:  # its anchor under its node (_place_ground_anchors)
                length = records[b, 1] - joints.anchor_a[c, 1]
            else:
                ax, ay = (records[a, 0], records[a, 1]) if a >= 0 else (joints.anchor_a[c, 0], joints.anchor_a[c, 1])
                bx, by = (records[b, 0], records[b, 1]) if b >= 0 else (joints.anchor_b[c, 0], joints.anchor_b[c, 1])
                length = math.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
            inside = joints.inner_low[c] < length < joints.inner_high[c]
            run = not (inside and joints.idle[c])
            joints.idle[c] = inside
        joints.runs[c] = run
    count = 0
    for c in range(C):
        alone = False
        if joints.runs[c] and not joints.held[c] and not joints.contacts[0]:
            if joints.ground[c]:
                alone = True
            elif joints.guide[c]:  # and its node between the groove's ends (else pymunk clamps it there)
                r = joints.record_b[c]
                across = records[r, 0] * joints.guide_normal[c, 1] - records[r, 1] * joints.guide_normal[c, 0]
                alone = joints.guide_low[c] < across < joints.guide_high[c]
            if alone:
                for p in range(joints.partner_start[c], joints.partner_start[c + 1]):
                    if not joints.idle[joints.partner_rows[p]]:
                        alone = False
        joints.alone[c] = alone
        if alone:  # resolved by the loop, from a fresh warm start when it runs again
            chipmunk.store(joints.accumulated[c], 0.0)
            if joints.guide[c]:
                chipmunk.store(joints.accumulated[c] + 8, 0.0)
        elif joints.runs[c]:
            joints.elements[count] = joints.addresses[c]
            count += 1
    joints.counts[0] = count


@njit(cache=True, error_model="numpy")
def _finish_step(bodies, origins, free_nodes, positions, velocities, velocities_at_forces, member_a, member_b,
                 min_lengths, max_lengths, has_ground, ground_height, landing, kicks, kick_valid, ground_scale,
                 workspace, frozen, tolerance, finite, far, beyond, below):
    """The end of an env step, in one compiled call: every truss's state read from its
    bodies into ``positions``/``velocities`` (which held the last substep's, before its
    kick: ``velocities_at_forces`` is scratch), that substep's kick recorded
    (``record_kicks``) and the checks run (``truss_checks``, whose count of failing trusses
    it returns)."""
    F = free_nodes.shape[0]
    for k in range(positions.shape[0]):
        for f in range(F):
            velocities_at_forces[k, f, 0] = velocities[k, free_nodes[f], 0]
            velocities_at_forces[k, f, 1] = velocities[k, free_nodes[f], 1]
    _read_trusses(bodies, origins, free_nodes, positions, velocities)
    record_kicks(positions, velocities, velocities_at_forces, free_nodes, member_a, member_b, min_lengths,
                 max_lengths, has_ground, ground_height, landing, kicks, kick_valid)
    return truss_checks(positions, velocities, free_nodes, member_a, member_b, min_lengths, max_lengths,
                        has_ground, ground_height, ground_scale, workspace, frozen, tolerance, finite, far,
                        beyond, below)


@njit(cache=True)
def _read_trusses(bodies, origins, free_nodes, positions, velocities):
    """Every truss's free-node positions (relative to its origin) and velocities from its
    bodies (truss-major) into ``positions`` and ``velocities`` (N, nodes, 2)."""
    F = free_nodes.shape[0]
    for k in range(positions.shape[0]):
        for f in range(F):
            where, node = bodies[k * F + f], free_nodes[f]
            positions[k, node, 0] = chipmunk.load(where + chipmunk.POSITION) - origins[k, 0]
            positions[k, node, 1] = chipmunk.load(where + chipmunk.POSITION + 8) - origins[k, 1]
            velocities[k, node, 0] = chipmunk.load(where + chipmunk.VELOCITY)
            velocities[k, node, 1] = chipmunk.load(where + chipmunk.VELOCITY + 8)


@njit(cache=True, error_model="numpy")
def _start_leapfrog(bodies, origin, velocities_before, free_nodes, member_a, member_b, min_lengths, max_lengths,
                    has_ground, ground_height, landing, h, X):
    """After a truss's first substep, taken from its true velocities (``velocities_before``,
    nodes x 2): add the leapfrog's missing half kick, ``h kick / 2`` to the positions and
    ``kick / 2`` to the velocities, where the kick is the substep's velocity change with
    the member damping integrated exactly in it (``World._start_leapfrog``). A kick that
    was an impact (``substep.kick_was_impact``) is left as it is. (An undamped
    half kick of the free forces instead throws an overdamped light node at ``h F / 2 m``,
    where it should creep at ``F / c``.) ``X`` (nodes x 2) is scratch holding the fixed
    nodes' positions."""
    F = free_nodes.shape[0]
    kicks = np.zeros_like(X)
    for f in range(F):
        node, where = free_nodes[f], bodies[f]
        X[node, 0] = chipmunk.load(where + chipmunk.POSITION) - origin[0]
        X[node, 1] = chipmunk.load(where + chipmunk.POSITION + 8) - origin[1]
        kicks[node, 0] = chipmunk.load(where + chipmunk.VELOCITY) - velocities_before[node, 0]
        kicks[node, 1] = chipmunk.load(where + chipmunk.VELOCITY + 8) - velocities_before[node, 1]
    if kick_was_impact(X, kicks, free_nodes, member_a, member_b, min_lengths, max_lengths, has_ground,
                       ground_height, landing):
        return
    for f in range(F):
        node, where = free_nodes[f], bodies[f]
        chipmunk.place_body(where, chipmunk.load(where + chipmunk.POSITION) + h * kicks[node, 0] / 2,
                            chipmunk.load(where + chipmunk.POSITION + 8) + h * kicks[node, 1] / 2)
        chipmunk.store(where + chipmunk.VELOCITY, chipmunk.load(where + chipmunk.VELOCITY) + kicks[node, 0] / 2)
        chipmunk.store(where + chipmunk.VELOCITY + 8,
                       chipmunk.load(where + chipmunk.VELOCITY + 8) + kicks[node, 1] / 2)


class BatchedWorld(World):
    """One truss with ``World``'s interface, stepped as a ``BatchWorld`` of one: the
    single env's world.

    The model, the tables and the statics are World's (``lengths``,
    ``tensions_and_stiffnesses``, ``contacts``, ``apex_stiffness``...), on this truss's
    state; the dynamics are the batch's (its fixed substeps per scene, ``substeps = 0``
    meaning the scene's default, and its compiled substep loop), so the single env and
    every truss of the vector env integrate alike, bit for bit from the same state.
    ``World`` itself, with its adaptive substeps, stays the accuracy bench's and the
    tests' second integrator of the same equations. ``space`` is the batch's.
    """

    def _build(self) -> None:
        self._build_tables()
        self.batch = BatchWorld(self.scene, 1, taut_margin=self.taut_margin, template=self)
        self.space = self.batch.space

    @property
    def pressures(self) -> np.ndarray:
        """(n, 2) chamber pressures (Pa): the batch's, which it steps (a view)."""
        return self.batch.pressures[0]

    @pressures.setter
    def pressures(self, value: np.ndarray) -> None:
        if "batch" in self.__dict__:  # (World.__init__ sets zeros before the batch exists)
            self.batch.pressures[0] = np.asarray(value, dtype=float).reshape(-1, 2)

    def positions(self) -> np.ndarray:
        """(nodes, 2) node positions (m)."""
        return self.batch.positions[0].copy()

    def velocities(self) -> np.ndarray:
        """(nodes, 2) node velocities (m/s); zero for grounded nodes."""
        return self.batch.velocities[0].copy()

    def _node_states(self) -> tuple[list, list]:
        """World's (x, y) pairs of every node, for its bounds (``omega_max``,
        ``substep_length``: what the adaptive integrator would choose here)."""
        return self.batch.positions[0].tolist(), self.batch.velocities[0].tolist()

    def set_state(self, positions: np.ndarray, velocities: np.ndarray, pressures: np.ndarray) -> None:
        """Place the nodes and set the chamber pressures (fixed nodes keep their place): a
        fresh start of the leapfrog, the joints' warm starts cleared."""
        self.batch.set_state(np.zeros(1, dtype=int), np.asarray(positions, dtype=float)[None],
                             np.asarray(velocities, dtype=float)[None],
                             np.asarray(pressures, dtype=float).reshape(1, -1, 2))

    def step(self, command: np.ndarray, pneumatics: Pneumatics) -> StepReport:
        """One env step toward ``command`` (n, 2) Pa under ``external_force``
        (``BatchWorld.step``); the failure, if any, is the batch's reason."""
        substeps, reasons = self.batch.step(np.asarray(command, dtype=float)[None],
                                            np.asarray(self.external_force, dtype=float)[None], pneumatics)
        return StepReport(substeps, reasons[0])

    def substeps_per_step(self) -> int:
        return self.batch.substeps_per_step()

    # the queries of every env step, answered by the batch's compiled code (the vector
    # env's): World's to rounding (tests/test_vector_env.py), at a fraction of the cost
    def lengths(self, positions: np.ndarray | None = None) -> np.ndarray:
        """(n,) APAM member lengths (m)."""
        return self.batch.lengths(None if positions is None else np.asarray(positions, dtype=float)[None])[0]

    def tensions_and_stiffnesses(self, lengths: np.ndarray | None = None, pressures: np.ndarray | None = None
                                 ) -> tuple[np.ndarray, np.ndarray]:
        """(n,) tensions (N) and axial stiffnesses (N/m) as the simulation applies them."""
        lengths = self.lengths() if lengths is None else np.asarray(lengths, dtype=float)
        pressures = self.pressures if pressures is None else np.asarray(pressures, dtype=float)
        tensions, stiffnesses = self.batch.tensions_and_stiffnesses(lengths[None], pressures[None])
        return tensions[0], stiffnesses[0]

    def apex_stiffness(self, direction: np.ndarray) -> float:
        """World.apex_stiffness at the current state (``BatchWorld.apex_stiffness``)."""
        self.batch.load[0] = self.external_force
        return float(self.batch.apex_stiffness(np.asarray(direction, dtype=float).reshape(1, 2))[0])

    def __getstate__(self) -> dict:
        state = {name: value for name, value in self.__dict__.items() if name in _WORLD_STATE}
        state["batch"] = self.batch.dynamic_state()
        return state

    def __setstate__(self, state: dict) -> None:
        batch = state.pop("batch")
        self.__dict__.update(state)
        self._build()
        self.batch.restore_dynamic_state(batch)


# what a BatchedWorld pickles of its World attributes: the scene's constants and the apex
# load; the tables and the batch are rebuilt from the scene, the batch's state restored
_WORLD_STATE = frozenset({"scene", "members", "_member_nodes", "rigid", "free", "taut_margin", "member_models",
                          "min_lengths", "max_lengths", "damping", "masses", "inverse_masses", "guides",
                          "external_force"})
