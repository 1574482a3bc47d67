"""Feasibility of the default task (apam_gym/task/feasibility.py, ``bench feasibility``).

The registered ids' stiffness goal ranges against the apex stiffness the chamber limits
allow over the target disk for every load the task draws; and the pieces of the chain
against independent computations: inverse kinematics against distances, inverse statics
against a force balance summed here member by member, the member stiffness interval
against ``Apam.pressures_for`` and ``Apam.tension_and_stiffness`` at the chamber limits,
the apex stiffness against ``statics.apex_stiffness``, and a settled simulation at the
pressures the chain gives: the robot is where the inverse kinematics put it, with the
apex stiffness the chain predicts.
"""

from __future__ import annotations

import math
from functools import cache

import gymnasium as gym
import numpy as np
import pytest
from scipy.optimize import brentq

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.model.actuator import Apam
from apam_gym.model.member_model import member_model
from apam_gym.model.pneumatics import material_limits
from apam_gym.model.statics import apex_stiffness
from apam_gym.reports.bench import feasibility_rows
from apam_gym.scene import load_scene
from apam_gym.task.feasibility import (
    Truss,
    achievable_apex_stiffness,
    apex_stiffness_interval,
    configuration,
    inverse_kinematics,
    inverse_statics,
    stiffness_interval,
    tension_coefficients,
    tension_interval,
)
from apam_gym.task.tracking import stiffness_direction

NAMES = ("Single", "Triangle", "Tripod", "Tower")
SCENES = ("single", "triangle", "tripod", "tower")
# The documented default task (README's table of ids): goal ranges (N/m) and load bound.
GOAL_RANGES = {"Single": (30.0, 300.0), "Triangle": (120.0, 260.0), "Tripod": (100.0, 500.0),
               "Tower": (8.0, 30.0)}
LOAD_RANDOM_MAX = 3.0
TARGET_RADIUS = 0.02
LDPE = material_limits("ldpe")
PAPER = Apam(radius=0.0254, membrane_length=0.0381, cells=4)


@cache
def _rows():
    return {row.env_id: row for row in feasibility_rows()}


@cache
def _truss(scene_name: str, exact: bool = False) -> Truss:
    scene = load_scene(scene_name)
    models = scene.apam_models if exact else [member_model(a) for a in scene.apam_models]
    return Truss.from_scene(scene, models)


# -- the defaults ----------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_default_goal_range_is_strictly_inside_what_the_limits_allow_on_the_grid(name):
    """The command's grid (targets over the disk with its boundary, loads from zero to
    the bound with the directions of worst case): every point feasible, and the id's
    goal range strictly between the largest lower end and the smallest upper end; the
    APAMs stay inside their length limits, below the member model's taut_length (where
    it is the exact model), over the disk."""
    env = gym.make(f"apam_gym/{name}-v0").unwrapped
    config = env.task_config
    assert config.stiffness_goal_range == GOAL_RANGES[name]
    assert config.load_random_max == LOAD_RANDOM_MAX and config.target_radius == TARGET_RADIUS
    row = _rows()[f"apam_gym/{name}-v0"]
    grid = row.grid
    assert grid.feasible, grid.reasons
    low, high = GOAL_RANGES[name]
    assert grid.worst_low < low <= high < grid.worst_high
    assert row.inside
    finite = ~grid.held
    assert np.all(grid.low[finite] <= grid.high[finite])
    assert np.all(grid.low[finite] >= 0)
    # the grid covers the disk, its centre and boundary, and the load bound's extremes
    start = np.array(env.scene.nodes[env.scene.apex].position)
    distance = np.hypot(*(grid.targets - start).T)
    assert np.min(distance) == 0.0 and np.max(distance) == pytest.approx(TARGET_RADIUS, rel=1e-12)
    assert np.sum(np.isclose(distance, TARGET_RADIUS, rtol=1e-12)) >= 16
    magnitude = np.hypot(*grid.loads.T)
    assert np.min(magnitude) == 0.0 and np.max(magnitude) == pytest.approx(LOAD_RANDOM_MAX, rel=1e-12)
    assert len(grid.loads) > 1 + 2 * 24  # the refined worst-case directions are in it
    taut = np.array([m.taut_length for m in env.model.members])
    assert np.all(grid.length_range[:, 0] >= row.min_lengths)
    assert np.all(grid.length_range[:, 1] < taut)
    # only the single's guide holds a direction, and only a load exactly across it
    held_loads = grid.loads[np.any(grid.held, axis=0)]
    if name == "Single":
        assert len(held_loads) > 0 and np.all(np.abs(held_loads[:, 1]) < 1e-12 * LOAD_RANDOM_MAX)
    else:
        assert len(held_loads) == 0


