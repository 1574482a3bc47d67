"""The documented values and the helpers the env tests share (tests/envs/, tests/sim/, tests/task/).

The chamber limits, the start pressures, the action map and the reward formulas are written
out here from the docs (ApamEnv's Action Space and Rewards, README's table of ids), not read
from the package.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from apam_gym.envs.apam_env import ApamEnv
from apam_gym.task.tracking import TaskConfig

REPO = Path(__file__).resolve().parents[2]
NAMES = ("Single", "Triangle", "Tripod", "Tower")
IDS = tuple(f"apam_gym/{name}-v0" for name in NAMES)
APAMS = {"Single": 1, "Triangle": 2, "Tripod": 3, "Tower": 5}
G = 9.81

# pymunk's SlideJoint is a velocity-level constraint: a member can enter a length limit
# by the motion of one substep before the joint acts, and the joint then removes the
# penetration over a few substeps. The world bounds the motion per adaptive substep to
# 0.05 mm; 0.5 mm (0.3 % of the 15 cm stroke) leaves room for that plus the correction.
LENGTH_TOLERANCE = 5e-4  # m

INFO_KEYS = {"apex_position", "target", "apex_error", "apex_stiffness", "pressures",
             "lengths", "tensions", "load", "substeps", "reward_terms", "is_success",
             "numerical_failure"}

# The documented chamber limits of every shipped scene (LDPE, paper section V-B; ApamEnv's
# Action Space: -101.3 to 20 kPa inner, 0 to 20 kPa outer) and the documented start:
# p_in = 0, p_out at mid range. Written out here, not read from Pneumatics.
LDPE_LOWER = np.array([-101325.0, 0.0])
LDPE_UPPER = np.array([20e3, 20e3])
START_PRESSURE = np.array([0.0, 10e3])
LOG_CAP = math.log(1000.0)

GOAL_RANGES = {"Single": (30.0, 300.0), "Triangle": (120.0, 260.0), "Tripod": (100.0, 500.0),
               "Tower": (8.0, 30.0)}


def documented_command(action) -> np.ndarray:
    """The command (n, 2) in Pa of the Action Space docs: clip to [-1, 1], then map
    linearly, -1 to each chamber's lower limit and +1 to its upper limit."""
    fraction = (np.clip(np.asarray(action, dtype=float), -1.0, 1.0).reshape(-1, 2) + 1) / 2
    return LDPE_LOWER + fraction * (LDPE_UPPER - LDPE_LOWER)


def documented_action(pressures) -> np.ndarray:
    """The flat action (2 n,) that commands ``pressures`` (n, 2): the inverse map."""
    return (2 * (np.asarray(pressures) - LDPE_LOWER) / (LDPE_UPPER - LDPE_LOWER) - 1).ravel()


def reward_formula(config: TaskConfig, apex, target, k_apex: float, k_goal: float | None,
                   action, previous_action) -> dict[str, float]:
    """The reward terms of the Rewards docs, computed here from their inputs."""
    terms = {"position": -config.position_weight * math.dist(apex, target) / config.position_scale}
    if k_goal is not None:
        error = LOG_CAP if k_apex <= 0 else min(abs(math.log(k_apex / k_goal)), LOG_CAP)
        terms["stiffness"] = -config.stiffness_weight * error
    clipped = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
    terms["smoothness"] = -config.smoothness_weight * float(np.mean((clipped - previous_action) ** 2))
    return terms


def apam_count(env_id: str) -> int:
    return APAMS[env_id.split("/")[1].split("-")[0]]


def random_actions(env, count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, size=(count, *env.action_space.shape)).astype(np.float32)


def assert_same(a: Any, b: Any, where: str = "") -> None:
    """Bit-for-bit equality of observations and infos (dicts, arrays, numbers)."""
    if isinstance(a, dict):
        assert set(a) == set(b), where
        for key in a:
            assert_same(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, (tuple, list)):
        assert type(a) is type(b) and len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{k}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, where
        assert np.array_equal(a, b), where
    else:
        assert type(a) is type(b) and a == b, f"{where}: {a!r} != {b!r}"


