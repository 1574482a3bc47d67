"""Ray RLlib through the native vector env (issue 32, part 2): the env creator, PPO
trained on a local Ray with two runners, and the cluster recipe of docs/scaling.md.

These need the ``rllib`` extra, which pins gymnasium 1.2.2: ``.ci/run`` runs them in an
environment of their own (``python -m pytest tests/rllib``); the main suite leaves this
directory out where ray is not installed (tests/conftest.py)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest

from agents import rllib_ppo
from apam_gym.envs.apam_vector_env import ApamVectorEnv
from apam_gym.integrations.rllib import env_creator

REPO = Path(__file__).resolve().parents[2]
ENV_ID = "apam_gym/Triangle-v0"


def test_the_creator_builds_one_native_vector_env_per_runner():
    env = env_creator({"env_id": ENV_ID, "num_envs": 4, "stiffness_weight": 3.0})
    assert isinstance(env, ApamVectorEnv) and env.num_envs == 4
    assert env.num_threads == 1  # (a runner is a process of its own)
    assert env.task_config.stiffness_weight == 3.0
    single = env_creator({"env_id": ENV_ID})  # RLlib's "sync" mode asks for single envs
    assert isinstance(single.unwrapped, gym.Env) and single.spec.max_episode_steps == 200
    bender = env_creator({"env_id": "apam_gym/Bender-v0", "num_envs": 2})  # (its vector env has no threads)
    assert bender.num_envs == 2


@pytest.mark.parametrize("mode", ["SameStep", "Disabled", "sometimes"])
def test_the_creator_refuses_autoreset_modes_rllib_cannot_handle(mode):
    with pytest.raises(ValueError, match=r"env_config\.autoreset_mode must be NEXT_STEP"):
        env_creator({"env_id": ENV_ID, "num_envs": 2, "autoreset_mode": mode})


def _checks(results: dict) -> dict:
    runners = results["env_runners"]
    return {key: runners[key] for key in (*rllib_ppo.EPISODE_CHECKS, "num_episodes", "episode_len_mean")}


def test_ppo_trains_on_two_runners_with_episodes_as_the_env_ends_them():
    """Two iterations of 2,048 steps on 2 runners of 8 trusses: 128 steps per truss an
    iteration, so every truss ends its first episode in the second. Each episode RLlib
    recorded is the env's: 200 steps (the registered limit; RLlib under SAME_STEP made
    them 199), and its return the sum of the rewards the env put in its infos (float
    sums of 200 rewards of order 10: within 1e-9 of each other, where a step taken from
    the next episode would move it by a reward)."""
    history = rllib_ppo.train(ENV_ID, iterations=2, num_env_runners=2, num_envs_per_env_runner=8)
    assert len(history) == 2
    checks = _checks(history[-1])
    assert checks["num_episodes"] >= 16  # every truss of both runners
    assert checks["apam_episode_length_min"] == checks["apam_episode_length_max"] == 200
    assert checks["episode_len_mean"] == 200
    assert checks["apam_return_error_max"] < 1e-9
    assert history[-1]["env_runners"]["num_env_steps_sampled"] >= 2048


def test_the_cluster_recipe_runs_as_written(tmp_path):
    """docs/scaling.md's recipe: ``ray start --head``, then the script with ``--address
    auto``, unchanged but for the address."""
    ray = str(Path(sys.executable).with_name("ray"))
    env = {"RAY_USAGE_STATS_ENABLED": "0", "PATH": str(Path(sys.executable).parent), "HOME": str(Path.home())}
    try:
        subprocess.run([ray, "start", "--head", "--num-cpus", "2", "--disable-usage-stats"], check=True, env=env,
                       cwd=tmp_path, capture_output=True, timeout=120)
        done = subprocess.run([sys.executable, "-m", "agents.rllib_ppo", "--env", ENV_ID, "--address", "auto",
                               "--iterations", "2", "--env-runners", "2", "--envs-per-runner", "8"],
                              cwd=REPO, capture_output=True, text=True, timeout=600, env=env)
    finally:
        subprocess.run([ray, "stop", "--force"], env=env, capture_output=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    last = [line for line in done.stdout.splitlines() if line.startswith("iteration 2:")]
    assert last and "episode_length_min 200, episode_length_max 200" in last[0], done.stdout
