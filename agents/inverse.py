"""A model-based inverse controller for the APAM trusses: ``InverseController(env)``.

It knows what ``env.unwrapped.model`` says (the scene, the member models, the pneumatic
limits and time constants, the task's observation layout) and reads the rest from the
observation: never the simulator's state or ``info``. Each action:

1. decodes the apex, its target, the chamber pressures, the load and the stiffness goal
   from the observation;
2. the model inverse at the aim point (the target, moved by the integral term):
   ``apam_gym.feasibility.inverse_pressures``, i.e. inverse kinematics, inverse statics
   (the member tensions under gravity and the load), the apex stiffness range the chamber
   limits allow, the goal projected into it, the member stiffnesses that give it, and
   each APAM's pressures for its length, tension and stiffness;
3. the command that brings each first-order chamber to its pressure within one env step
   (``c = (p - p_now e^(-dt/tau)) / (1 - e^(-dt/tau))``), clipped to the limits;
4. integral feedback on the apex error for model mismatch, held while a command is
   clipped or the request infeasible (anti-windup) and bounded.

Where the request cannot be met it keeps the position before the stiffness and says so:
``projected`` (the goal or a pressure was moved onto a limit) and ``reason`` after each
``predict``.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from apam_gym.env import LOAD_SCALE, POSITION_SCALE, STIFFNESS_SCALE
from apam_gym.feasibility import Truss, inverse_pressures
from apam_gym.task import stiffness_direction

__all__ = ["InverseController"]

# Integral gain (1/s) on the apex error, and the largest correction it may make (m). On 10
# seeded Triangle-v0 episodes (median final error, mm, nominal / +20 % / -20 % mismatch):
# gain 2: 0.27 / 2.1 / 2.4; 4: 0.39 / 1.3 / 5.3; 8: 2.3 / 29 / 8.2; 16 oscillates.
INTEGRAL_GAIN = 2.0
INTEGRAL_LIMIT = 0.05


class InverseController:
    """Model-based inverse statics and stiffness allocation, with lag compensation and
    integral feedback; SB3's ``predict`` signature (see the module docstring)."""

    def __init__(self, env: gym.Env, *, integral_gain: float = INTEGRAL_GAIN,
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
        self.integral_gain = float(integral_gain)
        self._integral = np.zeros(2)
        self.projected = False
        self.reason: str | None = None

    # -- SB3's policy interface ------------------------------------------------------
    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        if episode_start is not None and np.any(episode_start):
            self._integral = np.zeros(2)
        observation = np.asarray(observation, dtype=float)
        apex = self.start + POSITION_SCALE * observation[0:2]
        target = apex + POSITION_SCALE * observation[4:6]
        pressures = self.pneumatics.command_from_action(observation[self._pressure_rows])
        load = np.zeros(2) if self._load_rows is None else LOAD_SCALE * observation[self._load_rows]
        goal = None if self._goal_row is None else STIFFNESS_SCALE * math.exp(observation[self._goal_row])
        aim = target + self.integral_gain * self._integral
        desired = self.pressures_for(aim, load, goal)
        command = (desired - pressures * self._decay) / (1.0 - self._decay)
        clipped = self.pneumatics.clip(command)
        saturated = bool(np.any(np.abs(clipped - command) > 1e-9 * (self.pneumatics.upper - self.pneumatics.lower)))
        if not saturated and self.reason is None:  # anti-windup: integrate only when unconstrained
            self._integral += self.time_step * (target - apex)
            norm = math.hypot(*self._integral) * self.integral_gain
            if norm > INTEGRAL_LIMIT:
                self._integral *= INTEGRAL_LIMIT / norm
        return self.pneumatics.action_from_command(clipped).astype(np.float32), state

    # -- the model inverse -----------------------------------------------------------
    def pressures_for(self, aim: np.ndarray, load: np.ndarray, goal: float | None) -> np.ndarray:
        """Chamber pressures (n, 2) for the apex at ``aim`` under ``load`` with apex
        stiffness ``goal`` (``feasibility.inverse_pressures``); sets ``projected`` and
        ``reason``."""
        direction = stiffness_direction(load, self.task.stiffness_direction)
        found = inverse_pressures(self.truss, aim, load, direction, goal)
        self.projected, self.reason = found.projected, found.reason
        return found.pressures
