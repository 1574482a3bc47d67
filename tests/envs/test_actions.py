"""The action: the documented map to chamber commands, the chambers' first-order response
to it in ``info["pressures"]``, clipping to the box, and non-finite or misshapen actions."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from tests.envs.support import IDS, START_PRESSURE, apam_count, assert_same, documented_command


@pytest.mark.parametrize("env_id", IDS)
def test_reported_pressures_are_the_closed_form_first_order_response(env_id):
    """info["pressures"] after 1, 2, 3 and 7 steps of one held action against
    c + (p0 - c) exp(-t / tau) per chamber, tau_inner = 0.03 s != tau_outer = 0.11 s, from
    the documented start p0 = (0, 10 kPa) and the documented linear action map (computed
    here). Measured agreement 4e-16 relative; rtol 1e-9 (atol 1e-9 of 101 kPa). Catches
    the two time constants swapped, a first-order-Euler update, a command mapped from the
    wrong limits, the pressures reported at a substep instead of the step's end."""
    tau = np.array([0.03, 0.11])
    env = gym.make(env_id, tau_inner=0.03, tau_outer=0.11)
    n = apam_count(env_id)
    _, info = env.reset(seed=0)
    p0 = np.tile(START_PRESSURE, (n, 1))
    np.testing.assert_array_equal(info["pressures"], p0)
    # within the box, float32 as the env receives it; the first inner chamber commanded
    # toward vacuum, the first outer one close to its maximum
    action = np.random.default_rng(5).uniform(-0.9, 0.9, 2 * n).astype(np.float32)
    action[0], action[1] = -0.5, 0.9
    command = documented_command(action)
    for k in range(1, 8):
        *_, info = env.step(action)
        if k in (1, 2, 3, 7):
            exact = command + (p0 - command) * np.exp(-k * 0.02 / tau)
            np.testing.assert_allclose(info["pressures"], exact, rtol=1e-9, atol=1e-9 * 101325.0,
                                       err_msg=f"step {k}")


@pytest.mark.parametrize(("env_id", "tau_inner", "tau_outer"),
                         [("apam_gym/Triangle-v0", 0.0, 10.0), ("apam_gym/Tripod-v0", 10.0, 0.0),
                          ("apam_gym/Tower-v0", 0.03, 0.11), ("apam_gym/Single-v0", 0.11, 0.0)])
def test_bang_bang_pressures_follow_the_exact_first_order_response(env_id, tau_inner, tau_outer):
    """Bang-bang actions (+-1, and +-3, clipped to the box) with tau_inner != tau_outer,
    including an instantaneous chamber (tau = 0) and a slow one (10 s): each step
    p_new = c + (p_old - c) exp(-dt / tau) (p_new = c for tau = 0), c the clipped command
    of that step by the documented linear map, all computed here from the documented
    start. Measured: exactly equal; rtol 1e-9, atol 1e-9 of 101 kPa."""
    env = gym.make(env_id, tau_inner=tau_inner, tau_outer=tau_outer)
    n = apam_count(env_id)
    _, info = env.reset(seed=0)
    pressure = np.tile(START_PRESSURE, (n, 1))
    np.testing.assert_array_equal(info["pressures"], pressure)
    tau = np.array([tau_inner, tau_outer])
    decay = np.where(tau > 0, np.exp(-0.02 / np.where(tau > 0, tau, 1.0)), 0.0)
    rng = np.random.default_rng(11)
    for k in range(25):
        action = (rng.choice([-1.0, 1.0], 2 * n) * rng.choice([1.0, 3.0], 2 * n)).astype(np.float32)
        command = documented_command(action)
        pressure = command + (pressure - command) * decay
        *_, truncated, info = env.step(action)
        assert truncated is False and info["numerical_failure"] is False
        np.testing.assert_allclose(info["pressures"], pressure, rtol=1e-9, atol=1e-9 * 101325.0,
                                   err_msg=f"step {k}")
        if tau_inner == 0:
            np.testing.assert_array_equal(info["pressures"][:, 0], command[:, 0])


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_action_raises_value_error(bad):
    env = gym.make("apam_gym/Triangle-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([0.0, bad, 0.0, 0.0], dtype=np.float32))
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros(3, dtype=np.float32))


def test_out_of_range_actions_are_clipped_to_the_box():
    clipped, wild = gym.make("apam_gym/Triangle-v0"), gym.make("apam_gym/Triangle-v0")
    clipped.reset(seed=0)
    wild.reset(seed=0)
    for _ in range(3):
        a = clipped.step(np.array([1.0, -1.0, 1.0, 0.5], dtype=np.float32))
        b = wild.step(np.array([7.0, -3.0, 1.5, 0.5], dtype=np.float32))
        assert_same(a, b)