@pytest.mark.parametrize("name", NAMES)
def test_targets_and_loads_drawn_by_the_task_itself_are_feasible(name):
    """Monte Carlo over the task's own sampler (Task.reset and Task.load, 60 episodes,
    a target and a load each): every draw feasible, and the goal range inside its range.
    A check of the grid's claim with points it does not contain."""
    env = gym.make(f"apam_gym/{name}-v0").unwrapped
    truss = Truss.from_scene(env.scene, env.model.members)
    task = env.task  # the env's own sampler (targets on the guide for Single)
    rng = np.random.default_rng(7)
    start = np.array(env.scene.nodes[env.scene.apex].position)
    low, high = GOAL_RANGES[name]
    for _ in range(60):
        task.reset(rng, start)
        target, load = task.target(0), task.load(0)
        assert np.hypot(*load) <= LOAD_RANDOM_MAX
        found = achievable_apex_stiffness(truss, target, load,
                                          task.stiffness_direction(load))
        assert found.feasible, found.reason
        assert found.low < low and high < found.high


def test_member_model_and_exact_model_give_the_same_feasibility():
    """The env's MemberModel (tabulated) against the exact Apam on every scene: the upper
    ends agree to 1e-8 relative (measured 4e-11: the lengths stay below taut_length, where
    the two differ only by the table's error, 1.3e-9 on V''), the lower ends (here at the
    edge of stability, near 0) to 1e-6 N/m (measured 1e-13 N/m)."""
    rng = np.random.default_rng(3)
    for scene_name in SCENES:
        simulated, exact = _truss(scene_name), _truss(scene_name, exact=True)
        start = simulated.start[simulated.scene.apex]
        for _ in range(5):
            target = start + rng.uniform(-0.014, 0.014, 2)
            load = rng.uniform(-2.0, 2.0, 2)
            e = stiffness_direction(load, (0.0, -1.0))
            a = achievable_apex_stiffness(simulated, target, load, e)
            b = achievable_apex_stiffness(exact, target, load, e)
            assert a.feasible and b.feasible
            assert a.high == pytest.approx(b.high, rel=1e-8)
            assert a.low == pytest.approx(b.low, rel=1e-8, abs=1e-6)


# -- inverse kinematics and statics ------------------------------------------------------


@pytest.mark.parametrize("scene_name", SCENES)
def test_inverse_kinematics_puts_the_apex_on_the_target(scene_name):
    truss = _truss(scene_name)
    scene = truss.scene
    start = truss.start
    target = start[scene.apex] + np.array([0.011, -0.007])
    positions = inverse_kinematics(truss, target)
    others = [i for i in range(len(scene.nodes)) if i != scene.apex]
    np.testing.assert_array_equal(positions[others], start[others])
    if scene.nodes[scene.apex].guide is None:
        np.testing.assert_array_equal(positions[scene.apex], target)
    else:  # on its vertical guide, at the target's height
        np.testing.assert_allclose(positions[scene.apex], [start[scene.apex][0], target[1]], atol=1e-17)
    config = configuration(truss, positions)
    for (a, b), length in zip(truss.apam_nodes, config.lengths, strict=True):
        assert length == pytest.approx(math.dist(positions[a], positions[b]), rel=1e-15)


