"""The analytic APAM model: chamber volumes, tension and stiffness from the two pressures.

Pure physics (numpy only). Every length here is the length ``L`` of a whole actuator of
``cells`` identical cells in series; each cell has length ``l = L / cells`` and carries the
same tension. Pressures are gauge pressures in pascal; tension is positive when the
actuator pulls its two end nodes together (the paper's F, eqs. 1-4).

Per cell (paper section III) the inner membrane takes one of two shapes:

* contact regime, ``l <= 2 L0 / pi``: a half circle of radius ``l / 2`` with the surplus
  membrane lying flat on the disks (paper eqs. 8, 9, 16, closed-form polynomials);
* free-arc regime, ``l > 2 L0 / pi``: a circular arc of length ``L0`` and half angle
  ``theta`` with ``l = L0 sin(theta) / theta`` (paper eqs. 10-15, 17).

In the free-arc regime the outer volume of one cell is, with ``r = L0 / (2 theta)``,
``s = sin(theta)`` and ``c = cos(theta)``:

    V_out = pi [2 R r^2 (theta - s c) + r^3 (2 theta c - 2 s + 2 s^3 / 3)]
          = (pi R L0^2 / 2) f(theta) + (pi L0^3 / 8) g(theta)

and, dividing d/dtheta by dl/dtheta = L0 (theta c - s) / theta^2 (eq. 15), exactly:

    dV_out/dl   = (pi R L0 / 2) A(theta)  + (pi L0^2 / 8) B(theta)
    d2V_out/dl2 = (pi R / 2)    A2(theta) + (pi L0 / 8)   B2(theta)

with ``A = -2 c / theta``, ``A2 = 2 (theta s + c) / (theta c - s)`` and ``B``, ``B2`` below.
The closed forms cancel catastrophically as ``theta -> 0`` (the membrane straightens,
``l -> L0``), so for ``theta < 1`` every function is evaluated from its Taylor series
(coefficients derived symbolically, 15 terms, truncation below 1e-16), which keeps the
model exact to rounding over the whole stroke.

At ``l -> L0`` the exact model diverges (``dV_out/dl -> -inf``, ``d2V_out/dl2 -> -inf``):
the straight, inextensible membrane can carry any tension. The methods return finite
values up to and including ``L0``: cell lengths within one rounding unit of ``L0``, and
longer ones, are evaluated at the taut limit ``1 - l / L0 = 2**-53``, the largest
representable cell length below ``L0``. The outer volume there is 0 to rounding. The
length limit itself is a hard constraint of the simulation, not of this model.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["VACUUM_PA", "Apam"]

VACUUM_PA = -101_325.0
"""Full vacuum as a gauge pressure (Pa): no chamber can go below it."""

# Relative shortfall 1 - l / L0 at which a cell counts as taut (see module docstring).
_TAUT_SHORTFALL = 2.0**-53
# Below this half angle the Taylor series is used, above it the closed forms.
_SERIES_BELOW = 1.0

# Taylor coefficients in theta^2 (derived with sympy, see tests/model/test_actuator_series.py,
# which checks them against the closed forms):
#   f  = theta   * F(theta^2)     f = (theta - s c) / theta^2
#   g  = theta^2 * G(theta^2)     g = (6 theta c - 6 s + 2 s^3) / (3 theta^3)
#   B  =           B(theta^2)     B = g'(theta) theta^2 / (theta c - s)
#   B2 =          B2(theta^2)    B2 = B'(theta) theta^2 / (theta c - s)
#   q  =           Q(theta^2)     q = (s - theta c) / theta^3
#   d  = theta^2 * D(theta^2)     d = 1 - s / theta
_F = (0.6666666666666666, -0.13333333333333333, 0.012698412698412698,
      -0.0007054673721340388, 2.565335898669232e-05, -6.577784355562133e-07,
      1.2529113058213587e-08, -1.8425166262078804e-10, 2.1549902060910882e-12,
      -2.0523716248486557e-14, 1.622428161935696e-16, -1.0816187746237974e-18,
      6.163069940876338e-21, -3.035995044766669e-23, 1.30580432032975e-25)
_G = (-0.26666666666666666, 0.06984126984126984, -0.008994708994708995,
      0.0007391374058040725, -4.266823711268156e-05, 1.8287855589442892e-06,
      -6.051191664325807e-08, 1.5924209635157303e-09, -3.412331199805839e-11,
      6.069363917902503e-13, -9.10404589954702e-15, 1.167185372089451e-16,
      -1.2936783681264901e-18, 1.2519468078697935e-20, -1.0670001203441269e-22)
_B = (1.6, -0.6780952380952381, 0.08838095238095238, -0.0063736136878994026,
      0.0002809894162275115, -8.610249916372365e-06, 1.850110742734459e-07,
      -3.277128401618237e-09, 3.377154108453438e-11, -7.862599379320888e-13,
      -1.3863484755777079e-14, -8.98479657363216e-16, -4.2993896580152567e-17,
      -2.1385089851722435e-18, -1.0586772263446612e-19)
_B2 = (4.0685714285714285, -0.6537142857142857, 0.03482300556586271,
       -0.0006576661433804291, 2.188014555361494e-05, 6.943614564262824e-07,
       5.5354067959427257e-08, 3.5987535668133357e-09, 2.2910874753995694e-10,
       1.4181731336776163e-11, 8.588445270853464e-13, 5.1079978503009166e-14,
       2.99236572253979e-15, 1.7306052541860633e-16, 9.898877046942713e-18)
_Q = (0.3333333333333333, -0.03333333333333333, 0.0011904761904761906,
      -2.2045855379188714e-05, 2.505210838544172e-07, -1.9270852604185937e-09,
      1.0706029224547743e-11, -4.498331606952833e-14, 1.4797143443923793e-16,
      -3.9145882126782523e-19, 8.509974375387505e-22, -1.5472680682522736e-24)
_D = (0.16666666666666666, -0.008333333333333333, 0.0001984126984126984,
      -2.7557319223985893e-06, 2.505210838544172e-08, -1.6059043836821613e-10,
      7.647163731819816e-13, -2.8114572543455206e-15, 8.22063524662433e-18,
      -1.9572941063391263e-20, 3.868170170630684e-23, -6.446950284384474e-26)


_SERIES_TERMS = 15
# Columns of the series matrix, one per function (Q and D padded with zeros).
_COLUMNS = {"F": 0, "G": 1, "B": 2, "B2": 3, "Q": 4, "D": 5}
_SERIES = np.array([
    np.pad(np.array(c), (0, _SERIES_TERMS - len(c))) for c in (_F, _G, _B, _B2, _Q, _D)
]).T
_EXPONENTS = np.arange(_SERIES_TERMS)


def _series(theta_squared: np.ndarray, *names: str) -> np.ndarray:
    """Taylor polynomials in theta^2 of the named functions, stacked on the last axis."""
    powers = theta_squared[..., None] ** _EXPONENTS
    return powers @ _SERIES[:, [_COLUMNS[n] for n in names]]


def _arc_functions(theta: np.ndarray) -> dict[str, np.ndarray]:
    """f, g, A, B, A2, B2 of the module docstring, for 0 < theta <= pi/2."""
    s, c = np.sin(theta), np.cos(theta)
    t2 = theta * theta
    series = theta < _SERIES_BELOW
    F, G, B, B2, Q = np.moveaxis(_series(np.where(series, t2, 0.0), "F", "G", "B", "B2", "Q"), -1, 0)
    # Closed forms are only used where they are well conditioned (theta >= 1).
    tc = np.where(series, 1.0, theta)
    sc, cc = np.sin(tc), np.cos(tc)
    w = tc * cc - sc  # dl/dtheta * theta^2 / L0, < 0
    n = -tc**2 * sc + tc * sc**2 * cc - 3 * tc * cc - sc**3 + 3 * sc
    dn = -(tc**2) * cc - tc * sc**3 + 2 * tc * sc * cc**2 + tc * sc - 2 * sc**2 * cc
    b_closed = 2 * n / (tc**2 * w)
    db_closed = 2 * (dn * tc**2 * w - n * (2 * tc * w - tc**3 * sc)) / (tc**4 * w**2)
    q = np.where(series, Q, -w / tc**3)
    return {
        "f": np.where(series, theta * F, (tc - sc * cc) / tc**2),
        "g": np.where(series, t2 * G, (6 * tc * cc - 6 * sc + 2 * sc**3) / (3 * tc**3)),
        "A": -2 * c / theta,
        "B": np.where(series, B, b_closed),
        "A2": -2 * (theta * s + c) / (theta**3 * q),
        "B2": np.where(series, B2, db_closed * tc**2 / w),
    }


def _shortfall_and_slope(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """1 - sin(theta)/theta and its derivative (s - theta c)/theta^2, accurate to rounding."""
    t2 = theta * theta
    series = theta < _SERIES_BELOW
    Q, D = np.moveaxis(_series(np.where(series, t2, 0.0), "Q", "D"), -1, 0)
    tc = np.maximum(theta, _SERIES_BELOW)
    s, c = np.sin(tc), np.cos(tc)
    shortfall = np.where(series, t2 * D, 1 - s / tc)
    slope = np.where(series, theta * Q, (s - tc * c) / tc**2)
    return shortfall, slope


# Initial guesses for the inversion of 1 - sin(theta)/theta: theta is nearly linear in
# sqrt(shortfall), so a table in that variable plus three Newton steps reaches rounding.
_THETA_TABLE = np.linspace(0.0, np.pi / 2, 257)
_ROOT_SHORTFALL_TABLE = np.sqrt(_shortfall_and_slope(_THETA_TABLE)[0])


def _arc_half_angle(shortfall: np.ndarray) -> np.ndarray:
    """Solve 1 - sin(theta)/theta = shortfall for theta in (0, pi/2]."""
    theta = np.interp(np.sqrt(shortfall), _ROOT_SHORTFALL_TABLE, _THETA_TABLE)
    for _ in range(3):
        value, slope = _shortfall_and_slope(theta)
        theta = np.clip(theta - (value - shortfall) / slope, 1e-300, np.pi / 2)
    return theta


def _require_finite(name: str, value: np.ndarray) -> None:
    if not np.all(np.isfinite(value)):
        raise ValueError(f"{name} must be finite, got {value!r}")


@dataclass(frozen=True)
class Apam:
    """Geometry of an APAM and its analytic pressure-to-force model.

    Arguments (keyword-only, SI units):

    | name              | meaning                                       | allowed      |
    |-------------------|-----------------------------------------------|--------------|
    | `radius`          | disk and tube radius R (m)                     | > 0          |
    | `membrane_length` | membrane length L0 between two disks (m)       | (0, 2 R)     |
    | `cells`           | identical cells in series                      | integer >= 1 |

    ``L0 < 2 R`` is the paper's condition (section II-B) that the collapsed inner
    membranes do not meet on the axis and block the air flow.
    """

    radius: float = field(kw_only=True)
    membrane_length: float = field(kw_only=True)
    cells: int = field(default=1, kw_only=True)

    def __post_init__(self) -> None:
        for name in ("radius", "membrane_length"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0 (m), got {value!r}")
        if self.membrane_length >= 2 * self.radius:
            raise ValueError(
                f"membrane_length must be < 2 * radius = {2 * self.radius!r} m (paper section "
                f"II-B: longer membranes meet on the axis when collapsed and block the air "
                f"flow), got {self.membrane_length!r}"
            )
        if isinstance(self.cells, bool) or not isinstance(self.cells, (int, np.integer)) or (
            self.cells < 1
        ):
            raise ValueError(f"cells must be an integer >= 1, got {self.cells!r}")

    # -- derived geometry --------------------------------------------------------------
    @property
    def area(self) -> float:
        """Disk area pi R^2 (m^2): the inner pressure acts on it."""
        return float(np.pi * self.radius**2)

    @property
    def max_length(self) -> float:
        """cells * L0 (m): the taut membrane, the longest the actuator can be."""
        return self.cells * self.membrane_length

    @property
    def contact_length(self) -> float:
        """cells * 2 L0 / pi (m): below it the membrane lies on the disks."""
        return self.cells * 2 * self.membrane_length / np.pi

    @cached_property
    def critical_length(self) -> float:
        """Length of maximum outer volume (m), where dV_out/dL = 0."""
        return float(self._length_where_slope_is(np.array(0.0)))

    # -- the model ---------------------------------------------------------------------
    def _cell_terms(self, length: ArrayLike, order: int) -> tuple[np.ndarray, ...]:
        """(V_cell, dV/dl, d2V/dl2)[: order + 1] at cell length l = length / cells."""
        length = np.asarray(length, dtype=float)
        _require_finite("length", length)
        if np.any(length < 0):
            raise ValueError(f"length must be >= 0 (m), got {length!r}")
        R, L0 = self.radius, self.membrane_length
        l = length / self.cells
        contact = l <= 2 * L0 / np.pi
        shortfall = np.clip((L0 - l) / L0, _TAUT_SHORTFALL, 1 - 2 / np.pi)
        theta = _arc_half_angle(np.where(contact, 1 - 2 / np.pi, shortfall))
        arc = _arc_functions(theta)
        pi = np.pi
        volume = np.where(
            contact,
            -pi / 24 * l * (6 * L0**2 - 3 * pi * L0 * l - 24 * R * L0 + 4 * l**2 + 6 * pi * R * l),
            pi * R * L0**2 / 2 * arc["f"] + pi * L0**3 / 8 * arc["g"],
        )
        terms = [volume]
        if order >= 1:
            terms.append(np.where(
                contact,
                pi / 4 * (-2 * l**2 + (L0 - 2 * R) * pi * l + 4 * R * L0 - L0**2),
                pi * R * L0 / 2 * arc["A"] + pi * L0**2 / 8 * arc["B"],
            ))
        if order >= 2:
            terms.append(np.where(
                contact,
                pi / 4 * (pi * L0 - 4 * l - 2 * pi * R),
                pi * R / 2 * arc["A2"] + pi * L0 / 8 * arc["B2"],
            ))
        return tuple(terms)

    def outer_volume(self, length: ArrayLike) -> np.ndarray | float:
        """Outer-chamber volume V_out (m^3) of the whole actuator at length L (m)."""
        (volume,) = self._cell_terms(length, 0)
        return _scalar_or_array(self.cells * volume)

    def inner_volume(self, length: ArrayLike) -> np.ndarray | float:
        """Inner-chamber volume pi R^2 L - V_out (m^3), by the circular-arc model."""
        length = np.asarray(length, dtype=float)
        return _scalar_or_array(self.area * length - self.outer_volume(length))

    def d_outer_volume(self, length: ArrayLike) -> np.ndarray | float:
        """dV_out/dL (m^2) of the whole actuator."""
        _, slope = self._cell_terms(length, 1)
        return _scalar_or_array(slope)

    def d2_outer_volume(self, length: ArrayLike) -> np.ndarray | float:
        """d2V_out/dL2 (m) of the whole actuator (cells in series: the cell value / cells)."""
        _, _, curvature = self._cell_terms(length, 2)
        return _scalar_or_array(curvature / self.cells)

    def tension(self, length: ArrayLike, p_in: ArrayLike, p_out: ArrayLike) -> np.ndarray | float:
        """Axial tension T (N, positive pulls the end nodes together); broadcasts.

        ``T = -p_in pi R^2 + (p_in - p_out) dV_out/dL`` (eq. 4) while ``p_out > p_in``;
        for ``p_in >= p_out`` the outer chamber is empty and ``T = -p_in pi R^2`` (an
        inflated beam), continuous across ``p_in = p_out``.
        """
        p_in, p_out = self._pressures(p_in, p_out)
        _, slope = self._cell_terms(length, 1)
        return _scalar_or_array(-p_in * self.area + np.minimum(p_in - p_out, 0.0) * slope)

    def stiffness(self, length: ArrayLike, p_in: ArrayLike, p_out: ArrayLike) -> np.ndarray | float:
        """Axial stiffness k = dT/dL (N/m) = (p_in - p_out) d2V_out/dL2 (eq. 5); 0 if p_in >= p_out."""
        p_in, p_out = self._pressures(p_in, p_out)
        _, _, curvature = self._cell_terms(length, 2)
        return _scalar_or_array(np.minimum(p_in - p_out, 0.0) * curvature / self.cells)

    def tension_and_stiffness(
        self, length: ArrayLike, p_in: ArrayLike, p_out: ArrayLike
    ) -> tuple[np.ndarray | float, np.ndarray | float]:
        """``(tension(L, p_in, p_out), stiffness(L, p_in, p_out))`` from one evaluation."""
        p_in, p_out = self._pressures(p_in, p_out)
        _, slope, curvature = self._cell_terms(length, 2)
        gap = np.minimum(p_in - p_out, 0.0)
        return (_scalar_or_array(-p_in * self.area + gap * slope),
                _scalar_or_array(gap * curvature / self.cells))

    def rest_length(self, p_in: ArrayLike, p_out: ArrayLike) -> np.ndarray | float:
        """Length L (m) where the tension is zero.

        dV_out/dL falls monotonically from its value at L = 0 to -inf at cells * L0, so
        with ``p_out > p_in`` there is one root, unless a deep inner vacuum pulls at every
        length: then the actuator is fully collapsed and the result is 0. With
        ``p_in >= p_out`` the actuator pushes at every length for ``p_in > 0`` (result
        cells * L0); ``p_in = p_out = 0`` gives the limit ``p_out -> 0+``, L_crit.
        """
        p_in, p_out = self._pressures(p_in, p_out)
        p_in, p_out = np.broadcast_arrays(p_in, p_out)
        gap = p_out - p_in
        with np.errstate(divide="ignore", invalid="ignore"):
            target_slope = np.where(gap > 0, -p_in * self.area / np.where(gap > 0, gap, 1.0), 0.0)
        length = self._length_where_slope_is(target_slope)
        length = np.where((gap <= 0) & (p_in > 0), self.max_length, length)
        return _scalar_or_array(length)

    def pressures_for(
        self, length: ArrayLike, tension: ArrayLike, stiffness: ArrayLike
    ) -> tuple[np.ndarray | float, np.ndarray | float]:
        """The exact inverse of (tension, stiffness) at length L: ``(p_in, p_out)`` in Pa.

        At fixed L both T and k are linear in the pressures (paper, after eq. 4), so this
        is a 2x2 solve: ``p_in - p_out = k / V''``, then eq. 4 gives ``p_in``. Stiffness must
        be >= 0: with ``p_in >= p_out`` the pressures give k = 0, and no pressures give
        k < 0. The result is not checked against any chamber's limits.
        """
        tension = np.asarray(tension, dtype=float)
        stiffness = np.asarray(stiffness, dtype=float)
        _require_finite("tension", tension)
        _require_finite("stiffness", stiffness)
        if np.any(stiffness < 0):
            raise ValueError(f"stiffness must be >= 0 (N/m), got {stiffness!r}")
        _, slope, curvature = self._cell_terms(length, 2)
        difference = stiffness / (curvature / self.cells)  # p_in - p_out <= 0
        p_in = -(tension - difference * slope) / self.area
        return _scalar_or_array(p_in), _scalar_or_array(p_in - difference)

    # -- helpers -----------------------------------------------------------------------
    @staticmethod
    def _pressures(p_in: ArrayLike, p_out: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        p_in = np.asarray(p_in, dtype=float)
        p_out = np.asarray(p_out, dtype=float)
        _require_finite("p_in", p_in)
        _require_finite("p_out", p_out)
        if np.any(p_in < VACUUM_PA):
            raise ValueError(f"p_in must be >= {VACUUM_PA} Pa (full vacuum), got {p_in!r}")
        if np.any(p_out < 0):
            raise ValueError(
                "p_out must be >= 0 Pa gauge (the model needs the outer membrane to stay a "
                f"cylinder, paper section II-B), got {p_out!r}"
            )
        return p_in, p_out

    def _length_where_slope_is(self, target: np.ndarray) -> np.ndarray:
        """Whole-actuator length where dV_out/dL (per cell) equals target; 0 if above all."""
        R, L0, pi = self.radius, self.membrane_length, np.pi
        target = np.asarray(target, dtype=float)
        boundary_slope = pi * L0**2 / 4 - 2 * L0**2 / pi  # dV/dl at l = 2 L0 / pi
        # Contact regime: -2 l^2 + (L0 - 2R) pi l + 4 R L0 - L0^2 - 4 target / pi = 0.
        b = (L0 - 2 * R) * pi
        constant = 4 * R * L0 - L0**2 - 4 * target / pi
        discriminant = np.maximum(b * b + 8 * constant, 0.0)
        contact_root = (b + np.sqrt(discriminant)) / 4
        # Free-arc regime: dV/dl decreases with l, i.e. increases with theta; bisection on
        # theta in (0, pi/2], started above the taut limit.
        low = np.full_like(target, np.sqrt(6 * _TAUT_SHORTFALL))
        high = np.full_like(target, np.pi / 2)
        for _ in range(80):
            mid = 0.5 * (low + high)
            arc = _arc_functions(mid)
            slope = pi * R * L0 / 2 * arc["A"] + pi * L0**2 / 8 * arc["B"]
            above = slope > target
            high = np.where(above, mid, high)
            low = np.where(above, low, mid)
        theta = 0.5 * (low + high)
        arc_root = L0 * np.sin(theta) / theta
        cell_length = np.where(target >= boundary_slope, np.maximum(contact_root, 0.0), arc_root)
        return self.cells * cell_length


def _scalar_or_array(value: np.ndarray) -> np.ndarray | float:
    """A 0-d result as a Python float, anything else as an array."""
    value = np.asarray(value)
    return float(value) if value.ndim == 0 else value
