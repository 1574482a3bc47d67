"""apam_gym/Bender-v0 (apam_gym/envs/bender_env.py, bender_vector_env.py): the Gymnasium
contract, the observation and reward against independent computations from the info and
the model, reachable targets, failures, frames, and the vector env's rows as the single
env's."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.model.bending import planar_chambers, settled_device
from apam_gym.render.renderer import pressure_colour


def test_registered_and_passes_gymnasiums_checker():
    env = gym.make("apam_gym/Bender-v0")
    assert env.spec.max_episode_steps == 200
    check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space.shape == (24,) and env.action_space.shape == (3,)


def test_bad_kwargs_name_the_field():
    with pytest.raises(ValueError, match=r"unknown option.*'colour'.*allowed: scene, render_mode, reset_noise"):
        gym.make("apam_gym/Bender-v0", colour="red")
    with pytest.raises(ValueError, match=r"cells must be an integer in \[1, 64\]"):
        gym.make("apam_gym/Bender-v0", cells=0)
    with pytest.raises(ValueError, match=r"load_random_max must be a finite number in \[0.0, 10.0\]"):
        gym.make("apam_gym/Bender-v0", load_random_max=-1.0)
    with pytest.raises(ValueError, match=r"tau_inner must be a finite number in \[0, 3600\]"):
        gym.make("apam_gym/Bender-v0", tau_inner=-0.1)
    with pytest.raises(ValueError, match="stiffness_goal must be True or False"):
        gym.make("apam_gym/Bender-v0", stiffness_goal="random")
    with pytest.raises(ValueError, match=r"stiffness_weight must be"):
        gym.make("apam_gym/Bender-v0", stiffness_goal=True, stiffness_weight=-1.0)
    with pytest.raises(ValueError, match="target_inner_range must be a pair"):
        gym.make("apam_gym/Bender-v0", target_inner_range=(5e3, -5e3))
    with pytest.raises(ValueError, match="action must be finite"):
        env = gym.make("apam_gym/Bender-v0")
        env.reset(seed=0)
        env.step([math.nan, 0.0, 0.0])


def _decode(env, observation):
    """Tip, velocity, target and angle from the observation, by the docstring's table."""
    start = env.unwrapped.config.tip_start
    tip = start + observation[0:2] * 0.05
    return tip, observation[2:4] * 0.5, tip + observation[4:6] * 0.05, observation[6]


def test_the_observation_and_reward_are_the_infos_state():
    """After random steps: the decoded tip, target and angle are the info's (to 1e-12 m),
    the pressures' rows map the info's pressures onto [-1, 1], the load row is the info's
    load / 0.1 N, and the reward is its terms' sum with the position term -|tip -
    target| / 1 cm and the smoothness term -0.05 mean((a_t - a_t-1)^2) recomputed here."""
    env = gym.make("apam_gym/Bender-v0")
    observation, info = env.reset(seed=3)
    rng = np.random.default_rng(0)
    previous = env.unwrapped.config.actions_from_commands(info["pressures"])
    for _ in range(15):
        action = rng.uniform(-1.2, 1.2, 3)
        observation, reward, terminated, truncated, info = env.step(action)
        tip, _, target, angle = _decode(env, observation)
        np.testing.assert_allclose(tip, info["tip_position"], atol=1e-12)
        np.testing.assert_allclose(target, info["target"], atol=1e-12)
        assert angle == pytest.approx(info["tip_angle"], abs=1e-12)
        lower, upper = env.unwrapped.config.lower, env.unwrapped.config.upper
        np.testing.assert_allclose(observation[7:10], 2 * (info["pressures"] - lower) / (upper - lower) - 1)
        np.testing.assert_allclose(observation[-2:], info["load"] / 0.1)
        clipped = np.clip(action, -1, 1)
        terms = info["reward_terms"]
        assert terms["position"] == pytest.approx(-np.hypot(*(info["tip_position"] - info["target"])) / 0.01)
        assert terms["smoothness"] == pytest.approx(-0.05 * np.mean((clipped - previous) ** 2))
        assert reward == pytest.approx(sum(terms.values()))
        assert info["is_success"] == (info["tip_error"] <= 0.002)
        assert not terminated and not truncated
        previous = clipped


