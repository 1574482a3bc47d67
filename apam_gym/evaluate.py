"""Score any controller on the same seeded episodes and conditions as the baselines.

A policy is any object with stable-baselines3's ``predict(observation, state=None,
episode_start=None, deterministic=True) -> (action, state)``: an SB3 model, or a
model-based controller written to that signature.

    from apam_gym.evaluate import evaluate
    result = evaluate(policy, "apam_gym/Triangle-v0", seeds=range(20),
                      conditions=("nominal", "mismatch +20%"))
    print(result.markdown())

Conditions (``CONDITIONS``) change the simulated env only, never the policy: a model-based
controller built on the nominal env keeps its nominal model under model mismatch.

- ``nominal``: the id's default task;
- ``mismatch +10%`` (``-10%``, ``+20%``, ``-20%``): every APAM's disk radius and membrane
  length, the apex mass and both chambers' time constants scaled by 1 + that fraction;
- ``paper load 7.5 N``: the paper's 7.5 N downward load on the apex throughout;
- ``paper mass 200 g``: the paper's 200 g apex mass and no other load;
- ``randomized robot +-20%``: a robot drawn per episode (seeded: the episode's seed draws
  it), every factor of ``task.randomization`` (geometry, apex mass, time constants,
  damping) uniform in [0.8, 1.2];
- ``sensor noise``: the observed positions and lengths with 0.5 mm of Gaussian noise, the
  pressures with 100 Pa (``randomization.position_noise``, ``pressure_noise``);
- ``delay 2 steps``: every action reaches the chambers two env steps (40 ms) late
  (``randomization.action_delay``).

Every condition keeps the default task's observation layout (loads observed, a stiffness
goal drawn), so that one policy runs under all of them.

Per episode (``EpisodeRecord``): tracking RMSE, final error and the 95th percentile of the
apex error (m), the stiffness-goal error at the end (relative, with a goal), success (the
env's ``is_success`` at the last step), the fraction of chamber-steps at a pressure limit,
the mean compute time per action, and a numerical failure if one ended the episode.

``stiffness_demonstration(policy, env_id)`` is the paper's stiffness test (its Fig. 13):
the policy holds the apex on one fixed target at a low and at a high stiffness goal, then
its last command is held while a load is applied; ``DeflectionRecord`` gives the settled
deflection of each against the linear prediction ``load / k_apex``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from apam_gym.task.randomization import FACTOR_BOUNDS

__all__ = ["CONDITIONS", "Condition", "DeflectionRecord", "EpisodeRecord", "Evaluation", "Policy", "Summary",
           "deflection_markdown", "evaluate", "stiffness_demonstration"]

# A chamber within this fraction of its range of a limit counts as at the limit.
LIMIT_FRACTION = 1e-3


class Policy(Protocol):
    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[Any, Any]: ...


@dataclass(frozen=True)
class Condition:
    """A named change of the simulated env: ``env_kwargs`` given, or scale factors of
    the scene's values (``scale``: kwarg -> factor)."""

    name: str
    description: str
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    scale: Mapping[str, float] = field(default_factory=dict)

    def kwargs_for(self, env_id: str) -> dict[str, Any]:
        """The make kwargs of this condition for ``env_id``'s scene."""
        kwargs = dict(self.env_kwargs)
        if self.scale:
            scene = gym.make(env_id).unwrapped.scene
            actuator = scene.apams[0].actuator
            nominal = {"radius": actuator.radius, "membrane_length": actuator.membrane_length,
                       "tau_inner": actuator.tau_inner, "tau_outer": actuator.tau_outer,
                       "apex_mass": scene.nodes[scene.apex].mass}
            kwargs.update({key: nominal[key] * factor for key, factor in self.scale.items()})
        return kwargs


def _mismatch(fraction: float) -> Condition:
    factor = 1.0 + fraction
    return Condition(
        f"mismatch {100 * fraction:+.0f}%",
        f"APAM radius and membrane length, apex mass and chamber time constants x{factor:g}",
        scale={"radius": factor, "membrane_length": factor, "apex_mass": factor,
               "tau_inner": factor, "tau_outer": factor})


