"""Seeded trajectories of every id (``gym.make``, both integrators) and of the native
vector env, recorded before the re-cut of issue 29 and replayed by tests/test_golden.py.

``python -m tests.golden --write`` rewrites ``tests/data/golden.npz`` (only when the physics is
meant to change: say why in the commit). Each run: a fixed seed, uniform random actions
from their own seeded generator, the observations, rewards, truncations and the info
arrays that carry the state (apex position, pressures, lengths, tensions, apex stiffness,
substeps).
"""

from __future__ import annotations

import platform
from pathlib import Path

import gymnasium as gym
import numpy as np

import apam_gym  # noqa: F401  (registers the ids)

PATH = Path(__file__).parent / "data" / "golden.npz"
IDS = ("Single", "Triangle", "Tripod", "Tower")
STEPS = 60
VECTOR_ENVS = 4
INFO_KEYS = ("apex_position", "pressures", "lengths", "tensions", "apex_stiffness", "substeps")
# the single env's runs: (name, kwargs); the adaptive World is slow, so shorter
SINGLE_RUNS = (("batch", {}, STEPS), ("adaptive", {"integrator": "adaptive"}, 20),
               ("goal", {"observation_mode": "goal"}, 20))


def fingerprint() -> str:
    """What bit-for-bit agreement depends on: the CPU numba compiles for and the versions
    of the numeric stack."""
    import numba
    import pymunk

    return (f"{platform.machine()}|{numba.config.CPU_NAME or ''}|{_cpu_model()}|numpy {np.__version__}|"
            f"numba {numba.__version__}|pymunk {pymunk.version}")


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def _flat(observation) -> np.ndarray:
    if isinstance(observation, dict):
        return np.concatenate([np.asarray(observation[k], float).ravel() for k in sorted(observation)])
    return np.asarray(observation, float)


def single_run(env_id: str, kwargs: dict, steps: int, seed: int = 7) -> dict[str, np.ndarray]:
    """One seeded episode of ``gym.make(env_id, **kwargs)``: its arrays by name."""
    env = gym.make(f"apam_gym/{env_id}-v0", **kwargs)
    rng = np.random.default_rng(seed + 1000)
    observation, info = env.reset(seed=seed)
    rows: dict[str, list] = {"obs": [_flat(observation)], "reward": [], "truncated": []}
    for key in INFO_KEYS:
        rows[key] = [np.asarray(info[key], float)]
    for _ in range(steps):
        action = rng.uniform(-1.0, 1.0, env.action_space.shape)
        observation, reward, _terminated, truncated, info = env.step(action)
        rows["obs"].append(_flat(observation))
        rows["reward"].append(float(reward))
        rows["truncated"].append(bool(truncated))
        for key in INFO_KEYS:
            rows[key].append(np.asarray(info[key], float))
    env.close()
    return {key: np.array(value) for key, value in rows.items()}


def vector_run(env_id: str, steps: int = STEPS, seed: int = 11) -> dict[str, np.ndarray]:
    """One seeded run of ``gym.make_vec(env_id, num_envs=VECTOR_ENVS)``."""
    env = gym.make_vec(f"apam_gym/{env_id}-v0", num_envs=VECTOR_ENVS, vectorization_mode="vector_entry_point")
    rng = np.random.default_rng(seed + 1000)
    observation, info = env.reset(seed=seed)
    rows: dict[str, list] = {"obs": [observation.copy()], "reward": [], "truncated": []}
    for key in INFO_KEYS:
        rows[key] = [np.asarray(info[key], float).copy()]
    for _ in range(steps):
        action = rng.uniform(-1.0, 1.0, env.action_space.shape)
        observation, reward, _terminated, truncated, info = env.step(action)
        rows["obs"].append(observation.copy())
        rows["reward"].append(np.asarray(reward, float).copy())
        rows["truncated"].append(np.asarray(truncated).copy())
        for key in INFO_KEYS:
            rows[key].append(np.asarray(info[key], float).copy())
    env.close()
    return {key: np.array(value) for key, value in rows.items()}


def runs() -> dict[str, tuple]:
    """Every recorded run by name: (kind, id, kwargs, steps)."""
    out: dict[str, tuple] = {}
    for env_id in IDS:
        for name, kwargs, steps in SINGLE_RUNS:
            out[f"{env_id}/{name}"] = ("single", env_id, kwargs, steps)
        out[f"{env_id}/vector"] = ("vector", env_id, {}, STEPS)
    return out


def record(name: str) -> dict[str, np.ndarray]:
    kind, env_id, kwargs, steps = runs()[name]
    return single_run(env_id, kwargs, steps) if kind == "single" else vector_run(env_id, steps)


def main(argv: list[str] | None = None) -> None:
    import argparse

    parser = argparse.ArgumentParser(prog="python -m tests.golden", description=__doc__.split("\n\n")[0])
    parser.add_argument("--write", action="store_true", help=f"rewrite {PATH.name} (the physics meant to change)")
    if not parser.parse_args(argv).write:
        parser.error("nothing done: pass --write to rewrite the recorded trajectories")
    arrays = {"fingerprint": np.array(fingerprint())}
    for name in runs():
        for key, value in record(name).items():
            arrays[f"{name}/{key}"] = value
        print("recorded", name)
    PATH.parent.mkdir(exist_ok=True)
    np.savez_compressed(PATH, **arrays)
    print("wrote", PATH)


if __name__ == "__main__":
    main()
