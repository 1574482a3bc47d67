"""Feasibility over the task's targets and loads: ``feasibility_grid`` runs
``apam_gym.task.feasibility.achievable_apex_stiffness`` over a grid of apex targets (the
task's target disk) and loads (up to the task's bound), refining the load directions of the
worst cases; the table of ``python -m apam_gym.reports.bench feasibility``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from apam_gym.task.feasibility import Truss, achievable_apex_stiffness, configuration, inverse_kinematics
from apam_gym.task.tracking import stiffness_direction

__all__ = ["REFINED_CELLS", "FeasibilityGrid", "feasibility_grid", "grid_loads", "grid_targets"]


@dataclass(frozen=True)
class FeasibilityGrid:
    """Achievable apex stiffness over a grid of targets and loads (``feasibility_grid``).

    ``targets`` (P, 2) and ``loads`` (Q, 2); ``low``, ``high`` (P, Q) the ranges (N/m),
    NaN where infeasible, ``inf`` where the constraints hold the stiffness direction
    completely (a guide's normal: no finite stiffness at any pressure); ``reasons`` the
    first infeasibilities found, if any; ``length_range`` (n, 2) the shortest and longest
    length of every APAM over the targets (m).
    """

    targets: np.ndarray
    loads: np.ndarray
    low: np.ndarray
    high: np.ndarray
    reasons: tuple[str, ...]
    length_range: np.ndarray

    @property
    def feasible(self) -> bool:
        return not self.reasons

    @property
    def held(self) -> np.ndarray:
        """(P, Q) True where the constraints hold the stiffness direction completely."""
        return np.isinf(self.low)

    @property
    def worst_low(self) -> float:
        """The largest lower end over the grid (N/m; held directions aside): goals must
        lie above it."""
        return float(np.max(np.where(self.held, -np.inf, self.low)))

    @property
    def worst_high(self) -> float:
        """The smallest upper end over the grid (N/m): goals must lie below it."""
        return float(np.min(self.high))

    def worst_cases(self) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """(target, load) of the worst lower end and of the worst upper end."""
        i, j = np.unravel_index(np.argmax(np.where(self.held, -np.inf, self.low)), self.low.shape)
        p, q = np.unravel_index(np.argmin(self.high), self.high.shape)
        return (self.targets[i], self.loads[j]), (self.targets[p], self.loads[q])


def grid_targets(start: np.ndarray, radius: float, rings: int = 3, per_ring: int = 16) -> np.ndarray:
    """The disk of ``radius`` around ``start``: its centre and ``rings`` circles (the last
    its boundary), ``per_ring`` points each (staggered by half a step between rings)."""
    points = [np.asarray(start, dtype=float)]
    for ring in range(1, rings + 1):
        angles = 2 * np.pi * (np.arange(per_ring) + 0.5 * (ring % 2 == 0)) / per_ring
        points += list(start + radius * ring / rings * np.column_stack([np.cos(angles), np.sin(angles)]))
    return np.array(points)


def grid_loads(load_max: float, rings: int = 2, directions: int = 24) -> np.ndarray:
    """Zero and ``rings`` circles of loads up to ``load_max`` (N), the last the bound
    itself, ``directions`` directions each (every multiple of 360 / directions degrees)."""
    angles = 2 * np.pi * np.arange(directions) / directions
    unit = np.column_stack([np.cos(angles), np.sin(angles)])
    return np.vstack([np.zeros((1, 2))] + [load_max * ring / rings * unit for ring in range(1, rings + 1)])


# Worst grid cells whose load direction feasibility_grid refines, for each end.
REFINED_CELLS = 2


def _evaluate(truss, targets, loads, default_direction, configs):
    low = np.full((len(targets), len(loads)), np.nan)
    high = np.full_like(low, np.nan)
    reasons = []
    for i, (target, config) in enumerate(zip(targets, configs, strict=True)):
        for j, load in enumerate(loads):
            found = achievable_apex_stiffness(truss, target, load,
                                              stiffness_direction(load, default_direction), config)
            if found.feasible:
                low[i, j], high[i, j] = found.low, found.high
            else:
                reasons.append(f"target {np.round(1e3 * target, 2)} mm, load {np.round(load, 3)} N: "
                               f"{found.reason}")
    return low, high, reasons


def _worst_direction(truss, target, config, magnitude, angle, step, default_direction,
                     end: str) -> float:
    """The load angle within ``step`` of ``angle`` (at ``magnitude``) that maximises the
    lower end (``end="low"``) or minimises the upper end (``"high"``); an infeasible load
    counts as the worst."""
    def worse(a: float) -> float:
        load = magnitude * np.array([math.cos(a), math.sin(a)])
        found = achievable_apex_stiffness(truss, target, load,
                                          stiffness_direction(load, default_direction), config)
        if not found.feasible:
            return -1e300
        if math.isinf(found.low):  # held by the constraints: a worst case of neither end
            return 1e300
        return -found.low if end == "low" else found.high

    best = minimize_scalar(worse, bounds=(angle - step, angle + step), method="bounded",
                           options={"xatol": 1e-5})
    return float(best.x)


def feasibility_grid(truss: Truss, target_radius: float, load_max: float,
                     default_direction: Sequence[float] = (0.0, -1.0),
                     targets: np.ndarray | None = None, loads: np.ndarray | None = None,
                     refine: bool = True) -> FeasibilityGrid:
    """``achievable_apex_stiffness`` over ``targets`` x ``loads``, along the task's
    stiffness direction (the load's; ``default_direction`` at zero load).

    Defaults: ``grid_targets`` over the disk of ``target_radius`` around the apex start
    and ``grid_loads`` up to ``load_max``. With ``refine``, the directions of worst case
    are added to the loads: for the ``REFINED_CELLS`` targets with the worst lower end
    and the worst upper end, the load direction of the worst grid cell is refined at
    the full bound (bounded scalar search within one grid step), and every target is
    evaluated at those loads too.
    """
    start = truss.start[truss.scene.apex]
    targets = grid_targets(start, target_radius) if targets is None else np.asarray(targets, float)
    loads = grid_loads(load_max) if loads is None else np.asarray(loads, float)
    configs = [configuration(truss, inverse_kinematics(truss, target)) for target in targets]
    low, high, reasons = _evaluate(truss, targets, loads, default_direction, configs)
    magnitudes = np.hypot(loads[:, 0], loads[:, 1])
    if refine and load_max > 0 and not reasons:
        step = 2 * np.pi / max(len(np.unique(np.round(np.arctan2(loads[:, 1], loads[:, 0]), 9))), 1)
        extra = []
        for end, values in (("low", np.where(np.isinf(low), -np.inf, low)), ("high", -high)):
            for i in np.argsort(-np.max(values, axis=1))[:REFINED_CELLS]:
                j = int(np.argmax(np.where(magnitudes > 0, values[i], -np.inf)))
                angle = _worst_direction(truss, targets[i], configs[i], load_max,
                                         math.atan2(loads[j, 1], loads[j, 0]), step,
                                         default_direction, end)
                extra.append(load_max * np.array([math.cos(angle), math.sin(angle)]))
        extra = np.array(extra)
        more_low, more_high, more_reasons = _evaluate(truss, targets, extra, default_direction,
                                                      configs)
        loads = np.vstack([loads, extra])
        low, high = np.hstack([low, more_low]), np.hstack([high, more_high])
        reasons += more_reasons
    lengths = np.array([config.lengths for config in configs])
    return FeasibilityGrid(targets, loads, low, high, tuple(reasons[:5]),
                           np.column_stack([lengths.min(axis=0), lengths.max(axis=0)]))
