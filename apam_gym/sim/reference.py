"""An independent high-accuracy integration of the truss equations (no pymunk).

The reference integrates the same equations as the simulator: point masses, APAM
tensions from the same model code (``member_model.MemberModel``, including its documented
regularisation near the taut length), viscous axial damping, gravity, the apex load,
first-order chamber pressures (exact exponentials between env steps), rigid members and
guides as bilateral constraints, and the length limits and the scene's ground (a
frictionless floor under every free node) as unilateral constraints. It shares the model
code, not the pymunk code.

Method: ``sim.contact_dynamics.ContactDynamics``, the event-driven integration by Lagrange
multipliers with Moreau's inelastic impacts that the bending device's reference shares:
its coordinates here are the free nodes' positions, its limits the APAMs' lengths and the
ground under every free node, its bilateral constraints the rigid members and the guides.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from apam_gym.model.member_model import TAUT_MARGIN, member_model
from apam_gym.model.pneumatics import Pneumatics, relax_pressures
from apam_gym.scene import Scene
from apam_gym.sim.contact_dynamics import (
    CONTACT_SLACK,
    REST_SPEED,
    SIMULTANEOUS,
    ContactDynamics,
    ReferenceChatterError,
)

__all__ = ["ReferenceChatterError", "ReferenceResult", "ReferenceSimulation"]

@dataclass(frozen=True)
class ReferenceResult:
    """Node positions and velocities (K+1, N, 2) at every env-step boundary, and
    integration statistics."""

    positions: np.ndarray
    velocities: np.ndarray
    evaluations: int
    events: int


class ReferenceSimulation(ContactDynamics):
    """Integrates a Scene under a command sequence with solve_ivp (``ContactDynamics``'
    event-driven integrator: the nodes' positions are its coordinates, the APAMs' length
    limits and the ground its limits).

    ``rtol``/``atol`` and ``method`` go to ``solve_ivp``; ``rest_speed`` (m/s) and
    ``contact_slack`` (m) are the contact tolerances described at ``REST_SPEED`` and
    ``CONTACT_SLACK``. ``python -m apam_gym.reports.bench reference`` measures how much the
    result moves when each is tightened.
    """

    def __init__(self, scene: Scene, pneumatics: Pneumatics, *, taut_margin: float = TAUT_MARGIN,
                 rtol: float = 1e-10, atol: float = 1e-13, method: str = "DOP853",
                 rest_speed: float = REST_SPEED, contact_slack: float = CONTACT_SLACK) -> None:
        for name, value in (("rtol", rtol), ("atol", atol), ("rest_speed", rest_speed),
                            ("contact_slack", contact_slack)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if contact_slack >= SIMULTANEOUS:
            raise ValueError(f"contact_slack must be below SIMULTANEOUS ({SIMULTANEOUS} m), "
                             f"got {contact_slack!r}")
        self.scene = scene
        self.pneumatics = pneumatics
        self.rtol, self.atol, self.method = rtol, atol, method
        self.rest_speed, self.contact_slack = rest_speed, contact_slack
        self.models = [member_model(a, taut_margin) for a in scene.apam_models]
        self.members = np.array([m.nodes for m in scene.apams], dtype=int)
        self.damping = np.array([m.actuator.damping for m in scene.apams])
        self.limits = np.array([(m.actuator.min_length, m.actuator.max_length)
                                for m in scene.apams])
        self.rigid = [m.nodes for m in scene.rigid_members]
        self.free = list(scene.free_nodes)
        self.dof = {node: 2 * k for k, node in enumerate(self.free)}
        nodes = scene.nodes
        self.fixed_positions = np.array([n.position for n in nodes], dtype=float)
        self.rigid_lengths = [math.dist(nodes[a].position, nodes[b].position) for a, b in self.rigid]
        self.guides = [(i, np.array(n.guide), np.array(n.position)) for i, n in enumerate(nodes)
                       if n.guide is not None]
        mass = np.array([nodes[i].mass for i in self.free])
        self.inverse_mass = np.repeat(1.0 / mass, 2)
        gravity = np.zeros(2) if scene.gravity is None else np.array(scene.gravity)
        self.weight = np.concatenate([nodes[i].mass * gravity for i in self.free])
        # Unilateral contacts, keyed by an index: 0..n-1 the APAMs' length limits, then
        # (with a ground) one per free node, the ground under it, a "min" limit on its y.
        self.ground = scene.ground
        self.ground_nodes = [] if scene.ground is None else list(self.free)
        self.contacts = range(len(self.members) + len(self.ground_nodes))

    # -- kinematics --------------------------------------------------------------------
    def _node_state(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        positions = self.fixed_positions.copy()
        velocities = np.zeros_like(positions)
        positions[self.free] = q.reshape(-1, 2)
        velocities[self.free] = v.reshape(-1, 2)
        return positions, velocities

    def _length_row(self, positions, velocities, a, b):
        """(L, dL/dq row, d(dL/dq)/dt . v) of the segment a -> b."""
        delta = positions[b] - positions[a]
        L = math.hypot(*delta)
        n = delta / L
        v_rel = velocities[b] - velocities[a]
        row = np.zeros(len(self.inverse_mass))
        if b in self.dof:
            row[self.dof[b]:self.dof[b] + 2] += n
        if a in self.dof:
            row[self.dof[a]:self.dof[a] + 2] -= n
        along = float(n @ v_rel)
        curvature = (float(v_rel @ v_rel) - along * along) / L
        return L, row, curvature, n, along

    def _contact_row(self, key, positions, velocities):
        """(value, dvalue/dq row, d(row)/dt . v, its limits (low, high), its rate) of
        contact ``key``: a member's length, or a free node's height over the ground."""
        if key < len(self.members):
            a, b = self.members[key]
            L, row, curvature, _, along = self._length_row(positions, velocities, a, b)
            return L, row, curvature, self.limits[key], along
        node = self.ground_nodes[key - len(self.members)]
        row = np.zeros(len(self.inverse_mass))
        row[self.dof[node] + 1] = 1.0
        return (float(positions[node, 1]), row, 0.0, (self.ground, math.inf),
                float(velocities[node, 1]))

    def _contact_value(self, key, positions) -> float:
        """The value of contact ``key`` alone (the event functions' hot path)."""
        if key < len(self.members):
            a, b = self.members[key]
            return math.dist(positions[a], positions[b])
        return float(positions[self.ground_nodes[key - len(self.members)], 1])

    def _bilateral_rows(self, positions, velocities):
        """The rigid members' lengths and the guides' normals, held."""
        rows, bias, residuals = [], [], []
        for (a, b), length in zip(self.rigid, self.rigid_lengths, strict=True):
            L, row, curvature, _, _ = self._length_row(positions, velocities, a, b)
            rows.append(row)
            bias.append(curvature)
            residuals.append(L - length)
        for node, direction, start in self.guides:
            row = np.zeros(len(self.inverse_mass))
            normal = np.array([-direction[1], direction[0]])
            row[self.dof[node]:self.dof[node] + 2] = normal
            rows.append(row)
            bias.append(0.0)
            residuals.append(float(normal @ (positions[node] - start)))
        return rows, bias, residuals

    def _lower_only(self, key) -> bool:
        return key >= len(self.members)  # the ground

    # -- dynamics ----------------------------------------------------------------------
    def _forces(self, positions, velocities, pressures, load):
        f = self.weight.copy()
        apex = self.scene.apex
        f[self.dof[apex]:self.dof[apex] + 2] += load
        lengths = np.empty(len(self.members))
        for i, (a, b) in enumerate(self.members):
            L, _, _, n, along = self._length_row(positions, velocities, a, b)
            lengths[i] = L
            pull = self.models[i].tension(L, pressures[i, 0], pressures[i, 1])
            pull += self.damping[i] * along
            if b in self.dof:
                f[self.dof[b]:self.dof[b] + 2] -= pull * n
            if a in self.dof:
                f[self.dof[a]:self.dof[a] + 2] += pull * n
        return f, lengths

    # -- integration -------------------------------------------------------------------
    def run(self, pressures: np.ndarray, commands: np.ndarray, loads: np.ndarray) -> ReferenceResult:
        """Integrate from the scene's positions at rest and ``pressures`` (n, 2) through
        ``commands`` (K, n, 2) and apex ``loads`` (K, 2), one per env step."""
        dt = self.scene.time_step
        q0 = self.fixed_positions[self.free].ravel()
        y = np.concatenate([q0, np.zeros_like(q0)])
        active: dict[int, str] = {}
        trajectory = [self._node_state(y[: len(q0)], y[len(q0):])]
        self.evaluations = self.events = 0
        pressure = np.array(pressures, dtype=float)
        tau = self.pneumatics.time_constant
        for command, load in zip(self.pneumatics.clip(commands), loads, strict=True):
            start_pressure = pressure

            def state_pressure(time, p0=start_pressure, c=command):
                return relax_pressures(p0, c, time, tau)

            y, active = self._step(y, active, state_pressure, load, dt, len(trajectory) - 1)
            pressure = relax_pressures(start_pressure, command, dt, tau)
            trajectory.append(self._node_state(y[: len(q0)], y[len(q0):]))
        return ReferenceResult(np.array([p for p, _ in trajectory]),
                               np.array([v for _, v in trajectory]), self.evaluations, self.events)

