"""The soft bending device's cell (paper section III-F, Fig. 14) reduced to the plane.

Pure physics (numpy and scipy). The device is one APAM whose outer chamber is divided
into three chambers running its length, each covering a 120 degree sector of the tube
around ``alpha_k = 0, 2 pi / 3, -2 pi / 3``. Its disks are rigid bodies that rotate; a
cell between disks i and i + 1 has an axial gap ``a``, a relative rotation ``beta`` and
a shear ``s`` (the lateral offset of disk i + 1's centre in the cell's mean frame).

The reduction (from the paper's virtual work, ``Apam``'s eq. 4 per strip): the membrane is
taken as strips along the device; the strip at angle ``alpha`` around the disk sits at
the lateral offset ``x = R cos(alpha)`` in the plane of bending, and its chord (the
distance between its two attachment points) is

    d(x) = sqrt((a - 2 x sin(beta / 2))^2 + s^2),

so ``beta > 0`` shortens the strips at ``x > 0``, the side of chamber 0: the cell bends
toward chamber 0. A strip's outer volume per radian is the paper's cell volume at its
chord over ``2 pi`` (``Apam.outer_volume`` of one cell). Under constant-pressure sources
the cell's energy is

    U = -p_in pi R^2 l - sum_k (p_k - p_in)^+ integral over sector k of v(d(x(alpha))) / (2 pi) dalpha

with ``l = c (beta / 2) / sin(beta / 2)`` the length of the centreline (the arc through
the two disk centres, ``c = sqrt(a^2 + s^2)`` its chord): the inner chamber is the tube
less the outer chambers, and an outer chamber at or below the inner pressure is empty
(``Apam.tension``'s inflated beam). The generalized forces are its gradient
(``generalized_forces``: ``dU/da`` is the cell's tension, ``dU/dbeta`` its moment,
``dU/ds`` its shear force), and the forces and torques on the two disks
(``disk_wrenches``) sum to zero force and zero moment, U depending on their relative
pose alone.

What it reduces to: straight (``beta = s = 0``) with equal outer pressures, ``dU/da`` is
``Apam.tension`` exactly; a straight cell's moment is
``(sqrt(3) R / 2 pi) V'_cell(a) sum_k (p_k - p_in)^+ cos(alpha_k)``, zero at ``L_crit``
(where ``V'_cell = 0``): above it (the inner chamber inflated) chamber 0's pressure
pulls its side shorter and the cell bends toward it, below it (the inner chamber under
vacuum) it pushes, and the bend reverses (Fig. 14).

What the plane cannot hold: chambers 1 and 2 cover mirror sectors (``x`` is even in
``alpha``), so in the plane only the sum of their excess pressures acts; their
difference would bend the device out of the plane. The planar device ties them to one
command (``PlanarChambers``: chamber 0 and the opposite pair), which leaves no
out-of-plane moment out.

The cell's strips lie between their shortest and longest chords, the two edge strips
``x = +R`` and ``x = -R`` (at ``s = 0``); each must lie within ``[min_cell_length, L0]``
(the disk stack, the taut membrane): the bend is limit-bound (``settled_cell``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from apam_gym.model.actuator import Apam

__all__ = ["CHAMBER_ANGLES", "BendingCell", "SettledCell", "planar_chambers", "settled_device"]

# The outer chambers' centres around the disk (rad), each covering a third of the tube:
# chamber 0 faces +x, the plane of bending's positive side.
CHAMBER_ANGLES = (0.0, 2 * math.pi / 3, -2 * math.pi / 3)
# Gauss-Legendre points per chamber sector: the strips' chords vary smoothly over a
# sector, and 24 points integrate v(d(alpha)) to 1e-15 relative (against 96).
_QUADRATURE_POINTS = 24


def planar_chambers(p_near: float, p_opposite: float) -> np.ndarray:
    """The three outer chamber pressures (Pa) of the planar device: chamber 0 at
    ``p_near``, chambers 1 and 2 tied at ``p_opposite`` (the module docstring)."""
    return np.array([p_near, p_opposite, p_opposite], dtype=float)


@dataclass(frozen=True)
class SettledCell:
    """A cell at rest under its pressures (``BendingCell.settled_cell``): axial gap ``a``
    (m), bend ``beta`` (rad, positive toward chamber 0), the edge strips' chords (m) and
    the energy (J)."""

    a: float
    beta: float
    near_chord: float  # the strip at x = +R, chamber 0's side
    far_chord: float  # the strip at x = -R
    energy: float


@dataclass(frozen=True)
class BendingCell:
    """One cell of the bending device: ``radius`` R and ``membrane_length`` L0 (m, L0 < 2 R:
    ``Apam``'s condition), its disk stack ``min_cell_length`` (m, in (0, 2 L0 / pi))."""

    radius: float = field(kw_only=True)
    membrane_length: float = field(kw_only=True)
    min_cell_length: float = field(kw_only=True)

    def __post_init__(self) -> None:
        apam = Apam(radius=self.radius, membrane_length=self.membrane_length, cells=1)  # (checks R, L0)
        limit = 2 * self.membrane_length / math.pi
        if not (isinstance(self.min_cell_length, (int, float)) and 0 < self.min_cell_length < limit):
            raise ValueError(f"min_cell_length must be in (0, 2 * membrane_length / pi = {limit!r}) m, "
                             f"got {self.min_cell_length!r}")
        object.__setattr__(self, "_apam", apam)
        nodes, weights = np.polynomial.legendre.leggauss(_QUADRATURE_POINTS)
        # per chamber: the strips' lateral offsets x = R cos(alpha) and their quadrature
        # weights in alpha (a 120 degree sector: half-width pi / 3)
        offsets = np.array([self.radius * np.cos(centre + math.pi / 3 * nodes) for centre in CHAMBER_ANGLES])
        object.__setattr__(self, "_offsets", offsets)
        object.__setattr__(self, "_weights", math.pi / 3 * weights)

    @property
    def apam(self) -> Apam:
        """The straight device's cell as an APAM (one cell: its volumes and tension)."""
        return self._apam

    # -- the strips --------------------------------------------------------------------
    def chords(self, a: float, beta: float, s: float = 0.0, x: np.ndarray | float = 0.0) -> np.ndarray | float:
        """The chord (m) of the strip at lateral offset ``x`` (m)."""
        along = a - 2 * np.asarray(x, dtype=float) * math.sin(beta / 2)
        return np.sqrt(along * along + s * s)

    def centreline(self, a: float, beta: float, s: float = 0.0) -> float:
        """The centreline's length l (m): the arc of angle ``beta`` on the chord between the
        disk centres."""
        chord = math.hypot(a, s)
        half = beta / 2
        return chord * (1.0 + half * half / 6 if abs(half) < 1e-4 else half / math.sin(half))

    def _excess(self, p_in: float, p_chambers) -> np.ndarray:
        p = np.asarray(p_chambers, dtype=float).reshape(3)
        if not (math.isfinite(p_in) and np.all(np.isfinite(p))):
            raise ValueError(f"pressures must be finite (Pa), got p_in={p_in!r}, p_chambers={p!r}")
        return np.maximum(p - p_in, 0.0)

    # -- energy and forces -------------------------------------------------------------
    def energy(self, a: float, beta: float, s: float, p_in: float, p_chambers) -> float:
        """U (J) of the cell at (``a``, ``beta``, ``s``) under the inner pressure ``p_in``
        and the three outer chamber pressures ``p_chambers`` (Pa; the module docstring);
        ``a``, ``beta``, ``s`` may be arrays of many cells (broadcast), U then one per cell."""
        return _scalar_or_array(self._terms(a, beta, s, p_in, p_chambers, gradient=False)[0])

    def generalized_forces(self, a: float, beta: float, s: float, p_in: float, p_chambers, volume_slope=None
                           ) -> tuple[float, float, float]:
        """``(dU/da, dU/dbeta, dU/ds)``: the cell's tension (N, positive pulls the disks
        together), its moment (N m, positive bends it further toward chamber 0) and its
        shear force (N), exactly (the chords' derivatives times ``Apam``'s exact
        dV_out/dl, or ``volume_slope(d)``'s where given: the simulator's tabulated,
        taut-regularised slope, ``MemberModel.cell_slopes``, say); of many cells at once
        for arrays (as ``energy``)."""
        _, force_a, moment, force_s = self._terms(a, beta, s, p_in, p_chambers, gradient=True,
                                                  volume_slope=volume_slope)
        return _scalar_or_array(force_a), _scalar_or_array(moment), _scalar_or_array(force_s)

    def _terms(self, a, beta, s, p_in: float, p_chambers, gradient: bool, volume_slope=None
               ) -> tuple[np.ndarray, ...]:
        """U and (with ``gradient``) its three derivatives, of the cells broadcast from
        ``a``, ``beta``, ``s``: the strips of every sector at once (the derivatives through
        ``volume_slope``, dV_out/dl of a chord, where given; U stays the exact volume's)."""
        excess = self._excess(p_in, p_chambers)
        a, beta, s = (np.asarray(v, dtype=float) for v in np.broadcast_arrays(a, beta, s))
        half = beta / 2
        chord = np.hypot(a, s)
        small = np.abs(half) < 1e-4  # l = chord g(beta), g = (beta/2) / sin(beta/2)
        sin_half = np.sin(half)
        safe = np.where(small, 1.0, sin_half)
        g = np.where(small, 1.0 + half * half / 6, half / safe)
        pressure = -p_in * self._apam.area
        energy = pressure * chord * g
        x = self._offsets[excess > 0]  # (sectors, points): the pressurised sectors' strips
        weight = -excess[excess > 0] / (2 * math.pi)
        along = a[..., None, None] - 2 * x * sin_half[..., None, None]
        d = np.sqrt(along * along + (s * s)[..., None, None])
        volume = np.asarray(self._apam.outer_volume(d)).reshape(d.shape)
        energy = energy + np.einsum("k,...kq,q->...", weight, volume, self._weights)
        if not gradient:
            return (energy,)
        dg = np.where(small, half / 6, (sin_half - half * np.cos(half)) / (2 * safe**2))
        unit_a = np.where(chord > 0, a / np.where(chord > 0, chord, 1.0), 1.0)
        unit_s = np.where(chord > 0, s / np.where(chord > 0, chord, 1.0), 0.0)
        slope_of = self._apam.d_outer_volume if volume_slope is None else volume_slope
        slope = (np.asarray(slope_of(d)).reshape(d.shape) / np.maximum(d, 1e-300)
                 * self._weights * weight[:, None])
        force_a = pressure * g * unit_a + np.sum(slope * along, axis=(-2, -1))
        moment = pressure * chord * dg + np.sum(slope * along * (-x * np.cos(half)[..., None, None]), axis=(-2, -1))
        force_s = pressure * g * unit_s + np.sum(slope, axis=(-2, -1)) * s
        return energy, force_a, moment, force_s

    def straight_moment(self, a: float, p_in: float, p_chambers) -> float:
        """The closed form of a straight cell's moment ``dU/dbeta`` at ``beta = s = 0`` (N m):
        ``(sqrt(3) R / 2 pi) V'_cell(a) sum_k (p_k - p_in)^+ cos(alpha_k)``."""
        excess = self._excess(p_in, p_chambers)
        return float(math.sqrt(3) * self.radius / (2 * math.pi) * self._apam.d_outer_volume(a)
                     * float(np.dot(excess, np.cos(CHAMBER_ANGLES))))

    def disk_wrenches(self, lower: tuple[float, float, float], upper: tuple[float, float, float],
                      p_in: float, p_chambers) -> tuple[np.ndarray, np.ndarray]:
        """The forces (N) and torques (N m) the cell applies to its two disks, each
        ``(fx, fy, torque)``, from the disks' poses ``(x, y, theta)`` (m, rad; a disk's
        axis points along ``(-sin theta, cos theta)``, its +x side along
        ``(cos theta, sin theta)``): minus the gradient of U through ``a``, ``s`` (the upper
        centre's offset along the mean frame's axis and side) and ``beta = theta_lower -
        theta_upper``. They sum to zero force and zero moment about any point."""
        (x0, y0, t0), (x1, y1, t1) = lower, upper
        mean = (t0 + t1) / 2
        axis = np.array([-math.sin(mean), math.cos(mean)])
        side = np.array([math.cos(mean), math.sin(mean)])
        delta = np.array([x1 - x0, y1 - y0])
        a, s, beta = float(delta @ axis), float(delta @ side), t0 - t1
        u_a, u_beta, u_s = self.generalized_forces(a, beta, s, p_in, p_chambers)
        force_upper = -(u_a * axis + u_s * side)
        # da/dmean = -s, ds/dmean = a; dmean/dtheta = 1/2 for both disks
        turning = -(u_a * -s + u_s * a) / 2
        lower_wrench = np.array([-force_upper[0], -force_upper[1], turning - u_beta])
        upper_wrench = np.array([force_upper[0], force_upper[1], turning + u_beta])
        return lower_wrench, upper_wrench

    # -- statics -----------------------------------------------------------------------
    def settled_cell(self, p_in: float, p_chambers) -> SettledCell:
        """The cell at rest without shear or load (the minimum of U at ``s = 0``): over the
        edge strips' chords, each within ``[min_cell_length, L0]``, which bound every
        strip's (``a = (near + far) / 2``, ``sin(beta / 2) = (far - near) / 4 R``)."""
        low, high, R = self.min_cell_length, self.membrane_length, self.radius

        def pose(z: np.ndarray) -> tuple[float, float]:
            near, far = float(z[0]), float(z[1])
            return (near + far) / 2, 2 * math.asin((far - near) / (4 * R))

        def objective(z: np.ndarray) -> tuple[float, np.ndarray]:
            a, beta = pose(z)
            u_a, u_beta, _ = self.generalized_forces(a, beta, 0.0, p_in, p_chambers)
            # chain rule: da/dnear = da/dfar = 1/2; dbeta/dfar = -dbeta/dnear = 1 / (2 R cos(beta/2))
            turn = u_beta / (2 * R * math.cos(beta / 2))
            scale = 1e3  # (J to mJ: a well-scaled objective for L-BFGS-B)
            return scale * self.energy(a, beta, 0.0, p_in, p_chambers), scale * np.array(
                [u_a / 2 - turn, u_a / 2 + turn])

        best = None
        span = high - low
        for near, far in ((0.5, 0.5), (0.1, 0.9), (0.9, 0.1), (0.3, 0.7), (0.7, 0.3)):
            start = np.array([low + near * span, low + far * span])
            result = minimize(objective, start, jac=True, method="L-BFGS-B", bounds=[(low, high)] * 2,
                              options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 1000})
            if best is None or result.fun < best.fun:
                best = result
        a, beta = pose(best.x)
        return SettledCell(a=a, beta=beta, near_chord=float(best.x[0]), far_chord=float(best.x[1]),
                           energy=self.energy(a, beta, 0.0, p_in, p_chambers))


