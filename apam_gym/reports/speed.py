"""Throughput of the environments against the bare-pymunk floor (``python -m apam_gym.reports.bench speed``).

Per registered id, with random actions from a seeded action space, after a warm-up, the
median over repeats of:

* env steps per second through ``gym.make`` (its wrappers included) and of
  ``env.unwrapped.step`` alone, the mean number of substeps per env step, and the time
  of a reset through ``gym.make``;
* the floor: bare pymunk with the same bodies, joints and ground, each APAM a built-in
  ``DampedSpring`` linearised from the model once per env step (rest length and
  stiffness of the model's tangent at the current length and pressures, the member's
  damping), stepped the same number of substeps. Everything the env does beyond that
  (the model's tensions at every substep, the exact damping, the projection, the
  pressures, the observation, the reward) is its overhead: the ratio of the two rates;
* the native vector env at ``VECTOR_SIZES`` trusses against its batched floor, on one
  thread (its threads: ``python -m apam_gym.reports.bench threads``, ``apam_gym.reports.threads``);
* where a vector step's time goes (``StepBreakdown``): pymunk's steps, the member forces,
  the apex statics and the Python around them, the rates pymunk's steps alone and the
  member forces alone would allow, and pymunk's least: a space of the batch's bodies and
  the joints that act in every state, nothing else (``rigid_space``), at the same
  substeps;
* the env's share of an SB3 PPO run's wall time (``training_share``; the median of
  repeated runs, ``training_shares``), and how many of
  its trusses rest on their ground there (``grounded_trusses``): a contact costs pymunk
  more than anything else of an idle truss.

The cost of domain randomisation is ``apam_gym.reports.randomization_cost``'s
(``python -m apam_gym.reports.bench randomization``).
"""

from __future__ import annotations

import itertools
import math
import statistics
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pymunk
from numba import njit

from apam_gym.envs.apam_env import ApamEnv
from apam_gym.sim.chipmunk import layout as chipmunk
from apam_gym.sim.joint_table import ground_joint
from apam_gym.sim.substep_kernels import member_forces
from apam_gym.sim.truss import JOINT_ERROR_BIAS
from apam_gym.sim.truss_world import CONTACT_FRACTION

__all__ = ["BREAKDOWN_SIZES", "VECTOR_SIZES", "SingleEnvRow", "StepBreakdown", "TrainingShare", "VectorEnvRow",
           "batched_floor_steps_per_second", "floor_steps_per_second", "format_breakdown_table",
           "format_single_env_table", "format_vector_env_table", "grounded_trusses", "plot_vector_rows",
           "rigid_space", "rigid_space_steps_per_second", "single_env_row", "training_share", "training_shares",
           "vector_env_row", "vector_step_breakdown"]


@dataclass(frozen=True)
class SingleEnvRow:
    """Throughput of one env id (steps per second, median over repeats)."""

    env_id: str
    make_steps_per_second: float
    unwrapped_steps_per_second: float
    mean_substeps: float
    floor_steps_per_second: float
    reset_us: float  # microseconds per reset through gym.make

    @property
    def overhead(self) -> float:
        """How many times its floor ``env.unwrapped.step`` takes."""
        return self.floor_steps_per_second / self.unwrapped_steps_per_second


def _rate(run, steps: int, repeats: int) -> float:
    """Median steps per second of ``run(steps)`` over ``repeats`` timed calls."""
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        run(steps)
        rates.append(steps / (time.perf_counter() - start))
    return statistics.median(rates)


def _timed(function, spent: dict[str, float], name: str):
    """``function``, adding the seconds of every call to ``spent[name]``."""
    def call(*args):
        start = time.perf_counter()
        result = function(*args)
        spent[name] += time.perf_counter() - start
        return result
    return call


# random actions drawn before the timing and taken in turn: Gymnasium's Box.sample costs
# about 30 us a call, a tenth of an env step, which is no part of the env
_ACTION_POOL = 1024


def _action_pool(space: gym.Space, seed: int) -> Iterator:
    """``_ACTION_POOL`` seeded samples of ``space``, taken in turn without end."""
    space.seed(seed)
    return itertools.cycle([space.sample() for _ in range(_ACTION_POOL)])


