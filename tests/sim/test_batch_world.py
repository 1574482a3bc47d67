"""The batched world (apam_gym/sim/batch_world.py) against the World's physics: the same
equations by the same scheme, the same apex stiffness, lengths and answers about a state,
and the frequency bound its default substeps come from."""

from __future__ import annotations

import numpy as np
import pytest

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.envs.apam_env import ApamEnv
from apam_gym.sim.batch_world import BatchWorld
from apam_gym.sim.stability import scene_omega_bound
from apam_gym.sim.world import TAUT_MARGIN, World
from tests.sim.statics_reference import reference_apex_stiffness
from tests.sim.support import SCENES, start_state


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
    batch.set_state(np.arange(count), *start_state(env, count))
    world = World(env.scene)
    positions, velocities, pressures = start_state(env, 1)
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
    algebra) equals an independent computation in numpy and scipy
    (tests/sim/statics_reference.py, World's statics before the kernel served both) truss by truss, in random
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
    statics_world = World(env.scene, tables=batch.tables)  # the truss, for the numpy reference
    batch.set_state(np.arange(count), *start_state(env, count))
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
            expected = reference_apex_stiffness(statics_world, batch.positions[k], batch.pressures[k],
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
    masses = np.repeat(batch.tables.masses[free], 2)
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

    from apam_gym.sim import stability
    base = ApamEnv("triangle").scene
    expected = BatchWorld(base, 1).substeps_per_step()
    computed = []

    def counted(scene, *arguments):
        computed.append(scene)
        return scene_omega_bound(scene, *arguments)

    monkeypatch.setattr(stability, "scene_omega_bound", counted)
    kept = stability._DEFAULT_SUBSTEPS_KEPT
    scenes = [dataclasses.replace(base, description=f"copy {i}") for i in range(kept + 5)]
    for scene in scenes:
        assert BatchWorld(scene, 1).substeps_per_step() == expected
        assert BatchWorld(scenes[0], 1).substeps_per_step() == expected  # in use throughout
        assert len(stability._DEFAULT_SUBSTEPS) <= kept
    assert computed == scenes  # each once: the table was read, and scenes[0] stayed in it
    assert (scenes[1], TAUT_MARGIN) not in stability._DEFAULT_SUBSTEPS  # (BatchWorld's default margin)
    assert BatchWorld(scenes[1], 1).substeps_per_step() == expected
    assert computed[-1] == scenes[1]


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
