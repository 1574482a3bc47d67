"""One truss of a scene as both integrators step it (``TrussWorld``): the interface the
single env, the renderer and the controllers read, and the statics of a state from the
model (lengths, tensions, contacts, apex stiffness, the frequency bound, the checks'
measures), written once for ``BatchedWorld`` (one truss of the batch engine) and its
``AdaptiveWorld``, which implement the dynamics."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from apam_gym.model.member_model import TAUT_MARGIN
from apam_gym.model.pneumatics import Pneumatics
from apam_gym.model.statics import (
    HELD_TOLERANCE,
    MECHANISM_RESIDUAL,
    REDUCED_RCOND,
    member_geometry,
)
from apam_gym.scene import Scene
from apam_gym.sim.apex_stiffness import apex_stiffnesses
from apam_gym.sim.stability import omega_bound, stable_substep_from, step_bounds
from apam_gym.sim.truss import KernelTables, TrussTables, kernel_tables, truss_tables

__all__ = ["CONTACT_FRACTION", "LIMIT_TOLERANCE", "REACTION_TOLERANCE", "WORKSPACE", "Contacts", "StepReport",
           "TrussWorld", "failure_reason"]

# A length outside its limits by more than this fraction of the member's stroke (max -
# min length) ends the episode as a numerical failure: pymunk's joints are soft (a member
# overshoots a limit by up to one substep's motion at an impact, and the joint then
# removes the error at its bias rate), but beyond this the joint has given way. The
# stroke, not the limit itself, is the scale: a disk stack may be microns long on an
# actuator whose stroke is a quarter of a millimetre.
LIMIT_TOLERANCE = 0.02
# apex_stiffness takes an APAM within this fraction of its stroke of a length limit (or
# beyond it), and a free node within this fraction of the smallest stroke of its APAMs of
# the ground (or below it), for a contact, held there if statics gives its reaction the
# sign of a contact (``TrussWorld.contacts``). pymunk's joints are soft: a member resting on a
# limit sits beyond it by about one substep's kick (h^2 F / m, 1e-5 of the stroke at the
# adaptive substeps; 1e-15 once settled), and by up to PROJECTION_SLACK (2e-4) before it
# is projected back; 5x that finds every held contact, and is 0.13 mm of the shipped
# 13 cm stroke: a member clear of its limit by more than that is not on it.
CONTACT_FRACTION = 1e-3
# A contact's reaction (N) must have the contact's sign by more than this fraction of the
# static forces (the largest of |weights + load| and the model tensions) to hold it: that
# is above the rounding of the least-squares statics (1e-15 relative) and the force
# imbalance of a settled simulation (1e-13 to 1e-11 of the weight, tests/sim/test_settled_states.py), and
# far below any reaction that changes the stiffness measurably. A contact with no
# reaction to speak of (touching without force) is not held.
REACTION_TOLERANCE = 1e-9
# A node farther than this (m) from the origin ends the episode as a numerical failure.
WORKSPACE = 100.0


def failure_reason(finite: bool, far: bool = False, beyond: float = 0.0, below: float = 0.0) -> str | None:
    """Why a truss's state cannot go on, from its checks (the first that fails, in this
    order), or None: a non-finite node state, a node beyond the ``WORKSPACE``, a length
    limit (``beyond``) or the ground (``below``) given way by more than ``LIMIT_TOLERANCE``
    of the stroke. Every integrator's failures, in the same words."""
    if not finite:
        return "non-finite node state"
    if far:
        return f"a node left the {WORKSPACE:g} m workspace"
    if beyond > LIMIT_TOLERANCE:
        return (f"a length limit's joint gave way: {100 * beyond:.1f} % of the stroke beyond "
                f"it (tolerance {100 * LIMIT_TOLERANCE:.0f} %)")
    if below > LIMIT_TOLERANCE:
        return (f"the ground gave way: a node {100 * below:.1f} % of its members' stroke "
                f"below it (tolerance {100 * LIMIT_TOLERANCE:.0f} %)")
    return None


