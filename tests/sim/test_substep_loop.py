"""The compiled substep loop against pymunk's own API (tests/pymunk_substeps.py): the
cpBody layout it writes through, its steps bit for bit, the joints it leaves out of
pymunk's step, and a truss placed anew as in a fresh space."""

from __future__ import annotations

import gymnasium as gym
import numba
import numpy as np
import pymunk
import pytest

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.envs.apam_env import ApamEnv
from apam_gym.sim.batch_world import BatchWorld
from apam_gym.sim.chipmunk import layout as chipmunk
from apam_gym.sim.chipmunk import state as pymunk_state
from tests.pymunk_substeps import substeps_through_pymunks_api
from tests.sim.support import IDS, SCENES, start_state


def _inflated_beam(pneumatics) -> np.ndarray:
    """(n, 2) the accuracy bench's inflated beam: p_in maximum, p_out at a quarter of its
    range, which pushes every APAM onto its taut limit."""
    lower, upper = pneumatics.lower, pneumatics.upper
    return np.stack([upper[:, 0], lower[:, 1] + 0.25 * (upper[:, 1] - lower[:, 1])], axis=1)


def test_chipmunk_layout_is_proved_on_the_running_pymunk():
    """The cpBody offsets the compiled loop uses read back what pymunk's API set on the
    installed pymunk, and the check refuses a layout off by one field for each of them
    (two fields swapped, or an offset 8 or 16 bytes away), naming the field: a pymunk whose
    structs moved would otherwise be misread silently."""
    offsets = chipmunk.LAYOUT
    assert set(offsets) == {"mass", "position", "velocity", "force", "angle", "torque", "transform", "velocity bias"}
    assert chipmunk.layout_mismatches(offsets) == []
    chipmunk.check_layout()
    for name in offsets:
        for shift in (-16, -8, 8, 16):
            wrong = dict(offsets, **{name: offsets[name] + shift})
            mismatches = chipmunk.layout_mismatches(wrong)
            assert any(m.startswith(f"{name} at {offsets[name] + shift}") for m in mismatches), (name, shift)


def test_compiled_substeps_are_pymunks_own_steps():
    """The batch's compiled substep loop (``chipmunk``: pymunk's bodies read and written in
    place, ``cpSpaceStep`` called from compiled code, the forces written before the step
    at the positions pymunk's position update is about to reach) gives bit for bit the
    trajectories of pymunk's own ``Space.step`` with the same forces set from a force
    callback after that update, and the chamber pressures of every substep are
    ``relax_pressures``'s. On every id, two batches of three trusses with the same
    seeded random actions; the reference must take the projection branch and the frozen
    branch (a truss given a NaN load) and land a fast node, so that each write path is
    compared, and give a node on the ground the contact's bias velocity. An offset off by
    one field, a force one substep late, a position written without its transform, a
    ground joint's anchor left behind its node, or a member or ground joint left out of a
    step it acts in (or out of the pre-step that clears its impulse once it is idle:
    checked by making the loop skip every joint found inside its limits) differs at the
    first contact."""
    used = {"projected": 0, "landed": 0, "frozen": 0}
    for env_id in IDS:
        trajectories = []
        for through_api in (False, True):
            env = gym.make_vec(env_id, num_envs=3, num_threads=1)  # (one batch: the loop swapped in)
            world = env.unwrapped.world
            if through_api:
                world.substep_loop = substeps_through_pymunks_api(world, env.unwrapped.pneumatics.time_constant,
                                                                   used)
            observations, _ = env.reset(seed=11)
            env.action_space.seed(12)
            rows = [observations]
            for step in range(30 if "Tower" in env_id else 80):
                if step == 20:
                    env.unwrapped._loads[1] = np.nan  # freezes truss 1 for this step
                observations, rewards, *_ = env.step(env.action_space.sample())
                rows += [observations, rewards[:, None]]
            trajectories.append(np.concatenate(rows, axis=1))
            env.close()
        # equal_nan: truss 1's observation carries the NaN load it was given
        assert np.array_equal(trajectories[0], trajectories[1], equal_nan=True), env_id
    # a fast landing (test_a_fast_landing_stops_on_the_ground's), both ways
    env = ApamEnv("triangle")
    ends = []
    for through_api in (False, True):
        world = BatchWorld(env.scene, 2)
        if through_api:
            world.substep_loop = substeps_through_pymunks_api(world, env.pneumatics.time_constant, used)
        positions, velocities, pressures = start_state(env, 2)
        h = env.scene.time_step / world.substeps_per_step()
        positions[:, env.scene.apex, 1] = env.scene.ground + 1.5e-3
        velocities[0, env.scene.apex, 1] = -3e-3 / h
        world.set_state(np.arange(2), positions, velocities, pressures)
        for _ in range(3):
            world.step(pressures, np.zeros((2, 2)), env.pneumatics)
        ends.append(np.concatenate([world.positions, world.velocities]))
    assert np.array_equal(ends[0], ends[1])
    assert all(used.get(branch, 0) > 0
               for branch in ("projected", "landed", "frozen", "ground bias", "alone", "guide alone")), used


