"""The Gymnasium environment: the robot's world (the batch engine's BatchedWorld, or its
AdaptiveWorld) and a Task, glued together."""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from apam_gym.envs.config import RENDER_MODES, EnvConfig, EnvModel, reset_pressures, start_pressures
from apam_gym.envs.observation import flat_observations, goal_observations, goal_reward, goal_reward_terms
from apam_gym.model.pneumatics import clamp
from apam_gym.scene import Scene
from apam_gym.sim.adaptive_world import AdaptiveWorld
from apam_gym.sim.robot_batch import robot_substeps, robot_tables
from apam_gym.sim.single_truss import BatchedWorld
from apam_gym.sim.truss import truss_tables
from apam_gym.sim.truss_world import TrussWorld
from apam_gym.task.randomization import NOMINAL, CommandDelay, noise_generator, robot_generators
from apam_gym.task.tracking import Task

__all__ = ["ApamEnv", "ApamGoalEnv", "EnvModel", "make_env", "start_pressures"]

# the world of each ``integrator`` (envs.config.INTEGRATORS): one truss of the vector env's
# engine at its default count, and the same engine at adaptive substeps
WORLDS: dict[str, type[TrussWorld]] = {"batch": BatchedWorld, "adaptive": AdaptiveWorld}


class ApamEnv(gym.Env):
    """
    ## Description

    A planar truss robot whose members are Antagonistic Pneumatic Artificial Muscles
    (APAMs, Hu and Alspach's model: an inner and an outer chamber whose pressures set each
    member's length and stiffness independently). The agent commands the two chamber
    pressures of every APAM; the chambers follow first-order dynamics toward the commands
    within their material limits, and the truss (pymunk point masses, APAM members driven
    by the analytic pressure-to-force model, hard length limits) moves under gravity and
    the task's loads. The goal is to hold the apex on a target and, when the task has a
    stiffness goal, to give the apex that stiffness along the load direction. The default
    task of every id is the full task: a random target, random apex loads (a new one
    every 0.5 s, uniform in the disk of radius 3 N) and a random stiffness goal along the
    load, from a range the chamber limits can give on a grid over the target disk and
    those loads (``python -m apam_gym.reports.bench feasibility``). An apex
    on a guide (Single) gets its targets on the guide, where it can reach them.

    Scenes (`scene=`): `single` (one vertical APAM carrying a mass on a guide),
    `triangle` (an apex on two APAMs), `tripod` (an apex on three APAMs: over-actuated),
    `tower` (two bays of APAMs and a rigid member), or a path to a scene YAML file.

    ## Action Space

    `Box(-1, 1, (2 n,), float32)` for n APAMs, ordered `[p_in_0, p_out_0, p_in_1, ...]`:
    each entry maps linearly onto its chamber's command range (-1: the inner vacuum floor
    or 0 Pa outer, +1: the chamber's maximum; LDPE: -101.3 to 20 kPa inner, 0 to 20 kPa
    outer). Out-of-range actions are clipped (Box semantics); a NaN or inf action raises
    ValueError.

    ## Observation Space

    `Box(-inf, inf, (d,), float64)`, every entry scaled to order one:

    | entries   | observation                                               | scale            |
    |-----------|-----------------------------------------------------------|------------------|
    | 2         | apex position minus its start position                    | / 0.05 m         |
    | 2         | apex velocity                                             | / 0.5 m/s        |
    | 2         | target minus apex position                                | / 0.05 m         |
    | 2 n       | chamber pressures, mapped like the action onto [-1, 1]    | chamber limits   |
    | n         | member lengths, min length -> -1, max length -> +1        | length limits    |
    | 2         | apex load (only when the task has loads)                  | / 10 N           |
    | 2         | ln(k_goal / 300 N/m), ln(k_apex / k_goal) (only with a goal) | log ratios    |
    |           | (k_apex clipped to [1e-3, 1e12] N/m in every log)         |                  |

    so d = 6 + 3 n (+2 with loads, +2 with a stiffness goal: 10 + 3 n by default). With
    `observation_mode="goal"` the observation is a Dict (for HER): `observation` (the rows
    above without the target row), `achieved_goal` (apex / 0.05 m, and ln(k_apex / 300 N/m)
    with a goal) and `desired_goal` (target / 0.05 m, and ln(k_goal / 300 N/m)).

    k_apex is `info["apex_stiffness"]` (N/m): the model's apex stiffness along the load
    direction (the `stiffness_direction` without a load) of the truss as it is, its guides,
    rigid members, members held on a length limit and nodes resting on the ground acting
    as constraints (`TrussWorld.apex_stiffness`, `apam_gym.sim.truss_world`). It is `inf` where the constraints hold the
    apex rigidly along that direction (across the single scene's guide; along an apex
    member held on a limit), 0 for a mechanism, negative where the configuration is
    unstable. The logs above clip it to [1e-3, 1e12] N/m (`task.STIFFNESS_FLOOR`,
    `STIFFNESS_CEILING`), so the observation stays finite.

    ## Rewards

    The sum of named terms, each in `info["reward_terms"]`:
    `position = -position_weight * |apex - target| / position_scale`,
    `stiffness = -stiffness_weight * min(|ln(k_apex / k_goal)|, ln 1000)` (with a goal),
    `smoothness = -smoothness_weight * mean((a_t - a_{t-1})^2)`. The reward is <= 0; with
    the defaults a 1 cm error costs 1 per step and the stiffness term at most 3.45.

    ## Starting State

    Nodes at the scene's positions, at rest; every inner chamber at 0 Pa and every outer
    chamber at the midpoint of its range (so each member's rest length is the model's
    L_crit). With `reset_noise > 0` each chamber starts uniformly within that fraction of
    its range around those pressures. The target and stiffness goal are drawn then.

    ## Episode End

    There is no terminal state. The episode is truncated by the registered
    `max_episode_steps` (200 steps of 0.02 s: 4 s), or at once when the simulator meets a
    state it cannot integrate: then `info["numerical_failure"]` is True and
    `info["failure_reason"]` says why.

    ## Arguments

    `gym.make("apam_gym/Triangle-v0", **kwargs)`; every TaskConfig field (`target`,
    `target_offset`, `target_radius`, `target_period`, `load`, `load_force`,
    `load_step_time`, `load_random_max`, `load_hold`, `stiffness_direction`,
    `stiffness_goal`, `stiffness_goal_value`, `stiffness_goal_range`, the reward weights,
    success thresholds and `randomization`: domain randomisation, off by default, a robot
    drawn per episode (APAM geometry, apex mass, time constants, damping), observation
    noise and an actuation delay, the draws in `info["robot"]`: `task.randomization`) and
    these:

    | kwarg              | meaning                                                   | default       |
    |--------------------|-----------------------------------------------------------|---------------|
    | `scene`            | scene name or YAML path                                   | per id        |
    | `render_mode`      | None, `"rgb_array"` or `"human"`                          | None          |
    | `observation_mode` | `"flat"` or `"goal"` (a Dict for HER)                     | `"flat"`      |
    | `reset_noise`      | starting pressure spread, fraction of each chamber range  | 0.0           |
    | `gravity`          | gravity vector (m/s^2) or None                            | scene's       |
    | `time_step`        | env step (s)                                              | 0.02          |
    | `integrator`       | `"batch"` or `"adaptive"` (see below)                     | `"batch"`     |
    | `substeps`         | pymunk steps per env step, 0 = the integrator's own       | 0             |
    | `max_substeps`     | ceiling of the substeps per env step (see below)          | 2000          |
    | `apex_mass`        | apex node mass (kg)                                       | 0.2           |
    | actuator fields    | `radius`, `membrane_length`, `cells`, `min_cell_length`,  | scene's       |
    |                    | `material`, `inner_min`, `inner_max`, `outer_max`,        |               |
    |                    | `tau_inner`, `tau_outer`, `damping` (every APAM)          |               |

    An unknown kwarg raises ValueError listing the allowed ones.

    `integrator="batch"` steps the truss as one truss of the vector env
    (`apam_gym.sim.single_truss.BatchedWorld`): a fixed substep length per scene from a bound on
    the stiffness any state of the scene can reach (`substeps=0`; a scene whose count
    exceeds `max_substeps` is refused with a ValueError when the env is built), pymunk's
    step and the member forces run from compiled code, so that a single env and a truss of
    `gym.make_vec` follow the same trajectory bit for bit. `integrator="adaptive"` is the
    same engine (`apam_gym.sim.adaptive_world.AdaptiveWorld`) with its substeps chosen at
    every quarter step from the step's own stiffness bound and shortened where a member
    or node nears a limit (`max_substeps` caps them): 2x to 5x more accurate at contacts,
    at several times the substeps and the wall time (both within the accuracy bench's
    bound: `python -m apam_gym.reports.bench accuracy`).

    The task defaults are TaskConfig's (`target="random"`, `load="random"` with
    `load_random_max=3.0` N, `stiffness_goal="random"`) with the `stiffness_goal_range` its
    scene declares (`stiffness_goals`, N/m): Single 30 to 300, Triangle 120 to 260, Tripod
    100 to 500, Tower 8 to 30; a scene file without one gets TaskConfig's 120 to 260, which
    `python -m apam_gym.reports.bench feasibility` has not checked for it. The position-only task is
    `load="none", stiffness_goal="none"`; position under loads is `stiffness_goal="none"`;
    the paper's 7.5 N load is `load="constant"` (or `"step"`) with `load_force=(0, -7.5)`.

    ## Version History

    * v0: initial release; the default task is the full task (random loads and stiffness
      goal); the triangle, tripod and tower stand on a ground; an apex on a guide gets
      its targets on the guide; `info["apex_stiffness"]` counts members held on a length
      limit, and the ground, as the constraints they are; the default integrator is the
      vector env's (`integrator="batch"`; the adaptive substeps stay as
      `integrator="adaptive"`, on the same engine since 0.2.0).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": list(RENDER_MODES), "render_fps": 50}

    def __init__(
        self,
        scene: str | Scene = "triangle",
        render_mode: str | None = None,
        observation_mode: str = "flat",
        reset_noise: float = 0.0,
        integrator: str = "batch",
        **options: Any,
    ) -> None:
        self.config = config = EnvConfig.from_kwargs(
            scene, render_mode=render_mode, observation_mode=observation_mode, reset_noise=reset_noise,
            integrator=integrator, **options)
        self.scene, self.task_config, self.pneumatics = config.scene, config.task, config.pneumatics
        self.render_mode = render_mode
        self.observation_mode = observation_mode
        self.reset_noise = config.reset_noise
        self.integrator = integrator
        self.randomization = randomization = config.task.randomization
        # with drawn robots every one takes the substeps of the randomisation's stiffest
        self._nominal_tables = tables = truss_tables(self.scene)
        self._substeps = robot_substeps(tables, randomization) if randomization.physical else None
        self.world = WORLDS[integrator](self.scene, tables=tables, substeps=self._substeps)
        self.robot, self._robot_pneumatics = NOMINAL, self.pneumatics
        self._robot_rng: np.random.Generator | None = None
        self._noise_rng: np.random.Generator | None = None
        self._delay = CommandDelay(1, (config.apams, 2), randomization.action_delay)
        self.model = config.model(self.world.member_models)
        self.task = Task(self.task_config, self.scene.time_step,
                         self.scene.nodes[self.scene.apex].guide)
        n = config.apams
        self.action_space = config.action_space()
        self.observation_space = config.observation_space()
        self._renderer = None
        self._step = 0
        self._previous_action = np.zeros(2 * n)
        self._load = np.zeros(2)

    # -- gymnasium API -----------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        randomization = self.randomization
        if randomization.active and (seed is not None or self._robot_rng is None):
            self._robot_rng = robot_generators(seed, 1, self.np_random)[0]
            self._noise_rng = noise_generator(seed, self.np_random)
        if randomization.physical:
            robot = randomization.draw(self._robot_rng)
            if robot != self.robot or robot != NOMINAL or self.integrator != "batch":
                tables = robot_tables(self._nominal_tables, robot)
                self.world = WORLDS[self.integrator](tables.scene, tables=tables, substeps=self._substeps)
                self._robot_pneumatics = tables.scene.pneumatics
            self.robot = robot
        elif self.integrator != "batch":
            # a fresh space: pymunk keeps solver warm starts and contacts from step to step
            self.world = WORLDS[self.integrator](self.scene)
        # (the batch's world is placed anew below: its set_state clears the truss's warm
        # starts and bias velocities and starts its leapfrog afresh, as in a new world;
        # building one took most of a reset)
        pressures = reset_pressures(self.pneumatics, self.reset_noise, self.np_random)
        positions = np.array([node.position for node in self.scene.nodes])
        self.world.set_state(positions, np.zeros_like(positions), pressures)
        self._command = pressures.copy()
        self._delay.reset(np.zeros(1, dtype=int), pressures[None])
        self.task.reset(self.np_random, positions[self.scene.apex])
        self._step = 0
        self._previous_action = self.pneumatics.action_from_command(pressures)
        self._load = self.task.load(0)
        self.world.external_force = self._load
        observation, info, _ = self._observe(substeps=0)
        if self.render_mode == "human":
            self.render()
        return observation, info

    def step(self, action):
        action = np.asarray(action, dtype=float)
        command = self.pneumatics.command_from_action(action)  # raises on NaN
        clipped = clamp(action, -1.0, 1.0)
        self._load = self.task.load(self._step)
        self.world.external_force = self._load
        last_good = (self.world.positions(), self.world.velocities(), self.world.pressures)
        command = self._delay.push(command[None])[0]  # (the same commands without a delay)
        report = self.world.step(command, self._robot_pneumatics)
        if report.failure is not None:
            self.world.set_state(*last_good)
        self._step += 1
        observation, info, task_terms = self._observe(report.substeps, (clipped, self._previous_action))
        terms = self._reward_terms(observation, info, task_terms)
        self._previous_action = clipped
        info["reward_terms"] = terms
        info["numerical_failure"] = report.failure is not None
        if report.failure is not None:
            info["failure_reason"] = report.failure
        if self.render_mode == "human":
            self.render()
        return observation, float(sum(terms.values())), False, report.failure is not None, info

    def _reward_terms(self, observation: Any, info: dict[str, Any],
                      task_terms: dict[str, float]) -> dict[str, float]:
        """The step's reward terms, given the task's (``Task.reward_terms``)."""
        return task_terms

    def _observe(self, substeps: int, actions: tuple[np.ndarray, np.ndarray] | None = None
                 ) -> tuple[Any, dict[str, Any], dict[str, float]]:
        """Observation and info at the current state, and the task's reward terms for
        ``actions``, the step's clipped action and the one before it: an empty dict
        without them (a reset)."""
        world, task, scene = self.world, self.task, self.scene
        positions = world.positions()
        apex = positions[scene.apex]
        target = task.target(self._step)
        lengths = world.lengths()
        tensions, _ = world.tensions_and_stiffnesses(lengths)
        direction = task.stiffness_direction(self._load)
        k_apex = world.apex_stiffness(direction)
        info: dict[str, Any] = {  # (positions, target, lengths and tensions are new arrays)
            "apex_position": apex.copy(),
            "target": target,
            "apex_error": float(np.hypot(*(apex - target))),
            "apex_stiffness": float(k_apex),
            "pressures": world.pressures.copy(),
            "lengths": lengths,
            "tensions": tensions,
            "load": self._load.copy(),
            "substeps": int(substeps),
            "reward_terms": {},
            "numerical_failure": False,
        }
        if task.stiffness_goal is not None:
            info["stiffness_goal"] = float(task.stiffness_goal)
        if self.randomization.physical:
            info["robot"] = self.robot.as_dict()
        if actions is None:
            terms, info["is_success"] = {}, task.is_success(apex, target, k_apex)
        else:
            terms, info["is_success"] = task.outcome(apex, target, k_apex, *actions)

        goal = None if task.stiffness_goal is None else np.array([task.stiffness_goal], dtype=float)
        seen_apex, seen_lengths, seen_pressures = apex[None], lengths[None], world.pressures[None]
        if self.randomization.noisy:  # (the observation's copies: the state and info keep the truss's own)
            seen_apex, seen_lengths, seen_pressures = self.randomization.noise(
                self._noise_rng, seen_apex, seen_lengths, seen_pressures)
        flat = flat_observations(self.pneumatics, seen_apex, task.start[None], world.velocities()[None, scene.apex],
                                 target[None], seen_pressures, seen_lengths, world.min_lengths, world.max_lengths,
                                 self._load[None] if self.task_config.has_load else None, goal,
                                 np.array([k_apex]))
        if self.observation_mode == "flat":
            observation = flat[0]
        else:
            observation = {key: value[0] for key, value in
                           goal_observations(flat, apex[None], target[None], np.array([k_apex]), goal).items()}
        return observation, info, terms

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode to make")
            return None
        if self._renderer is None:
            from apam_gym.render.renderer import TrussRenderer  # imported only when asked for

            self._renderer = TrussRenderer(self.scene, self.render_mode,
                                           self.metadata["render_fps"])
        return self._renderer.draw(self.world, self.task.target(self._step), self._load,
                                   self.pneumatics, time=self._step * self.scene.time_step)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class ApamGoalEnv(ApamEnv):
    """ApamEnv with a goal-style Dict observation and ``compute_reward`` (for HER).

    Made by ``gym.make(id, observation_mode="goal")``; see ApamEnv for everything else.
    """

    def __init__(self, scene: str | Scene = "triangle", **kwargs: Any) -> None:
        kwargs.setdefault("observation_mode", "goal")
        if kwargs["observation_mode"] != "goal":
            raise ValueError("ApamGoalEnv needs observation_mode='goal'")
        super().__init__(scene, **kwargs)

    def _reward_terms(self, observation: Any, info: dict[str, Any],
                      task_terms: dict[str, float]) -> dict[str, float]:
        terms = {name: float(value) for name, value in goal_reward_terms(
            self.task_config, observation["achieved_goal"], observation["desired_goal"]).items()}
        terms["smoothness"] = task_terms["smoothness"]
        return terms

    def compute_reward(self, achieved_goal, desired_goal, info) -> np.ndarray | float:
        """The step reward for any goals (HER relabelling); vectorised over batches.

        The smoothness term does not depend on the goal and is read from
        ``info["reward_terms"]`` (a dict, or an array of dicts for a batch).
        """
        if isinstance(info, dict):
            smoothness = info["reward_terms"]["smoothness"]
        else:
            smoothness = np.array([i["reward_terms"]["smoothness"] for i in np.ravel(info)])
            smoothness = smoothness.reshape(np.shape(achieved_goal)[:-1])
        return goal_reward(self.task_config, achieved_goal, desired_goal, smoothness)


def make_env(scene: str | Scene = "triangle", observation_mode: str = "flat",
             **kwargs: Any) -> ApamEnv:
    """The registered entry point: an ApamEnv, or an ApamGoalEnv for ``"goal"`` mode.

    (A flat env must not define ``compute_reward``: stable-baselines3 would take it for a
    goal env.)
    """
    if observation_mode == "goal":
        return ApamGoalEnv(scene, observation_mode="goal", **kwargs)
    return ApamEnv(scene, observation_mode=observation_mode, **kwargs)