def _net_forces(positions, members, tensions):
    """Force (N, 2) on every node from members pulling their end nodes together."""
    force = np.zeros_like(positions)
    for (a, b), tension in zip(members, tensions, strict=True):
        toward_b = (positions[b] - positions[a]) / math.dist(positions[a], positions[b])
        force[a] += tension * toward_b
        force[b] -= tension * toward_b
    return force


@pytest.mark.parametrize("scene_name", SCENES)
def test_inverse_statics_balances_gravity_and_the_load(scene_name):
    """Summed here member by member: tensions plus weights plus the load are zero at every
    free node (along the guide for a guided one), to 1e-12 of the largest force; the
    self-stresses need no external force (the tripod has one, the others none)."""
    truss = _truss(scene_name)
    scene = truss.scene
    members = np.vstack([truss.apam_nodes, truss.rigid_nodes])
    masses = np.array([node.mass for node in scene.nodes])
    rng = np.random.default_rng(11)
    for _ in range(4):
        target = truss.start[scene.apex] + rng.uniform(-0.015, 0.015, 2)
        load = rng.uniform(-3.0, 3.0, 2)
        positions = inverse_kinematics(truss, target)
        statics = inverse_statics(truss, positions, load)
        tensions = np.concatenate([statics.tensions, statics.rigid_tensions])
        external = masses[:, None] * np.array(scene.gravity)
        external[scene.apex] += load
        net = _net_forces(positions, members, tensions) + external
        scale = np.max(np.abs(external))
        for node in scene.free_nodes:
            guide = scene.nodes[node].guide
            residual = net[node] if guide is None else [np.dot(net[node], guide)]
            np.testing.assert_allclose(residual, 0.0, atol=1e-12 * scale)
        assert len(statics.self_stress) == (1 if scene_name == "tripod" else 0)
        for stress in statics.self_stress:
            net = _net_forces(positions, members, stress)
            assert np.max(np.abs(net[list(scene.free_nodes)])) < 1e-12
            assert np.max(np.abs(stress)) > 0.1


# -- member stiffness interval -----------------------------------------------------------


LENGTHS = (0.021, 0.05, 0.08, 0.097, 0.11, 0.13, 0.145)  # both regimes (contact below 97.0 mm)
TENSIONS = (-40.0, -8.0, -1.0, 0.0, 1.0, 8.0, 60.0, 200.0)


def _inside(p_in: float, p_out: float, tolerance: float) -> bool:
    return (LDPE.inner_min - tolerance <= p_in <= LDPE.inner_max + tolerance
            and -tolerance <= p_out <= LDPE.outer_max + tolerance)


def test_stiffness_interval_ends_are_the_limits_of_pressures_for():
    """At each (L, T): pressures_for(L, T, k) (the exact inverse) is within the chamber
    limits at k_min and k_max (to 1e-9 Pa; measured 1.5e-11) and leaves them 1e-6
    relative beyond either end (below k_min only where k_min > 0); tension_and_stiffness
    gives back (T, k) there (1e-12; measured 2e-14), and the interval's own pressures are
    pressures_for's. Where there is no interval, no stiffness on a wide grid is within
    the limits. Catches a wrong sign of V', a limit dropped, the box's sides swapped."""
    some, none = 0, 0
    for L in LENGTHS:
        for T in TENSIONS:
            interval = stiffness_interval(PAPER, L, T, LDPE.lower, LDPE.upper)
            if interval is None:
                none += 1
                for k in np.concatenate([[0.0], np.geomspace(1e-3, 1e5, 200)]):
                    assert not _inside(*PAPER.pressures_for(L, T, k), tolerance=1e-9), (L, T, k)
                continue
            some += 1
            assert 0 <= interval.k_min <= interval.k_max
            for k in (interval.k_min, interval.k_max, 0.5 * (interval.k_min + interval.k_max)):
                p_in, p_out = PAPER.pressures_for(L, T, k)
                assert _inside(p_in, p_out, tolerance=1e-9), (L, T, k, p_in, p_out)
                np.testing.assert_allclose(interval.pressures(k), (p_in, p_out), rtol=0, atol=1e-9)
                tension, stiffness = PAPER.tension_and_stiffness(
                    L, max(p_in, LDPE.inner_min), max(p_out, 0.0))
                assert tension == pytest.approx(T, rel=1e-12, abs=1e-12)
                assert stiffness == pytest.approx(k, rel=1e-12, abs=1e-9)
            assert not _inside(*PAPER.pressures_for(L, T, interval.k_max * (1 + 1e-6) + 1e-9), 1e-9)
            if interval.k_min > 0:
                assert not _inside(*PAPER.pressures_for(L, T, interval.k_min * (1 - 1e-6)), 1e-9)
            with pytest.raises(ValueError, match="stiffness must be in"):
                interval.pressures(interval.k_max * 1.01 + 1.0)
    assert some > 30 and none > 3  # both cases were exercised


