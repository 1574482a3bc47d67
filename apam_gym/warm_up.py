"""``python -m apam_gym.warm_up``: compile the package's numba kernels into their on-disk
cache ahead of time, once per machine or image.

A process that finds the cache cold compiles the kernels in its first reset and step:
about a minute on 2 cores, in every process that starts cold (each Ray runner, each SB3
``SubprocVecEnv`` worker). Run this once where the package is installed (a cluster
node's image, a container's build) and every later process reads the kernels from the
cache in milliseconds. ``warm_up_env`` does the same inside a process, for one env
(``apam_gym.integrations.rllib.warm_up_runner_env`` runs it when a runner builds its env,
before the runner's first sample is timed).

It steps every registered id's single env and native vector env (two trusses) a few
steps with random actions, and prints the seconds each took: a cold cache takes tens of
seconds for the first, a warm one milliseconds.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import gymnasium as gym

__all__ = ["warm_up", "warm_up_env"]

_STEPS = 3


def warm_up_env(env: gym.Env | gym.vector.VectorEnv, seed: int = 0) -> None:
    """Reset ``env`` and take a few random steps: every kernel its reset and step use is
    compiled (or read from the cache). The env is left mid-episode: reset it after."""
    env.reset(seed=seed)
    space = env.action_space
    space.seed(seed)
    for _ in range(_STEPS):
        env.step(space.sample())


def warm_up(env_ids: Sequence[str] | None = None) -> list[tuple[str, float]]:
    """``warm_up_env`` of each id's single env and two-truss vector env (every registered
    id when None); the seconds each id took, in order."""
    from apam_gym import ENVIRONMENTS

    ids = list(env_ids) if env_ids is not None else [*(f"apam_gym/{name}-v0" for name in ENVIRONMENTS),
                                                      "apam_gym/Bender-v0"]
    spent = []
    for env_id in ids:
        started = time.perf_counter()
        for env in (gym.make(env_id), gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point")):
            warm_up_env(env)
            env.close()
        spent.append((env_id, time.perf_counter() - started))
    return spent


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m apam_gym.warm_up", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", action="append", help="an id to warm up (repeatable; default: every registered id)")
    args = parser.parse_args(argv)
    total = 0.0
    for env_id, seconds in warm_up(args.env):
        total += seconds
        print(f"{env_id}: {seconds:.1f} s", flush=True)
    print(f"compiled kernels ready in numba's cache ({total:.1f} s)")



if __name__ == "__main__":
    main()
