"""Compare the baseline controllers on the same seeded episodes: ``python -m agents.compare``.

Each controller goes through ``apam_gym.evaluate`` on the same seeds and conditions
(nominal, model mismatch of +-10 % and +-20 %, the paper's load cases) per env id; the
command prints a markdown table per env and controller and writes three PNGs: the apex
trajectory of one episode against its target, the tracking error against the compute
time per action, and the robustness plot (success and final error against the mismatch
factor, a line per controller, a column per id) (under ``runs/`` by default, ``--plots
PREFIX``). Controllers: the model-based inverse controller (``agents/inverse.py``), the
shipped PPO model of the id (``agents/models/<Id-v0>``, from ``agents/ppo.py``; SB3 files
are pickles, loaded here because they are this repository's own), the robust PPO model
(``agents/models/<Id-v0>-robust``, trained on the randomised task: ``configs/ppo/robust.yml``)
and the zero action (every chamber at the middle of its range). The conditions are
``apam_gym.evaluate``'s: nominal, the fixed mismatches, the paper's load cases, a robot
drawn per episode, sensor noise and an actuation delay.

Two more tables per env:

- **reach under mismatch**: the inverse controller built on the mismatched env itself
  ("inverse, true model"; under drawn robots, on each episode's robot), on the same
  seeds; where even it misses a target, the mismatched robot cannot hold that target
  under those loads, and the nominal-model controller is counted against it only where it
  can (``--no-true-model`` skips this);
- **the paper's stiffness demonstration** (``apam_gym.evaluate.stiffness_demonstration``):
  each controller holds one apex target at a low and at a high stiffness goal, then its
  command is held under the paper's 7.5 N load; the deflections against ``load / k``.

stdout gets the tables only; stderr says what runs (the numba kernels' warm-up, compiled
on the first run after an install or an edit, about a minute; then each controller and
condition, with a progress bar over its episodes) and where the plots went (``--quiet``:
nothing). ``--docs [PAGE]`` writes the tables, as printed, into ``docs/controllers.md`` (or
PAGE) too: ``apam_gym/Tripod-v0``'s into its block ``compare:tripod``, ``apam_gym/Bender-v0``'s
into ``compare:bender`` (the nominal condition only: the mismatch conditions and the
stiffness demonstration are the trusses'), every other id's into ``compare``
(``apam_gym.reports.docs_tables``). ``--make KEY=VALUE`` runs every id with a ``gym.make``
kwarg (``--env apam_gym/Bender-v0 --make stiffness_goal=true``: the bending device's
stiffness goal), the tables printed only.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import gymnasium as gym
import numpy as np
import yaml
from tqdm import tqdm

import apam_gym  # noqa: F401  (registers the ids)
from agents.bender_inverse import BenderInverseController
from agents.inverse import InverseController
from agents.ppo import MODELS, PPOPolicy
from apam_gym.evaluate import (
    CONDITIONS,
    EpisodeRecord,
    Evaluation,
    Summary,
    deflection_markdown,
    evaluate,
    stiffness_demonstration,
)
from apam_gym.reports.docs_tables import add_docs_option, capture, check_block, command_line, write_block
from apam_gym.task.randomization import Randomization, robot_generators

__all__ = ["PPO_MODELS", "REACH_DISTANCE", "ZeroAction", "main", "mismatch_factor", "true_model_evaluation"]

# The bound on the final apex error under model mismatch (m).
REACH_DISTANCE = 0.003
# The plots' default prefix: under runs/, which git ignores.
PLOTS = "runs/compare_"
# `--docs`: the page, and its block for an id's tables (the tripod's own, every other id's
# in `compare`, in the order run).
DOCS_PAGE = "docs/controllers.md"
DOCS_BLOCKS = {"apam_gym/Tripod-v0": "compare:tripod", "apam_gym/Bender-v0": "compare:bender"}


def docs_block(env_id: str) -> str:
    """The marker block of `DOCS_PAGE` that holds `env_id`'s tables."""
    return DOCS_BLOCKS.get(env_id, "compare")