def test_tension_interval_is_the_range_over_the_pressure_box():
    """Against a dense sample of the box (p_out >= p_in, with the box's corners and its
    crossings of the diagonal): no sampled tension outside the interval (1e-9 N), and
    both ends reached (the sample holds every vertex)."""
    p_in = np.concatenate([np.linspace(LDPE.inner_min, LDPE.inner_max, 301), [0.0, LDPE.outer_max]])
    p_out = np.linspace(0.0, LDPE.outer_max, 201)
    P_in, P_out = np.meshgrid(p_in, p_out)
    keep = P_out >= P_in
    for L in LENGTHS:
        low, high = tension_interval(PAPER, L, LDPE.lower, LDPE.upper)
        sampled = PAPER.tension(L, P_in[keep], P_out[keep])
        assert np.min(sampled) >= low - 1e-9 and np.max(sampled) <= high + 1e-9
        assert np.min(sampled) == pytest.approx(low, abs=1e-9)
        assert np.max(sampled) == pytest.approx(high, abs=1e-9)


def test_tension_coefficients_are_the_models_linear_law():
    """T = -p_in A + g V', k = g V'' with g = min(p_in - p_out, 0), at random pressures,
    against tension_and_stiffness of the exact model (1e-12) and of the member model
    (agreeing with the exact one to 1e-8 below taut_length: the table's error)."""
    rng = np.random.default_rng(5)
    model = member_model(PAPER)
    for L in LENGTHS:
        A, slope, curvature = tension_coefficients(PAPER, L)
        assert A == pytest.approx(PAPER.area, rel=1e-12)
        assert slope == pytest.approx(PAPER.d_outer_volume(L), rel=1e-12)
        assert curvature == pytest.approx(PAPER.d2_outer_volume(L), rel=1e-12)
        np.testing.assert_allclose(tension_coefficients(model, L), (A, slope, curvature), rtol=1e-8)
        for p_in, p_out in rng.uniform([LDPE.inner_min, 0.0], [LDPE.inner_max, LDPE.outer_max], (5, 2)):
            g = min(p_in - p_out, 0.0)
            tension, stiffness = PAPER.tension_and_stiffness(L, p_in, p_out)
            assert tension == pytest.approx(-p_in * A + g * slope, rel=1e-12, abs=1e-12)
            assert stiffness == pytest.approx(g * curvature, rel=1e-12, abs=1e-12)


# -- apex stiffness ----------------------------------------------------------------------


def _segment(truss, target, load):
    """The chain at (target, load): the stiffness direction, the achievable range found,
    its configuration and tensions, the members' k_min and k_max, and the apex-stiffness
    interval along the segment between them."""
    e = stiffness_direction(load, (0.0, -1.0))
    found = achievable_apex_stiffness(truss, target, load, e)
    assert found.feasible
    config = configuration(truss, found.positions)
    tensions = np.concatenate([found.tensions, found.rigid_tensions])
    k_min = np.array([iv.k_min for iv in found.intervals])
    k_max = np.array([iv.k_max for iv in found.intervals])
    return e, found, config, tensions, k_min, k_max, apex_stiffness_interval(
        config, tensions, k_min, k_max, e)


