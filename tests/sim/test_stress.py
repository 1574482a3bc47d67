"""Stress tests of the simulation: extreme pressures, masses, time constants, loads,
singular configurations and random scenes (docs/architecture.md section 4).

Every case runs episodes through ``run_episode``, which checks after every ``reset`` and
``step`` that

* no NaN or inf appears anywhere in the observation (flat array or Dict) or in ``info``
  (recursively, including ``reward_terms``), and the reward is finite; the one exception
  is ``info["apex_stiffness"] = inf``, documented for a direction constraints (a guide, a
  member on a length limit, the ground) hold rigidly;
* every APAM length lies within its hard limits ``[cells * min_cell_length, cells * L0]``
  up to ``LENGTH_TOLERANCE`` of its stroke: a tenth of the simulator's own failure
  threshold (``world.LIMIT_TOLERANCE``), so this check can fire where the simulator's
  cannot; and on a scene with a ground, no free node is below it by more than
  ``LENGTH_TOLERANCE`` of the smallest stroke of the scene's APAMs;
* every chamber pressure lies within its chamber's limits;
* the step's energy balance (``EnergyLedger``): the mechanical energy (kinetic, gravity,
  load and every member's potential at its current pressures) changes by the work the
  pressures do and less the dissipation of damping and inelastic limits, which cannot be
  negative: energy created beyond ``ENERGY_RTOL`` of the step's energy flow is a fault;

and no exception escapes. A numerical failure (truncation with ``info["numerical_failure"]``
and a ``failure_reason``) is accepted only in the cases that say so; it is a failure for
ordinary actions on the shipped scenes and on random valid scenes.

Run with ``-s`` to see the worst length violation, the worst energy created and the
largest substep count met over the run (printed when the module finishes).
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import gymnasium as gym
import numpy as np
import pymunk
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.envs.apam_env import ApamEnv
from apam_gym.model.actuator import VACUUM_PA, Apam
from apam_gym.model.pneumatics import MATERIALS
from apam_gym.scene import scene_from_dict
from apam_gym.sim.world import ADAPTIVE_CHUNKS, LIMIT_TOLERANCE, World

IDS = ("Single", "Triangle", "Tripod", "Tower")

# Tolerance on the hard length limits, as a fraction of the member's stroke (max - min
# length). pymunk's SlideJoint is a soft, velocity-level constraint: it acts once the limit
# is violated and removes the error at its bias rate, so a member resting on a limit sits
# a little beyond it, and at an impact a member passes it by one substep's motion. The
# world keeps that within MOTION_FRACTION (2e-4) of the stroke by its substeps, and projects
# a member back onto its limit past that. Measured over this module (-s prints it): 2.0e-4
# of the stroke at most (test_extreme_loads, a 500 N apex load). 2e-3 is a tenth of the
# simulator's own failure threshold (LIMIT_TOLERANCE, 2 %): a joint giving way, or a
# projection that does not, fails here long before the simulator calls it a failure.
LENGTH_TOLERANCE = 2e-3
assert LENGTH_TOLERANCE <= LIMIT_TOLERANCE / 10
# Pressures come from an exact, clipped first-order response: they must lie within
# the chamber limits up to rounding.
PRESSURE_TOLERANCE = 1e-9  # relative to the chamber's range
# Energy created in one env step, beyond ENERGY_ATOL + ENERGY_RTOL * (the step's energy
# flow: the kinetic energies at both ends plus |the pressure work|), is a fault. Measured
# on 200 bang-bang steps of every scene: with damping off 0.53 % of the flow at worst
# (leapfrog's energy error, and the joints' bias velocity), with damping on nothing beyond
# 1.6e-5 J (a joint's bias lifting a 200 g mass that rests on its disk stack by 4 um).
ENERGY_RTOL = 0.01
ENERGY_ATOL = 1e-4  # J
VOLUME_SAMPLES = 100_001  # lengths of the ledger's volume table per member

REQUIRED_INFO = ("apex_position", "target", "apex_error", "apex_stiffness", "pressures",
                 "lengths", "tensions", "load", "substeps", "reward_terms",
                 "numerical_failure")


# -- statistics reported at the end of the module ------------------------------------------

@dataclass
class _Worst:
    value: float = -math.inf
    where: str = ""

    def update(self, value: float) -> None:
        if value > self.value:
            self.value = float(value)
            self.where = os.environ.get("PYTEST_CURRENT_TEST", "?").split(" ")[0]


STATS = {
    "length beyond a limit (fraction of the stroke)": _Worst(),
    "depth below the ground (fraction of the smallest stroke)": _Worst(),
    "energy created (fraction of its allowance, ENERGY_ATOL + ENERGY_RTOL * flow + give)": _Worst(),
    "substeps": _Worst(),
}


@pytest.fixture(scope="module", autouse=True)
def _report_stats(request):
    yield
    capture = request.config.pluginmanager.getplugin("capturemanager")
    with capture.global_and_fixture_disabled():
        print("\nstress statistics:")
        for name, worst in STATS.items():
            print(f"  worst {name}: {worst.value:.6g}  ({worst.where})")


# -- the energy balance ---------------------------------------------------------------------

class EnergyLedger:
    """The energy balance of every env step of an env's World.

    E = kinetic + gravity (-m g . x) + load (-F . x_apex, the step's load) + sum over APAMs
    of U(L; p) = integral of T dL from the disk stack: with T = -p_in A + g dV_out/dL and
    g = min(p_in - p_out, 0) (paper eq. 4), U = -p_in A (L - L_min) + g (V_out(L) - V_out(L_min)),
    from the exact model's volume (``Apam.outer_volume``), continued above the taut length
    as the simulator continues the tension (value and slope). L is clamped to the limits:
    the disk stack and the taut membrane are rigid, so a soft joint's give does no work
    in its own member. It moves the nodes, though: a member pressed a depth d beyond its
    limit (a node into the ground) has let the other forces do work on the way, which
    the joint's position correction later takes back: the forces along the member other
    than its own tension, ``R - T`` at the disk stack and ``R + T`` at the taut limit for
    a reaction R (at rest they balance the two), ``R`` in the ground. So E also holds
    that give, ``(R -+ T) d`` summed over the joints and contacts acting (R from pymunk's
    impulse of the last substep over its length): without it, a 10 um arrival overshoot
    on the tripod's disk stack under a 135 N press returned 7e-4 J in the next step,
    from nowhere. One substep's impulse is a noisy measure of the press (86 N, then 120
    N there): the give is known to within the change of its force over the step times
    the larger depth, which the step's allowance adds (``give_uncertainty``), up to
    ENERGY_RTOL of the step's flow (so an impact's impulse, however large, cannot widen
    the allowance beyond twice its relative part; measured worst 0.60 of the
    allowance in the 1,000-step soaks).
    The pressures do work at fixed lengths: ``W = sum over substeps of U(L; p_k) -
    U(L; p_k-1)`` (read at every substep, from the pressures the simulator applied). The
    dissipation ``D = W - (E_end - E_start)`` of damping and inelastic limits is >= 0.

    Kinetic energy uses the velocity at the positions' time: the mean of the leapfrog's
    half-step velocities on either side (the reported velocities are half a substep ahead).
    Installed by wrapping the World's ``step`` and its space's ``step``; ``attach`` again
    after a reset, which builds a new World.
    """

    def __init__(self, env, track_damping: bool = False) -> None:
        self.env = env.unwrapped
        self.track_damping = track_damping  # sum h c (dL/dt)^2 too (costs a velocity read a substep)
        self.world = None
        self.dissipation: list[tuple[float, float]] = []  # (D, energy flow) per step
        self.give_uncertainty: list[float] = []  # J per step (class docstring)

    def attach(self) -> None:
        world = self.env.world
        if world is self.world:
            return
        assert type(world) is World, "the ledger observes World's substeps: integrator='adaptive'"
        self.world = world
        scene = self.env.scene
        self.apams = scene.apam_models
        self.volume_tables = [(grid, apam.outer_volume(grid)) for apam, member in zip(self.apams, scene.apams,
                                                                                        strict=True)
                              for grid in [np.linspace(member.actuator.min_length, member.actuator.max_length,
                                                       VOLUME_SAMPLES)]]
        self.members = np.array([m.nodes for m in scene.apams])
        self.low = np.array([m.actuator.min_length for m in scene.apams])
        self.high = np.array([m.actuator.max_length for m in scene.apams])
        self.taut = np.array([a.cells * a.membrane_length * (1 - world.taut_margin) for a in self.apams])
        self.area = np.array([a.area for a in self.apams])
        self.volume_low = self._exact_volume(self.low)
        self.volume_taut = self._exact_volume(self.taut)
        self.slope_taut = np.array([a.d_outer_volume(L) for a, L in zip(self.apams, self.taut, strict=True)])
        self.curvature_taut = np.array([a.d2_outer_volume(L) for a, L in zip(self.apams, self.taut,
                                                                              strict=True)])
        self.mass = np.array([0.0 if node.fixed else node.mass for node in scene.nodes])
        self.damping = np.array([m.actuator.damping for m in scene.apams])
        self.damping_loss = 0.0  # sum of h c (dL/dt)^2 over every substep: the damping's share of D
        self.gravity = np.zeros(2) if scene.gravity is None else np.array(scene.gravity)
        space_step, world_step = world.space.step, world.step

        def substep(h: float) -> None:
            if self.track_damping:
                before = self._state()[1]
            space_step(h)
            positions, velocities = self._state()
            if self.track_damping:
                synchronous = (before + velocities) / 2
                delta = positions[self.members[:, 1]] - positions[self.members[:, 0]]
                units = delta / np.hypot(delta[:, 0], delta[:, 1])[:, None]
                rates = np.sum(units * (synchronous[self.members[:, 1]] - synchronous[self.members[:, 0]]),
                               axis=1)
                self.damping_loss += h * float(np.sum(self.damping * rates**2))
            lengths = self._lengths(positions)
            pressures = self._substep_pressures()
            # the work of the pressure change at fixed lengths: U is linear in p_in and g
            excess = self._volume(lengths) - self.volume_low
            for i, ((p_in, p_out), (q_in, q_out)) in enumerate(zip(pressures, self.pressures, strict=True)):
                gap_change = min(p_in - p_out, 0.0) - min(q_in - q_out, 0.0)
                self.work += (-(p_in - q_in) * self.area[i] * (lengths[i] - self.low[i])
                              + gap_change * excess[i])
            self.pressures = pressures

        def step(command, pneumatics):
            self.pressures, self.work = world.pressures.tolist(), 0.0
            kinetic_start, energy_start, give_start = self._energy()
            report = world_step(command, pneumatics)
            if report.failure is None:
                kinetic_end, energy_end, give_end = self._energy()
                self.dissipation.append((self.work - (energy_end - energy_start),
                                         kinetic_start + kinetic_end + abs(self.work)))
                flow = self.dissipation[-1][1]
                self.give_uncertainty.append(min(sum(
                    abs(give_end.get(k, (0.0, 0.0))[0] - give_start.get(k, (0.0, 0.0))[0])
                    * max(give_end.get(k, (0.0, 0.0))[1], give_start.get(k, (0.0, 0.0))[1])
                    for k in give_start.keys() | give_end.keys()), ENERGY_RTOL * flow))
            return report

        world.space.step = substep
        world.step = step

    # World's state within a step and its leapfrog's last substep (the ledger holds the
    # adaptive World: ``make``)
    def _state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.world.positions(), self.world.velocities()

    def _substep_pressures(self) -> list:
        return self.world._substep_pressures

    def _substep_length(self) -> float:
        return self.world._substep_length

    def _free_bodies(self) -> list:
        return list(self.world.space.bodies)  # (World's bodies are its free nodes', in order)

    def _last_kick(self):
        """The last substep's velocity change per free node, or None (an impact, a fresh start)."""
        return self.world._last_kick if self.world._kick_step is not None else None

    def _exact_volume(self, lengths: np.ndarray) -> np.ndarray:
        """V_out of every member, interpolated in a table of the exact model's values at
        VOLUME_SAMPLES lengths over its stroke (the substeps are many: the exact model per
        substep would cost more than the simulation). Linear interpolation is good to
        V'' dL^2 / 8: below 1e-9 of the volume's range."""
        return np.array([np.interp(L, *table) for L, table in zip(lengths, self.volume_tables, strict=True)])

    def _lengths(self, positions: np.ndarray) -> np.ndarray:
        delta = positions[self.members[:, 1]] - positions[self.members[:, 0]]
        return np.clip(np.hypot(delta[:, 0], delta[:, 1]), self.low, self.high)

    def _volume(self, lengths: np.ndarray) -> np.ndarray:
        """V_out as the simulator's tension integrates it: exact, continued above taut."""
        beyond = lengths - self.taut
        return np.where(beyond > 0, self.volume_taut + self.slope_taut * beyond
                        + 0.5 * self.curvature_taut * beyond**2, self._exact_volume(lengths))

    def _potential(self, lengths: np.ndarray, volume: np.ndarray, pressures: np.ndarray) -> np.ndarray:
        gap = np.minimum(pressures[:, 0] - pressures[:, 1], 0.0)
        return -pressures[:, 0] * self.area * (lengths - self.low) + gap * (volume - self.volume_low)

    def _energy(self) -> tuple[float, float, dict]:
        world = self.world
        positions = world.positions()
        kinetic = 0.5 * float(np.sum(self.mass[:, None] * self._synchronous_velocities()**2))
        weight = -float(np.sum(self.mass * (positions @ self.gravity)))
        load = -float(world.external_force @ positions[self.env.scene.apex])
        lengths = self._lengths(positions)
        members = float(np.sum(self._potential(lengths, self._volume(lengths), world.pressures)))
        gives = self._give(positions)
        give = sum(force * depth for force, depth in gives.values())
        return kinetic, kinetic + weight + load + members + give, gives

    def _give(self, positions: np.ndarray) -> dict:
        """(force, depth) of every length limit and ground contact acting (the class
        docstring), by ("limit", member) or ("ground", node)."""
        world = self.world
        h = self._substep_length()
        if h <= 0:
            return {}
        delta = positions[self.members[:, 1]] - positions[self.members[:, 0]]
        lengths = np.hypot(delta[:, 0], delta[:, 1])
        tensions, _ = world.tensions_and_stiffnesses(lengths)
        limits = [c for c in world.space.constraints if isinstance(c, pymunk.SlideJoint)]
        give = {}
        for i, (joint, L, low, high, tension) in enumerate(zip(limits, lengths, self.low, self.high,
                                                               tensions, strict=True)):
            if L < low:
                give["limit", i] = (joint.impulse / h - tension, low - L)
            elif L > high:
                give["limit", i] = (joint.impulse / h + tension, L - high)
        ground = self.env.scene.ground
        if ground is not None:
            for node, body in zip(world.free, self._free_bodies(), strict=True):
                d = ground - positions[node, 1]
                if d > 0:
                    arbiters = []
                    body.each_arbiter(arbiters.append)
                    impulse = sum(abs(arbiter.total_impulse.y) for arbiter in arbiters)
                    give["ground", node] = (impulse / h, d)
        return give

    def _synchronous_velocities(self) -> np.ndarray:
        """Node velocities at the positions' time: the leapfrog's velocities are half a
        substep ahead, by half the last substep's kick (which the world keeps; None after
        an impact, where the velocities are taken as they are)."""
        world = self.world
        velocities = world.velocities()
        kick = self._last_kick()
        if kick is not None:
            for node, (kx, ky) in zip(world.free, kick, strict=True):
                velocities[node] -= (kx / 2, ky / 2)
        return velocities

    def check_last_step(self) -> None:
        """The last step created no energy beyond ENERGY_ATOL + ENERGY_RTOL * its flow
        (+ the uncertainty of the joints' give)."""
        if not self.dissipation:
            return
        dissipation, flow = self.dissipation[-1]
        allowance = ENERGY_ATOL + ENERGY_RTOL * flow + self.give_uncertainty[-1]
        STATS["energy created (fraction of its allowance, ENERGY_ATOL + ENERGY_RTOL * flow + give)"].update(
            -dissipation / allowance)
        assert dissipation >= -allowance, (
            f"the step created {-dissipation:.6g} J of energy (energy flow {flow:.6g} J)")


