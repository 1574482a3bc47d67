"""Chamber pressure dynamics: commanded pressures, their limits, and first-order response.

Pure physics (numpy; the action map and the clip of every env step compiled with numba). Pressures
are gauge pressures in pascal, time in seconds. An APAM has two chambers, inner and
outer; arrays of pressures for ``n`` actuators have shape ``(n, 2)`` ordered
``[p_in, p_out]`` per row.

Each chamber follows its commanded pressure ``p_cmd`` with first-order dynamics:

    dp/dt = (p_cmd - p) / tau

With ``p_cmd`` held constant over a step ``dt`` (a zero-order hold, as a valve command is)
the solution is exact in closed form:

    p(t + dt) = p_cmd + (p(t) - p_cmd) exp(-dt / tau)

so the integration has no truncation error and is stable for any ``dt / tau``: the factor
``exp(-dt / tau)`` lies in ``[0, 1]``, so the new pressure lies between the old pressure
and the command and never overshoots. ``tau = 0`` is an ideal (instantaneous) supply: the
pressure equals the command after any step. Composing two steps equals one step of the
summed length, to rounding.

Commands are clipped to each chamber's limits (`Pneumatics.clip`): the inner chamber to
``[inner_min, inner_max]`` with ``inner_min >= -101325 Pa`` (full vacuum), the outer
chamber to ``[0, outer_max]``, because the actuator model needs ``p_out >= 0`` (the outer
membrane must stay a cylinder, paper section II-B). A pressure that starts inside the
limits therefore stays inside them. Limits and time constants are configuration.
"""

from __future__ import annotations

import math
import numbers
import types
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from numpy.typing import ArrayLike

from apam_gym.model.actuator import VACUUM_PA

__all__ = [
    "MATERIALS",
    "VACUUM_PA",
    "ChamberLimits",
    "Pneumatics",
    "chamber_action",
    "clamp",
    "material_limits",
    "relax_pressures",
    "relaxation_factors",
]

_CHAMBERS = ("p_in", "p_out")


@dataclass(frozen=True)
class ChamberLimits:
    """Command range of the two chambers of one APAM (Pa, gauge).

    | name        | meaning                               | allowed                          |
    |-------------|---------------------------------------|----------------------------------|
    | `inner_min` | lowest inner-chamber command (Pa)     | [-101325, inner_max) (vacuum)    |
    | `inner_max` | highest inner-chamber command (Pa)    | > inner_min                      |
    | `outer_max` | highest outer-chamber command (Pa)    | > 0                              |

    The outer chamber's lowest command is always 0: the model needs ``p_out >= 0``.
    """

    inner_min: float = VACUUM_PA
    inner_max: float = 20_000.0
    outer_max: float = 20_000.0

    def __post_init__(self) -> None:
        for name in ("inner_min", "inner_max", "outer_max"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not (
                math.isfinite(value)
            ):
                raise ValueError(f"{name} must be a finite number (Pa), got {value!r}")
            object.__setattr__(self, name, float(value))
        if not self.inner_max > VACUUM_PA:
            raise ValueError(
                f"inner_max must be > {VACUUM_PA} Pa (above full vacuum), got {self.inner_max!r}"
            )
        if not VACUUM_PA <= self.inner_min < self.inner_max:
            raise ValueError(
                f"inner_min must be in [{VACUUM_PA}, inner_max={self.inner_max!r}) Pa (a "
                f"chamber cannot go below full vacuum), got {self.inner_min!r}"
            )
        if not self.outer_max > 0:
            raise ValueError(
                "outer_max must be > 0 Pa (the outer chamber's range is [0, outer_max]: the "
                f"model needs p_out >= 0), got {self.outer_max!r}"
            )

    @property
    def lower(self) -> np.ndarray:
        """``[inner_min, 0.0]`` (Pa): the lowest commands ``[p_in, p_out]``."""
        return np.array([self.inner_min, 0.0])

    @property
    def upper(self) -> np.ndarray:
        """``[inner_max, outer_max]`` (Pa): the highest commands ``[p_in, p_out]``."""
        return np.array([self.inner_max, self.outer_max])


# Material presets from the paper, section V-B ("Load Displacement Curves"): LDPE lay-flat
# tubing "begins to plastically deform when the outer chamber is at a pressure of 20 kPa";
# in the single-cell reinforced-nylon prototype "a pressure of about 50 kPa caused the
# connection between the nylon and the endcaps to fail". The paper gives one figure per
# material; it is used as the maximum of both chambers. The inner minimum is full vacuum.
MATERIALS: Mapping[str, ChamberLimits] = types.MappingProxyType({
    "ldpe": ChamberLimits(inner_max=20e3, outer_max=20e3),
    "reinforced_nylon": ChamberLimits(inner_max=50e3, outer_max=50e3),
})
"""Chamber limits of the paper's membrane materials (section V-B), by name."""


def material_limits(name: str) -> ChamberLimits:
    """The `ChamberLimits` preset of a membrane material in `MATERIALS`."""
    try:
        return MATERIALS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown material {name!r}, known materials: {', '.join(sorted(MATERIALS))}"
        ) from None


