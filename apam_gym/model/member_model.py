"""The tension of an APAM geometry as the simulation evaluates it: a tabulated,
regularised ``Apam`` model, scalar for one member and vectorised over arrays.

Pure physics (numpy only): the world (pymunk), the batched world's compiled substep (which
packs the same table into arrays), the reference integrator and the feasibility module
all evaluate members through it.

Near the taut limit the model's stiffness diverges (``d2V/dL2 -> -inf`` as a cell
straightens). The simulation regularises it, and only it: above ``taut_length = cells *
L0 * (1 - taut_margin)`` the tension continues as the model's tangent line at
``taut_length`` (continuous in value and slope); the simulators' length limits hold the
membrane length. ``regularisation_error`` reports the force this removes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike

from apam_gym.model.actuator import Apam

__all__ = ["TAUT_MARGIN", "MemberModel", "member_model"]

# Default relative margin below the taut length where the tension is linearised.
TAUT_MARGIN = 0.01


def _hermite(t, f0, f1, m0, m1):
    """The cubic Hermite interpolant through values f0, f1 with unit-interval tangents
    m0, m1 at ``t`` in [0, 1], and its derivative in t; floats or arrays alike."""
    t2 = t * t
    t3 = t2 * t
    value = (2 * t3 - 3 * t2 + 1) * f0 + (t3 - 2 * t2 + t) * m0 + (-2 * t3 + 3 * t2) * f1 + (t3 - t2) * m1
    derivative = (6 * t2 - 6 * t) * (f0 - f1) + (3 * t2 - 4 * t + 1) * m0 + (3 * t2 - 2 * t) * m1
    return value, derivative


@dataclass(frozen=True)
class MemberModel:
    """The tension of one APAM geometry as the simulation evaluates it, fast and regularised.

    ``dV_out/dl`` of a cell is tabulated once per geometry from the exact ``Apam`` model
    in the free-arc regime, in ``u = sqrt(1 - l / L0)`` (in which it is smooth away from
    the taut end), as a cubic Hermite interpolant through exact values and exact slopes
    (``d(dV/dl)/du = d2V/dl2 * dl/du``); the contact regime uses the closed form. The
    interpolation error is measured by ``tabulation_error`` (about 1e-12 relative with
    the default table). Above ``taut_length`` the slope continues linearly (C1).
    """

    apam: Apam
    taut_margin: float = TAUT_MARGIN
    intervals: int = 2048

    def __post_init__(self) -> None:
        if not 0.0 < self.taut_margin < 1 - 2 / math.pi:
            raise ValueError(
                f"taut_margin must be in (0, 1 - 2/pi), got {self.taut_margin!r}"
            )
        L0, cells = self.apam.membrane_length, self.apam.cells
        u = np.linspace(math.sqrt(self.taut_margin), math.sqrt(1 - 2 / math.pi),
                        self.intervals + 1)
        cell_length = L0 * (1 - u * u)
        _, slope, curvature = self.apam._cell_terms(cells * cell_length, 2)
        du = u[1] - u[0]
        object.__setattr__(self, "_u0", float(u[0]))
        object.__setattr__(self, "_du", float(du))
        tangents = curvature * (-2 * u * L0) * du  # d(dV/dl)/du * du: Hermite tangents
        object.__setattr__(self, "_values", slope.tolist())
        object.__setattr__(self, "_tangents", tangents.tolist())
        # the same table as arrays: cell_slopes, and the batch's compiled kernels
        object.__setattr__(self, "_value_array", slope)
        object.__setattr__(self, "_tangent_array", tangents)
        object.__setattr__(self, "_taut_cell_length", float(cell_length[0]))
        object.__setattr__(self, "_taut_slope", float(slope[0]))
        object.__setattr__(self, "_taut_curvature", float(curvature[0]))
        # the hot path's constants, read once (Apam.area is a numpy computation)
        object.__setattr__(self, "_area", self.apam.area)
        object.__setattr__(self, "_cells", self.apam.cells)

    def scaled(self, factor: float) -> MemberModel:
        """The model of this geometry scaled by ``factor`` (R and L0 both), without a new
        table: in ``u = sqrt(1 - l / L0)`` a cell of scale s has the slope dV/dl = s^2 times
        the nominal cell's at the same u (volumes scale as s^3, lengths as s), so the values
        and tangents scale by s^2, the taut cell length by s, its curvature by s, the area by
        s^2. Agrees with a model tabulated for the scaled geometry to rounding
        (tests/envs/test_randomization.py)."""
        if factor == 1.0:
            return self
        apam = Apam(radius=self.apam.radius * factor, membrane_length=self.apam.membrane_length * factor,
                    cells=self.apam.cells)
        model = object.__new__(MemberModel)
        area = factor * factor
        for name, value in (("apam", apam), ("taut_margin", self.taut_margin), ("intervals", self.intervals),
                            ("_u0", self._u0), ("_du", self._du), ("_value_array", self._value_array * area),
                            ("_tangent_array", self._tangent_array * area),
                            ("_taut_cell_length", self._taut_cell_length * factor),
                            ("_taut_slope", self._taut_slope * area),
                            ("_taut_curvature", self._taut_curvature * factor),
                            ("_area", apam.area), ("_cells", self._cells)):
            object.__setattr__(model, name, value)
        object.__setattr__(model, "_values", model._value_array.tolist())
        object.__setattr__(model, "_tangents", model._tangent_array.tolist())
        return model

    @property
    def kernel_scalars(self) -> list[float]:
        """The model's scalars as compiled code takes them (``sim.substep_kernels.MODEL_FIELDS``):
        radius, membrane length, the table's first u and step, its intervals, the taut cell
        length and the slope and curvature there, the disk area, the cells."""
        return [self.apam.radius, self.apam.membrane_length, self._u0, self._du, self.intervals,
                self._taut_cell_length, self._taut_slope, self._taut_curvature, self._area, self._cells]

    @property
    def kernel_values(self) -> np.ndarray:
        """(intervals + 1,) the tabulated dV/dl of a cell, at the table's u nodes."""
        return self._value_array

    @property
    def kernel_tangents(self) -> np.ndarray:
        """(intervals + 1,) the Hermite tangents of ``kernel_values`` (d(dV/dl)/du * du)."""
        return self._tangent_array

    @property
    def area(self) -> float:
        """The disk area pi R^2 (m^2)."""
        return self._area

    @property
    def taut_length(self) -> float:
        """Actuator length above which the tension is linearised (m)."""
        return self.apam.cells * self._taut_cell_length

    def cell_slope(self, l: float) -> tuple[float, float]:
        """(dV/dl, d2V/dl2) of one cell at cell length ``l`` (m), regularised; scalar."""
        R, L0 = self.apam.radius, self.apam.membrane_length
        if l <= 2 * L0 / math.pi:  # contact regime: paper eqs. 9 and 16
            return (math.pi / 4 * (-2 * l * l + (L0 - 2 * R) * math.pi * l + 4 * R * L0 - L0 * L0),
                    math.pi / 4 * (math.pi * L0 - 4 * l - 2 * math.pi * R))
        if l >= self._taut_cell_length:
            return (self._taut_slope + self._taut_curvature * (l - self._taut_cell_length),
                    self._taut_curvature)
        u = math.sqrt((L0 - l) / L0)
        x = (u - self._u0) / self._du
        i = min(int(x), self.intervals - 1)
        t = x - i
        f0, f1 = self._values[i], self._values[i + 1]
        m0, m1 = self._tangents[i], self._tangents[i + 1]
        value, d_value_dt = _hermite(t, f0, f1, m0, m1)
        # dt/dl = (du/dl) / du, du/dl = -1 / (2 u L0)
        return value, d_value_dt / (self._du * -2 * u * L0)

    def cell_slopes(self, l: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``cell_slope`` over an array of cell lengths (m): the same table, the same
        regimes, vectorised (the batch's frequency bound, ``scene_omega_bound``)."""
        R, L0 = self.apam.radius, self.apam.membrane_length
        contact_slope = math.pi / 4 * (-2 * l * l + (L0 - 2 * R) * math.pi * l + 4 * R * L0 - L0 * L0)
        contact_curvature = math.pi / 4 * (math.pi * L0 - 4 * l - 2 * math.pi * R)
        taut = l >= self._taut_cell_length
        u = np.sqrt(np.clip((L0 - l) / L0, self._u0 * self._u0, 1.0))
        x = (u - self._u0) / self._du
        i = np.minimum(x.astype(np.intp), self.intervals - 1)
        t = x - i
        f0, f1 = self._value_array[i], self._value_array[i + 1]
        m0, m1 = self._tangent_array[i], self._tangent_array[i + 1]
        value, d_value_dt = _hermite(t, f0, f1, m0, m1)
        arc_curvature = d_value_dt / (self._du * -2 * u * L0)
        slope = np.where(taut, self._taut_slope + self._taut_curvature * (l - self._taut_cell_length),
                         value)
        curvature = np.where(taut, self._taut_curvature, arc_curvature)
        contact = l <= 2 * L0 / math.pi
        return (np.where(contact, contact_slope, slope), np.where(contact, contact_curvature, curvature))

    def tension(self, length: float, p_in: float, p_out: float) -> float:
        """Tension (N) at actuator length ``length`` (m); the pymunk callbacks' hot path."""
        slope, _ = self.cell_slope(length / self._cells)
        return -p_in * self._area + min(p_in - p_out, 0.0) * slope

    def tension_and_stiffness(self, length: float, p_in: float, p_out: float
                              ) -> tuple[float, float]:
        slope, curvature = self.cell_slope(length / self._cells)
        gap = min(p_in - p_out, 0.0)
        return -p_in * self._area + gap * slope, gap * curvature / self._cells

    def tabulation_error(self, samples: int = 20_001) -> float:
        """Largest relative error of the tabulated dV/dl against the exact model."""
        L0, cells = self.apam.membrane_length, self.apam.cells
        l = np.linspace(2 * L0 / math.pi, self._taut_cell_length, samples)
        exact = self.apam.d_outer_volume(cells * l)
        table = np.array([self.cell_slope(x)[0] for x in l])
        return float(np.max(np.abs(table - exact)) / np.max(np.abs(exact)))

    def regularisation_error(self, length: ArrayLike, p_in: float, p_out: float) -> np.ndarray:
        """Exact minus simulated tension (N): the force the taut regularisation removes."""
        length = np.asarray(length, dtype=float)
        exact = self.apam.tension(length, p_in, p_out)
        simulated = np.array([self.tension(x, p_in, p_out) for x in length.ravel()])
        return exact - simulated.reshape(length.shape)


@lru_cache(maxsize=64)
def member_model(apam: Apam, taut_margin: float = TAUT_MARGIN) -> MemberModel:
    """The MemberModel of a geometry, built once per process."""
    return MemberModel(apam, taut_margin)
