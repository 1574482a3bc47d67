"""The registered envs against Gymnasium's API: the env checkers (Gymnasium's and
stable-baselines3's), Gymnasium's vector envs, pickling, seeding, and clear errors for bad
``gym.make`` kwargs."""

from __future__ import annotations

import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from apam_gym.envs.apam_env import ApamEnv, ApamGoalEnv
from tests.envs.support import GOAL_RANGES, IDS, assert_same, random_actions

# Gymnasium warns about every unbounded Box; the observation is documented as one.
UNBOUNDED_BOX = ("observation space minimum value is -infinity",
                 "observation space maximum value is infinity")

VARIANTS = {
    "default": {},
    "random load": {"load": "random"},
    "stiffness goal": {"stiffness_goal": "random", "load": "constant"},
    "rgb_array": {"render_mode": "rgb_array"},
    "goal mode": {"observation_mode": "goal", "stiffness_goal": "constant", "load": "step"},
}


@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_and_sb3_env_checkers_pass(env_id, variant):
    env = gym.make(env_id, **VARIANTS[variant])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env.unwrapped, skip_render_check=False)
        sb3_check_env(env.unwrapped, warn=True)
    unexpected = [str(w.message) for w in caught
                  if not any(text in str(w.message) for text in UNBOUNDED_BOX)]
    assert unexpected == []
    env.close()


def test_goal_mode_makes_a_goal_env_and_flat_mode_does_not():
    goal = gym.make("apam_gym/Triangle-v0", observation_mode="goal").unwrapped
    flat = gym.make("apam_gym/Triangle-v0").unwrapped
    assert isinstance(goal, ApamGoalEnv) and hasattr(goal, "compute_reward")
    # stable-baselines3 takes any env with compute_reward for a goal env
    assert type(flat) is ApamEnv and not hasattr(flat, "compute_reward")
    assert isinstance(goal.observation_space, gym.spaces.Dict)
    assert set(goal.observation_space.spaces) == {"observation", "achieved_goal", "desired_goal"}


@pytest.mark.parametrize(("env_id", "mode"), [("apam_gym/Triangle-v0", "sync"),
                                              ("apam_gym/Triangle-v0", "async"),
                                              ("apam_gym:apam_gym/Triangle-v0", "async")])
def test_make_vec_runs(env_id, mode):
    # The plain id needs apam_gym imported in the workers: true for forked workers (the
    # default start method on Linux up to Python 3.13); the "module:" form works with any.
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode=mode)
    try:
        observations, infos = envs.reset(seed=5)
        assert observations.shape == (2, 16)  # the default task: 6 + 3 n, load 2, goal 2
        # seeds 5 and 6: different random targets
        assert not np.array_equal(infos["target"][0], infos["target"][1])
        envs.action_space.seed(0)
        for _ in range(3):
            observations, rewards, terminated, truncated, infos = envs.step(envs.action_space.sample())
        assert observations.shape == (2, 16) and np.all(np.isfinite(observations))
        assert rewards.shape == (2,) and np.all(rewards <= 0)
        assert infos["pressures"].shape == (2, 2, 2)
        assert not np.any(terminated) and not np.any(truncated)
    finally:
        envs.close()


@pytest.mark.parametrize("env_id", IDS)
def test_pickled_env_continues_like_the_original(env_id):
    env = gym.make(env_id, load="random", stiffness_goal="random").unwrapped
    env.reset(seed=3)
    actions = random_actions(env, 25, seed=1)
    for action in actions[:10]:
        env.step(action)
    copy = pickle.loads(pickle.dumps(env))
    for k, action in enumerate(actions[10:]):
        # bit for bit: the solver's warm starts are part of the pickled state (with loads,
        # length limits and contacts: tests/sim/test_save_restore.py)
        assert_same(env.step(action), copy.step(action), f"step {k}")


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_gives_bit_identical_trajectories(env_id):
    options = {"load": "random", "stiffness_goal": "random"}
    first, second = gym.make(env_id, **options), gym.make(env_id, **options)
    actions = random_actions(first, 30, seed=7)
    o1, i1 = first.reset(seed=11)
    o2, i2 = second.reset(seed=11)
    assert_same(o1, o2, "reset observation")
    assert_same(i1, i2, "reset info")
    for k, action in enumerate(actions):
        step1, step2 = first.step(action), second.step(action)
        for name, a, b in zip(("observation", "reward", "terminated", "truncated", "info"),
                              step1, step2, strict=True):
            assert_same(a, b, f"step {k} {name}")


@pytest.mark.parametrize("env_id", IDS)
def test_different_seeds_give_different_random_targets(env_id):
    env = gym.make(env_id, stiffness_goal="random")
    low, high = GOAL_RANGES[env_id.split("/")[1].split("-")[0]]
    targets, goals = [], []
    for seed in range(6):
        _, info = env.reset(seed=seed)
        start = info["apex_position"]
        assert math.dist(info["target"], start) <= env.unwrapped.task_config.target_radius
        targets.append(tuple(info["target"]))
        goals.append(info["stiffness_goal"])
    assert len(set(targets)) == 6
    assert len(set(goals)) == 6
    assert all(low <= g <= high for g in goals)


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"stiffnes_goal": "constant"}, r"stiffnes_goal"),
        ({"scene": "pentagon"}, r"scene must be one of"),
        ({"target": "wander"}, r"target must be one of"),
        ({"load": "wind"}, r"load must be one of"),
        ({"stiffness_goal": "soft"}, r"stiffness_goal must be one of"),
        ({"observation_mode": "image"}, r"observation_mode"),
        ({"render_mode": "ascii"}, r"render_mode"),
        ({"reset_noise": 2.0}, r"reset_noise"),
        ({"apex_mass": -0.1}, r"apex_mass"),
        ({"apex_mass": 0.0}, r"apex_mass"),
        ({"membrane_length": 0.06}, r"membrane_length"),
        ({"damping": -1.0}, r"damping"),
        ({"cells": 0}, r"cells"),
        ({"load_force": (0.0, math.nan)}, r"load_force"),
        ({"target_radius": -0.01}, r"target_radius"),
        ({"time_step": 0.0}, r"time_step"),
        ({"inner_min": -2e5}, r"inner_min"),
    ],
)
def test_bad_make_kwargs_raise_value_error_naming_the_key(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        gym.make("apam_gym/Triangle-v0", **kwargs)
