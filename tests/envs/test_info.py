"""The observation and the info contract (docs/architecture.md section 3) with their
units: every key's shape and consistency with the state, the flat observation's
documented table, the goal mode's observation, and what ``env.model`` exposes."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from tests.envs.support import IDS, apam_count, check_info, documented_action, random_actions


def _arrays(info: dict) -> list[np.ndarray]:
    found = []
    for value in info.values():
        if isinstance(value, np.ndarray):
            found.append(value)
        elif isinstance(value, dict):
            found.extend(_arrays(value))
    return found


@pytest.mark.parametrize("options", [{}, {"load": "random", "stiffness_goal": "random"},
                                     {"load": "constant", "target": "moving"}],
                         ids=["default", "load+goal", "constant load"])
@pytest.mark.parametrize("env_id", IDS)
def test_info_contract_after_reset_and_step(env_id, options):
    env = gym.make(env_id, **options)
    u = env.unwrapped
    observation, info = env.reset(seed=2)
    assert env.observation_space.contains(observation)
    check_info(u, info, after_step=False)
    infos = [info]
    for action in random_actions(env, 15, seed=4):
        observation, reward, terminated, truncated, info = env.step(action)
        assert env.observation_space.contains(observation)
        assert isinstance(reward, float) and terminated is False and truncated is False
        check_info(u, info, after_step=True, reward=reward)
        infos.append(info)
    # no info shares an array with another (Gymnasium's check, over a whole episode)
    arrays = [a for info in infos for a in _arrays(info)]
    for i, a in enumerate(arrays):
        for b in arrays[i + 1:]:
            assert not np.shares_memory(a, b)


def test_model_exposes_what_a_model_based_controller_needs():
    u = gym.make("apam_gym/Tripod-v0").unwrapped
    model = u.model
    assert model.scene is u.scene
    assert model.apams == tuple(m.actuator.apam for m in u.scene.apams)
    assert model.pneumatics == u.pneumatics
    # one member model per APAM, of that APAM, regularised only near its taut end
    assert [m.apam for m in model.members] == list(model.apams)
    assert all(0.98 * a.max_length < m.taut_length < a.max_length
               for m, a in zip(model.members, model.apams, strict=True))
    assert callable(model.statics.apex_stiffness) and callable(model.statics.jacobian)


def test_flat_observation_follows_the_documented_table():
    env = gym.make("apam_gym/Triangle-v0", load="constant", load_force=(1.0, -3.0),
                   stiffness_goal="constant", stiffness_goal_value=400.0)
    u = env.unwrapped
    _, info = env.reset(seed=0)
    start = info["apex_position"].copy()
    for action in random_actions(env, 5, seed=0):
        observation, _, _, _, info = env.step(action)
    n = 2
    apex, target = info["apex_position"], info["target"]
    assert observation.shape == (6 + 3 * n + 4,)
    np.testing.assert_allclose(observation[0:2], (apex - start) / 0.05, atol=1e-12)
    np.testing.assert_allclose(observation[2:4], u.world.velocities()[u.scene.apex] / 0.5,
                               atol=1e-12)
    np.testing.assert_allclose(observation[4:6], (target - apex) / 0.05, atol=1e-12)
    np.testing.assert_allclose(observation[6:10], documented_action(info["pressures"]), atol=1e-12)
    low, high = u.world.min_lengths, u.world.max_lengths
    np.testing.assert_allclose(observation[10:12], 2 * (info["lengths"] - low) / (high - low) - 1,
                               atol=1e-12)
    np.testing.assert_allclose(observation[12:14], np.array([1.0, -3.0]) / 10.0, atol=1e-15)
    np.testing.assert_allclose(observation[14:16],
                               [math.log(400.0 / 300.0), math.log(info["apex_stiffness"] / 400.0)],
                               atol=1e-12)


@pytest.mark.parametrize("env_id", ["apam_gym/Single-v0", "apam_gym/Tripod-v0"])
def test_goal_mode_observation_is_the_flat_one_without_its_target_row(env_id):
    """The goal mode's "observation" is the flat observation with the target row (entries
    4 and 5) left out, the rest in order, bit for bit: both modes step the same truss for
    the same seed and actions. Catches the goal mode cutting the wrong entries (or the
    load or goal rows) out of the shared builder's row."""
    flat, goal = gym.make(env_id), gym.make(env_id, observation_mode="goal")
    observations = [(flat.reset(seed=4)[0], goal.reset(seed=4)[0])]
    for action in random_actions(flat, 8, seed=4):
        observations.append((flat.step(action)[0], goal.step(action)[0]))
    n = apam_count(env_id)
    for one, other in observations:
        assert one.shape == (6 + 3 * n + 4,) and other["observation"].shape == (4 + 3 * n + 4,)
        np.testing.assert_array_equal(other["observation"], np.concatenate([one[:4], one[6:]]))
        # the target row the goal mode leaves out is in its goals ((t - a) / 0.05 to rounding)
        np.testing.assert_allclose(other["desired_goal"][:2] - other["achieved_goal"][:2], one[4:6], atol=1e-12)