@dataclass(frozen=True)
class StepReport:
    """What one env step of the world did."""

    substeps: int
    failure: str | None = None


@dataclass(frozen=True)
class Contacts:
    """The unilateral constraints that hold a truss at one state (``TrussWorld.contacts``).

    Attributes
    ----------
    members : tuple of int
        APAMs held on a length limit.
    member_reactions : ndarray, shape (len(members),)
        Each limit's reaction as a tension (N): positive where the taut membrane pulls,
        negative where the disk stack pushes. The member's force is its model tension
        plus this.
    ground_nodes : tuple of int
        Free nodes resting on the ground.
    ground_reactions : ndarray, shape (len(ground_nodes),)
        The ground's upward force on each (N, positive).
    rigid_tensions : ndarray, shape (len(rigid members),)
        The rigid members' tensions (N) from the same statics.
    """

    members: tuple[int, ...]
    member_reactions: np.ndarray
    ground_nodes: tuple[int, ...]
    ground_reactions: np.ndarray
    rigid_tensions: np.ndarray


def apex_stiffness_arguments(kernel: KernelTables, tables: TrussTables) -> tuple:
    """The constant arguments of the compiled statics (``sim.apex_stiffness.apex_stiffnesses``)
    for a truss: between the state (positions, pressures, load, directions) and the outputs
    (stiffness, held, reactions)."""
    free = np.array(tables.free, dtype=np.int64)
    return (free, int(np.flatnonzero(free == tables.scene.apex)[0]), kernel.member_a, kernel.member_b,
            kernel.member_group, kernel.model_scalars, kernel.model_values, kernel.model_tangents,
            tables.min_lengths, tables.max_lengths, kernel.rigid_a, kernel.rigid_b, kernel.guide_nodes,
            kernel.guide_directions, kernel.has_ground, kernel.ground_height, np.array(tables.ground_scale),
            kernel.weights, CONTACT_FRACTION, REACTION_TOLERANCE, HELD_TOLERANCE, REDUCED_RCOND, MECHANISM_RESIDUAL)


