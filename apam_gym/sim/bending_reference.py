"""An independent high-accuracy integration of the bending device's equations (no pymunk),
for motion that stays off its limits.

The reference integrates the simulator's equations for the disks above the clamped base:
rigid bodies of the device's masses and moments, the cells' forces and torques from the
model itself (``model.bending.BendingCell.disk_wrenches``: the exact gradient at the
model's 24 strips a sector, not the simulator's compiled 8), the shear stiffness and the
viscous damping of the cells' gap, bend and shear rates in their mean frames (written here
again from their definitions), gravity and the tip load; the chamber pressures are held
over each env step, as the simulator holds them. scipy's ``solve_ivp`` (DOP853, rtol 1e-10)
integrates each step. It has no limits: an edge strip reaching the disk stack or the taut
membrane ends the run with ``LimitReached`` (the simulator's contacts are its joints' and
faces'; this reference measures its integration away from them).
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from apam_gym.scene import BendingDevice

__all__ = ["BendingReference", "LimitReached"]


class LimitReached(RuntimeError):
    """An edge strip of a cell reached the disk stack or the taut membrane: beyond this
    reference's reach."""


class BendingReference:
    """The device's equations integrated by scipy (the module docstring)."""

    def __init__(self, device: BendingDevice, rtol: float = 1e-10, atol: float = 1e-13, method: str = "DOP853") -> None:
        self.device = d = device
        self.cell = d.cell
        self.masses = d.masses
        self.moments = self.masses * d.radius**2 / 4
        self.gravity = np.zeros(2) if d.gravity is None else np.asarray(d.gravity, dtype=float)
        self.rtol, self.atol, self.method = rtol, atol, method
        self.evaluations = 0

    def _accelerations(self, poses: np.ndarray, velocities: np.ndarray, pressures: np.ndarray,
                       tip_load: np.ndarray) -> np.ndarray:
        """(cells, 3) every disk's linear and angular acceleration; ``poses`` and
        ``velocities`` (cells + 1, 3) with the base's first. Every cell at once: its
        coordinates in its mean frame, the model's generalized forces (``BendingCell``'s
        exact gradient) plus the shear stiffness's and the damping's, and their wrenches on
        the two disks by ``BendingCell.disk_wrenches``' chain rule."""
        d = self.device
        lower, upper = poses[:-1], poses[1:]
        mean = (lower[:, 2] + upper[:, 2]) / 2
        axis = np.column_stack([-np.sin(mean), np.cos(mean)])
        side = np.column_stack([np.cos(mean), np.sin(mean)])
        delta, rate = upper[:, :2] - lower[:, :2], velocities[1:] - velocities[:-1]
        a, s = np.sum(delta * axis, axis=1), np.sum(delta * side, axis=1)
        beta = lower[:, 2] - upper[:, 2]
        u_a, u_beta, u_s = (np.asarray(v, dtype=float) for v in self.cell.generalized_forces(
            a, beta, s, pressures[0], pressures[1:]))
        spin = (velocities[:-1, 2] + velocities[1:, 2]) / 2
        # the rates in the mean frame: a' = dv . axis - s mean', s' = dv . side + a mean'
        u_a = u_a + d.gap_damping * (np.sum(rate[:, :2] * axis, axis=1) - s * spin)
        u_s = u_s + d.shear_stiffness * s + d.shear_damping * (np.sum(rate[:, :2] * side, axis=1) + a * spin)
        u_beta = u_beta + d.bend_damping * (velocities[:-1, 2] - velocities[1:, 2])
        force_upper = -(u_a[:, None] * axis + u_s[:, None] * side)
        turning = -(-u_a * s + u_s * a) / 2
        wrench = np.zeros_like(poses)
        wrench[:-1, :2] -= force_upper
        wrench[:-1, 2] += turning - u_beta
        wrench[1:, :2] += force_upper
        wrench[1:, 2] += turning + u_beta
        wrench[1:, :2] += self.masses[:, None] * self.gravity
        wrench[-1, :2] += tip_load
        return wrench[1:] / np.column_stack([self.masses, self.masses, self.moments])

    def _edge_margins(self, poses: np.ndarray) -> np.ndarray:
        """Every edge strip's distance (m) inside its limits, [stack, taut], (cells, 2)."""
        d = self.device
        sides = np.column_stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])])
        out = np.zeros((d.cells, 2))
        for j, x in enumerate((-d.radius, d.radius)):
            edges = poses[:, :2] + x * sides
            chords = np.linalg.norm(edges[1:] - edges[:-1], axis=1)
            out[:, j] = np.minimum(chords - d.min_cell_length, d.membrane_length - chords)
        return out

    def run(self, start: np.ndarray, pressures: np.ndarray, tip_loads: np.ndarray | None = None) -> np.ndarray:
        """(steps + 1, cells + 1, 3) the disks' poses at every step boundary from ``start``
        ((cells + 1, 3), at rest) under ``pressures`` (steps, 4), each held over its step,
        and ``tip_loads`` (steps, 2; default none). Raises ``LimitReached`` where an edge
        strip reaches a limit."""
        d = self.device
        pressures = np.asarray(pressures, dtype=float)
        tip_loads = np.zeros((len(pressures), 2)) if tip_loads is None else np.asarray(tip_loads, dtype=float)
        base = np.asarray(start, dtype=float)[0].copy()
        y = np.concatenate([np.asarray(start, dtype=float)[1:].ravel(), np.zeros(3 * d.cells)])
        out = [np.asarray(start, dtype=float).copy()]

        def unpack(state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            poses = np.vstack([base, state[:3 * d.cells].reshape(d.cells, 3)])
            velocities = np.vstack([np.zeros(3), state[3 * d.cells:].reshape(d.cells, 3)])
            return poses, velocities

        for k in range(len(pressures)):
            def rhs(_t, state, p=pressures[k], load=tip_loads[k]):
                self.evaluations += 1
                poses, velocities = unpack(state)
                return np.concatenate([velocities[1:].ravel(), self._accelerations(poses, velocities, p, load).ravel()])

            def limit(_t, state):
                return float(self._edge_margins(unpack(state)[0]).min())

            limit.terminal = True
            result = solve_ivp(rhs, (0.0, d.time_step), y, method=self.method, rtol=self.rtol, atol=self.atol,
                               events=limit)
            if result.status == 1:
                raise LimitReached(f"an edge strip reached a limit in step {k} of the reference's run")
            y = result.y[:, -1]
            out.append(unpack(y)[0])
        return np.array(out)