class ZeroAction:
    """The baseline that does nothing: the zero action, every chamber commanded to the
    middle of its range (the start pressures' outer chamber, 0.5 of the inner range)."""

    def __init__(self, env: gym.Env) -> None:
        self.shape = env.action_space.shape

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros(self.shape, dtype=np.float32), state


# the shipped PPO models of an id: agents/models/<Id-v0><suffix> (the robust ones trained on
# the randomised task, configs/ppo/robust.yml)
PPO_MODELS = {"ppo": "", "robust ppo": "-robust"}


def _model_directory(env_id: str, name: str) -> Path:
    return MODELS / (env_id.split("/")[-1] + PPO_MODELS[name])


def _shipped(name: str):
    def make(env: gym.Env) -> PPOPolicy:
        return PPOPolicy(_model_directory(env.spec.id, name))
    return make


CONTROLLERS = {"inverse": InverseController, "ppo": _shipped("ppo"), "robust ppo": _shipped("robust ppo"),
               "zero action": ZeroAction}
# the bending device: its own inverse controller; only the nominal condition (the mismatch
# conditions and the stiffness demonstration are the trusses')
BENDER = "apam_gym/Bender-v0"
BENDER_CONTROLLERS = {"inverse": BenderInverseController, "ppo": _shipped("ppo"), "zero action": ZeroAction}


def _controllers(env_id: str, make_kwargs: dict | None = None) -> dict:
    """The controllers for ``env_id``: each PPO model where it is shipped and the env made
    with ``make_kwargs`` observes what the model was trained on."""
    controllers = BENDER_CONTROLLERS if env_id == BENDER else CONTROLLERS
    same_observation = not make_kwargs or (gym.make(env_id, **make_kwargs).observation_space
                                           == gym.make(env_id).observation_space)
    return {name: make for name, make in controllers.items()
            if name not in PPO_MODELS or (same_observation and (_model_directory(env_id, name) / "model.zip").exists())}


def true_model(env_id: str, condition: str, seed: int) -> dict:
    """The ``gym.make`` kwargs of the robot episode ``seed`` of ``condition`` meets: the
    condition's own, with a drawn robot's values in place of its randomisation (the draw
    the env makes at that seed: ``task.randomization.robot_generators``)."""
    kwargs = CONDITIONS[condition].kwargs_for(env_id)
    randomization = Randomization.of(kwargs.pop("randomization", None))
    if randomization.physical:
        robot = randomization.draw(robot_generators(seed, 1, np.random.default_rng())[0])
        kwargs.update(robot.scene_overrides(gym.make(env_id).unwrapped.scene))
    return kwargs


def is_robot_condition(condition: str) -> bool:
    """Whether ``condition`` changes the robot (a fixed mismatch or drawn robots)."""
    randomization = Randomization.of(CONDITIONS[condition].env_kwargs.get("randomization"))
    return bool(CONDITIONS[condition].scale) or randomization.physical


def true_model_evaluation(env_id: str, seeds: Sequence[int], conditions: Sequence[str],
                          progress: Callable[[EpisodeRecord], object] | None = None) -> Evaluation:
    """The inverse controller built on the robot of each condition and episode (it knows
    the mismatch, or the drawn robot): what that robot can reach. ``progress`` as for
    ``evaluate``."""
    records, summaries = [], []
    for condition in conditions:
        drawn = Randomization.of(CONDITIONS[condition].env_kwargs.get("randomization")).physical
        mine = []
        for group in ([[seed] for seed in seeds] if drawn else [list(seeds)]):
            env = gym.make(env_id, **true_model(env_id, condition, group[0]))
            mine += evaluate(InverseController(env), env_id, group, [condition], progress=progress).records
            env.close()
        records += mine
        summaries.append(Summary.of(condition, mine))
    return Evaluation(env_id, tuple(records), tuple(summaries))


