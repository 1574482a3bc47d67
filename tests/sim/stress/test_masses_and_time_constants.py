"""Light nodes, too few substeps, overdamped nodes creeping at F / c, and the largest
stiffness goal (``run_episode``'s checks, harness.py)."""

from __future__ import annotations

import math
from functools import cache

import gymnasium as gym
import numpy as np
import pytest

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.sim.adaptive_world import ADAPTIVE_CHUNKS
from tests.sim.stress.harness import IDS, actions_for, bang_bang, constant, make, run_episode


@cache
def _settled_substeps(env_id: str, apex_mass: float | None = None) -> int:
    """Fewest substeps per env step while holding the starting pressures for 1 s.

    Once the truss has settled the adaptive substeps follow the stiffness per mass alone
    (no motion to resolve): their minimum over the last steps is that floor.
    """
    # without loads (the default task's random loads would not let it settle)
    env = make(env_id, load="none") if apex_mass is None else make(env_id, load="none",
                                                                    apex_mass=apex_mass)
    env.reset(seed=0)
    hold = env.pneumatics.action_from_command(env.world.pressures)
    run = run_episode(env, 50, constant(hold), seed=0)
    return min(run.substeps[-10:])


@pytest.mark.parametrize("apex_mass", [0.01, 0.001])
@pytest.mark.parametrize("env_id", IDS)
def test_light_nodes(env_id, apex_mass):
    """A 10 g and a 1 g apex: the adaptive substeps must rise (with the stiffness per
    mass) above the 200 g apex's; then bang-bang actions, integrated without a failure
    under the default substep cap."""
    assert _settled_substeps(env_id, apex_mass) > _settled_substeps(env_id)
    env = make(env_id, apex_mass=apex_mass)
    run = run_episode(env, 60, bang_bang(env, seed=2), seed=2, energy=False)
    assert run.max_substeps <= env.scene.max_substeps


@pytest.mark.parametrize("env_id", ["Single", "Triangle"])
def test_light_node_with_too_few_substeps(env_id):
    """A 1 g apex with max_substeps far below what stability needs (pymunk's spring damping
    used to freeze it silently: 1e-8 m of travel in 100 bang-bang steps against 0.1 m with
    the default cap, which test_light_nodes runs). The env must say so at once, naming the
    setting and what it needs."""
    env = make(env_id, apex_mass=0.001, max_substeps=5)
    run = run_episode(env, 100, bang_bang(env, seed=3), seed=3, allow_failure=True)
    assert run.failure is not None and run.failure.startswith("step 0: max_substeps = 5 is too few")
    assert int(run.failure.rsplit("at least ", 1)[1].split()[0]) > 5


@pytest.mark.parametrize("vector", [False, True], ids=["single env", "vector env"])
def test_the_batch_refuses_a_scene_stiffer_than_its_max_substeps(vector):
    """The batch takes a fixed substep count per scene, from the bound on the largest
    frequency of any of its states: a 1 g apex on the single's APAM needs 257 (the 200 g
    one 19). With max_substeps one below that count the batch is refused when it is built,
    by a ValueError that names the count, the setting and its range (the adaptive mode's
    failure at step 0 in test_light_node_with_too_few_substeps); at the count it builds
    and steps at exactly that many. Without the check the env would step at whatever
    count the bound asks for, however large."""
    from apam_gym.sim.batch_world import BatchWorld

    count = BatchWorld(make("Single", integrator="batch", apex_mass=0.001).scene, 1).substeps_per_step()
    assert count > BatchWorld(make("Single", integrator="batch").scene, 1).substeps_per_step()

    def build(max_substeps: int):
        kwargs = {"apex_mass": 0.001, "max_substeps": max_substeps}
        if vector:
            return gym.make_vec("apam_gym/Single-v0", num_envs=2, **kwargs)
        return gym.make("apam_gym/Single-v0", integrator="batch", **kwargs)

    message = (rf"scene 'single': the batch's substeps for it are {count} per env step .*more than "
               rf"max_substeps = {count - 1}: raise max_substeps \(an integer in \[1, 100000\]\)")
    with pytest.raises(ValueError, match=message):
        build(count - 1).reset(seed=0)
    env = build(count)
    env.reset(seed=0)
    info = env.step(env.action_space.sample())[4]
    assert np.all(info["substeps"] == count)


def _push_creep(env, steps: int) -> tuple[np.ndarray, float]:
    """Equal pressures p in both chambers of every APAM: no stiffness, a constant push
    T = -p A. Returns the apex positions after each step, and p."""
    p = 200.0
    env.reset(seed=0)
    action = actions_for(env, p, p)
    apex = []
    for _ in range(steps):
        *_, truncated, info = env.step(action)
        assert not truncated, info.get("failure_reason")
        apex.append(info["apex_position"])
    return np.array(apex), p


@pytest.mark.parametrize("options", [{"max_substeps": 4}, {"max_substeps": 40}, {},
                                     {"substeps": 2}, {"substeps": 10},
                                     {"integrator": "batch"}, {"integrator": "batch", "substeps": 2}],
                         ids=["cap-4", "cap-40", "adaptive", "fixed-2", "fixed-10", "batch", "batch-fixed-2"])
