"""The flat observation of every env, built in one compiled pass.

The single env (``ApamEnv``), its goal mode and the vector env all take their observation
from ``flat_observations``: one row per truss, in the order of the env docstring's table,

    (apex - apex_start) / POSITION_SCALE, apex_velocity / VELOCITY_SCALE,
    (target - apex) / POSITION_SCALE, the chambers' pressures as actions,
    the lengths mapped onto [-1, 1] between their limits,
    [load / LOAD_SCALE], [ln(goal / STIFFNESS_SCALE), ln(clip(k_apex) / goal)]

(the load row with a load, the last two with a stiffness goal). An env step builds one,
so the rows are written by a numba kernel rather than by some twenty numpy calls on
arrays of two to ten entries, each of which costs more than its arithmetic. (Its
logarithms are the C library's, which numpy's vectorised log on an AVX-512 machine can
differ from in the last bit.) The kernel calls ``pneumatics.chamber_action``, so its
cache is dropped when pneumatics.py changes (``apam_gym.compiled_cache``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from apam_gym.model.pneumatics import Pneumatics, chamber_action
from apam_gym.task.tracking import LOG_STIFFNESS_CAP, STIFFNESS_CEILING, STIFFNESS_FLOOR, TaskConfig

__all__ = ["LOAD_SCALE", "POSITION_SCALE", "STIFFNESS_SCALE", "TARGET_COLUMNS", "VELOCITY_SCALE",
           "flat_observations", "goal_observations", "goal_reward", "goal_reward_terms"]

POSITION_SCALE = 0.05  # m
VELOCITY_SCALE = 0.5  # m/s
LOAD_SCALE = 10.0  # N
STIFFNESS_SCALE = 300.0  # N/m
# the columns of the target row, which the goal mode's observation leaves out
TARGET_COLUMNS = slice(4, 6)


def flat_observations(pneumatics: Pneumatics, apex: np.ndarray, apex_start: np.ndarray,
                      apex_velocity: np.ndarray, target: np.ndarray, pressures: np.ndarray,
                      lengths: np.ndarray, min_lengths: np.ndarray, max_lengths: np.ndarray,
                      load: np.ndarray | None, stiffness_goal: np.ndarray | None,
                      apex_stiffness: np.ndarray) -> np.ndarray:
    """``(M, 6 + 3 n [+ 2] [+ 2])`` observations of M trusses (the module docstring): apex,
    apex_start, apex_velocity, target and load ``(M, 2)``, pressures ``(M, n, 2)`` within the
    chamber limits, lengths ``(M, n)`` within their limits ``(n,)`` (every truss's) or ``(M, n)``
    (a row per truss: drawn robots'), stiffness_goal and apex_stiffness ``(M,)``; ``load``
    None without loads, ``stiffness_goal`` None without a goal."""
    M, n = lengths.shape
    if min_lengths.ndim == 1:  # (a view: no copy)
        min_lengths, max_lengths = min_lengths[None], max_lengths[None]
    width = 6 + 3 * n + (load is not None) * 2 + (stiffness_goal is not None) * 2
    out = np.empty((M, width))
    _write_observations(out, apex, apex_start, apex_velocity, target, pressures, pneumatics.lower,
                        pneumatics.upper, lengths, min_lengths, max_lengths,
                        apex if load is None else load, load is not None,
                        apex_stiffness if stiffness_goal is None else stiffness_goal, stiffness_goal is not None,
                        apex_stiffness, POSITION_SCALE, VELOCITY_SCALE, LOAD_SCALE, STIFFNESS_SCALE, STIFFNESS_FLOOR,
                        STIFFNESS_CEILING)
    return out


@njit(cache=True, error_model="numpy")
def _write_observations(out, apex, apex_start, apex_velocity, target, pressures, lower, upper, lengths,
                        min_lengths, max_lengths, load, has_load, goal, has_goal, apex_stiffness, position_scale,
                        velocity_scale, load_scale, stiffness_scale, floor, ceiling):
    """``flat_observations``' rows into ``out``. The pressures' row is
    ``Pneumatics.action_from_command``'s, chamber by chamber (``chamber_action``)."""
    n = lengths.shape[1]
    shared = min_lengths.shape[0] == 1  # one row of limits for every truss
    for k in range(out.shape[0]):
        row = 0 if shared else k
        for c in range(2):
            out[k, c] = (apex[k, c] - apex_start[k, c]) / position_scale
            out[k, 2 + c] = apex_velocity[k, c] / velocity_scale
            out[k, 4 + c] = (target[k, c] - apex[k, c]) / position_scale
        for i in range(n):
            for c in range(2):
                out[k, 6 + 2 * i + c] = chamber_action(pressures[k, i, c], lower[i, c], upper[i, c])
            low = min_lengths[row, i]
            out[k, 6 + 2 * n + i] = 2 * (lengths[k, i] - low) / (max_lengths[row, i] - low) - 1
        column = 6 + 3 * n
        if has_load:
            out[k, column] = load[k, 0] / load_scale
            out[k, column + 1] = load[k, 1] / load_scale
            column += 2
        if has_goal:
            clipped = min(max(apex_stiffness[k], floor), ceiling)
            out[k, column] = math.log(goal[k] / stiffness_scale)
            out[k, column + 1] = math.log(clipped / goal[k])


def goal_observations(flat: np.ndarray, apex: np.ndarray, target: np.ndarray, k_apex: np.ndarray,
                      goals: np.ndarray | None) -> dict[str, np.ndarray]:
    """The goal mode's Dict observation of every truss (for HER), from its ``flat`` rows
    (N, d): ``observation`` (the flat rows without the target row), ``achieved_goal``
    (apex / POSITION_SCALE, and ln(clip(k_apex) / STIFFNESS_SCALE) with a goal) and
    ``desired_goal`` (target / POSITION_SCALE, and ln(goal / STIFFNESS_SCALE))."""
    achieved, desired = [apex / POSITION_SCALE], [target / POSITION_SCALE]
    if goals is not None:  # (math.log: the C library's, as the flat rows' kernel takes it)
        achieved.append([[math.log(min(max(k, STIFFNESS_FLOOR), STIFFNESS_CEILING) / STIFFNESS_SCALE)]
                         for k in np.asarray(k_apex, dtype=float).tolist()])
        desired.append([[math.log(goal / STIFFNESS_SCALE)] for goal in np.asarray(goals, dtype=float).tolist()])
    return {
        "observation": np.concatenate((flat[:, :TARGET_COLUMNS.start], flat[:, TARGET_COLUMNS.stop:]), axis=1),
        "achieved_goal": np.concatenate(achieved, axis=1),
        "desired_goal": np.concatenate(desired, axis=1),
    }


def goal_reward_terms(config: TaskConfig, achieved_goal, desired_goal) -> dict[str, np.ndarray]:
    """The goal mode's position (and stiffness) reward terms from the goals alone,
    vectorised over any leading axes (HER relabels goals with them)."""
    achieved = np.asarray(achieved_goal, dtype=float)
    desired = np.asarray(desired_goal, dtype=float)
    error = np.linalg.norm(achieved[..., :2] - desired[..., :2], axis=-1) * POSITION_SCALE
    terms = {"position": -config.position_weight * error / config.position_scale}
    if config.has_stiffness_goal:
        log_error = np.minimum(np.abs(achieved[..., 2] - desired[..., 2]), LOG_STIFFNESS_CAP)
        terms["stiffness"] = -config.stiffness_weight * log_error
    return terms


def goal_reward(config: TaskConfig, achieved_goal, desired_goal, smoothness) -> np.ndarray:
    """The goal mode's reward for any goals: ``goal_reward_terms`` plus the smoothness
    term, which does not depend on the goal."""
    terms = goal_reward_terms(config, achieved_goal, desired_goal)
    reward = terms["position"]
    if "stiffness" in terms:
        reward = reward + terms["stiffness"]
    return reward + smoothness
