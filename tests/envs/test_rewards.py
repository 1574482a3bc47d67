"""The env's rewards and success against the documented formulas computed here from
info and the actions: the flat and the goal env on one trajectory, ``compute_reward``
(with relabelled goals), the stiffness term's cap where the apex stiffness is zero,
negative or infinite, and ``info["is_success"]`` in a run."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from tests.envs.support import (
    IDS,
    LOG_CAP,
    START_PRESSURE,
    apam_count,
    check_info,
    documented_action,
    random_actions,
    reward_formula,
)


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
    n = apam_count(env_id)
    assert observation["observation"].shape == (4 + 3 * n + 4,)
    assert observation["achieved_goal"].shape == observation["desired_goal"].shape == (3,)
    np.testing.assert_array_equal(info["pressures"], np.tile(START_PRESSURE, (n, 1)))
    previous = documented_action(info["pressures"])  # a_{-1}: the start pressures' action
    achieved, desired, infos, expected = [], [], [], []
    for action in random_actions(env, 6, seed=2) * 1.3:  # some entries out of range: clipped
        observation, reward, _, _, info = env.step(action)
        check_info(u, info, after_step=True, reward=reward)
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
        terms = reward_formula(config, info["apex_position"], info["target"],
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
        terms = reward_formula(config, info["apex_position"], target, info["apex_stiffness"],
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
    previous = documented_action(flat_info["pressures"])
    np.testing.assert_array_equal(previous, documented_action(goal_info["pressures"]))
    loads = set()
    for action in random_actions(flat, 12, seed=1) * 1.3:
        _, flat_reward, _, _, flat_info = flat.step(action)
        _, goal_reward, _, _, goal_info = goal.step(action)
        np.testing.assert_array_equal(flat_info["apex_position"], goal_info["apex_position"])
        assert flat_info["apex_stiffness"] == goal_info["apex_stiffness"]
        assert flat_info["stiffness_goal"] == goal_info["stiffness_goal"]
        loads.add(tuple(flat_info["load"]))
        terms = reward_formula(config, flat_info["apex_position"], flat_info["target"],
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


def test_is_success_in_a_run_is_the_formula_applied_to_info():
    """info["is_success"] every step equals the documented thresholds applied to info's own
    apex_position, target and apex_stiffness. The thresholds are set from a first run of
    the same open-loop actions (the goal does not change the physics) so that the second
    run has steps that succeed, that fail only by distance and that fail only by
    stiffness."""
    rng = np.random.default_rng(0)
    start = np.tile(documented_action(START_PRESSURE), 3)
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
