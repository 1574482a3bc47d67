"""The bending device's Gymnasium environment (``apam_gym/Bender-v0``): its world
(``sim.bending_world``), the chambers' pneumatics and its task (``task.bending``), glued
together; ``BenderRows`` is the one core the single env and the vector env step."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from apam_gym.model.pneumatics import Pneumatics, clamp, material_limits, relax_pressures
from apam_gym.scene import BendingDevice, load_device
from apam_gym.sim.bending_world import BendingWorld
from apam_gym.sim.robot_batch import BendingRobots
from apam_gym.task.bending import BenderTask, BenderTaskConfig, wrap_angle
from apam_gym.task.randomization import CommandDelay, Randomization, noise_generator, robot_generators
from apam_gym.task.tracking import STIFFNESS_CEILING, STIFFNESS_FLOOR

__all__ = ["BenderConfig", "BenderEnv", "BenderRows"]

# observation scales: positions and errors (m), velocities (m/s), bends (rad), loads (N),
# the tip's stiffness goal (N/m, its log observed)
POSITION_SCALE, VELOCITY_SCALE, BEND_SCALE, LOAD_SCALE, STIFFNESS_SCALE = 0.05, 0.5, 0.3, 0.1, 100.0
# draws of a target with a stiffness goal until its rest is stable (a positive stiffness)
GOAL_DRAWS = 20
# the device fields gym.make takes over its scene's (the pressure limits come from the
# pneumatics)
DEVICE_FIELDS = tuple(f.name for f in dataclasses.fields(BendingDevice)
                      if f.name not in ("inner_min", "inner_max", "outer_max", "name", "description"))
TASK_FIELDS = tuple(f.name for f in dataclasses.fields(BenderTaskConfig))
PNEUMATIC_FIELDS = ("material", "inner_min", "inner_max", "outer_max", "tau_inner", "tau_outer")


@dataclass(frozen=True)
class BenderConfig:
    """Every kwarg of ``gym.make("apam_gym/Bender-v0", ...)`` and ``make_vec``, checked once:
    the device (its ``scene``: a shipped name, a YAML path or a ``BendingDevice``, with any
    of its fields replaced by a kwarg of the same name), its pneumatics (three commands:
    the inner chamber, chamber 0 and the tied opposite pair, each with its material's range
    and a first-order time constant), the task and its ``randomization``
    (``task.randomization``: drawn devices, noise, delay; none by default)."""

    device: BendingDevice
    pneumatics: Pneumatics
    task: BenderTaskConfig
    reset_noise: float
    render_mode: str | None
    randomization: Randomization = dataclasses.field(default_factory=Randomization)

    @classmethod
    def from_kwargs(cls, scene: str | Path | BendingDevice = "bender", render_mode: str | None = None,
                    reset_noise: float = 0.0, randomization: Any = None, **options: Any) -> BenderConfig:
        allowed = set(DEVICE_FIELDS) | set(TASK_FIELDS) | set(PNEUMATIC_FIELDS) | {"randomization"}
        unknown = set(options) - allowed
        if unknown:
            raise ValueError(f"unknown option(s) {sorted(unknown)}; allowed: scene, render_mode, reset_noise, "
                             f"{sorted(allowed)}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if isinstance(reset_noise, bool) or not (isinstance(reset_noise, (int, float)) and 0.0 <= reset_noise <= 1):
            raise ValueError(f"reset_noise must be in [0, 1], got {reset_noise!r}")
        limits = material_limits(options.get("material", "ldpe"))
        limits = dataclasses.replace(limits, **{name: options[name] for name in ("inner_min", "inner_max",
                                                                                  "outer_max") if name in options})
        taus = []
        for name in ("tau_inner", "tau_outer"):
            tau = options.get(name, 0.05)
            if isinstance(tau, bool) or not (isinstance(tau, (int, float)) and math.isfinite(tau)
                                             and 0.0 <= tau <= 3600.0):
                raise ValueError(f"{name} must be a finite number in [0, 3600] (s), got {tau!r}")
            taus.append(float(tau))
        # two rows [p_in, p_near] and [p_in, p_opposite]: the inner chamber is one, in both
        pneumatics = Pneumatics.from_limits([limits, limits], *taus)
        base = scene if isinstance(scene, BendingDevice) else load_device(scene)
        device = dataclasses.replace(base, **{name: options[name] for name in DEVICE_FIELDS if name in options},
                                     inner_min=limits.inner_min, inner_max=limits.inner_max,
                                     outer_max=limits.outer_max)
        task = BenderTaskConfig(**{name: options[name] for name in TASK_FIELDS if name in options})
        return cls(device, pneumatics, task, float(reset_noise), render_mode, Randomization.of(randomization))

    @property
    def lower(self) -> np.ndarray:
        """The commands' lowest ``(p_in, p_near, p_opposite)`` (Pa)."""
        return _commands(self.pneumatics.lower)

    @property
    def upper(self) -> np.ndarray:
        """The commands' highest ``(p_in, p_near, p_opposite)`` (Pa)."""
        return _commands(self.pneumatics.upper)

    @property
    def observation_size(self) -> int:
        return (7 + self.task.angle_goal + 3 + 2 * self.device.cells + 2 * (self.task.load != "none")
                + 2 * self.task.stiffness_goal)

    def action_space(self) -> gym.spaces.Box:
        return gym.spaces.Box(-1.0, 1.0, (3,), np.float32)

    def observation_space(self) -> gym.spaces.Box:
        return gym.spaces.Box(-np.inf, np.inf, (self.observation_size,), np.float64)

    @property
    def tip_start(self) -> np.ndarray:
        """The straight device's tip (m), every cell at L_crit: where an episode starts and
        the observation's position origin."""
        d = self.device
        axis = np.array([-math.sin(d.base_angle), math.cos(d.base_angle)])
        return np.array(d.base, dtype=float) + d.cells * d.cell.apam.critical_length * axis

    def new_task(self) -> BenderTask:
        """A ``BenderTask`` of this device and task (its statics, targets and loads)."""
        d = self.device
        return BenderTask(self.task, d.cell, d.cells, d.masses, d.gravity, self.lower, self.upper,
                          d.time_step)

    def actions_from_commands(self, commands: np.ndarray) -> np.ndarray:
        """The actions (..., 3) in [-1, 1] that command ``commands`` (..., 3) ``(p_in,
        p_near, p_opposite)`` (Pa), clipped: ``Pneumatics.action_from_command``'s."""
        return _commands(self.pneumatics.action_from_command(_two_rows(commands)))


