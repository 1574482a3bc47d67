"""The speed bench's floor is the env's truss in bare pymunk (python -m apam_gym.reports.bench speed).

Timings themselves are not tested (they are the bench's output); what is tested is that the
floor measures the same truss: the same bodies, joints and contact shapes as the env's
world, stepped at the substeps it is told; and that pymunk's least (``rigid_space``) is the
batch's bodies and its always-acting joints alone, stepped as pymunk's own step.
"""

from __future__ import annotations

from dataclasses import replace

import gymnasium as gym
import numpy as np
import pymunk
import pytest

import apam_gym
from apam_gym.reports.speed import (
    _bare_space,
    format_breakdown_table,
    format_single_env_table,
    grounded_trusses,
    rigid_space,
    single_env_row,
    vector_step_breakdown,
)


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
    # the world's joints and shapes, and a built-in spring per APAM (where the engine
    # applies its member forces as body forces)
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
    assert row.reset_us > 0
    table = format_single_env_table([row])
    assert "apam_gym/Single-v0" in table and table.count("\n") == 2


def test_breakdown_leaves_the_batch_as_it_was():
    """The breakdown re-runs the member forces after each step: on copies, so the batch's
    trajectory is bit for bit that of a batch never asked (a write into the batch's own
    damping history or positions would change the next step)."""
    from apam_gym.integrations.sb3 import make_sb3_vec_env
    from apam_gym.reports.speed import _member_forces_seconds

    def trajectory(asked: bool) -> list[np.ndarray]:
        venv = make_sb3_vec_env("apam_gym/Triangle-v0", num_envs=3)
        venv.seed(4)
        observations = [venv.reset()]
        rng = np.random.default_rng(0)
        for _ in range(12):
            observations.append(venv.step(rng.uniform(-1, 1, (3, 4)).astype(np.float32))[0])
            if asked:
                _member_forces_seconds(venv.env.world, venv.env.world.substeps_per_step(), repeats=2)
        return observations

    for plain, asked in zip(trajectory(False), trajectory(True), strict=True):
        np.testing.assert_array_equal(plain, asked)


def test_breakdown_measures_every_part_and_prints_no_negative_difference():
    row = vector_step_breakdown("apam_gym/Tower-v0", num_envs=2, steps=10)
    # each timer ran and read a finite time; how the parts compare is the bench's to print
    # (timings move 2x to 4x with the machine's phase: an order between two of them is not
    # a fact a test can hold)
    parts = (row.member_forces_us, row.loop_us, row.step_us, row.statics_us, row.pymunk_us)
    assert all(np.isfinite(part) and part > 0 for part in parts)
    assert np.isfinite(row.rigid_space_steps_per_second) and row.rigid_space_steps_per_second > 0
    table = format_breakdown_table([row])
    assert "apam_gym/Tower-v0" in table and table.count("\n") == 2
    # a re-run of the forces that came out longer than the loop (noise, where pymunk's
    # part is small) prints no negative part or ceiling
    noisy = replace(row, member_forces_us=row.loop_us + 1.0)
    cells = format_breakdown_table([noisy]).splitlines()[2].split(" | ")
    assert cells[6] == "-" and cells[9] == "-" and not any(cell.startswith("-") and cell != "-" for cell in cells)


@pytest.mark.parametrize("name", ["tower", "single", "triangle"])
def test_rigid_space_is_the_batchs_bodies_and_its_always_acting_joints(name):
    """The tower's space holds its free nodes' bodies and its rigid chord's pin joint per
    truss, the single's its mass alone (its guide is the loop's where nothing else acts
    at it), the triangle's its apex alone: no member, limit, ground joint, guide or
    shape. The bodies are the batch's (mass, position, velocity), the joints join the
    copies of the batch's bodies at the batch's anchors and length; and the compiled
    steps the bench times are pymunk's own ``space.step``, bit for bit (a wrong substep
    length, or steps not taken, differ)."""
    from apam_gym.envs.apam_env import ApamEnv
    from apam_gym.reports.speed import _space_steps, chipmunk
    from apam_gym.sim.batch_world import BatchWorld

    world = BatchWorld(ApamEnv(name).scene, 3)
    rng = np.random.default_rng(1)
    for body in world.space.bodies:  # a state of its own
        body.velocity = tuple(rng.uniform(-0.5, 0.5, 2))
    space = rigid_space(world)
    originals = list(world.space.bodies)
    assert not space.shapes and space.iterations == world.space.iterations
    assert space.gravity == world.space.gravity
    assert [(b.mass, b.position, b.velocity) for b in space.bodies] == [
        (b.mass, b.position, b.velocity) for b in originals]
    copy_of = {id(original): copy for original, copy in zip(originals, space.bodies, strict=True)}
    copy_of[id(world.space.static_body)] = space.static_body
    expected = {"tower": ["PinJoint"] * 3, "single": [], "triangle": []}[name]
    assert [type(joint).__name__ for joint in space.constraints] == expected
    batch_joints = [joint for joint in world.space.constraints if isinstance(joint, pymunk.PinJoint)]
    for joint, original in zip(space.constraints, batch_joints, strict=True):
        assert (joint.a, joint.b) == (copy_of[id(original.a)], copy_of[id(original.b)])
        assert joint.anchor_b == original.anchor_b and joint.error_bias == original.error_bias
        assert joint.anchor_a == original.anchor_a and joint.distance == original.distance
    twin = rigid_space(world)
    h = world.scene.time_step / world.substeps_per_step()
    _space_steps(chipmunk.space_step_address(), chipmunk.address(space._space), 7, h)
    for _ in range(7):
        twin.step(h)
    assert [(b.position, b.velocity) for b in space.bodies] == [(b.position, b.velocity) for b in twin.bodies]
    assert next(iter(space.bodies)).position != originals[0].position  # (it moved)