def run_python(code: str, cwd: Path, python: str = sys.executable) -> str:
    """Run ``code`` in a fresh interpreter that imports apam_gym from this repository."""
    env = dict(os.environ, PYTHONPATH=str(REPO), SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy")
    result = subprocess.run([python, "-c", code], cwd=cwd, env=env, capture_output=True,
                            text=True, timeout=600, check=False)
    assert result.returncode == 0, result.stderr
    return result.stdout


def expected_tension(u: ApamEnv, i: int, length: float, p_in: float, p_out: float) -> float:
    """The exact model's tension, or above taut_length its documented tangent line."""
    apam = u.model.apams[i]
    taut = u.world.member_models[i].taut_length
    if length < taut:
        return float(apam.tension(length, p_in, p_out))
    return float(apam.tension(taut, p_in, p_out)
                 + apam.stiffness(taut, p_in, p_out) * (length - taut))


def tension_scale(u: ApamEnv, i: int, length: float, p_in: float, p_out: float) -> float:
    """Size of the terms of eq. 4, the scale of its rounding error (N)."""
    apam = u.model.apams[i]
    slope = float(apam.d_outer_volume(min(length, u.world.member_models[i].taut_length)))
    return abs(p_in) * apam.area + abs(p_in - p_out) * abs(slope)


def check_info(u: ApamEnv, info: dict, *, after_step: bool, reward: float | None = None) -> None:
    """Every key of the info contract, its shape, units and consistency with the state."""
    n = len(u.scene.apams)
    assert INFO_KEYS <= set(info)
    assert ("stiffness_goal" in info) == u.task_config.has_stiffness_goal
    for key, shape in (("apex_position", (2,)), ("target", (2,)), ("pressures", (n, 2)),
                       ("lengths", (n,)), ("tensions", (n,)), ("load", (2,))):
        assert isinstance(info[key], np.ndarray) and info[key].shape == shape, key
        assert np.all(np.isfinite(info[key])), key
    positions = u.world.positions()
    apex, target = info["apex_position"], info["target"]
    np.testing.assert_array_equal(apex, positions[u.scene.apex])
    assert isinstance(info["apex_error"], float)
    assert info["apex_error"] == pytest.approx(math.hypot(*(apex - target)), abs=1e-15)
    # a number: inf where constraints hold the apex rigidly along the direction, never NaN
    assert isinstance(info["apex_stiffness"], float) and (
        math.isfinite(info["apex_stiffness"]) or info["apex_stiffness"] == math.inf)
    if u.task_config.has_stiffness_goal:
        low, high = u.task_config.stiffness_goal_range
        assert isinstance(info["stiffness_goal"], float)
        assert low <= info["stiffness_goal"] <= high or info["stiffness_goal"] == (
            u.task_config.stiffness_goal_value)

    # pressures in Pa within the chamber limits: LDPE, -101.325 to 20 kPa inner, 0 to 20 kPa
    pressures = info["pressures"]
    assert np.all(pressures >= u.pneumatics.lower) and np.all(pressures <= u.pneumatics.upper)
    assert np.all(pressures[:, 0] >= -101325.0) and np.all(pressures[:, 0] <= 20e3)
    assert np.all(pressures[:, 1] >= 0.0) and np.all(pressures[:, 1] <= 20e3)

    # lengths in m: the distances of the member nodes, within the limits
    lengths = info["lengths"]
    members = u.world.members
    distances = np.linalg.norm(positions[members[:, 1]] - positions[members[:, 0]], axis=1)
    np.testing.assert_allclose(lengths, distances, rtol=1e-14)
    assert np.all(lengths >= u.world.min_lengths - LENGTH_TOLERANCE), lengths
    assert np.all(lengths <= u.world.max_lengths + LENGTH_TOLERANCE), lengths

    # tensions in N: the analytic model at the reported lengths and pressures
    for i in range(n):
        L, (p_in, p_out) = float(lengths[i]), pressures[i]
        expected = expected_tension(u, i, L, p_in, p_out)
        scale = tension_scale(u, i, L, p_in, p_out)
        assert abs(info["tensions"][i] - expected) <= 1e-9 * max(abs(expected), scale), (i, L)

    # load in N: the task's schedule
    if not u.task_config.has_load:
        np.testing.assert_array_equal(info["load"], 0.0)
    elif u.task_config.load == "constant":
        np.testing.assert_array_equal(info["load"], u.task_config.load_force)

    assert isinstance(info["substeps"], int)
    assert (info["substeps"] >= 1) if after_step else (info["substeps"] == 0)
    assert isinstance(info["is_success"], bool)
    assert info["numerical_failure"] is False
    terms = info["reward_terms"]
    if after_step:
        expected_terms = {"position", "smoothness"} | (
            {"stiffness"} if u.task_config.has_stiffness_goal else set())
        assert set(terms) == expected_terms
        assert all(isinstance(v, float) and v <= 0.0 for v in terms.values())
        assert sum(terms.values()) == pytest.approx(reward, rel=1e-12, abs=1e-15)
        if "stiffness" in terms:
            assert terms["stiffness"] >= -u.task_config.stiffness_weight * math.log(1000.0) - 1e-12
        assert terms["position"] == pytest.approx(
            -u.task_config.position_weight * info["apex_error"] / u.task_config.position_scale,
            rel=1e-9)
