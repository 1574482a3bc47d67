"""Throughput of the environments against the bare-pymunk floor (``python -m apam_gym.bench speed``).

Per registered id, with random actions from a seeded action space, after a warm-up, the
median over repeats of:

* env steps per second through ``gym.make`` (its wrappers included) and of
  ``env.unwrapped.step`` alone, and the mean number of substeps per env step;
* the floor: bare pymunk with the same bodies, joints and ground, each APAM a built-in
  ``DampedSpring`` linearised from the model once per env step (rest length and
  stiffness of the model's tangent at the current length and pressures, the member's
  damping), stepped the same number of substeps. Everything the env does beyond that
  (the model's tensions at every substep, the exact damping, the adaptive substeps, the
  pressures, the observation, the reward) is its overhead: the ratio of the two rates.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pymunk

from apam_gym.env import ApamEnv
from apam_gym.world import JOINT_ERROR_BIAS, SOLVER_ITERATIONS, add_ground

__all__ = ["SingleEnvRow", "floor_steps_per_second", "format_single_env_table", "single_env_row"]


@dataclass(frozen=True)
class SingleEnvRow:
    """Throughput of one env id (steps per second, median over repeats)."""

    env_id: str
    make_steps_per_second: float
    unwrapped_steps_per_second: float
    mean_substeps: float
    floor_steps_per_second: float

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


def _random_stepper(env: gym.Env, seed: int):
    """A function running ``steps`` env steps of random actions, resetting on truncation."""
    env.action_space.seed(seed)
    env.reset(seed=seed)
    substeps: list[int] = []

    def run(steps: int) -> None:
        for _ in range(steps):
            _, _, terminated, truncated, info = env.step(env.action_space.sample())
            substeps.append(info["substeps"])
            if terminated or truncated:
                env.reset()

    return run, substeps


def _bare_space(env: ApamEnv) -> tuple[pymunk.Space, list[pymunk.DampedSpring]]:
    """The env's truss in plain pymunk: bodies, built-in springs, limits, pins, guides."""
    scene, world = env.scene, env.world
    space = pymunk.Space()
    if scene.gravity is not None:
        space.gravity = scene.gravity
    space.iterations = SOLVER_ITERATIONS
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
        add_ground(space, [body for body in bodies if body is not None], scene.ground)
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
    """Throughput of ``gym.make(env_id)`` and its floor at the env's mean substeps."""
    wrapped = gym.make(env_id)
    run, _ = _random_stepper(wrapped, seed)
    run(20)  # warm-up
    make_rate = _rate(run, steps, repeats)
    bare = gym.make(env_id).unwrapped
    run, substeps = _random_stepper(bare, seed)
    run(20)
    substeps.clear()
    unwrapped_rate = _rate(run, steps, repeats)
    mean_substeps = float(np.mean(substeps))
    floor = floor_steps_per_second(gym.make(env_id).unwrapped, max(round(mean_substeps), 1),
                                   steps, repeats, seed)
    return SingleEnvRow(env_id, make_rate, unwrapped_rate, mean_substeps, floor)


def format_single_env_table(rows: Sequence[SingleEnvRow]) -> str:
    lines = [
        "| env id | `gym.make` steps/s | `unwrapped.step` steps/s | mean substeps "
        "| floor steps/s | unwrapped / floor |",
        "|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| `{row.env_id}` | {row.make_steps_per_second:,.0f} | "
            f"{row.unwrapped_steps_per_second:,.0f} | {row.mean_substeps:.1f} | "
            f"{row.floor_steps_per_second:,.0f} | {row.overhead:.1f}x |")
    return "\n".join(lines)
