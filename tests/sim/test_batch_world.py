"""The batched world (apam_gym/sim/batch_world.py): its trusses alike wherever they sit,
its apex stiffness, lengths and tensions against independent computations, and the
frequency bound its default substeps come from."""

from __future__ import annotations

import numpy as np
import pytest

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.envs.apam_env import ApamEnv
from apam_gym.model.member_model import TAUT_MARGIN
from apam_gym.sim.batch_world import BatchWorld
from apam_gym.sim.single_truss import BatchedWorld
from apam_gym.sim.stability import scene_omega_bound
from tests.sim.statics_reference import reference_apex_stiffness
from tests.sim.support import SCENES, start_state


@pytest.mark.parametrize("scene", SCENES)
def test_every_truss_of_a_batch_follows_the_same_trajectory(scene):
    """Trusses of a batch given the same start, commands and loads (random, limits and
    ground in play) follow the same trajectory, though they sit elsewhere in the space,
    so that their coordinates round differently: to 1e-6 m (measured 1e-7 m at worst, the
    tripod's; 1e-14 m on the others). A truss reading another's bodies, forces or joints
    (a body order or a joint table off by one) differs by the motion itself, centimetres."""
    env = ApamEnv(scene, substeps=100)
    count = 3
    batch = BatchWorld(env.scene, count)
    batch.set_state(np.arange(count), *start_state(env, count))
    rng = np.random.default_rng(3)
    moved = 0.0
    for _ in range(100):
        command = env.pneumatics.command_from_action(rng.uniform(-1, 1, size=2 * env.pneumatics.n))
        load = rng.uniform(-2.0, 2.0, size=2)
        _, reasons = batch.step(np.repeat(command[None], count, axis=0), np.repeat(load[None], count, axis=0),
                                env.pneumatics)
        assert reasons == [None] * count
        assert np.max(np.abs(batch.positions - batch.positions[0])) <= 1e-6
        moved = max(moved, float(np.max(np.abs(batch.positions[0] - batch.start_positions))))
    assert moved > 1e-2  # (the trajectory went somewhere)


@pytest.mark.parametrize("scene", SCENES)
def test_batched_apex_stiffness_is_the_references(scene):
    """The batched apex stiffness (one compiled pass over the trusses, its own linear
    algebra) equals an independent computation in numpy and scipy
    (tests/sim/statics_reference.py, World's statics before the kernel served both) truss by truss, in random
    states under random loads and directions, half the trusses driven bang-bang (onto
    their limits, and the single's APAM to zero axial stiffness: a mechanism, whose
    singular system the compiled code solves in the reference's null-space form): to 1e-9
    relative (measured 2.2e-11 on the single, 4e-13 on the triangle, 5e-13 on the tripod,
    1.0e-10 on the tower, at an apex stiffness of 2.4e7 N/m, where the system is nearly
    singular: a state the tower reached once the batch's ground became joints, which moved
    its trajectory in the last bits; 5e-11 before; a wrong term differs by more than
    1e-3), exactly inf where the reference says so, and 0 to 1e-12 N/m where it finds a
    mechanism (single: 158 inf and 12 mechanisms of 480 states; triangle 40 inf, tripod
    217, tower none; one mechanism's mass, 2e-21 m off its guide's line, read -1.6e-53 N/m,
    where a wrong term is off by more than 1e-3 of the 10 to 1e4 N/m of the others)."""
    env = ApamEnv(scene)
    count = 16
    batch = BatchWorld(env.scene, count)
    statics_world = BatchedWorld(env.scene, tables=batch.tables)  # the truss, for the numpy reference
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
def test_batched_world_answers_about_its_state_as_independent_computations(scene):
    """The single env's world (``BatchedWorld``, the batch's compiled queries) answers
    about its state, after random steps under a random load, as computations from the
    state itself do: lengths as the node distances (numpy's norm; 1e-15 m), tensions and
    stiffnesses as the model's (``MemberModel.tension_and_stiffness``, the table the
    compiled code reads, in Python; 1e-12 relative to the member's scale), the apex
    stiffness as the numpy reference (tests/sim/statics_reference.py; 1e-9 relative).
    Setting ``pressures`` sets what it steps from."""
    env = ApamEnv(scene)
    world = env.world
    rng = np.random.default_rng(4)
    for _ in range(10):
        world.external_force = rng.uniform(-2.0, 2.0, size=2)
        world.step(env.pneumatics.command_from_action(rng.uniform(-1, 1, size=2 * env.pneumatics.n)),
                   env.pneumatics)
    positions, pressures = world.positions(), world.pressures.copy()
    a, b = world.members[:, 0], world.members[:, 1]
    lengths = np.linalg.norm(positions[b] - positions[a], axis=1)
    np.testing.assert_allclose(world.lengths(), lengths, rtol=0, atol=1e-15)
    tensions, stiffnesses = world.tensions_and_stiffnesses()
    for model, L, (p_in, p_out), tension, stiffness in zip(world.member_models, world.lengths(), pressures,
                                                           tensions, stiffnesses, strict=True):
        expected_tension, expected_stiffness = model.tension_and_stiffness(float(L), float(p_in), float(p_out))
        assert abs(tension - expected_tension) <= 1e-12 * max(abs(expected_tension), 1.0)
        assert abs(stiffness - expected_stiffness) <= 1e-12 * max(abs(expected_stiffness), 1.0)
    for angle in rng.uniform(0, 2 * np.pi, 4):
        direction = np.array([np.cos(angle), np.sin(angle)])
        mine = world.apex_stiffness(direction)
        expected = reference_apex_stiffness(world, positions, pressures, world.external_force, direction)
        assert mine == expected if np.isinf(expected) else abs(mine - expected) <= 1e-9 * abs(expected)
    world.pressures = env.pneumatics.lower.copy()
    assert np.array_equal(world.batch.pressures[0], env.pneumatics.lower)


