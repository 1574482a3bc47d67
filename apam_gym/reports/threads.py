"""The native vector env on several threads (``apam_gym.sim.shards``) against one
(``python -m apam_gym.reports.bench threads``): env steps per second of the same
seeded random actions at 1 to the available cores' threads, timed in turn in every
repeat, and each rate's median ratio to one thread's; the machine's own ceiling for
workers (``process_row``: processes that share nothing, together against one alone); and
the env's time in an SB3 PPO run (``speed.training_share``) on 1 and 2 threads, with torch
on one thread and on its default (one per core), where torch's idle threads compete for
the cores.
"""

from __future__ import annotations

import multiprocessing
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass

import gymnasium as gym

from apam_gym.reports.speed import _action_pool, training_share
from apam_gym.sim.shards import available_cores

__all__ = ["THREAD_SIZES", "ProcessRow", "ThreadRow", "TrainingThreadRow", "format_process_table",
           "format_thread_table", "format_training_thread_table", "process_row", "thread_counts", "thread_rows",
           "training_thread_rows"]


# the batch sizes and thread counts of the threaded rows (``thread_rows``): PPO's 64 and the
# largest of VECTOR_SIZES; one thread and every count up to the cores (at least 2)
THREAD_SIZES = (64, 256)


def thread_counts() -> tuple[int, ...]:
    """1 to the available cores (at least 1 and 2)."""
    return tuple(range(1, max(2, available_cores()) + 1))


@dataclass(frozen=True)
class ThreadRow:
    """Throughput of the native vector env of one id at one batch size on ``num_threads``
    threads (``apam_gym.sim.shards``), against one thread in the same run."""

    env_id: str
    num_envs: int
    num_threads: int
    steps_per_second: float  # env steps (trusses x vector steps) per second, the median
    speedup: float  # the median over repeats of the rate over one thread's, timed beside it


def _warmed_env(env_id: str, num_envs: int, num_threads: int, seed: int):
    """``gym.make_vec(env_id, num_envs, num_threads=...)`` reset at ``seed`` and stepped 5
    times, with its seeded random actions (``speed._action_pool``): ready to be timed."""
    env = gym.make_vec(env_id, num_envs=num_envs, num_threads=num_threads)
    pool = _action_pool(env.action_space, seed)
    env.reset(seed=seed)
    for _ in range(5):
        env.step(next(pool))
    return env, pool


def _env_steps_per_second(env: gym.vector.VectorEnv, pool, steps: int) -> float:
    """Env steps (trusses x vector steps) per second of ``steps`` vector steps of ``pool``'s actions."""
    start = time.perf_counter()
    for _ in range(steps):
        env.step(next(pool))
    return steps * env.num_envs / (time.perf_counter() - start)


def thread_rows(env_id: str, num_envs: int, counts: Sequence[int], steps: int = 100, repeats: int = 5,
                seed: int = 0) -> list[ThreadRow]:
    """``gym.make_vec(env_id, num_envs, num_threads=k)`` for every k of ``counts``, the same
    seeded random actions, timed in turn in every repeat (interleaved: the machine's
    phases move every rate, not the ratios)."""
    warmed = {k: _warmed_env(env_id, num_envs, k, seed) for k in counts}
    rates: dict[int, list[float]] = {k: [] for k in counts}
    for _ in range(repeats):
        for k, (env, pool) in warmed.items():
            rates[k].append(_env_steps_per_second(env, pool, steps))
    for env, _ in warmed.values():
        env.close()
    base = rates[counts[0]]
    return [ThreadRow(env_id, num_envs, k, statistics.median(rates[k]),
                      statistics.median(r / b for r, b in zip(rates[k], base, strict=True))) for k in counts]


def format_thread_table(rows: Sequence[ThreadRow]) -> str:
    lines = [
        f"| env id | trusses | threads | env steps/s | against 1 thread (cores: {available_cores()}) |",
        "|---|---:|---:|---:|---:|",
    ]
    for row in rows:
        lines.append(f"| `{row.env_id}` | {row.num_envs} | {row.num_threads} | {row.steps_per_second:,.0f} | "
                     f"{row.speedup:.2f}x |")
    return "\n".join(lines)


@dataclass(frozen=True)
class ProcessRow:
    """``processes`` processes, each stepping a one-thread vector env of ``num_envs``
    trusses of its own, together against one of them alone (``process_row``): workers
    that share nothing (no GIL, no serial part, no hand-over), so their ratio is the
    most any worker scheme can reach on this machine."""

    env_id: str
    num_envs: int
    processes: int
    steps_per_second: float  # the processes' env steps per second together, the median
    speedup: float  # the median over rounds of that rate over one process's alone, timed beside it