def _random_stepper(env: gym.Env, seed: int):
    """A function running ``steps`` env steps of random actions (``_action_pool``),
    resetting on truncation."""
    actions = _action_pool(env.action_space, seed)
    env.reset(seed=seed)
    substeps: list[int] = []

    def run(steps: int) -> None:
        for _ in range(steps):
            _, _, terminated, truncated, info = env.step(next(actions))
            substeps.append(info["substeps"])
            if terminated or truncated:
                env.reset()

    return run, substeps


def _bare_space(env: ApamEnv) -> tuple[pymunk.Space, list[pymunk.DampedSpring]]:
    """The env's truss in plain pymunk: bodies, built-in springs, limits, pins, guides,
    and its world's ground: the batch's ground joints (their anchors stay where they
    were built, which costs pymunk the same)."""
    scene, world = env.scene, env.world
    space = pymunk.Space()
    if scene.gravity is not None:
        space.gravity = scene.gravity
    space.iterations = world.space.iterations  # the env's world's solver setting
    bodies: list[pymunk.Body | None] = []
    for node in scene.nodes:
        body = None
        if not node.fixed:
            body = pymunk.Body(node.mass, math.inf)
            body.position = node.position
            space.add(body)
        bodies.append(body)

    def attach(i: int):
        return ((space.static_body, scene.nodes[i].position) if bodies[i] is None
                else (bodies[i], (0.0, 0.0)))

    springs, joints = [], []
    for (a, b), low, high, c in zip(world.members.tolist(), world.min_lengths, world.max_lengths,
                                    world.damping, strict=True):
        (body_a, anchor_a), (body_b, anchor_b) = attach(a), attach(b)
        spring = pymunk.DampedSpring(body_a, body_b, anchor_a, anchor_b, 0.0, 0.0, float(c))
        springs.append(spring)
        joints.append(pymunk.SlideJoint(body_a, body_b, anchor_a, anchor_b, float(low), float(high)))
        space.add(spring)
    for a, b in world.rigid.tolist():
        (body_a, anchor_a), (body_b, anchor_b) = attach(a), attach(b)
        joints.append(pymunk.PinJoint(body_a, body_b, anchor_a, anchor_b))
    for i, direction in world.guides:
        start = np.array(scene.nodes[i].position)
        joints.append(pymunk.GrooveJoint(space.static_body, bodies[i], tuple(start - 10 * direction),
                                         tuple(start + 10 * direction), (0.0, 0.0)))
    for joint in joints:  # the world's joint settings
        joint.error_bias = JOINT_ERROR_BIAS
        space.add(joint)
    if scene.ground is not None:  # the world's own ground
        space.add(*(ground_joint(space.static_body, body, scene.ground) for body in bodies if body is not None))
    return space, springs


def floor_steps_per_second(env: ApamEnv, substeps: int, steps: int, repeats: int,
                           seed: int = 0) -> float:
    """Env steps per second of bare pymunk on the env's truss at ``substeps`` per step.

    Each env step draws random pressures within the chamber limits and sets every
    spring's rest length and stiffness to the model's tangent there, once; then the
    space takes ``substeps`` steps of ``time_step / substeps``.
    """
    env.reset(seed=seed)
    space, springs = _bare_space(env)
    world, pneumatics = env.world, env.pneumatics
    rng = np.random.default_rng(seed)
    members = world.members.tolist()
    free = dict(zip(env.scene.free_nodes, space.bodies, strict=True))
    positions = [node.position for node in env.scene.nodes]
    h = env.scene.time_step / substeps

    def run(count: int) -> None:
        for _ in range(count):
            pressures = rng.uniform(pneumatics.lower, pneumatics.upper).tolist()
            for i, body in free.items():
                positions[i] = body.position
            for spring, (a, b), model, (p_in, p_out) in zip(springs, members, world.member_models,
                                                             pressures, strict=True):
                length = math.dist(positions[a], positions[b])
                tension, stiffness = model.tension_and_stiffness(length, p_in, p_out)
                stiffness = max(stiffness, 1.0)  # a spring needs some stiffness for a rest length
                spring.stiffness = stiffness
                spring.rest_length = length - tension / stiffness
            for _ in range(substeps):
                space.step(h)

    run(5)  # warm-up
    return _rate(run, steps, repeats)


