"""The tables a scene's truss compiles to, built once, in one place (``truss_tables``):
its members and their models, masses, limits, guides, ground, and the constants of the
exact damping and of the projection onto the limits. ``World`` and ``BatchWorld`` (and
through it the single env's ``BatchedWorld``) are built from them; the stability bound
(``sim.stability``) reads them."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from apam_gym.model.member_model import TAUT_MARGIN, MemberModel, member_model
from apam_gym.scene import Scene
from apam_gym.sim.substep_kernels import MODEL_FIELDS

__all__ = ["GROUND_SLOP", "IMPACT_FLOOR", "IMPACT_RATIO", "JOINT_ERROR_BIAS", "PROJECTION_ITERATIONS",
           "PROJECTION_PRECISION", "PROJECTION_SLACK", "RIGID_ERROR_BIAS", "SERIES_NORM", "KernelTables",
           "TrussTables", "kernel_tables", "truss_tables"]

# The simulation constants both integrators (World, BatchWorld) share.
# Fraction of a joint's position error left after one second. pymunk corrects a joint's
# position error by a bias velocity -ln(error_bias) * error, which stays in the body as
# real velocity: its default (0.9^60, a rate of 6.3/s) leaves a limit penetrated for a
# visible fraction of a second, while 0 (full correction every substep) turns a limit
# contact into an elastic bounce. A rate of 50/s corrects within ~20 ms and adds a
# restitution of only 50/s * h to a contact (0.05 at h = 1 ms).
JOINT_ERROR_BIAS = math.exp(-50.0)
# A rigid member's pin joint corrects all of its length error in the next substep (its
# bias velocity -error / h): it is never a contact, and a pin at JOINT_ERROR_BIAS keeps a
# length error that decays at 50/s, which made the tower's scheme first order (the
# convergence bench: orders 1.02 to 1.10; at 0, with the rigid members' tensions in the
# damping's free accelerations, 2.09 to 2.22). Its error is then the linearised
# constraint's, (h v_perp)^2 / 2 L a substep.
RIGID_ERROR_BIAS = 0.0
# The damping's elongation acceleration comes from the last substep's measured kick unless
# that kick differs from the free forces' acceleration by more than IMPACT_RATIO times it
# plus IMPACT_FLOOR (m/s^2): then it was an impact at a length limit, not a force.
IMPACT_RATIO = 10.0
IMPACT_FLOOR = 1.0
# Largest Gershgorin bound on the damping matrix S (module docstring) for which the damping
# is taken from its series to S^2 (scalar code) rather than an eigen-decomposition.
SERIES_NORM = 0.1
# Depth (m) to which a node sinks into the ground before the contact's position correction
# acts: without any, a node corrected back to exactly touching (pymunk's circle and
# segment at their contact distance, to the last bit) is not in contact in the next substep and falls
# freely through it, which a 100 N load turns into 0.65 J of kinetic energy from nothing.
GROUND_SLOP = 1e-9


# A member found beyond a length limit by more than this fraction of its stroke at the
# start of a substep (the overshoot world.MOTION_FRACTION aims at, so never in a
# well-resolved step) has its nodes projected back onto the limit after the substep:
# pymunk's velocity-level joints let a member pass a limit by one substep's motion at an
# impact, drift outward while it swings around a node fast, and give back a penetration
# only at their bias rate (50/s). Where the substeps cannot resolve a contact (the
# max_substeps cap, or a fixed count), the projection keeps the limit, as the reference
# does at every contact. PROJECTION_ITERATIONS Gauss-Seidel sweeps over the APAM limits
# and the rigid members reach PROJECTION_PRECISION of the stroke, or, where they do not
# (near-parallel limits acting at once), as many Newton steps on the active set
# (substep_kernels._project_active_set).
PROJECTION_SLACK = 2e-4
PROJECTION_ITERATIONS = 50
PROJECTION_PRECISION = 1e-9


@dataclass(frozen=True, eq=False)
class TrussTables:
    """A scene's truss as the simulation steps it (``truss_tables`` builds it).

    Arrays over the APAMs (n), the rigid members, the nodes; tuples where scalar code
    (the stability bound, the adaptive substep) reads them entry by entry."""

    scene: Scene
    taut_margin: float
    members: np.ndarray  # (n, 2) int: every APAM's end nodes
    member_nodes: tuple[tuple[int, int], ...]  # the same, as tuples (scalar code)
    rigid: np.ndarray  # (r, 2) int: every rigid member's end nodes
    free: tuple[int, ...]  # the free nodes
    member_models: tuple[MemberModel, ...]  # every APAM's tabulated model (alike APAMs share one)
    min_lengths: np.ndarray  # (n,) m
    max_lengths: np.ndarray
    damping: np.ndarray  # (n,) N s/m
    masses: np.ndarray  # (nodes,) kg
    inverse_masses: np.ndarray  # (nodes,) 1/kg, 0 for a fixed node
    inverse_mass_list: tuple[float, ...]
    guides: tuple[tuple[int, np.ndarray], ...]  # (node, unit direction) of every guided node
    guide_of: dict[int, tuple[float, float]]  # the same, by node
    damped: bool  # any member damping
    couplings: tuple[tuple[int, int, float], ...]  # (i, j, W_ij / (n_i . n_j)) of members sharing a free node
    # the same (r, i, weight) of a rigid member r and an APAM i, and (r, s) of two rigid members
    # (of one: its ends' inverse masses summed): the rigid members' tensions in the damping's
    # free accelerations (substep_kernels._rigid_tensions)
    rigid_couplings: tuple[tuple[int, int, float], ...]
    rigid_weights: np.ndarray  # (r, r)
    member_table: tuple[tuple, ...]  # per APAM (a, b, model, damping, sqrt(damping), W_ii)
    limit_table: tuple[tuple[int, int, float, float], ...]  # per APAM (a, b, low, high) widened by the slack
    projected: tuple[tuple[int, int, float, float, float], ...]  # (a, b, low, high, precision): APAMs, rigid
    ground_scale: tuple[float, ...]  # per free node: the smallest stroke of its APAMs
    ground_table: tuple[tuple[int, float], ...]  # (node, ground - slack) of every free node (none without)
    ground_projected: tuple[tuple[int, float, float], ...]  # (node, ground, precision)

    @property
    def constraint_rows(self) -> int:
        """The rows of the truss's statics (``sim.apex_stiffness``): its rigid members, APAMs
        (held on a limit), guides and, with a ground, its free nodes."""
        ground = len(self.free) if self.scene.ground is not None else 0
        return len(self.rigid) + len(self.members) + len(self.guides) + ground

    def gravity_forces(self) -> np.ndarray:
        """(nodes, 2) weight of every node (N); zero without gravity."""
        g = np.zeros(2) if self.scene.gravity is None else np.array(self.scene.gravity)
        return self.masses[:, None] * g


def truss_tables(scene: Scene, taut_margin: float = TAUT_MARGIN,
                 member_models: tuple[MemberModel, ...] | None = None) -> TrussTables:
    """The tables of ``scene``'s truss, its member models tabulated at ``taut_margin``
    (or ``member_models``, one per APAM, where the caller has them: a drawn robot's, scaled
    from the nominal ones, ``MemberModel.scaled``)."""
    members = np.array([m.nodes for m in scene.apams], dtype=int)
    member_nodes = tuple(tuple(m.nodes) for m in scene.apams)
    rigid = np.array([m.nodes for m in scene.rigid_members], dtype=int).reshape(-1, 2)
    free = scene.free_nodes
    if member_models is None:
        member_models = tuple(member_model(apam, taut_margin) for apam in scene.apam_models)
    elif len(member_models) != len(scene.apams):
        raise ValueError(f"member_models must have one model per APAM ({len(scene.apams)}), got {len(member_models)}")
    min_lengths = np.array([m.actuator.min_length for m in scene.apams])
    max_lengths = np.array([m.actuator.max_length for m in scene.apams])
    damping = np.array([m.actuator.damping for m in scene.apams])
    masses = np.array([node.mass for node in scene.nodes])
    inverse_masses = np.array([0.0 if node.fixed else 1.0 / node.mass for node in scene.nodes])
    guides = tuple((i, np.array(node.guide)) for i, node in enumerate(scene.nodes) if node.guide)
    w = inverse_masses.tolist()
    # the exact damping's constants: per member pair sharing a free node W_ij / (n_i . n_j)
    # (the shared nodes' inverse masses, signed + when the node is the same end of both)
    ends: list[dict[int, float]] = [{a: -1.0, b: 1.0} for a, b in member_nodes]
    rigid_ends: list[dict[int, float]] = [{a: -1.0, b: 1.0} for a, b in rigid.tolist()]

    def shared(e: dict[int, float], f: dict[int, float]) -> float:
        return sum(e[q] * f[q] * w[q] for q in e if q in f)

    couplings = [(i, j, weight) for i in range(len(ends)) for j in range(i + 1, len(ends))
                 for weight in [shared(ends[i], ends[j])] if weight != 0.0]
    rigid_couplings = tuple((r, i, weight) for r in range(len(rigid_ends)) for i in range(len(ends))
                            for weight in [shared(rigid_ends[r], ends[i])] if weight != 0.0)
    rigid_weights = np.array([[shared(e, f) for f in rigid_ends] for e in rigid_ends],
                             dtype=float).reshape(len(rigid_ends), len(rigid_ends))
    member_table = tuple((a, b, model, c, math.sqrt(c), w[a] + w[b])
                         for (a, b), model, c in zip(member_nodes, member_models, damping.tolist(), strict=True))
    # the projection's: per APAM its limits widened by the slack that triggers it, and per
    # length the projection keeps (the APAM limits, then the rigid members at their built length)
    stroke = (max_lengths - min_lengths).tolist()
    limits = list(zip(member_nodes, min_lengths.tolist(), max_lengths.tolist(), stroke, strict=True))
    limit_table = tuple((a, b, low - PROJECTION_SLACK * span, high + PROJECTION_SLACK * span)
                        for (a, b), low, high, span in limits)
    positions = [node.position for node in scene.nodes]
    projected = tuple(
        (a, b, low, high, PROJECTION_PRECISION * span) for (a, b), low, high, span in limits
    ) + tuple(
        (a, b, length, length, PROJECTION_PRECISION * length)
        for a, b in rigid.tolist()
        for length in [math.dist(positions[a], positions[b])]
    )
    # the ground's length scale at each free node: the smallest stroke of the APAMs there
    # (of all APAMs, for a node that has none), as the limits use the stroke
    scale: dict[int, float] = {}
    for (a, b), span in zip(member_nodes, stroke, strict=True):
        for node in (a, b):
            scale[node] = min(scale.get(node, math.inf), span)
    ground_scale = tuple(scale.get(i, min(stroke)) for i in free)
    ground = scene.ground
    ground_table = () if ground is None else tuple(
        (node, ground - PROJECTION_SLACK * span) for node, span in zip(free, ground_scale, strict=True))
    ground_projected = () if ground is None else tuple(
        (node, ground, PROJECTION_PRECISION * span) for node, span in zip(free, ground_scale, strict=True))
    return TrussTables(
        scene=scene, taut_margin=taut_margin, members=members, member_nodes=member_nodes, rigid=rigid, free=free,
        member_models=member_models, min_lengths=min_lengths, max_lengths=max_lengths, damping=damping,
        masses=masses, inverse_masses=inverse_masses, inverse_mass_list=tuple(w), guides=guides,
        guide_of={i: (float(d[0]), float(d[1])) for i, d in guides}, damped=bool(np.any(damping > 0)),
        couplings=tuple(couplings), rigid_couplings=rigid_couplings, rigid_weights=rigid_weights,
        member_table=member_table, limit_table=limit_table, projected=projected,
        ground_scale=ground_scale, ground_table=ground_table, ground_projected=ground_projected)


@dataclass(frozen=True)
class KernelTables:
    """A truss's tables as the compiled kernels take them (arrays; ``kernel_tables``)."""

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
    rigid_pair_r: np.ndarray  # (couplings,) TrussTables.rigid_couplings' rigid members,
    rigid_pair_i: np.ndarray  # APAMs
    rigid_pair_weight: np.ndarray  # and weights
    rigid_weights: np.ndarray  # (rigid, rigid) TrussTables.rigid_weights
    guide_nodes: np.ndarray  # (guides,) in TrussTables.guides' order
    guide_directions: np.ndarray  # (guides, 2) their unit directions
    weights: np.ndarray  # (F, 2) every free node's weight (N)
    has_ground: bool
    ground_height: float  # (m; 0 without a ground)

    @property
    def rigid_tension_tables(self) -> tuple[np.ndarray, ...]:
        """The tables ``substep_kernels._rigid_tensions`` reads, in ``ForceArguments``' order."""
        return (self.rigid_a, self.rigid_b, self.rigid_pair_r, self.rigid_pair_i, self.rigid_pair_weight,
                self.rigid_weights)


