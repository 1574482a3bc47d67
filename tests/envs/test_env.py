"""The registered Gymnasium environments (apam_gym/envs/apam_env.py, task.py, world.py, render.py).

API conformance (Gymnasium's and stable-baselines3's checkers, vector envs, pickling,
seeding), the info contract of docs/architecture.md section 3 with its units, and the physics of
settled states against independent computations from the analytic `Apam` model:
equilibrium lengths by root finding, force balance, and the reported apex stiffness
against a finite-difference load probe of the simulation.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
import json
import math
import os
import pickle
import re
import subprocess
import sys
import warnings
from functools import cache
from pathlib import Path
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from scipy.optimize import brentq
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

import apam_gym
from apam_gym.envs.apam_env import ApamEnv, ApamGoalEnv
from apam_gym.model import statics
from apam_gym.model.pneumatics import Pneumatics
from apam_gym.scene import ActuatorSpec, Scene, load_scene, scene_from_dict
from apam_gym.sim.world import World
from apam_gym.task.tracking import Task, TaskConfig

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
# Gymnasium warns about every unbounded Box; the observation is documented as one.
UNBOUNDED_BOX = ("observation space minimum value is -infinity",
                 "observation space maximum value is infinity")

# The documented chamber limits of every shipped scene (LDPE, paper section V-B; ApamEnv's
# Action Space: -101.3 to 20 kPa inner, 0 to 20 kPa outer) and the documented start:
# p_in = 0, p_out at mid range. Written out here, not read from Pneumatics.
LDPE_LOWER = np.array([-101325.0, 0.0])
LDPE_UPPER = np.array([20e3, 20e3])
START_PRESSURE = np.array([0.0, 10e3])
LOG_CAP = math.log(1000.0)
# The documented default task of every id (README's table of ids, ApamEnv's Arguments):
# random loads up to 3 N and a random stiffness goal in the id's range (N/m). Written out
# here, not read from the registry.
LOAD_RANDOM_MAX = 3.0
GOAL_RANGES = {"Single": (30.0, 300.0), "Triangle": (120.0, 260.0), "Tripod": (100.0, 500.0),
               "Tower": (8.0, 30.0)}


def _documented_command(action) -> np.ndarray:
    """The command (n, 2) in Pa of the Action Space docs: clip to [-1, 1], then map
    linearly, -1 to each chamber's lower limit and +1 to its upper limit."""
    fraction = (np.clip(np.asarray(action, dtype=float), -1.0, 1.0).reshape(-1, 2) + 1) / 2
    return LDPE_LOWER + fraction * (LDPE_UPPER - LDPE_LOWER)


def _documented_action(pressures) -> np.ndarray:
    """The flat action (2 n,) that commands ``pressures`` (n, 2): the inverse map."""
    return (2 * (np.asarray(pressures) - LDPE_LOWER) / (LDPE_UPPER - LDPE_LOWER) - 1).ravel()


def _reward_formula(config: TaskConfig, apex, target, k_apex: float, k_goal: float | None,
                    action, previous_action) -> dict[str, float]:
    """The reward terms of the Rewards docs, computed here from their inputs."""
    terms = {"position": -config.position_weight * math.dist(apex, target) / config.position_scale}
    if k_goal is not None:
        error = LOG_CAP if k_apex <= 0 else min(abs(math.log(k_apex / k_goal)), LOG_CAP)
        terms["stiffness"] = -config.stiffness_weight * error
    clipped = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
    terms["smoothness"] = -config.smoothness_weight * float(np.mean((clipped - previous_action) ** 2))
    return terms


def test_batched_reward_terms_and_success_broadcast_as_numpy():
    """task.reward_terms and task.is_success (compiled over flattened rows) against
    _reward_formula and the documented success test truss by truss, for inputs numpy
    would broadcast: one target and one previous action against a batch, a (M, 1)
    previous action, a 2-D batch, an empty one; to rounding (1e-15 relative); one truss
    gives numpy scalars; shapes numpy cannot broadcast raise. Catches the rows read past
    their ends (the kernels check no bounds), a term of the wrong truss, the batch's
    shape lost."""
    from apam_gym.task.tracking import is_success, reward_terms

    config = TaskConfig()
    rng = np.random.default_rng(11)
    apex, target = rng.normal(0, 0.004, (3, 4, 2)), rng.normal(0, 0.004, (3, 4, 2))
    k, goal = rng.uniform(95, 125, (3, 4)), rng.uniform(100, 120, (3, 4))
    k[0, :3] = [0.0, np.inf, -5.0]
    action, previous = rng.uniform(-1, 1, (3, 4, 6)), rng.uniform(-1, 1, (3, 4, 6))
    cases = {
        "batch": (apex, target, k, goal, action, previous),
        "one target, one previous action": (apex, target[0, 0], k, goal, action, previous[0, 0]),
        "(M, 1) previous action": (apex, target, k, goal, action, previous[..., :1]),
        "no goal": (apex, target, k, None, action, previous),
        "empty": (apex[:0], target[:0], k[:0], goal[:0], action[:0], previous[:0]),
    }
    for name, (a, t, stiffness, g, act, prev) in cases.items():
        terms = reward_terms(config, a, t, stiffness, g, act, prev)
        success = is_success(config, a, t, stiffness, g)
        batch = np.shape(a)[:-1]
        assert success.shape == batch and success.dtype == bool, name
        # every input as its truss's own row, broadcast here by numpy
        t, prev = np.broadcast_to(t, a.shape), np.broadcast_to(prev, act.shape)
        for index in np.ndindex(batch):
            goal_here = None if g is None else float(g[index])
            expected = _reward_formula(config, a[index], t[index], float(stiffness[index]), goal_here, act[index],
                                       prev[index])
            assert set(terms) == set(expected), name
            for key, value in expected.items():
                assert terms[key][index] == pytest.approx(value, rel=1e-15, abs=1e-15), (name, key, index)
            close = math.dist(a[index], t[index]) <= config.success_distance
            held = goal_here is None or abs(float(stiffness[index]) / goal_here - 1.0) <= config.success_stiffness_ratio
            assert success[index] == (close and held), (name, index)
    one = reward_terms(config, apex[0, 0], target[0, 0], k[0, 3], goal[0, 3], action[0, 0], previous[0, 0])
    assert all(isinstance(value, np.float64) for value in one.values())
    assert isinstance(is_success(config, apex[0, 0], target[0, 0], k[0, 3], goal[0, 3]), np.bool_)
    for bad in ((apex, target, k, goal, action, previous[..., :5]),  # 5 previous entries for 6
                (np.repeat(apex[..., :1], 3, axis=-1), target, k, goal, action, previous)):  # 3 coordinates
        with pytest.raises(ValueError, match="broadcast"):
            reward_terms(config, *bad)


def test_outcome_rows_are_the_reward_and_success_of_each_row():
    """task.outcome_rows (the envs' call: rows, no broadcasting) against _reward_formula and
    the documented success test row by row (to 1e-15 relative), with and without a goal,
    on strided rows as the vector env passes them (the apex column of its positions);
    without actions it gives the success alone; it equals reward_terms and is_success bit
    for bit; rows of different lengths, or an action row of another width than the
    previous one, raise a ValueError naming the shapes (the kernels check no bounds: they
    would read past a short row), and so does one action without the other."""
    from apam_gym.task.tracking import is_success, outcome_rows, reward_terms

    config = TaskConfig()
    rng = np.random.default_rng(12)
    positions = rng.normal(0, 0.004, (5, 3, 2))  # (trusses, nodes, 2); the apex is node 2
    apex, target = positions[:, 2], rng.normal(0, 0.004, (5, 2))
    k, goal = rng.uniform(95, 125, 5), rng.uniform(100, 120, 5)
    k[:3] = [0.0, np.inf, -5.0]
    action, previous = rng.uniform(-1, 1, (5, 4)), rng.uniform(-1, 1, (5, 4))
    for g in (goal, None):
        terms, success = outcome_rows(config, apex, target, k, g, action, previous)
        assert success.shape == (5,) and success.dtype == bool
        for m in range(5):
            goal_here = None if g is None else float(g[m])
            expected = _reward_formula(config, apex[m], target[m], float(k[m]), goal_here, action[m], previous[m])
            assert set(terms) == set(expected)
            for key, value in expected.items():
                assert terms[key][m] == pytest.approx(value, rel=1e-15, abs=1e-15), (key, m)
            close = math.dist(apex[m], target[m]) <= config.success_distance
            held = goal_here is None or abs(float(k[m]) / goal_here - 1.0) <= config.success_stiffness_ratio
            assert success[m] == (close and held), m
        alone, success_alone = outcome_rows(config, apex, target, k, g, None, None)
        assert alone == {} and np.array_equal(success_alone, success)
        # the broadcasting functions run the same kernels: equal bit for bit
        broadcast = reward_terms(config, apex, target, k, g, action, previous)
        assert all(np.array_equal(terms[key], broadcast[key]) for key in broadcast)
        assert np.array_equal(success, is_success(config, apex, target, k, g))
    for bad in ((apex, target[:4], k, goal, action, previous), (apex, target, k, goal[:4], action, previous),
                (apex, target, k, goal, action, previous[:, :3])):
        with pytest.raises(ValueError, match="rows of M = 5 trusses"):
            outcome_rows(config, *bad)
    with pytest.raises(ValueError, match="both actions or neither"):
        outcome_rows(config, apex, target, k, goal, action, None)


