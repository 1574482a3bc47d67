"""The stress tests' harness (tests/sim/stress/): extreme pressures, masses, time constants,
loads, singular configurations and random scenes (docs/architecture.md section 4).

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
largest substep count met over each module's run (printed when it finishes: conftest.py).
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Callable
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.envs.apam_env import ApamEnv
from apam_gym.sim.single_truss import BatchedWorld
from apam_gym.sim.substep_loop import _substeps
from apam_gym.sim.truss_world import LIMIT_TOLERANCE
from tests.pymunk_substeps import substeps_through_pymunks_api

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


@dataclass
class Worst:
    value: float = -math.inf
    where: str = ""

    def update(self, value: float) -> None:
        if value > self.value:
            self.value = float(value)
            self.where = os.environ.get("PYTEST_CURRENT_TEST", "?").split(" ")[0]


STATS = {
    "length beyond a limit (fraction of the stroke)": Worst(),
    "depth below the ground (fraction of the smallest stroke)": Worst(),
    "energy created (fraction of its allowance, ENERGY_ATOL + ENERGY_RTOL * flow + give)": Worst(),
    "substeps": Worst(),
}


class EnergyLedger:
    """The energy balance of every env step of an env's world (either integrator: the
    batch engine's substep loop replaced by the same loop through pymunk's API,
    tests/pymunk_substeps.py, held to it bit for bit, whose ``space.step`` it observes).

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
    Installed by wrapping the world's ``step`` and its space's ``step``; ``attach`` again
    after a reset, which builds a new world.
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
        self._observe(world)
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

    # the world's state within a step and its leapfrog's last substep, read from the batch
    # of one it steps (its substep loop through pymunk's API: ``_observe``)
    def _observe(self, world) -> None:
        assert isinstance(world, BatchedWorld), type(world)
        batch = world.batch
        if batch.substep_loop is _substeps:
            batch.substep_loop = substeps_through_pymunks_api(batch, self.env.pneumatics.time_constant)

    def _state(self) -> tuple[np.ndarray, np.ndarray]:  # mid-step: from the bodies
        batch = self.world.batch
        positions, velocities = batch.start_positions.copy(), np.zeros_like(batch.start_positions)
        for node, body in zip(batch.free.tolist(), batch.bodies[0], strict=True):
            positions[node] = tuple(body.position - tuple(batch.origins[0]))
            velocities[node] = tuple(body.velocity)
        return positions, velocities

    def _substep_pressures(self) -> list:
        return self.world.batch.substep_pressures[0].tolist()

    def _substep_length(self) -> float:
        return self.world.batch.substep_length or 0.0

    def _free_bodies(self) -> list:
        return self.world.batch.bodies[0]

    def _last_kick(self):
        batch = self.world.batch
        accelerations, smooth = batch.kick_accelerations()
        return (accelerations[0, batch.free] * batch.substep_length).tolist() if smooth[0] else None

    def _limit_joints(self) -> list:
        return self.world.batch.joints[0][:len(self.members)]

    def _ground_impulse(self, node: int, body) -> float:
        batch = self.world.batch
        return abs(batch.ground_joints[0][batch.bodies[0].index(body)].impulse)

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
        limits = self._limit_joints()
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
                    give["ground", node] = (self._ground_impulse(node, body) / h, d)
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


def non_finite(value, path: str = "") -> list[str]:
    """Paths of every non-finite float inside ``value`` (dicts, sequences, arrays)."""
    if isinstance(value, dict):
        return [p for k, v in value.items() for p in non_finite(v, f"{path}[{k!r}]")]
    if isinstance(value, (list, tuple)):
        return [p for i, v in enumerate(value) for p in non_finite(v, f"{path}[{i}]")]
    if isinstance(value, np.ndarray):
        if value.dtype == object:
            return [p for i, v in enumerate(value.ravel()) for p in non_finite(v, f"{path}[{i}]")]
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
    bad = non_finite(obs, "obs") + non_finite({**info, "apex_stiffness": 0.0} if rigid else info,
                                                "info")
    assert not bad, f"non-finite values: {bad}"
    assert env.observation_space.contains(obs) or shape_matches(env.observation_space, obs), (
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


def shape_matches(space: gym.Space, obs) -> bool:
    """Shapes agree (contains() also fails on dtype, which is not what is checked here)."""
    if isinstance(space, gym.spaces.Dict):
        return set(space.spaces) == set(obs) and all(
            shape_matches(space[k], obs[k]) for k in space.spaces)
    return np.shape(obs) == space.shape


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
    """The registered env, unwrapped (no TimeLimit, no checker), with overrides, on the
    adaptive substeps unless told otherwise: the energy balance holds them to
    ``ENERGY_RTOL``. The default count (``integrator="batch"``, gym.make's default and the
    vector env's) runs the same extremes in ``test_extremes_on_the_batch_engine``, and its
    energy balance in tests/sim/stress/test_energy.py and test_bang_bang.py."""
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