CONDITIONS: dict[str, Condition] = {
    condition.name: condition for condition in (
        Condition("nominal", "the id's default task"),
        *(_mismatch(f) for f in (0.1, -0.1, 0.2, -0.2)),
        Condition("paper load 7.5 N", "the paper's 7.5 N downward apex load throughout",
                  {"load": "constant", "load_force": (0.0, -7.5)}),
        Condition("paper mass 200 g", "the paper's 200 g apex mass and no other load",
                  {"apex_mass": 0.2, "load": "constant", "load_force": (0.0, 0.0)}),
        Condition("randomized robot +-20%", "a robot per episode, every randomisation factor uniform in [0.8, 1.2]",
                  {"randomization": {name: (0.8, 1.2) for name in FACTOR_BOUNDS}}),
        Condition("sensor noise", "0.5 mm on the observed positions and lengths, 100 Pa on the pressures",
                  {"randomization": {"position_noise": 5e-4, "pressure_noise": 100.0}}),
        Condition("delay 2 steps", "every action reaches the chambers two env steps late",
                  {"randomization": {"action_delay": 2}}),
    )
}


@dataclass(frozen=True)
class EpisodeRecord:
    """One seeded episode of a policy (lengths in m, times in s)."""

    env_id: str
    condition: str
    seed: int
    steps: int
    tracking_rmse: float
    final_error: float
    p95_error: float
    stiffness_error: float  # |k_apex / k_goal - 1| at the end; NaN without a goal
    success: bool
    limit_fraction: float
    action_time: float  # mean wall time of one predict call
    failure: str | None
    robot: Mapping[str, float] | None = None  # the drawn robot's factors (info["robot"]), if randomised


@dataclass(frozen=True)
class Summary:
    """The records of one condition, aggregated."""

    condition: str
    episodes: int
    tracking_rmse: float  # mean over episodes (m)
    final_error: float  # median (m)
    final_error_p95: float  # 95th percentile over episodes (m)
    stiffness_error: float  # median (NaN without a goal)
    success_rate: float
    limit_fraction: float
    action_time: float  # mean (s)
    failures: int

    @classmethod
    def of(cls, condition: str, records: Sequence[EpisodeRecord]) -> Summary:
        final = np.array([r.final_error for r in records])
        stiffness = np.array([r.stiffness_error for r in records])
        return cls(
            condition, len(records),
            float(np.mean([r.tracking_rmse for r in records])),
            float(np.median(final)), float(np.percentile(final, 95)),
            float(np.median(stiffness)) if np.any(~np.isnan(stiffness)) else math.nan,
            float(np.mean([r.success for r in records])),
            float(np.mean([r.limit_fraction for r in records])),
            float(np.mean([r.action_time for r in records])),
            sum(r.failure is not None for r in records))


