"""PPO baselines (stable-baselines3) on the native vector env: ``python -m agents.ppo``.

    python -m agents.ppo --env apam_gym/Triangle-v0 --seed 0            # train, save
    python -m agents.ppo --env apam_gym/Triangle-v0 --resume agents/models/Triangle-v0/checkpoints/ppo_500000_steps.zip

Hyperparameters come from ``configs/ppo/apam_gym.yml`` (rl-baselines3-zoo's layout, keyed
by env id). Training runs on ``n_envs`` trusses of the native vector env through the SB3
adapter (``apam_gym.integrations.sb3``) under ``VecMonitor`` and ``VecNormalize``, with an
``EvalCallback`` (its own seeded vector env, normalisation synced), a
``CheckpointCallback`` (model and normalisation statistics), an optional tensorboard log
and a progress bar where tqdm and rich are installed; it prints its steps per second. The
output directory gets ``model.zip``, ``vecnormalize.pkl`` and ``training.json`` (the exact
command, seed, steps and wall time).

What makes the default task learnable in 1M steps (seed 0, success over 20 seeded
episodes; docs/controllers.md has the results, CHANGELOG.md the history):
- a pressure-rate layer, the config's ``vec_env_wrapper``
  ``apam_gym.integrations.sb3.PressureRateVecEnv``. The policy moves a held command, both chambers
  of an APAM together or its gap ``p_out - p_in`` by a factor, and observes it. A zero
  action holds the command, which starts at the standing one. At a given length the
  axial stiffness is proportional to the gap, so the second action moves
  ln(stiffness), the scale of the observation's stiffness error. Single-v0's APAM holds
  its 200 g with a few kPa, in a band about 3 % of the inner chamber's range wide, and a
  load nearly across its guide asks for a gap of a few Pa. Under absolute actions PPO
  learned position or stiffness there but not both: 0 % to 5 % (Triangle-v0 90 %,
  Tripod-v0 10 %);
- gamma 0.9 (0.98 before): every 0.5 s a new random load makes the future beyond the
  current one noise;
- a training stiffness weight of 3 (the config's ``env_kwargs``; evaluation keeps the
  task's 0.5). Under the task's weight the policy holds the truss too stiff, the cheap
  way to resist the loads.
Training uses one torch thread: a fixed float order makes a seed's model repeatable. A
config whose ``policy`` is ``MlpLstmPolicy`` trains sb3-contrib's RecurrentPPO instead
(configs/ppo/robust_lstm.yml).

``PPOPolicy(directory)`` loads a trained model with its normalisation statistics as a
policy for ``apam_gym.evaluate`` (with its command layer, when ``training.json`` names
one). SB3 model files and the statistics are pickles: load only files you trust.
"""

from __future__ import annotations

import argparse
import importlib
import json
import platform
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.envs.apam_vector_env import takes_threads
from apam_gym.integrations.sb3 import PressureRateCommand, PressureRateVecEnv, make_sb3_vec_env

__all__ = ["CONFIG", "PPOPolicy", "config_callbacks", "load_hyperparameters", "main", "train", "wrap_vec_env"]

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "ppo" / "apam_gym.yml"
MODELS = Path(__file__).resolve().parent / "models"
CHECKPOINT_PREFIX = "ppo"
# a config's recurrent policy (sb3-contrib's RecurrentPPO) by its policy name
RECURRENT_POLICIES = {"MlpLstmPolicy"}
# keys of the zoo's layout that are not PPO's own arguments
ZOO_KEYS = {"n_envs", "n_timesteps", "policy", "normalize", "env_kwargs", "callback", "vec_env_wrapper"}


def linear_schedule(initial: float) -> Any:
    """The zoo's ``lin_<value>``: from ``initial`` at the start to 0 at the end of training
    (SB3 calls a schedule with the progress remaining, 1 -> 0)."""
    def schedule(progress_remaining: float) -> float:
        return progress_remaining * initial

    return schedule