def reach_markdown(nominal_model: Evaluation, true_model: Evaluation, distance: float = REACH_DISTANCE) -> str:
    """Per condition: episodes whose final error the true-model controller keeps within
    ``distance``, and how many of them the nominal-model controller does too."""
    within = f"within {1e3 * distance:g} mm"
    lines = [f"| condition | episodes | true model {within} | nominal model {within} "
             "| nominal model, where the true model is |", "|---|---:|---:|---:|---:|"]
    for summary in true_model.summaries:
        truth = {r.seed: r.final_error <= distance for r in true_model.records if r.condition == summary.condition}
        mine = {r.seed: r.final_error <= distance for r in nominal_model.records if r.condition == summary.condition}
        reachable = [seed for seed, ok in truth.items() if ok]
        lines.append(f"| {summary.condition} | {len(truth)} | {len(reachable)} | {sum(mine.values())} "
                     f"| {sum(mine[seed] for seed in reachable)} of {len(reachable)} |")
    return "\n".join(lines)


def _trajectory(controller_name: str, env_id: str, seed: int) -> tuple[np.ndarray, np.ndarray]:
    env = gym.make(env_id)
    policy = _controllers(env_id)[controller_name](env)
    observation, info = env.reset(seed=seed)
    key = "tip_position" if env_id == BENDER else "apex_position"
    apex, target, start, state = [info[key]], [info["target"]], True, None
    while True:
        # the state goes back in: a rate policy's held command is its state (PPOPolicy)
        action, state = policy.predict(observation, state=state, episode_start=np.array([start]))
        start = False
        observation, _, terminated, truncated, info = env.step(action)
        apex.append(info[key])
        target.append(info["target"])
        if terminated or truncated:
            return np.array(apex), np.array(target)


def _plots(results: dict[str, dict[str, Evaluation]], env_ids: Sequence[str], seed: int, prefix: str) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    figure, axes = plt.subplots(1, len(env_ids), figsize=(5 * len(env_ids), 4), squeeze=False)
    for axis, env_id in zip(axes[0], env_ids, strict=True):
        for name in _controllers(env_id):
            apex, target = _trajectory(name, env_id, seed)
            axis.plot(1e3 * apex[:, 0], 1e3 * apex[:, 1], label=name)
        axis.plot(1e3 * target[:, 0], 1e3 * target[:, 1], "k+", markersize=12, label="target")
        axis.set_title(f"{env_id}, seed {seed}")
        axis.set_xlabel("apex x (mm)")
        axis.set_ylabel("apex y (mm)")
        axis.axis("equal")
        axis.legend(fontsize=8)
    figure.tight_layout()
    path = f"{prefix}trajectories.png"
    figure.savefig(path, dpi=110)
    plt.close(figure)
    written.append(path)
    figure, axis = plt.subplots(figsize=(6, 4))
    for env_id in env_ids:
        for name, result in results[env_id].items():
            nominal = next(s for s in result.summaries if s.condition == "nominal")
            axis.loglog([1e6 * max(nominal.action_time, 1e-7)], [1e3 * nominal.tracking_rmse], "o")
            axis.annotate(f"{name}, {env_id.split('/')[-1]}", (1e6 * max(nominal.action_time, 1e-7),
                                                               1e3 * nominal.tracking_rmse), fontsize=7)
    axis.set_xlabel("compute time per action (us)")
    axis.set_ylabel("tracking RMSE, nominal (mm)")
    axis.set_title("controllers: tracking error against compute")
    axis.grid(True, which="both", alpha=0.3)
    figure.tight_layout()
    path = f"{prefix}error_vs_compute.png"
    figure.savefig(path, dpi=110)
    plt.close(figure)
    written.append(path)
    robustness = _robustness_plot(results, env_ids, prefix)
    return written + ([robustness] if robustness else [])


def mismatch_factor(condition: str) -> float | None:
    """The scale factor of a fixed-mismatch condition (``mismatch +10%`` -> 1.1, nominal -> 1);
    None for the others."""
    if condition == "nominal":
        return 1.0
    if condition.startswith("mismatch ") and condition.endswith("%"):
        return 1.0 + float(condition[len("mismatch "):-1]) / 100
    return None