# -- the checker ---------------------------------------------------------------------------

def _non_finite(value, path: str = "") -> list[str]:
    """Paths of every non-finite float inside ``value`` (dicts, sequences, arrays)."""
    if isinstance(value, dict):
        return [p for k, v in value.items() for p in _non_finite(v, f"{path}[{k!r}]")]
    if isinstance(value, (list, tuple)):
        return [p for i, v in enumerate(value) for p in _non_finite(v, f"{path}[{i}]")]
    if isinstance(value, np.ndarray):
        if value.dtype == object:
            return [p for i, v in enumerate(value.ravel()) for p in _non_finite(v, f"{path}[{i}]")]
        if np.issubdtype(value.dtype, np.number) and not np.all(np.isfinite(value)):
            return [f"{path}={value!r}"]
        return []
    if isinstance(value, (bool, np.bool_, str, type(None))):
        return []
    if isinstance(value, numbers.Number):
        return [] if math.isfinite(float(value)) else [f"{path}={value!r}"]
    raise AssertionError(f"unexpected type {type(value).__name__} at {path}: {value!r}")


def assert_sane(env, obs, info, reward: float | None = None) -> None:
    """The checks every stress case makes after every reset and step (module docstring)."""
    env = env.unwrapped
    world = env.world
    # the one documented infinity: the apex stiffness along a direction constraints hold
    stiffness = info.get("apex_stiffness")
    rigid = isinstance(stiffness, float) and stiffness == math.inf
    bad = _non_finite(obs, "obs") + _non_finite({**info, "apex_stiffness": 0.0} if rigid else info,
                                                "info")
    assert not bad, f"non-finite values: {bad}"
    assert env.observation_space.contains(obs) or _shape_matches(env.observation_space, obs), (
        f"observation {obs!r} does not fit {env.observation_space}")
    if reward is not None:
        assert math.isfinite(reward), f"reward {reward!r}"
    missing = [key for key in REQUIRED_INFO if key not in info]
    assert not missing, f"info lacks {missing}"
    if info["numerical_failure"]:
        reason = info.get("failure_reason")
        assert isinstance(reason, str) and reason, f"failure without a reason: {reason!r}"
    assert isinstance(info["substeps"], int) and info["substeps"] >= 0
    if env.scene.substeps == 0:
        assert info["substeps"] <= env.scene.max_substeps, info["substeps"]
    STATS["substeps"].update(info["substeps"])

    lengths = np.asarray(info["lengths"])
    low = np.array([m.actuator.min_length for m in env.scene.apams])
    high = np.array([m.actuator.max_length for m in env.scene.apams])
    beyond = float(np.max(np.maximum(lengths - high, low - lengths) / (high - low)))
    STATS["length beyond a limit (fraction of the stroke)"].update(beyond)
    assert beyond <= LENGTH_TOLERANCE, (
        f"lengths {lengths} outside [{low}, {high}] by {beyond:.4g} of the stroke")
    np.testing.assert_allclose(lengths, world.lengths(), rtol=1e-12, atol=1e-15)
    if env.scene.ground is not None:
        heights = world.positions()[list(env.scene.free_nodes), 1]
        depth = float(np.max(env.scene.ground - heights)) / float(np.min(high - low))
        STATS["depth below the ground (fraction of the smallest stroke)"].update(depth)
        assert depth <= LENGTH_TOLERANCE, f"free nodes at heights {heights}: below the ground"

    pressures = np.asarray(info["pressures"])
    span = env.pneumatics.upper - env.pneumatics.lower
    slack = PRESSURE_TOLERANCE * span
    assert pressures.shape == env.pneumatics.lower.shape
    assert np.all(pressures >= env.pneumatics.lower - slack), pressures
    assert np.all(pressures <= env.pneumatics.upper + slack), pressures


