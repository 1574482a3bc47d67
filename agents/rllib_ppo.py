"""RLlib PPO (new API stack) on the native vector env: ``python -m agents.rllib_ppo``.

    python -m apam_gym.warm_up                                    # once per machine or image
    python -m agents.rllib_ppo --env apam_gym/Triangle-v0 --iterations 20
    ray start --head && python -m agents.rllib_ppo --address auto # a cluster: the same script
    python -m agents.rllib_ppo bench --docs                       # sampled env steps/s

Needs the ``rllib`` extra (``pip install torch==2.13.0 && pip install -e ".[rllib]"``, in
an environment of its own: ``ray[rllib]`` pins gymnasium 1.2.2). Hyperparameters come from
``configs/rllib/ppo.yml`` (keyed by env id); each runner holds one native vector env of
``num_envs_per_env_runner`` trusses (``apam_gym.integrations.rllib``). Every iteration
prints the env steps sampled, the sampling rate and the mean episode return and length;
``--out`` saves the algorithm's checkpoint at the end.

Every finished episode is checked where it is sampled (``check_episode``, an
``on_episode_end`` callback): its length against the env's ``max_episode_steps`` and
its return against the sum of the rewards the env put in its infos
(``info["reward_terms"]``), which RLlib does not read. The largest deviations are in each
iteration's results (``EPISODE_CHECKS``) and printed: a runner that mixed up two
episodes (RLlib under SAME_STEP autoreset) would show there.

``bench`` prints sampled env steps/s of 1 and 2 runners through the native vector env
(``gym_env_vectorize_mode="vector_entry_point"``) against RLlib's default ``"sync"``
(gymnasium's ``SyncVectorEnv`` of single envs), and RLlib's share of a runner's sampling
time: one minus the rate over the rate of the same env stepped alone with random actions
in this process; ``--docs [PAGE]`` writes the table into docs/scaling.md (or PAGE).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

from apam_gym.reports.docs_tables import add_docs_option, capture, check_block, command_line, write_block

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "rllib" / "ppo.yml"
# `bench --docs`: the page and the block its table goes into
DOCS_PAGE, DOCS_BLOCK = "docs/scaling.md", "rllib:bench"
# the results' keys of check_episode's metrics (under results["env_runners"])
EPISODE_CHECKS = ("apam_episode_length_min", "apam_episode_length_max", "apam_return_error_max")


def load_hyperparameters(env_id: str, path: Path = CONFIG) -> dict[str, Any]:
    """``path``'s entry for ``env_id`` (a KeyError naming the ids it has otherwise)."""
    entries = yaml.safe_load(Path(path).read_text())
    if env_id not in entries:
        raise KeyError(f"{path} has no entry for {env_id!r}; it has {sorted(entries)}")
    return entries[env_id]


def check_episode(*, episode, prev_episode_chunks=(), metrics_logger=None, **kwargs) -> None:
    """``on_episode_end``: log the episode's length and how far its return is from the sum
    of its infos' reward terms (module docstring). Chunks of an episode sampled over
    several calls come in ``prev_episode_chunks``; each chunk's first info repeats the
    previous chunk's last."""
    chunks = [*prev_episode_chunks, episode]
    length = sum(len(chunk) for chunk in chunks)
    returned = sum(float(chunk.get_return()) for chunk in chunks)
    from_infos = sum(float(sum(info["reward_terms"].values())) for chunk in chunks
                     for info in list(chunk.get_infos())[1:])
    metrics_logger.log_value("apam_episode_length_min", length, reduce="min")
    metrics_logger.log_value("apam_episode_length_max", length, reduce="max")
    metrics_logger.log_value("apam_return_error_max", abs(returned - from_infos), reduce="max")