def test_grounded_trusses_counts_the_trusses_on_their_ground():
    """Of three triangles, the two whose apexes collapse onto the table (full vacuum
    inside, nothing outside: the accuracy bench's collapse) count, the one left standing
    at its start pressures does not, nor does an apex placed 0.5 mm above the table, but
    one 0.1 mm above it does; a scene without a ground has none."""
    from apam_gym.envs.apam_env import ApamEnv, start_pressures
    from apam_gym.sim.batch_world import BatchWorld

    env = ApamEnv("triangle")
    world = BatchWorld(env.scene, 3)
    start = np.repeat(start_pressures(env.pneumatics)[None], 3, axis=0)
    positions = np.repeat(world.start_positions[None], 3, axis=0)
    world.set_state(np.arange(3), positions, np.zeros_like(positions), start)
    command = start.copy()
    command[1:, :, 0], command[1:, :, 1] = env.pneumatics.lower[:, 0], 0.0
    for _ in range(30):
        world.step(command, np.zeros((3, 2)), env.pneumatics)
    assert world.positions[0, env.scene.apex, 1] > 0.05  # standing
    assert grounded_trusses(world) == 2
    # the statics' criterion: within CONTACT_FRACTION of the stroke (0.13 mm) of the ground
    for height, count in ((0.5e-3, 2), (0.1e-3, 3)):
        placed = world.positions[:1].copy()
        placed[0, env.scene.apex, 1] = env.scene.ground + height
        world.set_state(np.array([0]), placed, np.zeros_like(placed), start[:1])
        assert grounded_trusses(world) == count, height
    assert grounded_trusses(BatchWorld(ApamEnv("single").scene, 2)) == 0


def test_randomization_cost_times_both_envs_of_every_row():
    import math

    """Every timing of the randomisation table is finite and positive, the plain and the
    randomised env each timed (the ratios the table prints are theirs)."""
    from apam_gym.reports.randomization_cost import RANDOMIZATIONS, format_randomization_table, randomization_row

    rows = [randomization_row("apam_gym/Triangle-v0", name, steps=20, repeats=1) for name in RANDOMIZATIONS]
    for row in rows:
        for pair in (row.reset_us, row.step_us, row.vector_steps_per_second):
            assert all(math.isfinite(value) and value > 0 for value in pair)
    table = format_randomization_table(rows).splitlines()
    assert len(table) == 2 + len(RANDOMIZATIONS) and all(name in "".join(table) for name in RANDOMIZATIONS)


def test_process_row_times_its_processes_and_leaves_none_behind():
    """The threads bench's ceiling (``process_row``): every round's rates come back from
    the spawned workers (finite, positive; their size is the bench's output, not a test's:
    a 3-step round on a loaded machine read 5.4x), the workers are gone after it, and
    fewer than two processes are refused."""
    import math
    import multiprocessing

    from apam_gym.reports.threads import format_process_table, process_row

    row = process_row("apam_gym/Single-v0", num_envs=2, processes=2, steps=3, rounds=2)
    assert (row.env_id, row.num_envs, row.processes) == ("apam_gym/Single-v0", 2, 2)
    assert math.isfinite(row.steps_per_second) and row.steps_per_second > 0
    assert math.isfinite(row.speedup) and row.speedup > 0
    assert not multiprocessing.active_children()
    assert "| `apam_gym/Single-v0` | 2 | 2 |" in format_process_table([row])
    with pytest.raises(ValueError, match="processes must be at least 2"):
        process_row("apam_gym/Single-v0", num_envs=2, processes=1)
