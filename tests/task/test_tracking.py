"""The tracking task (apam_gym/task/tracking.py) on its own: the batched reward terms and
success against the documented formulas, the stiffness term's cap, the success
thresholds, and the random loads' law."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from apam_gym.task.tracking import Task, TaskConfig
from tests.envs.support import LOG_CAP, reward_formula


def test_batched_reward_terms_and_success_broadcast_as_numpy():
    """task.reward_terms and task.is_success (compiled over flattened rows) against
    reward_formula and the documented success test truss by truss, for inputs numpy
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
            expected = reward_formula(config, a[index], t[index], float(stiffness[index]), goal_here, act[index],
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
    """task.outcome_rows (the envs' call: rows, no broadcasting) against reward_formula and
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
            expected = reward_formula(config, apex[m], target[m], float(k[m]), goal_here, action[m], previous[m])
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