def _robustness_plot(results: dict[str, dict[str, Evaluation]], env_ids: Sequence[str], prefix: str) -> str | None:
    """Success and median final error against the mismatch factor, a line per controller,
    a column per id (those run under fixed mismatches); the path, or None without them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ids = [env_id for env_id in env_ids if any(
        mismatch_factor(s.condition) not in (None, 1.0) for result in results[env_id].values()
        for s in result.summaries)]
    if not ids:
        return None
    figure, axes = plt.subplots(2, len(ids), figsize=(4.5 * len(ids), 6.5), squeeze=False, sharex=True)
    for column, env_id in enumerate(ids):
        for name, result in results[env_id].items():
            points = sorted((mismatch_factor(s.condition), s) for s in result.summaries
                            if mismatch_factor(s.condition) is not None)
            factors = [factor for factor, _ in points]
            axes[0, column].plot(factors, [100 * s.success_rate for _, s in points], "o-", label=name)
            axes[1, column].semilogy(factors, [1e3 * max(s.final_error, 1e-4) for _, s in points], "o-", label=name)
        axes[0, column].set_title(env_id)
        axes[0, column].set_ylabel("success (%)")
        axes[0, column].set_ylim(-5, 105)
        axes[1, column].set_ylabel("final apex error, median (mm)")
        axes[1, column].set_xlabel("mismatch factor (geometry, apex mass, time constants)")
        for axis in axes[:, column]:
            axis.grid(True, which="both", alpha=0.3)
        axes[0, column].legend(fontsize=8)
    figure.tight_layout()
    path = f"{prefix}robustness.png"
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


class _Status:
    """What the command is doing, on stderr (stdout keeps the tables); silent if ``quiet``."""

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet

    def say(self, message: str) -> None:
        if not self.quiet:
            print(message, file=sys.stderr, flush=True)

    def warm_up(self, env_ids: Sequence[str]) -> None:
        """One step of every env: numba compiles the simulator's kernels on the first run
        (and caches them), so that the time goes here, announced, and not into the first
        episode's bar."""
        self.say("warming up the simulator's numba kernels (compiled on the first run after an install "
                 "or an edit, about a minute; cached after) ...")
        started = time.perf_counter()
        for env_id in env_ids:
            env = gym.make(env_id)
            env.reset(seed=0)
            env.step(np.zeros(env.action_space.shape, dtype=env.action_space.dtype))
            env.close()
        self.say(f"kernels ready in {time.perf_counter() - started:.1f} s")

    @contextmanager
    def episodes(self, label: str, conditions: Sequence[str], episodes: int
                 ) -> Iterator[Callable[[EpisodeRecord], None]]:
        """A progress bar over ``conditions`` x ``episodes`` episodes, run in that order;
        yields evaluate's ``progress`` hook (the bar's postfix names the condition running)."""
        total, done = len(conditions) * episodes, 0
        with tqdm(total=total, desc=label, unit="episode", file=sys.stderr, disable=self.quiet,
                  dynamic_ncols=True, postfix=conditions[0] if conditions else None) as bar:

            def hook(record: EpisodeRecord) -> None:
                nonlocal done
                done += 1
                if done < total:
                    bar.set_postfix_str(conditions[done // episodes], refresh=False)
                bar.update(1)

            yield hook


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m agents.compare", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", action="append", help="env id(s) (default: apam_gym/Triangle-v0)")
    parser.add_argument("--episodes", type=int, default=20, help="seeded episodes per condition")
    parser.add_argument("--first-seed", type=int, default=0, help="the first episode's seed (then +1 each)")
    parser.add_argument("--conditions", default=",".join(CONDITIONS),
                        help=f"comma-separated, from: {', '.join(CONDITIONS)}".replace("%", "%%"))
    parser.add_argument("--plots", default=PLOTS,
                        help=f"prefix of the PNGs, directories created ('' for none; default {PLOTS})")
    parser.add_argument("--no-true-model", action="store_true",
                        help="skip the inverse controller on the mismatched envs themselves")
    parser.add_argument("--no-demonstration", action="store_true", help="skip the stiffness demonstration")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr (the tables only)")
    parser.add_argument("--make", action="append", default=[], metavar="KEY=VALUE",
                        help="a gym.make kwarg for every id and controller (a YAML value: stiffness_goal=true); "
                             "a shipped PPO model whose observation it changes is left out; not with --docs, "
                             "and without the mismatch's true model, the stiffness demonstration and the plots")
    add_docs_option(parser, DOCS_PAGE)
    args = parser.parse_args(argv)
    args.make_kwargs = {}
    for item in args.make:
        key, sep, value = item.partition("=")
        if not sep or not key:
            parser.error(f"--make takes KEY=VALUE, got {item!r}")
        args.make_kwargs[key] = yaml.safe_load(value)
    if args.make_kwargs and args.docs is not None:
        parser.error("--make changes the task: its tables are not the docs' (leave out --docs)")
    if args.make_kwargs:
        args.plots = ""
    env_ids = args.env or ["apam_gym/Triangle-v0"]
    if args.episodes < 1 or args.first_seed < 0:
        parser.error(f"--episodes must be >= 1 and --first-seed >= 0, got {args.episodes} and {args.first_seed}")
    seeds = range(args.first_seed, args.first_seed + args.episodes)
    conditions = [c.strip() for c in args.conditions.split(",") if c.strip()]
    blocks = {env_id: docs_block(env_id) for env_id in env_ids}
    if args.docs is not None:
        for name in dict.fromkeys(blocks.values()):
            check_block(args.docs, name)
    status = _Status(args.quiet)
    status.warm_up(env_ids)
    results: dict[str, dict[str, Evaluation]] = {}
    with capture(args.docs is not None) as printed:
        printed_per_id = _run(args, env_ids, seeds, conditions, status, results, printed)
    if printed is not None:
        command = command_line(parser.prog, argv)
        for name in dict.fromkeys(blocks.values()):
            text = "".join(printed_per_id[env_id] for env_id in env_ids if blocks[env_id] == name)
            write_block(args.docs, name, text, command)
            status.say(f"tables written to the block {name} of {args.docs}")
    if args.plots:
        status.say(f"plotting the episode of seed {args.first_seed} of every controller ...")
        Path(args.plots + "x").parent.mkdir(parents=True, exist_ok=True)
        for path in _plots(results, env_ids, args.first_seed, args.plots):
            status.say(f"plot written to {path}")


def _run(args: argparse.Namespace, env_ids: Sequence[str], seeds: Sequence[int], conditions: Sequence[str],
         status: _Status, results: dict[str, dict[str, Evaluation]], printed) -> dict[str, str]:
    """Evaluate and print every id's tables into `results`; what went to stdout per id,
    if `printed` records it (`docs_tables.capture`)."""
    printed_per_id = {}
    for env_id in env_ids:
        begin = len(printed.getvalue()) if printed is not None else 0
        results[env_id] = {}
        bender = env_id == BENDER
        id_conditions = [c for c in conditions if c == "nominal"] if bender else conditions
        if bender and id_conditions != conditions:
            status.say(f"{env_id}: the nominal condition only (the others are the trusses')")
        kwargs = args.make_kwargs
        for name, make in _controllers(env_id, kwargs).items():
            with status.episodes(f"{name} on {env_id}", id_conditions, len(seeds)) as progress:
                result = evaluate(make(gym.make(env_id, **kwargs)), env_id, seeds, id_conditions, progress=progress,
                                  **kwargs)
            results[env_id][name] = result
            print(result.markdown(name), end="\n\n", flush=True)
        mismatched = [c for c in id_conditions if is_robot_condition(c)]
        if mismatched and not args.no_true_model and "inverse" in results[env_id] and not kwargs:
            with status.episodes(f"inverse, true model, on {env_id}", mismatched, len(seeds)) as progress:
                truth = true_model_evaluation(env_id, seeds, mismatched, progress=progress)
            print(truth.markdown("inverse, true model"), end="\n\n")
            print(f"Reach under mismatch on `{env_id}`:\n\n" + reach_markdown(results[env_id]["inverse"], truth),
                  end="\n\n", flush=True)
        if not args.no_demonstration and not bender and not kwargs:
            print(f"The paper's stiffness demonstration on `{env_id}` (7.5 N, the command held):\n")
            for name, make in _controllers(env_id).items():
                status.say(f"stiffness demonstration: {name} on {env_id} (a low and a high goal, then 7.5 N) ...")
                records = stiffness_demonstration(make(gym.make(env_id)), env_id)
                print(deflection_markdown(records, name), end="\n\n", flush=True)
        if printed is not None:
            printed_per_id[env_id] = printed.getvalue()[begin:]
    return printed_per_id


if __name__ == "__main__":
    main()
