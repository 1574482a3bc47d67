"""Tests of the chamber pressure dynamics against closed forms and an independent ODE solve."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from apam_gym.model.pneumatics import (
    MATERIALS,
    VACUUM_PA,
    ChamberLimits,
    Pneumatics,
    material_limits,
    relax_pressures,
)


def _three_actuators(tau_inner=(0.05, 0.2, 0.0), tau_outer=(0.1, 0.0, 0.3)) -> Pneumatics:
    return Pneumatics.from_limits(
        [MATERIALS["ldpe"], MATERIALS["reinforced_nylon"], ChamberLimits(-50e3, 10e3, 5e3)],
        tau_inner,
        tau_outer,
    )


# -- exactness ---------------------------------------------------------------------------


@pytest.mark.parametrize("tau", [1e-3, 0.05, 0.7, 12.0])
@pytest.mark.parametrize("dt", [1e-4, 0.01, 0.25])
def test_repeated_steps_equal_the_closed_form_and_one_long_step(tau, dt):
    p0 = np.array([-80e3, 3e3, 15e3, 40e3])
    command = np.array([12e3, 18e3, -60e3, 45e3])
    pressure = p0.copy()
    for k in range(1, 201):
        pressure = relax_pressures(pressure, command, dt, tau)
        if k in (1, 7, 50, 200):
            exact = command + (p0 - command) * np.exp(-k * dt / tau)
            # relative to the pressure scale: near p = 0 a relative error would be unbounded
            atol = 1e-12 * np.max(np.abs([p0, command]))
            np.testing.assert_allclose(pressure, exact, rtol=1e-12, atol=atol)
            one_step = relax_pressures(p0, command, k * dt, tau)
            np.testing.assert_allclose(one_step, pressure, rtol=1e-12, atol=atol)


def test_pneumatics_step_uses_each_chambers_time_constant():
    pneumatics = _three_actuators()
    p0 = np.array([[-90e3, 1e3], [40e3, 2e3], [0.0, 5e3]])
    command = np.array([[15e3, 19e3], [-30e3, 45e3], [-40e3, 1e3]])
    dt, steps = 0.01, 30
    pressure = p0
    for _ in range(steps):
        pressure = pneumatics.step(pressure, command, dt)
    tau = np.array([[0.05, 0.1], [0.2, 0.0], [0.0, 0.3]])
    decay = np.where(tau > 0, np.exp(-steps * dt / np.where(tau > 0, tau, 1.0)), 0.0)
    exact = command + (p0 - command) * decay
    np.testing.assert_allclose(pressure, exact, rtol=1e-12, atol=1e-12 * 1e5)
    assert pressure[1, 1] == command[1, 1]
    assert pressure[2, 0] == command[2, 0]


def test_agrees_with_solve_ivp_for_piecewise_constant_commands():
    rng = np.random.default_rng(7)
    tau = np.array([0.03, 0.11, 0.5, 2.0])
    pressure = np.array([-50e3, 0.0, 10e3, 20e3])
    reference = pressure.copy()
    for _ in range(12):
        command = rng.uniform(-100e3, 50e3, size=4)
        duration = rng.uniform(0.005, 0.4)
        substeps = int(rng.integers(1, 9))
        for _ in range(substeps):
            pressure = relax_pressures(pressure, command, duration / substeps, tau)
        solution = solve_ivp(
            lambda _t, p, c=command: (c - p) / tau,
            (0.0, duration),
            reference,
            method="DOP853",
            rtol=1e-11,
            atol=1e-9,
        )
        assert solution.success
        reference = solution.y[:, -1]
        np.testing.assert_allclose(pressure, reference, rtol=1e-9, atol=1e-6)


# -- stability ---------------------------------------------------------------------------


@pytest.mark.parametrize("ratio", np.logspace(-4, 4, 81))
def test_stable_monotone_and_without_overshoot_for_any_dt_over_tau(ratio):
    tau = np.array([1e-6, 1.0, 1e3])
    dt = ratio * tau
    command = np.array([[20e3, 0.0, -101325.0]])
    start = np.array([[-101325.0, 50e3, 0.0]])
    history = [start]
    with warnings.catch_warnings(), np.errstate(all="raise"):
        warnings.simplefilter("error")
        for _ in range(40):
            history.append(relax_pressures(history[-1], command, dt, tau))
    for k in range(1, len(history)):
        old, new = history[k - 1], history[k]
        assert np.all(np.isfinite(new))
        low, high = np.minimum(old, command), np.maximum(old, command)
        assert np.all((low <= new) & (new <= high))
        assert np.all(np.abs(new - command) <= np.abs(old - command))
        exact = command + (start - command) * np.exp(-k * ratio)
        np.testing.assert_allclose(new, exact, rtol=1e-11, atol=1e-11 * 101325.0)


def test_extreme_ratios_give_the_limits_without_floating_point_warnings():
    with warnings.catch_warnings(), np.errstate(all="raise"):
        warnings.simplefilter("error")
        # dt / tau overflows (subnormal tau) and exp(-dt / tau) underflows.
        assert relax_pressures(-1e3, 7e3, 1.0, 5e-324) == 7e3
        assert relax_pressures(-1e3, 7e3, 1e12, 1e-3) == 7e3
        # dt / tau underflows to 0: no time has passed in effect.
        assert relax_pressures(-1e3, 7e3, 5e-324, 1e12) == -1e3
        assert relax_pressures(-1e3, 7e3, 0.0, 0.5) == -1e3


@pytest.mark.parametrize("dt", [0.0, 1e-9, 0.01, 1e6])
def test_zero_time_constant_reaches_the_command_in_one_step(dt):
    with warnings.catch_warnings(), np.errstate(all="raise"):
        warnings.simplefilter("error")
        assert relax_pressures(-101325.0, 12345.678, dt, 0.0) == 12345.678
        result = relax_pressures(np.array([1.0, 2.0]), np.array([-3.0, 4.5]), dt, 0.0)
    np.testing.assert_array_equal(result, [-3.0, 4.5])


@settings(max_examples=300, deadline=None)
@given(
    pressure=st.floats(-1e12, 1e12),
    command=st.floats(-1e12, 1e12),
    dt=st.floats(0.0, 1e12),
    tau=st.floats(0.0, 1e12),
)
def test_result_always_lies_between_pressure_and_command(pressure, command, dt, tau):
    new = relax_pressures(pressure, command, dt, tau)
    assert min(pressure, command) <= new <= max(pressure, command)


def test_broadcasts_over_arrays():
    pressure = np.zeros((4, 1))
    tau = np.array([0.0, 0.1, 1.0])
    result = relax_pressures(pressure, 10.0, 0.1, tau)
    assert result.shape == (4, 3)
    np.testing.assert_allclose(result[2], 10.0 * (1 - np.exp(-0.1 / tau.clip(1e-300))))
    assert isinstance(relax_pressures(0.0, 1.0, 0.1, 0.1), float)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"dt": -1e-3}, "dt"),
        ({"dt": np.nan}, "dt"),
        ({"dt": np.inf}, "dt"),
        ({"tau": -0.1}, "tau"),
        ({"tau": np.nan}, "tau"),
        ({"tau": np.inf}, "tau"),
        ({"pressure": np.nan}, "pressure"),
        ({"command": np.inf}, "command"),
    ],
)
def test_relax_pressures_refuses_bad_arguments(kwargs, name):
    arguments = {"pressure": 0.0, "command": 1.0, "dt": 0.1, "tau": 0.1, **kwargs}
    with pytest.raises(ValueError, match=name):
        relax_pressures(**arguments)


# -- limits ------------------------------------------------------------------------------

_limits = st.builds(
    lambda low, span, outer: ChamberLimits(low, low + span, outer),
    low=st.floats(VACUUM_PA, 0.0),
    span=st.floats(1.0, 2e5),
    outer=st.floats(1.0, 2e5),
)
_huge = st.floats(-1e300, 1e300)
_tau = st.one_of(st.just(0.0), st.floats(1e-6, 10.0))


@settings(max_examples=150, deadline=None)
@given(data=st.data(), n=st.integers(1, 3))
def test_pressures_never_leave_the_limits(data, n):
    limits = data.draw(st.lists(_limits, min_size=n, max_size=n))
    tau_inner = data.draw(st.lists(_tau, min_size=n, max_size=n))
    tau_outer = data.draw(st.lists(_tau, min_size=n, max_size=n))
    pneumatics = Pneumatics.from_limits(limits, tau_inner, tau_outer)
    fraction = np.array(data.draw(st.lists(st.floats(0.0, 1.0), min_size=2 * n, max_size=2 * n)))
    pressure = pneumatics.lower + fraction.reshape(n, 2) * (pneumatics.upper - pneumatics.lower)
    pressure = np.clip(pressure, pneumatics.lower, pneumatics.upper)
    for _ in range(data.draw(st.integers(1, 15))):
        entries = data.draw(st.lists(_huge, min_size=2 * n, max_size=2 * n))
        dt = data.draw(st.floats(0.0, 1e6))
        if data.draw(st.booleans()):
            command = pneumatics.command_from_action(entries)
            assert np.all((pneumatics.lower <= command) & (command <= pneumatics.upper))
        else:
            command = np.reshape(entries, (n, 2))
        pressure = pneumatics.step(pressure, command, dt)
        assert pressure.shape == (n, 2)
        assert np.all((pneumatics.lower <= pressure) & (pressure <= pneumatics.upper))


def test_clip_clips_each_chamber_to_its_own_range():
    pneumatics = _three_actuators()
    command = np.array([[-2e5, 3e4], [6e4, -5.0], [0.0, 4e3]])
    np.testing.assert_array_equal(
        pneumatics.clip(command), [[VACUUM_PA, 20e3], [50e3, 0.0], [0.0, 4e3]]
    )


# -- actions -----------------------------------------------------------------------------


def test_action_ends_and_middle_map_to_lower_upper_and_midpoint():
    pneumatics = _three_actuators()
    lower, upper = pneumatics.lower, pneumatics.upper
    np.testing.assert_array_equal(pneumatics.command_from_action(-np.ones(6)), lower)
    np.testing.assert_array_equal(pneumatics.command_from_action(np.ones(6)), upper)
    np.testing.assert_allclose(
        pneumatics.command_from_action(np.zeros(6)), (lower + upper) / 2, rtol=1e-15
    )
    # Out-of-range actions are clipped like a Box.
    np.testing.assert_array_equal(pneumatics.command_from_action(np.full(6, -7.5)), lower)
    np.testing.assert_array_equal(pneumatics.command_from_action(np.full(6, 1e300)), upper)


def test_action_is_ordered_p_in_then_p_out_per_actuator():
    pneumatics = _three_actuators()
    action = np.array([-1.0, 1.0, 0.5, -0.5, 0.0, 1.0])
    command = pneumatics.command_from_action(action)
    assert command.shape == (3, 2)
    # ldpe: p_in in [-101325, 20e3], p_out in [0, 20e3]
    assert command[0, 0] == VACUUM_PA
    assert command[0, 1] == 20e3
    # reinforced nylon: p_in 3/4 of the way up, p_out 1/4
    assert command[1, 0] == pytest.approx(VACUUM_PA + 0.75 * (50e3 - VACUUM_PA), rel=1e-15)
    assert command[1, 1] == pytest.approx(0.25 * 50e3, rel=1e-15)
    # ChamberLimits(-50e3, 10e3, 5e3)
    assert command[2, 0] == pytest.approx(-20e3, rel=1e-15)
    assert command[2, 1] == 5e3


@settings(max_examples=200, deadline=None)
@given(action=st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6))
def test_action_round_trip(action):
    pneumatics = _three_actuators()
    command = pneumatics.command_from_action(action)
    back = pneumatics.action_from_command(command)
    assert back.shape == (6,)
    np.testing.assert_allclose(back, action, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        pneumatics.command_from_action(back), command, rtol=1e-12, atol=1e-12 * 1e5
    )


def test_action_from_command_clips_into_the_unit_box():
    pneumatics = _three_actuators()
    action = pneumatics.action_from_command(np.array([[-1e9, 1e9], [1e9, -1e9], [-20e3, 2.5e3]]))
    np.testing.assert_allclose(action, [-1.0, 1.0, 1.0, -1.0, 0.0, 0.0], atol=1e-15)


def test_batched_actions_and_commands():
    pneumatics = _three_actuators()
    actions = np.array([-np.ones(6), np.ones(6)])
    commands = pneumatics.command_from_action(actions)
    assert commands.shape == (2, 3, 2)
    np.testing.assert_array_equal(commands[0], pneumatics.lower)
    np.testing.assert_array_equal(pneumatics.action_from_command(commands), actions)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_is_refused(bad):
    action = np.zeros(6)
    action[3] = bad
    with pytest.raises(ValueError, match="action must be finite"):
        _three_actuators().command_from_action(action)


@pytest.mark.parametrize("shape", [(5,), (7,), (12,), (3, 2), ()])
def test_wrong_size_action_is_refused(shape):
    with pytest.raises(ValueError, match="action must have 2 n = 6 entries"):
        _three_actuators().command_from_action(np.zeros(shape))


@pytest.mark.parametrize("shape", [(6,), (2, 3), (3, 3)])
def test_wrong_shape_command_or_pressure_is_refused(shape):
    pneumatics = _three_actuators()
    with pytest.raises(ValueError, match="command must have shape"):
        pneumatics.clip(np.zeros(shape))
    with pytest.raises(ValueError, match="pressure must have shape"):
        pneumatics.step(np.zeros(shape), np.zeros((3, 2)), 0.1)


def test_step_is_pure():
    pneumatics = _three_actuators()
    pressure = np.zeros((3, 2))
    command = np.full((3, 2), 1e3)
    first = pneumatics.step(pressure, command, 0.01)
    np.testing.assert_array_equal(pressure, 0.0)
    np.testing.assert_array_equal(command, 1e3)
    np.testing.assert_array_equal(pneumatics.step(pressure, command, 0.01), first)
    assert first is not pressure


# -- configuration -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"inner_min": 30e3}, r"inner_min must be in \[-101325.0, inner_max=20000.0\) Pa"),
        ({"inner_min": 20e3}, "inner_min"),
        ({"inner_min": -101325.5}, "inner_min.*full vacuum"),
        ({"inner_max": -2e5}, "inner_max"),
        ({"outer_max": 0.0}, "outer_max must be > 0"),
        ({"outer_max": -5.0}, "outer_max"),
        ({"inner_min": float("nan")}, "inner_min must be a finite number"),
        ({"inner_max": float("nan")}, "inner_max must be a finite number"),
        ({"outer_max": float("inf")}, "outer_max must be a finite number"),
        ({"outer_max": "20e3"}, "outer_max must be a finite number"),
    ],
)
def test_bad_chamber_limits_are_refused_naming_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ChamberLimits(**kwargs)


def test_chamber_limits_bounds():
    limits = ChamberLimits(-60e3, 15e3, 25e3)
    np.testing.assert_array_equal(limits.lower, [-60e3, 0.0])
    np.testing.assert_array_equal(limits.upper, [15e3, 25e3])
    default = ChamberLimits()
    assert (default.inner_min, default.inner_max, default.outer_max) == (VACUUM_PA, 20e3, 20e3)
    assert VACUUM_PA == -101325.0


def test_material_presets_from_the_paper():
    assert MATERIALS["ldpe"].outer_max == 20e3
    assert MATERIALS["ldpe"].inner_max == 20e3
    assert MATERIALS["reinforced_nylon"].outer_max == 50e3
    assert MATERIALS["reinforced_nylon"].inner_max == 50e3
    assert material_limits("ldpe") is MATERIALS["ldpe"]
    with pytest.raises(TypeError):
        MATERIALS["steel"] = ChamberLimits()  # type: ignore[index]
    with pytest.raises(ValueError, match="ldpe, reinforced_nylon"):
        material_limits("steel")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"upper": [[20e3, 0.0]]}, r"upper\[0, 1\] \(p_out of actuator 0\) must be > lower"),
        ({"lower": [[-2e5, 0.0]]}, r"lower\[0, 0\].*full vacuum"),
        ({"lower": [[0.0, -1.0]]}, r"lower\[0, 1\].*p_out >= 0"),
        ({"time_constant": [[0.1, -0.1]]}, r"time_constant\[0, 1\] .* must be >= 0"),
        ({"time_constant": [[0.1, np.nan]]}, "time_constant must be finite"),
        ({"time_constant": [[0.1, 0.1], [0.1, 0.1]]}, "same shape"),
        ({"lower": [0.0, 0.0]}, r"lower must have shape \(n, 2\)"),
    ],
)
def test_bad_pneumatics_arrays_are_refused(kwargs, match):
    arguments = {"lower": [[0.0, 0.0]], "upper": [[20e3, 20e3]], "time_constant": [[0.1, 0.1]]}
    with pytest.raises(ValueError, match=match):
        Pneumatics(**{**arguments, **kwargs})


def test_from_limits_refuses_bad_time_constants():
    limits = [MATERIALS["ldpe"]] * 2
    with pytest.raises(ValueError, match="tau_inner must be one number or a sequence of n=2"):
        Pneumatics.from_limits(limits, [0.1, 0.1, 0.1], 0.1)
    with pytest.raises(ValueError, match="tau_outer must be finite and >= 0"):
        Pneumatics.from_limits(limits, 0.1, -1.0)
    with pytest.raises(ValueError, match="at least one"):
        Pneumatics.from_limits([], 0.1, 0.1)


def test_arrays_are_read_only_copies():
    lower = np.array([[0.0, 0.0]])
    pneumatics = Pneumatics(lower=lower, upper=[[1e3, 1e3]], time_constant=[[0.1, 0.2]])
    lower[0, 0] = -5.0
    assert pneumatics.lower[0, 0] == 0.0
    assert pneumatics.n == 1
    for array in (pneumatics.lower, pneumatics.upper, pneumatics.time_constant):
        assert not array.flags.writeable
        with pytest.raises(ValueError):
            array[0, 0] = 1.0


def test_equal_configurations_are_equal_and_hash_alike():
    one = _three_actuators()
    two = _three_actuators()
    assert one == two
    assert hash(one) == hash(two)
    assert one != _three_actuators(tau_inner=0.5)
    negative_zero = Pneumatics(lower=[[0.0, -0.0]], upper=[[1.0, 1.0]], time_constant=[[0, 0]])
    positive_zero = Pneumatics(lower=[[0.0, 0.0]], upper=[[1.0, 1.0]], time_constant=[[0, 0]])
    assert negative_zero == positive_zero
    assert hash(negative_zero) == hash(positive_zero)