def _shape_matches(space: gym.Space, obs) -> bool:
    """Shapes agree (contains() also fails on dtype, which is not what is checked here)."""
    if isinstance(space, gym.spaces.Dict):
        return set(space.spaces) == set(obs) and all(
            _shape_matches(space[k], obs[k]) for k in space.spaces)
    return np.shape(obs) == space.shape


# -- running episodes ----------------------------------------------------------------------

@dataclass
class Run:
    """What an episode did: per-step substeps, apex positions, lengths; the failure."""

    substeps: list[int] = field(default_factory=list)
    apex: list[np.ndarray] = field(default_factory=list)
    lengths: list[np.ndarray] = field(default_factory=list)
    stiffness: list[float] = field(default_factory=list)
    lowest: list[float] = field(default_factory=list)  # height of the lowest free node
    failure: str | None = None
    last_info: dict | None = None

    @property
    def max_substeps(self) -> int:
        return max(self.substeps, default=0)


Policy = Callable[[int], np.ndarray]


def run_episode(env, steps: int, policy: Policy, *, seed: int = 0,
                allow_failure: bool = False, energy: bool = True) -> Run:
    """Reset (seeded) and step ``steps`` times with ``policy(t)``, checking everything
    (``assert_sane`` and the energy balance of every step).

    ``env`` should be unwrapped (no TimeLimit) for runs longer than the registered limit.
    A numerical failure ends the run; unless ``allow_failure`` it fails the test. The
    energy balance reads every substep and costs about as much as the simulation:
    ``energy=False`` leaves it out where the substeps run to the thousands per step (1 g
    nodes, 500 N loads, random scenes), which the other checks still cover; the 1,000-step
    soaks carry it through every extreme.
    """
    obs, info = env.reset(seed=seed)
    assert_sane(env, obs, info)
    ledger = EnergyLedger(env) if energy else None
    if ledger:
        ledger.attach()
    run = Run()
    for t in range(steps):
        action = policy(t)
        obs, reward, terminated, truncated, info = env.step(action)
        try:
            assert_sane(env, obs, info, reward)
            if ledger:
                ledger.check_last_step()
        except AssertionError as error:
            raise AssertionError(f"after step {t} (reset seed {seed}, action "
                                 f"{np.asarray(action).tolist()}): {error}") from None
        assert terminated is False
        run.substeps.append(info["substeps"])
        run.apex.append(info["apex_position"])
        run.lengths.append(info["lengths"])
        run.stiffness.append(info["apex_stiffness"])
        run.lowest.append(float(np.min(env.unwrapped.world.positions()[list(env.unwrapped.scene.free_nodes), 1])))
        run.last_info = info
        if info["numerical_failure"]:
            assert truncated is True
            run.failure = f"step {t}: {info['failure_reason']}"
            assert allow_failure, f"numerical failure at {run.failure}"
            break
        assert truncated is False, f"truncated at step {t} without a numerical failure"
    return run


