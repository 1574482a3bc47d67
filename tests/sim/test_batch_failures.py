"""Non-finite states in the batch stay with their truss: a non-finite node or force freezes
its truss alone, and placing trusses stills a non-finite static body."""

from __future__ import annotations

import math

import numpy as np
import pytest

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.envs.apam_env import ApamEnv, start_pressures
from apam_gym.sim.batch_world import BatchWorld
from tests.sim.support import SCENES, start_state


def test_placing_trusses_stills_a_non_finite_static_body():
    """``set_state`` gives the space's static body back its rest where a joint the batch
    did not build (the loop's selection of joints is off then) left it a NaN impulse:
    every truss placed anew then steps as in a batch where nothing happened."""
    env = ApamEnv("triangle")
    worlds = [BatchWorld(env.scene, 2) for _ in range(2)]
    worlds[0].space.static_body.velocity = (math.nan, math.nan)
    worlds[0].space.static_body.angular_velocity = math.nan
    command = env.pneumatics.command_from_action(np.full((2, 4), 0.5))
    for world in worlds:
        world.set_state(np.arange(2), *start_state(env, 2))
        for _ in range(3):
            assert world.step(command, np.zeros((2, 2)), env.pneumatics)[1] == [None, None]
    static = worlds[0].space.static_body
    assert tuple(static.velocity) == (0.0, 0.0) and static.angular_velocity == 0.0
    assert np.array_equal(worlds[0].positions, worlds[1].positions)


@pytest.mark.parametrize("scene", ["triangle", "single", "tower"])
def test_a_non_finite_node_stays_with_its_truss(scene):
    """A node whose state turned non-finite between steps (as a blow-up inside pymunk's
    step leaves it) freezes its truss alone: the static body stays finite, and the other
    trusses go on bit for bit as in a batch where nothing happened. Catches a ground
    joint's anchor written from the NaN position (the triangle): the anchor is on the
    static body, whose spin pymunk moves by its lever arm times the joint's impulse
    (``0 * NaN``), and through the static body every truss's joints then carry the NaN;
    and a guide's groove, on the static body, run on its NaN node (the single: unlike a
    SlideJoint a GrooveJoint has no inactive branch, so its impulse is NaN); and a rigid
    member's pin run on its NaN node (the tower: the chord hands the NaN to its other node
    within pymunk's iterations, whose ground and member joints then carry it to the
    static body)."""
    env = ApamEnv(scene)
    worlds = [BatchWorld(env.scene, 3) for _ in range(2)]
    rng = np.random.default_rng(2)
    for world in worlds:
        world.set_state(np.arange(3), *start_state(env, 3))
    commands = [env.pneumatics.command_from_action(rng.uniform(-1, 1, size=(3, 2 * env.pneumatics.n)))
                for _ in range(20)]
    for step, command in enumerate(commands):
        if step == 10:
            next(iter(worlds[0].space.bodies)).velocity = (math.nan, math.nan)  # (truss 0's first node)
        reasons = [world.step(command, np.zeros((3, 2)), env.pneumatics)[1] for world in worlds]
        if step == 10:
            assert reasons[0][0] is not None and reasons[0][1:] == [None, None] == reasons[1][1:]
        static = worlds[0].space.static_body
        assert np.isfinite([*static.velocity, static.angular_velocity]).all()
        assert np.array_equal(worlds[0].positions[1:], worlds[1].positions[1:])
        assert np.array_equal(worlds[0].velocities[1:], worlds[1].velocities[1:])
    assert np.isfinite(worlds[0].positions).all()


@pytest.mark.parametrize("scene", SCENES)
def test_non_finite_forces_freeze_their_truss_alone(scene):
    """Forces that turn non-finite inside a substep (here: a NaN apex load on truss 1, as
    a model gone non-finite would give) freeze that truss at its step's start instead of entering the shared space,
    where a NaN impulse reaches the static body and every other truss: truss 1 is
    reported, the others move exactly as in a batch without it."""
    env = ApamEnv(scene)
    batch, calm = BatchWorld(env.scene, 3), BatchWorld(env.scene, 3)
    for world in (batch, calm):
        world.set_state(np.arange(3), *start_state(env, 3))
    command = np.repeat(start_pressures(env.pneumatics)[None], 3, axis=0)
    for world in (batch, calm):  # a step at rest, so that no truss is fresh
        world.step(command, np.zeros((3, 2)), env.pneumatics)
    start = batch.positions[1].copy()
    load = np.zeros((3, 2))
    load[1] = np.nan
    _, reasons = batch.step(command, load, env.pneumatics)
    _, calm_reasons = calm.step(command, np.zeros((3, 2)), env.pneumatics)
    assert reasons[1] == "non-finite node state" and reasons[0] is None and reasons[2] is None
    assert calm_reasons == [None, None, None]
    assert np.array_equal(batch.positions[[0, 2]], calm.positions[[0, 2]])
    assert np.array_equal(batch.positions[1], start)