@pytest.mark.parametrize("scene_name", SCENES)
def test_apex_stiffness_interval_bounds_every_stiffness_in_the_box(scene_name):
    """Configuration.apex_stiffness against statics.apex_stiffness (the env's solve; 1e-12
    relative, measured 3e-15); every positive-definite member stiffness in the
    box gives an apex stiffness at most the upper end, and at least the lower end where
    the box's lower corner is positive definite; along the segment the apex stiffness
    rises monotonically from the lower end to the upper one."""
    truss = _truss(scene_name)
    scene = truss.scene
    members = np.vstack([truss.apam_nodes, truss.rigid_nodes])
    rng = np.random.default_rng(2)
    for _ in range(4):
        target = truss.start[scene.apex] + rng.uniform(-0.015, 0.015, 2)
        load = rng.uniform(-3.0, 3.0, 2)
        e, found, config, tensions, k_min, k_max, (low, high, t_low) = _segment(truss, target, load)
        assert high == pytest.approx(found.high, rel=1e-12)
        for _ in range(20):
            k = k_min + rng.uniform(0, 1, len(k_min)) * (k_max - k_min)
            value = config.apex_stiffness(k, tensions, e)
            axial = np.concatenate([k, np.zeros(len(truss.rigid_nodes))])
            reference = apex_stiffness(found.positions, members, scene.free_nodes, scene.apex, axial,
                                       tensions, e, truss.rigid_nodes, truss.guides)
            assert value == pytest.approx(reference, rel=1e-12)
            if np.linalg.eigvalsh(config.reduced_stiffness(k, tensions))[0] > 0:
                assert value <= high * (1 + 1e-9)
                if t_low == 0:
                    assert value >= low * (1 - 1e-9)
        along = [config.apex_stiffness(k_min + t * (k_max - k_min), tensions, e)
                 for t in np.linspace(t_low, 1.0, 15)]
        assert along[0] == pytest.approx(low, rel=1e-9) and along[-1] == pytest.approx(high, rel=1e-9)
        assert np.all(np.diff(along) > 0)
        if t_low > 0:  # just below it the tangent stiffness is not positive definite
            below = k_min + (t_low - 1e-6) * (k_max - k_min)
            assert np.linalg.eigvalsh(config.reduced_stiffness(below, tensions))[0] < 0


# -- a settled simulation at the chain's pressures ---------------------------------------


@pytest.mark.parametrize(("name", "offset", "load", "steps"), [
    ("Triangle", (0.008, -0.006), (1.0, -2.0), 400),
    ("Tripod", (-0.01, 0.012), (-2.0, -1.0), 400),
    ("Tower", (0.006, 0.01), (1.5, -1.5), 1000),  # its softest mode, 6 N/m, settles slowly
])
def test_settled_simulation_at_the_chains_pressures_is_at_the_target_with_that_stiffness(
        name, offset, load, steps):
    """A goal in the id's range and in the range at the chain's witness tensions (the
    tripod's: its highest-stiffness self-stress), the point of the segment between the
    members' k_min and k_max that gives it (root finding on the model's apex stiffness),
    and its pressures from the members' intervals; the env holds those pressures under
    the constant load until it has settled: every node is where the inverse kinematics
    put it (the tower's mid nodes at their witness positions) to 1e-12 m (measured
    4e-14), the tensions are the inverse statics' to 1e-10 N (measured 2e-12), the env's
    apex stiffness is the goal to 1e-10 relative (measured 5e-15), and it counts as a
    success."""
    env = gym.make(f"apam_gym/{name}-v0").unwrapped
    truss = Truss.from_scene(env.scene, env.model.members)
    start = np.array(env.scene.nodes[env.scene.apex].position)
    target, load = start + np.array(offset), np.array(load)
    e, found, config, tensions, k_min, k_max, (low, high, t_low) = _segment(truss, target, load)
    goal_low, goal_high = GOAL_RANGES[name]
    goal = math.sqrt(max(low, goal_low) * min(high, goal_high))
    assert low < goal < high and goal_low <= goal <= goal_high
    t = brentq(lambda s: config.apex_stiffness(k_min + s * (k_max - k_min), tensions, e) - goal,
               t_low, 1.0, xtol=1e-14)
    command = np.array([iv.pressures(k) for iv, k in
                        zip(found.intervals, k_min + t * (k_max - k_min), strict=True)])
    assert np.all(command >= env.pneumatics.lower - 1e-9) and np.all(command <= env.pneumatics.upper + 1e-9)
    env = gym.make(f"apam_gym/{name}-v0", target="fixed", target_offset=offset, load="constant",
                   load_force=tuple(load), stiffness_goal="constant", stiffness_goal_value=goal,
                   max_episode_steps=steps + 1).unwrapped
    env.reset(seed=0)
    action = env.pneumatics.action_from_command(command)
    for _ in range(steps):
        *_, info = env.step(action)
    assert np.max(np.abs(env.world.velocities())) < 1e-11, "not settled"
    np.testing.assert_allclose(env.world.positions(), found.positions, rtol=0, atol=1e-12)
    np.testing.assert_allclose(info["tensions"], found.tensions, rtol=0, atol=1e-10)
    assert info["apex_stiffness"] == pytest.approx(goal, rel=1e-10)
    assert env.world.apex_stiffness(e) == info["apex_stiffness"]
    assert info["is_success"] is True


