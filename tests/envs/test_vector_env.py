"""The batched world and the native vector env against the single env's physics and API."""

from __future__ import annotations

import math
from dataclasses import replace

import gymnasium as gym
import numba
import numpy as np
import pymunk
import pytest
from gymnasium.vector import AutoresetMode

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.envs.apam_env import ApamEnv, start_pressures
from apam_gym.sim.batch_world import BatchWorld, _select_joints, scene_omega_bound
from apam_gym.sim.chipmunk import layout as chipmunk
from apam_gym.sim.chipmunk import state as pymunk_state
from apam_gym.sim.world import GROUND_SLOP, JOINT_ERROR_BIAS, NODE_RADIUS, TAUT_MARGIN, World
from tests.pymunk_substeps import substeps_through_pymunks_api

SCENES = ("single", "triangle", "tripod", "tower")
IDS = tuple(f"apam_gym/{name}-v0" for name in ("Single", "Triangle", "Tripod", "Tower"))


def _inflated_beam(pneumatics) -> np.ndarray:
    """(n, 2) the accuracy bench's inflated beam: p_in maximum, p_out at a quarter of its
    range, which pushes every APAM onto its taut limit."""
    lower, upper = pneumatics.lower, pneumatics.upper
    return np.stack([upper[:, 0], lower[:, 1] + 0.25 * (upper[:, 1] - lower[:, 1])], axis=1)


def _start(env: ApamEnv, count: int):
    positions = np.array([node.position for node in env.scene.nodes])
    return (np.repeat(positions[None], count, axis=0), np.zeros((count, *positions.shape)),
            np.repeat(start_pressures(env.pneumatics)[None], count, axis=0))


@pytest.mark.parametrize("scene", SCENES)
def test_batch_world_follows_the_world(scene):
    """Every truss of a batch integrates the World's equations by the World's scheme: at
    the same fixed substeps, commands and loads (random, limits and ground in play), its
    apex follows a World's. The two start their leapfrog differently (the batch from the
    forces at the start, the World from its first kick), which differs by up to 2e-5 m in
    the first steps and is damped out; from step 40 on they agree to 1e-6 m for the truss
    at the origin, though World's ground is pymunk's contact and the batch's a joint
    under each node with the contact's slop and bias velocity (measured 7e-17 m on the
    single, 6e-14 m on the triangle, 1e-11 m on the tower, 5e-9 m on the tripod, nodes
    resting on the ground in almost every step of the last three). The others sit
    elsewhere in the space, so their coordinates round differently: they agree with it to
    1e-6 m (measured 1e-7 m at worst, the tripod's; 1e-14 m on the others). A wrong
    damping coupling, force sign, load, body order or ground (a joint that corrects its
    own depth: 1.2e-5 m on the tripod) differs by more."""
    env = ApamEnv(scene, substeps=100)
    count = 3
    batch = BatchWorld(env.scene, count)
    batch.set_state(np.arange(count), *_start(env, count))
    world = World(env.scene)
    positions, velocities, pressures = _start(env, 1)
    world.set_state(positions[0], velocities[0], pressures[0])
    rng = np.random.default_rng(3)
    for step in range(100):
        command = env.pneumatics.command_from_action(rng.uniform(-1, 1, size=2 * env.pneumatics.n))
        load = rng.uniform(-2.0, 2.0, size=2)
        world.external_force = load
        assert world.step(command, env.pneumatics).failure is None
        _, reasons = batch.step(np.repeat(command[None], count, axis=0), np.repeat(load[None], count, axis=0),
                                env.pneumatics)
        assert reasons == [None] * count
        if step >= 40:
            assert np.max(np.abs(batch.positions[0] - world.positions())) <= 1e-6
        assert np.max(np.abs(batch.positions - batch.positions[0])) <= 1e-6