def settled_device(cell: BendingCell, cells: int, p_in: float, p_chambers, *, masses=None, gravity=None,
                   tip_load=None, base_pose=(0.0, 0.0, 0.0), start: np.ndarray | None = None) -> np.ndarray:
    """(cells + 1, 3) the disks' poses ``(x, y, theta)`` (m, rad) of a device of ``cells``
    identical cells at rest under its pressures, its base disk clamped at ``base_pose``
    (``theta = 0``: pointing up, the axis along ``(-sin theta, cos theta)``).

    Without ``gravity`` (m/s^2, a pair) and ``tip_load`` (N, a pair on the last disk)
    every cell settles alone (``BendingCell.settled_cell``): each disk turned by ``-beta``
    from the one below and its centre ``a`` along the mean frame's axis (the paper's Fig.
    14). With them, the minimum over every cell's edge chords (each in ``[min_cell_length,
    L0]``, no shear) of the cells' energies plus the potential of gravity on the disks'
    ``masses`` (kg, one per disk above the base) and of the tip load, from that shape (or
    from ``start``, the poses of a nearby state: a solve warm-started from the last)."""
    if isinstance(cells, bool) or not isinstance(cells, (int, np.integer)) or cells < 1:
        raise ValueError(f"cells must be an integer >= 1, got {cells!r}")
    gravity = np.zeros(2) if gravity is None else np.asarray(gravity, dtype=float).reshape(2)
    tip_load = np.zeros(2) if tip_load is None else np.asarray(tip_load, dtype=float).reshape(2)
    masses = np.zeros(cells) if masses is None else np.broadcast_to(np.asarray(masses, dtype=float), (cells,))
    # the external force on every disk above the base
    forces = masses[:, None] * gravity
    forces[-1] += tip_load
    if not (np.all(np.isfinite(forces)) and np.all(np.isfinite(base_pose))):
        raise ValueError(f"masses, gravity, tip_load and base_pose must be finite, got {masses!r}, {gravity!r}, "
                         f"{tip_load!r}, {base_pose!r}")
    loaded = bool(np.any(forces != 0))
    if start is None or not loaded:
        settled = cell.settled_cell(p_in, p_chambers)
        chords = np.tile([settled.near_chord, settled.far_chord], cells)
    else:
        start = np.asarray(start, dtype=float)
        beta = start[:-1, 2] - start[1:, 2]
        mean = start[:-1, 2] - beta / 2
        delta = start[1:, :2] - start[:-1, :2]
        a = -delta[:, 0] * np.sin(mean) + delta[:, 1] * np.cos(mean)
        offset = 2 * cell.radius * np.sin(beta / 2)
        chords = np.clip(np.column_stack([a - offset, a + offset]).ravel(), cell.min_cell_length,
                         cell.membrane_length)
    if loaded:
        R = cell.radius
        scale = 1e3  # (J to mJ: a well-scaled objective for L-BFGS-B)

        def objective(z: np.ndarray) -> tuple[float, np.ndarray]:
            a, beta = _chords_to_cells(z, R)
            poses = _chain(a, beta, base_pose)
            energies, u_a, u_beta, _ = cell._terms(a, beta, 0.0, p_in, p_chambers, gradient=True)
            # the external potential -sum F_i . p_i: every disk above cell j moves with its gap
            # along the cell's axis, and turns about the cell's two disks with its bend
            mean = poses[:-1, 2] - beta / 2
            axes = np.column_stack([-np.sin(mean), np.cos(mean)])
            above = np.cumsum((forces[::-1]), axis=0)[::-1]  # the force on every disk above cell j
            moments = np.cumsum((_cross(poses[1:, :2], forces))[::-1])[::-1]  # sum over i > j of p_i x F_i
            u_a = u_a - np.sum(above * axes, axis=1)
            # sum_{i > j} F_i x ((p_i - p_j) + (p_i - p_{j+1})) / 2, with x the plane's cross product
            u_beta = u_beta + (moments - (_cross(poses[:-1, :2], above) + _cross(poses[1:, :2], above)) / 2)
            # d/dnear = u_a / 2 - u_beta / (2 R cos), d/dfar = u_a / 2 + u_beta / (2 R cos)
            turn_rate = u_beta / (2 * R * np.cos(beta / 2))
            gradient = np.column_stack([u_a / 2 - turn_rate, u_a / 2 + turn_rate]).ravel()
            energy = float(np.sum(energies)) - float(np.sum(forces * poses[1:, :2]))
            return scale * energy, scale * gradient

        bounds = [(cell.min_cell_length, cell.membrane_length)] * (2 * cells)
        result = minimize(objective, chords, jac=True, method="L-BFGS-B", bounds=bounds,
                          options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 5000})
        chords = result.x
    return _chain(*_chords_to_cells(chords, cell.radius), base_pose)


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The plane's cross product ``u_x v_y - u_y v_x`` of rows of vectors."""
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _scalar_or_array(value: np.ndarray) -> np.ndarray | float:
    return float(value) if np.ndim(value) == 0 else value


def _chords_to_cells(chords: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Every cell's gap and bend from its edge chords ``(near, far)`` in turn (s = 0)."""
    near, far = chords[0::2], chords[1::2]
    return (near + far) / 2, 2 * np.arcsin((far - near) / (4 * radius))


def _chain(a: np.ndarray, beta: np.ndarray, base_pose) -> np.ndarray:
    """(cells + 1, 3) the disks' poses from the cells' gaps and bends (no shear)."""
    poses = np.zeros((len(a) + 1, 3))
    poses[0] = base_pose
    for i in range(len(a)):
        x, y, theta = poses[i]
        mean = theta - beta[i] / 2
        poses[i + 1] = (x - a[i] * math.sin(mean), y + a[i] * math.cos(mean), theta - beta[i])
    return poses
