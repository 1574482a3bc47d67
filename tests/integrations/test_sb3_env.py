"""The registered ids in stable-baselines3's own vector env (``SubprocVecEnv`` through
``make_vec_env``), its workers fresh interpreters."""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv


def test_sb3_subproc_vec_env_runs():
    # SubprocVecEnv starts its workers by forkserver (spawn where there is none): fresh
    # interpreters that have not imported apam_gym. The "module:" prefix of the id makes
    # gym.make import it there.
    envs = make_vec_env("apam_gym:apam_gym/Triangle-v0", n_envs=2, seed=0,
                        vec_env_cls=SubprocVecEnv)
    try:
        observations = envs.reset()
        assert observations.shape == (2, 16)  # the default task: 6 + 3 n, load 2, goal 2
        for _ in range(3):
            actions = np.stack([envs.action_space.sample() for _ in range(2)])
            observations, rewards, dones, infos = envs.step(actions)
        assert observations.shape == (2, 16) and np.all(np.isfinite(observations))
        assert rewards.shape == (2,) and not np.any(dones)
        assert not np.array_equal(infos[0]["target"], infos[1]["target"])
        assert infos[0]["lengths"].shape == (2,)
    finally:
        envs.close()