@pytest.mark.parametrize("scene", SCENES)
def test_batched_apex_stiffness_is_the_worlds(scene):
    """The batched apex stiffness (one compiled pass over the trusses, its own linear
    algebra) equals World.apex_stiffness_at (numpy and scipy) truss by truss, in random
    states under random loads and directions, half the trusses driven bang-bang (onto
    their limits, and the single's APAM to zero axial stiffness: a mechanism, whose
    singular system the compiled code solves in World's null-space form): to 1e-9
    relative (measured 2.2e-11 on the single, 4e-13 on the triangle, 5e-13 on the tripod,
    1.0e-10 on the tower, at an apex stiffness of 2.4e7 N/m, where the system is nearly
    singular: a state the tower reached once the batch's ground became joints, which moved
    its trajectory in the last bits; 5e-11 before; a wrong term differs by more than
    1e-3), exactly inf where the World says so, and 0 to 1e-12 N/m where it finds a
    mechanism (single: 158 inf and 12 mechanisms of 480 states; triangle 40 inf, tripod
    217, tower none; one mechanism's mass, 2e-21 m off its guide's line, read -1.6e-53 N/m,
    where a wrong term is off by more than 1e-3 of the 10 to 1e4 N/m of the others)."""
    env = ApamEnv(scene)
    count = 16
    batch = BatchWorld(env.scene, count)
    batch.set_state(np.arange(count), *_start(env, count))
    rng = np.random.default_rng(5)
    mechanisms = 0
    for _ in range(30):
        action = rng.uniform(-1, 1, size=(count, 2 * env.pneumatics.n))
        action[: count // 2] = np.sign(action[: count // 2])
        batch.step(env.pneumatics.command_from_action(action), rng.uniform(-3, 3, size=(count, 2)),
                   env.pneumatics)
        angle = rng.uniform(0, 2 * np.pi, count)
        directions = np.column_stack([np.cos(angle), np.sin(angle)])
        stiffness = batch.apex_stiffness(directions)
        for k in range(count):
            expected = batch.template.apex_stiffness_at(batch.positions[k], batch.pressures[k],
                                                        batch.load[k], directions[k])
            if np.isinf(expected):
                assert stiffness[k] == expected
            elif expected == 0.0:
                assert abs(stiffness[k]) <= 1e-12
                mechanisms += 1
            else:
                assert abs(stiffness[k] - expected) <= 1e-9 * abs(expected)
    if scene == "single":  # the singular systems were met, not only the regular ones
        assert mechanisms >= 5


def test_batched_lengths_are_the_member_distances_and_refuse_a_wrong_shape():
    """BatchWorld.lengths (compiled) against the distances computed here from the node
    positions the caller gives, to rounding (math.hypot against numpy's: 1e-15 m); a
    positions array of the wrong shape is refused naming the shape, where the compiled
    loop would read past its end."""
    env = ApamEnv("tower")
    batch = BatchWorld(env.scene, 3)
    shape = (5, *batch.start_positions.shape)
    positions = batch.start_positions[None] + np.random.default_rng(2).normal(0, 0.01, shape)
    lengths = batch.lengths(positions)
    a, b = batch.members[:, 0], batch.members[:, 1]
    np.testing.assert_allclose(lengths, np.linalg.norm(positions[:, b] - positions[:, a], axis=2), rtol=0,
                               atol=1e-15)
    for wrong in (positions[:, :-1], positions[0], positions[..., :1]):
        with pytest.raises(ValueError, match=r"positions must have shape \(M, nodes, 2\)"):
            batch.lengths(wrong)


@pytest.mark.parametrize("scene", SCENES)
def test_scene_omega_bound_bounds_the_stiffest_state(scene):
    """The scene's frequency bound is above the largest natural frequency of the truss in
    random states at the chamber limits' corners (the eigenvalues of M^-1 K, from the
    statics stiffness matrix), half of them with a member near its taut length, where its
    stiffness peaks: a bound below it would let the batch's fixed substeps go unstable.
    The single-node scenes' lattice bound is also tight: within 1.3x of the largest
    frequency found (measured 1.02x to 1.15x over 2,000 such states)."""
    env = ApamEnv(scene)
    batch = BatchWorld(env.scene, 1)
    bound = scene_omega_bound(env.scene, batch.member_models, env.pneumatics.lower, env.pneumatics.upper)
    from apam_gym.model.statics import stiffness_matrix
    free = list(env.scene.free_nodes)
    masses = np.repeat(batch.template.masses[free], 2)
    largest = 0.0
    rng = np.random.default_rng(0)
    fixed = [i for i, node in enumerate(env.scene.nodes) if node.fixed]
    for sample in range(400):
        positions = batch.start_positions + rng.normal(0, 0.01, batch.start_positions.shape)
        positions[fixed] = batch.start_positions[fixed]
        if sample % 2:  # a member near its taut length, where its stiffness peaks
            i = int(rng.integers(len(batch.members)))
            a, b = batch.members[i]
            anchor, end = (a, b) if env.scene.nodes[a].fixed else (b, a)
            if not env.scene.nodes[end].fixed:
                model = batch.member_models[i]
                direction = positions[end] - positions[anchor]
                length = rng.uniform(model.taut_length - 2e-3, batch.max_lengths[i])
                positions[end] = positions[anchor] + length * direction / np.linalg.norm(direction)
        lengths = batch.lengths(positions[None])[0]
        if np.any(lengths < batch.min_lengths) or np.any(lengths > batch.max_lengths):
            continue
        corners = rng.integers(0, 2, size=env.pneumatics.lower.shape)
        pressures = np.where(corners == 0, env.pneumatics.lower, env.pneumatics.upper)
        tension, stiffness = batch.tensions_and_stiffnesses(lengths[None], pressures[None])
        K = stiffness_matrix(positions, batch.members, free, stiffness[0], tension[0])
        omega = np.sqrt(np.max(np.abs(np.linalg.eigvals(K / np.sqrt(np.outer(masses, masses))))))
        largest = max(largest, float(omega))
    assert largest > 0
    assert largest <= bound
    if len(env.scene.free_nodes) == 1:
        assert bound <= 1.3 * largest


def test_the_default_substeps_are_kept_for_a_bounded_number_of_scenes(monkeypatch):
    """Each scene's default substeps are computed once and kept, for the
    ``_DEFAULT_SUBSTEPS_KEPT`` scenes used last: a program building a new scene per
    episode does not grow the table without bound, a scene in use stays, and a scene
    dropped from it gets its count anew."""
    import dataclasses

    from apam_gym.sim import batch_world
    base = ApamEnv("triangle").scene
    expected = BatchWorld(base, 1).substeps_per_step()
    computed = []

    def counted(scene, *arguments):
        computed.append(scene)
        return scene_omega_bound(scene, *arguments)

    monkeypatch.setattr(batch_world, "scene_omega_bound", counted)
    kept = batch_world._DEFAULT_SUBSTEPS_KEPT
    scenes = [dataclasses.replace(base, description=f"copy {i}") for i in range(kept + 5)]
    for scene in scenes:
        assert BatchWorld(scene, 1).substeps_per_step() == expected
        assert BatchWorld(scenes[0], 1).substeps_per_step() == expected  # in use throughout
        assert len(batch_world._DEFAULT_SUBSTEPS) <= kept
    assert computed == scenes  # each once: the table was read, and scenes[0] stayed in it
    assert (scenes[1], TAUT_MARGIN) not in batch_world._DEFAULT_SUBSTEPS  # (BatchWorld's default margin)
    assert BatchWorld(scenes[1], 1).substeps_per_step() == expected
    assert computed[-1] == scenes[1]


@pytest.mark.parametrize("env_id", IDS)
def test_vector_env_spaces_seeding_and_steps(env_id):
    """gym.make_vec uses the native vector env; its spaces are the single env's batched,
    a seed fixes every draw, observations stay in the space and finite."""
    env = gym.make_vec(env_id, num_envs=4)
    single = gym.make(env_id)
    assert type(env).__name__ == "ApamVectorEnv"
    assert env.single_observation_space == single.observation_space
    assert env.single_action_space == single.action_space
    first, _ = env.reset(seed=7)
    again, info = env.reset(seed=7)
    assert np.array_equal(first, again)
    assert env.observation_space.contains(first)
    assert info["_apex_error"].all()
    env.action_space.seed(0)
    for _ in range(5):
        observation, reward, terminated, _truncated, info = env.step(env.action_space.sample())
        assert np.all(np.isfinite(observation)) and np.all(np.isfinite(reward))
        assert reward.shape == (4,) and not terminated.any()
        total = sum(info["reward_terms"].values())
        assert np.allclose(total, reward, rtol=0, atol=1e-12)


def test_vector_truss_observation_matches_the_single_env():
    """A truss of the vector env and the single env, given the same state, observe the
    same (the same rows, scales, clipping), and the reward terms agree."""
    env = gym.make_vec("apam_gym/Triangle-v0", num_envs=2, target="fixed", load="constant",
                       load_force=(0.5, -1.0), stiffness_goal="constant")
    single = ApamEnv("triangle", target="fixed", load="constant", load_force=(0.5, -1.0),
                     stiffness_goal="constant")
    vector_obs, _ = env.reset(seed=0)
    single_obs, _ = single.reset(seed=0)
    assert np.allclose(vector_obs[0], single_obs, rtol=0, atol=1e-12)
    action = np.full(4, 0.3)
    for _ in range(30):
        vector_obs, vector_reward, *_ = env.step(np.repeat(action[None], 2, axis=0))
        single_obs, single_reward, *_ = single.step(action)
    # both integrate the same equations (the single env adaptively): agreement to 1e-4
    # of the observation's order-one scale, against changes of order 0.1 per step
    assert np.max(np.abs(vector_obs[0] - single_obs)) <= 1e-3
    assert abs(vector_reward[0] - single_reward) <= 1e-2


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("num_envs", [1, 4])
def test_vector_env_is_the_single_env_bit_for_bit(env_id, num_envs):
    """The vector env's trusses and single envs (their default integrator, the batch
    engine), on the same seeds and random actions for 150 steps (limits and ground in
    play), give the same observations, rewards and infos bit for bit. One truss with the
    default task seeded as the single env is (the two draw targets, loads and goals from
    the generator in the same order); four with a fixed task, each its own actions: the
    first truss sits at the space's origin as the single env's does and matches bit for
    bit; the others sit elsewhere in the shared space, where pymunk's coordinates round
    differently, and follow their single envs' apex to 1e-6 m (test_batch_world_follows_
    the_world measured 1e-7 m at worst, a node resting on the ground)."""
    kwargs = {} if num_envs == 1 else {"target": "fixed", "load": "constant", "stiffness_goal": "constant"}
    vector = gym.make_vec(env_id, num_envs=num_envs, **kwargs)
    singles = [gym.make(env_id, **kwargs) for _ in range(num_envs)]
    vector.reset(seed=3)
    for single in singles:
        single.reset(seed=3)
    rng = np.random.default_rng(7)
    for _ in range(150):
        actions = rng.uniform(-1, 1, size=(num_envs, *singles[0].action_space.shape)).astype(np.float32)
        observations, rewards, _, _, info = vector.step(actions)
        for k, single in enumerate(singles):
            observation, reward, *_, single_info = single.step(actions[k])
            if k == 0:
                assert np.array_equal(observations[0], observation) and rewards[0] == reward
                assert np.array_equal(info["pressures"][0], single_info["pressures"])
            assert np.max(np.abs(info["apex_position"][k] - single_info["apex_position"])) <= 1e-6
            assert info["substeps"][k] == single_info["substeps"]


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("num_envs", [1, 4])
def test_vector_env_follows_the_adaptive_single_env(env_id, num_envs):
    """The vector env's trusses and single envs on World's adaptive substeps
    (``integrator="adaptive"``), on the same seeds and random actions (150 steps, limits
    and ground in play), move their apex alike: two integrators of the same equations,
    which differ by their integration errors (the accuracy bench bounds each by 0.5 mm
    RMS). Measured RMS difference 0.005 to 0.095 mm (the largest: the tower's four
    trusses, with spikes to 2.3 mm where a limit is met a substep apart); the bound
    0.25 mm. A wrong load, damping, force sign or body order moves the apex by
    millimetres."""
    kwargs = {} if num_envs == 1 else {"target": "fixed", "load": "constant", "stiffness_goal": "constant"}
    vector = gym.make_vec(env_id, num_envs=num_envs, **kwargs)
    singles = [gym.make(env_id, integrator="adaptive", **kwargs) for _ in range(num_envs)]
    vector.reset(seed=3)
    for single in singles:
        single.reset(seed=3)
    rng = np.random.default_rng(7)
    differences = []
    for _ in range(150):
        actions = rng.uniform(-1, 1, size=(num_envs, *singles[0].action_space.shape)).astype(np.float32)
        _, _, _, _, info = vector.step(actions)
        for k, single in enumerate(singles):
            *_, single_info = single.step(actions[k])
            differences.append(np.hypot(*(info["apex_position"][k] - single_info["apex_position"])))
    assert math.sqrt(np.mean(np.square(differences))) <= 0.25e-3


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_autoreset(mode):
    """Episodes end by truncation after max_episode_steps; NEXT_STEP resets on the next
    step (reward 0, the start observation), SAME_STEP within the step with final_obs."""
    env = gym.make_vec("apam_gym/Triangle-v0", num_envs=3, max_episode_steps=5, autoreset_mode=mode)
    env.reset(seed=1)
    action = np.zeros((3, 4))
    for step in range(5):
        observation, reward, _, truncated, info = env.step(action)
        assert truncated.all() == (step == 4)
    if mode is AutoresetMode.SAME_STEP:
        assert info["_final_obs"].all()
        assert not np.array_equal(np.stack(info["final_obs"]), observation)
        assert np.allclose(observation[:, :2], 0.0)  # the apex at its start
        assert "apex_error" in info["final_info"]
    else:
        observation, reward, _terminated, truncated, info = env.step(action)
        assert np.all(reward == 0.0) and not truncated.any()
        assert np.allclose(observation[:, :2], 0.0)


def _two_landings() -> tuple[ApamEnv, BatchWorld, np.ndarray]:
    """Two triangles with their apex half a substep of a 3 mm-per-substep fall above the
    ground, truss 0 falling at that speed, truss 1 at rest; the members at rest length
    and soft (zero pressures), so that gravity and the landing decide. Returns the env,
    the batch and its pressures (the command that holds them)."""
    env = ApamEnv("triangle")
    world = BatchWorld(env.scene, 2)
    positions, velocities, pressures = _start(env, 2)
    h = env.scene.time_step / world.substeps_per_step()
    apex = env.scene.apex
    speed = 3 * NODE_RADIUS / h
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
    world.set_state(np.arange(1), *_start(ApamEnv("single"), 1))
    joints = world._limit_joints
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
    worlds[1]._limit_joints.held[:] = True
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
        lone += int(worlds[0]._limit_joints.alone.sum())
        difference = max(difference, float(np.max(np.abs(worlds[0].positions - worlds[1].positions))))
    assert not worlds[1]._limit_joints.alone.any()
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
    lone, difference = _loop_against_pymunks_solve(env, env.scene, _start(env, 4), seed=5)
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
    positions, velocities, pressures = _start(env, 4)
    positions[:, 1] += 1e-3 * np.array([direction[1], -direction[0]])
    lone, difference = _loop_against_pymunks_solve(env, scene, (positions, velocities, pressures), seed=6)
    assert lone > 0
    assert difference <= tolerance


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
        world.set_state(np.arange(2), *_start(env, 2))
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
        world.set_state(np.arange(3), *_start(env, 3))
    commands = [env.pneumatics.command_from_action(rng.uniform(-1, 1, size=(3, 2 * env.pneumatics.n)))
                for _ in range(20)]
    for step, command in enumerate(commands):
        if step == 10:
            worlds[0]._bodies[0][0].velocity = (math.nan, math.nan)
        reasons = [world.step(command, np.zeros((3, 2)), env.pneumatics)[1] for world in worlds]
        if step == 10:
            assert reasons[0][0] is not None and reasons[0][1:] == [None, None] == reasons[1][1:]
        static = worlds[0].space.static_body
        assert np.isfinite([*static.velocity, static.angular_velocity]).all()
        assert np.array_equal(worlds[0].positions[1:], worlds[1].positions[1:])
        assert np.array_equal(worlds[0].velocities[1:], worlds[1].velocities[1:])
    assert np.isfinite(worlds[0].positions).all()


@pytest.mark.parametrize("scene", SCENES)
def test_batched_world_answers_as_a_world_in_the_same_state(scene):
    """The single env's world (``BatchedWorld``) answers World's questions about its state
    as a World placed in the same state does, after random steps under a random load:
    positions, lengths and tensions exactly; the apex stiffness (the batch's compiled
    statics) to 1e-10 relative; ``omega_max`` and ``contacts`` exactly (World's own code on
    this state). Setting ``pressures`` sets what it steps from."""
    env = ApamEnv(scene)
    world = env.world
    rng = np.random.default_rng(4)
    for _ in range(10):
        world.external_force = rng.uniform(-2.0, 2.0, size=2)
        world.step(env.pneumatics.command_from_action(rng.uniform(-1, 1, size=2 * env.pneumatics.n)),
                   env.pneumatics)
    twin = World(env.scene)
    twin.set_state(world.positions(), world.velocities(), world.pressures)
    twin.external_force = world.external_force
    assert np.array_equal(world.lengths(), twin.lengths())
    assert np.array_equal(world.tensions_and_stiffnesses()[0], twin.tensions_and_stiffnesses()[0])
    for angle in rng.uniform(0, 2 * np.pi, 4):
        direction = np.array([np.cos(angle), np.sin(angle)])
        mine, expected = world.apex_stiffness(direction), twin.apex_stiffness(direction)
        assert mine == expected if np.isinf(expected) else abs(mine - expected) <= 1e-10 * abs(expected)
    command = env.pneumatics.command_from_action(np.zeros(2 * env.pneumatics.n))
    assert world.omega_max(command) == twin.omega_max(command)
    assert world.contacts().members == twin.contacts().members
    world.pressures = env.pneumatics.lower.copy()
    assert np.array_equal(world.batch.pressures[0], env.pneumatics.lower)


@pytest.mark.parametrize("copy_with", ["pickle", "deepcopy"])
def test_a_copied_vector_env_steps_its_own_space_alike(copy_with):
    """A copy of the vector env rebuilds its pymunk space (the compiled loop writes through
    the addresses of its bodies, which a plain copy would share with the original) and
    restores the batch's state: it continues bit for bit with the original on the same
    actions, and stepping one leaves the other as it was."""
    import copy
    import pickle
    env = gym.make_vec("apam_gym/Tripod-v0", num_envs=3)
    env.reset(seed=2)
    rng = np.random.default_rng(2)
    for _ in range(20):
        env.step(rng.uniform(-1, 1, size=env.action_space.shape))
    other = pickle.loads(pickle.dumps(env)) if copy_with == "pickle" else copy.deepcopy(env)
    assert other.unwrapped.world._space_address != env.unwrapped.world._space_address
    held = other.unwrapped.world.positions.copy()
    action = rng.uniform(-1, 1, size=env.action_space.shape)
    env.step(action)
    other.unwrapped.world._sync()
    assert np.array_equal(other.unwrapped.world.positions, held)
    expected = env.step(action)[0]
    other.step(action)
    assert np.array_equal(other.step(action)[0], expected)


def test_chipmunk_layout_is_proved_on_the_running_pymunk():
    """The cpBody offsets the compiled loop uses read back what pymunk's API set on the
    installed pymunk, and the check refuses a layout off by one field for each of them
    (two fields swapped, or an offset 8 or 16 bytes away), naming the field: a pymunk whose
    structs moved would otherwise be misread silently."""
    offsets = chipmunk.LAYOUT
    assert set(offsets) == {"mass", "position", "velocity", "force", "angle", "transform", "velocity bias"}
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
            env = gym.make_vec(env_id, num_envs=3)
            world = env.unwrapped.world
            if through_api:
                world._run_substeps = substeps_through_pymunks_api(world, env.unwrapped.pneumatics.time_constant,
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
            world._run_substeps = substeps_through_pymunks_api(world, env.pneumatics.time_constant, used)
        positions, velocities, pressures = _start(env, 2)
        h = env.scene.time_step / world.substeps_per_step()
        positions[:, env.scene.apex, 1] = env.scene.ground + 1.5 * NODE_RADIUS
        velocities[0, env.scene.apex, 1] = -3 * NODE_RADIUS / h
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
    positions, velocities, pressures = _start(env, 2)
    world.set_state(np.arange(2), positions, velocities, pressures)
    joints = world._limit_joints
    no_load = np.zeros((2, 2))
    world.step(pressures, no_load, env.pneumatics)
    assert joints.counts[0] == 0
    command = pressures.copy()
    command[1] = _inflated_beam(env.pneumatics)
    for _ in range(10):
        world.step(command, no_load, env.pneumatics)
    assert np.max(world.lengths()[1] - world.max_lengths) > -1e-12  # on a taut limit
    truss_1 = {chipmunk.address(joint._constraint) for joint in world._joints[1]}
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
        world.set_state(np.arange(4), *_start(env, 4))
        rng = np.random.default_rng(3)
        joints, left_out = world._limit_joints, 0
        by_address = {chipmunk.address(j._constraint): j
                      for truss in [*world._joints, *world._ground_joints] for j in truss}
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
    world.set_state(np.arange(2), *_start(env, 2))
    apex = world._bodies[0][list(world.free).index(env.scene.apex)]
    world.space.add(pymunk.DampedSpring(world.space.static_body, apex, (apex.position.x + 0.05, apex.position.y),
                                        (0.0, 0.0), 0.0, 20.0, 0.0))
    pressures = _start(env, 2)[2]
    for _ in range(5):
        world.step(pressures, np.zeros((2, 2)), env.pneumatics)
    assert world.positions[0, env.scene.apex, 0] > 1e-3 and abs(world.positions[1, env.scene.apex, 0]) < 1e-12

    def failing(*arguments):  # the loop raising after it pointed the space at its array
        _point_at(arguments[-1].slot, arguments[-1].header)
        raise RuntimeError("inside the loop")

    world = BatchWorld(env.scene, 2)
    world.set_state(np.arange(2), *_start(env, 2))
    world._run_substeps = failing
    with pytest.raises(RuntimeError, match="inside the loop"):
        world.step(pressures, np.zeros((2, 2)), env.pneumatics)
    assert pymunk_state.constraint_array(world.space)[1] == world._limit_joints.own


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
    positions, velocities, pressures = _start(env, 2)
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


@pytest.mark.parametrize("env_id", IDS)
def test_a_failing_truss_is_truncated_alone(env_id):
    """A truss that fails (here: its apex load turns NaN for a step, so that its member
    forces would) is truncated with its reason and restarted; the others continue exactly as in a batch without the
    failure, no NaN leaves the env, and the restarted truss goes on stepping. Two ways
    this failed before: on Single-v0 the NaN velocities reached the static body through
    the guide's groove joint, and from it every truss; on the tower the joints' NaN
    impulses reached the bodies' angles, through which pymunk places a body, so the
    truss could not be restored."""

    kwargs = {"target": "fixed", "load": "none", "stiffness_goal": "none"}
    env = gym.make_vec(env_id, num_envs=3, **kwargs)
    calm = gym.make_vec(env_id, num_envs=3, **kwargs)
    env.reset(seed=0)
    calm.reset(seed=0)
    env.unwrapped._loads[1] = np.nan  # (no load task: nothing draws it anew)
    action = np.full((3, *env.single_action_space.shape), 0.2)
    observation, _, _, truncated, info = env.step(action)
    expected, *_ = calm.step(action)
    assert truncated.tolist() == [False, True, False]
    assert info["numerical_failure"].tolist() == [False, True, False]
    assert "non-finite" in info["failure_reason"][1]
    assert np.array_equal(observation[[0, 2]], expected[[0, 2]])
    assert np.all(np.isfinite(observation))
    for _ in range(5):  # truss 1 restarts (NEXT_STEP) and steps on
        observation, _, _, truncated, info = env.step(action)
        expected, *_ = calm.step(action)
        assert not info["numerical_failure"].any()
        assert np.all(np.isfinite(observation))
        assert np.array_equal(observation[[0, 2]], expected[[0, 2]])


@pytest.mark.parametrize("scene", SCENES)
def test_non_finite_forces_freeze_their_truss_alone(scene):
    """Forces that turn non-finite inside a substep (here: a NaN apex load on truss 1, as
    a model gone non-finite would give) freeze that truss at its step's start instead of entering the shared space,
    where a NaN impulse reaches the static body and every other truss: truss 1 is
    reported, the others move exactly as in a batch without it."""
    env = ApamEnv(scene)
    batch, calm = BatchWorld(env.scene, 3), BatchWorld(env.scene, 3)
    for world in (batch, calm):
        world.set_state(np.arange(3), *_start(env, 3))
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


def test_sb3_adapter_reports_truncation_for_bootstrapping():
    """The SB3 adapter marks a time-limit end as TimeLimit.truncated with the last
    observation, and PPO trains on it under VecMonitor and VecNormalize."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from apam_gym.integrations.sb3 import make_sb3_vec_env

    venv = make_sb3_vec_env("apam_gym/Single-v0", num_envs=4, max_episode_steps=3)
    venv.seed(0)
    first = venv.reset()
    assert first.shape == (4, venv.observation_space.shape[0])
    for _step in range(3):
        observation, _reward, done, infos = venv.step(np.zeros((4, 2)))
    assert done.all()
    assert all(info["TimeLimit.truncated"] for info in infos)
    assert all(info["terminal_observation"].shape == first.shape[1:] for info in infos)
    assert not np.array_equal(infos[0]["terminal_observation"], observation[0])
    model = PPO("MlpPolicy", VecNormalize(VecMonitor(venv)), n_steps=16, batch_size=32, seed=0)
    model.learn(64)
    assert len(model.ep_info_buffer) > 0


def test_sb3_adapter_infos_are_the_vector_envs_per_truss():
    """Each env's info from the SB3 adapter holds that truss's entries of the vector env's
    info (of ``final_info`` where its episode ended in the step), as Python scalars."""
    from apam_gym.integrations.sb3 import make_sb3_vec_env

    venv = make_sb3_vec_env("apam_gym/Triangle-v0", num_envs=5, max_episode_steps=4)
    venv.seed(1)
    venv.reset()
    returned = []
    step = venv.env.step

    def recording_step(actions):
        result = step(actions)
        returned.append(result[4])
        return result

    venv.env.step = recording_step
    rng = np.random.default_rng(0)
    for _ in range(4):
        _, _, done, infos = venv.step(rng.uniform(-1, 1, size=(5, 4)))
        for k in range(5):
            source = returned[-1]["final_info"] if done[k] else returned[-1]
            for key in ("is_success", "apex_error", "apex_stiffness", "numerical_failure"):
                assert infos[k][key] == source[key][k] and type(infos[k][key]) in (bool, float)
    assert done.all()


def test_factory_vec_env_takes_sb3s_vec_env_class_call():
    """SB3's make_vec_env (as rl-baselines3-zoo calls it through default_vec_env_cls) with
    FactoryVecEnv builds one native vector env of the id's trusses, with the kwargs given,
    and reports each episode's return and length as Monitor does."""
    from stable_baselines3.common.env_util import make_vec_env

    from apam_gym.integrations.sb3 import FactoryVecEnv

    venv = make_vec_env("apam_gym/Triangle-v0", n_envs=3, vec_env_cls=FactoryVecEnv,
                        env_kwargs={"load": "none", "stiffness_goal": "none"})
    assert venv.num_envs == 3 and venv.env.num_envs == 3
    assert venv.env.task_config.load == "none"
    venv.reset()
    total = np.zeros(3)
    for _ in range(200):
        _, reward, done, infos = venv.step(np.zeros((3, 4)))
        total += reward
    assert done.all()
    assert [info["episode"]["l"] for info in infos] == [200] * 3
    assert np.allclose([info["episode"]["r"] for info in infos], total, rtol=1e-6)


def test_pressure_rate_command_moves_shift_and_gap():
    """A rate action moves the held command as stated: ``a_0`` both chambers by ``rate`` Pa
    (the gap kept), ``a_1`` the gap by the factor ``exp(gap_rate a_1)`` (the inner chamber
    kept); the command stops at the chamber limits, actions beyond [-1, 1] count as +-1,
    a gap shrunk onto the floor grows again, and bad input raises."""
    from apam_gym.integrations.sb3 import PressureRateCommand

    pneumatics = gym.make("apam_gym/Triangle-v0").unwrapped.pneumatics
    layer = PressureRateCommand(pneumatics, rate=700.0, gap_rate=0.3)
    start = layer.start
    pascals = pneumatics.command_from_action(start)  # p_in 0, p_out 10 kPa: a gap of 10 kPa
    gap = pascals[:, 1] - pascals[:, 0]
    assert np.array_equal(layer.advance(start, np.zeros(4)), start)
    moved = pneumatics.command_from_action(layer.advance(start, np.array([1.0, 0.0, -1.0, 0.5])))
    np.testing.assert_allclose(moved[:, 0] - pascals[:, 0], [700.0, -700.0], atol=1e-9)
    np.testing.assert_allclose(moved[:, 1] - moved[:, 0], gap * np.exp([0.0, 0.15]), rtol=1e-12)
    clipped = pneumatics.command_from_action(layer.advance(start, np.array([0.0, -4.0, 0.0, 0.0])))
    np.testing.assert_allclose(clipped[0], [0.0, gap[0] * np.exp(-0.3)], atol=1e-9)
    command = start
    for _ in range(200):  # 140 kPa down, the gap onto its floor: every chamber on its lower limit
        command = layer.advance(command, -np.ones(4))
    assert np.array_equal(pneumatics.command_from_action(command), np.broadcast_to(pneumatics.lower, (2, 2)))
    command = start
    for _ in range(60):  # the gap onto its 1 Pa floor (10 kPa * exp(-18))
        command = layer.advance(command, np.array([0.0, -1.0, 0.0, 0.0]))
    floor = pneumatics.command_from_action(command)[0]
    assert floor[1] - floor[0] == pytest.approx(1.0, rel=1e-6)
    grown = pneumatics.command_from_action(layer.advance(command, np.array([0.0, 1.0, 0.0, 0.0])))[0]
    assert grown[1] - grown[0] == pytest.approx(np.exp(0.3), rel=1e-6)
    for name, bad in (("rate", 0.0), ("rate", -1.0), ("rate", math.nan), ("gap_rate", 11.0), ("gap_rate", True)):
        with pytest.raises(ValueError, match=rf"{name} must be a number in \(0, "):
            PressureRateCommand(pneumatics, **{"rate": 1.0, "gap_rate": 0.1, name: bad})
    with pytest.raises(ValueError, match="finite"):
        layer.advance(start, np.array([np.nan, 0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match=r"2 n = 4 entries"):
        layer.advance(start, np.zeros(3))


def test_pressure_rate_vec_env_holds_observes_and_restarts_its_commands():
    """``PressureRateVecEnv`` steps the env with the command it holds (the chambers settle
    on it under zero actions), appends it to the observation and to the terminal
    observation (the command of the last step), and restarts an ended episode, and only
    that one, at the starting command. Two envs whose episodes end on different steps,
    random actions throughout, the commands followed by ``PressureRateCommand`` itself."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from apam_gym.integrations.sb3 import PressureRateVecEnv, make_sb3_vec_env

    venv = PressureRateVecEnv(make_sb3_vec_env("apam_gym/Single-v0", num_envs=2, max_episode_steps=30),
                              rate=2000.0, gap_rate=0.5)
    venv.seed(0)
    first = venv.reset()
    inner = venv.venv.observation_space.shape[0]
    assert first.shape == (2, inner + 2)
    np.testing.assert_allclose(first[:, inner:], np.repeat(venv.layer.start[None], 2, axis=0), rtol=1e-6)
    venv.step(np.array([[1.0, 0.0], [0.0, -1.0]]))
    command = venv.commands.copy()
    for _ in range(28):  # 0.56 s = 11 time constants of the chambers: exp(-11) of the step
        observation, _, done, _ = venv.step(np.zeros((2, 2)))
    assert not done.any()
    pressures = observation[:, 6:8]  # the observation's chamber rows (the env's docstring), in action units
    np.testing.assert_allclose(pressures, command, atol=1e-4)

    lengths = (5, 8)
    venv = PressureRateVecEnv(DummyVecEnv([lambda n=n: gym.make("apam_gym/Single-v0", max_episode_steps=n)
                                           for n in lengths]), rate=1500.0, gap_rate=0.4)
    venv.seed(1)
    observation = venv.reset()
    rng = np.random.default_rng(0)
    expected = np.repeat(venv.layer.start[None], 2, axis=0)
    ends = np.zeros(2, dtype=int)
    for step in range(1, 18):
        actions = rng.uniform(-1.0, 1.0, size=(2, 2))
        expected = venv.layer.advance(expected, actions)
        observation, _, done, infos = venv.step(actions)
        for k in range(2):
            if done[k]:
                ends[k] += 1
                assert step % lengths[k] == 0
                np.testing.assert_allclose(infos[k]["terminal_observation"][inner:], expected[k], rtol=1e-6)
                expected[k] = venv.layer.start
            np.testing.assert_allclose(observation[k, inner:], expected[k], rtol=1e-6)
    assert ends.tolist() == [3, 2]