def test_overdamped_light_node_creeps_at_force_over_damping(options):
    """A 1 g node on its guide, c = 5 N s/m (m / c = 0.2 ms, so c h / m = 25 at one substep
    per 5 ms), pushed by a constant force F = p A with no stiffness and no gravity:
    y(t) = y0 + (F / c) (t - (m / c) (1 - exp(-c t / m))), whatever the substep cap or
    count, on either integrator. pymunk's own spring damping, which also damps the kick it
    applies, froze such a node; the batch's old start, an undamped half kick of the free
    force, threw it at 0.4 m/s onto its limit. The creep speed from the second step on is
    F / c to 1e-6; the offset is the start-up
    transient, which a substep h longer than m / c cannot resolve: at most the inertial lag
    (F / c)(m / c) plus one substep of creep, (F / c) h. A frozen node is off by the whole
    travel, 500 lags."""
    m, c = 0.001, 5.0
    env = make("Single", **{"apex_mass": m, "damping": c, "gravity": None, "tau_inner": 0.0, "tau_outer": 0.0,
                            "load": "none", **options})
    y0 = env.scene.nodes[env.scene.apex].position[1]
    apex, p = _push_creep(env, 10)
    force = p * env.scene.apam_models[0].area
    lag = force / c * m / c
    t = env.scene.time_step * np.arange(1, 11)
    exact = y0 + force / c * (t - m / c * (1 - np.exp(-c * t / m)))
    np.testing.assert_allclose(apex[:, 0], 0.0, atol=1e-12)
    speed = np.diff(apex[1:, 1]) / env.scene.time_step  # from the second step on
    np.testing.assert_allclose(speed, force / c, rtol=1e-6)
    # the longest substep: a fixed count's, the batch's default, or the adaptive mode's (it
    # takes at least one per chunk)
    count = env.world.substeps_per_step() if options.get("integrator") == "batch" else ADAPTIVE_CHUNKS
    substep = env.scene.time_step / options.get("substeps", count)
    assert np.max(np.abs(apex[:, 1] - exact)) <= lag + force / c * substep
    assert exact[-1] - y0 > 500 * lag  # it creeps far


@pytest.mark.parametrize("integrator", ["adaptive", "batch"])
def test_overdamped_light_triangle_apex_creeps_along_the_overdamped_flow(integrator):
    """The coupled case, two damped members on one 1 g node (the damping's eigen-
    decomposition path: c h / m up to 20): with equal pressures p in every chamber each
    member pushes with -p A and has no stiffness, and the apex follows the overdamped flow
    x' = C(x)^-1 F(x), C = sum c n n^T, solved here with solve_ivp, to within the inertial
    lag (F / c)(m / c). A node frozen by the damping moves 0; a damping that treats each
    member on its own moves the apex up to twice too fast."""
    from scipy.integrate import solve_ivp

    m, c = 0.001, 5.0
    # the adaptive mode capped at 40 substeps; the batch takes its own count (335), which
    # max_substeps may not cap (test_the_batch_refuses_a_scene_stiffer_than_its_max_substeps)
    cap = {"max_substeps": 40} if integrator == "adaptive" else {}
    env = make("Triangle", integrator=integrator, apex_mass=m, damping=c, gravity=None, tau_inner=0.0,
               tau_outer=0.0, load="none", **cap)
    scene = env.scene
    bases = [np.array(scene.nodes[member.nodes[0]].position) for member in scene.apams]
    apex, p = _push_creep(env, 5)
    push = p * scene.apam_models[0].area

    def flow(_, x):
        units = [(x - base) / np.linalg.norm(x - base) for base in bases]
        damping = sum(c * np.outer(u, u) for u in units)
        return np.linalg.solve(damping, sum(push * u for u in units))

    start = np.array(scene.nodes[scene.apex].position)
    t = scene.time_step * np.arange(1, 6)
    exact = solve_ivp(flow, (0, t[-1]), start, t_eval=t, rtol=1e-10, atol=1e-13).y.T
    lag = np.linalg.norm(flow(0, start)) * m / c
    assert np.linalg.norm(exact[-1] - start) > 100 * lag  # it creeps far
    assert np.max(np.linalg.norm(apex - exact, axis=1)) <= 2 * lag


@pytest.mark.parametrize(("env_id", "observation_mode"),
                         [(env_id, "flat") for env_id in IDS] + [("Triangle", "goal")])
def test_largest_stiffness_goal(env_id, observation_mode):
    """The largest stiffness goal the schema allows, 1e9 N/m, in both observation modes."""
    env = make(env_id, stiffness_goal="constant", stiffness_goal_value=1e9,
               observation_mode=observation_mode)
    run = run_episode(env, 60, bang_bang(env, seed=5), seed=5)
    terms = run.last_info["reward_terms"]
    assert run.last_info["stiffness_goal"] == 1e9
    assert -0.5 * math.log(1000.0) - 1e-12 <= terms["stiffness"] <= 0.0
