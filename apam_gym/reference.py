"""An independent high-accuracy integration of the truss equations (no pymunk).

The reference integrates the same equations as the simulator: point masses, APAM
tensions from the same model code (``world.MemberModel``, including its documented
regularisation near the taut length), viscous axial damping, gravity, the apex load,
first-order chamber pressures (exact exponentials between env steps), rigid members and
guides as bilateral constraints, and the length limits as unilateral constraints. It
shares the model code, not the pymunk code.

Method: Lagrange multipliers. With ``G = dg/dq`` of the active constraints,
``M a = f + G^T lam`` and ``G a = -dG/dt v`` give the accelerations; scipy's ``solve_ivp``
(DOP853, rtol 1e-10 by default) integrates between events. Events are a limit being
reached (then a perfectly inelastic impact projects the velocities onto the constraint,
as pymunk's velocity-level joints do) and an active limit's multiplier changing sign
(the limit releases). Commands and loads change at env-step boundaries, where the
integration restarts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from apam_gym.pneumatics import Pneumatics, relax_pressures
from apam_gym.scene import Scene
from apam_gym.world import TAUT_MARGIN, member_model

__all__ = ["ReferenceChatterError", "ReferenceResult", "ReferenceSimulation"]

# More limit events than this within one env step means contacts chattering (Zeno).
MAX_EVENTS_PER_STEP = 200


class ReferenceChatterError(RuntimeError):
    """The event-driven reference cannot resolve a chattering multi-contact."""


@dataclass(frozen=True)
class ReferenceResult:
    """Node positions and velocities (K+1, N, 2) at every env-step boundary, and
    integration statistics."""

    positions: np.ndarray
    velocities: np.ndarray
    evaluations: int
    events: int


class ReferenceSimulation:
    """Integrates a Scene under a command sequence with solve_ivp."""

    def __init__(self, scene: Scene, pneumatics: Pneumatics, *, taut_margin: float = TAUT_MARGIN,
                 rtol: float = 1e-10, atol: float = 1e-13, method: str = "DOP853") -> None:
        self.scene = scene
        self.pneumatics = pneumatics
        self.rtol, self.atol, self.method = rtol, atol, method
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

    def _constraints(self, positions, velocities, active):
        """Rows G and bias terms of the bilateral constraints and the active limits."""
        rows, bias, kinds = [], [], []
        for (a, b) in self.rigid:
            _, row, curvature, _, _ = self._length_row(positions, velocities, a, b)
            rows.append(row)
            bias.append(curvature)
            kinds.append(None)
        for node, direction, _ in self.guides:
            row = np.zeros(len(self.inverse_mass))
            row[self.dof[node]:self.dof[node] + 2] = (-direction[1], direction[0])
            rows.append(row)
            bias.append(0.0)
            kinds.append(None)
        for i, side in active.items():
            a, b = self.members[i]
            _, row, curvature, _, _ = self._length_row(positions, velocities, a, b)
            rows.append(row)
            bias.append(curvature)
            kinds.append((i, side))
        return np.array(rows).reshape(-1, len(self.inverse_mass)), np.array(bias), kinds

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

    def _accelerations(self, y, pressures, load, active):
        half = len(y) // 2
        q, v = y[:half], y[half:]
        positions, velocities = self._node_state(q, v)
        f, lengths = self._forces(positions, velocities, pressures, load)
        G, bias, kinds = self._constraints(positions, velocities, active)
        if len(G) == 0:
            return self.inverse_mass * f, np.zeros(0), kinds, lengths
        W = G * self.inverse_mass  # G M^-1
        lam = np.linalg.solve(W @ G.T, -bias - W @ f)
        return self.inverse_mass * (f + G.T @ lam), lam, kinds, lengths

    def _project_velocities(self, y, active):
        """Perfectly inelastic impact: remove velocity components that violate constraints."""
        half = len(y) // 2
        positions, velocities = self._node_state(y[:half], y[half:])
        G, _, _ = self._constraints(positions, velocities, active)
        if len(G) == 0:
            return y
        v = y[half:]
        W = G * self.inverse_mass
        impulse = np.linalg.solve(W @ G.T, -G @ v)
        y = y.copy()
        y[half:] = v + self.inverse_mass * (G.T @ impulse)
        return y

    def _choose_active(self, y, pressures, load, active):
        """Drop active limits whose multiplier has the releasing sign (until consistent)."""
        while True:
            _, lam, kinds, _ = self._accelerations(y, pressures, load, active)
            releasing = [kind for kind, value in zip(kinds, lam, strict=True) if kind is not None
                         and ((kind[1] == "max" and value > 0) or (kind[1] == "min" and value < 0))]
            if not releasing:
                return active
            active = {i: s for i, s in active.items() if (i, s) != releasing[0]}

    # -- integration -------------------------------------------------------------------
    def run(self, pressures: np.ndarray, commands: np.ndarray, loads: np.ndarray) -> ReferenceResult:
        """Integrate from the scene's positions at rest and ``pressures`` (n, 2) through
        ``commands`` (K, n, 2) and apex ``loads`` (K, 2), one per env step."""
        dt = self.scene.time_step
        q0 = self.fixed_positions[self.free].ravel()
        y = np.concatenate([q0, np.zeros_like(q0)])
        active: dict[int, str] = {}
        trajectory = [self._node_state(y[: len(q0)], y[len(q0):])]
        evaluations = events = 0
        pressure = np.array(pressures, dtype=float)
        tau = self.pneumatics.time_constant
        for command, load in zip(self.pneumatics.clip(commands), loads, strict=True):
            start_pressure = pressure
            t, end = 0.0, dt
            step_events = 0
            while t < end * (1 - 1e-12):
                def state_pressure(time, p0=start_pressure, c=command):
                    return relax_pressures(p0, c, time, tau)

                def rhs(time, state, active=active, load=load):
                    a, _, _, _ = self._accelerations(state, state_pressure(time), load, active)
                    return np.concatenate([state[len(q0):], a])

                event_functions = self._events(active, state_pressure, load, len(q0))
                solution = solve_ivp(rhs, (t, end), y, method=self.method, rtol=self.rtol,
                                     atol=self.atol, events=event_functions or None)
                evaluations += solution.nfev
                if solution.status < 0:
                    raise RuntimeError(f"reference integration failed: {solution.message}")
                y = solution.y[:, -1]
                t = float(solution.t[-1])
                if solution.status == 1:  # an event: a limit reached or released
                    events += 1
                    step_events += 1
                    if step_events > MAX_EVENTS_PER_STEP:
                        raise ReferenceChatterError(
                            f"reference integration: more than {MAX_EVENTS_PER_STEP} limit events "
                            f"in env step {len(trajectory) - 1} (contacts chattering)")
                    fired = next(k for k, times in enumerate(solution.t_events) if len(times))
                    member, side, kind = event_functions[fired].meta
                    if kind == "reach":
                        active = {**active, member: side}
                        y = self._project_velocities(y, active)
                        active = self._choose_active(y, state_pressure(t), load, active)
                    else:
                        active = {i: s for i, s in active.items() if i != member}
            pressure = relax_pressures(start_pressure, command, dt, tau)
            trajectory.append(self._node_state(y[: len(q0)], y[len(q0):]))
        return ReferenceResult(np.array([p for p, _ in trajectory]),
                               np.array([v for _, v in trajectory]), evaluations, events)

    def _events(self, active, state_pressure, load, half):
        functions = []
        for i, (a, b) in enumerate(self.members):
            if i in active:
                side = active[i]
                index = len(self.rigid) + len(self.guides) + list(active).index(i)

                def release(time, state, index=index):
                    _, lam, _, _ = self._accelerations(state, state_pressure(time), load, active)
                    return lam[index]

                release.direction = 1.0 if side == "max" else -1.0
                release.meta = (i, side, "release")
                release.terminal = True
                functions.append(release)
                continue
            low, high = self.limits[i]

            def reach_max(time, state, a=a, b=b, high=high):
                positions, _ = self._node_state(state[:half], state[half:])
                return math.dist(positions[a], positions[b]) - high

            def reach_min(time, state, a=a, b=b, low=low):
                positions, _ = self._node_state(state[:half], state[half:])
                return math.dist(positions[a], positions[b]) - low

            for function, side, direction in ((reach_max, "max", 1.0), (reach_min, "min", -1.0)):
                function.direction = direction
                function.terminal = True
                function.meta = (i, side, "reach")
                functions.append(function)
        return functions
