"""A model-based inverse controller for the APAM trusses: ``InverseController(env)``.

It knows what ``env.unwrapped.model`` says (the scene, the member models, the pneumatic
limits and time constants, the task's observation layout) and reads the rest from the
observation: never the simulator's state or ``info``. Each action:

1. decodes the apex, its target, the chamber pressures, the load and the stiffness goal
   from the observation;
2. the model inverse at the aim point (the target, moved by the integral term and by
   velocity feedback that damps the truss's lightly damped sway):
   ``apam_gym.feasibility.inverse_pressures``, i.e. inverse kinematics, inverse statics
   (the member tensions under gravity and the load), the apex stiffness range the chamber
   limits allow, the goal (scaled by the stiffness integral) projected into it, the
   member stiffnesses that give it, and each APAM's pressures for its length, tension and
   stiffness. An aim the model cannot reach (a length beyond a limit) is pulled back
   along the line to the target onto the last reachable point (bisection), and the
   integral with it (back-calculation anti-windup);
3. the command that brings each first-order chamber to its pressure within one env step
   (``c = (p - p_now e^(-dt/tau)) / (1 - e^(-dt/tau))``), clipped to the limits;
4. integral feedback for model mismatch on the apex error and on the observed log
   stiffness error ``ln(k_apex / k_goal)``, held while a command is clipped (anti-windup)
   and bounded.

Where the request cannot be met it keeps the position before the stiffness and says so:
``projected`` (the goal or a pressure was moved onto a limit, or the aim pulled back) and
``reason`` (the target itself is out of the model's reach) after each ``predict``.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from apam_gym.env import LOAD_SCALE, POSITION_SCALE, STIFFNESS_SCALE, VELOCITY_SCALE
from apam_gym.feasibility import Truss, inverse_pressures
from apam_gym.task import stiffness_direction

__all__ = ["InverseController"]

# Feedback gains. A 5 mm step of the aim moves the Triangle-v0 apex like a second-order
# system of about 17 rad/s and damping ratio 0.4 (25 % overshoot); velocity feedback on
# the aim (DAMPING_GAIN, s) damps it, which lets the position integral (INTEGRAL_GAIN,
# 1/s) be three times faster than without. On 10 seeded Triangle-v0 episodes (median final
# error in mm, nominal / +20 % / -20 % mismatch; the first two before the aim back-off):
#   integral 2, no damping: 0.27 / 2.1 / 2.4;  integral 8, no damping: 2.3 / 29 / 8.2;
#   integral 4, damping 0.03: 0.61 / 0.82 / 1.4;  integral 6, damping 0.04: 0.35 / 0.73 / 2.2;
#   integral 6, damping 0.06: 0.84 / 0.57 / 3.6.
# The stiffness integral (STIFFNESS_GAIN, 1/s, on ln(k_apex / k_goal)) took the median
# stiffness-goal error under +20 % / -20 % mismatch from 17 % / 62 % to 4 % / 12 % (gain 5).
INTEGRAL_GAIN = 6.0
DAMPING_GAIN = 0.04
STIFFNESS_GAIN = 5.0
INTEGRAL_LIMIT = 0.05  # m: the largest aim correction
STIFFNESS_LIMIT = math.log(2.0)  # the largest goal correction, a factor of 2 either way
# Per step, the observed log stiffness error is clipped to +-1 before it is integrated:
# the observation floors and ceils k_apex at 1e-3 and 1e12 N/m (mechanisms and constraints
# holding the apex), which must not throw the integral to its bound in one step.
_LOG_ERROR_CLIP = 1.0
_BACKOFF_STEPS = 8  # bisections onto the reachable part of the line target -> aim


class InverseController:
    """Model-based inverse statics and stiffness allocation, with lag compensation and
    integral feedback; SB3's ``predict`` signature (see the module docstring)."""

    def __init__(self, env: gym.Env, *, integral_gain: float = INTEGRAL_GAIN,
                 damping_gain: float = DAMPING_GAIN, stiffness_gain: float = STIFFNESS_GAIN,
                 lag_compensation: bool = True) -> None:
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
        for name, gain in (("integral_gain", integral_gain), ("damping_gain", damping_gain),
                           ("stiffness_gain", stiffness_gain)):
            if not (math.isfinite(gain) and gain >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {gain!r}")
        self.integral_gain = float(integral_gain)
        self.damping_gain = float(damping_gain)
        self.stiffness_gain = float(stiffness_gain)
        self._integral = np.zeros(2)  # the aim correction (m)
        self._log_goal_correction = 0.0
        self.projected = False
        self.reason: str | None = None

    # -- SB3's policy interface ------------------------------------------------------
    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        if episode_start is not None and np.any(episode_start):
            self._integral = np.zeros(2)
            self._log_goal_correction = 0.0
        observation = np.asarray(observation, dtype=float)
        apex = self.start + POSITION_SCALE * observation[0:2]
        velocity = VELOCITY_SCALE * observation[2:4]
        target = apex + POSITION_SCALE * observation[4:6]
        pressures = self.pneumatics.command_from_action(observation[self._pressure_rows])
        load = np.zeros(2) if self._load_rows is None else LOAD_SCALE * observation[self._load_rows]
        goal = log_error = None
        if self._goal_row is not None:
            goal = STIFFNESS_SCALE * math.exp(observation[self._goal_row] + self._log_goal_correction)
            log_error = float(np.clip(observation[self._goal_row + 1], -_LOG_ERROR_CLIP, _LOG_ERROR_CLIP))
        aim = target + self._integral - self.damping_gain * velocity
        desired = self.pressures_for(aim, load, goal)
        if self.reason is not None:  # out of the model's reach: back off toward the target
            desired, reachable = self._reachable(target, aim, load, goal)
            self._integral *= reachable
        command = (desired - pressures * self._decay) / (1.0 - self._decay)
        clipped = self.pneumatics.clip(command)
        saturated = bool(np.any(np.abs(clipped - command) > 1e-9 * (self.pneumatics.upper - self.pneumatics.lower)))
        if not saturated and self.reason is None:  # anti-windup: integrate only when unconstrained
            self._integral += self.integral_gain * self.time_step * (target - apex)
            norm = math.hypot(*self._integral)
            if norm > INTEGRAL_LIMIT:
                self._integral *= INTEGRAL_LIMIT / norm
            if log_error is not None and not self.projected:
                self._log_goal_correction = min(max(
                    self._log_goal_correction - self.stiffness_gain * self.time_step * log_error,
                    -STIFFNESS_LIMIT), STIFFNESS_LIMIT)
        return self.pneumatics.action_from_command(clipped).astype(np.float32), state

    def _reachable(self, target: np.ndarray, aim: np.ndarray, load: np.ndarray,
                   goal: float | None) -> tuple[np.ndarray, float]:
        """The pressures at the farthest point of the line target -> aim the model can
        reach (bisection), and that point's fraction of the line; sets ``projected``
        (or ``reason`` if not even the target is reachable)."""
        reachable, unreachable = 0.0, 1.0
        for _ in range(_BACKOFF_STEPS):
            middle = (reachable + unreachable) / 2
            self.pressures_for(target + middle * (aim - target), load, goal)
            if self.reason is None:
                reachable = middle
            else:
                unreachable = middle
        desired = self.pressures_for(target + reachable * (aim - target), load, goal)
        self.projected = self.projected or self.reason is None
        return desired, reachable

    # -- the model inverse -----------------------------------------------------------
    def pressures_for(self, aim: np.ndarray, load: np.ndarray, goal: float | None) -> np.ndarray:
        """Chamber pressures (n, 2) for the apex at ``aim`` under ``load`` with apex
        stiffness ``goal`` (``feasibility.inverse_pressures``); sets ``projected`` and
        ``reason``."""
        direction = stiffness_direction(load, self.task.stiffness_direction)
        found = inverse_pressures(self.truss, aim, load, direction, goal)
        self.projected, self.reason = found.projected, found.reason
        return found.pressures
