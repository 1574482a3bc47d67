"""Settled states of the simulated trusses against independent computations from the
analytic ``Apam`` model: equilibrium lengths by root finding, the length limits at rest,
force balance at every free node, and the reported apex stiffness against a
finite-difference load probe of the simulation."""

from __future__ import annotations

import math
from functools import cache
from typing import NamedTuple

import gymnasium as gym
import numpy as np
import pytest
from scipy.optimize import brentq

from apam_gym.envs.apam_env import ApamEnv
from tests.envs.support import G, documented_command, expected_tension


class Settled(NamedTuple):
    env: ApamEnv
    info: dict
    action: np.ndarray


@cache
def _settle(env_id: str, action: tuple, load_force: tuple, steps: int, options: tuple) -> Settled:
    env = gym.make(env_id, load="constant", load_force=load_force, target="fixed",
                   max_episode_steps=steps + 1, **dict(options)).unwrapped
    env.reset(seed=0)
    held = np.asarray(action, dtype=np.float32)
    for _ in range(steps):
        *_, info = env.step(held)
    assert np.max(np.abs(env.world.velocities())) < 1e-6, "not settled"
    return Settled(env, info, held)


def settle(env_id: str, action, load_force=(0.0, 0.0), steps: int = 300, **options) -> Settled:
    """The state after holding one action and a constant load for ``steps`` env steps."""
    return _settle(env_id, tuple(float(a) for a in action),
                   tuple(float(f) for f in load_force), steps, tuple(sorted(options.items())))

# The default env, held for 300 steps (6 s): with c = 1 N s/m on 0.2 kg (the least
# damping the shipped scenes have had) an amplitude decays as exp(-c t / 2 m) = e^-15.
SINGLE_CASES = [
    # action [p_in, p_out], downward load (N), apex mass (kg), more options
    ((0.67, 0.0), 0.0, 0.2, {}),  # p_in ~ 0: the mass hangs near the rest length
    ((0.7, 0.5), 2.0, 0.2, {}),
    ((0.75, 1.0), 5.0, 0.2, {}),
    ((-0.3, 1.0), 5.0, 0.2, {}),  # inner vacuum: a short actuator, in the contact regime
    ((0.9, 0.9), 0.0, 0.2, {}),  # close to the taut end
    ((0.75, 1.0), 0.0, 0.5, {"damping": 4.0}),  # a heavier mass, through apex_mass
]


@pytest.mark.parametrize(("action", "load", "mass", "options"), SINGLE_CASES)
def test_single_mass_settles_where_the_apam_carries_weight_and_load(action, load, mass, options):
    state = settle("apam_gym/Single-v0", action, (0.0, -load), apex_mass=mass, **options)
    u, info = state.env, state.info
    # the chambers reached their commands (6 s against tau = 0.05 s)
    np.testing.assert_allclose(info["pressures"], documented_command(state.action), rtol=1e-12)
    (p_in, p_out), = info["pressures"]
    apam = u.model.apams[0]
    carried = mass * G + load  # weight plus load, both downward: the actuator pushes

    def balance(L):
        return apam.tension(L, p_in, p_out) + carried

    low, high = u.world.min_lengths[0], u.world.member_models[0].taut_length
    assert balance(low) < 0 < balance(high)  # one root: T rises with L (k > 0)
    expected = brentq(balance, low, high, xtol=1e-15, rtol=1e-15)
    assert abs(info["lengths"][0] - expected) < 1e-5  # 0.01 mm
    assert info["tensions"][0] == pytest.approx(-carried, rel=1e-4)
    assert info["apex_position"][0] == pytest.approx(0.0, abs=1e-9)  # the guide


def test_single_without_gravity_settles_at_the_rest_length():
    state = settle("apam_gym/Single-v0", (0.67, 0.5), gravity=None)
    (p_in, p_out), = state.info["pressures"]
    rest = state.env.model.apams[0].rest_length(p_in, p_out)
    assert abs(state.info["lengths"][0] - rest) < 1e-5
    assert abs(state.info["tensions"][0]) < 1e-6
    # with gravity the same pressures hold the mass lower
    loaded = settle("apam_gym/Single-v0", (0.67, 0.5))
    assert loaded.info["lengths"][0] < rest - 1e-3


