"""Energy without damping and the damping's dissipation, by the energy ledger
(harness.py), and the adaptive substeps' frequency bound against every frequency the
step can reach."""

from __future__ import annotations

import math

import numpy as np
import pytest

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.sim.stability import step_bounds
from tests.sim.stress.harness import IDS, EnergyLedger, actions_for, make


def _held_oscillation(env_id: str, damping: float, integrator: str = "adaptive") -> EnergyLedger:
    """60 steps of held pressures (tau = 0) from the start, away from the length limits:
    the truss swings about its rest state. At 150 fixed substeps per step (h omega about
    0.05): the leapfrog's bounded energy error scales as (h omega)^2, and the default
    adaptive substeps (h omega_max = STABILITY_MARGIN = 0.2 against a bound above omega)
    would make it 2e-4 of the swing a step, the size of the pumping these tests must
    catch. On either integrator (the ledger reads both through the batch's loop on
    pymunk's API)."""
    env = make(env_id, integrator, damping=damping, tau_inner=0.0, tau_outer=0.0, load="none", substeps=150)
    held = actions_for(env, 2_000.0, 12_000.0)
    env.reset(seed=0)
    ledger = EnergyLedger(env, track_damping=True)
    ledger.attach()
    for _ in range(60):
        *_, truncated, info = env.step(held)
        assert not truncated
        assert np.all(info["lengths"] > env.world.min_lengths) and np.all(info["lengths"] < env.world.max_lengths)
    return ledger


@pytest.mark.parametrize("integrator", ["adaptive", "batch"])
@pytest.mark.parametrize("env_id", ["Single", "Triangle", "Tripod"])
def test_energy_is_conserved_without_damping(env_id, integrator):
    """No damping, pressures held, no limit reached: the mechanical energy is conserved, up
    to the leapfrog's bounded energy error, which does not drift. Measured: |D| per step
    below 8e-7 of the swing's kinetic energy, and the energy after 60 steps within 3e-7 of
    it, on both integrators at these fixed substeps (1.5e-7 to 7.3e-7 a step, as the
    Python World the adaptive integrator was before); an integrator that pumps or bleeds 1e-4 of the energy a step
    fails both by orders of magnitude."""
    ledger = _held_oscillation(env_id, damping=0.0, integrator=integrator)
    dissipation = np.array([d for d, _ in ledger.dissipation])
    swing = max(flow for _, flow in ledger.dissipation)
    assert swing > 1e-3  # it really swings
    assert np.max(np.abs(dissipation)) < 5e-5 * swing
    assert abs(np.sum(dissipation)) < 3e-5 * swing


@pytest.mark.parametrize("integrator", ["adaptive", "batch"])
@pytest.mark.parametrize("env_id", ["Single", "Triangle", "Tripod"])
def test_damping_dissipates_what_its_force_removes(env_id, integrator):
    """With damping c on, pressures held and no limit reached, the energy lost each step is
    the damping's dissipation, the integral of c (dL/dt)^2 (summed here over the substeps
    from the synchronous velocities): a damping force integrated with the wrong weight, or
    acting on the wrong velocity, breaks the equality. Measured agreement: 2e-5 to 6e-5
    relative (the rectangle rule over the substeps, and the energy error of the undamped
    case)."""
    ledger = _held_oscillation(env_id, damping=5.0, integrator=integrator)
    lost = sum(d for d, _ in ledger.dissipation)
    assert lost > 1e-3  # the swing really decays
    assert lost == pytest.approx(ledger.damping_loss, rel=5e-4)


@pytest.mark.parametrize("env_id", IDS)
def test_adaptive_frequency_bound_is_above_every_frequency_the_step_can_reach(env_id):
    """``TrussWorld.omega_max(command)``, which sets the adaptive substeps, is above the largest
    natural frequency of the truss at the current geometry for every chamber pressure the
    step can pass through: the corners of the box between the current pressures and the
    command (the eigenvalues of M^-1 K, K the statics tangent stiffness at those
    pressures). It is also tight: over random states its median is within 20 % of that
    frequency (measured 1.00 to 1.07x) and 1.5x or more below the Gershgorin row sums it
    replaced, 2 (K + G) / m per member end (measured 1.6 to 1.9x)."""
    from apam_gym.model.statics import stiffness_matrix

    env = make(env_id)
    world, rng = env.world, np.random.default_rng(3)
    free = list(env.scene.free_nodes)
    masses = np.repeat(world.masses[free], 2)
    start = np.array([node.position for node in env.scene.nodes])
    fixed = [i for i, node in enumerate(env.scene.nodes) if node.fixed]
    ratios, tightness = [], []
    for _ in range(60):
        positions = start + rng.normal(0, 0.01, start.shape)
        positions[fixed] = start[fixed]
        now = rng.uniform(env.pneumatics.lower, env.pneumatics.upper)
        command = rng.uniform(env.pneumatics.lower, env.pneumatics.upper)
        world.set_state(positions, np.zeros_like(positions), now)
        lengths = world.lengths()
        if np.any(lengths < world.min_lengths) or np.any(lengths > world.max_lengths):
            continue
        bound = world.omega_max(command)
        largest = 0.0
        for inner in (now[:, 0], command[:, 0]):
            for outer in (now[:, 1], command[:, 1]):
                world.pressures = np.column_stack([inner, outer])
                tension, stiffness = world.tensions_and_stiffnesses(lengths)
                K = stiffness_matrix(positions, world.members, free, stiffness, tension)
                omega = np.sqrt(np.max(np.abs(np.linalg.eigvalsh(K / np.sqrt(np.outer(masses, masses))))))
                largest = max(largest, float(omega))
        world.pressures = now
        _, stiffnesses, _ = step_bounds(world.tables, command, positions.tolist(), world.pressures)
        rate = np.zeros(len(env.scene.nodes))
        for (a, b), k in zip(world.members.tolist(), stiffnesses, strict=True):
            rate[a] += 2 * k
            rate[b] += 2 * k
        gershgorin = math.sqrt(max(rate[i] / env.scene.nodes[i].mass for i in free))
        assert largest <= bound * (1 + 1e-9)
        assert bound <= gershgorin * (1 + 1e-9)
        ratios.append(gershgorin / bound)
        tightness.append(bound / largest)
    assert len(ratios) >= 20
    assert np.median(ratios) >= 1.5
    assert np.median(tightness) <= 1.2
