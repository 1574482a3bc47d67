"""The task's schedules over an episode in the env: step and random loads, the moving
target's circle, and targets on a guided apex's guide."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest


def test_load_schedules():
    step = gym.make("apam_gym/Single-v0", load="step", load_force=(0.0, -3.0), load_step_time=0.1)
    step.reset(seed=0)
    action = np.full(2, 0.7, dtype=np.float32)
    loads = [step.step(action)[4]["load"] for _ in range(8)]
    # 0.1 s = 5 steps of 0.02 s: steps 0..4 unloaded, from step 5 on loaded
    for k, load in enumerate(loads):
        np.testing.assert_array_equal(load, [0.0, -3.0] if k >= 5 else [0.0, 0.0])

    random = gym.make("apam_gym/Single-v0", load="random", load_hold=0.1, load_random_max=2.0)
    random.reset(seed=0)
    loads = np.array([random.step(action)[4]["load"] for _ in range(15)])
    # held for 5 steps, then a new draw
    for block in (loads[0:5], loads[5:10], loads[10:15]):
        np.testing.assert_array_equal(block, np.broadcast_to(block[0], block.shape))
    assert len({tuple(b) for b in loads[::5]}) == 3
    assert np.all(np.hypot(loads[:, 0], loads[:, 1]) <= 2.0)


def test_moving_target_turns_on_its_circle():
    env = gym.make("apam_gym/Triangle-v0", target="moving", target_radius=0.01, target_period=0.4)
    _, info = env.reset(seed=0)
    centre = info["apex_position"] + np.array([0.0, 0.01])
    targets = [info["target"]]
    for _ in range(20):
        targets.append(env.step(env.action_space.sample())[4]["target"])
    targets = np.array(targets)
    np.testing.assert_allclose(np.linalg.norm(targets - centre, axis=1), 0.01, rtol=1e-12)
    # a period of 0.4 s is 20 steps: back to the start
    np.testing.assert_allclose(targets[20], targets[0], atol=1e-12)
    assert np.linalg.norm(targets[10] - targets[0]) == pytest.approx(0.02, rel=1e-9)


@pytest.mark.parametrize("target", ["random", "moving", "fixed"])
def test_a_guided_apex_gets_targets_on_its_guide(target):
    """Single's apex slides on a vertical guide: a target off it could never be reached
    (with disk targets 68 % of the episodes could not succeed). Random targets are uniform
    on the guide within target_radius of the start, a moving one runs to and fro on it,
    a fixed offset keeps its component along it."""
    env = gym.make("apam_gym/Single-v0", target=target, target_offset=(0.004, 0.01))
    heights = []
    for seed in range(40):
        _, info = env.reset(seed=seed)
        start = info["apex_position"]
        for _ in range(3 if target == "moving" else 1):
            assert info["target"][0] == start[0]
            heights.append(info["target"][1] - start[1])
            *_, info = env.step(env.action_space.sample())
    heights = np.array(heights)
    if target == "fixed":
        np.testing.assert_allclose(heights, 0.01, rtol=1e-12)
    else:
        assert np.all(np.abs(heights - (0.01 if target == "moving" else 0.0)) <= 0.02 + 1e-12)
        assert np.ptp(heights) > 0.02  # spread over the segment, not one point
