"""PPO baselines (stable-baselines3) on the native vector env: ``python -m agents.ppo``.

    python -m agents.ppo --env apam_gym/Triangle-v0 --seed 0            # train, save
    python -m agents.ppo --env apam_gym/Triangle-v0 --resume agents/models/Triangle-v0/checkpoints/ppo_...zip

Hyperparameters come from ``configs/ppo/apam_gym.yml`` (rl-baselines3-zoo's layout, keyed
by env id). Training runs on ``n_envs`` trusses of the native vector env through the SB3
adapter (``apam_gym.sb3``) under ``VecMonitor`` and ``VecNormalize``, with an
``EvalCallback`` (its own seeded vector env, normalisation synced), a
``CheckpointCallback`` (model and normalisation statistics), an optional tensorboard log
and a progress bar where tqdm and rich are installed; it prints its steps per second. The
output directory gets ``model.zip``, ``vecnormalize.pkl`` and ``training.json`` (the exact
command, seed, steps and wall time).

``PPOPolicy(directory)`` loads a trained model with its normalisation statistics as a
policy for ``apam_gym.evaluate``. SB3 model files and the statistics are pickles: load
only files you trust.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.sb3 import make_sb3_vec_env

__all__ = ["CONFIG", "PPOPolicy", "load_hyperparameters", "main", "train"]

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "ppo" / "apam_gym.yml"
MODELS = Path(__file__).resolve().parent / "models"
# keys of the zoo's layout that are not PPO's own arguments
_ZOO_KEYS = {"n_envs", "n_timesteps", "policy", "normalize", "env_kwargs"}


def load_hyperparameters(env_id: str, path: Path = CONFIG) -> dict[str, Any]:
    """The zoo-layout entry of ``env_id``, with ``policy_kwargs`` evaluated as the zoo does."""
    import torch

    with open(path) as stream:
        table = yaml.safe_load(stream)
    if env_id not in table:
        raise ValueError(f"{path} has no hyperparameters for {env_id!r}; it has {sorted(table)}")
    entry = dict(table[env_id])
    if isinstance(entry.get("policy_kwargs"), str):
        entry["policy_kwargs"] = eval(entry["policy_kwargs"], {"dict": dict, "nn": torch.nn})  # the zoo's format
    if isinstance(entry.get("normalize"), str):
        entry["normalize"] = eval(entry["normalize"], {})
    return entry


def _progress_bar_available() -> bool:
    try:
        import rich  # noqa: F401
        import tqdm  # noqa: F401
    except ImportError:
        return False
    return True


def train(env_id: str, seed: int = 0, timesteps: int | None = None, out: Path | None = None,
          resume: Path | None = None, tensorboard: str | None = None, eval_freq: int = 50_000,
          config: Path = CONFIG, verbose: int = 0) -> dict[str, Any]:
    """Train PPO on ``env_id`` (module docstring); returns the facts written to
    ``training.json``."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CheckpointCallback, EvalCallback
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    entry = load_hyperparameters(env_id, config)
    n_envs = int(entry["n_envs"])
    timesteps = int(entry["n_timesteps"]) if timesteps is None else int(timesteps)
    out = MODELS / env_id.split("/")[-1] if out is None else Path(out)
    out.mkdir(parents=True, exist_ok=True)
    normalize = entry.get("normalize") or {}
    normalize = {"norm_obs": True, "norm_reward": True} if normalize is True else dict(normalize)
    env_kwargs = dict(entry.get("env_kwargs") or {})  # the zoo's key: the training env only
    train_env = VecMonitor(make_sb3_vec_env(env_id, num_envs=n_envs, **env_kwargs))
    train_env.seed(seed)
    eval_env = VecMonitor(make_sb3_vec_env(env_id, num_envs=min(n_envs, 8)))
    eval_env.seed(seed + 10_000)
    kwargs = {k: v for k, v in entry.items() if k not in _ZOO_KEYS}
    if resume is not None:
        stats = Path(resume).with_name(Path(resume).name.replace("ppo_", "ppo_vecnormalize_").replace(".zip", ".pkl"))
        train_env = VecNormalize.load(str(stats), train_env) if stats.exists() else VecNormalize(train_env, **normalize)
        model = PPO.load(str(resume), env=train_env, device="cpu")
    else:
        train_env = VecNormalize(train_env, gamma=kwargs.get("gamma", 0.99), **normalize)
        model = PPO(entry["policy"], train_env, seed=seed, device="cpu", verbose=verbose,
                    tensorboard_log=tensorboard, **kwargs)
    eval_env = VecNormalize(eval_env, training=False, norm_reward=False)
    callbacks = [
        EvalCallback(eval_env, n_eval_episodes=8, eval_freq=max(eval_freq // n_envs, 1),
                     best_model_save_path=str(out / "best"), log_path=str(out / "eval"), verbose=0),
        CheckpointCallback(save_freq=max(eval_freq // n_envs, 1), save_path=str(out / "checkpoints"),
                           save_vecnormalize=True),
    ]
    started = time.perf_counter()
    model.learn(timesteps, callback=callbacks, progress_bar=_progress_bar_available(),
                reset_num_timesteps=resume is None)
    wall = time.perf_counter() - started
    model.save(str(out / "model.zip"))
    train_env.save(str(out / "vecnormalize.pkl"))
    facts = {
        "command": "python -m agents.ppo " + " ".join(sys.argv[1:]) if sys.argv[0].endswith("ppo.py")
        else f"agents.ppo.train({env_id!r}, seed={seed}, timesteps={timesteps})",
        "env_id": env_id, "seed": seed, "timesteps": timesteps, "n_envs": n_envs,
        "wall_seconds": round(wall, 1), "steps_per_second": round(timesteps / wall, 1),
        "machine": f"{platform.machine()}, {platform.python_version()}",
    }
    (out / "training.json").write_text(json.dumps(facts, indent=2) + "\n")
    print(f"trained {env_id}: {timesteps:,} steps in {wall:.1f} s ({timesteps / wall:,.0f} steps/s); "
          f"saved to {out}", flush=True)
    return facts


class PPOPolicy:
    """A trained model and its normalisation statistics as a policy (``predict``).
    Loading unpickles both: only load files you trust."""

    def __init__(self, directory: str | Path) -> None:
        from stable_baselines3 import PPO

        directory = Path(directory)
        self.model = PPO.load(str(directory / "model.zip"), device="cpu")
        import pickle

        with open(directory / "vecnormalize.pkl", "rb") as stream:
            self.statistics = pickle.load(stream)  # a VecNormalize without its venv

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        normalised = self.statistics.normalize_obs(np.asarray(observation, dtype=np.float32))
        action, state = self.model.predict(normalised, state=state, episode_start=episode_start,
                                           deterministic=deterministic)
        return action, state


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m agents.ppo", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="apam_gym/Triangle-v0")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timesteps", type=int, help="default: the config's n_timesteps")
    parser.add_argument("--out", type=Path, help="default: agents/models/<Id-v0>")
    parser.add_argument("--resume", type=Path, help="a checkpoint zip to continue from")
    parser.add_argument("--tensorboard", help="tensorboard log directory")
    parser.add_argument("--eval-freq", type=int, default=50_000, help="steps between evaluations")
    parser.add_argument("--conf-file", type=Path, default=CONFIG)
    args = parser.parse_args(argv)
    train(args.env, args.seed, args.timesteps, args.out, args.resume, args.tensorboard, args.eval_freq,
          args.conf_file)


if __name__ == "__main__":
    main()