@pytest.mark.parametrize("offset, load", [((-0.00198, 0.00584), (-0.678, 2.101)), ((0.0, 0.0), (0.0, -3.0)),
                                          ((0.014, -0.014), (2.4, 1.8)), ((0.0031, -0.0139), (0.19, -1.62))])
def test_inverse_pressures_meet_every_goal_of_the_tripods_range(offset, load):
    """Over-actuated, the model inverse picks the tension state (a multiple of the
    tripod's self-stress) whose own range holds the goal: goals across the achievable
    range at a target and load come out as asked (to 1e-9 relative; measured 3e-11), not
    projected, within the chamber limits, stable (the tangent stiffness from the member
    model at those pressures positive definite on the constraints: the last case's
    states have an unstable stretch below their low end, where 1 / (a^T K^-1 a) is
    positive too), and the World's apex stiffness at those pressures and the inverse
    kinematics' positions (its own statics) is the same.
    The witness state alone (that of the highest stiffness, which the inverse used
    before) cannot go near the range's low end: the first case is the last step of
    Tripod-v0's seed 0, where it was asked for 107 N/m and gave 1042."""
    from apam_gym.task.feasibility import inverse_pressures

    env = gym.make("apam_gym/Tripod-v0").unwrapped
    truss = Truss.from_scene(env.scene, env.model.members)
    target = np.array(env.scene.nodes[env.scene.apex].position) + np.array(offset)
    load = np.array(load)
    direction = stiffness_direction(load, (0.0, 1.0))
    achievable = achievable_apex_stiffness(truss, target, load, direction)
    witness = max(achievable.candidates, key=lambda state: state.high)
    assert witness.high == achievable.high and witness.low > 10 * achievable.low
    positions = inverse_kinematics(truss, target)
    config = configuration(truss, positions)
    # from 1e-2 of the top at least: the last case's range starts 1e-9 of the segment
    # above a singular point (1.5e-5 N/m), where the bisection's 2^-40 of the segment is
    # not 1e-9 of the stiffness
    for goal in np.geomspace(max(1.01 * achievable.low, 1e-2 * achievable.high), achievable.high / 1.01, 25):
        found = inverse_pressures(truss, target, load, direction, goal)
        assert not found.projected and found.reason is None
        assert found.stiffness == pytest.approx(goal, rel=1e-9)
        tension, stiffness = np.array([model.tension_and_stiffness(length, *p) for model, length, p
                                       in zip(truss.members, config.lengths, found.pressures, strict=True)]).T
        assert np.linalg.eigvalsh(config.reduced_stiffness(stiffness, tension)).min() > 0
        assert np.all(found.pressures >= env.pneumatics.lower) and np.all(found.pressures <= env.pneumatics.upper)
        assert env.world.apex_stiffness_at(positions, found.pressures, load, direction) == pytest.approx(goal, rel=1e-9)