def build_config(env_id: str, seed: int = 0, conf_file: Path = CONFIG, num_env_runners: int | None = None,
                 num_envs_per_env_runner: int | None = None, vectorize_mode: str = "vector_entry_point",
                 training: dict | None = None) -> Any:
    """The ``PPOConfig`` of ``env_id``'s entry in ``conf_file``; the runners, their trusses
    and the training keywords overridable."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    from apam_gym.integrations.rllib import environment_config

    entry = load_hyperparameters(env_id, conf_file)
    runners = dict(entry.get("env_runners") or {})
    runners["num_env_runners"] = runners.get("num_env_runners", 2) if num_env_runners is None else num_env_runners
    if num_envs_per_env_runner is not None:
        runners["num_envs_per_env_runner"] = num_envs_per_env_runner
    config = environment_config(PPOConfig(), env_id, runners.pop("num_envs_per_env_runner", 32),
                                **(entry.get("env_kwargs") or {}))
    config.env_runners(gym_env_vectorize_mode=vectorize_mode, **runners)
    config.training(**{**(entry.get("training") or {}), **(training or {})})
    config.rl_module(model_config=DefaultModelConfig(**(entry.get("model") or {})))
    config.callbacks(on_episode_end=check_episode)
    config.debugging(seed=seed)
    return config


def _iteration_line(iteration: int, results: dict, seconds: float) -> str:
    runners = results.get("env_runners", {})
    sampled = runners.get("num_env_steps_sampled", 0)
    checks = ", ".join(f"{key.removeprefix('apam_')} {runners[key]:.3g}" for key in EPISODE_CHECKS if key in runners)
    return (f"iteration {iteration}: {sampled:,.0f} env steps sampled ({sampled / seconds:,.0f}/s of the iteration's "
            f"{seconds:.1f} s), episode return mean {runners.get('episode_return_mean', float('nan')):.2f}, "
            f"length mean {runners.get('episode_len_mean', float('nan')):.0f}; checks: {checks or 'no episode ended'}")


def train(env_id: str, iterations: int, seed: int = 0, address: str | None = None, conf_file: Path = CONFIG,
          num_env_runners: int | None = None, num_envs_per_env_runner: int | None = None,
          out: Path | None = None, training: dict | None = None) -> list[dict]:
    """``iterations`` PPO iterations on ``env_id`` on the Ray at ``address`` (None: a local
    one this call starts and stops); each iteration's results, in order."""
    import ray

    started_ray = not ray.is_initialized()
    if started_ray:
        ray.init(address=address)
    try:
        algo = build_config(env_id, seed, conf_file, num_env_runners, num_envs_per_env_runner,
                            training=training).build_algo()
        history = []
        for iteration in range(1, iterations + 1):
            started = time.perf_counter()
            results = algo.train()
            print(_iteration_line(iteration, results, time.perf_counter() - started), flush=True)
            history.append(results)
        if out is not None:
            print(f"checkpoint saved to {algo.save_to_path(str(Path(out).resolve()))}")
        algo.stop()
        return history
    finally:
        if started_ray:
            ray.shutdown()


def _alone_rate(env_id: str, num_envs: int, vectorize_mode: str, steps: int, env_kwargs: dict) -> float:
    """Env steps/s of a runner's env, built as RLlib builds it, stepped alone here with
    random actions."""
    from apam_gym.integrations.rllib import env_creator

    if vectorize_mode == "vector_entry_point":
        env = env_creator({"env_id": env_id, "num_envs": num_envs, **env_kwargs})
    else:
        env = gym.vector.SyncVectorEnv([lambda: env_creator({"env_id": env_id, **env_kwargs})] * num_envs)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = [rng.uniform(-1, 1, env.action_space.shape).astype(np.float32) for _ in range(64)]
    for action in actions[:5]:
        env.step(action)
    started = time.perf_counter()
    for j in range(steps):
        env.step(actions[j % 64])
    env.close()
    return steps * num_envs / (time.perf_counter() - started)