def _commands(two_rows: np.ndarray) -> np.ndarray:
    """(..., 3) ``(p_in, p_near, p_opposite)`` from the pneumatics' (..., 2, 2) rows
    ``[[p_in, p_near], [p_in, p_opposite]]`` (the inner chamber one, in both)."""
    two_rows = np.asarray(two_rows)
    return two_rows.reshape(*two_rows.shape[:-2], 4)[..., [0, 1, 3]]


def _two_rows(commands: np.ndarray) -> np.ndarray:
    """The pneumatics' (..., 2, 2) rows of (..., 3) commands or actions (``_commands``'
    inverse)."""
    commands = np.asarray(commands, dtype=float)
    return commands[..., [0, 1, 0, 2]].reshape(*commands.shape[:-1], 2, 2)


def _chambers(commands: np.ndarray) -> np.ndarray:
    """(..., 4) the world's ``(p_in, p_0, p_1, p_2)`` from (..., 3) ``(p_in, p_near,
    p_opposite)``: chambers 1 and 2 tied (``model.bending``)."""
    return commands[..., [0, 1, 2, 2]]


class BenderRows:
    """``count`` bending devices with their pneumatics and tasks, stepped together: the core
    of ``BenderEnv`` (one row) and ``BenderVectorEnv``."""

    def __init__(self, config: BenderConfig, count: int) -> None:
        self.config = config
        self.count = count
        self.randomization = randomization = config.randomization
        # with drawn devices every row its own (BendingRobots), and its own time constants
        self.world = (BendingRobots(config.device, count, randomization) if randomization.physical
                      else BendingWorld(config.device, count))
        self._time_constants = np.repeat(config.pneumatics.time_constant[None], count, axis=0)
        self._robot_rngs: list[np.random.Generator] | None = None
        self._noise_rng: np.random.Generator | None = None
        self._delay = CommandDelay(count, (2, 2), randomization.action_delay)
        self.tasks = [config.new_task() for _ in range(count)]
        self.pressures = np.zeros((count, 2, 2))  # per row: [[p_in, p_near], [p_in, p_opposite]]
        self.previous_actions = np.zeros((count, 3))
        self.loads = np.zeros((count, 2))
        self.steps = np.zeros(count, dtype=np.int64)
        self.tip_start = config.tip_start

    def seed_randomization(self, seed: int | None, parent: np.random.Generator) -> None:
        """At an env's reset: the randomisation's generators, seeded (row n's robots those
        of a single env seeded ``seed + n``), or, unseeded, kept from the last seeded reset."""
        if self.randomization.active and (seed is not None or self._robot_rngs is None):
            self._robot_rngs = robot_generators(seed, self.count, parent)
            self._noise_rng = noise_generator(seed, parent)

    def reset_row(self, n: int, rng: np.random.Generator) -> None:
        """Row ``n`` straight and at rest, every cell at L_crit, its inner chamber at 0 Pa
        and the outer ones at mid-range (the straight device's rest state), within
        ``reset_noise`` of the ranges; a new target and load schedule (and, randomised, a
        new robot)."""
        config = self.config
        if self.randomization.physical:
            robot = self.randomization.draw(self._robot_rngs[n])
            self.world.set_robot(n, robot)
            self._time_constants[n] = config.pneumatics.time_constant * robot.time_constants
        self.world.reset(n)
        p = self.config.pneumatics
        pressures = np.array([[0.0, 0.0], [0.0, 0.0]])
        pressures[:, 1] = (p.lower[:, 1] + p.upper[:, 1]) / 2
        if config.reset_noise > 0:
            spread = config.reset_noise * (config.upper - config.lower) / 2
            noise = rng.uniform(-spread, spread)
            pressures[:, 0] += noise[0]
            pressures[:, 1] += noise[1:]
            pressures = p.clip(pressures)
        self.pressures[n] = pressures
        self._delay.reset(np.array([n]), pressures[None])
        self.previous_actions[n] = config.actions_from_commands(self.commands(n))
        task = self.tasks[n]
        task.reset(rng, self.tip_start)
        if config.task.stiffness_goal:
            self._set_stiffness_goal(task, rng)
        self.steps[n] = 0
        self.loads[n] = self.tasks[n].load(0)

    def _set_stiffness_goal(self, task: BenderTask, rng: np.random.Generator) -> None:
        """The target's own stiffness as its goal: the device at rest at the target's
        commands, without load; a target whose rest is not stable (no positive, finite
        stiffness) is drawn again, up to ``GOAL_DRAWS`` times."""
        for _ in range(GOAL_DRAWS):
            goal = float(self.world.tip_stiffness(poses=task.target_poses,
                                                  pressures=_chambers(task.target_command))[0])
            if math.isfinite(goal) and goal > 0:
                task.stiffness_goal_value = goal
                return
            task.reset(rng, self.tip_start)
        raise RuntimeError(f"no target with a stable rest in {GOAL_DRAWS} draws (the device's scene?)")

    def commands(self, n: int) -> np.ndarray:
        """Row ``n``'s chamber pressures ``(p_in, p_near, p_opposite)`` (Pa)."""
        return _commands(self.pressures[n])

    def step(self, actions: np.ndarray) -> None:
        """One env step of every row at ``actions`` (count, 3) in [-1, 1] (clipped; NaN
        raises): the chambers relax toward their commands over the step (first order,
        ``Pneumatics.step``), then the devices move under the pressures reached and the
        step's tip loads."""
        config = self.config
        actions = np.asarray(actions, dtype=float).reshape(self.count, 3)
        # (count, 2, 2), from the (count, 4) actions of the two rows; raises on NaN
        command = config.pneumatics.command_from_action(_two_rows(actions).reshape(self.count, 4))
        for n, task in enumerate(self.tasks):
            self.loads[n] = task.load(int(self.steps[n]))
        command = self._delay.push(command)
        if self.randomization.physical:  # every row at its robot's time constants
            self.pressures = relax_pressures(self.pressures, config.pneumatics.clip(command), config.device.time_step,
                                             self._time_constants)
        else:
            self.pressures = config.pneumatics.step(self.pressures, command, config.device.time_step)
        self.world.step(_chambers(_commands(self.pressures)), self.loads)
        self.steps += 1

    def observe(self, clipped: np.ndarray | None) -> tuple[np.ndarray, list[dict[str, Any]]]:
        """Every row's observation (count, d) and info, with the reward terms and
        ``is_success`` of ``clipped`` (count, 3), the step's clipped actions, against the
        previous ones (their terms empty without them: a reset)."""
        config, world = self.config, self.world
        d = config.device
        poses, velocities, cells = world.poses, world.velocities, world.cell_coordinates()
        tips, tip_velocities = poses[:, -1], velocities[:, -1]
        commands = _commands(self.pressures)
        lower, upper = config.lower, config.upper
        seen_tips, seen_gaps, seen_commands = tips[:, :2], cells[..., 0], commands
        if self.randomization.noisy:  # (the observation's copies: the state and info keep the rows' own)
            seen_tips, seen_gaps, seen_commands = self.randomization.noise(self._noise_rng, seen_tips, seen_gaps,
                                                                           commands)
        columns = [(seen_tips - self.tip_start) / POSITION_SCALE, tip_velocities[:, :2] / VELOCITY_SCALE]
        targets = np.array([task.target for task in self.tasks])
        target_angles = np.array([task.target_angle for task in self.tasks])
        columns += [(targets - seen_tips) / POSITION_SCALE, tips[:, 2:3]]
        if config.task.angle_goal:
            columns.append(wrap_angle(target_angles - tips[:, 2])[:, None])
        columns.append(2 * (seen_commands - lower) / (upper - lower) - 1)
        columns += [2 * (seen_gaps - d.min_cell_length) / (d.membrane_length - d.min_cell_length) - 1,
                    cells[..., 1] / BEND_SCALE]
        if config.task.load != "none":
            columns.append(self.loads / LOAD_SCALE)
        stiffness = np.full(self.count, math.nan)
        if config.task.stiffness_goal:
            stiffness = world.tip_stiffness()
            goals = np.array([task.stiffness_goal_value for task in self.tasks])
            columns += [np.log(goals / STIFFNESS_SCALE)[:, None],
                        np.log(np.clip(stiffness, STIFFNESS_FLOOR, STIFFNESS_CEILING) / goals)[:, None]]
        observations = np.concatenate(columns, axis=1)
        infos = []
        for n in range(self.count):
            task = self.tasks[n]
            info: dict[str, Any] = {
                "tip_position": tips[n, :2].copy(), "tip_angle": float(tips[n, 2]),
                "target": task.target.copy(), "target_angle": task.target_angle,
                "tip_error": float(np.hypot(*(tips[n, :2] - task.target))),
                "pressures": commands[n].copy(), "load": self.loads[n].copy(),
                "cell_coordinates": cells[n].copy(), "substeps": world.substeps_per_step(),
                "numerical_failure": bool(world.failed[n]),
            }
            if config.task.stiffness_goal:
                info["tip_stiffness"], info["stiffness_goal"] = float(stiffness[n]), task.stiffness_goal_value
            if self.randomization.physical:
                info["robot"] = self.world.draws[n].as_dict()
            action = self.previous_actions[n] if clipped is None else clipped[n]
            terms, info["is_success"] = task.outcome(tips[n, :2], tips[n, 2], action, self.previous_actions[n],
                                                     float(stiffness[n]))
            info["reward_terms"] = terms if clipped is not None else {}
            infos.append(info)
        return observations, infos