@pytest.mark.parametrize(("action", "limit"), [((-1.0, 0.0), "min"), ((0.8, -0.2), "max")])
def test_single_length_limits_hold_at_rest(action, limit):
    """Full inner vacuum collapses the actuator onto its disk stack; a positive inner
    pressure above the outer one pushes it to the taut membrane. The hard limits hold."""
    state = settle("apam_gym/Single-v0", action)
    u, info = state.env, state.info
    L = info["lengths"][0]
    (p_in, p_out), = info["pressures"]
    weight = 0.2 * G
    if limit == "min":
        # the model pulls harder than the weight at the limit: only the joint stops it
        assert u.model.apams[0].tension(L, p_in, p_out) - weight > 0
        assert abs(L - u.world.min_lengths[0]) < 1e-6
    else:
        assert info["tensions"][0] + weight < 0
        assert abs(L - u.world.max_lengths[0]) < 1e-6
        # above taut_length the tension is the model's tangent line there
        assert L > u.world.member_models[0].taut_length
    expected = expected_tension(u, 0, float(L), p_in, p_out)
    assert info["tensions"][0] == pytest.approx(expected, rel=1e-9)


# Faster settling for the probes: more damping and instantaneous chambers change the
# way to the equilibrium, not the equilibrium.
QUICK = {"damping": 8.0, "tau_inner": 0.0, "tau_outer": 0.0, "steps": 100}

TRIANGLE_CASES = [
    ((0.7, 0.5, 0.7, 0.5), (0.0, -2.0), {}),  # the default env
    ((0.7, 0.5, 0.8, 0.9), (0.0, -2.0), QUICK),  # unequal members: the apex is off-centre
    ((0.75, 1.0, 0.75, 1.0), (1.0, -2.0), QUICK),
    ((0.8, 0.9, 0.7, 0.6), (-1.5, 0.5), QUICK),
]


@pytest.mark.parametrize(("action", "load", "options"), TRIANGLE_CASES)
def test_settled_triangle_apex_is_in_force_balance(action, load, options):
    state = settle("apam_gym/Triangle-v0", action, load, **options)
    u, info = state.env, state.info
    positions = u.world.positions()
    apex = u.scene.apex
    weight = u.scene.nodes[apex].mass * np.array([0.0, -G])
    total = weight + np.array(load)
    for i, (a, b) in enumerate(u.world.members):
        base = a if b == apex else b
        toward_base = (positions[base] - positions[apex]) / info["lengths"][i]
        (p_in, p_out) = info["pressures"][i]
        assert info["lengths"][i] < u.world.member_models[i].taut_length
        total += u.model.apams[i].tension(info["lengths"][i], p_in, p_out) * toward_base
    # measured 3e-10 of the weight (residual motion after 100 QUICK steps, 7e-15 after the
    # default env's 300)
    assert np.linalg.norm(total) < 1e-8 * np.linalg.norm(weight)


# The tower sways slowly (its slowest mode decays ~150x per second with damping 20, the
# fastest of 8, 11, 14 and 20 N s/m); after 300 steps (6 s) its nodes move < 1e-10 m/s.
TOWER_SETTLE = {**QUICK, "damping": 20.0, "steps": 300}
TOWER_ACTION, TOWER_LOAD = (0.75, 1.0) * 5, (0.5, -1.0)


def _unbalanced_force(u: ApamEnv, info: dict, load: np.ndarray) -> np.ndarray:
    """(2 F,) net force on the free nodes of member tensions (info's: the model's tension as
    the simulation applies it), weights and the load, minus the part the rigid members
    and guides can take (least squares on their directions): zero at a static equilibrium."""
    positions = u.world.positions()
    free = list(u.world.free)
    force = np.zeros_like(positions)
    for node in free:
        force[node] = u.scene.nodes[node].mass * np.array([0.0, -G])
    force[u.scene.apex] += load
    for (a, b), tension in zip(u.world.members, info["tensions"], strict=True):
        toward_b = (positions[b] - positions[a]) / math.dist(positions[a], positions[b])
        force[a] += tension * toward_b
        force[b] -= tension * toward_b
    reactions = []
    for a, b in u.world.rigid:  # a rigid member's unknown tension acts along it at both ends
        column = np.zeros_like(positions)
        toward_b = (positions[b] - positions[a]) / math.dist(positions[a], positions[b])
        column[a], column[b] = toward_b, -toward_b
        reactions.append(column[free].ravel())
    for node, direction in u.world.guides:  # a guide pushes normal to its direction
        column = np.zeros_like(positions)
        column[node] = (-direction[1], direction[0])
        reactions.append(column[free].ravel())
    residual = force[free].ravel()
    if reactions:
        C = np.array(reactions).T
        residual = residual - C @ np.linalg.lstsq(C, residual, rcond=None)[0]
    return residual


