"""The cost of domain randomisation (``python -m apam_gym.reports.bench randomization``):
a reset and an ``unwrapped.step`` of the single env and a step of the vector env at
``RANDOMIZATION_TRUSSES`` trusses, with drawn robots and with noise and delay
(``RANDOMIZATIONS``), against none, timed in turn within every repeat (medians)."""

from __future__ import annotations

import itertools
import statistics
from collections.abc import Sequence
from dataclasses import dataclass

import gymnasium as gym

from apam_gym.reports.speed import _action_pool, _random_stepper, _rate

__all__ = ["RANDOMIZATIONS", "RANDOMIZATION_TRUSSES", "RandomizationRow", "format_randomization_table",
           "randomization_row"]

# the randomisations the table times against none: drawn robots (every factor within
# +-20 %), and the observation noise and actuation delay without them
RANDOMIZATIONS = {
    "robots +-20 %": {"geometry": (0.8, 1.2), "apex_mass": (0.8, 1.2), "time_constants": (0.8, 1.2),
                      "damping": (0.8, 1.2)},
    "noise and delay": {"position_noise": 5e-4, "pressure_noise": 100.0, "action_delay": 2},
}
RANDOMIZATION_TRUSSES = 64


@dataclass(frozen=True)
class RandomizationRow:
    """A single env's reset and step and a vector env's step with a randomisation against
    none, the same seeds, timed in turn (medians)."""

    env_id: str
    name: str
    reset_us: tuple[float, float]  # (without, with)
    step_us: tuple[float, float]
    vector_steps_per_second: tuple[float, float]  # at RANDOMIZATION_TRUSSES trusses


def randomization_row(env_id: str, name: str, steps: int = 200, repeats: int = 3, seed: int = 0
                      ) -> RandomizationRow:
    """``RandomizationRow`` of ``RANDOMIZATIONS[name]`` on ``env_id``: every repeat times the
    plain and the randomised env one after the other, so a change of the machine's pace
    moves both."""
    randomization = RANDOMIZATIONS[name]
    singles = [gym.make(env_id).unwrapped, gym.make(env_id, randomization=randomization).unwrapped]
    vectors = [gym.make_vec(env_id, num_envs=RANDOMIZATION_TRUSSES, vectorization_mode="vector_entry_point",
                            num_threads=1, **kwargs)  # (one thread each: the same engine's cost)
               for kwargs in ({}, {"randomization": randomization})]
    steppers = [_random_stepper(env, seed)[0] for env in singles]
    seeds = itertools.count(seed)

    def resets(env):
        def run(count: int) -> None:
            for _ in range(count):
                env.reset(seed=next(seeds))
        return run

    def vector_steps(env):
        actions = _action_pool(env.action_space, seed)
        env.reset(seed=seed)

        def run(count: int) -> None:
            for _ in range(count):
                env.step(next(actions))
        return run

    vector_runs = [vector_steps(env) for env in vectors]
    for run in (*steppers, *vector_runs):
        run(5)  # warm-up
    reset, step, vector = ([], []), ([], []), ([], [])
    for _ in range(repeats):
        for k in range(2):
            reset[k].append(1e6 / _rate(resets(singles[k]), max(steps // 10, 1), 1))
            step[k].append(1e6 / _rate(steppers[k], steps, 1))
            vector[k].append(_rate(vector_runs[k], max(steps // 20, 5), 1) * RANDOMIZATION_TRUSSES)
    median = statistics.median
    return RandomizationRow(env_id, name, (median(reset[0]), median(reset[1])), (median(step[0]), median(step[1])),
                            (median(vector[0]), median(vector[1])))


def format_randomization_table(rows: Sequence[RandomizationRow]) -> str:
    lines = [f"| env id | randomization | `reset` us: none, with | x | `unwrapped.step` us: none, with | x "
             f"| vector env steps/s at {RANDOMIZATION_TRUSSES}: none, with | x |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for row in rows:
        (r0, r1), (s0, s1), (v0, v1) = row.reset_us, row.step_us, row.vector_steps_per_second
        lines.append(f"| `{row.env_id}` | {row.name} | {r0:,.0f}, {r1:,.0f} | {r1 / r0:.1f} | {s0:,.0f}, {s1:,.0f} "
                     f"| {s1 / s0:.2f} | {v0:,.0f}, {v1:,.0f} | {v0 / v1:.1f} slower |")
    return "\n".join(lines)