class TrussWorld:
    """One truss of a Scene: its tables (``sim.truss``), its state, and the model's statics
    at a state.

    State: node positions and velocities and the chamber pressures ``(n, 2)`` in Pa;
    ``external_force`` (N, at the apex) is held over a step. A subclass implements the
    dynamics: ``positions()``, ``velocities()``, ``pressures``, ``set_state`` and
    ``step(command, pneumatics) -> StepReport``.
    """

    def __init__(self, scene: Scene, *, taut_margin: float = TAUT_MARGIN, tables: TrussTables | None = None
                 ) -> None:
        """``tables``: the scene's truss tables (``sim.truss.truss_tables``), built here if None."""
        self.scene = scene
        self.taut_margin = taut_margin
        self.tables = t = truss_tables(scene, taut_margin) if tables is None else tables
        self.members, self.rigid, self.free = t.members, t.rigid, t.free
        self.member_models = t.member_models
        self.min_lengths, self.max_lengths, self.damping = t.min_lengths, t.max_lengths, t.damping
        self.masses, self.inverse_masses, self.guides = t.masses, t.inverse_masses, t.guides
        self.external_force = np.zeros(2)
        self._statics: tuple | None = None  # the compiled statics' constant arguments, once asked for

    # -- dynamics (the integrator's) ---------------------------------------------------------
    def positions(self) -> np.ndarray:
        """(nodes, 2) node positions (m)."""
        raise NotImplementedError

    def velocities(self) -> np.ndarray:
        """(nodes, 2) node velocities (m/s); zero for fixed nodes."""
        raise NotImplementedError

    def set_state(self, positions: np.ndarray, velocities: np.ndarray, pressures: np.ndarray) -> None:
        """Place the nodes and set the chamber pressures (fixed nodes keep their place)."""
        raise NotImplementedError

    def step(self, command: np.ndarray, pneumatics: Pneumatics) -> StepReport:
        """One env step toward the chambers' ``command`` (n, 2) Pa under ``external_force``."""
        raise NotImplementedError

    # -- the model's statics at a state ---------------------------------------------------------
    def lengths(self, positions: np.ndarray | None = None) -> np.ndarray:
        """(n,) APAM member lengths (m)."""
        positions = self.positions() if positions is None else positions
        return member_geometry(positions, self.members)[0]

    def tensions_and_stiffnesses(self, lengths: np.ndarray | None = None,
                                 pressures: np.ndarray | None = None
                                 ) -> tuple[np.ndarray, np.ndarray]:
        """(n,) tensions (N) and axial stiffnesses (N/m) as the simulation applies them."""
        lengths = self.lengths() if lengths is None else lengths
        pressures = self.pressures if pressures is None else pressures
        pairs = [model.tension_and_stiffness(float(L), float(p[0]), float(p[1]))
                 for model, L, p in zip(self.member_models, lengths, pressures, strict=True)]
        return np.array([t for t, _ in pairs]), np.array([k for _, k in pairs])

    def kinetic_energy(self) -> float:
        v = self.velocities()
        return float(0.5 * np.sum(self.masses[:, None] * v * v))

    def gravity_forces(self) -> np.ndarray:
        """(N, 2) weight of every node (N); zero without gravity."""
        return self.tables.gravity_forces()

    def contacts(self) -> Contacts:
        """The length limits and ground contacts that hold the truss at the current state.

        Candidates are the APAMs within ``CONTACT_FRACTION`` of their stroke of a length
        limit or beyond it, and the free nodes within ``CONTACT_FRACTION`` of the smallest
        stroke of their APAMs of the scene's ``ground`` or below it. Their reactions, with
        the rigid members' tensions and the guides' forces, are the least-squares solution
        of the statics of the free nodes: they balance the weights, the apex load
        (``external_force``) and the model tensions, pymunk reporting only the magnitude
        of a joint's impulse. A candidate whose reaction lacks its contact's sign (a taut
        membrane pulls, a disk stack pushes, the ground pushes up) by more than
        ``REACTION_TOLERANCE`` of the forces is dropped, the most wrong one first, and the
        statics solved again without it (an active set), until every remaining one holds.
        Where the held contacts make the truss statically indeterminate, the reactions are
        the least-squares (minimum norm) ones. The compiled statics compute them, the same
        call that gives the apex stiffness (``sim.apex_stiffness``). It is a static estimate: in motion the
        imbalance of the forces is inertia, so a node falling within ``CONTACT_FRACTION``
        of the ground (0.13 mm on the shipped strokes) already counts as held by it; at
        rest and in slow motion, where a stiffness is meaningful, it is exact.

        Returns
        -------
        Contacts
            The held members and ground nodes with their reactions, and the rigid members'
            tensions from the same statics.
        """
        # (the held set and the reactions do not depend on the stiffness's direction)
        _, held, reactions = self._held(self.positions(), self.pressures, self.external_force,
                                        np.array([0.0, 1.0]))
        r, n, G = len(self.rigid), len(self.members), len(self.guides)
        members = [i for i in range(n) if held[r + i]]
        ground = [j for j in range(len(held) - r - n - G) if held[r + n + G + j]]
        return Contacts(
            members=tuple(members),
            member_reactions=reactions[[r + i for i in members]],
            ground_nodes=tuple(self.free[j] for j in ground),
            ground_reactions=-reactions[[r + n + G + j for j in ground]],
            rigid_tensions=reactions[:r].copy(),
        )

    def _held(self, positions: np.ndarray, pressures: np.ndarray, load: np.ndarray, direction: np.ndarray
              ) -> tuple[float, np.ndarray, np.ndarray]:
        """The apex stiffness along ``direction`` at a state, and the held constraints and
        their reactions (rows: rigid members, APAMs, guides, ground nodes), from the
        compiled statics the batch answers with (``sim.apex_stiffness``)."""
        if self._statics is None:
            self._statics = apex_stiffness_arguments(kernel_tables(self.tables), self.tables)
        R = self.tables.constraint_rows
        stiffness, held, reactions = np.empty(1), np.zeros((1, R), dtype=bool), np.zeros((1, R))
        apex_stiffnesses(np.ascontiguousarray(positions, dtype=float)[None],
                         np.ascontiguousarray(pressures, dtype=float).reshape(1, -1, 2),
                         np.ascontiguousarray(load, dtype=float).reshape(1, 2),
                         np.ascontiguousarray(direction, dtype=float).reshape(1, 2),
                         *self._statics, stiffness, held, reactions)
        return float(stiffness[0]), held[0], reactions[0]

    def apex_stiffness(self, direction: np.ndarray) -> float:
        """Model apex stiffness along ``direction`` at the current state (N/m).

        The stiffness of the truss as it is: rigid members, guides and the contacts that
        hold (``contacts``: an APAM on a length limit, a node on the ground) enter as
        constraints. The geometric stiffness of a rigid member uses its tension from the
        statics, that of an APAM on a limit its model tension plus the limit's reaction.
        ``math.inf`` where the constraints alone hold the apex along ``direction`` (the
        horizontal of the single scene's guided node; every direction of a truss locked
        on its limits), 0.0 for a mechanism (``statics.directional_stiffness``).
        """
        return self.apex_stiffness_at(self.positions(), self.pressures, self.external_force,
                                      direction)

    def apex_stiffness_at(self, positions: np.ndarray, pressures: np.ndarray,
                          load: np.ndarray, direction: np.ndarray) -> float:
        """``apex_stiffness`` at the node positions (N, 2), chamber pressures (n, 2) and
        apex load (2,) given, not the world's own."""
        return self._held(positions, pressures, load, direction)[0]

    def _step_bounds(self, command: np.ndarray | None, positions: list, pressures: np.ndarray | None = None
                     ) -> tuple[list[float], list[float], list[tuple[float, float, float]]]:
        """``stability.step_bounds`` from ``pressures`` (default: the world's)."""
        return step_bounds(self.tables, command, positions, self.pressures if pressures is None else pressures)

    def stable_substep_from(self, command: np.ndarray | None, positions: list,
                            pressures: np.ndarray | None = None) -> float:
        """``stability.stable_substep_from`` for the step from ``positions`` and
        ``pressures`` (default: the world's) toward ``command``."""
        return stable_substep_from(self.tables, command, positions,
                                   self.pressures if pressures is None else pressures)

    def omega_max(self, command: np.ndarray | None = None) -> float:
        """Bound on the largest natural frequency (rad/s) over the next step."""
        positions = self.positions().tolist()
        return omega_bound(self.tables, self._step_bounds(command, positions), positions)

    def ground_violation(self, positions: np.ndarray | None = None) -> float:
        """How far free nodes are below the ground: the largest depth as a fraction of the
        smallest stroke of the node's APAMs (0 above it, and without a ground)."""
        if self.scene.ground is None:
            return 0.0
        positions = self.positions() if positions is None else positions
        depth = (self.scene.ground - positions[list(self.free), 1]) / np.array(self.tables.ground_scale)
        return float(max(np.max(depth), 0.0))

    def limit_violation(self, lengths: np.ndarray) -> float:
        """How far the members are outside their length limits: the largest distance
        beyond a limit as a fraction of that member's stroke (0 inside the limits)."""
        stroke = self.max_lengths - self.min_lengths
        beyond = np.maximum(lengths - self.max_lengths, self.min_lengths - lengths)
        return float(max(np.max(beyond / stroke), 0.0))
