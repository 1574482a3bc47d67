"""Choose a training run's checkpoint: ``python -m agents.pick_checkpoint RUN --env ID``.

Every checkpoint of ``RUN`` (``RUN/checkpoints/ppo_<n>_steps.zip`` with its normalisation
statistics, as ``agents.ppo`` saves them; and ``RUN/model.zip``, "final") from ``--from``
steps on, through ``apam_gym.evaluate`` on the seeds given (default 0 to 19) and
``CONDITIONS`` (the nominal task, the four fixed mismatches and the paper's 7.5 N load; or
``--conditions``, a comma-separated subset of ``apam_gym.evaluate.CONDITIONS``: a first pass
on the hardest alone), prints its success per condition and the worst of them. A shipped
model's directory (no checkpoints, ``model.zip``) gives its one row: its success on seeds
it was not chosen on (``--first-seed``). The shipped robust models are the
checkpoints with the best worst case (configs/ppo/robust.yml, docs/controllers.md); the
seeds they are reported on are others.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path

import torch

import apam_gym  # noqa: F401  (registers the ids)
from agents.ppo import CHECKPOINT_PREFIX, PPOPolicy, checkpoint_statistics
from apam_gym.evaluate import CONDITIONS as EVALUATE_CONDITIONS
from apam_gym.evaluate import evaluate

__all__ = ["CONDITIONS", "checkpoint_rows", "main"]

CONDITIONS = ("nominal", "mismatch +10%", "mismatch -10%", "mismatch +20%", "mismatch -20%", "paper load 7.5 N")


def _checkpoints(run: Path, first: int) -> list[tuple[str, Path, Path]]:
    """(name, model, statistics) of every checkpoint from ``first`` steps on, then the final model."""
    found = []
    for model in (run / "checkpoints").glob(f"{CHECKPOINT_PREFIX}_*_steps.zip"):
        steps = int(model.stem.split("_")[1])
        if steps >= first:
            found.append((steps, model))
    out = [(str(steps), model, checkpoint_statistics(model)) for steps, model in sorted(found)]
    if (run / "model.zip").exists():
        out.append(("final", run / "model.zip", run / "vecnormalize.pkl"))
    return out


def checkpoint_rows(run: Path, env_id: str, seeds: Sequence[int], conditions: Sequence[str] = CONDITIONS,
                    first: int = 0) -> list[tuple[str, list[float]]]:
    """Per checkpoint of ``run`` (``_checkpoints``): its success rate per condition."""
    rows = []
    for name, model, statistics in _checkpoints(Path(run), first):
        with tempfile.TemporaryDirectory() as directory:  # the layout PPOPolicy loads
            directory = Path(directory)
            shutil.copy(model, directory / "model.zip")
            shutil.copy(statistics, directory / "vecnormalize.pkl")
            shutil.copy(Path(run) / "training.json", directory / "training.json")
            result = evaluate(PPOPolicy(directory), env_id, seeds, conditions)
        rows.append((name, [s.success_rate for s in result.summaries]))
    return rows


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m agents.pick_checkpoint", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="a training run's directory (agents.ppo's --out)")
    parser.add_argument("--env", required=True, help="its env id")
    parser.add_argument("--from", dest="first", type=int, default=0, help="the first checkpoint's steps")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--conditions", default=",".join(CONDITIONS),
                        help="comma-separated names of apam_gym.evaluate.CONDITIONS (default: %(default)s)")
    args = parser.parse_args(argv)
    conditions = [name.strip() for name in args.conditions.split(",") if name.strip()]
    unknown = sorted(set(conditions) - set(EVALUATE_CONDITIONS))
    if unknown or not conditions:
        parser.error(f"--conditions must name conditions of apam_gym.evaluate.CONDITIONS "
                     f"({', '.join(EVALUATE_CONDITIONS)}), got {args.conditions!r}")
    # one torch thread: a policy's forward on one observation gains nothing from more, and two
    # picks side by side on two cores oversubscribe them (a recurrent model's took over 10x longer)
    torch.set_num_threads(1)
    seeds = range(args.first_seed, args.first_seed + args.episodes)
    print(f"| checkpoint (steps) | {' | '.join(conditions)} | worst |\n|---|{'---:|' * (len(conditions) + 1)}")
    for name, rates in checkpoint_rows(args.run, args.env, seeds, conditions, first=args.first):
        print(f"| {name} | {' | '.join(f'{100 * r:.3g} %' for r in rates)} | {100 * min(rates):.3g} % |", flush=True)


if __name__ == "__main__":
    main()
