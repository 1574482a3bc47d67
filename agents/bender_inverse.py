"""A model-based inverse controller for the bending device: ``BenderInverseController(env)``.

It knows what the env's config says (the device, the pneumatic limits, the observation
layout) and reads the rest from the observation: never the simulator's state or
``info``. Whenever the target or the tip load it observes changes, it solves the model's
statics for the commands that hold the tip there: the device at rest under gravity and
that load (``apam_gym.model.bending.settled_device``), its tip on the target, over the
inner command and one outer side's (chamber 0, or chambers 1 and 2; the other vented),
as the paper's Fig. 14 drives the device; with ``angle_goal`` over all three commands
for the tip's position and angle, and with ``stiffness_goal`` over all three for its
position and its lateral stiffness (the model's, ``BendingWorld.tip_stiffness`` of the
settled shape: a world of the config's device held as the model, never stepped). Of the
two sides' solutions (scipy's bounded least squares from a few starts each, the side the
target lies toward first: chamber 0 bends the device toward -x) it keeps the one whose tip
lies nearest the target, and stops at the first within a micron; each solve tries the last
solution first (a new load on the same target is a small change of it).
The commands are then held; the chambers reach them in a few time constants.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from scipy.optimize import least_squares

from apam_gym.envs.bender_env import LOAD_SCALE, POSITION_SCALE, STIFFNESS_SCALE
from apam_gym.sim.bending_world import BendingWorld

__all__ = ["BenderInverseController"]

# the solves' starts: inner command (Pa) and the pressurised side's (fraction of its
# range); an inner command below about -45 kPa collapses the device (a flat residual)
_STARTS = ((-20e3, 0.5), (-5e3, 0.5), (5e3, 0.8))
_PRESSURE_SCALE = 1e4  # Pa: the least squares' unknowns in tens of kPa
# the stiffness residual: m per unit of ln(k / k_goal) (10 % of the goal ~ 1 mm of the tip)
_LOG_STIFFNESS_WEIGHT = 0.01


class BenderInverseController:
    """``predict(observation)`` as stable-baselines3's policies, for ``apam_gym/Bender-v0``."""

    def __init__(self, env: gym.Env) -> None:
        unwrapped = env.unwrapped
        self.config = config = unwrapped.config
        self.task = config.new_task()  # (the model's statics)
        # the stiffness model's kernel, with a stiffness goal (its state is never read)
        self._stiffness_model = BendingWorld(config.device, 1) if config.task.stiffness_goal else None
        self.tip_start = config.tip_start
        self.lower, self.upper = config.lower, config.upper
        self._key: tuple | None = None
        self._previous: tuple[tuple[int, ...], np.ndarray] | None = None
        self._action = np.zeros(3)
        self.residual = 0.0  # m: the last solve's tip distance from the target, in the model

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        observation = np.asarray(observation, dtype=float)
        if observation.ndim == 2:
            actions = [self.predict(row)[0] for row in observation]
            return np.array(actions), state
        tip = self.tip_start + observation[0:2] * POSITION_SCALE
        target = tip + observation[4:6] * POSITION_SCALE
        task = self.config.task
        end = len(observation) - 2 * task.stiffness_goal
        load = observation[end - 2:end] * LOAD_SCALE if task.load != "none" else np.zeros(2)
        target_angle = stiffness_goal = None
        if task.angle_goal:
            target_angle = observation[6] + observation[7]
        if task.stiffness_goal:
            stiffness_goal = STIFFNESS_SCALE * float(np.exp(observation[end]))
        key = (*np.round(target, 9), *np.round(load, 9), None if target_angle is None else round(target_angle, 9),
               None if stiffness_goal is None else round(stiffness_goal, 6))
        if key != self._key:
            self._key = key
            commands = self.commands_for(target, load, target_angle, stiffness_goal)
            self._action = self.config.actions_from_commands(commands)
        return self._action.astype(np.float32), state

    def commands_for(self, target: np.ndarray, load: np.ndarray, target_angle: float | None = None,
                     stiffness_goal: float | None = None) -> np.ndarray:
        """The commands ``(p_in, p_near, p_opposite)`` (Pa) whose settled tip under gravity
        and ``load`` lies on ``target`` (and at ``target_angle``, rad, if given; with the
        lateral stiffness ``stiffness_goal``, N/m, if given)."""
        best, best_cost = None, np.inf
        both = target_angle is not None or stiffness_goal is not None
        # chamber 0 bends the device toward -x, chambers 1 and 2 toward +x: the side the
        # target lies toward first (the other side's starts then mostly go untried)
        sides = ((1, 2),) if both else ((1,), (2,)) if target[0] < self.tip_start[0] else ((2,), (1,))
        candidates = []  # (free commands, first guess): the last solution's first
        if self._previous is not None and (len(self._previous[0]) == 3) == both:
            candidates.append(self._previous)
        for side in sides:
            for start in _STARTS:
                guess = self.lower.copy()
                guess[0] = np.clip(start[0], self.lower[0], self.upper[0])
                for k in side:
                    guess[k] = self.lower[k] + start[1] * (self.upper[k] - self.lower[k])
                candidates.append(((0, *side), guess))
        best_free = ()
        for free, guess in candidates:
            cost, commands = self._solve(list(free), guess, target, load, target_angle, stiffness_goal)
            if cost < best_cost:
                best_cost, best, best_free = cost, commands, tuple(free)
            if best_cost < 1e-12:  # (within a micron: no other start will do better)
                break
        if stiffness_goal is not None and best_cost >= 1e-12:
            # continuation: from the position's own solution (one side, the other vented),
            # toward the stiffness by the antagonist (the three commands' least squares
            # alone can stall at a local minimum a millimetre off)
            # (the position's solve passes over the last solution: it is of all three)
            position = self.commands_for(target, load)
            cost, commands = self._solve([0, 1, 2], position, target, load, target_angle, stiffness_goal)
            if cost < best_cost:
                best_cost, best, best_free = cost, commands, (0, 1, 2)
        # the next solve (a new load on the same target, mostly) starts here
        self._previous = (best_free, best.copy())
        self.residual = float(np.sqrt(2 * best_cost))
        return best

    def _solve(self, free: list[int], guess: np.ndarray, target: np.ndarray, load: np.ndarray,
               target_angle: float | None, stiffness_goal: float | None) -> tuple[float, np.ndarray]:
        """One bounded least-squares run over the ``free`` commands from ``guess`` (Pa):
        its cost (half the squared residual, m^2) and its commands."""
        residual = self._residual(free, target, load, target_angle, stiffness_goal)
        result = least_squares(residual, guess[free] / _PRESSURE_SCALE,
                               bounds=(self.lower[free] / _PRESSURE_SCALE, self.upper[free] / _PRESSURE_SCALE),
                               diff_step=1e-4, xtol=1e-10, ftol=1e-12, gtol=1e-12, max_nfev=60)
        commands = np.zeros(3)
        commands[free] = result.x * _PRESSURE_SCALE
        return float(result.cost), commands

    def _residual(self, free: list[int], target: np.ndarray, load: np.ndarray, target_angle: float | None,
                  stiffness_goal: float | None = None):
        """The tip's error (m; the angle's at 1 deg ~ 0.17 mm) as a function of the ``free``
        commands (tens of kPa), the others vented: one least-squares run's. Each statics
        solve of a run starts from the run's last (a fifth of a cold one); each run starts
        cold, on the cells' own shapes (a device under gravity can rest in more than one
        shape: a history across runs and solves led the least squares astray)."""
        commands, last = np.zeros(3), [None]

        def residual(u: np.ndarray) -> np.ndarray:
            commands[free] = u * _PRESSURE_SCALE
            last[0] = poses = self.task.settled_poses(commands, load, start=last[0])
            x, y, theta = poses[-1]
            error = [x - target[0], y - target[1]]
            if target_angle is not None:
                error.append((theta - target_angle) * 0.01)
            if stiffness_goal is not None:
                k = self._stiffness_model.tip_stiffness(poses=poses, pressures=commands[[0, 1, 2, 2]],
                                                        tip_loads=load)[0]
                error.append(_LOG_STIFFNESS_WEIGHT * np.log(max(k, 1e-3) / stiffness_goal))
            return np.array(error)

        return residual
