"""Bang-bang actions on every id: 1,000-step soaks on the adaptive substeps and at the
batch engine's default count (with the energy ledger), the vector env, and the extremes on the batch
engine (``run_episode``'s checks, harness.py)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.model.actuator import VACUUM_PA
from apam_gym.sim.stability import BATCH_STABILITY, default_substeps
from tests.sim.stress.harness import IDS, LENGTH_TOLERANCE, actions_for, bang_bang, constant, make, run_episode


def _soak(env) -> None:
    """1,000 steps of random corners of the action box (20 s simulated), every step's energy
    balance, lengths and ground checked (``run_episode``); the run must really be violent:
    members reach both limits, and a scene with a ground lands on it."""
    run = run_episode(env, 1_000, bang_bang(env, seed=1), seed=1)
    lengths = np.array(run.lengths)
    low, high = env.world.min_lengths, env.world.max_lengths
    stroke = high - low
    assert np.any(lengths >= high - 1e-3 * stroke) and np.any(lengths <= low + 1e-3 * stroke)
    if env.scene.ground is not None:
        assert min(run.lowest) <= env.scene.ground + 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("env_id", IDS)
def test_bang_bang_1000_steps(env_id):
    """Random corners of the action box every step for 1,000 steps (20 s simulated), every
    step's energy balance, lengths and ground checked (``run_episode``). The run must
    really be violent: members reach both limits, and a scene with a ground lands on it."""
    env = make(env_id)
    _soak(env)


# The batch engine's soak holds the energy ledger at substeps of h omega_scene at most
# LEDGER_H_OMEGA, a quarter of BATCH_STABILITY's 1.8: at the default count, a step in which
# a tripod member leaves its taut limit creates up to 3x the ledger's allowance (the
# leapfrog's bounded error at h omega near 1.8, the Python World at the same count the
# same; docs/numerics.md), at a quarter the worst step over the four soaks used 0.17 of it.
# A scene with rigid members (the tower) already runs at RIGID_BATCH_STABILITY's 0.5, near
# it: its soak takes 1.12x its default count, not 4x.
LEDGER_H_OMEGA = BATCH_STABILITY / 4


@pytest.mark.slow
@pytest.mark.parametrize("env_id", IDS)
def test_bang_bang_1000_steps_on_the_batch_engine(env_id):
    """The 1,000-step bang-bang soak on the batch engine (gym.make's default), every step's
    energy balance checked by the ledger at substeps of h omega_scene <= ``LEDGER_H_OMEGA``,
    with the lengths and the ground; violent as the adaptive soak: both limits reached, the
    ground met."""
    default = make(env_id, "batch")
    substeps, margin = default_substeps(default.world.batch.tables, default.world.batch.taut_margin)
    count = math.ceil(substeps * margin / LEDGER_H_OMEGA)
    env = make(env_id, "batch", substeps=count, max_substeps=max(count, default.scene.max_substeps))
    _soak(env)


def _finite_info(info: dict) -> bool:
    """Every number in a vector env's info is finite (``apex_stiffness`` may be +inf)."""
    for key, value in info.items():
        if isinstance(value, dict):
            if not _finite_info(value):
                return False
            continue
        array = np.asarray(value)
        if array.dtype.kind not in "fiu":
            continue
        if key == "apex_stiffness":
            array = np.where(array == np.inf, 0.0, array)
        if not np.all(np.isfinite(array)):
            return False
    return True


@pytest.mark.parametrize("env_id", IDS)
def test_bang_bang_on_the_vector_env(env_id):
    """The bang-bang soak on the native vector env: 8 trusses, random corners of the
    action box every step for 500 steps (10 s simulated, with the autoresets of 200-step
    episodes), at the batch's fixed substeps. No NaN or inf in any observation, reward
    or info number, no numerical failure, every length within ``LENGTH_TOLERANCE`` of
    its stroke of its limits and no node below the ground by more; and the run is
    violent: members reach both limits, a scene with a ground lands on it."""
    envs = gym.make_vec(f"apam_gym/{env_id}-v0", num_envs=8)
    world = envs.unwrapped.world
    scene = envs.unwrapped.scene
    observation, info = envs.reset(seed=1)
    rng = np.random.default_rng(1)
    low, high = world.min_lengths, world.max_lengths
    stroke = high - low
    reached_low = reached_high = landed = False
    for _ in range(500):
        action = rng.choice([-1.0, 1.0], size=envs.action_space.shape)
        observation, reward, _, _, info = envs.step(action)
        assert np.all(np.isfinite(observation)) and np.all(np.isfinite(reward))
        assert _finite_info(info)
        assert not info["numerical_failure"].any(), info.get("failure_reason")
        lengths = world.lengths()
        assert np.all(lengths >= low - LENGTH_TOLERANCE * stroke)
        assert np.all(lengths <= high + LENGTH_TOLERANCE * stroke)
        reached_low |= bool(np.any(lengths <= low + 1e-3 * stroke))
        reached_high |= bool(np.any(lengths >= high - 1e-3 * stroke))
        if scene.ground is not None:
            heights = world.positions[:, scene.free_nodes, 1]
            assert np.all(heights >= scene.ground - LENGTH_TOLERANCE * stroke.min())
            landed |= bool(np.any(heights <= scene.ground + 1e-9))
    assert reached_low and reached_high
    assert landed or scene.ground is None


@pytest.mark.slow
@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("case", ["bang_bang", "vacuum", "taut", "light", "load"])
def test_extremes_on_the_batch_engine(env_id, case):
    """The stress cases on the batch engine (gym.make's default world, one truss of the
    vector env's): bang-bang for 1,000 steps, full vacuum inside with full pressure
    outside (the collapse), the largest pressure difference with the members near taut,
    a 1 g apex under bang-bang, a 500 N apex load; every step checked as ``run_episode``
    checks (no NaN, lengths and ground within ``LENGTH_TOLERANCE``, pressures within
    their limits), never a numerical failure. Not the energy balance: the batch's fixed
    substeps (h omega up to ``BATCH_STABILITY``) leave per-step energy errors of a few
    per cent of a step's energy flow where a member meets its taut limit (the Python
    World at the same fixed count showed the same: measured 3.0x ``ENERGY_RTOL``'s allowance on
    Single-v0 for both, 0.01x at four times the substeps); the accuracy bench bounds
    what that does to the trajectory."""
    options = {"vacuum": {"inner_min": VACUUM_PA}, "light": {"apex_mass": 0.001},
               "load": {"load": "constant", "load_force": (0.0, -500.0)}}.get(case, {})
    env = make(env_id, integrator="batch", **options)
    if case in ("bang_bang", "light", "load"):
        policy = bang_bang(env, seed=2)
    elif case == "vacuum":
        policy = constant(actions_for(env, VACUUM_PA, env.pneumatics.upper[0, 1]))
    else:  # taut: inner at its maximum, outer vented (the taut membrane), then the largest gap
        high = actions_for(env, env.pneumatics.upper[0, 0], 0.0)
        gap = actions_for(env, env.pneumatics.lower[0, 0], env.pneumatics.upper[0, 1])
        policy = lambda t: high if (t // 25) % 2 == 0 else gap  # noqa: E731
    run = run_episode(env, 1_000 if case == "bang_bang" else 300, policy, seed=2, energy=False)
    assert run.failure is None
