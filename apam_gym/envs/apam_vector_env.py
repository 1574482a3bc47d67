"""The native vector env: many trusses stepped together in one pymunk space.

``gym.make_vec("apam_gym/Triangle-v0", num_envs=256)`` builds it (every id registers it as
its ``vector_entry_point``); it takes the same kwargs as ``gym.make``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from apam_gym.envs.config import EnvConfig, reset_pressures
from apam_gym.envs.observation import flat_observations, goal_observations, goal_reward, goal_reward_terms
from apam_gym.model.pneumatics import clamp
from apam_gym.sim.batch_world import BatchWorld
from apam_gym.sim.robot_batch import RobotBatch, robot_substeps
from apam_gym.sim.shards import BatchShards, check_threads
from apam_gym.sim.stability import default_substeps
from apam_gym.sim.truss import truss_tables
from apam_gym.task import tracking as task_module
from apam_gym.task.randomization import CommandDelay, noise_generator, robot_generators
from apam_gym.task.tracking import Task, stiffness_direction

__all__ = ["ApamVectorEnv", "make_vector_env", "takes_threads"]


class ApamVectorEnv(VectorEnv):
    """
    ## Description

    ``num_envs`` independent copies of an ``ApamEnv`` (see its docstring for the robot, the
    task, the spaces and the rewards), simulated together: every truss is a separate set
    of bodies and joints in one pymunk space, their member forces computed at once in
    numpy (``apam_gym.sim.batch_world``). Per truss it has the single env's observation,
    action, reward terms, ``is_success``, targets, loads and stiffness goals (drawn from
    the vector env's seeded generator), so a policy trained on one runs on the other.

    ## Spaces

    ``single_action_space`` and ``single_observation_space`` are the single env's
    spaces; ``action_space`` and ``observation_space`` are them batched (``num_envs``
    rows). With ``observation_mode="goal"`` the observation is the single goal env's Dict
    (``observation``, ``achieved_goal``, ``desired_goal``) with a row per truss, the reward
    its goal terms, and ``compute_reward`` relabels goals (HER), as the single goal env's.

    ## Episode End

    Each truss is truncated after ``max_episode_steps`` (the registered 200), or at once
    on a numerical failure (``info["numerical_failure"]``, ``info["failure_reason"]``);
    the other trusses go on undisturbed. There is no terminal state.

    ## Autoreset

    ``autoreset_mode=AutoresetMode.NEXT_STEP`` (the default, as Gymnasium's own vector
    envs): the step after a truss ends resets it, returning its first observation with
    reward 0 and no termination. ``AutoresetMode.SAME_STEP``: the truss is reset within
    the step that ended it; that step returns the new first observation, with the last
    one in ``info["final_obs"]`` and its info in ``info["final_info"]`` (each with its
    ``_`` mask).

    ## Substeps

    One substep length for the whole batch, fixed per scene at a bound on the stiffness
    any state of the scene can reach (``BatchWorld.substeps_per_step``): no truss makes
    the others pay for its stiffness, and none fails for want of substeps. ``substeps=k``
    fixes k per env step instead (a truss that k cannot integrate stably then fails).

    ## Threads

    ``num_threads=k`` steps the trusses as k shards of consecutive trusses, each a batch of
    its own in a pymunk space of its own, on k threads (``apam_gym.sim.shards``: the
    compiled substep loop and apex statics release the GIL). A truss's trajectory does not
    depend on k: the same seed and actions give the same bits at any count. None (the
    default): a thread per available core, but no more than one per 4,000 member-substeps
    of a step's work (``shards.default_threads``: the triangle takes 2 on 2 cores from 167
    trusses, the tripod from 116, the single from 422, the tower from 6). Ray's runners and
    other processes that share the machine's cores should take ``num_threads=1``; beside
    torch's default threads the env's lose (``integrations.sb3.make_sb3_vec_env``).

    ## Info

    Gymnasium's vector layout: every key of the single env's info as an array over the
    trusses, with a boolean ``_key`` mask of the trusses that have it; ``reward_terms`` is
    a dict of arrays.

    ## Arguments

    ``num_envs``, ``max_episode_steps``, ``autoreset_mode``, ``num_threads``, and every kwarg of
    ``gym.make`` (scene, task and actuator options, ``reset_noise``, ``observation_mode``),
    checked as ``gym.make`` checks them (``envs.config.EnvConfig``) but for two it refuses
    with a ValueError: a ``render_mode`` (render a single env) and
    ``integrator="adaptive"`` (the vector env is the batch engine).

    ## Version History

    * v0: initial release; goal mode (``observation_mode="goal"``) since 0.2.0.
    """

    metadata: ClassVar[dict[str, Any]] = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, scene: str = "triangle", max_episode_steps: int = 200,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 observation_mode: str = "flat", num_threads: int | None = None, **kwargs: Any) -> None:
        if not isinstance(max_episode_steps, int) or max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be an integer >= 1, got {max_episode_steps!r}")
        autoreset_mode = AutoresetMode(autoreset_mode)
        if autoreset_mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(f"autoreset_mode must be NEXT_STEP or SAME_STEP, got {autoreset_mode!r}")
        if kwargs.get("render_mode") is not None:
            raise ValueError("the vector env does not render; render a single env (gym.make)")
        if kwargs.get("integrator", "batch") != "batch":
            raise ValueError(f"integrator must be 'batch' in the vector env, got {kwargs['integrator']!r}")
        # the single env's configuration, every kwarg checked as gym.make checks it
        self.config = config = EnvConfig.from_kwargs(scene, observation_mode=observation_mode, **kwargs)
        self.scene, self.pneumatics, self.task_config = config.scene, config.pneumatics, config.task
        self.reset_noise = config.reset_noise
        self.observation_mode = config.observation_mode
        self.randomization = randomization = config.task.randomization
        tables = truss_tables(self.scene)
        substeps = (robot_substeps(tables, randomization) if randomization.physical
                    else self.scene.substeps or default_substeps(tables, tables.taut_margin)[0])
        self.num_threads = threads = check_threads(num_threads, num_envs,
                                                   substeps * (len(tables.members) + len(tables.rigid)))
        # every truss its own robot, or the nominal robot's: in one space, or a shard per thread
        if randomization.physical:
            self.world = RobotBatch(tables, num_envs, randomization, threads, substeps)
        elif threads > 1:
            self.world = BatchShards.of_scene(self.scene, num_envs, threads, tables)
        else:
            self.world = BatchWorld(self.scene, num_envs, tables=tables)
        self._robot_rngs: list[np.random.Generator] | None = None
        self._noise_rng: np.random.Generator | None = None
        self.model = config.model(self.world.member_models)
        self.num_envs = num_envs
        self.max_episode_steps = max_episode_steps
        self.metadata = {**self.metadata, "autoreset_mode": autoreset_mode}
        self.autoreset_mode = autoreset_mode
        self.single_action_space = config.action_space()
        self.single_observation_space = config.observation_space()
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        guide = self.scene.nodes[self.scene.apex].guide
        self.tasks = [Task(self.task_config, self.scene.time_step, guide) for _ in range(num_envs)]
        n = len(self.scene.apams)
        self._steps = np.zeros(num_envs, dtype=int)
        self._previous_action = np.zeros((num_envs, 2 * n))
        self._loads = np.zeros((num_envs, 2))
        # every truss's unit direction of the apex stiffness (stiffness_direction), set
        # where its load is: a load holds over many steps
        self._directions = np.zeros((num_envs, 2))
        self._done = np.zeros(num_envs, dtype=bool)
        self._starts = np.zeros((num_envs, 2))
        self._targets = np.zeros((num_envs, 2))
        self._goals = np.zeros(num_envs)  # every truss's stiffness goal (with a goal)
        self._mask_keys: dict[tuple[str, ...], list[str]] = {}  # the info's "_key" masks, by its keys
        self._delay = CommandDelay(num_envs, (n, 2), randomization.action_delay)

    # -- reset -------------------------------------------------------------------------
    def _reset_trusses(self, trusses: np.ndarray) -> None:
        """Start trusses anew: scene positions at rest, start pressures (with the
        ``reset_noise`` spread), a new target, load and stiffness goal each."""
        if trusses.size == 0:
            return
        pressures = reset_pressures(self.pneumatics, self.reset_noise, self.np_random, len(trusses))
        positions = np.repeat(self.world.start_positions[None], len(trusses), axis=0)
        if self.randomization.physical:
            self.world.set_robots(trusses, [self.randomization.draw(self._robot_rngs[k]) for k in trusses.tolist()])
        self.world.set_state(trusses, positions, np.zeros_like(positions), pressures)
        self._delay.reset(trusses, pressures)
        apex_start = self.world.start_positions[self.scene.apex]
        for k in trusses.tolist():
            self.tasks[k].reset(self.np_random, apex_start)
            self._loads[k] = self.tasks[k].load(0)
            self._targets[k] = self.tasks[k].target(0)  # fixed over the episode unless moving
            if self.task_config.has_stiffness_goal:
                self._goals[k] = self.tasks[k].stiffness_goal
        self._directions[trusses] = stiffness_direction(self._loads[trusses], self.task_config.stiffness_direction)
        self._steps[trusses] = 0
        self._previous_action[trusses] = self.pneumatics.action_from_command(pressures)
        self._starts[trusses] = apex_start

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        if isinstance(seed, list):
            raise ValueError("seed must be an int or None: the trusses share one generator")
        super().reset(seed=seed)
        if self.randomization.active and (seed is not None or self._robot_rngs is None):
            # truss k's robots are the single env's seeded with seed + k
            self._robot_rngs = robot_generators(seed, self.num_envs, self.np_random)
            self._noise_rng = noise_generator(seed, self.np_random)
        self._reset_trusses(np.arange(self.num_envs))
        self.world.load = self._loads.copy()
        self._done[:] = False
        observation, info, _ = self._observe(np.zeros(self.num_envs, dtype=int), [None] * self.num_envs,
                                             np.zeros(self.num_envs, dtype=bool), self._previous_action)
        return observation, info

    # -- step --------------------------------------------------------------------------
    def step(self, actions):
        actions = np.asarray(actions, dtype=float).reshape(self.num_envs, -1)
        commands = self.pneumatics.command_from_action(actions)  # raises on NaN
        clipped = clamp(actions, -1.0, 1.0)
        next_step = self.autoreset_mode is AutoresetMode.NEXT_STEP
        restarting = np.flatnonzero(self._done) if next_step else np.zeros(0, dtype=int)
        self._update_loads()
        commands = self._delay.push(commands)
        # (shards on threads take the apex statics with the step: BatchShards.step)
        measuring = {"directions": self._directions} if isinstance(self.world, BatchShards) else {}
        substeps, reasons = self.world.step(commands, self._loads, self.pneumatics, **measuring)
        failed = (np.zeros(self.num_envs, dtype=bool) if reasons.count(None) == self.num_envs
                  else np.array([reason is not None for reason in reasons], dtype=bool))
        if failed.any():  # their state is their step's start, as the single env restores it
            k = np.flatnonzero(failed)
            start_positions, start_velocities = self.world.step_start
            self.world.set_state(k, start_positions[k], start_velocities[k], self.world.start_pressures[k])
        self._steps += 1
        if restarting.size:  # NEXT_STEP: the step after an end is the truss's reset
            self._reset_trusses(restarting)
            failed[restarting] = False
            for k in restarting.tolist():
                reasons[k] = None
        self.world.load = self._loads.copy()
        observation, info, terms = self._observe(np.full(self.num_envs, substeps), reasons, failed, clipped)
        reward = sum(terms.values())
        truncated = failed | (self._steps >= self.max_episode_steps)
        if restarting.size:  # a reset's step: no reward, no end, the reset's previous action kept
            kept = np.ones(self.num_envs, dtype=bool)
            kept[restarting] = False
            reward[restarting] = 0.0
            for value in info["reward_terms"].values():
                value[restarting] = 0.0
            self._previous_action[kept] = clipped[kept]
            truncated &= kept
        else:
            self._previous_action[:] = clipped
        terminated = np.zeros(self.num_envs, dtype=bool)
        if not next_step and truncated.any():  # SAME_STEP: reset within this step
            ended = np.flatnonzero(truncated)
            final_info = info
            final_observation = observation
            self._reset_trusses(ended)
            self.world.load = self._loads.copy()
            observation, info, _ = self._observe(np.full(self.num_envs, substeps), reasons, failed, clipped)
            info["final_obs"] = np.array([(final_observation[k] if self.observation_mode == "flat" else
                                           {key: value[k] for key, value in final_observation.items()})
                                          if truncated[k] else None for k in range(self.num_envs)], dtype=object)
            info["_final_obs"] = truncated.copy()
            info["final_info"] = final_info
            info["_final_info"] = truncated.copy()
        self._done = truncated.copy()
        return observation, reward, terminated, truncated, info

    def _update_loads(self) -> None:
        """Every truss's load for its coming step. Only those that can change are asked
        for (in truss order, so the random draws are the same): none and constant loads
        hold from the reset, a random one changes at multiples of its hold steps."""
        load = self.task_config.load
        if load in ("none", "constant"):
            return
        if load == "random":
            due = np.flatnonzero(self._steps % self.tasks[0].hold_steps == 0)
        else:
            due = np.arange(self.num_envs)
        if due.size == 0:
            return
        self._loads[due] = [self.tasks[k].load(step) for k, step in zip(due.tolist(), self._steps[due].tolist(),
                                                                         strict=True)]
        self._directions[due] = stiffness_direction(self._loads[due], self.task_config.stiffness_direction)

    # -- observation, reward and info ----------------------------------------------------
    def _observe(self, substeps: np.ndarray, reasons: list[str | None], failed: np.ndarray,
                 actions: np.ndarray):
        """Observation, info and reward terms of every truss; ``failed`` (N,) marks the
        trusses whose ``reasons`` entry is not None."""
        world, config, scene = self.world, self.task_config, self.scene
        apex = world.positions[:, scene.apex]
        if config.target == "moving":
            self._targets = np.array([task.target(int(step)) for task, step in zip(self.tasks, self._steps,
                                                                                  strict=True)])
        target = self._targets.copy()
        lengths = world.lengths()
        tensions, _ = world.tensions_and_stiffnesses(lengths, world.pressures)
        k_apex = world.apex_stiffness(self._directions)
        goals = self._goals.copy() if config.has_stiffness_goal else None
        error = apex - target
        info: dict[str, Any] = {
            "apex_position": apex.copy(),
            "target": target,
            "apex_error": np.hypot(error[:, 0], error[:, 1]),
            "apex_stiffness": k_apex,
            "pressures": world.pressures.copy(),
            "lengths": lengths,
            "tensions": tensions,
            "load": self._loads.copy(),
            "substeps": np.asarray(substeps, dtype=int),
            "numerical_failure": failed.copy(),  # (step goes on using failed)
        }
        terms, info["is_success"] = task_module.outcome_rows(config, apex, target, k_apex, goals, actions,
                                                             self._previous_action)
        if goals is not None:
            info["stiffness_goal"] = goals
        if self.randomization.physical:
            info["robot"] = world.factors
        if failed.any():
            info["failure_reason"] = np.array([reason or "" for reason in reasons], dtype=object)
            info["_failure_reason"] = failed.copy()
        keys = tuple(info)
        unmasked = self._mask_keys.get(keys)
        if unmasked is None:  # (the keys of a config's info, with or without a failure: two sets)
            unmasked = self._mask_keys[keys] = [f"_{key}" for key in keys if key[0] != "_" and f"_{key}" not in info]
        info.update(zip(unmasked, np.ones((len(unmasked), self.num_envs), dtype=bool), strict=True))  # all have them
        seen_apex, seen_lengths, seen_pressures = apex, lengths, world.pressures
        if self.randomization.noisy:  # (the observation's copies: the state and info keep the trusses' own)
            seen_apex, seen_lengths, seen_pressures = self.randomization.noise(self._noise_rng, apex, lengths,
                                                                               world.pressures)
        observation = flat_observations(self.pneumatics, seen_apex, self._starts, world.velocities[:, scene.apex],
                                        target, seen_pressures, seen_lengths, world.min_lengths, world.max_lengths,
                                        self._loads if config.has_load else None, goals, k_apex)
        if self.observation_mode == "goal":  # the single goal env's Dict and reward terms, row by row
            observation = goal_observations(observation, apex, target, k_apex, goals)
            terms = {**goal_reward_terms(config, observation["achieved_goal"], observation["desired_goal"]),
                     "smoothness": terms["smoothness"]}
        info["reward_terms"] = {name: value.copy() for name, value in terms.items()}
        info["_reward_terms"] = np.ones(self.num_envs, dtype=bool)
        return observation, info, terms

    def close_extras(self, **kwargs: Any) -> None:
        """Stop the shards' threads (with ``num_threads`` > 1)."""
        if isinstance(self.world, BatchShards):
            self.world.close()

    def compute_reward(self, achieved_goal, desired_goal, info) -> np.ndarray:
        """The goal mode's step reward for any goals (HER relabelling), as the single goal
        env's ``compute_reward``: vectorised over the leading axes of the goals, the
        smoothness term read from ``info["reward_terms"]`` (this env's info, a dict of
        arrays, or a sequence of per-truss dicts as SB3's infos)."""
        if self.observation_mode != "goal":
            raise AttributeError("compute_reward is the goal mode's (observation_mode='goal')")
        terms = info["reward_terms"] if isinstance(info, dict) else None
        if terms is not None:
            smoothness = np.asarray(terms["smoothness"], dtype=float)
        else:
            smoothness = np.array([i["reward_terms"]["smoothness"] for i in np.ravel(info)])
            smoothness = smoothness.reshape(np.shape(achieved_goal)[:-1])
        return goal_reward(self.task_config, achieved_goal, desired_goal, smoothness)


def make_vector_env(num_envs: int = 1, **kwargs: Any) -> gym.vector.VectorEnv:
    """The registered ``vector_entry_point``."""
    return ApamVectorEnv(num_envs=num_envs, **kwargs)


def takes_threads(env_id: str) -> bool:
    """Whether ``env_id``'s vector env is this one, which takes ``num_threads`` (the trusses'
    ids; the bending device's vector env has no threads)."""
    return gym.spec(env_id).vector_entry_point == f"{__name__}:make_vector_env"

