"""Extreme pressures: the largest pressure difference near the taut end, full vacuum
collapse, and the inflated beam and back (``run_episode``'s checks, harness.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.model.actuator import VACUUM_PA, Apam
from apam_gym.model.pneumatics import MATERIALS
from tests.sim.stress.harness import IDS, LENGTH_TOLERANCE, actions_for, constant, make, run_episode


def _inner_for_rest_length(apam: Apam, p_out: float, inner_max: float, fraction: float) -> float:
    """The p_in in (0, min(p_out, inner_max)) whose rest length is fraction * cells * L0.

    With 0 < p_in < p_out the rest length rises from L_crit (p_in = 0) to cells * L0
    (p_in -> p_out), so the largest p_out - p_in with the cells that near L0 is reached
    with p_out at its maximum and this p_in.
    """
    top = min(p_out, inner_max)
    target = fraction * apam.max_length
    return brentq(lambda p: apam.rest_length(p, p_out) - target, 0.0, top * (1 - 1e-12),
                  xtol=1e-9, rtol=1e-14)


@pytest.mark.parametrize(("env_id", "fraction", "material"),
                         [(env_id, 0.99, material) for env_id in IDS
                          for material in ("ldpe", "reinforced_nylon")]
                         + [(env_id, 0.999, "ldpe") for env_id in ("Single", "Triangle")])
def test_largest_pressure_difference_near_taut(env_id, fraction, material):
    """Pressures whose rest length is within 1 % (0.1 %) of cells * L0 with the largest
    p_out - p_in that allows it, held; then the inner chamber to vacuum with the outer at
    its maximum (the largest difference of all) from that stiff, nearly taut state."""
    env = make(env_id, material=material)
    limits = MATERIALS[material]
    apam = env.scene.apam_models[0]
    p_in = _inner_for_rest_length(apam, limits.outer_max, limits.inner_max, fraction)
    assert apam.rest_length(p_in, limits.outer_max) == pytest.approx(
        fraction * apam.max_length, rel=1e-9)
    near_taut = actions_for(env, p_in, limits.outer_max)
    widest = actions_for(env, VACUUM_PA, limits.outer_max)
    run = run_episode(env, 120, lambda t: near_taut if t < 80 else widest)
    # The case did what it says: the longest member reached the taut end.
    longest = max(np.max(lengths / env.world.max_lengths) for lengths in run.lengths[:80])
    assert longest > 0.95
    assert run.max_substeps > 1


@pytest.mark.parametrize("env_id", IDS)
def test_full_vacuum_collapse(env_id):
    """Full vacuum inside and 0 Pa outside: every member pulls toward its disk stack."""
    env = make(env_id, inner_min=VACUUM_PA)
    run = run_episode(env, 100, constant(-np.ones(env.action_space.shape)))
    assert np.allclose(run.last_info["pressures"], [[VACUUM_PA, 0.0]] * env.pneumatics.n,
                       rtol=1e-3)
    if env_id == "Single":  # nothing holds it up: it collapses onto the disk stack
        assert run.lengths[-1][0] == pytest.approx(env.world.min_lengths[0],
                                                   rel=LENGTH_TOLERANCE)


@pytest.mark.parametrize("period", [1, 5])
@pytest.mark.parametrize("env_id", IDS)
def test_inflated_beam_and_back(env_id, period):
    """p_in > p_out (an inflated beam pushing) and back to p_in < p_out, alternating."""
    env = make(env_id)
    n = env.pneumatics.n
    inflated = np.tile([1.0, -1.0], n)  # p_in = max, p_out = 0
    pulled = np.tile([-1.0, 1.0], n)  # p_in = vacuum, p_out = max
    run_episode(env, 80, lambda t: inflated if (t // period) % 2 == 0 else pulled)
