"""Domain randomisation: the robot an episode meets, and what its sensors and valves add.

A ``Randomization`` (the task option ``randomization``, off by default) gives each
physical parameter a range of scale factors, drawn uniformly at every reset, one robot
per truss; and, apart from the physics, Gaussian observation noise and an actuation delay:

| field            | what it scales or adds                                           | default    | allowed        |
|------------------|------------------------------------------------------------------|------------|----------------|
| `geometry`       | every APAM's disk radius R and membrane length L0 (one factor)   | (1, 1)     | within [0.5, 1.5] |
| `apex_mass`      | the apex node's mass                                             | (1, 1)     | within [0.25, 4] |
| `time_constants` | both chambers' time constants of every APAM (one factor)         | (1, 1)     | within [0.25, 4] |
| `damping`        | every APAM's axial damping                                       | (1, 1)     | within [0, 4]  |
| `position_noise` | std of the noise on the observed positions and lengths (m)       | 0          | [0, 0.01]      |
| `pressure_noise` | std of the noise on the observed chamber pressures (Pa)          | 0          | [0, 10000]     |
| `action_delay`   | env steps between an action and the commands it sets             | 0          | 0 to 50        |

One geometry factor scales R and L0 together, which keeps the cell's shape (L0 / 2R): the
tension of a cell of scale s at length l is s^2 times the nominal cell's at l / s, so a
drawn geometry scales the nominal member model's table (``MemberModel.scaled``) instead
of tabulating a new one. (A change of L0 / R is a different actuator: a scene of its own.)
The disk stack (``min_cell_length``) is not scaled, as ``apam_gym.evaluate``'s fixed
mismatches do not scale it: a drawn robot at factors f is ``gym.make`` with the scene's
values times f, bit for bit where both take the same substeps (the mismatches also leave
the damping as it is). Drawn robots need a scene whose APAMs share one actuator, as every
shipped scene's do (another is refused).

The bending device (``apam_gym/Bender-v0``) takes the same option: its cells' R and L0 for
the geometry, its end effector's mass (``tip_mass``) for the apex mass, its three
commands' time constants and its cells' gap, bend and shear damping; the position noise
on its tip's position and its cells' gaps, the pressure noise on its commands, the delay
on its commands. Its task stays the nominal device's (its targets, its observation's
origin and the gaps' scale), where a truss's observation scales its lengths by the drawn
robot's own limits.

The noise moves only the observation: the state, the reward and ``info`` are the
truss's own. (In the goal mode, ``observation_mode="goal"``, the noise is in the
``observation`` entry; ``achieved_goal``, which the reward is computed from, is the true
apex. The pressures' rows clip a noisy pressure to its chamber's range, as every
pressure observed, so a chamber held at a limit sees one-sided noise.)

The delay holds each action for ``action_delay`` steps before it reaches the chambers;
until the first one arrives the chambers hold the reset's commands.

Robots come from a generator of their own per truss (``robot_generators``): the robot of
truss k of a vector env reset with seed s is the single env's reset with seed s + k
(Gymnasium's convention for the seeds of a vector env's copies). The noise comes from one
generator per env (``noise_generator``), drawn for all its trusses at once. After a seeded
reset neither touches the env's own generator, so turning randomisation on leaves a
seed's task draws (targets, loads, goals) as they were; an unseeded first reset seeds
them from it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

__all__ = ["FACTOR_BOUNDS", "NOMINAL", "CommandDelay", "Randomization", "RobotDraw", "draw_arrays",
           "noise_generator", "robot_generators"]

# every physical factor's allowed range (a range outside it is refused, naming the field)
FACTOR_BOUNDS: dict[str, tuple[float, float]] = {
    "geometry": (0.5, 1.5), "apex_mass": (0.25, 4.0), "time_constants": (0.25, 4.0), "damping": (0.0, 4.0)}
_NOISE_BOUNDS = {"position_noise": 0.01, "pressure_noise": 1e4}
MAX_ACTION_DELAY = 50


@dataclass(frozen=True)
class RobotDraw:
    """The scale factors of one drawn robot (1 is the scene's value)."""

    geometry: float = 1.0
    apex_mass: float = 1.0
    time_constants: float = 1.0
    damping: float = 1.0

    @property
    def is_nominal(self) -> bool:
        return all(getattr(self, f.name) == 1.0 for f in fields(self))

    def scene_overrides(self, scene: Any) -> dict[str, float]:
        """The ``Scene.with_overrides`` kwargs of this robot of ``scene`` (whose APAMs share
        one actuator, as every shipped scene's): its scaled values."""
        actuator = scene.apams[0].actuator
        if any(member.actuator != actuator for member in scene.apams):
            raise ValueError(f"randomization draws robots of a scene whose APAMs share one actuator; scene "
                             f"{scene.name!r} has several (give each its own scene, or randomise none)")
        return {"radius": actuator.radius * self.geometry,
                "membrane_length": actuator.membrane_length * self.geometry,
                "apex_mass": scene.nodes[scene.apex].mass * self.apex_mass,
                "tau_inner": actuator.tau_inner * self.time_constants,
                "tau_outer": actuator.tau_outer * self.time_constants,
                "damping": actuator.damping * self.damping}

    def device_overrides(self, device: Any) -> dict[str, float]:
        """The ``BendingDevice`` fields of this robot of ``device`` (the bending device):
        its cells' R and L0, its end effector's mass (``tip_mass``, the apex mass's factor)
        and its cells' gap, bend and shear damping. (Its time constants are its pneumatics'.)"""
        return {"radius": device.radius * self.geometry, "membrane_length": device.membrane_length * self.geometry,
                "tip_mass": device.tip_mass * self.apex_mass, "gap_damping": device.gap_damping * self.damping,
                "bend_damping": device.bend_damping * self.damping,
                "shear_damping": device.shear_damping * self.damping}

    def as_dict(self) -> dict[str, float]:
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}


