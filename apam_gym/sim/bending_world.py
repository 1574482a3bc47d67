"""The soft bending device (paper section III-F, Fig. 14) in pymunk: rigid disks joined by
the planar cells of ``apam_gym.model.bending``.

A device of ``cells`` cells has ``cells + 1`` disks; the base disk is clamped (a segment on
the space's static body, at ``base`` and ``base_angle``), the others are rigid bodies of
mass ``disk_mass`` (the tip disk carries ``tip_mass`` more) and the moment of a thin disk
about a diameter, ``m R^2 / 4``: in the plane a disk is seen edge on, a segment of length
``2 R``, and it rotates. Per substep every cell's wrench on its two disks is computed at
once in compiled code (``cell_wrenches``): the gradient of the cell's energy under its
chamber pressures (``BendingCell``'s reduction, its strips' outer volume slopes from the
tabulated, taut-regularised ``MemberModel`` of one cell, as the truss engine evaluates
its members), a shear stiffness ``shear_stiffness`` (the strip reduction alone leaves a
pushing cell unstable in shear: the device's membranes hold it) and viscous damping on
the cell's gap, bend and shear rates. A disk's wrench enters pymunk as its body force
and torque, written in place by one compiled call per step for every device of the
world (``bending_substeps``, through ``apam_gym.sim.chipmunk.layout``, as the truss batch's
loop does: bit for bit pymunk's API step, tests/sim/test_bending_world.py). Each device has
a space of its own: a device that fails is rebuilt at its last finite state without
touching the others.

Limits: every strip of a cell lies between its edge strips' chords (``x = +-R``), so a
``SlideJoint`` between the two disks' edges at each side holds the taut membrane
(``membrane_length``); the disk stack is a real contact: each disk's segment has the
radius ``min_cell_length / 2``, frictionless and perfectly inelastic, so two disks meet
at a gap of ``min_cell_length`` and cannot pass through each other (distance joints
alone cannot tell a cell from its mirror image: vacuum cells passed through each other
with them).

Substeps: ``substeps_per_step`` equal substeps, from a bound on the largest frequency over
every state (``omega_bound``: the strips' largest axial stiffness at the largest pressure
difference over the lightest disk, its bend over the disk's moment, the shear stiffness),
at ``h omega = DEVICE_STABILITY``, and on the explicit damping's rate
(``damping_rate_bound``, at ``h rate <= 1``).

Damping: the defaults settle the device, 10 g on its tip under gravity, to 1 mm of its
statics within 3 s in every state tried (the taut-bound rocking at +10 kPa inside is the
slowest mode; at a bend damping of 2e-4 N m s it still rocked by 14 mm after 5 s, energy
falling all along: a passive, lightly damped mode, not a numerical one).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pymunk
from numba import njit

from apam_gym.model.actuator import Apam
from apam_gym.model.bending import CHAMBER_ANGLES
from apam_gym.model.member_model import member_model
from apam_gym.scene import BendingDevice
from apam_gym.sim.chipmunk import layout as chipmunk
from apam_gym.sim.chipmunk.layout import (
    ANGLE,
    ANGULAR_VELOCITY,
    FORCE,
    POSITION,
    TORQUE,
    VELOCITY,
    load,
    space_step,
    store,
)
from apam_gym.sim.substep_kernels import cell_slope_and_curvature
from apam_gym.sim.truss import GROUND_SLOP, JOINT_ERROR_BIAS

__all__ = ["DEVICE_STABILITY", "BendingWorld", "bending_substeps", "cell_wrenches", "tip_stiffnesses"]

# h omega of the device's substeps (the leapfrog is stable below 2; omega bounds every state)
DEVICE_STABILITY = 1.5
# A disk's face (its segment shape's radius) as a fraction of half the disk stack: the edge
# joints hold the stack at both edges (a segment pair nearly parallel gives pymunk one
# contact point at a time, alternating between the edges, and a cell on its stack rocked
# through it); the faces meet only where the joints give way, and keep a cell from
# passing through its neighbour, which distance joints alone cannot tell from its mirror.
FACE_FRACTION = 0.9


@njit(cache=True, error_model="numpy")
def cell_wrenches(poses, velocities, p_in, p_chambers, offsets, weights, radius, area, model_scalars, model_values,
                  model_tangents, shear_stiffness, gap_damping, bend_damping, shear_damping, out):
    """Every cell's wrench on its disks, summed per disk into ``out`` (disks, 3: fx, fy,
    torque), from the disks' ``poses`` and ``velocities`` (disks, 3: x, y, theta and their
    rates): minus the gradient of the cell energy (``model.bending``'s, the strips' slopes
    from model row 0 of the tables, one cell) plus the shear stiffness's, and minus the
    damping of the gap, bend and shear rates, through the cell's mean frame
    (``BendingCell.disk_wrenches``' chain rule)."""
    out[:, :] = 0.0
    excess = np.empty(3)
    for k in range(3):
        excess[k] = max(p_chambers[k] - p_in, 0.0)
    for i in range(poses.shape[0] - 1):
        x0, y0, t0 = poses[i, 0], poses[i, 1], poses[i, 2]
        x1, y1, t1 = poses[i + 1, 0], poses[i + 1, 1], poses[i + 1, 2]
        mean = (t0 + t1) / 2
        nx, ny, ex, ey = -math.sin(mean), math.cos(mean), math.cos(mean), math.sin(mean)
        dx, dy = x1 - x0, y1 - y0
        a, s, beta = dx * nx + dy * ny, dx * ex + dy * ey, t0 - t1
        half = beta / 2
        chord = math.sqrt(a * a + s * s)
        if abs(half) < 1e-4:
            g, dg = 1.0 + half * half / 6, half / 6
        else:
            g, dg = half / math.sin(half), (math.sin(half) - half * math.cos(half)) / (2 * math.sin(half) ** 2)
        pressure = -p_in * area
        unit_a, unit_s = (a / chord, s / chord) if chord > 0 else (1.0, 0.0)
        u_a, u_beta, u_s = pressure * g * unit_a, pressure * chord * dg, pressure * g * unit_s
        sin_half, cos_half = math.sin(half), math.cos(half)
        for k in range(3):
            if excess[k] == 0.0:
                continue
            weight = -excess[k] / (2 * math.pi)
            for q in range(offsets.shape[1]):
                x = offsets[k, q]
                along = a - 2 * x * sin_half
                d = math.sqrt(along * along + s * s)
                slope, _ = cell_slope_and_curvature(d, 0, model_scalars, model_values, model_tangents)
                factor = weight * weights[q] * slope / max(d, 1e-300)
                u_a += factor * along
                u_beta += factor * along * (-x * cos_half)
                u_s += factor * s
        u_s += shear_stiffness * s
        # the rates: a' = dv . n - s mean', s' = dv . e + a mean', beta' = w0 - w1
        spin = (velocities[i, 2] + velocities[i + 1, 2]) / 2
        dvx, dvy = velocities[i + 1, 0] - velocities[i, 0], velocities[i + 1, 1] - velocities[i, 1]
        u_a += gap_damping * (dvx * nx + dvy * ny - s * spin)
        u_s += shear_damping * (dvx * ex + dvy * ey + a * spin)
        u_beta += bend_damping * (velocities[i, 2] - velocities[i + 1, 2])
        fx, fy = -(u_a * nx + u_s * ex), -(u_a * ny + u_s * ey)
        turning = -(-u_a * s + u_s * a) / 2
        out[i, 0] -= fx
        out[i, 1] -= fy
        out[i, 2] += turning - u_beta
        out[i + 1, 0] += fx
        out[i + 1, 1] += fy
        out[i + 1, 2] += turning + u_beta


# the tip stiffness: its Hessian's finite-difference step (m and rad; central differences of
# the exact wrench, each entry's error far below the model's own), and how near its bound
# (relative) an edge chord counts as held there (pymunk's taut joints sit 1e-5 to 3e-5 past
# L0 at rest, a disk stack within 1e-5 of its length)
STIFFNESS_STEP = 1e-7
LIMIT_TOLERANCE = 2e-4


@njit(cache=True, error_model="numpy")
def _edge_chords(poses, radius, lengths, gradients):
    """Every cell's two edge chords (at ``x = -R`` then ``+R``: the ``SlideJoint``s'
    lengths) into ``lengths`` (2 cells,) and their gradients over the free disks' poses
    into ``gradients`` (2 cells, 3 cells)."""
    gradients[:, :] = 0.0
    for i in range(poses.shape[0] - 1):
        for e in range(2):
            side = radius * (2 * e - 1)
            c0, s0 = math.cos(poses[i, 2]), math.sin(poses[i, 2])
            c1, s1 = math.cos(poses[i + 1, 2]), math.sin(poses[i + 1, 2])
            dx = poses[i + 1, 0] + side * c1 - poses[i, 0] - side * c0
            dy = poses[i + 1, 1] + side * s1 - poses[i, 1] - side * s0
            length = math.sqrt(dx * dx + dy * dy)
            ux, uy = dx / length, dy / length
            row = 2 * i + e
            lengths[row] = length
            if i > 0:
                gradients[row, 3 * i - 3] = -ux
                gradients[row, 3 * i - 2] = -uy
                gradients[row, 3 * i - 1] = -side * (-ux * s0 + uy * c0)
            gradients[row, 3 * i] = ux
            gradients[row, 3 * i + 1] = uy
            gradients[row, 3 * i + 2] = side * (-ux * s1 + uy * c1)


@njit(cache=True, error_model="numpy")
def tip_stiffnesses(poses, pressures, forces, direction, offsets, weights, radius, area, scalars, values, tangents,
                    shear_stiffness, min_length, max_length, out):
    """Every device's tip stiffness (N/m) along the unit ``direction`` into ``out``
    (count,): the force along it over the tip's displacement along it, for a small force
    on the tip at the disks' ``poses`` (count, cells + 1, 3) under ``pressures`` (count, 4)
    and the external ``forces`` (count, cells, 2; gravity and the tip load) on the disks
    above the base. The Hessian of the cells' energy over the free disks' poses (central
    differences of ``cell_wrenches``); every edge chord at a bound (``LIMIT_TOLERANCE``)
    and pulling (taut) or pushing (on the stack) held there, its multiplier from the
    statics (the least-squares balance of the wrenches, the forces and the held chords;
    a chord whose multiplier would pull on the stack or push at L0 is let go, one at a
    time) and its curvature times the multiplier added to the Hessian; the compliance the
    solution of that constrained system. A non-positive compliance (an unstable state)
    gives a non-positive stiffness; a direction the limits hold rigidly, inf."""
    count, disks = poses.shape[0], poses.shape[1]
    n = 3 * (disks - 1)
    zero = np.zeros((disks, 3))
    wrench, plus, minus = np.empty((disks, 3)), np.empty((disks, 3)), np.empty((disks, 3))
    lengths, gradients = np.empty(2 * (disks - 1)), np.empty((2 * (disks - 1), n))
    lengths_shifted, gradients_plus, gradients_minus = (np.empty(2 * (disks - 1)), np.empty((2 * (disks - 1), n)),
                                                        np.empty((2 * (disks - 1), n)))
    h = STIFFNESS_STEP
    for m in range(count):
        pose = poses[m].copy()
        p_in, p_chambers = pressures[m, 0], pressures[m, 1:]
        hessian = np.empty((n, n))
        for j in range(n):
            disk, k = 1 + j // 3, j % 3
            pose[disk, k] += h
            cell_wrenches(pose, zero, p_in, p_chambers, offsets, weights, radius, area, scalars, values, tangents,
                          shear_stiffness, 0.0, 0.0, 0.0, plus)
            pose[disk, k] -= 2 * h
            cell_wrenches(pose, zero, p_in, p_chambers, offsets, weights, radius, area, scalars, values, tangents,
                          shear_stiffness, 0.0, 0.0, 0.0, minus)
            pose[disk, k] += h
            for i in range(n):
                hessian[i, j] = -(plus[1 + i // 3, i % 3] - minus[1 + i // 3, i % 3]) / (2 * h)
        hessian = (hessian + hessian.T) / 2
        # the statics: the gradient of the potential, the cells' energy less the forces' work
        cell_wrenches(pose, zero, p_in, p_chambers, offsets, weights, radius, area, scalars, values, tangents,
                      shear_stiffness, 0.0, 0.0, 0.0, wrench)
        gradient = np.empty(n)
        for i in range(n):
            disk, k = 1 + i // 3, i % 3
            gradient[i] = -(wrench[disk, k] + (forces[m, disk - 1, k] if k < 2 else 0.0))
        _edge_chords(pose, radius, lengths, gradients)
        held = np.zeros(lengths.shape[0], dtype=np.bool_)
        for e in range(lengths.shape[0]):
            held[e] = (lengths[e] >= max_length * (1 - LIMIT_TOLERANCE)
                       or lengths[e] <= min_length * (1 + LIMIT_TOLERANCE))
        multipliers = np.zeros(0)
        rows = np.flatnonzero(held)
        while rows.shape[0] > 0:
            constraint = np.ascontiguousarray(gradients[rows])
            multipliers = np.linalg.lstsq(constraint.T, -gradient)[0]
            # a taut chord pulls (its multiplier >= 0 on d(length)), a stack pushes (<= 0)
            worst, wrong = -1, 0.0
            for r in range(rows.shape[0]):
                taut = lengths[rows[r]] > (min_length + max_length) / 2
                excess = -multipliers[r] if taut else multipliers[r]
                if excess > wrong:
                    worst, wrong = r, excess
            if worst < 0:
                break
            held[rows[worst]] = False
            rows = np.flatnonzero(held)
            multipliers = np.zeros(0)
        # the held chords' curvature, weighted by their multipliers
        if rows.shape[0] > 0:
            for j in range(n):
                disk, k = 1 + j // 3, j % 3
                pose[disk, k] += h
                _edge_chords(pose, radius, lengths_shifted, gradients_plus)
                pose[disk, k] -= 2 * h
                _edge_chords(pose, radius, lengths_shifted, gradients_minus)
                pose[disk, k] += h
                for r in range(rows.shape[0]):
                    for i in range(n):
                        hessian[i, j] += multipliers[r] * (gradients_plus[rows[r], i]
                                                           - gradients_minus[rows[r], i]) / (2 * h)
        size = n + rows.shape[0]
        system = np.zeros((size, size))
        system[:n, :n] = hessian
        for r in range(rows.shape[0]):
            system[:n, n + r] = gradients[rows[r]]
            system[n + r, :n] = gradients[rows[r]]
        load = np.zeros(size)
        load[n - 3], load[n - 2] = direction[0], direction[1]
        displacement = np.linalg.lstsq(system, load)[0]
        compliance = direction[0] * displacement[n - 3] + direction[1] * displacement[n - 2]
        out[m] = np.inf if compliance == 0.0 else 1.0 / compliance


@njit(cache=True, error_model="numpy")
def bending_substeps(step_address, spaces, bodies, base_poses, substeps, h, pressures, tip_loads, offsets, weights,
                     radius, area, model_scalars, model_values, model_tangents, shear_stiffness, gap_damping,
                     bend_damping, shear_damping, failed, poses, velocities, wrenches):
    """``substeps`` of ``h`` (s) of every device ``n`` (its space at address ``spaces[n]``,
    its disks' cpBody structs at ``bodies[n]``, its clamped base at ``base_poses[n]``)
    under its ``pressures[n]`` ``(p_in, p_0, p_1, p_2)`` (Pa) and ``tip_loads[n]`` (N),
    without Python: per substep, the disks read in place, the cells' wrenches at the poses
    pymunk's position update is about to reach (``cell_wrenches``), written as body force
    and torque, then ``cpSpaceStep``. A device whose state turns non-finite is marked in
    ``failed`` and no longer stepped. ``poses``, ``velocities``, ``wrenches`` (cells + 1,
    3) are work space."""
    cells = bodies.shape[1]
    for _ in range(substeps):
        for n in range(bodies.shape[0]):
            if failed[n]:
                continue
            poses[0, 0], poses[0, 1], poses[0, 2] = base_poses[n, 0], base_poses[n, 1], base_poses[n, 2]
            velocities[0, :] = 0.0
            finite = True
            for c in range(cells):
                where = bodies[n, c]
                vx, vy, w = load(where + VELOCITY), load(where + VELOCITY + 8), load(where + ANGULAR_VELOCITY)
                # pymunk moves every body (p += v h) before it sums the forces into the
                # velocities: the forces of the leapfrog are those at the positions it reaches
                poses[c + 1, 0] = load(where + POSITION) + h * vx
                poses[c + 1, 1] = load(where + POSITION + 8) + h * vy
                poses[c + 1, 2] = load(where + ANGLE) + h * w
                velocities[c + 1, 0], velocities[c + 1, 1], velocities[c + 1, 2] = vx, vy, w
                for k in range(3):
                    finite = finite and math.isfinite(poses[c + 1, k]) and math.isfinite(velocities[c + 1, k])
            if not finite:
                failed[n] = True
                continue
            cell_wrenches(poses, velocities, pressures[n, 0], pressures[n, 1:], offsets, weights, radius, area,
                          model_scalars, model_values, model_tangents, shear_stiffness, gap_damping,
                          bend_damping, shear_damping, wrenches)
            wrenches[cells, 0] += tip_loads[n, 0]
            wrenches[cells, 1] += tip_loads[n, 1]
            for c in range(cells):
                where = bodies[n, c]
                store(where + FORCE, wrenches[c + 1, 0])
                store(where + FORCE + 8, wrenches[c + 1, 1])
                store(where + TORQUE, wrenches[c + 1, 2])
            space_step(step_address, spaces[n], h)


class BendingWorld:
    """``count`` identical ``BendingDevice``s, each in a pymunk space of its own (the module
    docstring), stepped together by one compiled call per step (``bending_substeps``).
    State: the disks' poses and velocities (``poses``, ``velocities``: (count, cells + 1,
    3), the base's fixed), the chamber pressures ``(p_in, p_0, p_1, p_2)`` (Pa) and the tip
    loads (N) of every device, held over a ``step``; ``failed``, the devices whose state
    turned non-finite (held at their last finite state until ``reset``)."""

    def __init__(self, device: BendingDevice, count: int = 1) -> None:
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
            raise ValueError(f"count must be an integer >= 1, got {count!r}")
        chipmunk.check_layout()
        self.device = d = device
        self.count = int(count)
        self.cell = d.cell
        apam = Apam(radius=d.radius, membrane_length=d.membrane_length, cells=1)
        model = member_model(apam)
        self._tables = (np.array([model.kernel_scalars], dtype=float), np.array([model.kernel_values]),
                        np.array([model.kernel_tangents]))
        nodes, weights = np.polynomial.legendre.leggauss(d.quadrature_points)
        self._offsets = np.array([d.radius * np.cos(c + math.pi / 3 * nodes) for c in CHAMBER_ANGLES])
        self._weights = math.pi / 3 * weights
        self._area = apam.area
        self._substeps = d.substeps or max(math.ceil(d.time_step * self.omega_bound() / DEVICE_STABILITY),
                                           math.ceil(d.time_step * self.damping_rate_bound()), 1)
        self._step_address = chipmunk.space_step_address()
        self._base_poses = np.tile([d.base[0], d.base[1], d.base_angle], (self.count, 1)).astype(float)
        self.pressures = np.zeros((self.count, 4))
        self.tip_loads = np.zeros((self.count, 2))
        self.failed = np.zeros(self.count, dtype=bool)
        self._work = np.zeros((3, d.cells + 1, 3))
        self.spaces: list[pymunk.Space] = [None] * self.count
        self.bodies: list[list[pymunk.Body]] = [None] * self.count
        self._space_addresses = np.zeros(self.count, dtype=np.int64)
        self._body_addresses = np.zeros((self.count, d.cells), dtype=np.int64)
        for n in range(self.count):
            self.reset(n)

    def reset(self, n: int, poses: np.ndarray | None = None) -> None:
        """Device ``n`` built anew (its space, its solver's warm starts cleared), at rest at
        ``poses`` ((cells + 1, 3); by default straight, every cell at L_crit)."""
        space, bodies = self._build_space()
        self.spaces[n], self.bodies[n] = space, bodies
        self._space_addresses[n] = chipmunk.address(space._space)
        self._body_addresses[n] = chipmunk.body_addresses(bodies[1:])
        self.failed[n] = False
        if poses is not None:
            poses = np.asarray(poses, dtype=float)
            if poses.shape != (self.device.cells + 1, 3) or not np.all(np.isfinite(poses)):
                raise ValueError(f"poses must be finite, of shape {(self.device.cells + 1, 3)}, got {poses!r}")
            for body, (x, y, angle) in zip(bodies[1:], poses[1:].tolist(), strict=True):
                body.position, body.angle = (x, y), angle
            for body in bodies[1:]:
                space.reindex_shapes_for_body(body)

    def _build_space(self) -> tuple[pymunk.Space, list[pymunk.Body]]:
        d = self.device
        space = pymunk.Space()
        space.iterations = d.solver_iterations
        # the disk contact's slop (pymunk's default is 0.1, in m here) and position correction:
        # the ground's (GROUND_SLOP, at the joints' rate)
        space.collision_slop = GROUND_SLOP
        space.collision_bias = JOINT_ERROR_BIAS
        if d.gravity is not None:
            space.gravity = d.gravity
        R, thickness = d.radius, FACE_FRACTION * d.min_cell_length / 2
        base = space.static_body
        bodies: list[pymunk.Body] = [base]
        shapes = [self._disk_shape(base, d.base, d.base_angle, thickness)]
        start = self.cell.apam.critical_length  # straight, every cell at L_crit
        axis = np.array([-math.sin(d.base_angle), math.cos(d.base_angle)])
        for i, mass in enumerate(d.masses.tolist(), start=1):
            body = pymunk.Body(mass, mass * R * R / 4)
            body.position = tuple(np.array(d.base) + i * start * axis)
            body.angle = d.base_angle
            space.add(body)
            shapes.append(self._disk_shape(body, (0.0, 0.0), 0.0, thickness))
            bodies.append(body)
        space.add(*shapes)
        joints = []
        for lower, upper in itertools.pairwise(bodies):
            for side in (-R, R):
                joint = pymunk.SlideJoint(lower, upper, self._local_point(lower, side), (side, 0.0),
                                          d.min_cell_length, d.membrane_length)
                joint.error_bias = JOINT_ERROR_BIAS
                joints.append(joint)
        space.add(*joints)
        return space, bodies

    def _local_point(self, body: pymunk.Body, side: float) -> tuple[float, float]:
        """The disk edge at ``side`` (m along its +x side) in ``body``'s frame (the static
        base's frame is the space's)."""
        if body.body_type == pymunk.Body.STATIC:
            d = self.device
            return (d.base[0] + side * math.cos(d.base_angle), d.base[1] + side * math.sin(d.base_angle))
        return (side, 0.0)

    def _disk_shape(self, body: pymunk.Body, centre, angle: float, thickness: float) -> pymunk.Segment:
        R = self.device.radius
        side = np.array([math.cos(angle), math.sin(angle)])
        shape = pymunk.Segment(body, tuple(np.array(centre) - R * side), tuple(np.array(centre) + R * side),
                               thickness)
        shape.friction, shape.elasticity = 0.0, 0.0
        return shape

    # -- state ---------------------------------------------------------------------------
    @property
    def poses(self) -> np.ndarray:
        """(count, cells + 1, 3) every disk's (x, y, theta) (m, rad), the base's first."""
        out = np.empty((self.count, self.device.cells + 1, 3))
        out[:, 0] = self._base_poses
        for n, bodies in enumerate(self.bodies):
            out[n, 1:] = [(b.position.x, b.position.y, b.angle) for b in bodies[1:]]
        return out

    @property
    def velocities(self) -> np.ndarray:
        """(count, cells + 1, 3) every disk's velocity and spin (m/s, rad/s); zero for the
        base."""
        out = np.zeros((self.count, self.device.cells + 1, 3))
        for n, bodies in enumerate(self.bodies):
            out[n, 1:] = [(b.velocity.x, b.velocity.y, b.angular_velocity) for b in bodies[1:]]
        return out

    def cell_coordinates(self) -> np.ndarray:
        """(count, cells, 3) every cell's (a, beta, s): gap (m), bend (rad, toward chamber
        0) and shear (m), in its mean frame."""
        poses = self.poses
        mean = (poses[:, :-1, 2] + poses[:, 1:, 2]) / 2
        delta = poses[:, 1:, :2] - poses[:, :-1, :2]
        a = -delta[..., 0] * np.sin(mean) + delta[..., 1] * np.cos(mean)
        s = delta[..., 0] * np.cos(mean) + delta[..., 1] * np.sin(mean)
        return np.stack([a, poses[:, :-1, 2] - poses[:, 1:, 2], s], axis=-1)

    # -- dynamics ------------------------------------------------------------------------
    def omega_bound(self) -> float:
        """A bound (rad/s) on the device's largest natural frequency in any state: every
        strip's axial stiffness at most ``|dp|max |V''|max`` (the largest pressure
        difference, the model's largest curvature over the stroke), acting on the lightest
        disk from both of its cells, axially and, at the lever R, on its moment; the shear
        stiffness likewise."""
        d = self.device
        model = member_model(self.cell.apam)
        lengths = np.linspace(d.min_cell_length, d.membrane_length, 2001)
        curvature = float(np.max(np.abs(model.cell_slopes(lengths)[1])))
        pressure = max(d.outer_max - d.inner_min, abs(d.inner_min), d.inner_max)
        axial = pressure * curvature + pressure * self._area / d.min_cell_length  # + the geometric |T| / l
        mass = d.disk_mass
        moment = mass * d.radius**2 / 4
        return math.sqrt(2 * max(axial / mass, axial * d.radius**2 / moment, d.shear_stiffness / mass))

    def damping_rate_bound(self) -> float:
        """A bound (1/s) on the rate at which the cells' explicit damping acts on the
        lightest disk, from both of its cells: the gap's and the shear's over its mass, the
        bend's over its moment. Explicit damping is stable for ``h rate < 2``; the substeps
        keep ``h rate <= 1``."""
        d = self.device
        moment = d.disk_mass * d.radius**2 / 4
        return 2 * max(d.gap_damping / d.disk_mass, d.shear_damping / d.disk_mass, d.bend_damping / moment)

    def substeps_per_step(self) -> int:
        return self._substeps

    def step(self, pressures, tip_loads=None) -> None:
        """One step of ``time_step`` of every device at its chamber pressures ``(p_in, p_0,
        p_1, p_2)`` (Pa; (count, 4), or (4,) for all) and tip loads (N; (count, 2), or
        (2,), default none), held over it, in ``substeps_per_step`` substeps. A device that
        fails in it (``failed``) is put back at its state at the step's start, at rest."""
        pressures = np.broadcast_to(np.asarray(pressures, dtype=float), (self.count, 4))
        loads = np.broadcast_to(np.asarray(0.0 if tip_loads is None else tip_loads, dtype=float), (self.count, 2))
        for name, value in (("pressures", pressures), ("tip_loads", loads)):
            if not np.all(np.isfinite(value)):
                raise ValueError(f"{name} must be finite, got {value!r}")
        self.pressures, self.tip_loads = pressures.copy(), loads.copy()
        before = self.poses
        was_failed = self.failed.copy()
        scalars, values, tangents = self._tables
        d = self.device
        bending_substeps(self._step_address, self._space_addresses, self._body_addresses, self._base_poses,
                         self._substeps, d.time_step / self._substeps, self.pressures, self.tip_loads,
                         self._offsets, self._weights, d.radius, self._area, scalars, values, tangents,
                         d.shear_stiffness, d.gap_damping, d.bend_damping, d.shear_damping, self.failed,
                         *self._work)
        for n in np.flatnonzero(self.failed & ~was_failed):
            self.reset(n, before[n])
            self.failed[n] = True

    def wrenches(self, poses: np.ndarray, velocities: np.ndarray, pressures, out: np.ndarray | None = None
                 ) -> np.ndarray:
        """(cells + 1, 3) every disk's ``(fx, fy, torque)`` (N, N m) of one device from its
        cells at the disks' ``poses`` and ``velocities`` ((cells + 1, 3)) under
        ``pressures`` ``(p_in, p_0, p_1, p_2)`` (Pa): the compiled ``cell_wrenches``,
        gravity and tip load left out."""
        d = self.device
        pressures = np.asarray(pressures, dtype=float).reshape(4)
        out = np.zeros((d.cells + 1, 3)) if out is None else out
        scalars, values, tangents = self._tables
        cell_wrenches(np.ascontiguousarray(poses, dtype=float), np.ascontiguousarray(velocities, dtype=float),
                      pressures[0], pressures[1:], self._offsets, self._weights, d.radius, self._area, scalars,
                      values, tangents, d.shear_stiffness, d.gap_damping, d.bend_damping, d.shear_damping, out)
        return out

    def tip_stiffness(self, direction=None, *, poses=None, pressures=None, tip_loads=None) -> np.ndarray:
        """(count,) every device's tip stiffness (N/m) along the unit ``direction`` (default
        the lateral: the clamp's +x side, perpendicular to its axis) at its present poses,
        pressures and tip load, with gravity: the compiled ``tip_stiffnesses`` (its limits
        held as constraints where they carry force). Given ``poses`` (m, cells + 1, 3),
        ``pressures`` (m, 4) ``(p_in, p_0, p_1, p_2)`` and ``tip_loads`` (m, 2; default
        none), the (m,) stiffnesses of those states instead (a settled shape's, say)."""
        d = self.device
        if direction is None:
            direction = (math.cos(d.base_angle), math.sin(d.base_angle))
        direction = np.asarray(direction, dtype=float).reshape(2)
        norm = math.hypot(*direction)
        if not (math.isfinite(norm) and norm > 0):
            raise ValueError(f"direction must be a finite non-zero pair, got {direction!r}")
        if poses is None:
            poses, pressures, tip_loads = self.poses, self.pressures, self.tip_loads
        poses = np.ascontiguousarray(poses, dtype=float).reshape(-1, d.cells + 1, 3)
        count = poses.shape[0]
        pressures = np.ascontiguousarray(np.broadcast_to(np.asarray(pressures, dtype=float), (count, 4)))
        tip_loads = np.broadcast_to(np.asarray(0.0 if tip_loads is None else tip_loads, dtype=float), (count, 2))
        forces = np.zeros((count, d.cells, 2))
        if d.gravity is not None:
            forces += d.masses[:, None] * np.array(d.gravity)
        forces[:, -1] += tip_loads
        out = np.empty(count)
        scalars, values, tangents = self._tables
        tip_stiffnesses(poses, pressures, forces, direction / norm, self._offsets, self._weights, d.radius,
                        self._area, scalars, values, tangents, d.shear_stiffness, d.min_cell_length,
                        d.membrane_length, out)
        return out