def load_hyperparameters(env_id: str, path: Path = CONFIG) -> dict[str, Any]:
    """The zoo-layout entry of ``env_id``, with ``policy_kwargs`` evaluated and
    ``lin_<value>`` schedules built as the zoo does."""
    with open(path) as stream:
        table = yaml.safe_load(stream)
    if env_id not in table:
        raise ValueError(f"{path} has no hyperparameters for {env_id!r}; it has {sorted(table)}")
    entry = dict(table[env_id])
    if isinstance(entry.get("policy_kwargs"), str):
        entry["policy_kwargs"] = eval(entry["policy_kwargs"], {"dict": dict, "nn": torch.nn})  # the zoo's format
    if isinstance(entry.get("normalize"), str):
        entry["normalize"] = eval(entry["normalize"], {})
    for key in ("learning_rate", "clip_range", "clip_range_vf"):
        value = entry.get(key)
        if isinstance(value, str):
            if not value.startswith("lin_"):
                raise ValueError(f"{key} must be a number or lin_<number>, got {value!r}")
            entry[key] = linear_schedule(float(value[len("lin_"):]))
    return entry


def _named_classes(names: Any, key: str) -> list[tuple[Any, dict[str, Any]]]:
    """The classes a config entry names under ``key``, as rl-baselines3-zoo reads them: a
    fully qualified class name, or a list of names or ``{name: kwargs}``; with their kwargs."""
    if not names:
        return []
    classes = []
    for name in names if isinstance(names, list) else [names]:
        kwargs: dict[str, Any] = {}
        if isinstance(name, dict):
            if len(name) != 1:
                raise ValueError(f"a {key} entry must be one class name with its kwargs, got {name!r}")
            (name, kwargs), = name.items()
        module, _, attribute = name.rpartition(".")
        if not module:
            raise ValueError(f"{key} must be a fully qualified class name (module.Class), got {name!r}")
        classes.append((getattr(importlib.import_module(module), attribute), dict(kwargs or {})))
    return classes


def config_callbacks(entry: dict[str, Any]) -> list[BaseCallback]:
    """The callbacks a config entry names under ``callback``, built as rl-baselines3-zoo
    builds them."""
    return [cls(**kwargs) for cls, kwargs in _named_classes(entry.get("callback"), "callback")]


def wrap_vec_env(venv: VecEnv, wrappers: Any) -> VecEnv:
    """``venv`` inside the VecEnvWrappers a config entry names under ``vec_env_wrapper``
    (the zoo's key and format), the first innermost."""
    for cls, kwargs in _named_classes(wrappers, "vec_env_wrapper"):
        venv = cls(venv, **kwargs)
    return venv


def algorithm_class(name: str) -> type:
    """SB3's ``PPO``, or sb3-contrib's ``RecurrentPPO`` (``name`` ``"RecurrentPPO"``: the
    algorithm of a config whose policy is in ``RECURRENT_POLICIES``)."""
    if name == "PPO":
        return PPO
    if name == "RecurrentPPO":
        try:
            from sb3_contrib import RecurrentPPO
        except ImportError as error:
            raise ImportError("a recurrent policy needs sb3-contrib: pip install 'apam_gym[train]'") from error
        return RecurrentPPO
    raise ValueError(f"algorithm must be 'PPO' or 'RecurrentPPO', got {name!r}")


def checkpoint_statistics(checkpoint: Path) -> Path:
    """The normalisation statistics CheckpointCallback saved with ``checkpoint``
    (``ppo_<n>_steps.zip`` -> ``ppo_vecnormalize_<n>_steps.pkl``); a resumed model needs
    the statistics it was trained with, so a missing file is an error."""
    prefix = CHECKPOINT_PREFIX + "_"
    if not (checkpoint.name.startswith(prefix) and checkpoint.suffix == ".zip"):
        raise ValueError(f"--resume takes a checkpoint {prefix}<n>_steps.zip, got {checkpoint}")
    stats = checkpoint.with_name(checkpoint.name.replace(prefix, prefix + "vecnormalize_", 1)).with_suffix(".pkl")
    if not stats.exists():
        raise FileNotFoundError(f"no normalisation statistics {stats} next to the checkpoint {checkpoint}")
    return stats