BALANCE_CASES = [
    # env_id, action, load (N), settle options, tolerance (of the free nodes' weight)
    ("apam_gym/Tripod-v0", (0.8, 0.9) * 3, (1.0, -2.0), QUICK, 1e-11),
    ("apam_gym/Tripod-v0", (0.7, 0.5, 0.9, 0.3, 0.7, 0.5), (0.0, -3.0), QUICK, 1e-11),
    ("apam_gym/Tripod-v0", (0.9, 0.95, 0.6, 0.2, 0.8, 0.7), (0.5, -4.0), QUICK, 1e-11),
    ("apam_gym/Tripod-v0", (0.7, 0.5, 0.9, 0.3, 0.7, 0.5), (-1.0, -1.0), {}, 1e-11),  # default env
    ("apam_gym/Tower-v0", TOWER_ACTION, TOWER_LOAD, TOWER_SETTLE, 1e-9),
]


@pytest.mark.parametrize(("env_id", "action", "load", "options", "tolerance"), BALANCE_CASES)
def test_settled_truss_is_in_force_balance_at_every_free_node(env_id, action, load, options,
                                                             tolerance):
    """At rest under held pressures and a load, member tensions + weights + load at every
    free node lie in the span of the constraint directions (the Tower's rigid chord carries
    an unknown force): least-squares residual ~ 0. Settled 100 steps (2 s; QUICK) or 300
    (6 s: the default env, the Tower). Measured on the Tripod: 2.2e-13 of the weight
    (residual motion, vmax < 1e-13 m/s); tolerance 1e-11. The Tower, 1e-9: its rigid chord
    carries load, which a damping blind to constraint forces turned into a bias of 1.7e-2
    (the world's damping now takes its accelerations from the measured kicks)."""
    state = settle(env_id, action, load, **options)
    u, info = state.env, state.info
    assert np.max(np.abs(u.world.velocities())) < 2e-9
    # joint-free: no member on a length limit (a limit's force would be one more unknown)
    assert np.all(info["lengths"] > u.world.min_lengths) and np.all(info["lengths"] < u.world.max_lengths)
    # info's tensions are the model's: the exact Apam below the regularised taut end
    for i, (L, (p_in, p_out)) in enumerate(zip(info["lengths"], info["pressures"], strict=True)):
        assert L < u.world.member_models[i].taut_length
        assert info["tensions"][i] == pytest.approx(u.model.apams[i].tension(L, p_in, p_out), rel=1e-9)
    weight = G * sum(u.scene.nodes[i].mass for i in u.world.free)
    residual = _unbalanced_force(u, info, np.array(load))
    assert np.max(np.abs(residual)) < tolerance * weight


# Probes: settle under F and under F +- dF d, for d along the load and perpendicular to it.
# The central difference's truncation error scales as dF^2: at the Tripod's and Triangle's
# states 2e-5 with dF = 5 % of |F|, 1e-6 with 1 %, 4e-8 with 0.2 % (worst, Single: 5e-5,
# 2e-6, 8e-8). The settled positions are good to ~1e-13 m there, against displacements of
# ~1e-5 m.
PROBE_FRACTION = 0.002
PROBE_TOLERANCE = 3e-7  # 4x the worst measured (8e-8)

