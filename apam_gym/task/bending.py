"""The bending device's task: a tip target the device can reach, random tip loads, and the
reward they define.

Targets are reachable by construction: a random target is the tip of the device at rest,
under gravity and without load (``model.bending.settled_device``), at random commands as
the paper's Fig. 14 drives the device: the inner chamber uniform in
``target_inner_range`` outside ``(-target_inner_gap, target_inner_gap)``, one outer side
(chamber 0, or chambers 1 and 2) uniform over its range, the other vented. (Commands
uniform over the whole box mostly give a straight device: an inner chamber below about
-45 kPa collapses it onto its disk stack, one above the outer pressures inflates it taut;
near 0 Pa inside the cells sit at L_crit, where the bend changes sign and the bending
stiffness vanishes: a kPa there swings the tip by centimetres, and a 0.03 N load by as
much.) A fixed target is the tip at ``target_command``. The loads and the position and
smoothness terms are the truss task's (``task.tracking``: one source of the schedules and
the reward arithmetic); the angle term and its success threshold are this task's, for
``angle_goal=True``.

With ``stiffness_goal=True`` the target also carries a stiffness: the tip's lateral
stiffness (N/m, along the clamp's +x side) of the device at rest at the target's commands,
which the env computes with the simulator's model (``BendingWorld.tip_stiffness``) and
hands to the task (``stiffness_goal_value``); such targets draw the opposite side too, below
the driving one (co-contraction: at one tip position the device spans a range of
stiffnesses), so a goal is reachable by construction. The stiffness term is the truss
task's (``-stiffness_weight * min(|ln(k / k_goal)|, ln 1000)``) and so is its success
threshold (``success_stiffness_ratio``).

Reward per step, a sum of named terms (returned in ``info["reward_terms"]``):

    position   = -position_weight   * |tip - target| / position_scale
    angle      = -angle_weight      * |wrap(theta_tip - theta_target)| / angle_scale   (angle goal)
    stiffness  = -stiffness_weight  * min(|ln(k_tip / k_goal)|, ln 1000)              (stiffness goal)
    smoothness = -smoothness_weight * mean((action - previous_action)^2)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from apam_gym.model.bending import BendingCell, planar_chambers, settled_device
from apam_gym.task.tracking import LOADS, Task, TaskConfig, outcome_rows

__all__ = ["BenderTask", "BenderTaskConfig", "wrap_angle"]

BENDER_TARGETS = ("random", "fixed")


@dataclass(frozen=True)
class BenderTaskConfig:
    """Targets, loads, reward weights and success thresholds of the bending device.

    | field                | meaning                                                        | default              |
    |----------------------|----------------------------------------------------------------|----------------------|
    | `target`             | `random` (per episode, reachable) or `fixed`                   | `random`             |
    | `target_command`     | fixed target: the commands `(p_in, p_near, p_opposite)` (Pa)   | (-10e3, 0.0, 12e3)   |
    |                      | whose settled tip (gravity, no load) is the target             |                      |
    | `target_inner_range` | random targets: the inner command's range (Pa)                 | (-40e3, 10e3)        |
    | `target_inner_gap`   | random targets: no inner command within this of 0 Pa (Pa)      | 3e3                  |
    | `angle_goal`         | also track the tip's angle                                     | False                |
    | `load`               | `none`, `constant`, `step` or `random` force on the tip        | `random`             |
    | `load_force`         | constant and step load (N)                                     | (0.0, -0.05)         |
    | `load_step_time`     | step load: time it switches on (s)                             | 1.0                  |
    | `load_random_max`    | random load: radius of its disk (N), 0 to 10                   | 0.05                 |
    | `load_hold`          | random load: time each draw is held (s)                        | 1.0                  |
    | `position_scale`     | tip error that costs `position_weight` per step (m)            | 0.01                 |
    | `position_weight`    | weight of the position term                                    | 1.0                  |
    | `angle_scale`        | angle error that costs `angle_weight` per step (rad)           | 0.1                  |
    | `angle_weight`       | weight of the angle term (with `angle_goal`)                   | 0.5                  |
    | `smoothness_weight`  | weight of the action-smoothness term                           | 0.05                 |
    | `success_distance`   | `is_success` tip distance (m)                                  | 0.002                |
    | `success_angle`      | `is_success` angle error (deg, with `angle_goal`)              | 2.0                  |
    | `stiffness_goal`     | a goal for the tip's lateral stiffness (module docstring)      | False                |
    | `stiffness_weight`   | weight of the stiffness term (with `stiffness_goal`)           | 0.5                  |
    | `success_stiffness_ratio` | `is_success` relative stiffness error (with the goal)     | 0.1                  |
    """

    target: str = "random"
    target_command: tuple[float, float, float] = (-10e3, 0.0, 12e3)
    target_inner_range: tuple[float, float] = (-40e3, 10e3)
    target_inner_gap: float = 3e3
    angle_goal: bool = False
    load: str = "random"
    load_force: tuple[float, float] = (0.0, -0.05)
    load_step_time: float = 1.0
    load_random_max: float = 0.05
    load_hold: float = 1.0
    position_scale: float = 0.01
    position_weight: float = 1.0
    angle_scale: float = 0.1
    angle_weight: float = 0.5
    smoothness_weight: float = 0.05
    success_distance: float = 0.002
    success_angle: float = 2.0
    stiffness_goal: bool = False
    stiffness_weight: float = 0.5
    success_stiffness_ratio: float = 0.1

    def __post_init__(self) -> None:
        if self.target not in BENDER_TARGETS:
            raise ValueError(f"target must be one of {list(BENDER_TARGETS)}, got {self.target!r}")
        if self.load not in LOADS:
            raise ValueError(f"load must be one of {list(LOADS)}, got {self.load!r}")
        for name in ("angle_goal", "stiffness_goal"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
        for name, low, high in (("load_random_max", 0.0, 10.0), ("target_inner_gap", 0.0, 1e5),
                                ("angle_scale", 1e-6, 10.0), ("angle_weight", 0.0, 1e6),
                                ("success_angle", 0.0, 180.0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                    math.isfinite(value) and low <= value <= high):
                raise ValueError(f"{name} must be a finite number in [{low}, {high}], got {value!r}")
        command = self.target_command
        if len(command) != 3 or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                        and math.isfinite(v) for v in command):
            raise ValueError(f"target_command must be three finite pressures (Pa), got {command!r}")
        object.__setattr__(self, "target_command", tuple(float(v) for v in command))
        low, high = self.target_inner_range if len(self.target_inner_range) == 2 else (math.nan, math.nan)
        if not (isinstance(low, (int, float)) and isinstance(high, (int, float)) and -101325.0 <= low <= high):
            raise ValueError(f"target_inner_range must be a pair -101325 <= low <= high (Pa), got "
                             f"{self.target_inner_range!r}")
        object.__setattr__(self, "target_inner_range", (float(low), float(high)))
        self.tracking  # noqa: B018  (checks the fields it shares with the truss task, naming them)

    @property
    def tracking(self) -> TaskConfig:
        """The truss task's config for the loads and the position and smoothness terms."""
        return TaskConfig(target="fixed", load=self.load, load_force=self.load_force,
                          load_step_time=self.load_step_time, load_random_max=self.load_random_max,
                          load_hold=self.load_hold, stiffness_goal="constant" if self.stiffness_goal else "none",
                          stiffness_weight=self.stiffness_weight,
                          success_stiffness_ratio=self.success_stiffness_ratio, position_scale=self.position_scale,
                          position_weight=self.position_weight, smoothness_weight=self.smoothness_weight,
                          success_distance=self.success_distance)

    def replace(self, overrides: Mapping[str, Any]) -> BenderTaskConfig:
        """A copy with fields replaced; an unknown key is an error, not ignored."""
        known = {f.name for f in dataclasses.fields(self)}
        unknown = set(overrides) - known
        if unknown:
            raise ValueError(f"unknown task option(s) {sorted(unknown)}; allowed: {sorted(known)}")
        return dataclasses.replace(self, **overrides)