def _progress_bar_available() -> bool:
    try:
        import rich  # noqa: F401
        import tqdm  # noqa: F401
    except ImportError:
        return False
    return True


def train(env_id: str, seed: int = 0, timesteps: int | None = None, out: Path | None = None,
          resume: Path | None = None, tensorboard: str | None = None, eval_freq: int = 50_000,
          config: Path = CONFIG, verbose: int = 0, threads: int = 1) -> dict[str, Any]:
    """Train PPO on ``env_id`` (module docstring); returns the facts written to
    ``training.json``. ``threads``: torch's threads. One by default: networks this small
    gain nothing from more, and a fixed count fixes the float order of the updates, so a
    seed gives the same model on any machine (it changed the result between runs before)."""
    if not isinstance(threads, int) or isinstance(threads, bool) or threads < 1:
        raise ValueError(f"threads must be an integer >= 1, got {threads!r}")
    torch.set_num_threads(threads)
    entry = load_hyperparameters(env_id, config)
    n_envs = int(entry["n_envs"])
    timesteps = int(entry["n_timesteps"]) if timesteps is None else int(timesteps)
    out = MODELS / env_id.split("/")[-1] if out is None else Path(out)
    out.mkdir(parents=True, exist_ok=True)
    normalize = entry.get("normalize") or {}
    normalize = {"norm_obs": True, "norm_reward": True} if normalize is True else dict(normalize)
    env_kwargs = dict(entry.get("env_kwargs") or {})  # the zoo's key: the training env only
    wrappers = entry.get("vec_env_wrapper")
    # (torch on `threads` threads, one by default: the env's own can then take the other cores)
    threading = {"num_threads": None} if takes_threads(env_id) else {}
    train_env = wrap_vec_env(VecMonitor(make_sb3_vec_env(env_id, num_envs=n_envs, **threading, **env_kwargs)),
                             wrappers)
    train_env.seed(seed)
    eval_env = wrap_vec_env(VecMonitor(make_sb3_vec_env(env_id, num_envs=min(n_envs, 8))), wrappers)
    eval_env.seed(seed + 10_000)
    kwargs = {k: v for k, v in entry.items() if k not in ZOO_KEYS}
    algorithm = "RecurrentPPO" if entry["policy"] in RECURRENT_POLICIES else "PPO"
    if resume is not None:
        stats = checkpoint_statistics(Path(resume))
        train_env = VecNormalize.load(str(stats), train_env)
        model = algorithm_class(algorithm).load(str(resume), env=train_env, device="cpu")
    else:
        train_env = VecNormalize(train_env, gamma=kwargs.get("gamma", 0.99), **normalize)
        model = algorithm_class(algorithm)(entry["policy"], train_env, seed=seed, device="cpu", verbose=verbose,
                    tensorboard_log=tensorboard, **kwargs)
    eval_env = VecNormalize(eval_env, training=False, norm_reward=False)
    callbacks = [
        EvalCallback(eval_env, n_eval_episodes=8, eval_freq=max(eval_freq // n_envs, 1),
                     best_model_save_path=str(out / "best"), log_path=str(out / "eval"), verbose=0),
        CheckpointCallback(save_freq=max(eval_freq // n_envs, 1), save_path=str(out / "checkpoints"),
                           name_prefix=CHECKPOINT_PREFIX, save_vecnormalize=True),
        *config_callbacks(entry),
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
        "env_id": env_id, "algorithm": algorithm, "seed": seed, "timesteps": timesteps, "n_envs": n_envs,
        "torch_threads": threads,
        "vec_env_wrapper": wrappers,
        "wall_seconds": round(wall, 1), "steps_per_second": round(timesteps / wall, 1),
        "machine": f"{platform.machine()}, {platform.python_version()}",
    }
    (out / "training.json").write_text(json.dumps(facts, indent=2) + "\n")
    print(f"trained {env_id}: {timesteps:,} steps in {wall:.1f} s ({timesteps / wall:,.0f} steps/s); "
          f"saved to {out}", flush=True)
    return facts


class PPOPolicy:
    """A trained model and its normalisation statistics as a policy (``predict``).
    Loading unpickles both: only load files you trust.

    A model trained inside ``PressureRateVecEnv`` (its ``training.json`` says so) gets the
    same command layer here: ``predict`` keeps the command as the policy's ``state``,
    restarts it at each ``episode_start`` and returns it as the env's action. Callers
    must pass the returned state back in, as SB3's recurrent policies require; a
    directory without ``training.json`` has no layer. A layer with ``error_decay`` keeps
    its error integral in the state too (a pair: the command, the integral). A recurrent
    model (RecurrentPPO: ``training.json``'s ``algorithm``) adds its LSTM state, restarted
    at ``episode_start`` as the command is (the state is then the pair of the layer's state
    and the LSTM's)."""

    def __init__(self, directory: str | Path) -> None:
        directory = Path(directory)
        import pickle

        with open(directory / "vecnormalize.pkl", "rb") as stream:
            self.statistics = pickle.load(stream)  # a VecNormalize without its venv
        facts_file = directory / "training.json"
        facts = json.loads(facts_file.read_text()) if facts_file.exists() else {}
        algorithm = facts.get("algorithm", "PPO")  # (runs before it was recorded: PPO)
        self.recurrent = algorithm == "RecurrentPPO"
        self.model = algorithm_class(algorithm).load(str(directory / "model.zip"), device="cpu")
        self.layer: PressureRateCommand | None = None
        for cls, kwargs in _named_classes(facts.get("vec_env_wrapper"), "vec_env_wrapper"):
            if cls is not PressureRateVecEnv:
                raise ValueError(f"PPOPolicy cannot apply the vec_env_wrapper {cls.__name__} of {directory}")
            env = gym.make(facts["env_id"])
            self.layer = PressureRateCommand(env.unwrapped.pneumatics, **kwargs)
            env.close()

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        observation = np.asarray(observation, dtype=np.float32)
        if self.layer is None:
            normalised = self.statistics.normalize_obs(observation)
            return self.model.predict(normalised, state=state, episode_start=episode_start,
                                      deterministic=deterministic)
        batch = observation.reshape(-1, observation.shape[-1])
        integrating = self.layer.error_decay is not None
        memory = None  # a recurrent policy's LSTM state
        if state is None:
            command, integral = np.repeat(self.layer.start[None], len(batch), axis=0), None
        else:
            if self.recurrent:
                state, memory = state
            command, integral = (np.array(state[0]), np.array(state[1])) if integrating else (np.array(state), None)
        started = np.full(len(batch), state is None)
        if episode_start is not None:
            started |= np.asarray(episode_start, dtype=bool).reshape(-1)
        command[started] = self.layer.start
        if integrating:  # an episode's first observation starts its integral
            integral = self.layer.integrate(None if integral is None else np.where(started[:, None], 0.0, integral),
                                            batch)
        layered = self.layer.observe(batch, command, integral)
        action, memory = self.model.predict(self.statistics.normalize_obs(layered), state=memory,
                                            episode_start=started, deterministic=deterministic)
        command = self.layer.advance(command, action)
        state = (command, integral) if integrating else command
        if self.recurrent:
            state = (state, memory)
        return command.reshape(*observation.shape[:-1], -1).copy(), state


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
    parser.add_argument("--threads", type=int, default=1, help="torch threads (train's docstring)")
    args = parser.parse_args(argv)
    train(args.env, args.seed, args.timesteps, args.out, args.resume, args.tensorboard, args.eval_freq,
          args.conf_file, threads=args.threads)


if __name__ == "__main__":
    main()