@dataclass(frozen=True)
class Evaluation:
    """Every episode record, and a summary per condition."""

    env_id: str
    records: tuple[EpisodeRecord, ...]
    summaries: tuple[Summary, ...]

    def markdown(self, name: str = "policy") -> str:
        """A markdown table of the summaries, one row per condition."""
        lines = [f"| {name} on `{self.env_id}` | episodes | tracking RMSE (mm) | final error (mm, median) "
                 "| final error (mm, 95th pct.) | stiffness-goal error (median) | success | at a pressure limit "
                 "| compute per action (us) |",
                 "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for s in self.summaries:
            stiffness = "-" if math.isnan(s.stiffness_error) else f"{100 * s.stiffness_error:.1f} %"
            lines.append(f"| {s.condition} | {s.episodes} | {1e3 * s.tracking_rmse:.2f} | {1e3 * s.final_error:.3f} "
                         f"| {1e3 * s.final_error_p95:.3f} | {stiffness} | {100 * s.success_rate:.0f} % "
                         f"| {100 * s.limit_fraction:.1f} % | {1e6 * s.action_time:.0f} |")
        return "\n".join(lines)


def _checked_action(action: Any, space: gym.spaces.Box) -> np.ndarray:
    action = np.asarray(action, dtype=float)
    if action.shape != space.shape:
        raise ValueError(f"the policy returned an action of shape {action.shape}; the env's action "
                         f"space is {space.shape} ([p_in_0, p_out_0, p_in_1, ...] in [-1, 1])")
    if not np.all(np.isfinite(action)):
        raise ValueError(f"the policy returned a non-finite action {action!r}")
    return action


def _pressure_limits(env: gym.Env) -> tuple[np.ndarray, np.ndarray]:
    """The command ranges shaped as ``info["pressures"]``: a truss env's pneumatics' (n, 2),
    the bending device's three commands'."""
    pneumatics = getattr(env, "pneumatics", None)
    if pneumatics is not None:
        return pneumatics.lower, pneumatics.upper
    return env.config.lower, env.config.upper


def run_episode(policy: Policy, env: gym.Env, env_id: str, condition: str, seed: int) -> EpisodeRecord:
    """One seeded episode of ``policy`` on ``env`` (made for ``condition``)."""
    observation, info = env.reset(seed=seed)
    lower, upper = _pressure_limits(env.unwrapped)
    span = upper - lower
    # a truss's apex, the bender's tip
    error_key, stiffness_key = ("apex_error", "apex_stiffness") if "apex_error" in info else ("tip_error",
                                                                                             "tip_stiffness")
    state, start = None, True
    errors, at_limit, spent = [], [], 0.0
    failure = None
    while True:
        started = time.perf_counter()
        action, state = policy.predict(observation, state=state, episode_start=np.array([start]),
                                       deterministic=True)
        spent += time.perf_counter() - started
        action = _checked_action(action, env.action_space)
        start = False
        observation, _, terminated, truncated, info = env.step(action)
        errors.append(info[error_key])
        pressures = info["pressures"]
        at_limit.append(np.mean((pressures - lower <= LIMIT_FRACTION * span)
                                | (upper - pressures <= LIMIT_FRACTION * span)))
        if info.get("numerical_failure"):
            failure = info.get("failure_reason", "numerical failure")
        if terminated or truncated:
            break
    errors = np.array(errors)
    goal = info.get("stiffness_goal")
    stiffness_error = math.nan if goal is None else abs(info[stiffness_key] / goal - 1.0)
    return EpisodeRecord(env_id, condition, int(seed), len(errors), float(np.sqrt(np.mean(errors**2))),
                         float(errors[-1]), float(np.percentile(errors, 95)), float(stiffness_error),
                         bool(info["is_success"]), float(np.mean(at_limit)), spent / len(errors), failure,
                         info.get("robot"))


def evaluate(policy: Policy, env_id: str, seeds: Iterable[int],
             conditions: Sequence[str | Condition] = ("nominal",), *,
             progress: Callable[[EpisodeRecord], Any] | None = None, **env_kwargs: Any) -> Evaluation:
    """Run ``policy`` on one seeded episode per seed and condition of ``env_id``.

    ``conditions``: names in ``CONDITIONS`` or ``Condition`` objects; ``env_kwargs`` go to
    every ``gym.make`` (a condition's own kwargs take precedence). A policy that returns an
    action of the wrong shape or a non-finite one raises ValueError. ``progress``, if
    given, is called with each episode's record as it ends (conditions in the order
    given, seeds in order within each): a progress bar's hook.
    """
    seeds = [int(seed) for seed in seeds]
    if not seeds:
        raise ValueError("seeds must name at least one episode")
    records, summaries = [], []
    for condition in conditions:
        if isinstance(condition, str):
            if condition not in CONDITIONS:
                raise ValueError(f"unknown condition {condition!r}; known: {sorted(CONDITIONS)}")
            condition = CONDITIONS[condition]
        env = gym.make(env_id, **{**env_kwargs, **condition.kwargs_for(env_id)})
        mine = []
        for seed in seeds:
            mine.append(run_episode(policy, env, env_id, condition.name, seed))
            if progress is not None:
                progress(mine[-1])
        env.close()
        records += mine
        summaries.append(Summary.of(condition.name, mine))
    return Evaluation(env_id, tuple(records), tuple(summaries))


# -- the paper's stiffness demonstration --------------------------------------------------

# The paper's test load (its Fig. 13: a 7.5 N weight on the tetrahedron's apex).
PAPER_LOAD = 7.5  # N
# An apex within this height of the ground rests on it (m): the simulator keeps a resting
# node within 0.1 mm of its ground
# (tests/sim/stress/test_loads_and_singular_configurations.py::test_issue_cases_stay_on_the_ground).
GROUND_SLACK = 1e-3
# make kwargs the demonstration sets itself
_DEMONSTRATION_KWARGS = {"target", "stiffness_direction", "stiffness_goal", "stiffness_goal_value", "load",
                         "load_force", "load_step_time", "max_episode_steps"}


@dataclass(frozen=True)
class DeflectionRecord:
    """One stiffness goal of ``stiffness_demonstration`` (lengths in m, stiffness N/m)."""

    env_id: str
    goal: float
    stiffness: float  # the apex stiffness along the load before it is applied (info["apex_stiffness"])
    apex_error: float  # distance of the apex from its target before the load
    load: float  # N, downward
    deflection: float  # settled apex displacement along the load, the last command held
    predicted: float  # load / stiffness: the linear deflection
    at_limit: bool  # a member ended on a length limit (its disk stack or its taut membrane)
    grounded: bool  # the apex ended on the ground (the truss collapsed onto it)

    @property
    def ratio(self) -> float:
        """Measured over predicted deflection (1 for a linear spring)."""
        return self.deflection / self.predicted if self.predicted > 0 else math.nan


def _run_to_rest(policy: Policy, env: gym.Env, seed: int, hold_steps: int,
                 loaded_steps: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """The info after the last unloaded step and after the last loaded one. The load
    switches on at step ``hold_steps``; the policy acts before it (its last observation
    shows no load) and its last command is held from then on."""
    observation, info = env.reset(seed=seed)
    state, action, before = None, None, info
    for step in range(hold_steps + loaded_steps):
        if step < hold_steps:
            action, state = policy.predict(observation, state=state, episode_start=np.array([step == 0]),
                                           deterministic=True)
            action = _checked_action(action, env.action_space)
        observation, _, terminated, truncated, info = env.step(action)
        if step == hold_steps - 1:
            before = info
        if terminated or truncated:
            raise RuntimeError(f"the episode ended at step {step + 1} of {hold_steps + loaded_steps}: "
                               f"{info.get('failure_reason', 'terminated')}")
    return before, info


def _demonstration_goals(env: Any, target: np.ndarray, inset: float = 0.05) -> tuple[float, float]:
    from apam_gym.task.feasibility import Truss, achievable_apex_stiffness

    truss = Truss.from_scene(env.scene, env.model.members)
    found = achievable_apex_stiffness(truss, target, np.zeros(2), np.array([0.0, -1.0]))
    if not (found.feasible and 0 < found.low < found.high < math.inf):
        raise ValueError(f"no finite apex stiffness range at the target {target.tolist()} "
                         f"({found.reason or 'held rigidly'}): pass goals")
    span = math.log(found.high / found.low)
    low = found.low * math.exp(inset * span) if env.scene.stiffness_goals is None else env.scene.stiffness_goals[0]
    return low, found.low * math.exp((1 - inset) * span)


def stiffness_demonstration(policy: Policy, env_id: str, goals: Sequence[float] | None = None,
                            load: float = PAPER_LOAD, seed: int = 0, hold_time: float = 2.0,
                            loaded_time: float = 2.0, **env_kwargs: Any) -> tuple[DeflectionRecord, ...]:
    """The paper's stiffness demonstration on ``env_id``: per goal, ``policy`` holds the
    apex on the task's fixed target (``target_offset`` from the start) with that stiffness
    goal and no load for ``hold_time`` s; then its last command is held while ``load`` N
    pushes the apex down for ``loaded_time`` s. The stiffness is the apex's along the
    load (straight down) before it is applied; the deflection its settled displacement
    along the load. ``env_kwargs`` go to every ``gym.make``, but for the ones the
    demonstration sets itself (target, load, goal and its direction, episode length).

    ``goals`` (N/m): default a low and a high goal: the low end of the task's goal range
    (``Scene.stiffness_goals``), and 5 % (of the log range) inside the upper end of the
    apex stiffness the model's chamber limits allow at the target without a load
    (``feasibility.achievable_apex_stiffness``). The observation layout is the
    default task's (the load observed, the goal in it), so a policy trained on the
    default task runs unchanged (if out of its training range of goals).
    """
    if not (math.isfinite(load) and 0 < load <= 1e4):
        raise ValueError(f"load must be in (0, 1e4] N, got {load!r}")
    for name, value in (("hold_time", hold_time), ("loaded_time", loaded_time)):
        if not (math.isfinite(value) and 0 < value <= 1e4):
            raise ValueError(f"{name} must be in (0, 1e4] s, got {value!r}")
    taken = sorted(set(env_kwargs) & _DEMONSTRATION_KWARGS)
    if taken:
        raise ValueError(f"stiffness_demonstration sets {taken} itself; pass the others only")
    env_kwargs = {**env_kwargs, "target": "fixed", "stiffness_direction": (0.0, -1.0)}  # along the load
    probe = gym.make(env_id, **env_kwargs)
    try:
        time_step = probe.unwrapped.scene.time_step
        if goals is None:
            goals = _demonstration_goals(probe.unwrapped, probe.reset(seed=seed)[1]["target"])
    finally:
        probe.close()
    hold_steps, loaded_steps = max(1, round(hold_time / time_step)), max(1, round(loaded_time / time_step))
    records = []
    for goal in goals:
        env = gym.make(env_id, max_episode_steps=hold_steps + loaded_steps + 1,
                       **{**env_kwargs, "stiffness_goal": "constant", "stiffness_goal_value": float(goal),
                          "load": "step", "load_force": (0.0, -float(load)),
                          "load_step_time": hold_steps * time_step})
        try:
            before, after = _run_to_rest(policy, env, seed, hold_steps, loaded_steps)
        finally:
            env.close()
        world = env.unwrapped.world
        lengths = after["lengths"]
        slack = LIMIT_FRACTION * (world.max_lengths - world.min_lengths)  # as for the pressures
        at_limit = bool(np.any((lengths <= world.min_lengths + slack) | (lengths >= world.max_lengths - slack)))
        ground = env.unwrapped.scene.ground
        grounded = ground is not None and bool(after["apex_position"][1] <= ground + GROUND_SLACK)
        stiffness = float(before["apex_stiffness"])
        records.append(DeflectionRecord(
            env_id, float(goal), stiffness, float(before["apex_error"]), float(load),
            float(before["apex_position"][1] - after["apex_position"][1]),
            float(load / stiffness) if stiffness > 0 else math.inf, at_limit, grounded))
    return tuple(records)


def deflection_markdown(records: Sequence[DeflectionRecord], name: str = "policy") -> str:
    """A markdown table of ``stiffness_demonstration`` records. A deflection that rounds
    to zero prints as 0.0 whatever its sign (an apex held still moves by rounding either
    way); the ratio of a record without a linear deflection (its apex held rigidly:
    ``predicted`` 0) prints as "-"."""
    lines = [f"| {name}: stiffness goal (N/m) | apex stiffness before the load (N/m) | apex error before (mm) "
             "| load (N) | deflection (mm) | load / stiffness (mm) | measured / linear | member on a limit "
             "| apex on the ground |", "|---:|---:|---:|---:|---:|---:|---:|---|---|"]
    for r in records:
        flags = " | ".join("yes" if flag else "no" for flag in (r.at_limit, r.grounded))
        deflection = round(1e3 * r.deflection, 1) + 0.0  # (-0.0 + 0.0 is 0.0)
        ratio = f"{r.ratio:.2f}" if math.isfinite(r.ratio) else "-"
        lines.append(f"| {r.goal:.0f} | {r.stiffness:.1f} | {1e3 * r.apex_error:.2f} | {r.load:g} "
                     f"| {deflection:.1f} | {1e3 * r.predicted:.1f} | {ratio} | {flags} |")
    return "\n".join(lines)