def make(env_id: str, integrator: str = "adaptive", **kwargs) -> ApamEnv:
    """The registered env, unwrapped (no TimeLimit, no checker), with overrides, on World's
    adaptive substeps unless told otherwise: the energy balance holds the adaptive World
    to ``ENERGY_RTOL``. The batch engine (``integrator="batch"``, gym.make's default and
    the vector env's) runs the same extremes in ``test_extremes_on_the_batch_engine``."""
    return gym.make(f"apam_gym/{env_id}-v0", integrator=integrator, **kwargs).unwrapped


def bang_bang(env, seed: int) -> Policy:
    """Actions drawn from {-1, +1}^(2 n) at random every step (seeded)."""
    rng = np.random.default_rng(seed)
    shape = env.action_space.shape
    return lambda t: rng.choice([-1.0, 1.0], size=shape)


def constant(action) -> Policy:
    action = np.asarray(action, dtype=float)
    return lambda t: action


def actions_for(env, p_in, p_out) -> np.ndarray:
    """The action commanding (p_in, p_out) (Pa) to every APAM."""
    n = env.unwrapped.pneumatics.n
    command = np.column_stack([np.broadcast_to(p_in, n), np.broadcast_to(p_out, n)])
    return env.unwrapped.pneumatics.action_from_command(command)


