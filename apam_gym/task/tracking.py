"""The task: apex targets, loads and a stiffness goal, with the reward they define.

Every schedule is configuration (``TaskConfig``); a task builds only what its config
uses (no load schedule without loads, no stiffness goal without one).

Reward per step, a sum of named terms (returned in ``info["reward_terms"]``):

    position   = -position_weight   * |apex - target| / position_scale
    stiffness  = -stiffness_weight  * min(|ln(k_apex / k_goal)|, ln 1000)  (only with a goal)
    smoothness = -smoothness_weight * mean((action - previous_action)^2)

so the reward is at most 0. A non-positive apex stiffness (a mechanism, or an unstable
configuration) counts as the ``ln 1000`` cap, and so does an infinite one (constraints
holding the apex rigidly along the direction). ``reward_terms`` and ``is_success`` compute
them for a whole batch of trusses in one compiled pass (numba): every env step asks for
them, and numpy's calls on a few entries cost more than the arithmetic. They broadcast
their arguments together; the envs, whose arrays are rows already, call
``outcome_rows``, the same kernels without the broadcasting (which cost 10 us a call,
more than the kernels).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import ArrayLike

from apam_gym.task.randomization import Randomization

__all__ = ["LOADS", "LOG_STIFFNESS_CAP", "SMALLEST_STIFFNESS_GOAL", "STIFFNESS_CEILING", "STIFFNESS_FLOOR",
           "STIFFNESS_GOALS", "TARGETS", "Task", "TaskConfig", "is_success", "log_stiffness_errors", "outcome_rows",
           "reward_terms", "stiffness_direction"]

TARGETS = ("fixed", "random", "moving")
LOADS = ("none", "constant", "step", "random")
STIFFNESS_GOALS = ("none", "constant", "random")

# the stiffness reward term's cap on |ln(k / k_goal)| (every env's, the goal mode's too)
LOG_STIFFNESS_CAP = math.log(1000.0)
_SMALLEST_NORMAL = float(np.finfo(float).tiny)
# The goal observation (ApamEnv's goal mode) floors a non-positive apex stiffness here
# (N/m), and goals start 1000x above it, so such a state costs the full ln 1000 cap in the
# flat and the goal rewards alike.
STIFFNESS_FLOOR = 1e-3
SMALLEST_STIFFNESS_GOAL = STIFFNESS_FLOOR * 1000.0
# ... and ceils it here (N/m), 1000x the largest goal (1e9): an infinite apex stiffness (a
# direction constraints hold rigidly, TrussWorld.apex_stiffness) keeps the logs finite and
# costs the full cap in the goal reward as in the flat one.
STIFFNESS_CEILING = 1e12


@dataclass(frozen=True)
class TaskConfig:
    """Targets, loads, stiffness goal, reward weights and success thresholds.

    | field                      | meaning                                                     | default      |
    |----------------------------|-------------------------------------------------------------|--------------|
    | `target`                   | `fixed`, `random` (per episode) or `moving` (a circle)      | `random`     |
    | `target_offset`            | fixed target relative to the apex start (m)                 | (0.0, 0.01)  |
    | `target_radius`            | random targets: disk radius; moving: circle radius (m)      | 0.02         |
    |                            | (on a guided apex: half-length along the guide)             |              |
    | `target_period`            | moving target: time of one turn (s)                         | 4.0          |
    | `load`                     | `none`, `constant`, `step` or `random` force on the apex    | `random`     |
    | `load_force`               | constant and step load (N); the paper's 7.5 N test load     | (0.0, -7.5)  |
    | `load_step_time`           | step load: time it switches on (s)                          | 1.0          |
    | `load_random_max`          | random load: radius of its disk (N), 0 to 1e4               | 3.0          |
    | `load_hold`                | random load: time each draw is held (s)                     | 0.5          |
    | `stiffness_direction`      | direction e of the apex stiffness when no load defines it   | (0.0, -1.0)  |
    | `stiffness_goal`           | `none`, `constant` or `random` (log-uniform per episode)    | `random`     |
    | `stiffness_goal_value`     | constant goal (N/m), 1 to 1e9                               | 300.0        |
    | `stiffness_goal_range`     | random goals (N/m), within 1 to 1e9                         | (120, 260)   |
    | `position_scale`           | apex error that costs `position_weight` per step (m)        | 0.01         |
    | `position_weight`          | weight of the position term                                 | 1.0          |
    | `stiffness_weight`         | weight of the stiffness term                                | 0.5          |
    | `smoothness_weight`        | weight of the action-smoothness term                        | 0.05         |
    | `success_distance`         | `is_success` apex distance (m)                              | 0.005        |
    | `success_stiffness_ratio`  | `is_success` relative stiffness error                       | 0.1          |
    | `randomization`            | drawn robots, observation noise, actuation delay: a mapping | {}           |
    |                            | of ``task.randomization.Randomization``'s fields ({}: none) |              |

    The defaults are the full task: a random target, random loads and a random stiffness
    goal along the load. A random load is drawn uniformly from the disk of radius
    `load_random_max` (uniform in area: any direction, magnitudes up to the bound) every
    `load_hold` seconds. The default goal range and load bound are feasible for the
    triangle on a grid over its target disk (``python -m apam_gym.reports.bench feasibility``); the
    envs take their scene's own goal range (``Scene.stiffness_goals``).
    `load="none", stiffness_goal="none"` is the position-only task.
    """

    target: str = "random"
    target_offset: tuple[float, float] = (0.0, 0.01)
    target_radius: float = 0.02
    target_period: float = 4.0
    load: str = "random"
    load_force: tuple[float, float] = (0.0, -7.5)
    load_step_time: float = 1.0
    load_random_max: float = 3.0
    load_hold: float = 0.5
    stiffness_direction: tuple[float, float] = (0.0, -1.0)
    stiffness_goal: str = "random"
    stiffness_goal_value: float = 300.0
    stiffness_goal_range: tuple[float, float] = (120.0, 260.0)
    position_scale: float = 0.01
    position_weight: float = 1.0
    stiffness_weight: float = 0.5
    smoothness_weight: float = 0.05
    success_distance: float = 0.005
    success_stiffness_ratio: float = 0.1
    randomization: Randomization = field(default_factory=Randomization)

    def __post_init__(self) -> None:
        object.__setattr__(self, "randomization", Randomization.of(self.randomization))
        for name, choices in (("target", TARGETS), ("load", LOADS),
                              ("stiffness_goal", STIFFNESS_GOALS)):
            if getattr(self, name) not in choices:
                raise ValueError(f"{name} must be one of {list(choices)}, got {getattr(self, name)!r}")
        for name, low, high in (
            ("target_radius", 0.0, 1.0), ("target_period", 1e-3, 1e4),
            ("load_step_time", 0.0, 1e4), ("load_random_max", 0.0, 1e4),
            ("load_hold", 1e-4, 1e4), ("stiffness_goal_value", SMALLEST_STIFFNESS_GOAL, 1e9),
            ("position_scale", 1e-6, 10.0), ("position_weight", 0.0, 1e6),
            ("stiffness_weight", 0.0, 1e6), ("smoothness_weight", 0.0, 1e6),
            ("success_distance", 0.0, 10.0), ("success_stiffness_ratio", 0.0, 10.0),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                math.isfinite(value) and low <= value <= high
            ):
                raise ValueError(f"{name} must be a finite number in [{low}, {high}], got {value!r}")
        for name in ("target_offset", "load_force", "stiffness_direction", "stiffness_goal_range"):
            value = getattr(self, name)
            if len(value) != 2 or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                for v in value
            ):
                raise ValueError(f"{name} must be a pair of finite numbers, got {value!r}")
            object.__setattr__(self, name, (float(value[0]), float(value[1])))
        if math.hypot(*self.stiffness_direction) == 0:
            raise ValueError("stiffness_direction must be a non-zero vector")
        low, high = self.stiffness_goal_range
        if not SMALLEST_STIFFNESS_GOAL <= low <= high <= 1e9:
            raise ValueError(
                f"stiffness_goal_range must satisfy {SMALLEST_STIFFNESS_GOAL:g} <= low <= high <= 1e9 N/m, "
                f"got {(low, high)!r}"
            )

    def replace(self, overrides: Mapping[str, Any]) -> TaskConfig:
        """A copy with fields replaced; an unknown key is an error, not ignored."""
        known = {f.name for f in dataclasses.fields(self)}
        unknown = set(overrides) - known
        if unknown:
            raise ValueError(f"unknown task option(s) {sorted(unknown)}; allowed: {sorted(known)}")
        return dataclasses.replace(self, **overrides)

    @property
    def has_load(self) -> bool:
        return self.load != "none"

    @property
    def has_stiffness_goal(self) -> bool:
        return self.stiffness_goal != "none"


def stiffness_direction(load: ArrayLike, default: Sequence[float]) -> np.ndarray:
    """The task's unit direction of the apex stiffness: the load's, else ``default``;
    for one load (2,) or a batch (..., 2)."""
    load = np.asarray(load, dtype=float)
    norm = np.hypot(load[..., 0], load[..., 1])
    if load.ndim == 1:  # one load (every env step of the single env): no masks
        return load / norm if norm > 0 else _unit(tuple(default)).copy()
    norm = norm[..., None]
    return np.where(norm > 0, load / np.where(norm > 0, norm, 1.0), _unit(tuple(default)))  # (a new array)


@functools.lru_cache(maxsize=64)
def _unit(direction: tuple[float, ...]) -> np.ndarray:
    e = np.asarray(direction, dtype=float)
    e = e / np.hypot(e[0], e[1])
    e.flags.writeable = False  # (shared by every call)
    return e


def log_stiffness_errors(apex_stiffness: ArrayLike, goal: ArrayLike) -> np.ndarray:
    """|ln(k / k_goal)| capped at ln 1000, also for k <= 0 and k = inf; broadcasts."""
    shape, (k, goal) = _rows((apex_stiffness, ()), (goal, ()))
    errors = np.empty(len(k))
    _capped_log_errors(k, goal, LOG_STIFFNESS_CAP, _SMALLEST_NORMAL, errors)
    return errors.reshape(shape)


def reward_terms(config: TaskConfig, apex: ArrayLike, target: ArrayLike, apex_stiffness: ArrayLike,
                 stiffness_goal: ArrayLike | None, action: ArrayLike, previous_action: ArrayLike
                 ) -> dict[str, np.ndarray]:
    """The named reward terms (module docstring) over a batch: positions (..., 2), stiffness
    and goal (...), actions (..., 2 n), broadcast together (numpy's rules; every term has
    the batch's shape, a numpy float for one truss); the one source of the reward of every
    env, computed for the whole batch in one compiled pass (``_reward_rows``, through
    ``_terms_of_rows`` as ``outcome_rows`` calls it)."""
    has_goal = stiffness_goal is not None
    width = np.shape(action)[-1:]
    shape, (apex, target, action, previous, *stiffness_and_goal) = _rows(
        (apex, (2,)), (target, (2,)), (action, width), (previous_action, width),
        *([(apex_stiffness, ()), (stiffness_goal, ())] if has_goal else []))
    stiffness, goal = stiffness_and_goal if has_goal else (np.empty(0), None)
    terms = _terms_of_rows(config, apex, target, stiffness, goal, action, previous)
    return {name: value.reshape(shape)[()] for name, value in terms.items()}


def is_success(config: TaskConfig, apex: ArrayLike, target: ArrayLike, apex_stiffness: ArrayLike,
               stiffness_goal: ArrayLike | None) -> np.ndarray:
    """Within ``success_distance`` of the target (and ``success_stiffness_ratio`` of the
    goal, with one), over a batch (broadcast as ``reward_terms``; a numpy bool for one)."""
    has_goal = stiffness_goal is not None
    shape, (apex, target, *stiffness_and_goal) = _rows(
        (apex, (2,)), (target, (2,)), *([(apex_stiffness, ()), (stiffness_goal, ())] if has_goal else []))
    stiffness, goal = stiffness_and_goal if has_goal else (np.empty(0), None)
    return _success_of_rows(config, apex, target, stiffness, goal).reshape(shape)[()]


def outcome_rows(config: TaskConfig, apex: np.ndarray, target: np.ndarray, apex_stiffness: np.ndarray,
                 stiffness_goal: np.ndarray | None, action: np.ndarray | None, previous_action: np.ndarray | None,
                 ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """``reward_terms`` and ``is_success`` of M trusses given as rows, without the
    broadcasting: apex and target (M, 2), apex stiffness and goal (M,) (goal None without
    one), action and previous action (M, 2 n) float arrays; the actions None for the
    success alone (the terms are then an empty dict). Returns the terms, (M,) each, and
    the (M,) success, from the kernels the broadcasting functions run."""
    apex, target, apex_stiffness = (np.asarray(a, dtype=float) for a in (apex, target, apex_stiffness))
    has_goal, has_action = stiffness_goal is not None, action is not None
    if has_action != (previous_action is not None):
        raise ValueError("outcome_rows takes both actions or neither (the success alone)")
    if has_goal:
        stiffness_goal = np.asarray(stiffness_goal, dtype=float)
    if has_action:
        action, previous_action = np.asarray(action, dtype=float), np.asarray(previous_action, dtype=float)
    M = apex.shape[0] if apex.ndim else -1
    if (apex.shape != (M, 2) or target.shape != (M, 2) or apex_stiffness.shape != (M,)
            or (has_goal and stiffness_goal.shape != (M,))
            or (has_action and (action.ndim != 2 or action.shape[0] != M or previous_action.shape != action.shape))):
        raise ValueError(f"outcome_rows takes rows of M = {M} trusses: apex and target (M, 2), stiffness and goal "
                         f"(M,), actions (M, 2 n); got {apex.shape}, {target.shape}, {apex_stiffness.shape}, "
                         f"{None if stiffness_goal is None else stiffness_goal.shape}, "
                         f"{None if action is None else action.shape}, "
                         f"{None if previous_action is None else previous_action.shape}")
    success = _success_of_rows(config, apex, target, apex_stiffness, stiffness_goal)
    if not has_action:
        return {}, success
    return _terms_of_rows(config, apex, target, apex_stiffness, stiffness_goal, action, previous_action), success


def _terms_of_rows(config: TaskConfig, apex: np.ndarray, target: np.ndarray, stiffness: np.ndarray,
                   goal: np.ndarray | None, action: np.ndarray, previous: np.ndarray) -> dict[str, np.ndarray]:
    """The reward terms (M,) of rows checked as ``outcome_rows`` checks them (stiffness
    unread, and may be empty, without a goal): ``_reward_rows``' call."""
    has_goal = goal is not None
    position, stiffness_term, smoothness = np.empty((3, len(apex)))
    _reward_rows(apex, target, stiffness, goal if has_goal else stiffness, has_goal, action, previous,
                 config.position_weight, config.position_scale, config.stiffness_weight, config.smoothness_weight,
                 LOG_STIFFNESS_CAP, _SMALLEST_NORMAL, position, stiffness_term, smoothness)
    terms = {"position": position}
    if has_goal:
        terms["stiffness"] = stiffness_term
    terms["smoothness"] = smoothness
    return terms


def _success_of_rows(config: TaskConfig, apex: np.ndarray, target: np.ndarray, stiffness: np.ndarray,
                     goal: np.ndarray | None) -> np.ndarray:
    """``is_success`` (M,) of rows as ``_terms_of_rows`` takes them: ``_success_rows``' call."""
    has_goal = goal is not None
    success = np.empty(len(apex), dtype=bool)
    _success_rows(apex, target, stiffness, goal if has_goal else stiffness, has_goal, config.success_distance,
                  config.success_stiffness_ratio, success)
    return success


def _rows(*arrays: tuple[ArrayLike, tuple[int, ...]]) -> tuple[tuple[int, ...], list[np.ndarray]]:
    """``(array, row shape)`` pairs broadcast together by numpy's rules, each array to
    ``batch + row shape`` (a ValueError where they do not broadcast): the batch shape,
    and every array as writable, C-contiguous float rows over the flattened batch, (M,)
    or (M, *row shape), which the compiled kernels index without bounds checks."""
    arrays_ = [(np.asarray(a, dtype=float), row) for a, row in arrays]
    batches = [a.shape[:max(a.ndim - len(row), 0)] for a, row in arrays_]
    shape = batches[0] if all(batch == batches[0] for batch in batches) else np.broadcast_shapes(*batches)
    rows = []
    for a, row in arrays_:
        if a.shape != shape + row:
            a = np.broadcast_to(a, shape + row)  # (raises where the shapes do not broadcast)
        a = a.reshape((-1, *row))
        if not (a.flags.c_contiguous and a.flags.writeable):  # (one compiled variant for all)
            a = np.array(a, order="C")
        rows.append(a)
    return shape, rows


@njit(cache=True, error_model="numpy")
def _reward_rows(apex, target, stiffness, goal, has_goal, action, previous, position_weight, position_scale,
                 stiffness_weight, smoothness_weight, cap, smallest, position, stiffness_term, smoothness):
    """``reward_terms``' three terms of every row (the module docstring's formulas)."""
    n = action.shape[1]
    for m in range(apex.shape[0]):
        distance = math.hypot(apex[m, 0] - target[m, 0], apex[m, 1] - target[m, 1])
        position[m] = -position_weight * distance / position_scale
        if has_goal:
            stiffness_term[m] = -stiffness_weight * _capped_log_error(stiffness[m], goal[m], cap, smallest)
        total = 0.0
        for j in range(n):
            change = action[m, j] - previous[m, j]
            total += change * change
        smoothness[m] = -smoothness_weight * (total / n)


@njit(cache=True, error_model="numpy")
def _capped_log_error(k, goal, cap, smallest):
    """|ln(k / goal)| capped at ``cap``; k <= 0, inf or NaN costs the cap. For a finite
    goal > 0 the quotient is >= 0 or inf, and raised to the ``smallest`` normal float
    (whose log is beyond the cap, as log 0 was) its log never warns."""
    error = abs(math.log(max((k if k > 0 else 1.0) / goal, smallest)))
    return error if k > 0 and error < cap else cap


@njit(cache=True, error_model="numpy")
def _capped_log_errors(k, goal, cap, smallest, errors):
    for m in range(k.shape[0]):
        errors[m] = _capped_log_error(k[m], goal[m], cap, smallest)


@njit(cache=True, error_model="numpy")
def _success_rows(apex, target, stiffness, goal, has_goal, distance, ratio, success):
    """``is_success`` of every row: a NaN stiffness is no success."""
    for m in range(apex.shape[0]):
        close = math.hypot(apex[m, 0] - target[m, 0], apex[m, 1] - target[m, 1]) <= distance
        success[m] = close and (not has_goal or abs(stiffness[m] / goal[m] - 1.0) <= ratio)


class Task:
    """Schedules of one episode, drawn at ``reset`` from the env's random generator."""

    def __init__(self, config: TaskConfig, time_step: float,
                 guide: tuple[float, float] | None = None) -> None:
        """``guide``: the unit direction of the apex's guide, if it slides on one; targets
        then lie on the guide's line through the start (random: uniform on the segment of
        half-length ``target_radius``; moving: to and fro along it; fixed: the offset's
        component along the guide), where the apex can reach them."""
        self.config = config
        self.time_step = time_step
        self.guide = None if guide is None else np.array(guide, dtype=float) / math.hypot(*guide)
        self.start = np.zeros(2)
        self._phase = 0.0
        self._target = np.zeros(2)
        self._random_load = np.zeros(2)
        self._load_block: int | None = None  # the hold period _random_load was drawn for
        self._hold_steps = max(1, round(config.load_hold / time_step))
        self._rng: np.random.Generator | None = None
        self.stiffness_goal: float | None = None

    def reset(self, rng: np.random.Generator, apex_start: np.ndarray) -> None:
        config = self.config
        self._rng = rng
        self.start = np.array(apex_start, dtype=float)
        guide = self.guide
        if config.target == "fixed":
            offset = np.array(config.target_offset)
            self._target = self.start + (offset if guide is None else (offset @ guide) * guide)
        elif config.target == "random" and guide is not None:
            self._target = self.start + rng.uniform(-config.target_radius, config.target_radius) * guide
        elif config.target == "random":
            radius = config.target_radius * math.sqrt(rng.uniform())
            angle = rng.uniform(0, 2 * math.pi)
            self._target = self.start + radius * np.array([math.cos(angle), math.sin(angle)])
        else:
            self._phase = rng.uniform(0, 2 * math.pi)
        if config.stiffness_goal == "constant":
            self.stiffness_goal = config.stiffness_goal_value
        elif config.stiffness_goal == "random":
            low, high = config.stiffness_goal_range
            self.stiffness_goal = float(math.exp(rng.uniform(math.log(low), math.log(high))))
        else:
            self.stiffness_goal = None
        self._random_load = np.zeros(2)
        self._load_block = None

    @property
    def hold_steps(self) -> int:
        """Env steps each random load is held (``load_hold`` in steps): a new one is drawn
        at every step that is a multiple of it."""
        return self._hold_steps

    def target(self, step: int) -> np.ndarray:
        """Apex target (m) at env step ``step``."""
        if self.config.target != "moving":
            return self._target.copy()
        t = step * self.time_step
        angle = self._phase + 2 * math.pi * t / self.config.target_period
        offset = np.array(self.config.target_offset)
        if self.guide is not None:  # to and fro along the guide
            centre = self.start + (offset @ self.guide) * self.guide
            return centre + self.config.target_radius * math.cos(angle) * self.guide
        centre = self.start + offset
        return centre + self.config.target_radius * np.array([math.cos(angle), math.sin(angle)])

    def load(self, step: int) -> np.ndarray:
        """External force on the apex (N) held over env step ``step``.

        A random load is drawn once per hold period (``load_hold``): asked again for a
        step of the same period, as the env does at reset and at the first step, it
        returns the same force.
        """
        config = self.config
        if config.load == "constant":
            return np.array(config.load_force)
        if config.load == "step":
            on = step * self.time_step >= config.load_step_time
            return np.array(config.load_force) if on else np.zeros(2)
        if config.load == "random":
            block = step // self._hold_steps
            if block != self._load_block:  # a new hold period: uniform in the disk
                self._load_block = block
                # the radius's and the angle's uniform draws in one call (the same two
                # doubles, bit for bit, as rng.uniform() and rng.uniform(0, 2 pi))
                radius_draw, angle_draw = self._rng.random(2).tolist()
                magnitude = config.load_random_max * math.sqrt(radius_draw)
                angle = 2 * math.pi * angle_draw
                self._random_load = np.array([magnitude * math.cos(angle), magnitude * math.sin(angle)])
            return self._random_load.copy()
        return np.zeros(2)

    def stiffness_direction(self, load: np.ndarray) -> np.ndarray:
        """Unit direction e of the apex stiffness: the load's, else the configured one."""
        return stiffness_direction(load, self.config.stiffness_direction)

    def reward_terms(
        self, apex: np.ndarray, target: np.ndarray, apex_stiffness: float,
        action: np.ndarray, previous_action: np.ndarray,
    ) -> dict[str, float]:
        """This episode's named reward terms (``outcome_rows`` on this truss's row)."""
        return self.outcome(apex, target, apex_stiffness, action, previous_action)[0]

    def outcome(
        self, apex: np.ndarray, target: np.ndarray, apex_stiffness: float,
        action: np.ndarray, previous_action: np.ndarray,
    ) -> tuple[dict[str, float], bool]:
        """``reward_terms`` and ``is_success`` together, from one ``outcome_rows`` call
        (what an env step asks for)."""
        terms, success = outcome_rows(self.config, *self._truss_rows(apex, target, apex_stiffness),
                                      np.asarray(action, dtype=float)[None],
                                      np.asarray(previous_action, dtype=float)[None])
        return {name: float(value[0]) for name, value in terms.items()}, bool(success[0])

    def log_stiffness_error(self, apex_stiffness: float) -> float:
        """|ln(k / k_goal)|, capped at ln 1000 (also for k <= 0 and k = inf)."""
        return float(log_stiffness_errors(apex_stiffness, self.stiffness_goal))

    def is_success(self, apex: np.ndarray, target: np.ndarray, apex_stiffness: float) -> bool:
        return bool(outcome_rows(self.config, *self._truss_rows(apex, target, apex_stiffness), None, None)[1][0])

    def _truss_rows(self, apex: np.ndarray, target: np.ndarray, apex_stiffness: float) -> tuple:
        """``outcome_rows``' apex, target, stiffness and goal rows of this one truss."""
        goal = None if self.stiffness_goal is None else np.array([self.stiffness_goal], dtype=float)
        return (np.asarray(apex, dtype=float)[None], np.asarray(target, dtype=float)[None],
                np.array([apex_stiffness], dtype=float), goal)
