"""The vector env on several threads (issue 32, part 1: ``apam_gym.sim.shards``): a truss's
trajectory does not depend on the number of threads, bit for bit."""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.sim import shards
from apam_gym.sim.batch_world import BatchWorld
from apam_gym.sim.shards import BatchShards, default_threads, shard_sizes

# 7 trusses: 3 threads split them 3, 2, 2, so no shard is a multiple of another
NUM_ENVS = 7
# past the registered 200-step episodes: every truss is reset once on the way
STEPS = 230


def _trajectory(env_id: str, num_threads: int, steps: int = STEPS, **kwargs) -> list[np.ndarray]:
    env = gym.make_vec(env_id, num_envs=NUM_ENVS, vectorization_mode="vector_entry_point",
                       num_threads=num_threads, **kwargs)
    assert env.unwrapped.num_threads == num_threads
    rng = np.random.default_rng(11)
    observation, info = env.reset(seed=5)
    out = [observation, info["apex_stiffness"]]
    for _ in range(steps):
        observation, reward, _, truncated, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
        out += [observation, reward, truncated, info["apex_stiffness"], info["tensions"], info["load"],
                info["numerical_failure"]]
    env.close()
    return out


def _same_bits(a: list[np.ndarray], b: list[np.ndarray]) -> bool:
    return len(a) == len(b) and all(np.array_equal(x, y, equal_nan=True) for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize(("env_id", "kwargs"), [
    ("apam_gym/Triangle-v0", {}),  # the ground, random loads, a stiffness goal
    ("apam_gym/Single-v0", {"autoreset_mode": "SameStep"}),  # a guide; resets within the ending step
    ("apam_gym/Tower-v0", {}),  # the rigid chord, five APAMs
    ("apam_gym/Triangle-v0", {"randomization": {"geometry": (0.8, 1.2), "apex_mass": (0.8, 1.2)}}),  # drawn robots
    # a reset keeps the loads and directions of the step: its apex statics are taken anew
    ("apam_gym/Triangle-v0", {"load": "constant", "load_force": (0.5, -2.0)}),
])
def test_trajectories_do_not_depend_on_the_threads(env_id, kwargs):
    """The same seed and actions give the same observations, rewards, ends and info at 1,
    2 and 3 threads. Fails if a shard's trusses sit elsewhere in their space than in one
    batch (a rounding-level drift, seen at 1e-13 after one step), if the shards' rows are
    gathered out of order, if a thread reads another's loads, or if the apex statics a
    threaded step takes are kept past a reset (the constant load's case)."""
    steps = 60 if "Tower" in env_id else STEPS
    one = _trajectory(env_id, 1, steps, **kwargs)
    for threads in (2, 3):
        assert _same_bits(one, _trajectory(env_id, threads, steps, **kwargs)), threads


def test_threaded_world_is_shards_of_one_batch():
    env = gym.make_vec("apam_gym/Triangle-v0", num_envs=NUM_ENVS, num_threads=3)
    world = env.unwrapped.world
    assert isinstance(world, BatchShards)
    assert [w.num_trusses for w in world.worlds] == [3, 2, 2]
    # every truss at its place in a batch of all of them
    np.testing.assert_array_equal(np.concatenate([w.origins for w in world.worlds]),
                                  BatchWorld(world.scene, NUM_ENVS, tables=world.tables).origins)
    env.close()


@pytest.mark.parametrize("copy_with", ["pickle", "deepcopy"])
def test_a_copied_threaded_env_continues_like_the_original(copy_with):
    env = gym.make_vec("apam_gym/Triangle-v0", num_envs=NUM_ENVS, num_threads=2)
    rng = np.random.default_rng(3)
    env.reset(seed=1)
    for _ in range(5):
        env.step(rng.uniform(-1, 1, env.action_space.shape))
    other = pickle.loads(pickle.dumps(env)) if copy_with == "pickle" else copy.deepcopy(env)
    for _ in range(20):
        action = rng.uniform(-1, 1, env.action_space.shape)
        a, b = env.step(action), other.step(action)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    env.close()
    other.close()


@pytest.mark.parametrize("bad", [0, NUM_ENVS + 1, 1.5, True, "2"])
def test_bad_thread_counts_are_refused(bad):
    with pytest.raises(ValueError, match=r"num_threads must be None or an integer in \[1, num_envs\] = \[1, 7\]"):
        gym.make_vec("apam_gym/Triangle-v0", num_envs=NUM_ENVS, num_threads=bad)


def test_default_threads_follow_the_work_and_the_cores(monkeypatch):
    monkeypatch.setattr(shards, "available_cores", lambda: 4)
    per_thread = shards.MIN_WORK_PER_THREAD
    assert default_threads(1, 10 * per_thread) == 1  # never more threads than trusses
    assert default_threads(64, per_thread // 64 - 1) == 1  # too little work for a second thread
    assert default_threads(64, 2 * per_thread // 64 + 1) == 2
    assert default_threads(1000, per_thread) == 4  # no more than the cores
    monkeypatch.setattr(shards, "available_cores", lambda: 1)
    assert default_threads(1000, per_thread) == 1
    # the registered ids: the triangle's 24 substeps of 2 APAMs share 64 trusses on one
    # thread, 256 on two
    monkeypatch.setattr(shards, "available_cores", lambda: 2)
    assert gym.make_vec("apam_gym/Triangle-v0", num_envs=64).unwrapped.num_threads == 1
    assert gym.make_vec("apam_gym/Triangle-v0", num_envs=256).unwrapped.num_threads == 2


@pytest.mark.parametrize(("count", "parts"), [(7, 3), (256, 2), (5, 5), (9, 1)])
def test_shard_sizes_split_in_order(count, parts):
    sizes = shard_sizes(count, parts)
    assert sum(sizes) == count and len(sizes) == parts and max(sizes) - min(sizes) <= 1
    assert sizes == sorted(sizes, reverse=True)


@pytest.mark.parametrize("failing", [0, 1])  # the calling thread's shard, a pool thread's
def test_an_error_in_a_shard_reaches_the_caller_after_every_shard_stopped(failing):
    env = gym.make_vec("apam_gym/Triangle-v0", num_envs=NUM_ENVS, num_threads=2)
    env.reset(seed=0)
    world = env.unwrapped.world
    finished = []
    for j, shard in enumerate(world.worlds):
        step = shard.step

        def counted(*args, _step=step, _j=j):
            if _j == failing:
                raise RuntimeError(f"shard {_j} failed")
            result = _step(*args)
            finished.append(_j)
            return result

        shard.step = counted
    with pytest.raises(RuntimeError, match=f"shard {failing} failed"):
        env.step(np.zeros(env.action_space.shape))
    assert finished == [1 - failing]  # the other shard ran its step to the end before the error came out
    env.close()