def write_scene(tmp_path: Path, name: str, nodes: list[dict], apams: list[dict],
                gravity=(0.0, -9.81), **extra) -> str:
    data = {"name": name, "apex": "apex", "nodes": nodes, "apams": apams,
            "gravity": None if gravity is None else list(gravity), **extra}
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return str(path)


# -- bang-bang on every id -----------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("env_id", IDS)
def test_bang_bang_1000_steps(env_id):
    """Random corners of the action box every step for 1,000 steps (20 s simulated), every
    step's energy balance, lengths and ground checked (``run_episode``). The run must
    really be violent: members reach both limits, and a scene with a ground lands on it."""
    env = make(env_id)
    run = run_episode(env, 1_000, bang_bang(env, seed=1), seed=1)
    lengths = np.array(run.lengths)
    low, high = env.world.min_lengths, env.world.max_lengths
    stroke = high - low
    assert np.any(lengths >= high - 1e-3 * stroke) and np.any(lengths <= low + 1e-3 * stroke)
    if env.scene.ground is not None:
        assert min(run.lowest) <= env.scene.ground + 1e-9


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
    per cent of a step's energy flow where a member meets its taut limit (World at the
    same fixed count shows the same: measured 3.0x ``ENERGY_RTOL``'s allowance on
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


# -- pressures -----------------------------------------------------------------------------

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


