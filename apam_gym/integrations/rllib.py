"""Ray RLlib (new API stack): the env creator its ``register_env`` takes, its config's
environment settings for the native vector env, and the compiled kernels warmed up ahead
of a runner's first sample.

``pip install -e ".[rllib]"`` (after ``pip install torch==2.13.0``): ``ray[rllib]`` pins
gymnasium 1.2.2, so give it an environment of its own (``.ci/run`` does).

What goes wrong without it, and what each piece here does about it:

* A runner is a fresh process that never imported the package, so the id
  ``"apam_gym/Triangle-v0"`` is unknown there (``NamespaceNotFound``). ``env_creator``
  lives in this package: unpickling it in a runner imports ``apam_gym``, which registers
  the ids. ``register(name)`` registers it with Ray's registry under ``name``.
* RLlib builds a runner's envs with ``gym.make_vec(..., vectorization_mode=...)``; with
  ``gym_env_vectorize_mode="vector_entry_point"`` (``environment_config``) it calls the
  creator with ``num_envs`` in its config, and the creator builds one native vector env
  (``ApamVectorEnv``) of that many trusses, where RLlib's default ``"sync"`` would step a
  gymnasium ``SyncVectorEnv`` of single envs, about a third as fast.
* RLlib assumes Gymnasium's NEXT_STEP autoreset and never checks: with SAME_STEP it runs
  and records wrong episodes (199 steps for 200, the last observation taken from the
  next episode). The creator refuses any other ``autoreset_mode`` with a ValueError.
* A runner that starts with a cold numba cache compiles the kernels in its first sample
  (75 to 113 s on 2 cores), past RLlib's default ``sample_timeout_s`` (60 s): its first
  iteration returns no samples, with only a warning. ``python -m apam_gym.warm_up`` (run
  once per machine or image) fills the cache; ``environment_config`` has every runner warm
  its env up when it builds it (``warm_up_runner_env``, RLlib's ``on_environment_created``:
  before any sample is timed) and raises ``sample_timeout_s`` besides, so that a runner on
  a machine the cache missed still returns its samples.
* Each runner is a process of its own: its vector env takes ``num_threads=1`` unless the
  config says otherwise, so that the runners, not their threads, share the cores.

``agents/rllib_ppo.py`` trains PPO with these on a local Ray or, unchanged but for
``--address``, on a cluster (docs/scaling.md).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from gymnasium.vector import AutoresetMode

from apam_gym.envs.apam_vector_env import takes_threads

__all__ = ["ENV_NAME", "SAMPLE_TIMEOUT_S", "env_creator", "environment_config", "register", "warm_up_runner_env"]

# the name ``register`` gives the creator in Ray's registry (config.environment(env=...))
ENV_NAME = "apam_gym"
# seconds a runner's sample may take before RLlib gives up on it: longer than a cold
# compile of the kernels on 2 cores (75 to 113 s measured), RLlib's default being 60
SAMPLE_TIMEOUT_S = 300.0


def env_creator(env_config: dict[str, Any]) -> gym.Env | gym.vector.VectorEnv:
    """The env of an RLlib ``env_config``: ``env_id`` (default ``"apam_gym/Triangle-v0"``)
    with the rest of the config as ``gym.make`` kwargs. With ``num_envs`` in it (RLlib
    adds it for ``gym_env_vectorize_mode="vector_entry_point"``) the native vector env of
    that many trusses, on ``num_threads`` threads (default 1: a runner is a process of
    its own); without, one env (RLlib's ``"sync"`` mode makes its own vector env of them).

    Raises a ValueError for an ``autoreset_mode`` other than NEXT_STEP, which RLlib's
    runners assume."""
    config = dict(env_config)
    env_id = config.pop("env_id", "apam_gym/Triangle-v0")
    mode = config.pop("autoreset_mode", AutoresetMode.NEXT_STEP)
    try:
        mode = AutoresetMode(mode)
    except ValueError:
        mode = None
    if mode is not AutoresetMode.NEXT_STEP:
        raise ValueError(f"env_config.autoreset_mode must be NEXT_STEP (AutoresetMode.NEXT_STEP, 'NextStep'), "
                         f"the only mode RLlib's env runners handle, got {env_config['autoreset_mode']!r}")
    if "num_envs" not in config:
        config.pop("num_threads", None)
        return gym.make(env_id, **config)
    num_envs = config.pop("num_envs")
    if takes_threads(env_id):
        config.setdefault("num_threads", 1)
    return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                        autoreset_mode=AutoresetMode.NEXT_STEP, **config)


def warm_up_runner_env(*, env: Any, **kwargs: Any) -> None:
    """RLlib's ``on_environment_created``: ``apam_gym.warm_up.warm_up_env`` of the runner's
    new env, so that its kernels are compiled (or read from the cache) while the runner is
    built, not in its first timed sample. The runner resets its envs, seeded, before it
    samples."""
    from apam_gym.warm_up import warm_up_env

    warm_up_env(env)


def register(name: str = ENV_NAME) -> str:
    """Register ``env_creator`` with Ray's registry (``ray.tune.register_env``) as ``name``;
    returns ``name``, for ``config.environment(env=...)``."""
    from ray.tune.registry import register_env

    register_env(name, env_creator)
    return name


def environment_config(config: Any, env_id: str = "apam_gym/Triangle-v0", num_envs_per_env_runner: int = 32,
                       **env_kwargs: Any) -> Any:
    """An RLlib ``AlgorithmConfig`` set up for the native vector env of ``env_id``: the
    creator registered and named (``register``), ``env_id`` and ``env_kwargs`` its
    ``env_config``, ``gym_env_vectorize_mode="vector_entry_point"`` with
    ``num_envs_per_env_runner`` trusses per runner, every runner's env warmed up as it is
    built (``warm_up_runner_env``) and ``sample_timeout_s`` past a cold compile. Returns
    ``config``."""
    config.environment(env=register(), env_config={"env_id": env_id, **env_kwargs})
    config.env_runners(num_envs_per_env_runner=num_envs_per_env_runner,
                       gym_env_vectorize_mode="vector_entry_point", sample_timeout_s=SAMPLE_TIMEOUT_S)
    config.callbacks(on_environment_created=warm_up_runner_env)
    return config