def _process_worker(env_id: str, num_envs: int, steps: int, seed: int, connection) -> None:
    """A ``process_row`` worker: its env warmed up, then ``steps`` timed vector steps
    (the rate sent back) each time it is told to go on, until told to stop."""
    import apam_gym  # noqa: F401  (registers the ids in a spawned process)

    env, pool = _warmed_env(env_id, num_envs, 1, seed)
    connection.send(None)
    while connection.recv():
        connection.send(_env_steps_per_second(env, pool, steps))
    env.close()


def process_row(env_id: str, num_envs: int, processes: int = 2, steps: int = 100, rounds: int = 15,
                seed: int = 0) -> ProcessRow:
    """``processes`` spawned processes (``_process_worker``), each with its own vector env
    and seeded actions; every round times one of them alone (in turn), then all together:
    interleaved, so that the machine's phases move both rates, not their ratio."""
    if processes < 2:
        raise ValueError(f"processes must be at least 2 (to compare with one alone), got {processes!r}")
    context = multiprocessing.get_context("spawn")  # (a fork would copy the caller's threads and state)
    pipes = [context.Pipe() for _ in range(processes)]
    workers = [context.Process(target=_process_worker, args=(env_id, num_envs, steps, seed + j, child), daemon=True)
               for j, (_, child) in enumerate(pipes)]
    for worker in workers:
        worker.start()
    together: list[float] = []
    ratios: list[float] = []
    try:
        for parent, _ in pipes:
            parent.recv()  # (built and warmed up)
        for r in range(rounds):
            alone = pipes[r % processes][0]
            alone.send(True)
            rate = alone.recv()
            for parent, _ in pipes:
                parent.send(True)
            together.append(sum(parent.recv() for parent, _ in pipes))
            ratios.append(together[-1] / rate)
    finally:
        for (parent, _), worker in zip(pipes, workers, strict=True):
            if worker.is_alive():
                parent.send(False)
            worker.join(timeout=60)
            if worker.is_alive():
                worker.terminate()
    return ProcessRow(env_id, num_envs, processes, statistics.median(together), statistics.median(ratios))


def format_process_table(rows: Sequence[ProcessRow]) -> str:
    lines = ["| env id | trusses a process | processes | env steps/s together | "
             f"against 1 alone (cores: {available_cores()}) |",
             "|---|---:|---:|---:|---:|"]
    for row in rows:
        lines.append(f"| `{row.env_id}` | {row.num_envs} | {row.processes} | {row.steps_per_second:,.0f} | "
                     f"{row.speedup:.2f}x |")
    return "\n".join(lines)


@dataclass(frozen=True)
class TrainingThreadRow:
    """The env's seconds in an SB3 PPO run on ``num_threads`` env threads, torch on
    ``torch_threads`` (the median of the repeats)."""

    env_id: str
    num_envs: int
    timesteps: int
    torch_threads: int
    num_threads: int
    env_seconds: float
    wall_seconds: float


def training_thread_rows(env_id: str = "apam_gym/Tower-v0", num_envs: int = 64, timesteps: int = 8192,
                         repeats: int = 3) -> list[TrainingThreadRow]:
    """``speed.training_share`` at 1 and 2 env threads (in turn in every repeat), torch on
    one thread and on its default count; torch's count restored after."""
    import torch

    default = torch.get_num_threads()
    rows = []
    try:
        for torch_threads in (1, default):
            torch.set_num_threads(torch_threads)
            runs: dict[int, list] = {1: [], 2: []}
            for _ in range(repeats):
                for threads in runs:
                    runs[threads].append(training_share(env_id, num_envs, timesteps, num_threads=threads))
            rows += [TrainingThreadRow(env_id, num_envs, timesteps, torch_threads, threads,
                                       statistics.median(run.env_seconds for run in shares),
                                       statistics.median(run.wall_seconds for run in shares))
                     for threads, shares in runs.items()]
    finally:
        torch.set_num_threads(default)
    return rows


def format_training_thread_table(rows: Sequence[TrainingThreadRow]) -> str:
    lines = ["| env id | trusses | PPO steps | torch threads | env threads | the env's time (s) | wall time (s) |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for row in rows:
        lines.append(f"| `{row.env_id}` | {row.num_envs} | {row.timesteps:,} | {row.torch_threads} | "
                     f"{row.num_threads} | {row.env_seconds:.2f} | {row.wall_seconds:.1f} |")
    return "\n".join(lines)