def clamp(value: ArrayLike, lower: ArrayLike, upper: ArrayLike) -> np.ndarray:
    """``np.clip(value, lower, upper)`` as np.clip defines it, ``minimum(maximum(value,
    lower), upper)``, without np.clip's argument handling, which costs more than the
    clipping on the few entries of an env step."""
    return np.minimum(np.maximum(value, lower), upper)


@njit(cache=True, error_model="numpy")
def _commands_from_actions(actions, lower, upper, commands):
    """``Pneumatics.command_from_action`` of (M, 2 n) actions into (M, n, 2) commands:
    each entry clipped to [-1, 1] and mapped linearly onto its chamber's range, in a form
    that hits both ends exactly, then clipped into the range (which removes rounding in
    between). Returns False, leaving the commands undefined, if an action is not finite."""
    for k in range(actions.shape[0]):
        for j in range(actions.shape[1]):
            if not math.isfinite(actions[k, j]):
                return False
    for k in range(actions.shape[0]):
        for i in range(lower.shape[0]):
            for c in range(2):
                fraction = (min(max(actions[k, 2 * i + c], -1.0), 1.0) + 1.0) / 2.0
                value = (1.0 - fraction) * lower[i, c] + fraction * upper[i, c]
                commands[k, i, c] = min(max(value, lower[i, c]), upper[i, c])
    return True


@njit(cache=True, error_model="numpy")
def chamber_action(command, lower, upper):
    """One chamber's action in [-1, 1] for a command (Pa) (``Pneumatics.action_from_command``
    entry by entry): the command clipped into ``[lower, upper]``, mapped linearly onto
    [-1, 1] and clipped to it (which removes rounding). Ties go to the bound, as numpy's
    ``minimum``/``maximum`` give them."""
    command = command if command > lower else lower
    command = command if command < upper else upper
    action = 2.0 * (command - lower) / (upper - lower) - 1.0
    action = action if action > -1.0 else -1.0
    return action if action < 1.0 else 1.0


@njit(cache=True, error_model="numpy")
def _actions_from_commands(commands, lower, upper, actions):
    """``chamber_action`` of (M, n, 2) finite commands into (M, 2 n) actions."""
    for k in range(commands.shape[0]):
        for i in range(commands.shape[1]):
            for c in range(2):
                actions[k, 2 * i + c] = chamber_action(commands[k, i, c], lower[i, c], upper[i, c])


