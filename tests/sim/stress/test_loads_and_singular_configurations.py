"""Extreme loads and singular configurations: an apex collinear with its base, a singular
stiffness matrix, an apex pushed onto the ground, the issue cases on the ground, and
inverted triangles (``run_episode``'s checks, harness.py)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.envs.apam_env import ApamEnv
from tests.sim.stress.harness import IDS, bang_bang, constant, make, run_episode


def write_scene(tmp_path: Path, name: str, nodes: list[dict], apams: list[dict],
                gravity=(0.0, -9.81), **extra) -> str:
    data = {"name": name, "apex": "apex", "nodes": nodes, "apams": apams,
            "gravity": None if gravity is None else list(gravity), **extra}
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return str(path)


@pytest.mark.parametrize("force", [(0.0, -500.0), (0.0, 500.0), (500.0, 0.0), (-500.0, 0.0)])
@pytest.mark.parametrize("env_id", IDS)
def test_extreme_loads(env_id, force):
    """500 N on a 200 g apex (~250 times its weight): the truss collapses or over-extends
    onto its length limits and must stay there; bang-bang actions meanwhile."""
    env = make(env_id, load="constant", load_force=force)
    run = run_episode(env, 60, bang_bang(env, seed=6), seed=6, energy=False)
    np.testing.assert_array_equal(run.last_info["load"], force)


def _triangle_nodes(apex, half_width=0.06, apex_mass=0.2) -> list[dict]:
    return [
        {"name": "left", "position": [-half_width, 0.0], "fixed": True},
        {"name": "right", "position": [half_width, 0.0], "fixed": True},
        {"name": "apex", "position": list(apex), "mass": apex_mass},
    ]


TRIANGLE_APAMS = [{"nodes": ["left", "apex"]}, {"nodes": ["right", "apex"]}]


def _every_direction_finite(env) -> None:
    """A number in every direction: finite, or inf where a constraint holds the apex (a
    guide, a rigid member, a member held on a length limit, the ground), never NaN."""
    world = env.unwrapped.world
    held = world.contacts()
    constrained = bool(world.guides or len(world.rigid) or held.members or held.ground_nodes)
    for angle in np.linspace(0, 2 * math.pi, 8, endpoint=False):
        k = world.apex_stiffness(np.array([math.cos(angle), math.sin(angle)]))
        assert math.isfinite(k) or (k == math.inf and constrained), (angle, k)


@pytest.mark.parametrize("integrator", ["adaptive", "batch"])
@pytest.mark.parametrize("gravity", [None, (0.0, -9.81)])
@pytest.mark.parametrize("policy", ["hold", "bang_bang"])
def test_apex_collinear_with_base(tmp_path, gravity, policy, integrator):
    """The apex on the line of its base nodes (members 0.1 m, the truss flat): K loses
    rank along the normal unless the members are in tension. On both integrators (the
    energy balance on the adaptive one, which the ledger holds)."""
    path = write_scene(tmp_path, "flat", _triangle_nodes((0.0, 0.0), half_width=0.1),
                       TRIANGLE_APAMS, gravity)
    env = ApamEnv(scene=path, integrator=integrator)
    env.reset(seed=0)
    _every_direction_finite(env)
    chosen = constant(np.zeros(4)) if policy == "hold" else bang_bang(env, seed=7)
    run_episode(env, 80, chosen, seed=0, energy=integrator == "adaptive")
    _every_direction_finite(env)


@pytest.mark.parametrize("level", ["zero", "inflated"])
@pytest.mark.parametrize("env_id", IDS)
def test_singular_stiffness_matrix(env_id, level):
    """p_in = p_out in every APAM: zero axial stiffness everywhere; at 0 Pa zero tension
    too, so K = 0 (the truss is a mechanism); at 20 kPa every member is an inflated beam
    pushing (negative geometric stiffness). The apex stiffness must be a number, and 0
    for the mechanism. inner_min = 0 makes the action corners command exactly equal
    pressures (-1: 0 Pa in both chambers, +1: 20 kPa in both), tau = 0 at once."""
    env = make(env_id, tau_inner=0.0, tau_outer=0.0, inner_min=0.0)
    sign = -1.0 if level == "zero" else 1.0
    run = run_episode(env, 50, constant(np.full(env.action_space.shape, sign)))
    pressures = run.last_info["pressures"]
    np.testing.assert_array_equal(pressures[:, 0], pressures[:, 1])
    _, stiffness = env.world.tensions_and_stiffnesses()
    np.testing.assert_array_equal(stiffness, 0.0)
    if level == "zero" and not env.scene.rigid_members:
        # K = 0: no direction resisted (0, a mechanism) while nothing holds the apex, the
        # only free node here: no member within 1e-3 of its stroke of a length limit (or
        # beyond), the apex above the ground by more than that of the smallest stroke
        # (world.CONTACT_FRACTION); then inf along what holds it
        lengths, stroke = np.array(run.lengths), env.world.max_lengths - env.world.min_lengths
        margin = 1e-3 * stroke
        clear = np.all((lengths > env.world.min_lengths + margin)
                       & (lengths < env.world.max_lengths - margin), axis=1)
        if env.scene.ground is not None:
            clear &= np.array(run.apex)[:, 1] > env.scene.ground + np.min(margin)
        assert clear[0]
        np.testing.assert_array_equal(np.array(run.stiffness)[clear], 0.0)
    _every_direction_finite(env)


@pytest.mark.parametrize("push", [-5.0, -100.0])
def test_apex_pushed_onto_the_ground(push):
    """A downward load on the triangle's apex, with every chamber at 0 Pa (no tension, no
    stiffness), drives it down onto the ground, the line of its base nodes (without a
    ground it passed through and hung taut below it): it lands and stays there, the
    members shortened to the half base, 6 cm."""
    env = make("Triangle", load="constant", load_force=(0.0, push), inner_min=0.0)
    run = run_episode(env, 100, constant(-np.ones(env.action_space.shape)))
    ys = np.array([apex[1] for apex in run.apex])
    assert abs(ys[-1]) < 1e-6 and ys.min() > -1e-4, ys.min()
    np.testing.assert_allclose(run.lengths[-1], 0.06, rtol=1e-4)
    _every_direction_finite(env)


def test_issue_cases_stay_on_the_ground():
    """The cases that went through the ground before it existed: the triangle with moderate
    vacuum in both inner chambers and a (1, -3) N load (its apex settled 42 mm below the
    base line), and the tower folded by 60 steps of [0.8, 0.5] under a (3, -5) N load."""
    env = make("Triangle", load="constant", load_force=(1.0, -3.0))
    run = run_episode(env, 100, constant([0.3, 0.2, 0.6, 0.7]))
    assert min(apex[1] for apex in run.apex) > -1e-4 and abs(run.apex[-1][1]) < 1e-6
    env = make("Tower", load="constant", load_force=(3.0, -5.0))
    run = run_episode(env, 60, constant(np.tile([0.8, 0.5], 5)))
    heights = env.world.positions()[list(env.scene.free_nodes), 1]
    assert heights.min() > -1e-4


@pytest.mark.parametrize("integrator", ["adaptive", "batch"])
@pytest.mark.parametrize("case", ["hanging", "upward_gravity"])
@pytest.mark.parametrize("policy", ["hold", "bang_bang"])
def test_inverted_triangle(tmp_path, case, policy, integrator):
    """The inverted truss: the apex below its base (hanging), or gravity reversed; on both
    integrators (the energy balance on the adaptive one)."""
    if case == "hanging":
        path = write_scene(tmp_path, "hanging", _triangle_nodes((0.0, -0.085)), TRIANGLE_APAMS)
    else:
        path = write_scene(tmp_path, "upward", _triangle_nodes((0.0, 0.085)), TRIANGLE_APAMS,
                           gravity=(0.0, 9.81))
    env = ApamEnv(scene=path, integrator=integrator)
    chosen = constant(np.zeros(4)) if policy == "hold" else bang_bang(env, seed=8)
    run_episode(env, 80, chosen, energy=integrator == "adaptive")
    _every_direction_finite(env)