NOMINAL = RobotDraw()


def draw_arrays(draws: list[RobotDraw]) -> dict[str, np.ndarray]:
    """(N,) every row's factor of each parameter of ``draws`` (a vector env's info)."""
    return {f.name: np.array([getattr(d, f.name) for d in draws]) for f in fields(RobotDraw)}


def _range(name: str, value: Any) -> tuple[float, float]:
    low_bound, high_bound = FACTOR_BOUNDS[name]
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"randomization.{name} must be a pair (low, high) of scale factors within "
                         f"[{low_bound:g}, {high_bound:g}], got {value!r}") from None
    if not (math.isfinite(low) and math.isfinite(high) and low_bound <= low <= high <= high_bound):
        raise ValueError(f"randomization.{name} must satisfy {low_bound:g} <= low <= high <= {high_bound:g} "
                         f"(scale factors), got {value!r}")
    return low, high


@dataclass(frozen=True)
class Randomization:
    """The ranges and noise of domain randomisation (the module docstring's table); the
    default is none of it. ``Randomization.of`` takes a mapping of these fields (the
    ``randomization`` kwarg of ``gym.make``) and checks each, naming it."""

    geometry: tuple[float, float] = (1.0, 1.0)
    apex_mass: tuple[float, float] = (1.0, 1.0)
    time_constants: tuple[float, float] = (1.0, 1.0)
    damping: tuple[float, float] = (1.0, 1.0)
    position_noise: float = 0.0
    pressure_noise: float = 0.0
    action_delay: int = 0

    def __post_init__(self) -> None:
        for name in FACTOR_BOUNDS:
            object.__setattr__(self, name, _range(name, getattr(self, name)))
        for name, high in _NOISE_BOUNDS.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                    math.isfinite(value) and 0.0 <= value <= high):
                raise ValueError(f"randomization.{name} must be a number in [0, {high:g}], got {value!r}")
            object.__setattr__(self, name, float(value))
        delay = self.action_delay
        if isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) or not 0 <= delay <= MAX_ACTION_DELAY:
            raise ValueError(f"randomization.action_delay must be an integer in [0, {MAX_ACTION_DELAY}] env steps, "
                             f"got {delay!r}")
        object.__setattr__(self, "action_delay", int(delay))

    @classmethod
    def of(cls, value: Randomization | Mapping[str, Any] | None) -> Randomization:
        """A Randomization from itself, a mapping of its fields, or None (none)."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if not isinstance(value, Mapping):
            raise ValueError(f"randomization must be a mapping of {[f.name for f in fields(cls)]} "
                             f"or a Randomization, got {value!r}")
        unknown = set(value) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"unknown randomization field(s) {sorted(unknown)}; allowed: "
                             f"{[f.name for f in fields(cls)]}")
        return cls(**value)

    @property
    def physical(self) -> bool:
        """Whether any physical factor is drawn (a range other than exactly (1, 1))."""
        return any(getattr(self, name) != (1.0, 1.0) for name in FACTOR_BOUNDS)

    @property
    def noisy(self) -> bool:
        return self.position_noise > 0 or self.pressure_noise > 0

    @property
    def active(self) -> bool:
        return self.physical or self.noisy or self.action_delay > 0

    def draw(self, rng: np.random.Generator) -> RobotDraw:
        """One robot: every factor uniform in its range (the same four draws whatever the
        ranges, so a seed's later draws do not depend on which ranges are set)."""
        return RobotDraw(*(float(rng.uniform(*getattr(self, name))) for name in FACTOR_BOUNDS))

    def stiffest(self) -> RobotDraw:
        """The corner of the ranges with the highest frequencies: the largest geometry
        (member stiffness scales with it) on the lightest apex. The substeps of every
        drawn robot are this one's (damping, integrated exactly, and the chambers do not
        bound the substep)."""
        return RobotDraw(geometry=self.geometry[1], apex_mass=self.apex_mass[0])

    def noise(self, rng: np.random.Generator, positions: np.ndarray, lengths: np.ndarray,
              pressures: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Noisy copies of observed positions, lengths (m) and pressures (Pa): positions and
        lengths with ``position_noise``, pressures with ``pressure_noise`` (always drawn in
        that order, so a seed's noise does not depend on which is zero)."""
        return (positions + self.position_noise * rng.standard_normal(positions.shape),
                lengths + self.position_noise * rng.standard_normal(lengths.shape),
                pressures + self.pressure_noise * rng.standard_normal(pressures.shape))


def noise_generator(seed: int | None, parent: np.random.Generator) -> np.random.Generator:
    """The observation noise's generator of an env: seeded from ``(seed, 1)`` (apart from
    every truss's robots), or, without a seed, spawned from ``parent``."""
    if seed is None:
        return np.random.default_rng(int(parent.integers(0, 2**63)))
    return np.random.default_rng([int(seed), 1])


def robot_generators(seed: int | None, count: int, parent: np.random.Generator) -> list[np.random.Generator]:
    """The randomisation's generators of ``count`` trusses: ``default_rng(seed + k)`` for
    truss k (the single env is truss 0), or, without a seed, spawned from ``parent``."""
    if seed is None:
        return [np.random.default_rng(s) for s in parent.integers(0, 2**63, size=count).tolist()]
    return [np.random.default_rng(int(seed) + k) for k in range(count)]


class CommandDelay:
    """The actuation delay of ``count`` trusses: ``push`` takes the step's commands and
    returns the ones ``delay`` steps old (a ring of ``delay`` commands per truss, which
    ``reset`` fills with a truss's reset commands); with no delay it returns its input."""

    def __init__(self, count: int, shape: tuple[int, ...], delay: int) -> None:
        self.delay = delay
        self._queue = np.zeros((count, max(delay, 1), *shape))
        self._head = 0  # the slot of the oldest commands

    def reset(self, trusses: np.ndarray, commands: np.ndarray) -> None:
        """Fill trusses ``trusses``' queues with their ``commands`` (len, *shape)."""
        self._queue[trusses] = np.asarray(commands)[:, None]

    def push(self, commands: np.ndarray) -> np.ndarray:
        """The commands to apply now (count, *shape), ``commands`` queued for ``delay`` steps."""
        if self.delay == 0:
            return commands
        applied = self._queue[:, self._head].copy()
        self._queue[:, self._head] = commands
        self._head = (self._head + 1) % self.delay
        return applied