@pytest.fixture(autouse=True)
def _headless_sdl(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")


def _n(env_id: str) -> int:
    return APAMS[env_id.split("/")[1].split("-")[0]]


def _actions(env, count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, size=(count, *env.action_space.shape)).astype(np.float32)


def _assert_same(a: Any, b: Any, where: str = "") -> None:
    """Bit-for-bit equality of observations and infos (dicts, arrays, numbers)."""
    if isinstance(a, dict):
        assert set(a) == set(b), where
        for key in a:
            _assert_same(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, (tuple, list)):
        assert type(a) is type(b) and len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{where}[{k}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, where
        assert np.array_equal(a, b), where
    else:
        assert type(a) is type(b) and a == b, f"{where}: {a!r} != {b!r}"


def _arrays(info: dict) -> list[np.ndarray]:
    found = []
    for value in info.values():
        if isinstance(value, np.ndarray):
            found.append(value)
        elif isinstance(value, dict):
            found.extend(_arrays(value))
    return found


def _python(code: str, cwd: Path, python: str = sys.executable) -> str:
    """Run ``code`` in a fresh interpreter that imports apam_gym from this repository."""
    env = dict(os.environ, PYTHONPATH=str(REPO), SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy")
    result = subprocess.run([python, "-c", code], cwd=cwd, env=env, capture_output=True,
                            text=True, timeout=600, check=False)
    assert result.returncode == 0, result.stderr
    return result.stdout


def _expected_tension(u: ApamEnv, i: int, length: float, p_in: float, p_out: float) -> float:
    """The exact model's tension, or above taut_length its documented tangent line."""
    apam = u.model.apams[i]
    taut = u.world.member_models[i].taut_length
    if length < taut:
        return float(apam.tension(length, p_in, p_out))
    return float(apam.tension(taut, p_in, p_out)
                 + apam.stiffness(taut, p_in, p_out) * (length - taut))


def _tension_scale(u: ApamEnv, i: int, length: float, p_in: float, p_out: float) -> float:
    """Size of the terms of eq. 4, the scale of its rounding error (N)."""
    apam = u.model.apams[i]
    slope = float(apam.d_outer_volume(min(length, u.world.member_models[i].taut_length)))
    return abs(p_in) * apam.area + abs(p_in - p_out) * abs(slope)


def _check_info(u: ApamEnv, info: dict, *, after_step: bool, reward: float | None = None) -> None:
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
        expected = _expected_tension(u, i, L, p_in, p_out)
        scale = _tension_scale(u, i, L, p_in, p_out)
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


# -- settled states (cached: several tests read the same equilibria) --------------------


class Settled(NamedTuple):
    env: ApamEnv
    info: dict
    action: np.ndarray


@cache
def _settle(env_id: str, action: tuple, load_force: tuple, steps: int, options: tuple) -> Settled:
    env = gym.make(env_id, load="constant", load_force=load_force, target="fixed",
                   max_episode_steps=steps + 1, **dict(options)).unwrapped
    env.reset(seed=0)
    held = np.asarray(action, dtype=np.float32)
    for _ in range(steps):
        *_, info = env.step(held)
    assert np.max(np.abs(env.world.velocities())) < 1e-6, "not settled"
    return Settled(env, info, held)


def settle(env_id: str, action, load_force=(0.0, 0.0), steps: int = 300, **options) -> Settled:
    """The state after holding one action and a constant load for ``steps`` env steps."""
    return _settle(env_id, tuple(float(a) for a in action),
                   tuple(float(f) for f in load_force), steps, tuple(sorted(options.items())))


# -- API conformance ---------------------------------------------------------------------


VARIANTS = {
    "default": {},
    "random load": {"load": "random"},
    "stiffness goal": {"stiffness_goal": "random", "load": "constant"},
    "rgb_array": {"render_mode": "rgb_array"},
    "goal mode": {"observation_mode": "goal", "stiffness_goal": "constant", "load": "step"},
}


@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_and_sb3_env_checkers_pass(env_id, variant):
    env = gym.make(env_id, **VARIANTS[variant])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env.unwrapped, skip_render_check=False)
        sb3_check_env(env.unwrapped, warn=True)
    unexpected = [str(w.message) for w in caught
                  if not any(text in str(w.message) for text in UNBOUNDED_BOX)]
    assert unexpected == []
    env.close()


def test_goal_mode_makes_a_goal_env_and_flat_mode_does_not():
    goal = gym.make("apam_gym/Triangle-v0", observation_mode="goal").unwrapped
    flat = gym.make("apam_gym/Triangle-v0").unwrapped
    assert isinstance(goal, ApamGoalEnv) and hasattr(goal, "compute_reward")
    # stable-baselines3 takes any env with compute_reward for a goal env
    assert type(flat) is ApamEnv and not hasattr(flat, "compute_reward")
    assert isinstance(goal.observation_space, gym.spaces.Dict)
    assert set(goal.observation_space.spaces) == {"observation", "achieved_goal", "desired_goal"}


@pytest.mark.parametrize(("env_id", "mode"), [("apam_gym/Triangle-v0", "sync"),
                                              ("apam_gym/Triangle-v0", "async"),
                                              ("apam_gym:apam_gym/Triangle-v0", "async")])
def test_make_vec_runs(env_id, mode):
    # The plain id needs apam_gym imported in the workers: true for forked workers (the
    # default start method on Linux up to Python 3.13); the "module:" form works with any.
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode=mode)
    try:
        observations, infos = envs.reset(seed=5)
        assert observations.shape == (2, 16)  # the default task: 6 + 3 n, load 2, goal 2
        # seeds 5 and 6: different random targets
        assert not np.array_equal(infos["target"][0], infos["target"][1])
        envs.action_space.seed(0)
        for _ in range(3):
            observations, rewards, terminated, truncated, infos = envs.step(envs.action_space.sample())
        assert observations.shape == (2, 16) and np.all(np.isfinite(observations))
        assert rewards.shape == (2,) and np.all(rewards <= 0)
        assert infos["pressures"].shape == (2, 2, 2)
        assert not np.any(terminated) and not np.any(truncated)
    finally:
        envs.close()


def test_sb3_subproc_vec_env_runs():
    # SubprocVecEnv starts its workers by forkserver (spawn where there is none): fresh
    # interpreters that have not imported apam_gym. The "module:" prefix of the id makes
    # gym.make import it there.
    envs = make_vec_env("apam_gym:apam_gym/Triangle-v0", n_envs=2, seed=0,
                        vec_env_cls=SubprocVecEnv)
    try:
        observations = envs.reset()
        assert observations.shape == (2, 16)  # the default task: 6 + 3 n, load 2, goal 2
        for _ in range(3):
            actions = np.stack([envs.action_space.sample() for _ in range(2)])
            observations, rewards, dones, infos = envs.step(actions)
        assert observations.shape == (2, 16) and np.all(np.isfinite(observations))
        assert rewards.shape == (2,) and not np.any(dones)
        assert not np.array_equal(infos[0]["target"], infos[1]["target"])
        assert infos[0]["lengths"].shape == (2,)
    finally:
        envs.close()


@pytest.mark.parametrize("env_id", IDS)
def test_pickled_env_continues_like_the_original(env_id):
    env = gym.make(env_id, load="random", stiffness_goal="random").unwrapped
    env.reset(seed=3)
    actions = _actions(env, 25, seed=1)
    for action in actions[:10]:
        env.step(action)
    copy = pickle.loads(pickle.dumps(env))
    for k, action in enumerate(actions[10:]):
        # bit for bit: the solver's warm starts are part of the pickled state (with loads,
        # length limits and contacts: tests/test_save_restore.py)
        _assert_same(env.step(action), copy.step(action), f"step {k}")


# -- seeding -----------------------------------------------------------------------------


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_gives_bit_identical_trajectories(env_id):
    options = {"load": "random", "stiffness_goal": "random"}
    first, second = gym.make(env_id, **options), gym.make(env_id, **options)
    actions = _actions(first, 30, seed=7)
    o1, i1 = first.reset(seed=11)
    o2, i2 = second.reset(seed=11)
    _assert_same(o1, o2, "reset observation")
    _assert_same(i1, i2, "reset info")
    for k, action in enumerate(actions):
        step1, step2 = first.step(action), second.step(action)
        for name, a, b in zip(("observation", "reward", "terminated", "truncated", "info"),
                              step1, step2, strict=True):
            _assert_same(a, b, f"step {k} {name}")


@pytest.mark.parametrize("env_id", IDS)
def test_different_seeds_give_different_random_targets(env_id):
    env = gym.make(env_id, stiffness_goal="random")
    low, high = GOAL_RANGES[env_id.split("/")[1].split("-")[0]]
    targets, goals = [], []
    for seed in range(6):
        _, info = env.reset(seed=seed)
        start = info["apex_position"]
        assert math.dist(info["target"], start) <= env.unwrapped.task_config.target_radius
        targets.append(tuple(info["target"]))
        goals.append(info["stiffness_goal"])
    assert len(set(targets)) == 6
    assert len(set(goals)) == 6
    assert all(low <= g <= high for g in goals)


# -- the info contract -------------------------------------------------------------------


@pytest.mark.parametrize("options", [{}, {"load": "random", "stiffness_goal": "random"},
                                     {"load": "constant", "target": "moving"}],
                         ids=["default", "load+goal", "constant load"])
@pytest.mark.parametrize("env_id", IDS)
def test_info_contract_after_reset_and_step(env_id, options):
    env = gym.make(env_id, **options)
    u = env.unwrapped
    observation, info = env.reset(seed=2)
    assert env.observation_space.contains(observation)
    _check_info(u, info, after_step=False)
    infos = [info]
    for action in _actions(env, 15, seed=4):
        observation, reward, terminated, truncated, info = env.step(action)
        assert env.observation_space.contains(observation)
        assert isinstance(reward, float) and terminated is False and truncated is False
        _check_info(u, info, after_step=True, reward=reward)
        infos.append(info)
    # no info shares an array with another (Gymnasium's check, over a whole episode)
    arrays = [a for info in infos for a in _arrays(info)]
    for i, a in enumerate(arrays):
        for b in arrays[i + 1:]:
            assert not np.shares_memory(a, b)


def test_model_exposes_what_a_model_based_controller_needs():
    u = gym.make("apam_gym/Tripod-v0").unwrapped
    model = u.model
    assert model.scene is u.scene
    assert model.apams == tuple(m.actuator.apam for m in u.scene.apams)
    assert model.pneumatics == u.pneumatics
    # one member model per APAM, of that APAM, regularised only near its taut end
    assert [m.apam for m in model.members] == list(model.apams)
    assert all(0.98 * a.max_length < m.taut_length < a.max_length
               for m, a in zip(model.members, model.apams, strict=True))
    assert callable(model.statics.apex_stiffness) and callable(model.statics.jacobian)


def test_flat_observation_follows_the_documented_table():
    env = gym.make("apam_gym/Triangle-v0", load="constant", load_force=(1.0, -3.0),
                   stiffness_goal="constant", stiffness_goal_value=400.0)
    u = env.unwrapped
    _, info = env.reset(seed=0)
    start = info["apex_position"].copy()
    for action in _actions(env, 5, seed=0):
        observation, _, _, _, info = env.step(action)
    n = 2
    apex, target = info["apex_position"], info["target"]
    assert observation.shape == (6 + 3 * n + 4,)
    np.testing.assert_allclose(observation[0:2], (apex - start) / 0.05, atol=1e-12)
    np.testing.assert_allclose(observation[2:4], u.world.velocities()[u.scene.apex] / 0.5,
                               atol=1e-12)
    np.testing.assert_allclose(observation[4:6], (target - apex) / 0.05, atol=1e-12)
    np.testing.assert_allclose(observation[6:10], _documented_action(info["pressures"]), atol=1e-12)
    low, high = u.world.min_lengths, u.world.max_lengths
    np.testing.assert_allclose(observation[10:12], 2 * (info["lengths"] - low) / (high - low) - 1,
                               atol=1e-12)
    np.testing.assert_allclose(observation[12:14], np.array([1.0, -3.0]) / 10.0, atol=1e-15)
    np.testing.assert_allclose(observation[14:16],
                               [math.log(400.0 / 300.0), math.log(info["apex_stiffness"] / 400.0)],
                               atol=1e-12)


@pytest.mark.parametrize("env_id", ["apam_gym/Single-v0", "apam_gym/Tripod-v0"])
def test_goal_mode_observation_is_the_flat_one_without_its_target_row(env_id):
    """The goal mode's "observation" is the flat observation with the target row (entries
    4 and 5) left out, the rest in order, bit for bit: both modes step the same truss for
    the same seed and actions. Catches the goal mode cutting the wrong entries (or the
    load or goal rows) out of the shared builder's row."""
    flat, goal = gym.make(env_id), gym.make(env_id, observation_mode="goal")
    observations = [(flat.reset(seed=4)[0], goal.reset(seed=4)[0])]
    for action in _actions(flat, 8, seed=4):
        observations.append((flat.step(action)[0], goal.step(action)[0]))
    n = _n(env_id)
    for one, other in observations:
        assert one.shape == (6 + 3 * n + 4,) and other["observation"].shape == (4 + 3 * n + 4,)
        np.testing.assert_array_equal(other["observation"], np.concatenate([one[:4], one[6:]]))
        # the target row the goal mode leaves out is in its goals ((t - a) / 0.05 to rounding)
        np.testing.assert_allclose(other["desired_goal"][:2] - other["achieved_goal"][:2], one[4:6], atol=1e-12)


@pytest.mark.parametrize("env_id", IDS)
def test_goal_mode_compute_reward_follows_the_reward_formulas(env_id):
    """compute_reward against the documented formulas computed here from info and the
    actions: for the step's own goals, for a batch, and for relabelled goals (HER) whose
    targets and stiffness goals differ (some beyond the ln 1000 cap). The goal env computes
    the position term from the scaled goals (apex / 0.05 m) and the stiffness term from
    ln(k / 300 N/m) - ln(k_goal / 300 N/m): rounding of terms of size |apex| /
    position_scale ~ 20 and ln(...) ~ 10, i.e. ~ 1e-14 (measured 4e-15); abs=1e-12.
    Catches a wrong goal scale, a missing cap, a smoothness term from the wrong
    previous action or left out of compute_reward."""
    env = gym.make(env_id, observation_mode="goal", stiffness_goal="random", load="random")
    u = env.unwrapped
    config = u.task_config
    observation, info = env.reset(seed=1)
    n = _n(env_id)
    assert observation["observation"].shape == (4 + 3 * n + 4,)
    assert observation["achieved_goal"].shape == observation["desired_goal"].shape == (3,)
    np.testing.assert_array_equal(info["pressures"], np.tile(START_PRESSURE, (n, 1)))
    previous = _documented_action(info["pressures"])  # a_{-1}: the start pressures' action
    achieved, desired, infos, expected = [], [], [], []
    for action in _actions(env, 6, seed=2) * 1.3:  # some entries out of range: clipped
        observation, reward, _, _, info = env.step(action)
        _check_info(u, info, after_step=True, reward=reward)
        np.testing.assert_allclose(observation["achieved_goal"][:2], info["apex_position"] / 0.05,
                                   rtol=1e-12)
        if info["apex_stiffness"] > 0:  # documented: clipped at 1e12 N/m (inf: held rigidly)
            assert observation["achieved_goal"][2] == pytest.approx(
                math.log(min(info["apex_stiffness"], 1e12) / 300.0), rel=1e-12)
        else:  # (undocumented) a floor that is beyond the cap from any goal >= 1 N/m
            assert observation["achieved_goal"][2] <= math.log(1.0 / 300.0) - LOG_CAP
        np.testing.assert_allclose(observation["desired_goal"],
                                   [*(info["target"] / 0.05), math.log(info["stiffness_goal"] / 300.0)],
                                   rtol=1e-12)
        terms = _reward_formula(config, info["apex_position"], info["target"],
                                info["apex_stiffness"], info["stiffness_goal"], action, previous)
        previous = np.clip(action.astype(float), -1.0, 1.0)
        for name, value in terms.items():
            assert info["reward_terms"][name] == pytest.approx(value, rel=1e-12, abs=1e-12), name
        assert reward == pytest.approx(sum(terms.values()), rel=1e-12, abs=1e-12)
        assert u.compute_reward(observation["achieved_goal"], observation["desired_goal"],
                                info) == pytest.approx(sum(terms.values()), rel=1e-12, abs=1e-12)
        achieved.append(observation["achieved_goal"])
        desired.append(observation["desired_goal"])
        infos.append((info, terms["smoothness"]))
        expected.append(sum(terms.values()))
    achieved, desired = np.array(achieved), np.array(desired)
    batch_infos = np.array([i for i, _ in infos])
    batch = u.compute_reward(achieved, desired, batch_infos)
    assert batch.shape == (6,)
    np.testing.assert_allclose(batch, expected, rtol=1e-12, atol=1e-12)

    # HER: the same transitions relabelled with other goals
    rng = np.random.default_rng(3)
    targets = np.array([i["apex_position"] for i, _ in infos]) + rng.uniform(-0.03, 0.03, (6, 2))
    k_goals = 300.0 * np.exp(rng.uniform(-5.5, 10.0, 6))  # 1.2 N/m to 6.6 MN/m
    # and two beyond the ln 1000 cap from what was achieved, whatever the trajectory
    achieved_k = [min(max(i["apex_stiffness"], 1e-3), 1e12) for i, _ in infos[:2]]  # as observed
    k_goals[:2] = [1500.0 * achieved_k[0], achieved_k[1] / 1500.0]
    relabelled = np.column_stack([targets / 0.05, np.log(k_goals / 300.0)])
    formula, capped = [], 0
    for (info, smoothness), target, k_goal in zip(infos, targets, k_goals, strict=True):
        terms = _reward_formula(config, info["apex_position"], target, info["apex_stiffness"],
                                k_goal, np.zeros(2 * n), np.zeros(2 * n))
        capped += terms["stiffness"] == -config.stiffness_weight * LOG_CAP
        formula.append(terms["position"] + terms["stiffness"] + smoothness)
    assert capped >= 2
    np.testing.assert_allclose(u.compute_reward(achieved, relabelled, batch_infos), formula,
                               rtol=1e-12, atol=1e-12)
    # a goal relabelled to what was achieved leaves only the smoothness cost
    np.testing.assert_allclose(u.compute_reward(achieved, achieved, batch_infos),
                               [s for _, s in infos], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("env_id", IDS)
def test_reward_formulas_and_flat_vs_goal_rewards_on_one_trajectory(env_id):
    """A flat and a goal env, same seed and actions, with a random load and stiffness
    goal: every step's reward terms and reward equal the documented formulas computed here
    from info and the actions, and the two envs' rewards agree step by step. The physics
    is the same code in both (positions bit-identical, asserted); the goal env computes the
    position and stiffness terms from the scaled goals, so they agree to rounding (measured
    4e-14 relative on a 0.04 stiffness term, ~1e-15 absolute): abs=1e-12. The flat env
    evaluates the formula as written (measured: exactly): rel=1e-14."""
    options = {"stiffness_goal": "random", "load": "random", "load_hold": 0.06}
    flat = gym.make(env_id, **options)
    goal = gym.make(env_id, observation_mode="goal", **options)
    config = flat.unwrapped.task_config
    _, flat_info = flat.reset(seed=3)
    _, goal_info = goal.reset(seed=3)
    previous = _documented_action(flat_info["pressures"])
    np.testing.assert_array_equal(previous, _documented_action(goal_info["pressures"]))
    loads = set()
    for action in _actions(flat, 12, seed=1) * 1.3:
        _, flat_reward, _, _, flat_info = flat.step(action)
        _, goal_reward, _, _, goal_info = goal.step(action)
        np.testing.assert_array_equal(flat_info["apex_position"], goal_info["apex_position"])
        assert flat_info["apex_stiffness"] == goal_info["apex_stiffness"]
        assert flat_info["stiffness_goal"] == goal_info["stiffness_goal"]
        loads.add(tuple(flat_info["load"]))
        terms = _reward_formula(config, flat_info["apex_position"], flat_info["target"],
                                flat_info["apex_stiffness"], flat_info["stiffness_goal"], action,
                                previous)
        previous = np.clip(action.astype(float), -1.0, 1.0)
        assert set(flat_info["reward_terms"]) == set(goal_info["reward_terms"]) == set(terms)
        for name, value in terms.items():
            assert flat_info["reward_terms"][name] == pytest.approx(value, rel=1e-14, abs=0), name
            assert goal_info["reward_terms"][name] == pytest.approx(value, rel=1e-12, abs=1e-12), name
        assert flat_reward == pytest.approx(sum(terms.values()), rel=1e-14, abs=0)
        assert goal_reward == pytest.approx(flat_reward, rel=1e-12, abs=1e-12)
    assert len(loads) > 1  # the random load changed within the run (held for 3 steps)


def test_stiffness_term_is_capped_and_a_non_positive_stiffness_costs_the_cap():
    """The documented cap: min(|ln(k / k_goal)|, ln 1000), and k <= 0 (a mechanism, an
    unstable state) costs the cap."""
    env = gym.make("apam_gym/Triangle-v0", stiffness_goal="constant", stiffness_goal_value=300.0)
    env.reset(seed=0)
    task = env.unwrapped.task
    weight = env.unwrapped.task_config.stiffness_weight
    apex = target = np.zeros(2)
    action = np.zeros(4)
    for k, expected in ((300.0, 0.0), (600.0, math.log(2.0)), (150.0, math.log(2.0)),
                        (3e5 * 0.999, math.log(999.0)), (3e5 * 1.001, LOG_CAP), (0.3 / 1.001, LOG_CAP),
                        (0.0, LOG_CAP), (-50.0, LOG_CAP)):
        terms = task.reward_terms(apex, target, k, action, action)
        assert terms["stiffness"] == pytest.approx(-weight * expected, rel=1e-12, abs=1e-15), k


def test_is_success_at_its_thresholds():
    """Apex within success_distance (5 mm) and |k / k_goal - 1| <= success_stiffness_ratio
    (0.1): states 1e-6 of the threshold inside and outside each. Catches a squared or
    per-component distance, a signed or logarithmic stiffness ratio (|ln 0.9| = 0.105)."""
    env = gym.make("apam_gym/Triangle-v0", stiffness_goal="constant", stiffness_goal_value=400.0)
    env.reset(seed=0)
    task = env.unwrapped.task
    target = np.array([0.013, 0.091])
    inside, outside = 1 - 1e-6, 1 + 1e-6
    for angle in (0.0, 0.7, 2.4, -1.9):  # along a diagonal a per-component test differs
        u = np.array([math.cos(angle), math.sin(angle)])
        for k in (400.0, 400.0 * (1 + 0.1 * inside), 400.0 * (1 - 0.1 * inside)):
            assert task.is_success(target + 0.005 * inside * u, target, k) is True
            assert task.is_success(target + 0.005 * outside * u, target, k) is False
        for k in (400.0 * (1 + 0.1 * outside), 400.0 * (1 - 0.1 * outside), 0.0, -400.0, 4e5):
            assert task.is_success(target + 0.001 * u, target, k) is False
    # without a stiffness goal only the distance counts
    plain = gym.make("apam_gym/Triangle-v0", stiffness_goal="none", success_distance=0.002)
    plain.reset(seed=0)
    task = plain.unwrapped.task
    for k in (-5.0, 0.0, 1e6):
        assert task.is_success(target + np.array([0.0, 0.002 * inside]), target, k) is True
        assert task.is_success(target + np.array([0.002 * outside, 0.0]), target, k) is False


def test_is_success_in_a_run_is_the_formula_applied_to_info():
    """info["is_success"] every step equals the documented thresholds applied to info's own
    apex_position, target and apex_stiffness. The thresholds are set from a first run of
    the same open-loop actions (the goal does not change the physics) so that the second
    run has steps that succeed, that fail only by distance and that fail only by
    stiffness."""
    rng = np.random.default_rng(0)
    start = np.tile(_documented_action(START_PRESSURE), 3)
    actions = (start + rng.normal(0.0, 0.03, (40, 6))).astype(np.float32)
    options = {"target": "fixed", "target_offset": (0.0, -0.006), "load": "constant",
               "load_force": (0.0, -2.0), "stiffness_goal": "constant"}

    def run(**more):
        env = gym.make("apam_gym/Tripod-v0", **options, **more)
        _, info = env.reset(seed=0)
        infos = [info]
        for action in actions:
            infos.append(env.step(action)[4])
        return infos

    first = run()
    distance = float(np.median([i["apex_error"] for i in first]))
    goal = float(np.median([i["apex_stiffness"] for i in first]))
    infos = run(success_distance=distance, stiffness_goal_value=goal)
    kinds = set()
    for info in infos:
        close = math.dist(info["apex_position"], info["target"]) <= distance
        stiff = abs(info["apex_stiffness"] / goal - 1) <= 0.1
        assert info["stiffness_goal"] == goal
        assert info["is_success"] is (close and stiff)
        kinds.add((close, stiff))
    assert {(True, True), (True, False), (False, True)} <= kinds


# -- chamber pressures in the env ----------------------------------------------------------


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
    n = _n(env_id)
    _, info = env.reset(seed=0)
    p0 = np.tile(START_PRESSURE, (n, 1))
    np.testing.assert_array_equal(info["pressures"], p0)
    # within the box, float32 as the env receives it; the first inner chamber commanded
    # toward vacuum, the first outer one close to its maximum
    action = np.random.default_rng(5).uniform(-0.9, 0.9, 2 * n).astype(np.float32)
    action[0], action[1] = -0.5, 0.9
    command = _documented_command(action)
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
    n = _n(env_id)
    _, info = env.reset(seed=0)
    pressure = np.tile(START_PRESSURE, (n, 1))
    np.testing.assert_array_equal(info["pressures"], pressure)
    tau = np.array([tau_inner, tau_outer])
    decay = np.where(tau > 0, np.exp(-0.02 / np.where(tau > 0, tau, 1.0)), 0.0)
    rng = np.random.default_rng(11)
    for k in range(25):
        action = (rng.choice([-1.0, 1.0], 2 * n) * rng.choice([1.0, 3.0], 2 * n)).astype(np.float32)
        command = _documented_command(action)
        pressure = command + (pressure - command) * decay
        *_, truncated, info = env.step(action)
        assert truncated is False and info["numerical_failure"] is False
        np.testing.assert_allclose(info["pressures"], pressure, rtol=1e-9, atol=1e-9 * 101325.0,
                                   err_msg=f"step {k}")
        if tau_inner == 0:
            np.testing.assert_array_equal(info["pressures"][:, 0], command[:, 0])


# -- task schedules --------------------------------------------------------------------


def test_load_schedules():
    step = gym.make("apam_gym/Single-v0", load="step", load_force=(0.0, -3.0), load_step_time=0.1)
    step.reset(seed=0)
    action = np.full(2, 0.7, dtype=np.float32)
    loads = [step.step(action)[4]["load"] for _ in range(8)]
    # 0.1 s = 5 steps of 0.02 s: steps 0..4 unloaded, from step 5 on loaded
    for k, load in enumerate(loads):
        np.testing.assert_array_equal(load, [0.0, -3.0] if k >= 5 else [0.0, 0.0])

    random = gym.make("apam_gym/Single-v0", load="random", load_hold=0.1, load_random_max=2.0)
    random.reset(seed=0)
    loads = np.array([random.step(action)[4]["load"] for _ in range(15)])
    # held for 5 steps, then a new draw
    for block in (loads[0:5], loads[5:10], loads[10:15]):
        np.testing.assert_array_equal(block, np.broadcast_to(block[0], block.shape))
    assert len({tuple(b) for b in loads[::5]}) == 3
    assert np.all(np.hypot(loads[:, 0], loads[:, 1]) <= 2.0)


def test_random_loads_are_uniform_in_the_disk_of_load_random_max():
    """The documented law: uniform in the disk of radius load_random_max (TaskConfig), so
    every load is within it, a quarter of them (the area) within half its radius, and the
    mean is zero. 4000 draws: binomial sigma of the quarter 0.007, sigma of a mean
    component (3.2 / 2) / sqrt(4000) = 0.025 N; 4 sigma. Catches a normal law (unbounded),
    a uniform magnitude (half within half the radius), a biased direction."""
    task = Task(TaskConfig(load="random", load_random_max=3.2, load_hold=0.02), 0.02)
    task.reset(np.random.default_rng(0), np.zeros(2))
    loads = np.array([task.load(step) for step in range(4000)])
    magnitude = np.hypot(loads[:, 0], loads[:, 1])
    assert np.max(magnitude) <= 3.2 and np.max(magnitude) > 3.15
    assert abs(np.mean(magnitude <= 1.6) - 0.25) < 4 * 0.007
    np.testing.assert_allclose(np.mean(loads, axis=0), 0.0, atol=4 * 0.025)
    for bad in (-0.5, math.nan, math.inf, 2e4, True):
        with pytest.raises(ValueError, match=r"load_random_max must be a finite number in \[0.0, 10000.0\]"):
            TaskConfig(load_random_max=bad)
    with pytest.raises(ValueError, match="load_random_scale"):  # the old name is not a field
        TaskConfig().replace({"load_random_scale": 2.0})


def test_moving_target_turns_on_its_circle():
    env = gym.make("apam_gym/Triangle-v0", target="moving", target_radius=0.01, target_period=0.4)
    _, info = env.reset(seed=0)
    centre = info["apex_position"] + np.array([0.0, 0.01])
    targets = [info["target"]]
    for _ in range(20):
        targets.append(env.step(env.action_space.sample())[4]["target"])
    targets = np.array(targets)
    np.testing.assert_allclose(np.linalg.norm(targets - centre, axis=1), 0.01, rtol=1e-12)
    # a period of 0.4 s is 20 steps: back to the start
    np.testing.assert_allclose(targets[20], targets[0], atol=1e-12)
    assert np.linalg.norm(targets[10] - targets[0]) == pytest.approx(0.02, rel=1e-9)


def test_reset_noise_spreads_the_starting_pressures_within_the_limits():
    env = gym.make("apam_gym/Tripod-v0", reset_noise=0.5)
    quiet = gym.make("apam_gym/Tripod-v0")
    _, base = quiet.reset(seed=0)
    starts = []
    for seed in range(4):
        _, info = env.reset(seed=seed)
        p = info["pressures"]
        assert np.all(p >= LDPE_LOWER) and np.all(p <= LDPE_UPPER)
        spread = 0.5 * (LDPE_UPPER - LDPE_LOWER) / 2
        assert np.all(np.abs(p - base["pressures"]) <= spread + 1e-9)
        starts.append(p.tobytes())
    assert len(set(starts)) == 4
    # default start: inner chambers at 0 Pa, outer at mid range
    np.testing.assert_array_equal(base["pressures"], [[0.0, 10e3]] * 3)


@pytest.mark.parametrize("name", list(apam_gym.ENVIRONMENTS))
def test_a_reset_places_the_batchs_world_anew(name):
    """The batch's world is kept from episode to episode and placed anew by each reset:
    an episode after a first one is bit for bit the first episode of a new env on the
    same seed. Both episodes run bang-bang actions, which drive members onto their
    limits and the grounded trusses onto their ground, where pymunk's warm starts and
    the ground's bias velocities carry over from substep to substep; the first one ends
    in the middle of that. A reset that left a warm start, a bias velocity, the
    leapfrog's last kick or a frozen truss in place would differ."""
    def episode(env, seed: int) -> list:
        rng = np.random.default_rng(seed)
        outcomes = [env.reset(seed=seed)]
        for _ in range(30):
            outcomes.append(env.step(rng.choice([-1.0, 1.0], size=env.action_space.shape)))
        return outcomes

    env = ApamEnv(apam_gym.ENVIRONMENTS[name][0])
    episode(env, seed=1)
    world = env.world
    reused = episode(env, seed=2)
    assert env.world is world
    fresh = episode(ApamEnv(apam_gym.ENVIRONMENTS[name][0]), seed=2)
    for (*kept, kept_info), (*new, new_info) in zip(reused, fresh, strict=True):
        for a, b in zip(kept, new, strict=True):
            np.testing.assert_array_equal(a, b)
        assert kept_info.keys() == new_info.keys()
        for key in kept_info:
            if key != "reward_terms":
                np.testing.assert_array_equal(kept_info[key], new_info[key], err_msg=key)
        assert kept_info.get("reward_terms") == new_info.get("reward_terms")


@pytest.mark.parametrize("name", list(apam_gym.ENVIRONMENTS))
def test_an_episode_after_a_numerical_failure_is_a_fresh_one(name):
    """The kept world carries nothing of an episode that ended in a numerical failure (a
    node's velocity made NaN, as a blow-up inside pymunk's step leaves it): the episode
    after its reset is bit for bit the first episode of a new env on the same seed. A NaN
    impulse that reached the space's static body (through a joint on it, as a guide's
    groove on its NaN node gave one) would fail every step after it."""
    def episode(env, seed: int) -> list:
        rng = np.random.default_rng(seed)
        outcomes = [env.reset(seed=seed)[0]]
        for _ in range(20):
            observation, reward, _, truncated, info = env.step(rng.uniform(-1, 1, size=env.action_space.shape))
            outcomes += [observation, reward, truncated, info["numerical_failure"]]
        return outcomes

    env = ApamEnv(apam_gym.ENVIRONMENTS[name][0])
    env.reset(seed=1)
    env.world.batch._bodies[0][0].velocity = (math.nan, math.nan)
    _, _, _, truncated, info = env.step(env.action_space.sample())
    assert truncated and info["numerical_failure"]
    kept = episode(env, seed=2)
    fresh = episode(ApamEnv(apam_gym.ENVIRONMENTS[name][0]), seed=2)
    for a, b in zip(kept, fresh, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not any(kept[4::4])  # (no failure in either)


def test_episode_is_truncated_by_the_registered_time_limit():
    env = gym.make("apam_gym/Single-v0")
    env.reset(seed=0)
    action = np.array([0.7, 0.5], dtype=np.float32)
    for k in range(1, 201):
        _, _, terminated, truncated, _ = env.step(action)
        assert terminated is False
        assert truncated == (k == 200)


# -- documentation -----------------------------------------------------------------------

_TABLE_ROW = re.compile(r"^\s*\|\s*`(\w+)`\s*\|[^|]*\|\s*([^|]+?)\s*\|\s*$", re.MULTILINE)


def _documented_defaults(doc: str) -> dict[str, Any]:
    """``name -> default`` from the rows ``| `name` | meaning | default |`` of a docstring."""
    defaults = {}
    for name, text in _TABLE_ROW.findall(doc):
        text = text.strip("`")
        try:
            defaults[name] = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            defaults[name] = text
    return defaults


def test_documented_defaults_equal_the_code():
    for cls in (TaskConfig, ActuatorSpec):
        documented = _documented_defaults(cls.__doc__)
        fields = {f.name: f.default for f in dataclasses.fields(cls)}
        assert set(documented) == set(fields), cls
        for name, default in fields.items():
            # None: the chamber limit comes from the material preset
            assert documented[name] == ("material" if default is None else default), name
    documented = _documented_defaults(ApamEnv.__doc__)
    parameters = inspect.signature(ApamEnv.__init__).parameters
    for name in ("render_mode", "observation_mode", "reset_noise"):
        assert documented[name] == parameters[name].default, name
    scene_defaults = {f.name: f.default for f in dataclasses.fields(Scene)}
    for name in ("time_step", "substeps", "max_substeps"):
        assert documented[name] == scene_defaults[name], name
        assert all(getattr(load_scene(s.lower()), name) == documented[name] for s in NAMES)
    for name in NAMES:
        scene = load_scene(name.lower())
        assert scene.nodes[scene.apex].mass == documented["apex_mass"]
    # "200 steps of 0.02 s": the registered limit
    assert all(gym.spec(env_id).max_episode_steps == 200 for env_id in IDS)


# -- bad kwargs and actions --------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"stiffnes_goal": "constant"}, r"stiffnes_goal"),
        ({"scene": "pentagon"}, r"scene must be one of"),
        ({"target": "wander"}, r"target must be one of"),
        ({"load": "wind"}, r"load must be one of"),
        ({"stiffness_goal": "soft"}, r"stiffness_goal must be one of"),
        ({"observation_mode": "image"}, r"observation_mode"),
        ({"render_mode": "ascii"}, r"render_mode"),
        ({"reset_noise": 2.0}, r"reset_noise"),
        ({"apex_mass": -0.1}, r"apex_mass"),
        ({"apex_mass": 0.0}, r"apex_mass"),
        ({"membrane_length": 0.06}, r"membrane_length"),
        ({"damping": -1.0}, r"damping"),
        ({"cells": 0}, r"cells"),
        ({"load_force": (0.0, math.nan)}, r"load_force"),
        ({"target_radius": -0.01}, r"target_radius"),
        ({"time_step": 0.0}, r"time_step"),
        ({"inner_min": -2e5}, r"inner_min"),
    ],
)
def test_bad_make_kwargs_raise_value_error_naming_the_key(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        gym.make("apam_gym/Triangle-v0", **kwargs)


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
        _assert_same(a, b)


@pytest.mark.parametrize("integrator", ["batch", "adaptive"])
def test_a_state_that_cannot_be_integrated_ends_the_episode(monkeypatch, integrator):
    """pymunk's stepping turns every body's position NaN: the step is truncated as a
    numerical failure with its reason, the env keeps its last good state and finite
    values, and a reset starts cleanly."""
    env = gym.make("apam_gym/Triangle-v0", integrator=integrator)
    u = env.unwrapped
    env.reset(seed=0)
    env.step(env.action_space.sample())
    before = u.world.positions()

    def poison(step):
        def poisoned(*args):
            result = step(*args)
            for body in u.world.space.bodies:
                body.position = (math.nan, math.nan)
            return result
        return poisoned

    if integrator == "batch":  # the compiled substep loop, whole
        monkeypatch.setattr(u.world.batch, "_run_substeps", poison(u.world.batch._run_substeps))
    else:  # each of pymunk's steps
        monkeypatch.setattr(u.world.space, "step", poison(u.world.space.step))
    observation, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert truncated is True and terminated is False
    assert info["numerical_failure"] is True and isinstance(info["failure_reason"], str)
    assert np.all(np.isfinite(observation)) and math.isfinite(reward)
    np.testing.assert_array_equal(u.world.positions(), before)  # the last good state
    observation, info = env.reset(seed=1)
    assert np.all(np.isfinite(observation)) and info["numerical_failure"] is False


# -- physics: settled states against the model -----------------------------------------


# The default env, held for 300 steps (6 s): with c = 1 N s/m on 0.2 kg (the least
# damping the shipped scenes have had) an amplitude decays as exp(-c t / 2 m) = e^-15.
SINGLE_CASES = [
    # action [p_in, p_out], downward load (N), apex mass (kg), more options
    ((0.67, 0.0), 0.0, 0.2, {}),  # p_in ~ 0: the mass hangs near the rest length
    ((0.7, 0.5), 2.0, 0.2, {}),
    ((0.75, 1.0), 5.0, 0.2, {}),
    ((-0.3, 1.0), 5.0, 0.2, {}),  # inner vacuum: a short actuator, in the contact regime
    ((0.9, 0.9), 0.0, 0.2, {}),  # close to the taut end
    ((0.75, 1.0), 0.0, 0.5, {"damping": 4.0}),  # a heavier mass, through apex_mass
]


@pytest.mark.parametrize(("action", "load", "mass", "options"), SINGLE_CASES)
def test_single_mass_settles_where_the_apam_carries_weight_and_load(action, load, mass, options):
    state = settle("apam_gym/Single-v0", action, (0.0, -load), apex_mass=mass, **options)
    u, info = state.env, state.info
    # the chambers reached their commands (6 s against tau = 0.05 s)
    np.testing.assert_allclose(info["pressures"], _documented_command(state.action), rtol=1e-12)
    (p_in, p_out), = info["pressures"]
    apam = u.model.apams[0]
    carried = mass * G + load  # weight plus load, both downward: the actuator pushes

    def balance(L):
        return apam.tension(L, p_in, p_out) + carried

    low, high = u.world.min_lengths[0], u.world.member_models[0].taut_length
    assert balance(low) < 0 < balance(high)  # one root: T rises with L (k > 0)
    expected = brentq(balance, low, high, xtol=1e-15, rtol=1e-15)
    assert abs(info["lengths"][0] - expected) < 1e-5  # 0.01 mm
    assert info["tensions"][0] == pytest.approx(-carried, rel=1e-4)
    assert info["apex_position"][0] == pytest.approx(0.0, abs=1e-9)  # the guide


def test_single_without_gravity_settles_at_the_rest_length():
    state = settle("apam_gym/Single-v0", (0.67, 0.5), gravity=None)
    (p_in, p_out), = state.info["pressures"]
    rest = state.env.model.apams[0].rest_length(p_in, p_out)
    assert abs(state.info["lengths"][0] - rest) < 1e-5
    assert abs(state.info["tensions"][0]) < 1e-6
    # with gravity the same pressures hold the mass lower
    loaded = settle("apam_gym/Single-v0", (0.67, 0.5))
    assert loaded.info["lengths"][0] < rest - 1e-3


@pytest.mark.parametrize(("action", "limit"), [((-1.0, 0.0), "min"), ((0.8, -0.2), "max")])
def test_single_length_limits_hold_at_rest(action, limit):
    """Full inner vacuum collapses the actuator onto its disk stack; a positive inner
    pressure above the outer one pushes it to the taut membrane. The hard limits hold."""
    state = settle("apam_gym/Single-v0", action)
    u, info = state.env, state.info
    L = info["lengths"][0]
    (p_in, p_out), = info["pressures"]
    weight = 0.2 * G
    if limit == "min":
        # the model pulls harder than the weight at the limit: only the joint stops it
        assert u.model.apams[0].tension(L, p_in, p_out) - weight > 0
        assert abs(L - u.world.min_lengths[0]) < 1e-6
    else:
        assert info["tensions"][0] + weight < 0
        assert abs(L - u.world.max_lengths[0]) < 1e-6
        # above taut_length the tension is the model's tangent line there
        assert L > u.world.member_models[0].taut_length
    expected = _expected_tension(u, 0, float(L), p_in, p_out)
    assert info["tensions"][0] == pytest.approx(expected, rel=1e-9)


# Faster settling for the probes: more damping and instantaneous chambers change the
# way to the equilibrium, not the equilibrium.
QUICK = {"damping": 8.0, "tau_inner": 0.0, "tau_outer": 0.0, "steps": 100}

TRIANGLE_CASES = [
    ((0.7, 0.5, 0.7, 0.5), (0.0, -2.0), {}),  # the default env
    ((0.7, 0.5, 0.8, 0.9), (0.0, -2.0), QUICK),  # unequal members: the apex is off-centre
    ((0.75, 1.0, 0.75, 1.0), (1.0, -2.0), QUICK),
    ((0.8, 0.9, 0.7, 0.6), (-1.5, 0.5), QUICK),
]


@pytest.mark.parametrize(("action", "load", "options"), TRIANGLE_CASES)
def test_settled_triangle_apex_is_in_force_balance(action, load, options):
    state = settle("apam_gym/Triangle-v0", action, load, **options)
    u, info = state.env, state.info
    positions = u.world.positions()
    apex = u.scene.apex
    weight = u.scene.nodes[apex].mass * np.array([0.0, -G])
    total = weight + np.array(load)
    for i, (a, b) in enumerate(u.world.members):
        base = a if b == apex else b
        toward_base = (positions[base] - positions[apex]) / info["lengths"][i]
        (p_in, p_out) = info["pressures"][i]
        assert info["lengths"][i] < u.world.member_models[i].taut_length
        total += u.model.apams[i].tension(info["lengths"][i], p_in, p_out) * toward_base
    # measured 3e-10 of the weight (residual motion after 100 QUICK steps, 7e-15 after the
    # default env's 300)
    assert np.linalg.norm(total) < 1e-8 * np.linalg.norm(weight)


# The tower sways slowly (its slowest mode decays ~150x per second with damping 20, the
# fastest of 8, 11, 14 and 20 N s/m); after 300 steps (6 s) its nodes move < 1e-10 m/s.
TOWER_SETTLE = {**QUICK, "damping": 20.0, "steps": 300}
TOWER_ACTION, TOWER_LOAD = (0.75, 1.0) * 5, (0.5, -1.0)

def _unbalanced_force(u: ApamEnv, info: dict, load: np.ndarray) -> np.ndarray:
    """(2 F,) net force on the free nodes of member tensions (info's: the model's tension as
    the simulation applies it), weights and the load, minus the part the rigid members
    and guides can take (least squares on their directions): zero at a static equilibrium."""
    positions = u.world.positions()
    free = list(u.world.free)
    force = np.zeros_like(positions)
    for node in free:
        force[node] = u.scene.nodes[node].mass * np.array([0.0, -G])
    force[u.scene.apex] += load
    for (a, b), tension in zip(u.world.members, info["tensions"], strict=True):
        toward_b = (positions[b] - positions[a]) / math.dist(positions[a], positions[b])
        force[a] += tension * toward_b
        force[b] -= tension * toward_b
    reactions = []
    for a, b in u.world.rigid:  # a rigid member's unknown tension acts along it at both ends
        column = np.zeros_like(positions)
        toward_b = (positions[b] - positions[a]) / math.dist(positions[a], positions[b])
        column[a], column[b] = toward_b, -toward_b
        reactions.append(column[free].ravel())
    for node, direction in u.world.guides:  # a guide pushes normal to its direction
        column = np.zeros_like(positions)
        column[node] = (-direction[1], direction[0])
        reactions.append(column[free].ravel())
    residual = force[free].ravel()
    if reactions:
        C = np.array(reactions).T
        residual = residual - C @ np.linalg.lstsq(C, residual, rcond=None)[0]
    return residual


BALANCE_CASES = [
    # env_id, action, load (N), settle options, tolerance (of the free nodes' weight)
    ("apam_gym/Tripod-v0", (0.8, 0.9) * 3, (1.0, -2.0), QUICK, 1e-11),
    ("apam_gym/Tripod-v0", (0.7, 0.5, 0.9, 0.3, 0.7, 0.5), (0.0, -3.0), QUICK, 1e-11),
    ("apam_gym/Tripod-v0", (0.9, 0.95, 0.6, 0.2, 0.8, 0.7), (0.5, -4.0), QUICK, 1e-11),
    ("apam_gym/Tripod-v0", (0.7, 0.5, 0.9, 0.3, 0.7, 0.5), (-1.0, -1.0), {}, 1e-11),  # default env
    ("apam_gym/Tower-v0", TOWER_ACTION, TOWER_LOAD, TOWER_SETTLE, 1e-9),
]


@pytest.mark.parametrize(("env_id", "action", "load", "options", "tolerance"), BALANCE_CASES)
def test_settled_truss_is_in_force_balance_at_every_free_node(env_id, action, load, options,
                                                             tolerance):
    """At rest under held pressures and a load, member tensions + weights + load at every
    free node lie in the span of the constraint directions (the Tower's rigid chord carries
    an unknown force): least-squares residual ~ 0. Settled 100 steps (2 s; QUICK) or 300
    (6 s: the default env, the Tower). Measured on the Tripod: 2.2e-13 of the weight
    (residual motion, vmax < 1e-13 m/s); tolerance 1e-11. The Tower, 1e-9: its rigid chord
    carries load, which a damping blind to constraint forces turned into a bias of 1.7e-2
    (the world's damping now takes its accelerations from the measured kicks)."""
    state = settle(env_id, action, load, **options)
    u, info = state.env, state.info
    assert np.max(np.abs(u.world.velocities())) < 2e-9
    # joint-free: no member on a length limit (a limit's force would be one more unknown)
    assert np.all(info["lengths"] > u.world.min_lengths) and np.all(info["lengths"] < u.world.max_lengths)
    # info's tensions are the model's: the exact Apam below the regularised taut end
    for i, (L, (p_in, p_out)) in enumerate(zip(info["lengths"], info["pressures"], strict=True)):
        assert L < u.world.member_models[i].taut_length
        assert info["tensions"][i] == pytest.approx(u.model.apams[i].tension(L, p_in, p_out), rel=1e-9)
    weight = G * sum(u.scene.nodes[i].mass for i in u.world.free)
    residual = _unbalanced_force(u, info, np.array(load))
    assert np.max(np.abs(residual)) < tolerance * weight


# Probes: settle under F and under F +- dF d, for d along the load and perpendicular to it.
# The central difference's truncation error scales as dF^2: at the Tripod's and Triangle's
# states 2e-5 with dF = 5 % of |F|, 1e-6 with 1 %, 4e-8 with 0.2 % (worst, Single: 5e-5,
# 2e-6, 8e-8). The settled positions are good to ~1e-13 m there, against displacements of
# ~1e-5 m.
PROBE_FRACTION = 0.002
PROBE_TOLERANCE = 3e-7  # 4x the worst measured (8e-8)

STIFFNESS_CASES = [
    # env_id, action, load (N), settle options, probed directions, effect of dropping the
    # geometric term (T/L)(I - n n^T) (measured, along / perpendicular to the load)
    ("apam_gym/Single-v0", (0.7, 0.5), (0.0, -2.0), QUICK, ("along",)),  # 0: along the member
    ("apam_gym/Single-v0", (0.8, 0.9), (0.0, -4.0), QUICK, ("along",)),  # (the guide holds it sideways)
    ("apam_gym/Triangle-v0", (0.7, 0.5, 0.7, 0.5), (0.0, -2.0), QUICK, ("along", "across")),  # 2.3 / 13 %
    ("apam_gym/Triangle-v0", (0.75, 1.0, 0.75, 1.0), (1.0, -2.0), QUICK, ("along", "across")),  # 3.1 / 8 %
    ("apam_gym/Tripod-v0", (0.8, 0.9) * 3, (1.0, -2.0), QUICK, ("along", "across")),  # 1.4 / 6 %
    ("apam_gym/Tripod-v0", (0.7, 0.5, 0.9, 0.3, 0.7, 0.5), (0.0, -3.0), QUICK, ("along", "across")),  # 4.7 / 16 %
    # 24 / 29 %; the rigid chord enters as a constraint with its geometric stiffness
    ("apam_gym/Tower-v0", TOWER_ACTION, TOWER_LOAD, TOWER_SETTLE, ("along", "across")),
]


def _stiffness_without_geometric_term(u: ApamEnv, direction: np.ndarray) -> float:
    """The model's apex stiffness along direction with every tension set to zero in K."""
    world = u.world
    positions = world.positions()
    _, stiffness = world.tensions_and_stiffnesses()
    rigid = len(world.rigid)
    return u.model.statics.apex_stiffness(
        positions, np.vstack([world.members, world.rigid]), world.free, u.scene.apex,
        np.concatenate([stiffness, np.zeros(rigid)]), np.zeros(len(stiffness) + rigid),
        direction, world.rigid, world.guides)


@pytest.mark.parametrize(("env_id", "action", "load", "options", "directions"), STIFFNESS_CASES,
                         ids=[f"{c[0].split('/')[1]}-{i}" for i, c in enumerate(STIFFNESS_CASES)])
def test_reported_apex_stiffness_matches_a_load_probe_of_the_simulation(
        env_id, action, load, options, directions):
    """Settle under load F, then under F +- dF d: the measured stiffness along d is
    2 dF / (displacement difference . d). Along d = e = F / |F| it is info's apex_stiffness;
    across the load (d perpendicular to e) the model's stiffness at the same state
    (1 / d^T K^-1 d, World.apex_stiffness). Tolerance 3e-7 (PROBE_TOLERANCE) against a
    geometric term worth 1.4 % or more wherever it is not zero by symmetry. The Tower's
    rigid chord carries load: a damping blind to constraint forces put it off by 6.4e-3
    along the load and 6.4e-4 across."""
    load = np.array(load)
    e = load / np.linalg.norm(load)
    dF = PROBE_FRACTION * np.linalg.norm(load)
    state = settle(env_id, action, load, **options)
    u = state.env
    reported = state.info["apex_stiffness"]
    assert reported > 0
    assert reported == u.world.apex_stiffness(e)
    for name in directions:
        d = e if name == "along" else np.array([-e[1], e[0]])
        plus = settle(env_id, action, load + dF * d, **options)
        minus = settle(env_id, action, load - dF * d, **options)
        # stay clear of the model's contact boundary (the stiffness has a kink there), of
        # the regularised taut end and of the length limits; settled to ~1e-13 m
        for probe in (state, plus, minus):
            assert np.max(np.abs(probe.env.world.velocities())) < 2e-9
            for i, L in enumerate(probe.info["lengths"]):
                assert abs(L - u.model.apams[i].contact_length) > 2e-3
                assert u.world.min_lengths[i] < L < u.world.member_models[i].taut_length
        displacement = (plus.info["apex_position"] - minus.info["apex_position"]) @ d
        measured = 2 * dF / displacement
        model = reported if name == "along" else u.world.apex_stiffness(d)
        assert measured == pytest.approx(model, rel=PROBE_TOLERANCE), name
        # the probe can tell the geometric term (where the geometry does not cancel it)
        if env_id != "apam_gym/Single-v0":
            without = _stiffness_without_geometric_term(u, d)
            assert abs(without / model - 1) > 1e4 * PROBE_TOLERANCE, name


# -- apex stiffness where length limits act ----------------------------------------------

# A member resting on a length limit is a constraint while the limit's reaction holds it
# there (World.contacts): these probe the simulator itself, a World stepped directly.
# Settle 150 steps at a fixed 200 substeps per step, then 40 at 1000 (the probe's own
# substep), then 40 more from there under F + dF e and under F - dF e: k_fd = 2 dF / (e .
# (u+ - u-)). The substep is fixed because a soft joint holding a member on its limit gives
# way by about one substep's kick (h^2 F / m) and chatters by that: 1.4e-5 m of apex motion
# on the triangle case at the adaptive 68 substeps per step, 1.6e-6 m at 200, 6e-8 m at
# 1000 (measured), against 2 dF / k ~ 2e-4 m. dF = 0.04 N: the probe's error on the
# triangle was 4e-6 at 0.02 N, 3e-5 at 0.04 N and 8e-5 at 0.1 N (the central difference's
# truncation grows as dF^2, the settle's residual motion weighs more as dF shrinks), and
# 0.04 N is under a two-hundredth of the smallest limit reaction (9.7 N), which keeps every
# limit held.
LIMIT_SUBSTEPS = (200, 1000)
LIMIT_PROBE = 0.04  # N
LIMIT_CASES = {
    # scene, action, load (N), probed direction, member on its limit, which limit, damping
    # (N s/m; for a quick settle, not the equilibrium)
    # full vacuum pulls the APAM onto its disk stack; 7.9 kPa inside and 8 kPa outside push
    # it onto its taut membrane
    "single-stack": ("single", (-1.0, 0.0), (0.0, -2.0), (0.6, -0.8), 0, "min", 8.0),
    "single-taut": ("single", (0.8, -0.2), (0.0, -2.0), (0.6, -0.8), 0, "max", 8.0),
    # left APAM inflated (p_in > p_out) onto its taut membrane; the apex swings about it
    "triangle-taut": ("triangle", (1.0, -1.0, 0.7, 0.5), (0.0, -2.0), (0.0, -1.0), 0, "max", 20.0),
    # middle APAM at full vacuum on its disk stack, the apex 20 mm above its base
    "tripod-stack": ("tripod", (0.7, 0.5, -1.0, -1.0, 0.7, 0.5), (0.0, -2.0), (0.8, -0.6), 1, "min",
                     15.0),
    # the upper left APAM at full vacuum on its disk stack, the rigid chord in the statics
    "tower-stack": ("tower", (0.75, 1.0) * 3 + (-1.0, -1.0, 0.75, 1.0), (0.5, -1.0), (0.5, -1.0), 3,
                    "min", 40.0),
}
# |k_fd / k - 1| measured: triangle 1.7e-5, tripod 6.7e-6, tower 2.1e-5 (the settle's
# residual motion and the dF^2 truncation). 2e-4 is 8x the worst and 70x below the
# smallest error of the bugs it is there to catch: the limit ignored (the old
# apex_stiffness, the model stiffness of every member: 29, 47 and 65 % off), the held
# member's geometric stiffness from its model tension instead of its total force (75 to
# 240 %), or left out (1.4, 12 and 47 %).
LIMIT_PROBE_TOLERANCE = 2e-4


def _pneumatics(scene: Scene) -> Pneumatics:
    specs = [member.actuator for member in scene.apams]
    return Pneumatics.from_limits([s.limits for s in specs], [s.tau_inner for s in specs],
                                  [s.tau_outer for s in specs])


def _hold(scene: Scene, state: tuple, command: np.ndarray, load, steps: int) -> World:
    """A World of ``scene`` from ``state`` (positions, velocities, pressures) after holding
    ``command`` (Pa) and the apex ``load`` (N) for ``steps`` env steps."""
    world = World(scene)
    world.set_state(*state)
    world.external_force = np.asarray(load, dtype=float)
    pneumatics = _pneumatics(scene)
    for _ in range(steps):
        report = world.step(command, pneumatics)
        assert report.failure is None, report.failure
    return world


def _state(world: World) -> tuple:
    return world.positions(), world.velocities(), world.pressures


class LimitProbe(NamedTuple):
    base: World
    plus: World
    minus: World
    direction: np.ndarray


@cache
def _limit_probe(case: str) -> LimitProbe:
    name, action, load, direction, _, _, damping = LIMIT_CASES[case]
    options = {"damping": damping, "tau_inner": 0.0, "tau_outer": 0.0}
    coarse, fine = (load_scene(name).with_overrides(substeps=n, **options) for n in LIMIT_SUBSTEPS)
    command = _documented_command(action)
    rest = np.array([node.position for node in coarse.nodes])
    settled = _hold(coarse, (rest, np.zeros_like(rest), command), command, load, 150)
    base = _hold(fine, _state(settled), command, load, 40)
    e = np.array(direction) / np.linalg.norm(direction)
    plus, minus = (_hold(fine, _state(base), command, np.array(load) + s * LIMIT_PROBE * e, 40)
                   for s in (1.0, -1.0))
    return LimitProbe(base, plus, minus, e)


def _limit_reaction(world: World, member: int) -> tuple[float, float]:
    """The reaction (as a tension, N: + pulls) a length limit of ``member`` must give for the
    free nodes to balance their weights, the apex load and the model tensions, with the
    rigid members and guides taking what they can (least squares over their directions),
    and the residual force (N) left over. Built here from scratch."""
    positions = world.positions()
    free = list(world.free)
    tensions, _ = world.tensions_and_stiffnesses()
    force = np.zeros_like(positions)
    for node in free:
        force[node] = world.scene.nodes[node].mass * np.array([0.0, -G])
    force[world.scene.apex] += world.external_force
    columns = []
    for (a, b), tension in zip(world.members, tensions, strict=True):
        toward_b = (positions[b] - positions[a]) / math.dist(positions[a], positions[b])
        force[a] += tension * toward_b
        force[b] -= tension * toward_b
    for a, b in [*world.rigid, world.members[member]]:  # the held member's reaction last
        column = np.zeros_like(positions)
        toward_b = (positions[b] - positions[a]) / math.dist(positions[a], positions[b])
        column[a], column[b] = toward_b, -toward_b
        columns.append(column[free].ravel())
    for node, guide in world.guides:
        column = np.zeros_like(positions)
        column[node] = (-guide[1], guide[0])
        columns.append(column[free].ravel())
    C = np.array(columns).T
    reactions = np.linalg.lstsq(C, -force[free].ravel(), rcond=None)[0]
    residual = float(np.linalg.norm(force[free].ravel() + C @ reactions))
    return float(reactions[len(world.rigid)]), residual


def _stiffness_ignoring_limits(world: World, direction: np.ndarray) -> float:
    """The apex stiffness as World.apex_stiffness gave it before it knew of limits: the
    members' model stiffnesses and tensions, the rigid members' tensions from statics
    without the limits."""
    positions = world.positions()
    tension, stiffness = world.tensions_and_stiffnesses()
    free = list(world.free)
    rigid_tension = np.zeros(len(world.rigid))
    if len(world.rigid):
        external = world.gravity_forces()
        external[world.scene.apex] += world.external_force
        f = external[free].ravel() - statics.jacobian(positions, world.members, free).T @ tension
        C = statics.constraint_matrix(positions, world.rigid, free, world.guides)
        rigid_tension = np.linalg.lstsq(C.T, f, rcond=None)[0][: len(world.rigid)]
    return statics.apex_stiffness(
        positions, np.vstack([world.members, world.rigid]), free, world.scene.apex,
        np.concatenate([stiffness, np.zeros(len(world.rigid))]),
        np.concatenate([tension, rigid_tension]), direction, world.rigid, world.guides)


def _stiffness_held_at(world: World, direction: np.ndarray, force: str) -> float:
    """World.apex_stiffness with the held members' geometric stiffness from a chosen force:
    ``"total"`` (model tension plus the limit's reaction: World.apex_stiffness itself),
    ``"model"`` (the reaction left out) or ``"none"`` (no geometric term)."""
    positions = world.positions()
    tension, stiffness = world.tensions_and_stiffnesses()
    held = world.contacts()
    index = list(held.members)
    tension[index] = {"total": tension[index] + held.member_reactions, "model": tension[index],
                      "none": 0.0}[force]
    return statics.apex_stiffness(
        positions, np.vstack([world.members, world.rigid]), world.free, world.scene.apex,
        np.concatenate([stiffness, np.zeros(len(world.rigid))]),
        np.concatenate([tension, held.rigid_tensions]), direction,
        np.vstack([world.rigid, world.members[index]]), world.guides)


@pytest.mark.parametrize("case", list(LIMIT_CASES))
def test_apex_stiffness_with_a_member_on_its_limit_matches_a_load_probe(case):
    """A member resting on its disk stack or held taut by its membrane is rigid in that
    direction while the limit's reaction holds it: World.apex_stiffness must give the
    stiffness the simulator shows under a small extra apex load (k_fd, LIMIT_CASES above),
    to LIMIT_PROBE_TOLERANCE where it is finite. On the single scene the limit and the
    guide hold the mass in every direction: the model says inf, and the probe's mass does
    not move (1e-12 m, against the 4e-5 to 9e-5 m the member's model stiffness would give)."""
    name, _, _, _, member, limit, _ = LIMIT_CASES[case]
    base, plus, minus, e = _limit_probe(case)
    stroke = base.max_lengths[member] - base.min_lengths[member]
    end = base.min_lengths[member] if limit == "min" else base.max_lengths[member]
    for state in (base, plus, minus):
        # at rest, on the limit (measured: 1e-7 of the stroke beyond it at most), the limit
        # carrying a reaction of its sign (a stack pushes, a membrane pulls), far above the
        # probe's 0.04 N, with which everything balances; and the world finds it
        assert np.max(np.abs(state.velocities())) < 1e-5
        assert abs(state.lengths()[member] - end) < 1e-6 * stroke
        reaction, residual = _limit_reaction(state, member)
        assert (reaction if limit == "max" else -reaction) > 200 * LIMIT_PROBE
        assert residual < 1e-6 * abs(reaction)
        contacts = state.contacts()
        assert contacts.members == (member,) and contacts.ground_nodes == ()
        assert contacts.member_reactions[0] == pytest.approx(reaction, rel=1e-6)
    model = base.apex_stiffness(e)
    assert model == _stiffness_held_at(base, e, "total")
    ignoring = _stiffness_ignoring_limits(base, e)
    assert 0 < ignoring < math.inf
    moved = (plus.positions()[base.scene.apex] - minus.positions()[base.scene.apex]) @ e
    if name == "single":
        assert model == math.inf
        assert abs(moved) < 1e-12 and 2 * LIMIT_PROBE / ignoring > 1e-5
        return
    measured = 2 * LIMIT_PROBE / moved
    assert measured == pytest.approx(model, rel=LIMIT_PROBE_TOLERANCE)
    # the probe tells the limit (the old apex_stiffness) and the held member's geometric
    # term from its total force (from the model tension alone, or none)
    for bug in (ignoring, _stiffness_held_at(base, e, "model"), _stiffness_held_at(base, e, "none")):
        assert abs(bug / measured - 1) > 10 * LIMIT_PROBE_TOLERANCE, bug


def _placed(scene: Scene, apex_position, pressures, load=(0.0, 0.0)) -> World:
    """A World of ``scene`` with its apex placed at ``apex_position``, at rest, at the
    chamber ``pressures`` (Pa) under the apex ``load`` (N): statics only, no step."""
    world = World(scene)
    positions = np.array([node.position for node in scene.nodes])
    positions[scene.apex] = apex_position
    world.set_state(positions, np.zeros_like(positions), np.array(pressures, dtype=float))
    world.external_force = np.array(load, dtype=float)
    return world


def test_a_length_limit_holds_only_while_its_reaction_has_the_limit_sign():
    """The single scene's mass placed on the disk stack at full vacuum (the model pulls
    with T): the stack pushes with T + m g and holds it, so the stiffness is inf along the
    member as across the guide. An upward load above T + m g would need the stack to pull:
    the limit does not hold, and the stiffness along the member is the model's k. On the
    taut membrane with an inflated member (T = -p_in A < 0, k = 0) the membrane pulls with
    -T - m g; a downward load above that needs it to push: no limit, and k = 0 leaves a
    mechanism along the guide (0). A member is on a limit within 1e-3 of its stroke (world
    CONTACT_FRACTION): at 0.5e-3 inside it still counts, at 2e-3 it does not."""
    scene = load_scene("single")
    low, high = World(scene).min_lengths[0], World(scene).max_lengths[0]
    stroke, weight = high - low, 0.2 * G
    down, across = np.array([0.0, -1.0]), np.array([1.0, 0.0])
    vacuum = [[-101325.0, 10e3]]
    for inside in (0.0, 0.5e-3):
        world = _placed(scene, (0.0, low + inside * stroke), vacuum)
        (T,), (k,) = world.tensions_and_stiffnesses()
        assert T > 0 and k > 0
        contacts = world.contacts()
        assert contacts.members == (0,)
        assert contacts.member_reactions[0] == pytest.approx(-(T + weight), rel=1e-12)
        assert world.apex_stiffness(down) == math.inf and world.apex_stiffness(across) == math.inf
        world.external_force = np.array([0.0, T + weight + 1.0])
        assert world.contacts().members == ()
        assert world.apex_stiffness(down) == pytest.approx(k, rel=1e-12)
        assert world.apex_stiffness(across) == math.inf  # the guide
    world = _placed(scene, (0.0, low + 2e-3 * stroke), vacuum)
    assert world.contacts().members == ()
    assert 0 < world.apex_stiffness(down) < math.inf

    inflated = [[15e3, 0.0]]
    world = _placed(scene, (0.0, high), inflated)
    (T,), (k,) = world.tensions_and_stiffnesses()
    assert T < 0 and k == 0
    assert world.contacts().members == (0,)
    assert world.contacts().member_reactions[0] == pytest.approx(-T - weight, rel=1e-12)
    assert world.apex_stiffness(down) == math.inf
    world.external_force = np.array([0.0, T + weight - 1.0])  # pushes the mass down
    assert world.contacts().members == ()
    assert world.apex_stiffness(down) == 0.0


def test_a_node_resting_on_the_ground_is_held_while_the_ground_pushes_up():
    """An apex on the ground line between two horizontal APAMs (equal pressures, so
    their tensions T cancel along x): the ground carries the weight and holds the apex
    vertically, and the members resist along x with their axial stiffness, so k = 2 k_m
    along x, inf along y, 2 k_m / e_x^2 along e. Lifted by an upward load above its weight
    the apex leaves the ground's hold: then y is resisted by the members' geometric
    stiffness 2 T / L only, K = diag(2 k_m, 2 T / L) and k_e = 1 / (e^T K^-1 e). A scene
    without a ground, same state: the geometric case at once."""
    data = {
        "name": "flat", "gravity": [0.0, -G], "ground": 0.0, "apex": "apex",
        "nodes": [{"name": "left", "position": [-0.06, 0.0], "fixed": True},
                  {"name": "right", "position": [0.06, 0.0], "fixed": True},
                  {"name": "apex", "position": [0.0, 0.03], "mass": 0.2}],
        "apams": [{"nodes": ["left", "apex"]}, {"nodes": ["right", "apex"]}],
    }
    pressures = [[-50e3, 10e3]] * 2
    e = np.array([0.6, -0.8])
    for ground in (0.0, None):
        scene = scene_from_dict({**data, "ground": ground})
        world = _placed(scene, (0.0, 0.0), pressures)
        (T, _), (k, _) = world.tensions_and_stiffnesses()
        assert T > 0 and k > 0
        geometric = np.diag([2 * k, 2 * T / 0.06])
        lifted = 1 / (e @ np.linalg.solve(geometric, e))
        contacts = world.contacts()
        assert contacts.members == ()
        if ground is None:
            assert contacts.ground_nodes == ()
            assert world.apex_stiffness(e) == pytest.approx(lifted, rel=1e-12)
            continue
        assert contacts.ground_nodes == (2,)
        assert contacts.ground_reactions[0] == pytest.approx(0.2 * G, rel=1e-12)
        assert world.apex_stiffness(np.array([1.0, 0.0])) == pytest.approx(2 * k, rel=1e-12)
        assert world.apex_stiffness(np.array([0.0, -1.0])) == math.inf
        assert world.apex_stiffness(e) == pytest.approx(2 * k / 0.36, rel=1e-12)
        world.external_force = np.array([0.0, 0.2 * G + 1.0])
        assert world.contacts().ground_nodes == ()
        assert world.apex_stiffness(e) == pytest.approx(lifted, rel=1e-12)


@pytest.mark.parametrize("observation_mode", ["flat", "goal"])
def test_an_infinite_apex_stiffness_keeps_the_observation_finite_and_costs_the_cap(observation_mode):
    """Full vacuum pulls the single scene's APAM onto its disk stack, which then holds the
    mass rigidly along the guide: info's apex_stiffness is inf. The logs of the
    observation clip it at 1e12 N/m (1000x the largest goal, 1e9), so they stay finite;
    the reward's stiffness term is the ln 1000 cap (not NaN), and the step is no success
    although the apex is on its target."""
    goal = 1e9
    env = gym.make("apam_gym/Single-v0", observation_mode=observation_mode, load="none",
                   stiffness_goal="constant", stiffness_goal_value=goal, target="fixed",
                   target_offset=(0.0, -0.08), tau_inner=0.0, tau_outer=0.0)
    env.reset(seed=0)
    for _ in range(20):
        observation, reward, _, truncated, info = env.step(np.array([-1.0, 0.0], dtype=np.float32))
    u = env.unwrapped
    assert not truncated and u.world.contacts().members == (0,)
    # on its disk stack: the batch's fixed substeps hold a member pressed onto a limit
    # within micrometres of it (measured 4.6 um of the 13 cm stroke; the adaptive World's
    # shorter substeps there, 1e-9 m), far inside the contact band of CONTACT_FRACTION
    stroke = u.world.max_lengths[0] - u.world.min_lengths[0]
    assert info["lengths"][0] == pytest.approx(u.world.min_lengths[0], abs=1e-4 * stroke)
    assert info["apex_stiffness"] == math.inf
    assert info["apex_error"] < u.task_config.success_distance and info["is_success"] is False
    weight = u.task_config.stiffness_weight
    assert info["reward_terms"]["stiffness"] == pytest.approx(-weight * LOG_CAP, rel=1e-12)
    assert math.isfinite(reward)
    if observation_mode == "flat":
        assert np.all(np.isfinite(observation))
        assert observation[-1] == pytest.approx(math.log(1e12 / goal), rel=1e-12)
    else:
        assert all(np.all(np.isfinite(part)) for part in observation.values())
        assert observation["achieved_goal"][2] == pytest.approx(math.log(1e12 / 300.0), rel=1e-12)


# -- rendering ---------------------------------------------------------------------------


@pytest.mark.parametrize("env_id", IDS)
def test_rgb_array_render_draws_the_truss(env_id):
    env = gym.make(env_id, render_mode="rgb_array", load="constant")
    env.reset(seed=0)
    first = env.render()
    assert isinstance(first, np.ndarray) and first.dtype == np.uint8
    assert first.ndim == 3 and first.shape[2] == 3 and first.shape[0] > 100 and first.shape[1] > 100
    assert len(np.unique(first.reshape(-1, 3), axis=0)) > 2
    for _ in range(5):
        env.step(np.ones(env.action_space.shape, dtype=np.float32))
    assert not np.array_equal(env.render(), first)  # the truss moved, so did the picture
    env.close()


def test_human_render_runs_headless():
    env = gym.make("apam_gym/Triangle-v0", render_mode="human")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    assert env.render() is None
    env.close()


def test_render_without_a_render_mode_warns_and_returns_none():
    env = gym.make("apam_gym/Triangle-v0").unwrapped
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


def test_renderer_and_pygame_are_imported_only_for_a_render_mode(tmp_path):
    code = (
        "import json, sys\n"
        "import gymnasium as gym\n"
        "import apam_gym\n"
        f"for env_id in {list(IDS)!r}:\n"
        "    env = gym.make(env_id, load='random', stiffness_goal='constant')\n"
        "    env.reset(seed=0)\n"
        "    env.step(env.action_space.sample())\n"
        "    env.close()\n"
        "without = ['apam_gym.render.renderer' in sys.modules, 'pygame' in sys.modules]\n"
        "env = gym.make('apam_gym/Triangle-v0', render_mode='rgb_array')\n"
        "env.reset(seed=0)\n"
        "env.render()\n"
        "print(json.dumps({'without': without,\n"
        "                  'with': ['apam_gym.render.renderer' in sys.modules, 'pygame' in sys.modules]}))\n"
    )
    flags = json.loads(_python(code, tmp_path).strip().splitlines()[-1])
    assert flags == {"without": [False, False], "with": [True, True]}


# -- registration ------------------------------------------------------------------------


def test_every_id_is_registered_from_one_table():
    for name, env_id in zip(NAMES, IDS, strict=True):
        spec = gym.spec(env_id)
        assert spec.entry_point == "apam_gym.envs.apam_env:make_env"
        assert spec.kwargs == {"scene": name.lower()}
        assert load_scene(name.lower()).stiffness_goals == GOAL_RANGES[name]
        assert spec.max_episode_steps == 200
        env = gym.make(env_id)
        assert env.unwrapped.scene.name == name.lower()
        assert env.action_space.shape == (2 * APAMS[name],)


@pytest.mark.parametrize("name", NAMES)
def test_every_id_gives_the_full_task_by_default_and_the_easier_ones_one_kwarg_away(name):
    """gym.make(id) with no kwargs: random targets in the 20 mm disk, random loads within
    the 3 N disk that change within the episode (every 0.5 s = 25 steps), a random goal in
    the id's documented range, and the observation with the load and goal rows (10 + 3 n);
    stiffness_goal="none" drops the goal rows, load="none" as well the load rows."""
    env_id, n = f"apam_gym/{name}-v0", APAMS[name]
    env = gym.make(env_id)
    config = env.unwrapped.task_config
    assert (config.target, config.load, config.stiffness_goal) == ("random", "random", "random")
    assert env.observation_space.shape == (10 + 3 * n,)
    low, high = GOAL_RANGES[name]
    observation, info = env.reset(seed=4)
    assert low <= info["stiffness_goal"] <= high
    assert math.dist(info["target"], info["apex_position"]) <= 0.02
    action = _documented_action(np.tile(START_PRESSURE, (n, 1))).astype(np.float32)
    loads = [info["load"]]
    for _ in range(60):
        observation, *_, info = env.step(action)
        loads.append(info["load"])
    loads = np.array(loads)
    assert np.all(np.hypot(loads[:, 0], loads[:, 1]) <= LOAD_RANDOM_MAX)
    assert len({tuple(load) for load in loads}) == 3  # steps 0-24, 25-49, 50-60
    np.testing.assert_allclose(observation[6 + 3 * n : 8 + 3 * n], info["load"] / 10.0, atol=1e-15)
    assert gym.make(env_id, stiffness_goal="none").observation_space.shape == (8 + 3 * n,)
    assert gym.make(env_id, load="none", stiffness_goal="none").observation_space.shape == (6 + 3 * n,)


def test_importing_twice_or_reloading_does_not_register_twice():
    specs = {env_id: gym.spec(env_id) for env_id in IDS}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        importlib.import_module("apam_gym")
        importlib.reload(apam_gym)
    assert not [w for w in caught if "Overriding" in str(w.message)]
    for env_id in IDS:
        assert gym.spec(env_id) is specs[env_id]
    gym.make("apam_gym/Single-v0").reset(seed=0)


def test_module_prefixed_id_works_in_a_fresh_interpreter(tmp_path):
    code = (
        "import sys\n"
        "import gymnasium as gym\n"
        "assert 'apam_gym' not in sys.modules\n"
        "env = gym.make('apam_gym:apam_gym/Triangle-v0')\n"
        "env.reset(seed=0)\n"
        "observation, *_ = env.step(env.action_space.sample())\n"
        "print(env.spec.id, observation.shape)\n"
    )
    # the default task: 6 + 3 n, the load 2, the stiffness goal 2
    assert _python(code, tmp_path).split() == ["apam_gym/Triangle-v0", "(16,)"]


@pytest.mark.parametrize("observation_mode", ["flat", "goal"])
def test_a_non_positive_stiffness_costs_the_cap_at_the_smallest_goal(observation_mode):
    """The goal observation floors a non-positive apex stiffness at 1e-3 N/m, so goals start
    at 1 N/m: at the smallest goal such a state still costs the full ln 1000 cap, in the
    flat and the goal rewards alike (with goals down to 1e-3 N/m the goal env charged
    1.15 where the flat env charged the cap, 3.45). A goal below 1 N/m is rejected."""
    env = gym.make("apam_gym/Triangle-v0", stiffness_goal="constant", stiffness_goal_value=1.0,
                   observation_mode=observation_mode, inner_min=0.0, tau_inner=0.0, tau_outer=0.0)
    env.reset(seed=0)
    # 0 Pa in both chambers: no tension, no stiffness, the apex stiffness is 0 (a mechanism)
    for _ in range(3):
        *_, info = env.step(-np.ones(env.action_space.shape, dtype=np.float32))
    assert info["apex_stiffness"] <= 0.0
    weight = env.unwrapped.task_config.stiffness_weight
    assert info["reward_terms"]["stiffness"] == pytest.approx(-weight * math.log(1000.0), rel=1e-12)
    for bad in ({"stiffness_goal_value": 0.5}, {"stiffness_goal_range": (0.5, 10.0)}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            gym.make("apam_gym/Triangle-v0", stiffness_goal="constant", **bad)


@pytest.mark.parametrize("target", ["random", "moving", "fixed"])
def test_a_guided_apex_gets_targets_on_its_guide(target):
    """Single's apex slides on a vertical guide: a target off it could never be reached
    (with disk targets 68 % of the episodes could not succeed). Random targets are uniform
    on the guide within target_radius of the start, a moving one runs to and fro on it,
    a fixed offset keeps its component along it."""
    env = gym.make("apam_gym/Single-v0", target=target, target_offset=(0.004, 0.01))
    heights = []
    for seed in range(40):
        _, info = env.reset(seed=seed)
        start = info["apex_position"]
        for _ in range(3 if target == "moving" else 1):
            assert info["target"][0] == start[0]
            heights.append(info["target"][1] - start[1])
            *_, info = env.step(env.action_space.sample())
    heights = np.array(heights)
    if target == "fixed":
        np.testing.assert_allclose(heights, 0.01, rtol=1e-12)
    else:
        assert np.all(np.abs(heights - (0.01 if target == "moving" else 0.0)) <= 0.02 + 1e-12)
        assert np.ptp(heights) > 0.02  # spread over the segment, not one point
