"""The vector env takes every kwarg the single env takes, goal mode among them (HER on
many trusses), and checks them with the single env's one configuration
(``envs.config.EnvConfig``), without building a single env."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import apam_gym  # noqa: F401
from apam_gym.envs.apam_vector_env import ApamVectorEnv
from apam_gym.envs.observation import POSITION_SCALE, STIFFNESS_SCALE, TARGET_COLUMNS
from apam_gym.task.tracking import STIFFNESS_CEILING, STIFFNESS_FLOOR

ID = "apam_gym/Triangle-v0"


def _vector(num_envs: int = 4, **kwargs) -> ApamVectorEnv:
    return gym.make_vec(ID, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)


def _run(env, steps: int, seed: int = 3):
    rng = np.random.default_rng(seed)
    observation, info = env.reset(seed=seed)
    rows = [(observation, None, info)]
    for _ in range(steps):
        observation, reward, _, _, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
        rows.append((observation, reward, info))
    return rows


def test_goal_mode_observes_the_flat_mode_trajectory_as_goals():
    """Goal mode changes what is observed and rewarded, not the physics: with the same
    seed and actions, its ``observation`` is the flat rows without the target row, its
    goals are the info's apex, target and stiffnesses in the observation's scales, and its
    reward the flat one (the same terms, computed from the goals; the steps run past a
    load change)."""
    flat_rows = _run(_vector(), 30)
    goal_rows = _run(_vector(observation_mode="goal"), 30)
    for (flat, flat_reward, _), (goal, goal_reward, info) in zip(flat_rows, goal_rows, strict=True):
        np.testing.assert_array_equal(goal["observation"],
                                      np.delete(flat, np.r_[TARGET_COLUMNS], axis=1))
        np.testing.assert_allclose(goal["achieved_goal"][:, :2] * POSITION_SCALE, info["apex_position"],
                                   rtol=0, atol=1e-15)
        np.testing.assert_allclose(goal["desired_goal"][:, :2] * POSITION_SCALE, info["target"], rtol=0, atol=1e-15)
        k = np.clip(info["apex_stiffness"], STIFFNESS_FLOOR, STIFFNESS_CEILING)
        np.testing.assert_array_equal(goal["achieved_goal"][:, 2], [math.log(x / STIFFNESS_SCALE) for x in k])
        np.testing.assert_array_equal(goal["desired_goal"][:, 2],
                                      [math.log(x / STIFFNESS_SCALE) for x in info["stiffness_goal"]])
        if flat_reward is not None:  # (the logs' difference against the log of the ratio: rounding)
            np.testing.assert_allclose(goal_reward, flat_reward, rtol=1e-12, atol=1e-12)


def test_compute_reward_gives_the_step_reward_and_relabels_goals():
    """``compute_reward`` on the step's goals is its reward (from the info's dict of
    arrays, or from per-truss dicts as SB3 stores them); with the achieved goal as the
    desired one the position and stiffness terms vanish, leaving the smoothness term."""
    env = _vector(observation_mode="goal").unwrapped
    *_, (observation, reward, info) = _run(env, 5)
    achieved, desired = observation["achieved_goal"], observation["desired_goal"]
    np.testing.assert_array_equal(env.compute_reward(achieved, desired, info), reward)
    per_truss = [{"reward_terms": {"smoothness": s}} for s in info["reward_terms"]["smoothness"]]
    np.testing.assert_array_equal(env.compute_reward(achieved, desired, per_truss), reward)
    np.testing.assert_array_equal(env.compute_reward(achieved, achieved, info), info["reward_terms"]["smoothness"])
    assert np.all(reward < info["reward_terms"]["smoothness"])  # the goals were not reached


def test_flat_mode_has_no_compute_reward_to_call():
    with pytest.raises(AttributeError, match="goal mode"):
        _vector().unwrapped.compute_reward(np.zeros((1, 3)), np.zeros((1, 3)), {})


def test_same_step_autoreset_keeps_a_goal_observation_per_truss():
    """SAME_STEP autoreset in goal mode: a truncated truss's last observation is its Dict."""
    env = _vector(num_envs=2, observation_mode="goal", max_episode_steps=3, autoreset_mode="SameStep")
    env.reset(seed=0)
    for _ in range(3):
        _, _, _, truncated, info = env.step(np.zeros(env.action_space.shape))
    assert truncated.all()
    for k in range(2):
        final = info["final_obs"][k]
        assert set(final) == {"observation", "achieved_goal", "desired_goal"}
        assert final["observation"].shape == env.single_observation_space["observation"].shape


def test_vector_env_checks_kwargs_as_the_single_env_does_without_building_one(monkeypatch):
    """Every kwarg error of ``gym.make`` is the vector env's too, with the same message; and
    building a vector env builds no single env (its one pymunk space is the batch's)."""
    for bad in ({"reset_noise": 2.0}, {"observation_mode": "pixels"}, {"no_such_option": 1},
                {"apex_mass": -1.0}):
        with pytest.raises(ValueError) as single:
            gym.make(ID, **bad)
        with pytest.raises(ValueError) as vector:
            _vector(**bad)
        assert str(vector.value) == str(single.value)
    with pytest.raises(ValueError, match="integrator must be 'batch' in the vector env"):
        _vector(integrator="adaptive")
    from apam_gym.envs import apam_env

    def refuse(*args, **kwargs):
        raise AssertionError("the vector env built a single env")

    monkeypatch.setattr(apam_env.ApamEnv, "__init__", refuse)
    _vector(observation_mode="goal")


def test_her_trains_on_the_vector_env_through_the_sb3_adapter():
    """SB3's HER replay buffer (with SAC) samples and relabels transitions of many trusses
    in goal mode through the adapter: its stored infos carry what compute_reward reads."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import SAC, HerReplayBuffer

    from apam_gym.integrations.sb3 import make_sb3_vec_env

    env = make_sb3_vec_env(ID, 4, observation_mode="goal", max_episode_steps=20)
    model = SAC("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer, learning_starts=100,
                batch_size=32, train_freq=1, gradient_steps=1, seed=0,
                replay_buffer_kwargs={"n_sampled_goal": 2, "goal_selection_strategy": "future",
                                      "copy_info_dict": True})
    model.learn(200)
    batch = model.replay_buffer.sample(32, env=None)
    assert batch.observations["desired_goal"].shape == (32, 3)
    assert np.all(np.isfinite(batch.rewards.numpy()))
