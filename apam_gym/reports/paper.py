"""The paper's figures from the model: the data behind Figs. 3, 5, 6, 7, 10, 11 and 12.

Pure functions and small frozen dataclasses (numpy, and scipy through
``apam_gym.model.membrane`` for Fig. 3), no matplotlib: ``apam_gym.reports.paper_figures``
draws them (``python -m apam_gym.reports.bench paper`` writes one PNG per figure and prints the
numbers the figures assert as a Markdown table).

Geometry and materials are the paper's: R = 2.54 cm, L0 = 3.81 cm; LDPE (20 kPa) and
reinforced nylon (50 kPa) from ``apam_gym.model.pneumatics.MATERIALS``, each with full
vacuum as its inner floor. Figs. 3, 5-7, 10 and 11 are of one cell, as in the paper (its
Figs. 5-7 are drawn in the lengths of one cell, and Figs. 10 and 11 come from the
single-cell test rig of section V-A, built from reinforced nylon); Fig. 12 is the paper's
4-cell actuator.

Zero-load states. At a fixed length L the tension (eq. 4) and the stiffness (eq. 5) are
linear in the two pressures, so with ``s = dV_out/dL`` and ``A = pi R^2`` the pressures
with zero tension at L form a ray from the origin, parametrised by the pressure
difference ``g = p_out - p_in > 0``:

    p_in = -g s / A,   p_out = g (1 - s / A),   k = -g d2V_out/dL2  (> 0)

(``s < A`` at every length, so ``p_out > 0`` on the ray). Hence the constant-length
contours of Fig. 6b are straight lines through the origin, and the stiffnesses reachable
at L within a material's limits form one interval ``[k_min, k_max]``: the ray's
intersection with the box ``inner_min <= p_in <= inner_max``, ``0 <= p_out <=
outer_max`` (``stiffness_range``). With the inner floor below 0 and the maxima above
it, ``k_min -> 0`` (small pressures on the ray). The lengths of the region run from the
disk stack (``min_cell_length``, the scenes' default unless given) to the taut membrane
``cells * L0``, where ``k_max`` diverges.

Note that d2V_out/dL2 jumps at the contact boundary 2 L0 / pi (eq. 16 below it, eq. 17
above it; dV_out/dL is continuous there), so every stiffness of the model steps down by a
fifth where the membrane lifts off the disks (from 10.75 to 8.56 cm of d2V/dL2 for one
cell of the paper's geometry). Figs. 7 and 11 show the step; with LDPE it makes 20 N/cm
unreachable just above 2.43 cm.

Strain (Fig. 12). The model's length limits are geometry: vacuum inside with no outer
pressure collapses the actuator fully (the rest length is 0, so the disk stack stops it),
pressure inside alone makes an inflated beam that pushes onto the taut membrane,
``cells * L0``. The strain ``(L_max - L_min) / L_min = L0 / min_cell_length - 1`` does not
depend on the number of cells and is set by the disk stack, which the model leaves as a
parameter. The paper measured 9 mm and 130 mm on its thinnest-disk actuator (0.025 mm
fiberglass disks) and calls the result 1400 % (130 / 9 = 14.4 as an extension ratio,
(130 - 9) / 9 = 1344 % as a strain). See ``strain_range`` and docs/paper.md ("The paper,
reproduced") for the model's numbers and why they differ.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from apam_gym.model.actuator import VACUUM_PA, Apam
from apam_gym.model.membrane import MembraneApam, solve_membrane
from apam_gym.model.pneumatics import MATERIALS, ChamberLimits
from apam_gym.scene import ActuatorSpec

__all__ = [
    "FIG10_INNER_SWEEP",
    "FIG10_OUTER_SWEEP",
    "HELD_LENGTH",
    "HELD_STIFFNESS",
    "PAPER_CELLS",
    "PAPER_MATERIALS",
    "PAPER_MEMBRANE_LENGTH",
    "PAPER_RADIUS",
    "ArcVolumeError",
    "Demonstrations",
    "Limits",
    "LineFit",
    "LoadCurve",
    "MembraneProfile",
    "PressureContour",
    "ReachableRegion",
    "RestLengthGrid",
    "StrainRange",
    "VolumeCurves",
    "arc_profile",
    "arc_volume_error",
    "constant_length_contour",
    "demonstrations",
    "fig10_pressures",
    "fit_line",
    "load_curves",
    "membrane_profiles",
    "paper_apam",
    "pressure_contours",
    "reachable_region",
    "rest_length_grid",
    "stiffness_range",
    "strain_range",
    "volume_curves",
]

PAPER_RADIUS = 0.0254
"""R (m), paper section III."""
PAPER_MEMBRANE_LENGTH = 0.0381
"""L0 (m), paper section III."""
PAPER_CELLS = 4
"""Cells of the paper's actuators (Fig. 8, the tetrahedron of section V-E)."""
PAPER_MATERIALS = ("ldpe", "reinforced_nylon")
"""The paper's membrane materials, keys of ``apam_gym.model.pneumatics.MATERIALS``."""
HELD_STIFFNESS = 2000.0
"""N/m: "a stiffness of roughly 20 N/cm can be maintained while increasing length" (Fig. 11)."""
HELD_LENGTH = 0.033
"""m: "a length of roughly 3.3 cm can be maintained while increasing stiffness" (Fig. 11)."""
FIG10_INNER_SWEEP = (14e3, (-20e3, -10e3, 0.0, 10.3e3))
"""Fig. 10a: (p_out, p_in values) in Pa: p_out 14 kPa, p_in "from -20 kPa to 10.3 kPa"."""
FIG10_OUTER_SWEEP = (0.0, (6.9e3, 10.3e3, 13.7e3))
"""Fig. 10b: (p_in, p_out values) in Pa: p_in 0, p_out "from 6.9 kPa to 13.7 kPa"."""