def test_idle_limit_joints_are_left_out_of_pymunks_step():
    """The loop runs pymunk's step without the member joints that are idle (inside their
    limits) and with those that act. Two triangles: one at rest at its start pressures,
    mid-stroke; one driven by the accuracy bench's inflated beam (p_in maximum, p_out at
    a quarter) onto its taut limits, where its joints hold its apex. After a step the
    last substep's array holds the second's two joints alone; after the loop the space
    holds its own array of all four again, which pymunk_state reads to save it."""
    env = ApamEnv("triangle")
    world = BatchWorld(env.scene, 2)
    positions, velocities, pressures = start_state(env, 2)
    world.set_state(np.arange(2), positions, velocities, pressures)
    joints = world.limit_joints
    no_load = np.zeros((2, 2))
    world.step(pressures, no_load, env.pneumatics)
    assert joints.counts[0] == 0
    command = pressures.copy()
    command[1] = _inflated_beam(env.pneumatics)
    for _ in range(10):
        world.step(command, no_load, env.pneumatics)
    assert np.max(world.lengths()[1] - world.max_lengths) > -1e-12  # on a taut limit
    truss_1 = {chipmunk.address(joint._constraint) for joint in world.joints[1]}
    assert joints.counts[0] == 2
    assert set(joints.elements[:2].tolist()) == truss_1
    _, own, constraints = pymunk_state.constraint_array(world.space)
    assert own == joints.own and sorted(constraints) == sorted(joints.addresses.tolist())
    pymunk_state.save(world.space)


def test_the_batch_loop_leaves_out_only_joints_that_act_on_nothing():
    """Over random actions on every scene with members at their limits and nodes on the
    ground, every member or ground joint the last substep left out holds a zero impulse,
    which its next pre-step would find (a left-out joint that acted would hold one). A
    constraint added to the batch's space after it was built runs in every step: the
    loop then hands pymunk the space's own array (a spring pulling one triangle's apex
    sideways moves it, the other stays on its axis). And an error inside the loop leaves
    the space with its own array."""
    for scene in SCENES:
        env = ApamEnv(scene)
        world = BatchWorld(env.scene, 4)
        world.set_state(np.arange(4), *start_state(env, 4))
        rng = np.random.default_rng(3)
        joints, left_out = world.limit_joints, 0
        by_address = {chipmunk.address(j._constraint): j for j in world.space.constraints}
        for _ in range(40):
            command = rng.uniform(env.pneumatics.lower, env.pneumatics.upper, size=(4, *env.pneumatics.lower.shape))
            world.step(command, np.zeros((4, 2)), env.pneumatics)
            # (a lone ground joint's impulse the loop zeroes itself: test_a_lone_ground_joint_...)
            ran = set(joints.elements[:joints.counts[0]].tolist()) | set(joints.addresses[joints.alone].tolist())
            for address in set(joints.addresses.tolist()) - ran:
                assert by_address[address].impulse == 0.0, scene
                left_out += 1
        assert left_out > 0, scene
    env = ApamEnv("triangle")
    world = BatchWorld(env.scene, 2)
    world.set_state(np.arange(2), *start_state(env, 2))
    apex = list(world.space.bodies)[list(world.free).index(env.scene.apex)]  # (truss 0's bodies come first)
    world.space.add(pymunk.DampedSpring(world.space.static_body, apex, (apex.position.x + 0.05, apex.position.y),
                                        (0.0, 0.0), 0.0, 20.0, 0.0))
    pressures = start_state(env, 2)[2]
    for _ in range(5):
        world.step(pressures, np.zeros((2, 2)), env.pneumatics)
    assert world.positions[0, env.scene.apex, 0] > 1e-3 and abs(world.positions[1, env.scene.apex, 0]) < 1e-12

    def failing(*arguments):  # the loop raising after it pointed the space at its array
        _point_at(arguments[-1].slot, arguments[-1].header)
        raise RuntimeError("inside the loop")

    world = BatchWorld(env.scene, 2)
    world.set_state(np.arange(2), *start_state(env, 2))
    world.substep_loop = failing
    with pytest.raises(RuntimeError, match="inside the loop"):
        world.step(pressures, np.zeros((2, 2)), env.pneumatics)
    assert pymunk_state.constraint_array(world.space)[1] == world.limit_joints.own


@numba.njit
def _point_at(slot, header):
    chipmunk.store_word(slot, header)


def test_a_truss_placed_anew_goes_on_as_in_a_fresh_space():
    """``set_state`` clears a truss's pymunk history (its joints' accumulated impulses, its
    bodies' bias velocities), so a truss placed anew among others continues bit for bit
    as the same truss alone in a new space. The truss is placed where the history would
    show: on the taut limits it was pushed onto, moving outward through one of them, so
    its joints act at the first substep and would apply the impulses they held (without
    the clearing its apex differs by 5e-20 m after a step)."""
    env = ApamEnv("triangle")
    old = BatchWorld(env.scene, 2)
    positions, velocities, pressures = start_state(env, 2)
    old.set_state(np.arange(2), positions, velocities, pressures)
    command = np.repeat(_inflated_beam(env.pneumatics)[None], 2, axis=0)  # onto the taut limits
    for _ in range(10):
        old.step(command, np.zeros((2, 2)), env.pneumatics)
    apex, (a, b) = env.scene.apex, old.members[1]
    assert abs(old.lengths()[0, 1] - old.max_lengths[1]) < 1e-12  # on its taut limit
    placed = (old.positions[:1].copy(), np.zeros_like(old.positions[:1]), old.pressures[:1].copy())
    outward = placed[0][0, apex] - placed[0][0, a if b == apex else b]
    placed[1][0, apex] = 0.05 * outward / np.linalg.norm(outward)
    fresh = BatchWorld(env.scene, 1)
    for world in (old, fresh):
        world.set_state(np.array([0]), *placed)
    for _ in range(3):
        old.step(command, np.zeros((2, 2)), env.pneumatics)
        fresh.step(command[:1], np.zeros((1, 2)), env.pneumatics)
        assert np.array_equal(old.positions[0], fresh.positions[0])
        assert np.array_equal(old.velocities[0], fresh.velocities[0])
