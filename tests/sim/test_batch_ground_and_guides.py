"""The batch loop's ground and guides: landings on the ground, the depth a node rests at,
a guide past its groove's ends, and the lone ground joints and guides the loop resolves
itself as pymunk's solver would."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.envs.apam_env import ApamEnv
from apam_gym.sim.batch_world import BatchWorld
from apam_gym.sim.substep_loop import _select_joints
from apam_gym.sim.truss import GROUND_SLOP, JOINT_ERROR_BIAS
from tests.sim.support import start_state

FALL_PER_SUBSTEP = 3e-3  # m: the fast landing's fall in one substep


def _two_landings() -> tuple[ApamEnv, BatchWorld, np.ndarray]:
    """Two triangles with their apex half a substep of a 3 mm-per-substep fall above the
    ground, truss 0 falling at that speed, truss 1 at rest; the members at rest length
    and soft (zero pressures), so that gravity and the landing decide. Returns the env,
    the batch and its pressures (the command that holds them)."""
    env = ApamEnv("triangle")
    world = BatchWorld(env.scene, 2)
    positions, velocities, pressures = start_state(env, 2)
    h = env.scene.time_step / world.substeps_per_step()
    apex = env.scene.apex
    speed = FALL_PER_SUBSTEP / h
    positions[:, apex, 1] = env.scene.ground + 0.5 * speed * h
    velocities[0, apex, 1] = -speed
    pressures[:, :, :] = 0.0
    world.set_state(np.arange(2), positions, velocities, pressures)
    return env, world, pressures


def test_a_fast_landing_stops_on_the_ground():
    """A node arriving at the ground fast ends its landing substep far below it: the
    ground stops it as a perfectly inelastic impact, and the projection puts it back.
    This failed before with pymunk's contact: a node past the ground segment's line turned
    the contact's normal over, and the projection held it at the ground while its
    velocity kept growing (3.6 m/s down at landing, 3.8, 4.0, 4.2 after each 20 ms step).
    One truss lands at 3 mm per substep, the other drops from 1.5 mm at rest
    (``_two_landings``); after three steps both rest on the ground, their vertical speed
    below 1 mm/s and their depth within a thousandth of the stroke."""
    env, world, command = _two_landings()
    apex = env.scene.apex
    for _ in range(3):
        _, reasons = world.step(command, np.zeros((2, 2)), env.pneumatics)
        assert reasons == [None, None]
    assert np.all(np.abs(world.velocities[:, apex, 1]) < 1e-3)
    assert np.all(world.positions[:, apex, 1] >= env.scene.ground - 1e-3 * world.stroke.min())


def test_a_node_on_the_ground_comes_to_rest_a_slop_deep():
    """The batch's ground joints correct a node's depth as pymunk's contact does (a bias
    velocity that the next position update spends, at the collision bias rate
    ``JOINT_ERROR_BIAS``): after a landing (``_two_landings``), its depth beyond
    ``GROUND_SLOP`` shrinks by ``JOINT_ERROR_BIAS ** time_step`` each step (e^-1 over
    20 ms; measured to 1e-15), it never rises out of the ground (a joint correcting its
    own depth would leave it with the correction velocity: the fast landing then
    bounces), and it comes to rest ``GROUND_SLOP`` deep, inside the joint's reach. Without
    the correction it stays where its landing left it, micrometres deep."""
    env, world, command = _two_landings()
    apex = env.scene.apex
    depths = []
    for _ in range(40):
        world.step(command, np.zeros((2, 2)), env.pneumatics)
        depths.append(env.scene.ground - world.positions[:, apex, 1])
    depths = np.array(depths)
    assert np.all(depths > 0)  # never out of the ground
    ratio = (depths[2] - GROUND_SLOP) / (depths[1] - GROUND_SLOP)
    np.testing.assert_allclose(ratio, JOINT_ERROR_BIAS ** env.scene.time_step, rtol=1e-9)
    assert np.all(depths[1] > 100 * GROUND_SLOP)  # (so that the ratio measured the correction)
    np.testing.assert_allclose(depths[-1], GROUND_SLOP, rtol=1e-9)
    assert np.all(world.velocities[:, apex, 1] == 0.0)


def test_a_guide_off_its_grooves_ends_is_left_to_pymunk():
    """Past either end of its groove pymunk's groove joint clamps its node there (a
    constraint along the groove too), which the loop does not resolve: a guided node with
    every other joint idle is alone between the ends, and not beyond them. (The single's
    groove runs 10 m each way from its start, past any length its member reaches, so the
    member joint's limits are widened here to let the node get there idle.)"""
    world = BatchWorld(ApamEnv("single").scene, 1)
    world.set_state(np.arange(1), *start_state(ApamEnv("single"), 1))
    joints = world.limit_joints
    widened = joints._replace(inner_low=np.where(joints.member, -np.inf, joints.inner_low),
                              inner_high=np.where(joints.member, np.inf, joints.inner_high))
    (guide,) = joints.guide_rows
    start = np.array(world.start_positions[world.free[0]])
    direction = np.array(ApamEnv("single").scene.nodes[1].guide)
    alone = []
    for along in (-10.5, -9.85, 0.0, 9.95, 10.5):  # (its ends at -10 and +10: not symmetric about 0)
        records = np.zeros((1, 4))
        records[0, :2] = start + world.origins[0] + along * direction
        widened.idle[:] = True
        _select_joints(records, widened)
        alone.append(bool(widened.alone[guide]))
    assert alone == [False, True, True, True, False]


def _loop_against_pymunks_solve(env: ApamEnv, scene, start, seed: int) -> tuple[int, float]:
    """Two batches of four trusses of ``scene`` placed at ``start`` (positions, velocities,
    pressures), the second handing every acting ground joint and guide to pymunk's solver
    (as if another joint held each node), over 150 steps of random commands (the first two
    trusses bang-bang, onto their limits): how many joints the first left to its loop (at
    each step's last substep), and the largest distance between the two batches' nodes."""
    worlds = [BatchWorld(scene, 4) for _ in range(2)]
    worlds[1].limit_joints.held[:] = True
    for world in worlds:
        world.set_state(np.arange(4), *start)
    rng = np.random.default_rng(seed)
    lone, difference = 0, 0.0
    for _ in range(150):
        action = rng.uniform(-1, 1, size=(4, 2 * env.pneumatics.n))
        action[:2] = np.sign(action[:2])
        command = env.pneumatics.command_from_action(action)
        for world in worlds:
            _, reasons = world.step(command, np.zeros((4, 2)), env.pneumatics)
            assert reasons == [None] * 4
        lone += int(worlds[0].limit_joints.alone.sum())
        difference = max(difference, float(np.max(np.abs(worlds[0].positions - worlds[1].positions))))
    assert not worlds[1].limit_joints.alone.any()
    return lone, difference


@pytest.mark.parametrize("scene", ["triangle", "tripod", "tower"])
def test_a_lone_ground_joint_resolved_by_the_loop_is_pymunks_solve(scene):
    """A ground joint on the ground with nothing else acting at its node is left out of
    pymunk's step, and the loop stops the node's velocity into the ground itself
    (``_stop_lone_ground_nodes``): what pymunk's solver does with a constraint alone. A
    batch that hands every such joint to pymunk instead (as if another joint held each
    node) follows the same trajectories, over random and bang-bang commands with members
    on their limits and nodes on the ground, to 1e-12 m (measured 8e-21 to 8e-17 m: they
    differ by pymunk's rounding of a velocity it stops, v + (-v m) / m). A criterion that
    takes a node whose member acts at its limit for alone fails on every scene."""
    env = ApamEnv(scene)
    lone, difference = _loop_against_pymunks_solve(env, env.scene, start_state(env, 4), seed=5)
    assert lone > 0
    assert difference <= 1e-12


@pytest.mark.parametrize(("tilt", "ground", "tolerance"), [(0.0, None, 1e-11), (0.3, None, 1e-11),
                                                        (0.3, -0.05, 1e-8)])
def test_a_lone_guide_resolved_by_the_loop_is_pymunks_solve(tilt, ground, tolerance):
    """A guide whose node nothing else acts on is left out of pymunk's step, and the loop
    sets the node's velocity across the groove to the joint's bias velocity itself
    (``_hold_lone_guided_nodes``): what pymunk's solver does with a GrooveJoint alone. The
    single with its own vertical guide and with the guide tilted (so that its member's
    limit joint, when it acts, pulls across the groove too), its mass started 1 mm off the
    groove's line (so that the bias velocity pulls it back): a batch that hands every
    guide to pymunk instead follows the same trajectories, over random and bang-bang
    commands, to 1e-11 m. Measured: 7e-18 m on the vertical guide (the two joints act at
    right angles), 1.8e-12 m on the tilted one, mostly 1e-14 (where the member reaches its
    limit, pymunk's iterations of the two joints start the groove from no warm start in
    one batch and from its last impulse in the other). With a ground under the tilted
    guide, where its ground joint acts with the groove too, to 1e-8 m (measured 2.2e-9 m,
    the same warm starts' difference over more joint contacts). Fails on the tilted guide:
    a guide taken for alone while its member acts at its limit (1e-2 m) or while its
    ground joint acts (2.3e-4 m), resolved without its bias velocity (0.26 m), or handed
    back to pymunk with the impulse it had before the loop took it over (8.7e-11 m)."""
    env = ApamEnv("single")
    direction = np.array([tilt, 1.0]) / math.hypot(tilt, 1.0)
    nodes = list(env.scene.nodes)
    nodes[1] = replace(nodes[1], guide=tuple(direction))
    scene = replace(env.scene, nodes=tuple(nodes), ground=ground)
    positions, velocities, pressures = start_state(env, 4)
    positions[:, 1] += 1e-3 * np.array([direction[1], -direction[0]])
    lone, difference = _loop_against_pymunks_solve(env, scene, (positions, velocities, pressures), seed=6)
    assert lone > 0
    assert difference <= tolerance