def test_the_angle_goal_adds_its_row_term_and_success_condition():
    env = gym.make("apam_gym/Bender-v0", angle_goal=True, load="none")
    observation, _ = env.reset(seed=1)
    assert observation.shape == (23,)  # 24 + the angle error - the load's two
    observation, _, _, _, info = env.step([0.0, 0.0, 0.0])
    error = (info["target_angle"] - info["tip_angle"] + math.pi) % (2 * math.pi) - math.pi
    assert observation[7] == pytest.approx(error)
    assert info["reward_terms"]["angle"] == pytest.approx(-0.5 * abs(error) / 0.1)


def test_random_targets_are_the_settled_tips_of_their_commands():
    """A target is the tip of ``settled_device`` (computed here) at the episode's target
    command under gravity, without load; the commands keep the inner one out of +-3 kPa
    and vent one outer side (Fig. 14's drive)."""
    env = gym.make("apam_gym/Bender-v0")
    config = env.unwrapped.config
    d = config.device
    for seed in range(6):
        _, info = env.reset(seed=seed)
        command = env.unwrapped.task.target_command
        assert abs(command[0]) >= 3e3 and -40e3 <= command[0] <= 10e3
        assert (command[1] == 0) != (command[2] == 0) or command[1] == command[2] == 0
        masses = np.full(d.cells, d.disk_mass)
        masses[-1] += d.tip_mass
        tip = settled_device(d.cell, d.cells, command[0], planar_chambers(command[1], command[2]), masses=masses,
                             gravity=d.gravity)[-1]
        np.testing.assert_allclose(info["target"], tip[:2], atol=1e-12)
        assert info["target_angle"] == pytest.approx(tip[2], abs=1e-12)


def test_the_stiffness_goal_is_observed_rewarded_and_reachable():
    """With ``stiffness_goal``: two more entries, ln(goal / 100 N/m) and ln(k / goal), k the
    info's tip stiffness, which is the world's at the step's state; the term is -0.5
    |ln(k / goal)|; the goal is the world's stiffness of the target's settled shape. And
    the goal is reachable: holding the target's commands, without load, brings the tip to
    its target and its stiffness to the goal (within 10 % and 2 mm: success) at every
    seed tried, though the antagonist side now also carries pressure."""
    env = gym.make("apam_gym/Bender-v0", stiffness_goal=True, load="none")
    unwrapped = env.unwrapped
    for seed in range(4):
        observation, info = env.reset(seed=seed)
        assert observation.shape == env.observation_space.shape == (24,)  # 22 without loads, + 2
        task = unwrapped.task
        command = task.target_command
        assert abs(command[0]) >= 3e3 and min(command[1:]) <= max(command[1:])
        goal = unwrapped.world.tip_stiffness(poses=task.target_poses, pressures=command[[0, 1, 2, 2]])[0]
        assert info["stiffness_goal"] == goal > 0
        hold = unwrapped.config.actions_from_commands(command)
        for _ in range(150):
            observation, reward, _, _, info = env.step(hold)
        k = info["tip_stiffness"]
        assert k == pytest.approx(unwrapped.world.tip_stiffness()[0], rel=1e-12)
        np.testing.assert_allclose(observation[-2:], [math.log(goal / 100.0), math.log(k / goal)], rtol=1e-12)
        assert info["reward_terms"]["stiffness"] == pytest.approx(-0.5 * abs(math.log(k / goal)))
        assert reward == pytest.approx(sum(info["reward_terms"].values()))
        assert info["tip_error"] < 2e-3 and abs(k / goal - 1) < 0.1 and info["is_success"]


def test_a_target_whose_rest_is_unstable_is_drawn_again(monkeypatch):
    """A stiffness goal that is not positive (an unstable rest) never reaches the
    observation: the target is drawn again from the same generator (here the world's
    stiffness is made to say -1 N/m for the first draw)."""
    from apam_gym.sim.bending_world import BendingWorld

    env = gym.make("apam_gym/Bender-v0", stiffness_goal=True)
    _, plain = env.reset(seed=5)
    calls = []
    real = BendingWorld.tip_stiffness

    def unstable_first(self, *args, **kwargs):
        calls.append(kwargs.get("poses") is not None)
        value = real(self, *args, **kwargs)
        return -np.ones_like(value) if calls.count(True) == 1 and kwargs.get("poses") is not None else value

    monkeypatch.setattr(BendingWorld, "tip_stiffness", unstable_first)
    observation, info = env.reset(seed=5)
    assert calls.count(True) == 2 and np.all(np.isfinite(observation)) and info["stiffness_goal"] > 0
    assert not np.array_equal(info["target"], plain["target"])  # the second draw's target