class BenderEnv(gym.Env):
    """
    ## Description

    The paper's soft bending device (section III-F, Fig. 14): one APAM of `cells` cells
    whose outer chamber is divided into three chambers running its length, clamped at its
    base and pointing up. Pressurising an outer chamber bends the device toward it while
    the inner chamber is inflated (cells above L_crit: outer pressure pulls) and away from
    it under vacuum (below L_crit: it pushes). The device is simulated in the plane
    (`apam_gym.sim.bending_world`): rigid disks (they rotate) joined by the cells' forces
    and torques from the paper's pressure-to-force model reduced to the plane
    (`apam_gym.model.bending`), hard limits at the taut membrane and the disk stack, under
    gravity, with a 10 g end effector on the tip. In the plane only the sum of chambers 1
    and 2 acts: they are one command. The agent commands the chamber pressures; they
    follow first-order dynamics within their limits. The goal is to hold the tip on a
    target the device can reach (and, with `angle_goal=True`, at its angle) under random
    tip loads.

    ## Action Space

    `Box(-1, 1, (3,), float32)`: `[p_in, p_near, p_opposite]`, the inner chamber, chamber 0
    (the +x side) and chambers 1 and 2 together, each mapped linearly onto its command
    range (LDPE: -101.3 to 20 kPa inner, 0 to 20 kPa outer). Out-of-range actions are
    clipped (Box semantics); a NaN action raises ValueError.

    ## Observation Space

    `Box(-inf, inf, (d,), float64)`:

    | entries | observation                                                  | scale        |
    |---------|--------------------------------------------------------------|--------------|
    | 2       | tip position minus its start (the straight device's tip)     | / 0.05 m     |
    | 2       | tip velocity                                                 | / 0.5 m/s    |
    | 2       | target minus tip position                                    | / 0.05 m     |
    | 1       | tip angle (rad, 0 pointing up, positive counter-clockwise)   | rad          |
    | 1       | target angle minus tip angle, wrapped (only with `angle_goal`) | rad        |
    | 3       | chamber pressures, mapped like the action onto [-1, 1]       | limits       |
    | cells   | every cell's gap, stack -> -1, taut -> +1                    | limits       |
    | cells   | every cell's bend                                            | / 0.3 rad    |
    | 2       | tip load (only when the task has loads)                      | / 0.1 N      |
    | 2       | ln(k_goal / 100 N/m), ln(k_tip / k_goal) (with `stiffness_goal`) | log       |

    so d = 10 + 2 cells (+1 with the angle goal, +2 with loads, +2 with the stiffness goal:
    24 by default). `k_tip` is the tip's lateral stiffness (N/m, along the clamp's +x side)
    at the present state, its limits held where they carry force
    (`BendingWorld.tip_stiffness`), clipped into [1e-3, 1e12] for the log.

    ## Rewards

    The sum of named terms, each in `info["reward_terms"]` (`apam_gym.task.bending`):
    `position = -position_weight * |tip - target| / position_scale`, `angle =
    -angle_weight * |theta_tip - theta_target| / angle_scale` (with `angle_goal`),
    `stiffness = -stiffness_weight * min(|ln(k_tip / k_goal)|, ln 1000)` (with
    `stiffness_goal`: the goal is the target's own stiffness, the device at rest at the
    target's commands), `smoothness = -smoothness_weight * mean((a_t - a_{t-1})^2)`.
    `info["is_success"]`: the tip within `success_distance` (2 mm) of the target (and
    within `success_angle`, 2 degrees, of its angle with the goal; within
    `success_stiffness_ratio`, 10 %, of the stiffness goal with that goal); with the goal,
    `info["tip_stiffness"]` and `info["stiffness_goal"]` (N/m).

    ## Starting State

    The device straight and at rest, every cell at L_crit, the inner chamber at 0 Pa and
    the outer ones at mid-range (the straight device's rest pressures); with `reset_noise
    > 0` each command starts uniformly within that fraction of its range around them. A
    random target is the tip of the device at rest under gravity without load at commands
    drawn uniformly from their ranges (`model.bending.settled_device`): reachable by
    construction.

    ## Episode End

    No terminal state. Truncated by the registered `max_episode_steps` (200 steps of 0.02
    s: 4 s), or at once when the simulator meets a state it cannot integrate
    (`info["numerical_failure"]`).

    ## Arguments

    `gym.make("apam_gym/Bender-v0", **kwargs)`: every `BenderTaskConfig` field (`target`,
    `target_command`, `angle_goal`, `stiffness_goal` (False), `stiffness_weight`, `load`,
    `load_force`, `load_step_time`, `load_random_max` (0.05 N), `load_hold` (1 s), the
    reward weights and success thresholds), `scene` (`"bender"`:
    `apam_gym/scenes/bender.yaml`; or the path of a device's YAML file with `kind:
    bending_device`, or a `BendingDevice`), every `BendingDevice` field over the scene's
    (`cells` (6), `radius`, `membrane_length`, `min_cell_length`, `disk_mass` (5 g),
    `tip_mass` (10 g), `base`, `base_angle`, `shear_stiffness`, the dampings,
    `quadrature_points`, `solver_iterations` (20), `gravity`, `time_step` (0.02 s),
    `substeps` (0: the bound's)), the pneumatics (`material`, `inner_min`, `inner_max`,
    `outer_max`, `tau_inner`, `tau_outer` (0.05 s)), `reset_noise`, `render_mode` (None or
    `"rgb_array"`) and `randomization` (none: domain randomisation, `task.randomization`: a
    device drawn per episode, its cells' R and L0, its tip mass, its time constants and
    dampings scaled; noise on the observed tip and commands; a delay of the commands; the
    draws in `info["robot"]`). An unknown kwarg raises ValueError listing the allowed ones.

    ## Version History

    * v0: initial release (0.2.0).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, render_mode: str | None = None, reset_noise: float = 0.0, **options: Any) -> None:
        self.config = config = BenderConfig.from_kwargs(render_mode=render_mode, reset_noise=reset_noise,
                                                        **options)
        self.render_mode = render_mode
        self.rows = BenderRows(config, 1)
        self.action_space = config.action_space()
        self.observation_space = config.observation_space()

    @property
    def task(self) -> BenderTask:
        return self.rows.tasks[0]

    @property
    def world(self) -> BendingWorld:
        return self.rows.world

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.rows.seed_randomization(seed, self.np_random)
        self.rows.reset_row(0, self.np_random)
        observations, infos = self.rows.observe(None)
        return observations[0], infos[0]

    def step(self, action):
        action = np.asarray(action, dtype=float).reshape(1, 3)
        self.rows.step(action)
        clipped = clamp(action, -1.0, 1.0)
        observations, infos = self.rows.observe(clipped)
        self.rows.previous_actions[:] = clipped
        info = infos[0]
        failed = info["numerical_failure"]
        return observations[0], float(sum(info["reward_terms"].values())), False, failed, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode to make")
            return None
        from apam_gym.render.bender_frames import device_frame  # imported only when asked for

        return device_frame(self.config.device, self.world.poses[0], self.task.target, self.rows.commands(0),
                            self.rows.loads[0])
