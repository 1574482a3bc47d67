"""A model-based inverse controller for the APAM trusses: ``InverseController(env)``.

It knows what ``env.unwrapped.model`` says (the scene, the member models, the pneumatic
limits and time constants, the task's observation layout) and reads the rest from the
observation: never the simulator's state or ``info``. Each action:

1. decodes the apex, its target, the chamber pressures, the load and the stiffness goal
   from the observation;
2. the model inverse at the aim point (the target, moved by the integral term) under the
   observed load less a feedback force: ``apam_gym.task.feasibility.inverse_pressures``, i.e.
   inverse kinematics, inverse statics (the member tensions under gravity and that load),
   the apex stiffness range the chamber limits allow, the goal (scaled by the stiffness
   integral) projected into it, the member stiffnesses that give it, and each APAM's
   pressures for its length, tension and stiffness. An aim or a force the model cannot
   meet (a length beyond a limit, a tension the chambers cannot give) is pulled back
   along the line to the bare target onto the last point it can (bisection), and the
   integrals with it (back-calculation anti-windup);
3. the command that brings each first-order chamber to its pressure within one env step
   (``c = (p - p_now e^(-dt/tau)) / (1 - e^(-dt/tau))``), clipped to the limits;
4. feedback for what the model gets wrong, from the apex error ``e`` and velocity ``v``
   in the observation: an integral on ``e`` that moves the aim point (model mismatch of
   the geometry: a length error), a force ``m w^2 e - 2 zeta m w v + integral`` on the
   apex (the apex mass m, a closed-loop bandwidth w and damping ratio zeta: it acts
   through the tensions, so it keeps its authority where the apex is soft along the
   error, as on a guide whose stiffness goal lies across it), and an integral on the
   observed log stiffness error ``ln(k_apex / k_goal)``; the integrals hold while a
   command is clipped (anti-windup) and are bounded, and the stiffness integral only
   unwinds while the goal it corrects lies beyond the achievable range. The feedback
   force changes the commanded pressures, not the passive apex stiffness the env
   measures.

Where the request cannot be met it keeps the position before the stiffness and says so:
``projected`` (the goal as the stiffness integral corrected it was moved onto the end
of the achievable range, or lay between the ranges of the tripod's tension states, or
the aim was pulled back; a command clipped by the lag compensation is not reported) and
``reason`` (the target itself is out of the model's reach) after each ``predict``.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from apam_gym.envs.observation import LOAD_SCALE, POSITION_SCALE, STIFFNESS_SCALE, VELOCITY_SCALE
from apam_gym.task.feasibility import Truss, inverse_pressures
from apam_gym.task.tracking import stiffness_direction

__all__ = ["InverseController"]

# Feedback gains, tuned on 20 seeded Triangle-v0 episodes (final error in mm, median and
# max: nominal / +20 % / -20 % mismatch), and Single-v0's nominal success:
#   aim integral 2/s alone: 0.27, 0.72 / 2.2, 3.6 / 3.7, 101; Single 80 %
#   aim integral 6/s with velocity feedback on the aim (0.04 s): 0.34, 0.72 / 0.88, 2.0 /
#     1.8, 100; Single 60 % (its guided apex is soft along its guide when the goal lies
#     across it: 0.6 N/m for a 52 N/m goal, so a moved aim barely changes the pressures)
#   aim integral 6/s, feedback force at 12 rad/s, zeta 0.7, integral time 0.4 s: 0.11,
#     0.26 / 0.62, 1.2 / 0.68, 6.7; Single 90 %
#   the same without the force's integral: -20 % max 98; without the aim integral: +20 %
#     median 8.2.
# The stiffness integral (STIFFNESS_GAIN, 1/s, on ln(k_apex / k_goal)) took the median
# stiffness-goal error under +20 % / -20 % mismatch from 17 % / 62 % to 4 % / 12 % (gain 5).
INTEGRAL_GAIN = 6.0  # 1/s
BANDWIDTH = 12.0  # rad/s
DAMPING_RATIO = 0.7
FORCE_INTEGRAL_TIME = 0.4  # s
STIFFNESS_GAIN = 5.0  # 1/s
INTEGRAL_LIMIT = 0.05  # m: the largest aim correction
FORCE_INTEGRAL_LIMIT = 10.0  # N: the largest integral force
STIFFNESS_LIMIT = math.log(2.0)  # the largest goal correction, a factor of 2 either way
# Per step, the observed log stiffness error is clipped to +-1 before it is integrated:
# the observation floors and ceils k_apex at 1e-3 and 1e12 N/m (mechanisms and constraints
# holding the apex), which must not throw the integral to its bound in one step.
_LOG_ERROR_CLIP = 1.0
_BACKOFF_STEPS = 8  # bisections onto the part of the line to the bare target the model can meet


class InverseController:
    """Model-based inverse statics and stiffness allocation, with lag compensation and
    integral feedback; SB3's ``predict`` signature (see the module docstring)."""

    def __init__(self, env: gym.Env, *, integral_gain: float = INTEGRAL_GAIN, bandwidth: float = BANDWIDTH,
                 damping_ratio: float = DAMPING_RATIO, force_integral_time: float = FORCE_INTEGRAL_TIME,
                 stiffness_gain: float = STIFFNESS_GAIN, lag_compensation: bool = True) -> None:
        model = env.unwrapped.model
        scene = model.scene
        self.model = model
        self.truss = Truss.from_scene(scene, model.members)
        self.pneumatics = model.pneumatics
        self.task = model.task
        self.start = np.array(scene.nodes[scene.apex].position, dtype=float)
        self.time_step = scene.time_step
        n = len(scene.apams)
        self._pressure_rows = slice(6, 6 + 2 * n)
        after = 6 + 3 * n
        self._load_rows = slice(after, after + 2) if self.task.has_load else None
        after += 2 * self.task.has_load
        self._goal_row = after if self.task.has_stiffness_goal else None
        tau = np.asarray(self.pneumatics.time_constant, dtype=float) * np.ones((n, 2))
        with np.errstate(divide="ignore", over="ignore"):
            self._decay = np.where(tau > 0, np.exp(-self.time_step / np.where(tau > 0, tau, 1.0)), 0.0)
        if not lag_compensation:
            self._decay = np.zeros_like(self._decay)
        for name, value in (("integral_gain", integral_gain), ("bandwidth", bandwidth),
                            ("damping_ratio", damping_ratio), ("force_integral_time", force_integral_time),
                            ("stiffness_gain", stiffness_gain)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        self.integral_gain = float(integral_gain)
        self.stiffness_gain = float(stiffness_gain)
        mass = scene.nodes[scene.apex].mass
        self.force_gain = mass * bandwidth**2  # N/m
        self.force_damping = 2.0 * damping_ratio * mass * bandwidth  # N s/m
        self.force_integral_gain = self.force_gain / force_integral_time if force_integral_time > 0 else 0.0
        self._integral = np.zeros(2)  # the aim correction (m)
        self._force_integral = np.zeros(2)  # N
        self._log_goal_correction = 0.0
        self.projected = False
        self.reason: str | None = None

    # -- SB3's policy interface ------------------------------------------------------
    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        if episode_start is not None and np.any(episode_start):
            self._integral = np.zeros(2)
            self._force_integral = np.zeros(2)
            self._log_goal_correction = 0.0
        observation = np.asarray(observation, dtype=float)
        apex = self.start + POSITION_SCALE * observation[0:2]
        velocity = VELOCITY_SCALE * observation[2:4]
        target = apex + POSITION_SCALE * observation[4:6]
        error = target - apex
        pressures = self.pneumatics.command_from_action(observation[self._pressure_rows])
        load = np.zeros(2) if self._load_rows is None else LOAD_SCALE * observation[self._load_rows]
        goal = log_error = None
        if self._goal_row is not None:
            goal = STIFFNESS_SCALE * math.exp(observation[self._goal_row] + self._log_goal_correction)
            log_error = float(np.clip(observation[self._goal_row + 1], -_LOG_ERROR_CLIP, _LOG_ERROR_CLIP))
        aim_offset = self._integral
        push = self.force_gain * error - self.force_damping * velocity + self._force_integral
        direction = stiffness_direction(load, self.task.stiffness_direction)  # the env's: the observed load's
        desired = self.pressures_for(target + aim_offset, load - push, goal, direction)
        if self.reason is not None:  # beyond what the model can meet: back off toward the bare target
            desired, met = self._met(target, aim_offset, load, push, goal, direction)
            self._integral *= met
            self._force_integral *= met
        command = (desired - pressures * self._decay) / (1.0 - self._decay)
        clipped = self.pneumatics.clip(command)
        saturated = bool(np.any(np.abs(clipped - command) > 1e-9 * (self.pneumatics.upper - self.pneumatics.lower)))
        if not saturated and self.reason is None:  # anti-windup: integrate only when unconstrained
            self._integral = _bounded(self._integral + self.integral_gain * self.time_step * error, INTEGRAL_LIMIT)
            self._force_integral = _bounded(self._force_integral + self.force_integral_gain * self.time_step * error,
                                            FORCE_INTEGRAL_LIMIT)
            if log_error is not None:
                corrected = min(max(self._log_goal_correction - self.stiffness_gain * self.time_step * log_error,
                                    -STIFFNESS_LIMIT), STIFFNESS_LIMIT)
                # a goal moved onto the achievable range's end: only unwind (toward the
                # env's goal), or a correction that overshot the range would stay there
                if not self.projected or abs(corrected) < abs(self._log_goal_correction):
                    self._log_goal_correction = corrected
        return self.pneumatics.action_from_command(clipped).astype(np.float32), state

    def _met(self, target: np.ndarray, aim_offset: np.ndarray, load: np.ndarray, push: np.ndarray,
             goal: float | None, direction: np.ndarray) -> tuple[np.ndarray, float]:
        """The pressures at the largest fraction s of the aim correction and the feedback
        force (the aim ``target + s aim_offset`` under ``load - s push``) the model can meet
        (bisection), and s; sets ``projected`` (or ``reason`` if not even s = 0 can be
        met: the bare target is out of the model's reach)."""
        met, unmet, desired, projected = 0.0, 1.0, None, False
        for _ in range(_BACKOFF_STEPS):
            middle = (met + unmet) / 2
            pressures = self.pressures_for(target + middle * aim_offset, load - middle * push, goal, direction)
            if self.reason is None:
                met, desired, projected = middle, pressures, self.projected
            else:
                unmet = middle
        if desired is None:  # not even the smallest fraction tried: the bare target (s = 0)
            desired = self.pressures_for(target + met * aim_offset, load - met * push, goal, direction)
        else:  # the last fraction met, as the inverse found it
            self.projected, self.reason = projected, None
        self.projected = self.projected or self.reason is None
        return desired, met

    # -- the model inverse -----------------------------------------------------------
    def pressures_for(self, aim: np.ndarray, load: np.ndarray, goal: float | None,
                      direction: np.ndarray | None = None) -> np.ndarray:
        """Chamber pressures (n, 2) for the apex at ``aim`` under ``load`` with apex
        stiffness ``goal`` along ``direction`` (default: the task's direction for that
        load) (``feasibility.inverse_pressures``); sets ``projected`` and ``reason``."""
        if direction is None:
            direction = stiffness_direction(load, self.task.stiffness_direction)
        found = inverse_pressures(self.truss, aim, load, direction, goal)
        self.projected, self.reason = found.projected, found.reason
        return found.pressures


def _bounded(vector: np.ndarray, limit: float) -> np.ndarray:
    """``vector`` scaled down to norm ``limit`` if it is longer."""
    norm = math.hypot(*vector)
    return vector * (limit / norm) if norm > limit else vector
