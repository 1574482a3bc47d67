"""The bending device's task (apam_gym/task/bending.py): its targets' draw, its config's
errors, its terms against the truss task's arithmetic."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apam_gym.envs.bender_env import BenderConfig
from apam_gym.task.bending import BenderTaskConfig, wrap_angle


def test_random_target_commands_avoid_the_gap_around_zero_and_cover_the_range():
    """400 draws: the inner command uniform over [-40, 10] kPa less (-3, 3) kPa (every
    draw outside the gap; the fraction below 0 is 37 / 44 of the kept length, to 4 sigma),
    one outer side pressurised, uniform over [0, 20] kPa (its mean 10 kPa to 4 sigma)."""
    config = BenderConfig.from_kwargs(load="none")
    task = config.new_task()
    # the draw alone: no statics (reset settles the target's poses; 0.4 s a draw)
    rest = np.zeros_like(task.target_poses)
    task.settled_poses = lambda command, tip_load=None, start=None: rest
    rng = np.random.default_rng(0)
    commands = []
    for _ in range(400):
        task.reset(rng, np.zeros(2))
        commands.append(task.target_command.copy())
    commands = np.array(commands)
    inner = commands[:, 0]
    assert np.all((np.abs(inner) >= 3e3) & (inner >= -40e3) & (inner <= 10e3))
    p = 37 / 44
    assert abs(np.mean(inner < 0) - p) < 4 * math.sqrt(p * (1 - p) / 400)
    outer = commands[:, 1:]
    assert np.all(np.sum(outer > 0, axis=1) <= 1)
    pressurised = outer.max(axis=1)
    assert abs(pressurised.mean() - 10e3) < 4 * 20e3 / math.sqrt(12 * 400)


def test_bad_task_fields_are_named():
    with pytest.raises(ValueError, match="target must be one of"):
        BenderTaskConfig(target="moving")
    with pytest.raises(ValueError, match="target_command must be three finite pressures"):
        BenderTaskConfig(target_command=(1.0, 2.0))
    with pytest.raises(ValueError, match="angle_goal must be True or False"):
        BenderTaskConfig(angle_goal=1)
    with pytest.raises(ValueError, match=r"success_distance must be a finite number in \[0.0, 10.0\]"):
        BenderTaskConfig(success_distance=-1.0)  # (the truss task's check, named)
    with pytest.raises(ValueError, match="unknown task option"):
        BenderTaskConfig().replace({"stiffness_direction": (0.0, -1.0)})


def test_wrap_angle_wraps_into_minus_pi_to_pi():
    np.testing.assert_allclose(wrap_angle([0.0, math.pi + 0.1, -math.pi - 0.1, 7.0]),
                               [0.0, -math.pi + 0.1, math.pi - 0.1, 7.0 - 2 * math.pi])