@njit(cache=True, error_model="numpy")
def _clip_commands(commands, lower, upper, clipped):
    """``Pneumatics.clip`` of (M, n, 2) commands into ``clipped``: numpy's
    ``minimum(maximum(c, lower), upper)`` per chamber, ties to the bound as numpy's (so
    -0.0 against a bound of 0.0 gives 0.0). Returns False, leaving ``clipped`` undefined,
    if a command is not finite."""
    for k in range(commands.shape[0]):
        for i in range(commands.shape[1]):
            for c in range(2):
                value = commands[k, i, c]
                if not math.isfinite(value):
                    return False
                value = value if value > lower[i, c] else lower[i, c]
                clipped[k, i, c] = value if value < upper[i, c] else upper[i, c]
    return True


def relaxation_factors(dt: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """``exp(-dt / tau)``, the fraction of ``pressure - command`` left after ``dt`` (s) of
    first-order response (``relax_pressures``); 0 for ``tau = 0``, an instantaneous supply.
    Broadcasts; no validation (``relax_pressures`` checks its arguments)."""
    instantaneous = tau == 0
    # dt / tau overflows to inf for subnormal tau and exp underflows to 0 for large ratios:
    # both are the correct limits, so those floating-point conditions are not warnings here.
    with np.errstate(over="ignore", under="ignore"):
        return np.where(instantaneous, 0.0, np.exp(-dt / np.where(instantaneous, 1.0, tau)))


def relax_pressures(
    pressure: ArrayLike, command: ArrayLike, dt: ArrayLike, tau: ArrayLike
) -> np.ndarray | float:
    """Pressure after a step ``dt`` (s) of ``dp/dt = (command - p) / tau``; broadcasts.

    Exact for a command held constant over the step:
    ``command + (pressure - command) exp(-dt / tau)``. ``tau = 0`` (s) is an instantaneous
    supply and returns the command (also for ``dt = 0``). The result lies between
    ``pressure`` and ``command`` for any ``dt`` and ``tau`` (it is clipped to that interval,
    which only ever removes rounding), so it never leaves limits that both satisfy.
    """
    pressure = np.asarray(pressure, dtype=float)
    command = np.asarray(command, dtype=float)
    dt = np.asarray(dt, dtype=float)
    tau = np.asarray(tau, dtype=float)
    # (array methods, not np.all: this runs at every substep schedule of the simulator)
    for name, value in (("pressure", pressure), ("command", command)):
        if not np.isfinite(value).all():
            raise ValueError(f"{name} must be finite (Pa), got {value!r}")
    if not (np.isfinite(dt) & (dt >= 0)).all():
        raise ValueError(f"dt must be finite and >= 0 (s), got {dt!r}")
    if not (np.isfinite(tau) & (tau >= 0)).all():
        raise ValueError(f"tau must be finite and >= 0 (s), got {tau!r}")
    decay = relaxation_factors(dt, tau)
    with np.errstate(over="ignore", under="ignore"):
        relaxed = command + (pressure - command) * decay
    relaxed = np.clip(relaxed, np.minimum(pressure, command), np.maximum(pressure, command))
    return float(relaxed) if relaxed.ndim == 0 else relaxed


def _chamber_array(name: str, value: ArrayLike) -> np.ndarray:
    """A read-only float copy of value, checked to be finite and shaped (n, 2)."""
    array = np.array(value, dtype=float)
    if array.ndim != 2 or array.shape[1] != 2 or array.shape[0] < 1:
        raise ValueError(
            f"{name} must have shape (n, 2) with n >= 1 actuators, columns [p_in, p_out], "
            f"got shape {array.shape}"
        )
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {array!r}")
    array.flags.writeable = False
    return array


def _first_bad(mask: np.ndarray) -> tuple[int, int, str]:
    """Index ``(i, j)`` of the first True entry of an (n, 2) mask, and a label for it."""
    i, j = (int(k) for k in np.argwhere(mask)[0])
    return i, j, f"[{i}, {j}] ({_CHAMBERS[j]} of actuator {i})"


@dataclass(frozen=True, eq=False)
class Pneumatics:
    """Commands and first-order pressure dynamics of the chambers of ``n`` APAMs.

    Arguments (keyword-only; arrays of shape ``(n, 2)``, columns ``[p_in, p_out]``):

    | name            | meaning                                   | allowed                     |
    |-----------------|-------------------------------------------|-----------------------------|
    | `lower`         | lowest command of each chamber (Pa)       | p_in >= -101325, p_out >= 0 |
    | `upper`         | highest command of each chamber (Pa)      | > lower, finite             |
    | `time_constant` | tau of each chamber (s), 0: instantaneous | finite, >= 0                |

    The arrays are stored as read-only copies. Instances are immutable and stateless:
    `step` returns new pressures. Every method also accepts leading batch dimensions,
    ``(..., n, 2)`` for pressures and commands and ``(..., 2 n)`` for actions.
    """

    lower: np.ndarray = field(kw_only=True)
    upper: np.ndarray = field(kw_only=True)
    time_constant: np.ndarray = field(kw_only=True)

    def __post_init__(self) -> None:
        lower = _chamber_array("lower", self.lower)
        upper = _chamber_array("upper", self.upper)
        time_constant = _chamber_array("time_constant", self.time_constant)
        if not lower.shape == upper.shape == time_constant.shape:
            raise ValueError(
                f"lower, upper and time_constant must have the same shape (n, 2), got "
                f"{lower.shape}, {upper.shape} and {time_constant.shape}"
            )
        floor = np.array([VACUUM_PA, 0.0])
        if np.any(lower < floor):
            i, j, where = _first_bad(lower < floor)
            reason = "full vacuum" if j == 0 else "the model needs p_out >= 0"
            raise ValueError(
                f"lower{where} must be >= {floor[j]} Pa ({reason}), got {float(lower[i, j])!r}"
            )
        if np.any(lower >= upper):
            i, j, where = _first_bad(lower >= upper)
            raise ValueError(
                f"upper{where} must be > lower{where} = {float(lower[i, j])!r} Pa, got "
                f"{float(upper[i, j])!r}"
            )
        if np.any(time_constant < 0):
            i, j, where = _first_bad(time_constant < 0)
            raise ValueError(
                f"time_constant{where} must be >= 0 (s), got {float(time_constant[i, j])!r}"
            )
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)
        object.__setattr__(self, "time_constant", time_constant)

    @classmethod
    def from_limits(
        cls,
        limits: Sequence[ChamberLimits],
        tau_inner: float | Sequence[float],
        tau_outer: float | Sequence[float],
    ) -> Pneumatics:
        """Pneumatics of ``len(limits)`` APAMs; each tau (s) is one number or one per APAM."""
        limits = tuple(limits)
        if not limits:
            raise ValueError("limits must hold at least one ChamberLimits, got none")
        for i, item in enumerate(limits):
            if not isinstance(item, ChamberLimits):
                raise ValueError(f"limits[{i}] must be a ChamberLimits, got {item!r}")
        n = len(limits)
        taus = []
        for name, tau in (("tau_inner", tau_inner), ("tau_outer", tau_outer)):
            tau = np.asarray(tau, dtype=float)
            if tau.shape not in ((), (n,)):
                raise ValueError(
                    f"{name} must be one number or a sequence of n={n} numbers (s), got "
                    f"shape {tau.shape}"
                )
            if not np.all(np.isfinite(tau) & (tau >= 0)):
                raise ValueError(f"{name} must be finite and >= 0 (s), got {tau!r}")
            taus.append(np.broadcast_to(tau, (n,)))
        return cls(
            lower=np.stack([item.lower for item in limits]),
            upper=np.stack([item.upper for item in limits]),
            time_constant=np.stack(taus, axis=1),
        )

    @property
    def n(self) -> int:
        """Number of actuators."""
        return self.lower.shape[0]

    def clip(self, command: ArrayLike) -> np.ndarray:
        """The command ``(..., n, 2)`` (Pa) clipped into ``[lower, upper]``, per chamber.

        This is where commands outside a chamber's limits are clipped to them.
        """
        command = self._pressure_array("command", command, finite=False)
        clipped = np.empty(command.shape)
        # (one compiled pass, which also tells a non-finite entry: this runs every env step)
        if not _clip_commands(command.reshape(-1, self.n, 2), self.lower, self.upper,
                              clipped.reshape(-1, self.n, 2)):
            raise ValueError(f"command must be finite (Pa), got {command!r}")
        return clipped

    def command_from_action(self, action: ArrayLike) -> np.ndarray:
        """Commanded pressures ``(..., n, 2)`` (Pa) from an action in ``[-1, 1]^(2 n)``.

        The flat action is ordered ``[p_in_0, p_out_0, p_in_1, p_out_1, ...]``. Entries
        outside ``[-1, 1]`` are clipped to it (the semantics of a gymnasium Box), then each
        maps linearly onto its chamber's range: -1 to `lower`, 0 to the midpoint, +1 to
        `upper` (both ends exactly).
        """
        action = np.asarray(action, dtype=float)
        if action.ndim < 1 or action.shape[-1] != 2 * self.n:
            raise ValueError(
                f"action must have 2 n = {2 * self.n} entries ordered [p_in_0, p_out_0, "
                f"p_in_1, p_out_1, ...], got shape {action.shape}"
            )
        command = np.empty((*action.shape[:-1], self.n, 2))
        # (one compiled pass: this runs every env step)
        if not _commands_from_actions(action.reshape(-1, 2 * self.n), self.lower, self.upper,
                                      command.reshape(-1, self.n, 2)):
            raise ValueError(f"action must be finite, got {action!r}")
        return command

    def action_from_command(self, command: ArrayLike) -> np.ndarray:
        """The action ``(..., 2 n)`` in ``[-1, 1]`` that commands ``command`` after clipping.

        The inverse of `command_from_action`, for controllers that compute pressures.
        """
        command = self.clip(command)  # (validated: shape, finite)
        action = np.empty((*command.shape[:-2], 2 * self.n))
        _actions_from_commands(command.reshape(-1, self.n, 2), self.lower, self.upper,
                               action.reshape(-1, 2 * self.n))
        return action

    def step(self, pressure: ArrayLike, command: ArrayLike, dt: float) -> np.ndarray:
        """Pressures ``(..., n, 2)`` (Pa) after ``dt`` (s) of first-order response.

        The command is clipped to the limits first, then each chamber relaxes toward it
        exactly (`relax_pressures`) with its time constant. Pure: returns a new array.
        """
        pressure = self._pressure_array("pressure", pressure)
        relaxed = relax_pressures(pressure, self.clip(command), dt, self.time_constant)
        return np.asarray(relaxed)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Pneumatics):
            return NotImplemented
        return all(
            np.array_equal(getattr(self, name), getattr(other, name))
            for name in ("lower", "upper", "time_constant")
        )

    def __hash__(self) -> int:
        # + 0.0 turns -0.0 into 0.0, which __eq__ treats as equal.
        arrays = (self.lower, self.upper, self.time_constant)
        return hash((self.n, *((array + 0.0).tobytes() for array in arrays)))

    # -- helpers -----------------------------------------------------------------------
    def _pressure_array(self, name: str, value: ArrayLike, finite: bool = True) -> np.ndarray:
        array = np.asarray(value, dtype=float)
        if array.ndim < 2 or array.shape[-2:] != (self.n, 2):
            raise ValueError(
                f"{name} must have shape (n, 2) = ({self.n}, 2), columns [p_in, p_out], got "
                f"shape {array.shape}"
            )
        if finite and not np.isfinite(array).all():
            raise ValueError(f"{name} must be finite (Pa), got {array!r}")
        return array