# -- masses, time constants, stiffness goals -----------------------------------------------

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


# -- loads ---------------------------------------------------------------------------------

@pytest.mark.parametrize("force", [(0.0, -500.0), (0.0, 500.0), (500.0, 0.0), (-500.0, 0.0)])
@pytest.mark.parametrize("env_id", IDS)
def test_extreme_loads(env_id, force):
    """500 N on a 200 g apex (~250 times its weight): the truss collapses or over-extends
    onto its length limits and must stay there; bang-bang actions meanwhile."""
    env = make(env_id, load="constant", load_force=force)
    run = run_episode(env, 60, bang_bang(env, seed=6), seed=6, energy=False)
    np.testing.assert_array_equal(run.last_info["load"], force)


# -- singular configurations ---------------------------------------------------------------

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


# -- random scenes -------------------------------------------------------------------------

@st.composite
def actuator_specs(draw) -> dict:
    """An ActuatorSpec mapping anywhere in the schema's ranges (valid by construction)."""
    radius = draw(st.floats(0.005, 0.1))
    membrane_length = radius * draw(st.floats(0.05, 0.999))  # < 2 R
    min_cell_length = 2 * membrane_length / math.pi * draw(st.floats(0.02, 0.98))
    spec = {
        "radius": radius,
        "membrane_length": membrane_length,
        "cells": draw(st.integers(1, 6)),
        "min_cell_length": min_cell_length,
        "material": draw(st.sampled_from(sorted(MATERIALS))),
        "tau_inner": draw(st.one_of(st.just(0.0), st.floats(0.0, 10.0))),
        "tau_outer": draw(st.one_of(st.just(0.0), st.floats(0.0, 10.0))),
        "damping": draw(st.one_of(st.just(0.0), st.floats(0.0, 100.0))),
    }
    if draw(st.booleans()):
        spec["inner_min"] = draw(st.floats(VACUUM_PA, -1e3))
    return spec


