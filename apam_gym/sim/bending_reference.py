"""An independent high-accuracy integration of the bending device's equations (no pymunk),
through its limits.

The reference integrates the simulator's equations for the disks above the clamped base:
rigid bodies of the device's masses and moments, the cells' forces and torques from the
model itself (``model.bending.BendingCell.generalized_forces``: its gradient at the model's
24 strips a sector, not the simulator's compiled 8, through the strips' volume slope of
the same ``MemberModel`` the simulator tabulates, its taut regularisation included, as the
trusses' reference takes their tensions: the exact slope's curvature grows without bound
at the taut membrane, and a taut-bound run diverged on it), the shear stiffness and the
viscous damping of the cells' gap, bend and shear rates in their mean frames (written here
again from their definitions), gravity and the tip load; the chamber pressures are held
over each env step, as the simulator holds them. Its limits are the simulator's: every
cell's two edge chords (its ``SlideJoint``s) between the disk stack and the taut membrane,
unilateral constraints. ``sim.contact_dynamics.ContactDynamics`` integrates (scipy's
``solve_ivp``, DOP853, rtol 1e-10, between events; Moreau's perfectly inelastic impacts at
a limit reached, the resting limits held while their multipliers hold), as the trusses'
reference does; its coordinates are the free disks' poses ``(x, y, theta)``, its masses
``(m, m, m R^2 / 4)`` each.
"""

from __future__ import annotations

import math

import numpy as np

from apam_gym.model.member_model import TAUT_MARGIN, member_model
from apam_gym.scene import BendingDevice
from apam_gym.sim.contact_dynamics import CONTACT_SLACK, REST_SPEED, ContactDynamics

__all__ = ["BendingReference"]


class BendingReference(ContactDynamics):
    """The device's equations integrated by scipy through its limits (the module
    docstring); ``rtol``, ``atol``, ``method``, ``rest_speed`` and ``contact_slack`` as
    the trusses' ``ReferenceSimulation`` takes them, and the ``taut_margin`` of the strips'
    regularised volume slope (the simulator's)."""

    def __init__(self, device: BendingDevice, rtol: float = 1e-10, atol: float = 1e-13, method: str = "DOP853",
                 rest_speed: float = REST_SPEED, contact_slack: float = CONTACT_SLACK,
                 taut_margin: float = TAUT_MARGIN) -> None:
        self.device = d = device
        self.cell = d.cell
        model = member_model(self.cell.apam, taut_margin)
        self._volume_slope = lambda chords: model.cell_slopes(np.asarray(chords, dtype=float))[0]
        self.masses = d.masses
        self.moments = self.masses * d.radius**2 / 4
        self.gravity = np.zeros(2) if d.gravity is None else np.asarray(d.gravity, dtype=float)
        self.rtol, self.atol, self.method = rtol, atol, method
        self.rest_speed, self.contact_slack = rest_speed, contact_slack
        self.inverse_mass = 1.0 / np.column_stack([self.masses, self.masses, self.moments]).ravel()
        # limit 2 i + e: cell i's edge chord at x = -R (e = 0) or +R (e = 1)
        self.contacts = range(2 * d.cells)
        self._limits = (d.min_cell_length, d.membrane_length)
        self._base = np.array([*d.base, d.base_angle], dtype=float)

    # -- kinematics --------------------------------------------------------------------
    def _node_state(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The disks' poses and velocities (cells + 1, 3), the base's first, from the free
        disks' coordinates."""
        poses = np.vstack([self._base, q.reshape(-1, 3)])
        velocities = np.vstack([np.zeros(3), v.reshape(-1, 3)])
        return poses, velocities

    def _edge(self, key, poses, velocities):
        """Cell ``key // 2``'s edge chord at side ``x``: its vector, rate, the two disks'
        edge directions and the side."""
        i, x = key // 2, self.device.radius * (2 * (key % 2) - 1)
        directions = []
        for j in (i, i + 1):
            theta = poses[j, 2]
            directions.append((np.array([math.cos(theta), math.sin(theta)]),
                               np.array([-math.sin(theta), math.cos(theta)])))
        (e0, n0), (e1, n1) = directions
        chord = poses[i + 1, :2] + x * e1 - poses[i, :2] - x * e0
        rate = (velocities[i + 1, :2] + x * velocities[i + 1, 2] * n1
                - velocities[i, :2] - x * velocities[i, 2] * n0)
        return i, x, chord, rate, (e0, n0, e1, n1)

    def _contact_row(self, key, poses, velocities):
        """(length, its row over the coordinates, d(row)/dt . v, the limits (low, high),
        its rate) of edge chord ``key``."""
        i, x, chord, rate, (e0, n0, e1, n1) = self._edge(key, poses, velocities)
        length = math.hypot(*chord)
        unit = chord / length
        row = np.zeros(len(self.inverse_mass))
        row[3 * i:3 * i + 2] = unit
        row[3 * i + 2] = x * float(unit @ n1)
        if i > 0:
            row[3 * i - 3:3 * i - 1] = -unit
            row[3 * i - 1] = -x * float(unit @ n0)
        along = float(unit @ rate)
        spin = -x * float(unit @ (velocities[i + 1, 2] ** 2 * e1 - velocities[i, 2] ** 2 * e0))
        curvature = spin + (float(rate @ rate) - along * along) / length
        return length, row, curvature, self._limits, along

    def _contact_value(self, key, poses) -> float:
        i, x = key // 2, self.device.radius * (2 * (key % 2) - 1)
        t0, t1 = poses[i, 2], poses[i + 1, 2]
        return math.hypot(poses[i + 1, 0] + x * math.cos(t1) - poses[i, 0] - x * math.cos(t0),
                          poses[i + 1, 1] + x * math.sin(t1) - poses[i, 1] - x * math.sin(t0))

    # -- dynamics ----------------------------------------------------------------------
    def _forces(self, poses: np.ndarray, velocities: np.ndarray, pressures: np.ndarray, tip_load: np.ndarray
                ) -> tuple[np.ndarray, None]:
        """(3 cells,) every free disk's force and torque, flattened; ``poses`` and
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
            a, beta, s, pressures[0], pressures[1:], volume_slope=self._volume_slope))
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
        return wrench[1:].ravel(), None

    # -- integration -------------------------------------------------------------------
    def run(self, start: np.ndarray, pressures: np.ndarray, tip_loads: np.ndarray | None = None) -> np.ndarray:
        """(steps + 1, cells + 1, 3) the disks' poses at every step boundary from ``start``
        ((cells + 1, 3), at rest, off the limits; its base the device's) under
        ``pressures`` (steps, 4) ``(p_in, p_0, p_1, p_2)`` (Pa), each held over its step,
        and ``tip_loads`` (steps, 2; default none)."""
        d = self.device
        pressures = np.asarray(pressures, dtype=float)
        tip_loads = np.zeros((len(pressures), 2)) if tip_loads is None else np.asarray(tip_loads, dtype=float)
        start = np.asarray(start, dtype=float)
        y = np.concatenate([start[1:].ravel(), np.zeros(3 * d.cells)])
        active: dict[int, str] = {}
        out = [start.copy()]
        self.evaluations = self.events = 0
        for k in range(len(pressures)):
            y, active = self._step(y, active, lambda _t, p=pressures[k]: p, tip_loads[k], d.time_step, k)
            out.append(self._node_state(y[:3 * d.cells], y[3 * d.cells:])[0])
        return np.array(out)