def test_a_numerical_failure_truncates_with_a_finite_observation():
    env = gym.make("apam_gym/Bender-v0", substeps=40)  # the bound asks 770
    env.reset(seed=0)
    for _ in range(20):
        observation, reward, terminated, truncated, info = env.step([-1.0, 1.0, -1.0])
        assert np.all(np.isfinite(observation)) and math.isfinite(reward)
        if truncated:
            break
    assert truncated and info["numerical_failure"] and not terminated


def test_rgb_array_frames_draw_the_device():
    env = gym.make("apam_gym/Bender-v0", render_mode="rgb_array")
    env.reset(seed=2)
    action = env.unwrapped.config.actions_from_commands(np.array([-15e3, 15e3, 0.0]))  # bent, Fig. 14
    for _ in range(30):
        env.step(action)
    frame = env.render()
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8
    background = np.array([250, 250, 246])
    assert np.mean(np.any(frame != background, axis=2)) > 0.005  # the device, not a blank frame
    config, p_in = env.unwrapped.config, env.unwrapped.rows.commands(0)[0]
    inner = pressure_colour(p_in, config.device.inner_min, max(config.device.inner_max, config.device.outer_max))
    assert np.sum(np.all(frame == inner, axis=2)) > 100  # its inner chamber, in its pressure's colour


@pytest.mark.parametrize("kwargs", [{}, {"stiffness_goal": True}])
def test_the_vector_envs_rows_are_single_envs_of_the_same_seed(kwargs):
    """Row 0 of ``make_vec`` and a single env, both seeded 7, under the same actions: the
    same target, loads and observations bit for bit (one core, one compiled loop), the
    stiffness goal's too; row 1 draws its own target. NEXT_STEP autoreset: the step after
    truncation resets the row with reward 0."""
    vector = gym.make_vec("apam_gym/Bender-v0", num_envs=2, vectorization_mode="vector_entry_point",
                          max_episode_steps=12, **kwargs)
    single = gym.make("apam_gym/Bender-v0", max_episode_steps=12, **kwargs)
    observations, infos = vector.reset(seed=7)
    observation, _ = single.reset(seed=7)
    np.testing.assert_array_equal(observations[0], observation)
    assert not np.array_equal(infos["target"][0], infos["target"][1])
    rng = np.random.default_rng(1)
    for step in range(12):
        actions = rng.uniform(-1, 1, (2, 3))
        observations, rewards, _, truncated, infos = vector.step(actions)
        observation, reward, _, single_truncated, _ = single.step(actions[0])
        np.testing.assert_array_equal(observations[0], observation)
        assert rewards[0] == reward
        assert truncated[0] == single_truncated == (step == 11)
    observations, rewards, _, truncated, infos = vector.step(np.zeros((2, 3)))
    assert np.all(rewards == 0) and not truncated.any()
    np.testing.assert_allclose(infos["tip_position"], np.tile(single.unwrapped.config.tip_start, (2, 1)),
                               atol=1e-3)


def test_same_step_autoreset_returns_the_last_observation_in_final_obs():
    """SAME_STEP (SB3's adapter): the ending step returns the reset's first observation (the
    straight device's tip at the start), truncated, with the episode's last observation
    and info in ``final_obs`` / ``final_info``."""
    vector = gym.make_vec("apam_gym/Bender-v0", num_envs=2, vectorization_mode="vector_entry_point",
                          max_episode_steps=5, autoreset_mode="SameStep")
    vector.reset(seed=0)
    for _ in range(4):
        vector.step(np.full((2, 3), 0.5))
    observations, _, _, truncated, infos = vector.step(np.full((2, 3), 0.5))
    assert truncated.all() and infos["_final_obs"].all()
    np.testing.assert_allclose(observations[:, 0:4], 0.0, atol=1e-12)  # at the start, at rest
    last = infos["final_obs"][0]
    assert np.abs(last[0:2]).max() > 1e-4  # it had moved
    assert infos["final_info"]["tip_error"][0] == pytest.approx(np.hypot(*last[4:6]) * 0.05)