STIFFNESS_CASES = [
    # env_id, action, load (N), settle options, probed directions, effect of dropping the
    # geometric term (T/L)(I - n n^T) (measured, along / perpendicular to the load)
    ("apam_gym/Single-v0", (0.7, 0.5), (0.0, -2.0), QUICK, ("along",)),  # 0: along the member
    ("apam_gym/Single-v0", (0.8, 0.9), (0.0, -4.0), QUICK, ("along",)),  # (the guide holds it sideways)
    ("apam_gym/Triangle-v0", (0.7, 0.5, 0.7, 0.5), (0.0, -2.0), QUICK, ("along", "across")),  # 2.3 / 13 %
    ("apam_gym/Triangle-v0", (0.75, 1.0, 0.75, 1.0), (1.0, -2.0), QUICK, ("along", "across")),  # 3.1 / 8 %
    ("apam_gym/Tripod-v0", (0.8, 0.9) * 3, (1.0, -2.0), QUICK, ("along", "across")),  # 1.4 / 6 %
    ("apam_gym/Tripod-v0", (0.7, 0.5, 0.9, 0.3, 0.7, 0.5), (0.0, -3.0), QUICK, ("along", "across")),  # 4.7 / 16 %
    # 24 / 29 %; the rigid chord enters as a constraint with its geometric stiffness
    ("apam_gym/Tower-v0", TOWER_ACTION, TOWER_LOAD, TOWER_SETTLE, ("along", "across")),
]


def _stiffness_without_geometric_term(u: ApamEnv, direction: np.ndarray) -> float:
    """The model's apex stiffness along direction with every tension set to zero in K."""
    world = u.world
    positions = world.positions()
    _, stiffness = world.tensions_and_stiffnesses()
    rigid = len(world.rigid)
    return u.model.statics.apex_stiffness(
        positions, np.vstack([world.members, world.rigid]), world.free, u.scene.apex,
        np.concatenate([stiffness, np.zeros(rigid)]), np.zeros(len(stiffness) + rigid),
        direction, world.rigid, world.guides)


@pytest.mark.parametrize(("env_id", "action", "load", "options", "directions"), STIFFNESS_CASES,
                         ids=[f"{c[0].split('/')[1]}-{i}" for i, c in enumerate(STIFFNESS_CASES)])
def test_reported_apex_stiffness_matches_a_load_probe_of_the_simulation(
        env_id, action, load, options, directions):
    """Settle under load F, then under F +- dF d: the measured stiffness along d is
    2 dF / (displacement difference . d). Along d = e = F / |F| it is info's apex_stiffness;
    across the load (d perpendicular to e) the model's stiffness at the same state
    (1 / d^T K^-1 d, World.apex_stiffness). Tolerance 3e-7 (PROBE_TOLERANCE) against a
    geometric term worth 1.4 % or more wherever it is not zero by symmetry. The Tower's
    rigid chord carries load: a damping blind to constraint forces put it off by 6.4e-3
    along the load and 6.4e-4 across."""
    load = np.array(load)
    e = load / np.linalg.norm(load)
    dF = PROBE_FRACTION * np.linalg.norm(load)
    state = settle(env_id, action, load, **options)
    u = state.env
    reported = state.info["apex_stiffness"]
    assert reported > 0
    assert reported == u.world.apex_stiffness(e)
    for name in directions:
        d = e if name == "along" else np.array([-e[1], e[0]])
        plus = settle(env_id, action, load + dF * d, **options)
        minus = settle(env_id, action, load - dF * d, **options)
        # stay clear of the model's contact boundary (the stiffness has a kink there), of
        # the regularised taut end and of the length limits; settled to ~1e-13 m
        for probe in (state, plus, minus):
            assert np.max(np.abs(probe.env.world.velocities())) < 2e-9
            for i, L in enumerate(probe.info["lengths"]):
                assert abs(L - u.model.apams[i].contact_length) > 2e-3
                assert u.world.min_lengths[i] < L < u.world.member_models[i].taut_length
        displacement = (plus.info["apex_position"] - minus.info["apex_position"]) @ d
        measured = 2 * dF / displacement
        model = reported if name == "along" else u.world.apex_stiffness(d)
        assert measured == pytest.approx(model, rel=PROBE_TOLERANCE), name
        # the probe can tell the geometric term (where the geometry does not cancel it)
        if env_id != "apam_gym/Single-v0":
            without = _stiffness_without_geometric_term(u, d)
            assert abs(without / model - 1) > 1e4 * PROBE_TOLERANCE, name
