"""Episodes: a reset places the kept world anew (after a numerical failure too), a state
that cannot be integrated ends the episode, the registered time limit truncates it,
and the reset noise spreads the start pressures."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import apam_gym
from apam_gym.envs.apam_env import ApamEnv
from tests.envs.support import LDPE_LOWER, LDPE_UPPER


def test_reset_noise_spreads_the_starting_pressures_within_the_limits():
    env = gym.make("apam_gym/Tripod-v0", reset_noise=0.5)
    quiet = gym.make("apam_gym/Tripod-v0")
    _, base = quiet.reset(seed=0)
    starts = []
    for seed in range(4):
        _, info = env.reset(seed=seed)
        p = info["pressures"]
        assert np.all(p >= LDPE_LOWER) and np.all(p <= LDPE_UPPER)
        spread = 0.5 * (LDPE_UPPER - LDPE_LOWER) / 2
        assert np.all(np.abs(p - base["pressures"]) <= spread + 1e-9)
        starts.append(p.tobytes())
    assert len(set(starts)) == 4
    # default start: inner chambers at 0 Pa, outer at mid range
    np.testing.assert_array_equal(base["pressures"], [[0.0, 10e3]] * 3)


@pytest.mark.parametrize("name", list(apam_gym.ENVIRONMENTS))
def test_a_reset_places_the_batchs_world_anew(name):
    """The batch's world is kept from episode to episode and placed anew by each reset:
    an episode after a first one is bit for bit the first episode of a new env on the
    same seed. Both episodes run bang-bang actions, which drive members onto their
    limits and the grounded trusses onto their ground, where pymunk's warm starts and
    the ground's bias velocities carry over from substep to substep; the first one ends
    in the middle of that. A reset that left a warm start, a bias velocity, the
    leapfrog's last kick or a frozen truss in place would differ."""
    def episode(env, seed: int) -> list:
        rng = np.random.default_rng(seed)
        outcomes = [env.reset(seed=seed)]
        for _ in range(30):
            outcomes.append(env.step(rng.choice([-1.0, 1.0], size=env.action_space.shape)))
        return outcomes

    env = ApamEnv(apam_gym.ENVIRONMENTS[name][0])
    episode(env, seed=1)
    world = env.world
    reused = episode(env, seed=2)
    assert env.world is world
    fresh = episode(ApamEnv(apam_gym.ENVIRONMENTS[name][0]), seed=2)
    for (*kept, kept_info), (*new, new_info) in zip(reused, fresh, strict=True):
        for a, b in zip(kept, new, strict=True):
            np.testing.assert_array_equal(a, b)
        assert kept_info.keys() == new_info.keys()
        for key in kept_info:
            if key != "reward_terms":
                np.testing.assert_array_equal(kept_info[key], new_info[key], err_msg=key)
        assert kept_info.get("reward_terms") == new_info.get("reward_terms")


@pytest.mark.parametrize("name", list(apam_gym.ENVIRONMENTS))
def test_an_episode_after_a_numerical_failure_is_a_fresh_one(name):
    """The kept world carries nothing of an episode that ended in a numerical failure (a
    node's velocity made NaN, as a blow-up inside pymunk's step leaves it): the episode
    after its reset is bit for bit the first episode of a new env on the same seed. A NaN
    impulse that reached the space's static body (through a joint on it, as a guide's
    groove on its NaN node gave one) would fail every step after it."""
    def episode(env, seed: int) -> list:
        rng = np.random.default_rng(seed)
        outcomes = [env.reset(seed=seed)[0]]
        for _ in range(20):
            observation, reward, _, truncated, info = env.step(rng.uniform(-1, 1, size=env.action_space.shape))
            outcomes += [observation, reward, truncated, info["numerical_failure"]]
        return outcomes

    env = ApamEnv(apam_gym.ENVIRONMENTS[name][0])
    env.reset(seed=1)
    next(iter(env.world.space.bodies)).velocity = (math.nan, math.nan)
    _, _, _, truncated, info = env.step(env.action_space.sample())
    assert truncated and info["numerical_failure"]
    kept = episode(env, seed=2)
    fresh = episode(ApamEnv(apam_gym.ENVIRONMENTS[name][0]), seed=2)
    for a, b in zip(kept, fresh, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not any(kept[4::4])  # (no failure in either)


def test_episode_is_truncated_by_the_registered_time_limit():
    env = gym.make("apam_gym/Single-v0")
    env.reset(seed=0)
    action = np.array([0.7, 0.5], dtype=np.float32)
    for k in range(1, 201):
        _, _, terminated, truncated, _ = env.step(action)
        assert terminated is False
        assert truncated == (k == 200)


@pytest.mark.parametrize("integrator", ["batch", "adaptive"])
def test_a_state_that_cannot_be_integrated_ends_the_episode(monkeypatch, integrator):
    """pymunk's stepping turns every body's position NaN: the step is truncated as a
    numerical failure with its reason, the env keeps its last good state and finite
    values, and a reset starts cleanly."""
    env = gym.make("apam_gym/Triangle-v0", integrator=integrator)
    u = env.unwrapped
    env.reset(seed=0)
    env.step(env.action_space.sample())
    before = u.world.positions()

    def poison(step):
        def poisoned(*args):
            result = step(*args)
            for body in u.world.space.bodies:
                body.position = (math.nan, math.nan)
            return result
        return poisoned

    monkeypatch.setattr(u.world.batch, "substep_loop", poison(u.world.batch.substep_loop))  # (the whole loop)
    observation, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert truncated is True and terminated is False
    assert info["numerical_failure"] is True and isinstance(info["failure_reason"], str)
    assert np.all(np.isfinite(observation)) and math.isfinite(reward)
    np.testing.assert_array_equal(u.world.positions(), before)  # the last good state
    observation, info = env.reset(seed=1)
    assert np.all(np.isfinite(observation)) and info["numerical_failure"] is False