def kernel_tables(tables: TrussTables) -> KernelTables:
    """The truss ``tables``' members, models, limits, guides and ground packed for the
    compiled kernels (``substep_kernels``, ``apex_stiffness``), the members grouped by their
    MemberModel (one group when all APAMs are alike)."""
    world = tables
    groups: dict[int, tuple] = {}
    for i, model in enumerate(tables.member_models):
        groups.setdefault(id(model), (model, []))[1].append(i)
    models = [model for model, _ in groups.values()]
    member_group = np.zeros(len(tables.members), dtype=np.int64)
    for group, (_, index) in enumerate(groups.values()):
        member_group[np.array(index)] = group
    scalars = [model.kernel_scalars for model in models]
    assert len(scalars[0]) == len(MODEL_FIELDS)
    limits = np.array([limit[:2] for limit in world.projected], dtype=np.int64).reshape(-1, 2)
    bounds = np.array([limit[2:] for limit in world.projected], dtype=float).reshape(-1, 3)
    guides = np.zeros((len(world.scene.nodes), 2))
    guided = np.zeros(len(world.scene.nodes), dtype=bool)
    for node, direction in world.guide_of.items():
        guides[node], guided[node] = direction, True
    ground = np.array(world.ground_projected, dtype=float).reshape(-1, 3)
    pairs = np.array(world.rigid_couplings, dtype=float).reshape(-1, 3)
    return KernelTables(
        member_a=world.members[:, 0].astype(np.int64), member_b=world.members[:, 1].astype(np.int64),
        member_group=member_group, model_scalars=np.array(scalars, dtype=float),
        model_values=np.array([model.kernel_values for model in models]),
        model_tangents=np.array([model.kernel_tangents for model in models]),
        limit_a=limits[:, 0].copy(), limit_b=limits[:, 1].copy(), limit_low=bounds[:, 0].copy(),
        limit_high=bounds[:, 1].copy(), limit_precision=bounds[:, 2].copy(), guides=guides, guided=guided,
        ground_nodes=ground[:, 0].astype(np.int64), ground_heights=ground[:, 1].copy(),
        ground_precision=ground[:, 2].copy(), rigid_a=world.rigid[:, 0].astype(np.int64),
        rigid_b=world.rigid[:, 1].astype(np.int64), rigid_pair_r=pairs[:, 0].astype(np.int64),
        rigid_pair_i=pairs[:, 1].astype(np.int64), rigid_pair_weight=pairs[:, 2].copy(),
        rigid_weights=world.rigid_weights,
        guide_nodes=np.array([node for node, _ in world.guides], dtype=np.int64),
        guide_directions=np.array([direction for _, direction in world.guides], dtype=float).reshape(-1, 2),
        weights=world.gravity_forces()[np.asarray(world.free, dtype=int)], has_ground=world.scene.ground is not None,
        ground_height=0.0 if world.scene.ground is None else float(world.scene.ground))