def wrap_angle(angle):
    """``angle`` (rad) wrapped into [-pi, pi)."""
    return (np.asarray(angle, dtype=float) + math.pi) % (2 * math.pi) - math.pi


class BenderTask:
    """One episode's target and loads of a bending device, drawn at ``reset``: ``cell`` and
    ``cells`` the device's, ``masses`` (kg) its disks' above the base, ``gravity`` (m/s^2 or
    None), ``lower`` and ``upper`` the commands' ranges ``(p_in, p_near, p_opposite)`` (Pa),
    ``time_step`` (s) the env's."""

    def __init__(self, config: BenderTaskConfig, cell: BendingCell, cells: int, masses: np.ndarray,
                 gravity, lower: np.ndarray, upper: np.ndarray, time_step: float) -> None:
        self.config = config
        self._statics = dict(cell=cell, cells=cells, masses=np.asarray(masses, dtype=float), gravity=gravity)
        self.lower, self.upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
        self._tracking_config = config.tracking  # (built and checked once: outcome runs every step)
        self._tracking = Task(self._tracking_config, time_step)
        self.target = np.zeros(2)
        self.target_angle = 0.0
        self.target_command = np.array(config.target_command)
        self.target_poses = np.zeros((cells + 1, 3))
        # the tip's lateral stiffness goal (N/m), set by the env from the target's poses
        # (``stiffness_goal=True``; the simulator's model holds the stiffness)
        self.stiffness_goal_value = math.nan

    def settled_poses(self, command, tip_load=None, start: np.ndarray | None = None) -> np.ndarray:
        """(cells + 1, 3) the disks' poses (m, rad) of the device at rest at ``command``
        ``(p_in, p_near, p_opposite)`` (Pa), under gravity and ``tip_load`` (N); ``start``
        the poses of a nearby state to begin the solve from (``settled_device``)."""
        p_in, near, opposite = np.asarray(command, dtype=float)
        s = self._statics
        return settled_device(s["cell"], s["cells"], p_in, planar_chambers(near, opposite), masses=s["masses"],
                              gravity=s["gravity"], tip_load=tip_load, start=start)

    def settled_tip(self, command, tip_load=None) -> np.ndarray:
        """The tip's ``(x, y, theta)`` (m, rad) of ``settled_poses``."""
        return self.settled_poses(command, tip_load)[-1]

    def reset(self, rng: np.random.Generator, tip_start: np.ndarray) -> None:
        if self.config.target == "random":
            low, high = np.clip(self.config.target_inner_range, self.lower[0], self.upper[0])
            side = 1 + int(rng.integers(2))  # chamber 0 or the opposite pair
            self.target_command = np.zeros(3)
            gap = self.config.target_inner_gap
            # uniform over [low, high] less (-gap, gap): a draw over the kept length, mapped
            cut_low, cut_high = min(max(-gap, low), high), max(min(gap, high), low)
            draw = rng.uniform(low, high - (cut_high - cut_low))
            self.target_command[0] = draw if draw < cut_low else draw + (cut_high - cut_low)
            self.target_command[side] = rng.uniform(self.lower[side], self.upper[side])
            if self.config.stiffness_goal:  # the antagonist below the driving side
                other = 3 - side
                self.target_command[other] = rng.uniform(self.lower[other],
                                                         max(self.target_command[side], self.lower[other]))
        else:
            self.target_command = np.clip(np.array(self.config.target_command), self.lower, self.upper)
        self.target_poses = self.settled_poses(self.target_command)
        x, y, theta = self.target_poses[-1]
        self.target, self.target_angle = np.array([x, y]), float(theta)
        self.stiffness_goal_value = math.nan
        self._tracking.reset(rng, np.asarray(tip_start, dtype=float))

    def load(self, step: int) -> np.ndarray:
        """The tip load (N) held over env step ``step`` (the truss task's schedules)."""
        return self._tracking.load(step)

    def outcome(self, tip: np.ndarray, tip_angle: float, action: np.ndarray, previous_action: np.ndarray,
                tip_stiffness: float = math.nan) -> tuple[dict[str, float], bool]:
        """The named reward terms and ``is_success`` (module docstring) of one step; the
        tip's lateral stiffness (N/m) ``tip_stiffness`` with a stiffness goal."""
        config = self.config
        goal = None
        if config.stiffness_goal:
            if not math.isfinite(self.stiffness_goal_value):
                raise ValueError("a stiffness goal needs stiffness_goal_value, the env's, set after reset")
            goal = np.array([self.stiffness_goal_value])
        terms, success = outcome_rows(self._tracking_config, np.asarray(tip, dtype=float)[None],
                                      self.target[None], np.array([float(tip_stiffness)]), goal,
                                      np.asarray(action, dtype=float)[None],
                                      np.asarray(previous_action, dtype=float)[None])
        result = {"position": float(terms["position"][0])}
        if config.stiffness_goal:
            result["stiffness"] = float(terms["stiffness"][0])
        success = bool(success[0])
        if config.angle_goal:
            error = abs(float(wrap_angle(tip_angle - self.target_angle)))
            result["angle"] = -config.angle_weight * error / config.angle_scale
            success = success and math.degrees(error) <= config.success_angle
        result["smoothness"] = float(terms["smoothness"][0])
        return result, success