def bench(env_id: str = "apam_gym/Triangle-v0", num_envs: int = 32, runners: Sequence[int] = (1, 2),
          samples: int = 3, steps_per_runner: int = 6400, conf_file: Path = CONFIG) -> list[dict]:
    """Sampled env steps/s (module docstring): per vectorize mode and runner count, the
    median over ``samples`` timed ``sample()`` rounds of ``steps_per_runner`` env steps per
    runner, after one untimed round (the runners' first sample)."""
    import ray
    from ray.rllib.execution.rollout_ops import synchronous_parallel_sample

    entry = load_hyperparameters(env_id, conf_file)
    env_kwargs = entry.get("env_kwargs") or {}
    rows = []
    ray.init()
    try:
        for mode in ("vector_entry_point", "sync"):
            alone = _alone_rate(env_id, num_envs, mode, max(steps_per_runner // num_envs, 20), env_kwargs)
            for count in runners:
                algo = build_config(env_id, 0, conf_file, count, num_envs, mode).build_algo()
                group = algo.env_runner_group

                def sample(group=group, count=count) -> None:
                    synchronous_parallel_sample(worker_set=group, max_env_steps=steps_per_runner * count,
                                                _uses_new_env_runners=True)

                sample()
                rates = []
                for _ in range(samples):
                    started = time.perf_counter()
                    sample()
                    rates.append(steps_per_runner * count / (time.perf_counter() - started))
                algo.stop()
                rate = statistics.median(rates)
                rows.append({"mode": mode, "runners": count, "num_envs": num_envs, "steps_per_second": rate,
                             "alone_steps_per_second": alone, "rllib_share": 1 - rate / count / alone})
    finally:
        ray.shutdown()
    return rows


def format_bench_table(env_id: str, rows: Sequence[dict]) -> str:
    lines = [f"| `{env_id}` vectorize mode | runners | envs per runner | sampled env steps/s | against 1 runner "
             "| the runner's env alone (steps/s) | RLlib's share of a runner's time |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    first = {row["mode"]: row["steps_per_second"] for row in rows if row["runners"] == 1}
    for row in rows:
        ratio = row["steps_per_second"] / first[row["mode"]] if row["mode"] in first else float("nan")
        lines.append(f"| `{row['mode']}` | {row['runners']} | {row['num_envs']} | {row['steps_per_second']:,.0f} | "
                     f"{ratio:.2f}x | {row['alone_steps_per_second']:,.0f} | {100 * row['rllib_share']:.0f} % |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m agents.rllib_ppo", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("command", nargs="?", choices=("train", "bench"), default="train")
    parser.add_argument("--env", default="apam_gym/Triangle-v0")
    parser.add_argument("--iterations", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--address", help="a Ray cluster's address ('auto': the one `ray start` started); "
                                          "default: a local Ray of this process")
    parser.add_argument("--env-runners", type=int, help="default: the config's num_env_runners")
    parser.add_argument("--envs-per-runner", type=int, help="default: the config's num_envs_per_env_runner")
    parser.add_argument("--conf-file", type=Path, default=CONFIG)
    parser.add_argument("--out", type=Path, help="save the algorithm's checkpoint here at the end")
    add_docs_option(parser, DOCS_PAGE)
    args = parser.parse_args(argv)
    if args.command == "bench":
        if args.docs is not None:
            check_block(args.docs, DOCS_BLOCK)
        with capture(args.docs is not None) as printed:
            print(format_bench_table(args.env, bench(args.env, args.envs_per_runner or 32, conf_file=args.conf_file)))
        if printed is not None:
            write_block(args.docs, DOCS_BLOCK, printed.getvalue(), command_line(parser.prog, argv))
        return
    if args.docs is not None:
        parser.error("--docs is bench's (the table it prints)")
    train(args.env, args.iterations, args.seed, args.address, args.conf_file, args.env_runners,
          args.envs_per_runner, args.out)


if __name__ == "__main__":
    main()