@pytest.mark.parametrize("rigid", [1, 2])
def test_rigid_tensions_hold_the_rigid_members_at_their_lengths(rigid):
    """``substep_kernels._rigid_tensions`` against node accelerations summed by hand: the
    tower's members at random tensions, its nodes moving and pulled by random external
    accelerations; with the rigid members' tensions the kernel returns, each rigid
    member's length has zero second derivative (``u . (a_b - a_a) + |v_perp|^2 / L``, to
    1e-9 of the largest acceleration), and the members' elongation accelerations the kernel
    leaves are those of the summed node accelerations. A tension without its centripetal
    part (|v_perp|^2 / L, 0.02 m/s^2 here against accelerations up to 40) fails both. With
    two rigid members (the tower's lower diagonal made rigid too) their tensions are one
    linear system."""
    import dataclasses

    from apam_gym.scene import RigidMember
    from apam_gym.sim.substep_kernels import _rigid_tensions
    from apam_gym.sim.truss import kernel_tables, truss_tables

    scene = ApamEnv("tower").scene
    if rigid == 2:
        diagonal = scene.apams[2]
        scene = dataclasses.replace(scene, apams=scene.apams[:2] + scene.apams[3:],
                                    rigid_members=(*scene.rigid_members, RigidMember(diagonal.nodes)))
    tables = truss_tables(scene)
    assert len(tables.rigid) == rigid
    rng = np.random.default_rng(3)
    members = tables.members
    X = np.array([node.position for node in tables.scene.nodes]) + rng.normal(0, 0.005, (len(tables.masses), 2))
    fixed = tables.inverse_masses == 0
    X[fixed] = [node.position for node, f in zip(tables.scene.nodes, fixed, strict=True) if f]
    V = np.where(fixed[:, None], 0.0, rng.normal(0, 0.3, X.shape))
    external = np.where(fixed[:, None], 0.0, rng.normal(0, 10.0, X.shape))
    T = rng.normal(0, 2.0, len(members))
    d = X[members[:, 1]] - X[members[:, 0]]
    u = d / np.linalg.norm(d, axis=1)[:, None]
    w = tables.inverse_masses
    free = [sum(e * (external[q] @ u[i]) for q, e in ((members[i, 1], 1), (members[i, 0], -1)))
            for i in range(len(members))]  # the members' elongation accelerations from external alone
    accelerations = np.array(free, dtype=float)
    for i in range(len(members)):  # and from the members' tensions
        for j in range(len(members)):
            for q, e in ((members[i, 1], 1), (members[i, 0], -1)):
                for q2, e2 in ((members[j, 1], 1), (members[j, 0], -1)):
                    if q == q2:
                        accelerations[i] -= e * e2 * w[q] * (u[i] @ u[j]) * T[j]
    c = kernel_tables(tables)
    work = np.zeros((4 + rigid, rigid))
    _rigid_tensions(X, V, external, T, c.rigid_a, c.rigid_b, u[:, 0].copy(), u[:, 1].copy(), c.rigid_pair_r,
                    c.rigid_pair_i, c.rigid_pair_weight, c.rigid_weights, work, accelerations)
    # the node accelerations by hand: external, every member's tension and the rigid
    # members', the kernel's (work[3])
    node_force = np.zeros_like(X)
    for i, (p, q) in enumerate(members):
        node_force[p] += T[i] * u[i]
        node_force[q] -= T[i] * u[i]
    directions = []
    for s, (a, b) in enumerate(tables.rigid.tolist()):
        direction = (X[b] - X[a]) / np.linalg.norm(X[b] - X[a])
        directions.append(direction)
        node_force[a] += work[3, s] * direction
        node_force[b] -= work[3, s] * direction
    A = external + w[:, None] * node_force
    for (a, b), direction in zip(tables.rigid.tolist(), directions, strict=True):
        relative = V[b] - V[a]
        across = relative - (relative @ direction) * direction
        centripetal = across @ across / np.linalg.norm(X[b] - X[a])
        second = direction @ (A[b] - A[a]) + centripetal
        assert abs(second) < 1e-9 * np.abs(A).max(), (second, centripetal)
    expected = np.array([u[i] @ (A[q] - A[p]) for i, (p, q) in enumerate(members)])
    np.testing.assert_allclose(accelerations, expected, rtol=1e-10, atol=1e-10 * np.abs(A).max())