# Paper, section V-D: shortest and longest measured lengths (m) and the strain it states.
PAPER_SHORTEST = 0.009
PAPER_LONGEST = 0.130
PAPER_STRAIN = 14.0
# Paper, Fig. 5 caption: the contact boundary and the outer-volume maximum (m).
PAPER_CONTACT_LENGTH = 0.0243
PAPER_CRITICAL_LENGTH = 0.0264

_CM, _KPA, _N_PER_CM = 1e2, 1e-3, 1e-2
_MATERIAL_LABELS = {"ldpe": "LDPE, 20 kPa", "reinforced_nylon": "reinforced nylon, 50 kPa"}


# -- validation ----------------------------------------------------------------------------
def _count(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _number(name: str, value: object, low: float, high: float, unit: str, *,
            low_open: bool = True, high_open: bool = True) -> float:
    """A finite number in the given range, or a ValueError naming it and the range."""
    ok = (not isinstance(value, bool) and isinstance(value, numbers.Real)
          and math.isfinite(float(value)))
    if ok:
        value = float(value)
        ok = (value > low if low_open else value >= low) and (value < high if high_open
                                                              else value <= high)
    if not ok:
        interval = f"{'(' if low_open else '['}{low!r}, {high!r}{')' if high_open else ']'}"
        raise ValueError(f"{name} must be a finite number in {interval} {unit}, got {value!r}")
    return value


def _apam(apam: object) -> Apam:
    if not isinstance(apam, Apam):
        raise ValueError(f"apam must be an apam_gym.model.actuator.Apam, got {apam!r}")
    return apam


Limits = ChamberLimits | str | float
"""Pressure limits: a ChamberLimits, a material name of MATERIALS, or one maximum p_max (Pa)
for both chambers with full vacuum as the inner floor (as the paper's materials)."""


def _limits(limits: object) -> tuple[str, ChamberLimits]:
    """(label, ChamberLimits) of pressure limits given as `Limits`."""
    if isinstance(limits, str):
        if limits not in MATERIALS:
            raise ValueError(f"limits must be a ChamberLimits, a pressure maximum (Pa) or one of "
                             f"the materials {', '.join(sorted(MATERIALS))}, got {limits!r}")
        return _MATERIAL_LABELS.get(limits, limits), MATERIALS[limits]
    if isinstance(limits, ChamberLimits):
        return (f"p_in {limits.inner_min * _KPA:g} to {limits.inner_max * _KPA:g} kPa, p_out 0 to "
                f"{limits.outer_max * _KPA:g} kPa"), limits
    if isinstance(limits, numbers.Real) and not isinstance(limits, bool):
        p_max = _number("p_max (limits)", limits, 0.0, np.inf, "Pa")
        return f"p_max {p_max * _KPA:g} kPa", ChamberLimits(inner_max=p_max, outer_max=p_max)
    raise ValueError(f"limits must be a ChamberLimits, a pressure maximum p_max in (0, inf) Pa or "
                     f"a material name, got {limits!r}")


def _min_cell_length(apam: Apam, value: float | None) -> float:
    """The disk stack of one cell (m): the scenes' default if None, else checked."""
    if value is None:
        value = ActuatorSpec().min_cell_length
    return _number("min_cell_length", value, 0.0, 2 * apam.membrane_length / np.pi, "m")


def paper_apam(cells: int = 1) -> Apam:
    """The paper's geometry, R = 2.54 cm and L0 = 3.81 cm, with ``cells`` cells."""
    return Apam(radius=PAPER_RADIUS, membrane_length=PAPER_MEMBRANE_LENGTH,
                cells=_count("cells", cells, 1))


# -- Fig. 3: membrane shapes ---------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class MembraneProfile:
    """Half profile of one cell's inner membrane (x from the cell's middle, y from the axis;
    m) by the BVP (eq. 6, ``apam_gym.model.membrane.solve_membrane``) and the circular arc."""

    cell_length: float
    bvp_x: np.ndarray
    bvp_y: np.ndarray
    arc_x: np.ndarray
    arc_y: np.ndarray
    bvp_inner_volume: float
    """Inner-chamber volume of the cell by the BVP (m^3)."""
    arc_inner_volume: float
    """Inner-chamber volume of the cell by the arc model, ``Apam.inner_volume`` (m^3)."""
    bvp_in_contact: bool

    @property
    def volume_difference(self) -> float:
        """(arc - BVP) / BVP of the inner volume: the arc model's error."""
        return (self.arc_inner_volume - self.bvp_inner_volume) / self.bvp_inner_volume


def arc_profile(apam: Apam, cell_length: float, points: int = 201) -> tuple[np.ndarray, np.ndarray]:
    """The arc model's half membrane of one cell, ``(x, y)`` in m (paper eqs. 7-13).

    Free arc (``l > 2 L0 / pi``): radius ``r = L0 / (2 theta)``, centre height
    ``c = R + sqrt(r^2 - (l/2)^2)``; contact: the half circle ``r = l / 2``,
    ``c = R - (L0 - l pi / 2) / 2``, then the surplus membrane flat on the disk up to R.
    """
    apam = _apam(apam)
    R, L0 = apam.radius, apam.membrane_length
    l = _number("cell_length", cell_length, 0.0, L0, "m")
    points = _count("points", points, 3)
    if l <= 2 * L0 / np.pi:
        r, c = l / 2, R - (L0 - l * np.pi / 2) / 2
        x = r * np.sin(np.linspace(0.0, np.pi / 2, points))
        y = c - np.sqrt(np.maximum(r * r - x * x, 0.0))
        return np.append(x, l / 2), np.append(y, R)
    low, high = 1e-9, np.pi / 2  # L0 sin(theta) / theta = l, decreasing in theta
    for _ in range(100):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if L0 * np.sin(mid) / mid > l else (low, mid)
    theta = 0.5 * (low + high)
    r = L0 / (2 * theta)
    c = R + r * np.cos(theta)
    x = r * np.sin(np.linspace(0.0, theta, points))
    return x, c - np.sqrt(np.maximum(r * r - x * x, 0.0))


def membrane_profiles(apam: Apam, cell_lengths: Sequence[float]) -> tuple[MembraneProfile, ...]:
    """Fig. 3: the BVP membrane against the circular arc at the given cell lengths (m)."""
    apam = _apam(apam)
    profiles = []
    for l in cell_lengths:
        l = _number("cell_length", l, 0.0, apam.membrane_length, "m")
        shape = solve_membrane(radius=apam.radius, membrane_length=apam.membrane_length,
                               cell_length=l)
        arc_x, arc_y = arc_profile(apam, l)
        one_cell = Apam(radius=apam.radius, membrane_length=apam.membrane_length)
        profiles.append(MembraneProfile(
            cell_length=l, bvp_x=shape.x, bvp_y=shape.y, arc_x=arc_x, arc_y=arc_y,
            bvp_inner_volume=shape.inner_volume,
            arc_inner_volume=float(one_cell.inner_volume(l)), bvp_in_contact=shape.in_contact))
    return tuple(profiles)


@dataclass(frozen=True, eq=False)
class ArcVolumeError:
    """Fig. 3b: (arc - BVP) / BVP of one cell's inner and outer volume against cell length."""

    lengths: np.ndarray
    """Cell lengths (m)."""
    inner: np.ndarray
    outer: np.ndarray


def arc_volume_error(apam: Apam, lengths: ArrayLike) -> ArcVolumeError:
    """Fig. 3b: the arc model against the tabulated BVP (``MembraneApam``), one cell."""
    apam = _apam(apam)
    lengths = np.asarray(lengths, dtype=float)
    if not np.all(np.isfinite(lengths) & (lengths > 0) & (lengths < apam.membrane_length)):
        raise ValueError(f"lengths must be cell lengths in (0, L0 = {apam.membrane_length!r}) m, "
                         f"got {lengths!r}")
    arc = Apam(radius=apam.radius, membrane_length=apam.membrane_length)
    bvp = MembraneApam(radius=apam.radius, membrane_length=apam.membrane_length)
    inner, outer = bvp.inner_volume(lengths), bvp.outer_volume(lengths)
    return ArcVolumeError(lengths=lengths, inner=(arc.inner_volume(lengths) - inner) / inner,
                          outer=(arc.outer_volume(lengths) - outer) / outer)


# -- Fig. 5: volumes -----------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class VolumeCurves:
    """Fig. 5: chamber volumes (m^3) against length (m), and the two marked lengths (m)."""

    lengths: np.ndarray
    inner: np.ndarray
    outer: np.ndarray
    contact_length: float
    """Where the membrane starts to lie on the disks: ``Apam.contact_length``."""
    critical_length: float
    """Where the outer volume peaks: ``Apam.critical_length``."""


def volume_curves(apam: Apam, points: int = 401) -> VolumeCurves:
    """Fig. 5: inner and outer volume from 0 to the taut length, with the model's marks."""
    apam = _apam(apam)
    lengths = np.linspace(0.0, apam.max_length, _count("points", points, 3))
    return VolumeCurves(lengths=lengths, inner=np.asarray(apam.inner_volume(lengths)),
                        outer=np.asarray(apam.outer_volume(lengths)),
                        contact_length=apam.contact_length,
                        critical_length=apam.critical_length)


# -- Fig. 6: rest length over the pressure plane --------------------------------------------
@dataclass(frozen=True, eq=False)
class RestLengthGrid:
    """Fig. 6: zero-load length ``length[i, j]`` (m) at ``(p_in[j], p_out[i])`` (Pa).

    NaN where ``p_out <= p_in``: the outer chamber is empty there (an inflated beam), outside
    the paper's analysis (section II-B).
    """

    p_in: np.ndarray
    p_out: np.ndarray
    length: np.ndarray


def rest_length_grid(apam: Apam, p_in: ArrayLike, p_out: ArrayLike) -> RestLengthGrid:
    """Fig. 6: ``Apam.rest_length`` over the grid of the given pressures (Pa)."""
    apam = _apam(apam)
    p_in, p_out = np.asarray(p_in, dtype=float), np.asarray(p_out, dtype=float)
    if p_in.ndim != 1 or p_out.ndim != 1 or p_in.size < 2 or p_out.size < 2:
        raise ValueError(f"p_in and p_out must be 1-d with >= 2 values (Pa), got shapes "
                         f"{p_in.shape} and {p_out.shape}")
    inner, outer = np.meshgrid(p_in, p_out)
    length = np.asarray(apam.rest_length(inner, outer), dtype=float)
    return RestLengthGrid(p_in=p_in, p_out=p_out, length=np.where(outer > inner, length, np.nan))


def constant_length_contour(apam: Apam, length: ArrayLike, p_in: ArrayLike) -> np.ndarray:
    """p_out (Pa) with zero-load length ``length`` (m) at each p_in (broadcast together), by
    bisection on ``Apam.rest_length``; NaN where no p_out > max(p_in, 0) gives that length.

    The rest length is monotone in p_out at fixed p_in (increasing for p_in < 0, decreasing
    to L_crit for p_in > 0), which the bisection relies on; it searches
    ``p_out = base + |p_in| u / (1 - u)``, u in (0, 1), with ``base = max(p_in, 0)``.
    """
    apam = _apam(apam)
    target, p_in = np.broadcast_arrays(np.asarray(length, dtype=float),
                                       np.asarray(p_in, dtype=float))
    if not np.all(np.isfinite(target) & (target > 0) & (target < apam.max_length)):
        raise ValueError(f"length must be in (0, cells * L0 = {apam.max_length!r}) m, got "
                         f"{length!r}")
    if not np.all(np.isfinite(p_in) & (p_in >= VACUUM_PA) & (p_in != 0)):
        raise ValueError(f"p_in must be finite, nonzero and >= {VACUUM_PA} Pa, got {p_in!r}")
    base, scale = np.maximum(p_in, 0.0), np.abs(p_in)

    def rest(u: np.ndarray) -> np.ndarray:
        return np.asarray(apam.rest_length(p_in, base + scale * u / (1 - u)))

    low, high = np.full(p_in.shape, 1e-15), np.full(p_in.shape, 1 - 1e-15)
    increasing = p_in < 0  # rest(u) rises with u for p_in < 0 and falls for p_in > 0
    for _ in range(72):  # 2^-72 in u: below rounding of p_out for u in [1e-4, 1 - 1e-4]
        mid = 0.5 * (low + high)
        below = (rest(mid) < target) == increasing
        low, high = np.where(below, mid, low), np.where(below, high, mid)
    u = 0.5 * (low + high)
    p_out = base + scale * u / (1 - u)
    found = np.abs(rest(u) - target) <= 1e-9 * apam.max_length
    return np.where(found, p_out, np.nan)


@dataclass(frozen=True)
class LineFit:
    """Least-squares line ``p_out = slope p_in + intercept`` through contour points (Pa)."""

    slope: float
    intercept: float
    """Pa."""
    max_residual: float
    """Largest |p_out - line| over the points (Pa)."""
    scale: float
    """Largest |p_out| of the points (Pa), the scale the residual is rounding of."""


def fit_line(p_in: ArrayLike, p_out: ArrayLike) -> LineFit:
    """The least-squares line through the points ``(p_in, p_out)`` (Pa), NaNs dropped."""
    p_in, p_out = np.asarray(p_in, dtype=float), np.asarray(p_out, dtype=float)
    keep = np.isfinite(p_in) & np.isfinite(p_out)
    if p_in.shape != p_out.shape or np.count_nonzero(keep) < 3:
        raise ValueError(f"p_in and p_out must have the same shape and >= 3 finite points, got "
                         f"shapes {p_in.shape}, {p_out.shape}")
    x, y = p_in[keep], p_out[keep]
    design = np.column_stack([x, np.ones_like(x)])
    (slope, intercept), *_ = np.linalg.lstsq(design, y, rcond=None)
    return LineFit(slope=float(slope), intercept=float(intercept),
                   max_residual=float(np.max(np.abs(y - (slope * x + intercept)))),
                   scale=float(np.max(np.abs(y))))


# -- Figs. 7 and 11: stiffness at zero load ---------------------------------------------------
def stiffness_range(apam: Apam, limits: Limits, length: ArrayLike
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stiffnesses reachable at zero load and length L within the limits (module docstring).

    Returns ``(k_min, k_max, p_in, p_out)`` (N/m, N/m, Pa, Pa), the last two the pressures
    of ``k_max``; NaN where no pressures within the limits hold that length at zero load.
    """
    apam, (_, limits) = _apam(apam), _limits(limits)
    length = np.asarray(length, dtype=float)
    if not np.all(np.isfinite(length) & (length > 0) & (length < apam.max_length)):
        raise ValueError(f"length must be in (0, cells * L0 = {apam.max_length!r}) m, got "
                         f"{length!r}")
    s = np.asarray(apam.d_outer_volume(length), dtype=float)
    curvature = np.asarray(apam.d2_outer_volume(length), dtype=float)
    low, high = np.zeros_like(s), np.full_like(s, np.inf)  # g = p_out - p_in, > 0
    for factor, lo, hi in ((-s / apam.area, limits.inner_min, limits.inner_max),
                           (1 - s / apam.area, 0.0, limits.outer_max)):
        with np.errstate(divide="ignore", invalid="ignore"):
            a, b = lo / factor, hi / factor
        zero = factor == 0
        bound_low = np.where(zero, np.where(lo <= 0 <= hi, -np.inf, np.inf), np.minimum(a, b))
        bound_high = np.where(zero, np.where(lo <= 0 <= hi, np.inf, -np.inf), np.maximum(a, b))
        low, high = np.maximum(low, bound_low), np.minimum(high, bound_high)
    empty = ~(high > low) | ~(high > 0)
    k_min = np.where(empty, np.nan, -low * curvature)
    k_max = np.where(empty, np.nan, -high * curvature)
    p_in = np.where(empty, np.nan, -high * s / apam.area)
    p_out = np.where(empty, np.nan, high * (1 - s / apam.area))
    return k_min, k_max, p_in, p_out


@dataclass(frozen=True, eq=False)
class ReachableRegion:
    """Fig. 7/11: zero-load (length, stiffness) pairs within a material's limits."""

    label: str
    """The limits in words, e.g. "LDPE, 20 kPa"."""
    limits: ChamberLimits
    lengths: np.ndarray
    """m, from the disk stack up to (not including) the taut length."""
    min_stiffness: np.ndarray
    """N/m at each length."""
    max_stiffness: np.ndarray
    """N/m at each length."""


def reachable_region(apam: Apam, limits: Limits, *, min_cell_length: float | None = None,
                     points: int = 2001) -> ReachableRegion:
    """Fig. 11: the zero-load length-stiffness region within the limits (`stiffness_range`)."""
    apam = _apam(apam)
    label, limits = _limits(limits)
    low = apam.cells * _min_cell_length(apam, min_cell_length)
    lengths = np.linspace(low, apam.max_length, _count("points", points, 3))[:-1]
    k_min, k_max, _, _ = stiffness_range(apam, limits, lengths)
    return ReachableRegion(label=label, limits=limits, lengths=lengths,
                           min_stiffness=k_min, max_stiffness=k_max)


@dataclass(frozen=True, eq=False)
class PressureContour:
    """A curve of Fig. 7: zero-load length (m) and stiffness (N/m) with one pressure fixed."""

    chamber: str
    """"p_in" or "p_out": the chamber whose pressure is fixed."""
    pressure: float
    """The fixed pressure (Pa)."""
    lengths: np.ndarray
    stiffnesses: np.ndarray


def pressure_contours(apam: Apam, limits: Limits, p_in_levels: Sequence[float],
                      p_out_levels: Sequence[float], points: int = 400) -> tuple[PressureContour, ...]:
    """Fig. 7: constant-p_out curves (p_in swept from inner_min up to p_out) and constant-p_in
    curves (p_out swept from max(p_in, 0) to outer_max), all within the limits."""
    apam, (_, limits) = _apam(apam), _limits(limits)
    points = _count("points", points, 3)
    sweep = np.linspace(0.0, 1.0, points)[:-1]  # p_out = p_in is excluded (no outer chamber)
    contours = []
    for p_out in p_out_levels:
        p_out = _number("p_out level", p_out, 0.0, limits.outer_max, "Pa", high_open=False)
        top = min(p_out, limits.inner_max)
        p_in = limits.inner_min + (top - limits.inner_min) * sweep
        length = np.asarray(apam.rest_length(p_in, p_out))
        stiffness = np.asarray(apam.stiffness(length, p_in, p_out))
        contours.append(PressureContour("p_out", p_out, length, stiffness))
    for p_in in p_in_levels:
        p_in = _number("p_in level", p_in, limits.inner_min, limits.inner_max, "Pa",
                       low_open=False, high_open=False)
        base = max(p_in, 0.0)
        if base >= limits.outer_max:
            continue
        p_out = base + (limits.outer_max - base) * (1 - sweep)
        length = np.asarray(apam.rest_length(p_in, p_out))
        stiffness = np.asarray(apam.stiffness(length, p_in, p_out))
        contours.append(PressureContour("p_in", p_in, length, stiffness))
    return tuple(contours)


@dataclass(frozen=True, eq=False)
class Demonstrations:
    """Fig. 11's two demonstrations within one material's limits.

    ``length_intervals``: the lengths (m) where ``held_stiffness`` is reachable at zero load,
    as closed intervals ``(low, high)`` (the last may end at the taut length, which it
    approaches but does not reach). ``stiffness_interval``: the stiffnesses (N/m) reachable
    at ``held_length``, ``(k_min, k_max)``; ``stiff_pressures``: ``(p_in, p_out)`` (Pa) of
    ``k_max``.
    """

    label: str
    """The limits in words, e.g. "reinforced nylon, 50 kPa"."""
    limits: ChamberLimits
    held_stiffness: float
    length_intervals: tuple[tuple[float, float], ...]
    held_length: float
    stiffness_interval: tuple[float, float]
    stiff_pressures: tuple[float, float]


def demonstrations(apam: Apam, limits: Limits, *, stiffness: float = HELD_STIFFNESS,
                   length: float = HELD_LENGTH, min_cell_length: float | None = None,
                   points: int = 4001) -> Demonstrations:
    """Fig. 11: where ``stiffness`` (N/m) can be held, and which stiffnesses at ``length`` (m).

    The length intervals are found on a grid of ``points`` lengths from the disk stack to
    the taut length and their ends refined by bisection (to 1e-12 of the length).
    """
    apam = _apam(apam)
    label, limits = _limits(limits)
    held = _number("stiffness", stiffness, 0.0, np.inf, "N/m")
    at = _number("length", length, 0.0, apam.max_length, "m")
    low_end = apam.cells * _min_cell_length(apam, min_cell_length)
    grid = np.linspace(low_end, apam.max_length, _count("points", points, 3))[:-1]

    def holds(lengths: np.ndarray) -> np.ndarray:
        k_min, k_max, _, _ = stiffness_range(apam, limits, lengths)
        return (k_min <= held) & (held <= k_max)

    inside = holds(grid)
    edges = np.flatnonzero(np.diff(inside.astype(np.int8)))
    refined = []
    for i in edges:  # between grid[i] and grid[i + 1] `holds` changes
        a, b = float(grid[i]), float(grid[i + 1])
        a_holds = bool(inside[i])
        while b - a > 1e-12 * apam.max_length:
            mid = 0.5 * (a + b)
            if bool(holds(np.array(mid))) == a_holds:
                a = mid
            else:
                b = mid
        refined.append(a if a_holds else b)  # the end that holds: the intervals are closed
    bounds = [low_end] if inside[0] else []
    bounds += refined
    if inside[-1]:
        bounds.append(apam.max_length)
    intervals = tuple((bounds[i], bounds[i + 1]) for i in range(0, len(bounds), 2))
    k_min, k_max, p_in, p_out = (float(v) for v in stiffness_range(apam, limits, np.array(at)))
    return Demonstrations(label=label, limits=limits, held_stiffness=held, length_intervals=intervals,
                          held_length=at, stiffness_interval=(k_min, k_max),
                          stiff_pressures=(p_in, p_out))


# -- Fig. 10: load-displacement curves ------------------------------------------------------
@dataclass(frozen=True, eq=False)
class LoadCurve:
    """Tension (N, positive pulls) against length (m) at fixed pressures (Pa)."""

    p_in: float
    p_out: float
    lengths: np.ndarray
    tension: np.ndarray


def load_curves(apam: Apam, pressures: Sequence[tuple[float, float]], lengths: ArrayLike
                ) -> tuple[LoadCurve, ...]:
    """Fig. 10: ``Apam.tension`` along ``lengths`` for each ``(p_in, p_out)``."""
    apam = _apam(apam)
    lengths = np.asarray(lengths, dtype=float)
    return tuple(LoadCurve(float(p_in), float(p_out), lengths,
                           np.asarray(apam.tension(lengths, p_in, p_out)))
                 for p_in, p_out in pressures)


def fig10_pressures() -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    """The (p_in, p_out) pairs of Fig. 10a and Fig. 10b (Pa)."""
    p_out, inner = FIG10_INNER_SWEEP
    p_in, outer = FIG10_OUTER_SWEEP
    return [(p, p_out) for p in inner], [(p_in, p) for p in outer]


# -- Fig. 12: strain -------------------------------------------------------------------------
@dataclass(frozen=True)
class StrainRange:
    """The model's shortest and longest zero-load lengths (m) within a material's limits."""

    min_length: float
    """Vacuum inside, no outer pressure: full collapse, stopped by the disk stack."""
    max_length: float
    """Maximum pressure inside alone: the inflated beam on its taut membrane."""

    @property
    def strain(self) -> float:
        """(max_length - min_length) / min_length."""
        return (self.max_length - self.min_length) / self.min_length

    @property
    def extension_ratio(self) -> float:
        """max_length / min_length."""
        return self.max_length / self.min_length


def strain_range(apam: Apam, limits: Limits, *,
                 min_cell_length: float | None = None) -> StrainRange:
    """Fig. 12: the strain between the model's length limits, at the paper's pressures.

    Shortest: ``p_in = inner_min``, ``p_out = 0`` (the paper: "no pressure in the outer
    chamber and vacuum in the inner chamber"), the rest length clipped to the disk stack
    ``cells * min_cell_length`` (the scenes' default if None). Longest: ``p_in = inner_max``,
    ``p_out = 0`` ("positive pressure only in the inner chamber"), at most ``cells * L0``.
    """
    apam, (_, limits) = _apam(apam), _limits(limits)
    stack = apam.cells * _min_cell_length(apam, min_cell_length)
    shortest = max(float(apam.rest_length(limits.inner_min, 0.0)), stack)
    longest = min(float(apam.rest_length(limits.inner_max, 0.0)), apam.max_length)
    return StrainRange(min_length=shortest, max_length=longest)