@st.composite
def triangle_scenes(draw) -> dict:
    """A triangle-like scene: two grounded base nodes and an apex on two APAMs, the
    positions built from member lengths drawn inside each member's limits."""
    specs = [draw(actuator_specs()), draw(actuator_specs())]
    lengths = []
    for spec in specs:
        low = spec["cells"] * spec["min_cell_length"]
        high = spec["cells"] * spec["membrane_length"]
        lengths.append(low + (high - low) * draw(st.floats(0.01, 0.99)))
    a, b = lengths
    # Base width strictly inside the triangle inequality |a - b| < w < a + b.
    width = abs(a - b) + (a + b - abs(a - b)) * draw(st.floats(0.02, 0.98))
    x = (a * a - b * b + width * width) / (2 * width)  # apex abscissa from the left node
    y = math.sqrt(max(a * a - x * x, 0.0)) * draw(st.sampled_from([1.0, -1.0]))
    gravity = draw(st.sampled_from([None, (0.0, -9.81), (0.0, 9.81), (3.0, -9.0)]))
    ground = {"ground": 0.0} if y > 0 and draw(st.booleans()) else {}
    return {
        "name": "random",
        "apex": "apex",
        "nodes": [
            {"name": "left", "position": [0.0, 0.0], "fixed": True},
            {"name": "right", "position": [width, 0.0], "fixed": True},
            {"name": "apex", "position": [x, y], "mass": draw(st.floats(1e-3, 1.0))},
        ],
        "apams": [{"nodes": ["left", "apex"], **specs[0]}, {"nodes": ["right", "apex"], **specs[1]}],
        "gravity": None if gravity is None else list(gravity),
        "time_step": draw(st.sampled_from([0.005, 0.02, 0.05])),
        **ground,
    }


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow],
          derandomize=True, database=None)
