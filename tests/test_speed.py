"""The speed bench's floor is the env's truss in bare pymunk (python -m apam_gym.bench speed).

Timings themselves are not tested (they are the bench's output); what is tested is that the
floor measures the same truss: the same bodies, joints and contact shapes as the env's
world, stepped at the substeps it is told.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pymunk
import pytest

import apam_gym
from apam_gym.speed import _bare_space, format_single_env_table, single_env_row


def _kinds(space: pymunk.Space) -> dict[str, int]:
    kinds: dict[str, int] = {}
    for item in [*space.constraints, *space.shapes]:
        kinds[type(item).__name__] = kinds.get(type(item).__name__, 0) + 1
    return kinds


@pytest.mark.parametrize("name", list(apam_gym.ENVIRONMENTS))
def test_floor_builds_the_worlds_truss(name):
    env = gym.make(f"apam_gym/{name}-v0").unwrapped
    env.reset(seed=0)
    space, springs = _bare_space(env)
    # the world's joints and shapes, and a built-in spring per APAM (where the batch engine
    # applies its member forces as body forces, the adaptive World through springs)
    world_kinds = {kind: count for kind, count in _kinds(env.world.space).items() if kind != "DampedSpring"}
    assert _kinds(space) == {**world_kinds, "DampedSpring": len(env.scene.apams)}
    assert space.iterations == env.world.space.iterations
    assert len(space.bodies) == len(env.world.space.bodies) == len(env.scene.free_nodes)
    np.testing.assert_array_equal([b.mass for b in space.bodies],
                                  [env.scene.nodes[i].mass for i in env.scene.free_nodes])
    assert len(springs) == len(env.scene.apams)
    assert all(s.damping == m.actuator.damping for s, m in zip(springs, env.scene.apams, strict=True))


def test_speed_row_reports_the_envs_substeps():
    row = single_env_row("apam_gym/Single-v0", steps=5, repeats=1)
    assert row.make_steps_per_second > 0 and row.unwrapped_steps_per_second > 0
    assert row.mean_substeps >= 1 and row.floor_steps_per_second > 0
    assert row.overhead == row.floor_steps_per_second / row.unwrapped_steps_per_second
    table = format_single_env_table([row])
    assert "apam_gym/Single-v0" in table and table.count("\n") == 2