def single_env_row(env_id: str, steps: int = 200, repeats: int = 3, seed: int = 0) -> SingleEnvRow:
    """Throughput of ``gym.make(env_id)`` and its floor at the env's mean substeps, and
    the time of its reset (a new seed each, ``steps // 10`` per repeat)."""
    wrapped = gym.make(env_id)
    run, _ = _random_stepper(wrapped, seed)
    run(20)  # warm-up
    make_rate = _rate(run, steps, repeats)
    seeds = itertools.count(seed)

    def resets(count: int) -> None:
        for _ in range(count):
            wrapped.reset(seed=next(seeds))

    resets(2)
    reset_us = 1e6 / _rate(resets, max(steps // 10, 1), repeats)
    bare = gym.make(env_id).unwrapped
    run, substeps = _random_stepper(bare, seed)
    run(20)
    substeps.clear()
    unwrapped_rate = _rate(run, steps, repeats)
    mean_substeps = float(np.mean(substeps))
    floor = floor_steps_per_second(gym.make(env_id).unwrapped, max(round(mean_substeps), 1),
                                   steps, repeats, seed)
    return SingleEnvRow(env_id, make_rate, unwrapped_rate, mean_substeps, floor, reset_us)


def format_single_env_table(rows: Sequence[SingleEnvRow]) -> str:
    lines = [
        "| env id | `gym.make` steps/s | `unwrapped.step` steps/s | mean substeps "
        "| floor steps/s | unwrapped / floor | `reset` us |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| `{row.env_id}` | {row.make_steps_per_second:,.0f} | "
            f"{row.unwrapped_steps_per_second:,.0f} | {row.mean_substeps:.1f} | "
            f"{row.floor_steps_per_second:,.0f} | {row.overhead:.1f}x | {row.reset_us:,.0f} |")
    return "\n".join(lines)


# -- the native vector env ---------------------------------------------------------------

VECTOR_SIZES = (1, 16, 64, 256)


@dataclass(frozen=True)
class VectorEnvRow:
    """Throughput of the native vector env of one id at one batch size."""

    env_id: str
    num_envs: int
    steps_per_second: float  # env steps (trusses x vector steps) per second
    substeps: int  # per env step, the same for every truss
    floor_steps_per_second: float  # the batched floor at the same substeps

    @property
    def microseconds_per_truss_substep(self) -> float:
        return 1e6 / (self.steps_per_second * self.substeps)

    @property
    def overhead(self) -> float:
        return self.floor_steps_per_second / self.steps_per_second


def batched_floor_steps_per_second(env, steps: int, repeats: int, seed: int = 0) -> float:
    """Env steps per second of bare pymunk on the vector env's space: the same bodies,
    joints and ground of every truss, each APAM a built-in ``DampedSpring`` set to the
    model's tangent at random pressures once per env step, at the batch's substeps."""
    world = env.unwrapped.world
    space = world.space
    springs = []
    n = len(world.members)
    for joints in world.joints:
        for limit, c in zip(joints[:n], world.tables.damping.tolist(), strict=True):
            spring = pymunk.DampedSpring(limit.a, limit.b, limit.anchor_a, limit.anchor_b, 0.0, 0.0, float(c))
            springs.append(spring)
    space.add(*springs)
    substeps = world.substeps_per_step()
    h = env.unwrapped.scene.time_step / substeps
    pneumatics = env.unwrapped.pneumatics
    rng = np.random.default_rng(seed)
    models = world.member_models * world.num_trusses

    def run(count: int) -> None:
        for _ in range(count):
            pressures = rng.uniform(pneumatics.lower, pneumatics.upper, size=(world.num_trusses, n, 2))
            world._sync()
            lengths = world.lengths().ravel().tolist()
            for spring, model, length, (p_in, p_out) in zip(springs, models, lengths,
                                                             pressures.reshape(-1, 2).tolist(), strict=True):
                tension, stiffness = model.tension_and_stiffness(length, p_in, p_out)
                stiffness = max(stiffness, 1.0)
                spring.stiffness = stiffness
                spring.rest_length = length - tension / stiffness
            for _ in range(substeps):
                space.step(h)

    run(2)
    return _rate(run, steps, repeats) * world.num_trusses


def vector_env_row(env_id: str, num_envs: int, steps: int = 100, repeats: int = 3, seed: int = 0) -> VectorEnvRow:
    """Throughput of ``gym.make_vec(env_id, num_envs, num_threads=1)`` with random actions,
    and its floor (one thread: the threaded rows are ``thread_rows``')."""
    env = gym.make_vec(env_id, num_envs=num_envs, num_threads=1)
    actions = _action_pool(env.action_space, seed)
    env.reset(seed=seed)
    info: dict = {}

    def run(count: int) -> None:
        nonlocal info
        for _ in range(count):
            info = env.step(next(actions))[4]

    run(5)
    rate = _rate(run, steps, repeats) * num_envs
    substeps = int(info["substeps"][0])
    floor = batched_floor_steps_per_second(gym.make_vec(env_id, num_envs=num_envs, num_threads=1), steps, repeats,
                                           seed)
    return VectorEnvRow(env_id, num_envs, rate, substeps, floor)


def format_vector_env_table(rows: Sequence[VectorEnvRow]) -> str:
    lines = [
        "| env id | trusses | env steps/s | substeps | us per truss-substep | batched floor steps/s "
        "| env / floor |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for row in rows:
        lines.append(
            f"| `{row.env_id}` | {row.num_envs} | {row.steps_per_second:,.0f} | {row.substeps} | "
            f"{row.microseconds_per_truss_substep:.2f} | {row.floor_steps_per_second:,.0f} | "
            f"{row.overhead:.1f}x |")
    return "\n".join(lines)


@dataclass(frozen=True)
class TrainingShare:
    """Where an SB3 PPO run's wall time goes, on the native vector env."""

    env_id: str
    num_envs: int
    timesteps: int
    wall_seconds: float
    env_seconds: float
    grounded: float  # mean over the run's env steps of grounded_trusses
    first_step_seconds: float  # the warm-up step before the run (numba's cache read), not in the run
    num_threads: int = 1  # the vector env's

    @property
    def env_share(self) -> float:
        return self.env_seconds / self.wall_seconds


def grounded_trusses(world) -> int:
    """How many of a batch's trusses have a free node on their ground (0 without one): by
    the statics' criterion, within ``CONTACT_FRACTION`` of the node's members' smallest
    stroke of it or below (``TrussWorld.contacts``: 0.13 mm on the shipped strokes)."""
    if world.scene.ground is None:
        return 0
    t = world.tables
    heights = world.positions[:, list(t.free), 1] - world.scene.ground
    return int(np.count_nonzero(np.any(heights <= CONTACT_FRACTION * np.array(t.ground_scale), axis=1)))


def training_share(env_id: str, num_envs: int = 64, timesteps: int = 32_768, seed: int = 0,
                   num_threads: int = 1) -> TrainingShare:
    """Train SB3 PPO (its default hyperparameters but a rollout of 2048 steps over the
    batch and minibatches of 256) on the SB3 adapter of the native vector env, and time
    the adapter's ``step_wait`` calls: the env's share of the run's wall time. Counts the
    grounded trusses after every step, outside the timing.

    One step before the run warms the env up, as every other rate of the bench is taken
    after a warm-up: a process's first step reads the compiled loop from numba's cache
    (about 70 ms, a tenth of the env's time in a run of 32,768 steps, once in a run of
    any length). It is reported, not counted: ``first_step_seconds``. ``num_threads``: the
    vector env's (torch keeps its own default)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from apam_gym.integrations.sb3 import make_sb3_vec_env

    venv = make_sb3_vec_env(env_id, num_envs=num_envs, num_threads=num_threads)
    venv.seed(seed)
    venv.reset()
    started = time.perf_counter()
    venv.step(np.zeros((num_envs, *venv.action_space.shape), dtype=np.float32))
    first_step = time.perf_counter() - started
    spent = {"env": 0.0}
    timed_step, grounded = _timed(venv.step_wait, spent, "env"), []

    def step_wait():
        result = timed_step()
        grounded.append(grounded_trusses(venv.env.world))
        return result

    venv.step_wait = step_wait
    model = PPO("MlpPolicy", VecNormalize(VecMonitor(venv)), n_steps=max(2048 // num_envs, 8),
                batch_size=256, seed=seed, device="cpu")
    started = time.perf_counter()
    model.learn(timesteps)
    wall = time.perf_counter() - started
    return TrainingShare(env_id, num_envs, timesteps, wall, spent["env"], statistics.fmean(grounded), first_step,
                         num_threads)


def training_shares(env_id: str, repeats: int = 3, **kwargs) -> list[TrainingShare]:
    """``training_share`` (its keyword arguments) run ``repeats`` times, the same seeded
    training timed anew each time, sorted by the env's share: the middle one is the
    median run."""
    return sorted((training_share(env_id, **kwargs) for _ in range(repeats)), key=lambda run: run.env_share)


# -- where a vector step's time goes --------------------------------------------------------

# the batch sizes of the breakdown table: one truss (the single env's engine) and PPO's 64
BREAKDOWN_SIZES = (1, 64)

@dataclass(frozen=True)
class StepBreakdown:
    """Microseconds per vector step of the SB3 adapter of the native vector env (what PPO
    times as the env), and their parts: the compiled substep loop (pymunk's steps, the
    member forces, the loop's reads and writes of the bodies), the member forces alone,
    the apex statics; the rest is Python and the compiled calls' dispatch (the step's
    bookkeeping, observation, reward, info and the adapter's per-env infos)."""

    env_id: str
    num_envs: int
    substeps: int
    step_us: float
    loop_us: float
    member_forces_us: float
    statics_us: float
    rigid_space_steps_per_second: float  # pymunk's least at the same substeps (rigid_space)

    @property
    def pymunk_us(self) -> float:
        """The loop without the member forces: pymunk's steps and the body reads and writes
        (the difference of two timings: where pymunk's part is small, as on a triangle
        resting on its ground, it is within their noise and may come out negative)."""
        return self.loop_us - self.member_forces_us

    @property
    def python_us(self) -> float:
        return self.step_us - self.loop_us - self.statics_us

    @property
    def pymunk_ceiling_steps_per_second(self) -> float:
        """The env's steps per second if everything but ``pymunk_us`` took no time."""
        return self.num_envs * 1e6 / self.pymunk_us

    @property
    def member_forces_ceiling_steps_per_second(self) -> float:
        """The env's steps per second if everything but ``member_forces_us`` took no time."""
        return self.num_envs * 1e6 / self.member_forces_us


@njit(cache=True)
def _member_forces_substeps(substeps, records, pressures, load, external, h, start_positions, arguments):
    """``substep.member_forces`` as the substep loop calls it, ``substeps`` times (its
    cache is dropped when substep.py changes: ``apam_gym.compiled_cache``)."""
    for _ in range(substeps):
        member_forces(records, pressures, load, external, h, h, True, False, start_positions, arguments)


def _member_forces_seconds(world, substeps: int, repeats: int) -> float:
    """Seconds of one env step's member forces (``substeps`` calls) at the batch's
    current state, the minimum over ``repeats``: on copies of every array they write, so
    the batch goes on as if never asked. (The first call in a process also compiles them,
    or reads numba's cache.)"""
    arguments = type(world._force_arguments)(*[np.copy(value) if isinstance(value, np.ndarray) else value
                                               for value in world._force_arguments])
    call = (world._substep_records.copy(), world.substep_pressures.copy(), world.load.copy(),
            world._external_accelerations(), world.scene.time_step / substeps, world.step_start[0].copy(),
            arguments)
    timings = []
    for _ in range(repeats):
        start = time.perf_counter()
        _member_forces_substeps(substeps, *call)
        timings.append(time.perf_counter() - start)
    return min(timings)


def rigid_space(world) -> pymunk.Space:
    """A bare pymunk space of a ``BatchWorld``'s node bodies (their masses and current
    states) and of the joints pymunk's steps run in every state: its rigid members' pin
    joints (their anchors, lengths and settings), with the batch's gravity and solver
    iterations; nothing else (no member, length limit, ground or guide). Stepped at the
    batch's substeps it costs the least any pymunk simulation of these trusses can: the
    batch's member joints act only at their limits, its ground joints only on the
    ground, its guides in pymunk only where another joint acts at their node (the loop
    resolves a guide alone), and its member forces come on top."""
    space = pymunk.Space()
    space.gravity, space.iterations = world.space.gravity, world.space.iterations
    if hasattr(space, "solver_mode"):
        space.solver_mode = world.space.solver_mode
    copies = {id(world.space.static_body): space.static_body}
    for body in (body for bodies in world.bodies for body in bodies):
        copy = pymunk.Body(body.mass, body.moment)
        copy.position, copy.velocity = body.position, body.velocity
        copies[id(body)] = copy
        space.add(copy)
    n = len(world.members)
    for joints in world.joints:
        for joint in joints[n:n + len(world.rigid)]:  # after the members' limits, before the guides
            copy = pymunk.PinJoint(copies[id(joint.a)], copies[id(joint.b)], joint.anchor_a, joint.anchor_b)
            copy.distance = joint.distance
            copy.error_bias, copy.max_bias, copy.max_force = joint.error_bias, joint.max_bias, joint.max_force
            space.add(copy)
    return space


@njit(cache=True)
def _space_steps(step_address, space_address, substeps, h):
    """``substeps`` calls of ``cpSpaceStep``, as the batch's compiled loop makes them."""
    for _ in range(substeps):
        chipmunk.space_step(step_address, space_address, h)


def rigid_space_steps_per_second(world, steps: int, repeats: int) -> float:
    """Env steps per second of every truss of ``world`` in its ``rigid_space``, at the
    batch's substeps, each env step's substeps called from compiled code as the batch's
    loop calls them (the median of ``repeats`` runs of ``steps`` env steps)."""
    space = rigid_space(world)
    substeps = world.substeps_per_step()
    h = world.scene.time_step / substeps
    step_address, space_address = chipmunk.space_step_address(), chipmunk.address(space._space)

    def run(count: int) -> None:
        for _ in range(count):
            _space_steps(step_address, space_address, substeps, h)

    run(1)  # (compiled, or read from numba's cache)
    return _rate(run, steps, repeats) * world.num_trusses


# -- the bending device ------------------------------------------------------------------

BENDER_SIZES = (1, 16, 64)


@dataclass(frozen=True)
class BenderRow:
    """Throughput of ``apam_gym/Bender-v0`` at one batch size (1: ``gym.make``)."""

    devices: int
    steps_per_second: float  # env steps (devices x vector steps) per second
    substeps: int
    floor_steps_per_second: float  # the devices' spaces stepped alone, at the same substeps

    @property
    def microseconds_per_device_substep(self) -> float:
        return 1e6 / (self.steps_per_second * self.substeps)


def bender_row(devices: int, steps: int = 20, repeats: int = 3, seed: int = 0) -> BenderRow:
    """Env steps per second of the bending device with random actions (``gym.make`` for one
    device, ``gym.make_vec`` for more), and its floor: every device's space stepped by
    ``cpSpaceStep`` from compiled code without the cells' forces (at rest, straight)."""
    env_id = "apam_gym/Bender-v0"
    env = gym.make(env_id) if devices == 1 else gym.make_vec(env_id, num_envs=devices)
    actions = _action_pool(env.action_space, seed)
    env.reset(seed=seed)

    def run(count: int) -> None:
        for _ in range(count):
            env.step(next(actions))

    run(2)
    rate = _rate(run, steps, repeats) * devices
    world = env.unwrapped.world if devices == 1 else env.rows.world
    substeps = world.substeps_per_step()
    bare = type(world)(world.device, devices)
    h = world.device.time_step / substeps
    step_address = chipmunk.space_step_address()
    addresses = [chipmunk.address(space._space) for space in bare.spaces]

    def floor(count: int) -> None:
        for _ in range(count):
            for address in addresses:
                _space_steps(step_address, address, substeps, h)

    floor(1)
    return BenderRow(devices, rate, substeps, _rate(floor, steps, repeats) * devices)


def format_bender_table(rows: Sequence[BenderRow]) -> str:
    lines = ["| `apam_gym/Bender-v0` | env steps/s | substeps | us per device-substep | floor steps/s "
             "| env / floor |", "|---|---:|---:|---:|---:|---:|"]
    for row in rows:
        label = "`gym.make`" if row.devices == 1 else f"`make_vec`, {row.devices} devices"
        lines.append(f"| {label} | {row.steps_per_second:,.0f} | {row.substeps} | "
                     f"{row.microseconds_per_device_substep:.2f} | {row.floor_steps_per_second:,.0f} | "
                     f"{row.floor_steps_per_second / row.steps_per_second:.1f}x |")
    return "\n".join(lines)


def vector_step_breakdown(env_id: str, num_envs: int = 64, steps: int = 200, seed: int = 0) -> StepBreakdown:
    """``StepBreakdown`` of ``steps`` adapter steps of random actions after a warm-up: the
    substep loop and the statics timed around their calls in the step, the member forces
    re-run after each step on copies of the batch's state."""
    from apam_gym.integrations.sb3 import make_sb3_vec_env

    venv = make_sb3_vec_env(env_id, num_envs=num_envs, num_threads=1)
    venv.seed(seed)
    venv.reset()
    world = venv.env.world
    spent = {"loop": 0.0, "statics": 0.0}
    world.substep_loop = _timed(world.substep_loop, spent, "loop")
    world.apex_stiffness = _timed(world.apex_stiffness, spent, "statics")
    substeps = world.substeps_per_step()
    space = venv.action_space
    space.seed(seed)
    actions = [np.array([space.sample() for _ in range(num_envs)]) for _ in range(64)]
    for action in actions[:10]:  # warm-up
        venv.step(action)
    _member_forces_seconds(world, substeps, repeats=1)  # (compiled, or read from numba's cache)
    spent.update(loop=0.0, statics=0.0)
    total = forces = 0.0
    for j in range(steps):
        start = time.perf_counter()
        venv.step(actions[j % len(actions)])
        total += time.perf_counter() - start
        forces += _member_forces_seconds(world, substeps, repeats=1)
    per_step = 1e6 / steps
    return StepBreakdown(env_id, num_envs, substeps, total * per_step, spent["loop"] * per_step,
                         forces * per_step, spent["statics"] * per_step,
                         rigid_space_steps_per_second(world, max(steps // 4, 1), repeats=3))


def format_breakdown_table(rows: Sequence[StepBreakdown]) -> str:
    lines = [
        "| env id | trusses | substeps | step us | substep loop us | of it member forces us | of it pymunk us "
        "| apex statics us | Python us | pymunk-only ceiling steps/s | member-forces-only ceiling steps/s "
        "| pymunk's least (rigid_space) steps/s |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for row in rows:
        # pymunk's part is the loop less the forces' re-run, two timings: where it is no
        # more than their noise (not positive), it and its ceiling print "-"
        measured = row.pymunk_us > 0
        pymunk = f"{row.pymunk_us:,.0f} ({100 * row.pymunk_us / row.step_us:.0f} %)" if measured else "-"
        ceiling = f"{row.pymunk_ceiling_steps_per_second:,.0f}" if measured else "-"
        lines.append(
            f"| `{row.env_id}` | {row.num_envs} | {row.substeps} | {row.step_us:,.0f} | "
            f"{row.loop_us:,.0f} ({100 * row.loop_us / row.step_us:.0f} %) | {row.member_forces_us:,.0f} | "
            f"{pymunk} | {row.statics_us:,.0f} | "
            f"{row.python_us:,.0f} ({100 * row.python_us / row.step_us:.0f} %) | "
            f"{ceiling} | {row.member_forces_ceiling_steps_per_second:,.0f} | "
            f"{row.rigid_space_steps_per_second:,.0f} |")
    return "\n".join(lines)


def plot_vector_rows(rows: Sequence[VectorEnvRow], path: str) -> None:
    """Env steps per second against the number of trusses, per id (log-log), with the floor."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(7, 4.5))
    for env_id in dict.fromkeys(row.env_id for row in rows):
        mine = [row for row in rows if row.env_id == env_id]
        line, = axis.plot([r.num_envs for r in mine], [r.steps_per_second for r in mine], "o-", label=env_id)
        axis.plot([r.num_envs for r in mine], [r.floor_steps_per_second for r in mine], ":",
                  color=line.get_color())
    axis.set_xscale("log", base=2)
    axis.set_yscale("log")
    axis.set_xlabel("trusses in the vector env (num_envs)")
    axis.set_ylabel("env steps per second")
    axis.set_title("apam_gym native vector env (dotted: bare-pymunk batched floor)")
    axis.grid(True, which="both", alpha=0.3)
    axis.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)