@given(data=triangle_scenes(), seed=st.integers(0, 2**16))
def test_random_scenes(data, seed):
    """Random valid scenes over the schema's ranges, 50 bang-bang steps each, without a
    numerical failure: members microns to decimetres long, 1 g to 1 kg nodes, 0 to 100
    N s/m of damping. (Before the world projected members back onto their limits, 9 of
    these 25 ended in "a length limit's joint gave way", 4 of them at step 0 or 1.)"""
    scene = scene_from_dict(data)
    env = ApamEnv(scene=scene)
    run_episode(env, 50, bang_bang(env, seed=seed), seed=seed, energy=False)


# -- energy without damping, and the damping's dissipation ---------------------------------

def _held_oscillation(env_id: str, damping: float) -> EnergyLedger:
    """60 steps of held pressures (tau = 0) from the start, away from the length limits:
    the truss swings about its rest state. At 150 fixed substeps per step (h omega about
    0.05): the leapfrog's bounded energy error scales as (h omega)^2, and the default
    adaptive substeps (h omega_max = STABILITY_MARGIN = 0.2 against a bound above omega)
    would make it 2e-4 of the swing a step, the size of the pumping these tests must
    catch."""
    env = make(env_id, damping=damping, tau_inner=0.0, tau_outer=0.0, load="none", substeps=150)
    held = actions_for(env, 2_000.0, 12_000.0)
    env.reset(seed=0)
    ledger = EnergyLedger(env, track_damping=True)
    ledger.attach()
    for _ in range(60):
        *_, truncated, info = env.step(held)
        assert not truncated
        assert np.all(info["lengths"] > env.world.min_lengths) and np.all(info["lengths"] < env.world.max_lengths)
    return ledger


@pytest.mark.parametrize("env_id", ["Single", "Triangle", "Tripod"])
def test_energy_is_conserved_without_damping(env_id):
    """No damping, pressures held, no limit reached: the mechanical energy is conserved, up
    to the leapfrog's bounded energy error, which does not drift. Measured: |D| per step
    below 8e-7 of the swing's kinetic energy, and the energy after 60 steps within 3e-7 of
    it; an integrator that pumps or bleeds 1e-4 of the energy a step
    fails both by orders of magnitude."""
    ledger = _held_oscillation(env_id, damping=0.0)
    dissipation = np.array([d for d, _ in ledger.dissipation])
    swing = max(flow for _, flow in ledger.dissipation)
    assert swing > 1e-3  # it really swings
    assert np.max(np.abs(dissipation)) < 5e-5 * swing
    assert abs(np.sum(dissipation)) < 3e-5 * swing


@pytest.mark.parametrize("env_id", ["Single", "Triangle", "Tripod"])
def test_damping_dissipates_what_its_force_removes(env_id):
    """With damping c on, pressures held and no limit reached, the energy lost each step is
    the damping's dissipation, the integral of c (dL/dt)^2 (summed here over the substeps
    from the synchronous velocities): a damping force integrated with the wrong weight, or
    acting on the wrong velocity, breaks the equality. Measured agreement: 2e-5 to 6e-5
    relative (the rectangle rule over the substeps, and the energy error of the undamped
    case)."""
    ledger = _held_oscillation(env_id, damping=5.0)
    lost = sum(d for d, _ in ledger.dissipation)
    assert lost > 1e-3  # the swing really decays
    assert lost == pytest.approx(ledger.damping_loss, rel=5e-4)



@pytest.mark.parametrize("env_id", IDS)
def test_adaptive_frequency_bound_is_above_every_frequency_the_step_can_reach(env_id):
    """``World.omega_max(command)``, which sets the adaptive substeps, is above the largest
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
        _, stiffnesses, _ = world._step_bounds(command, positions.tolist())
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
