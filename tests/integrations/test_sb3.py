"""The stable-baselines3 adapter (apam_gym/integrations/sb3.py): truncation for
bootstrapping, per-truss infos, ``FactoryVecEnv`` through SB3's ``make_vec_env``, and
the pressure-rate action wrapper."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import apam_gym  # noqa: F401  (registers the ids)


def test_sb3_adapter_reports_truncation_for_bootstrapping():
    """The SB3 adapter marks a time-limit end as TimeLimit.truncated with the last
    observation, and PPO trains on it under VecMonitor and VecNormalize."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from apam_gym.integrations.sb3 import make_sb3_vec_env

    venv = make_sb3_vec_env("apam_gym/Single-v0", num_envs=4, max_episode_steps=3)
    venv.seed(0)
    first = venv.reset()
    assert first.shape == (4, venv.observation_space.shape[0])
    for _step in range(3):
        observation, _reward, done, infos = venv.step(np.zeros((4, 2)))
    assert done.all()
    assert all(info["TimeLimit.truncated"] for info in infos)
    assert all(info["terminal_observation"].shape == first.shape[1:] for info in infos)
    assert not np.array_equal(infos[0]["terminal_observation"], observation[0])
    model = PPO("MlpPolicy", VecNormalize(VecMonitor(venv)), n_steps=16, batch_size=32, seed=0)
    model.learn(64)
    assert len(model.ep_info_buffer) > 0


def test_sb3_adapter_infos_are_the_vector_envs_per_truss():
    """Each env's info from the SB3 adapter holds that truss's entries of the vector env's
    info (of ``final_info`` where its episode ended in the step), as Python scalars."""
    from apam_gym.integrations.sb3 import make_sb3_vec_env

    venv = make_sb3_vec_env("apam_gym/Triangle-v0", num_envs=5, max_episode_steps=4)
    venv.seed(1)
    venv.reset()
    returned = []
    step = venv.env.step

    def recording_step(actions):
        result = step(actions)
        returned.append(result[4])
        return result

    venv.env.step = recording_step
    rng = np.random.default_rng(0)
    for _ in range(4):
        _, _, done, infos = venv.step(rng.uniform(-1, 1, size=(5, 4)))
        for k in range(5):
            source = returned[-1]["final_info"] if done[k] else returned[-1]
            for key in ("is_success", "apex_error", "apex_stiffness", "numerical_failure"):
                assert infos[k][key] == source[key][k] and type(infos[k][key]) in (bool, float)
    assert done.all()


def test_factory_vec_env_takes_sb3s_vec_env_class_call():
    """SB3's make_vec_env (as rl-baselines3-zoo calls it through default_vec_env_cls) with
    FactoryVecEnv builds one native vector env of the id's trusses, with the kwargs given,
    and reports each episode's return and length as Monitor does."""
    from stable_baselines3.common.env_util import make_vec_env

    from apam_gym.integrations.sb3 import FactoryVecEnv

    venv = make_vec_env("apam_gym/Triangle-v0", n_envs=3, vec_env_cls=FactoryVecEnv,
                        env_kwargs={"load": "none", "stiffness_goal": "none"})
    assert venv.num_envs == 3 and venv.env.num_envs == 3
    assert venv.env.task_config.load == "none"
    venv.reset()
    total = np.zeros(3)
    for _ in range(200):
        _, reward, done, infos = venv.step(np.zeros((3, 4)))
        total += reward
    assert done.all()
    assert [info["episode"]["l"] for info in infos] == [200] * 3
    assert np.allclose([info["episode"]["r"] for info in infos], total, rtol=1e-6)


def test_pressure_rate_command_moves_shift_and_gap():
    """A rate action moves the held command as stated: ``a_0`` both chambers by ``rate`` Pa
    (the gap kept), ``a_1`` the gap by the factor ``exp(gap_rate a_1)`` (the inner chamber
    kept); the command stops at the chamber limits, actions beyond [-1, 1] count as +-1,
    a gap shrunk onto the floor grows again, and bad input raises."""
    from apam_gym.integrations.sb3 import PressureRateCommand

    pneumatics = gym.make("apam_gym/Triangle-v0").unwrapped.pneumatics
    layer = PressureRateCommand(pneumatics, rate=700.0, gap_rate=0.3)
    start = layer.start
    pascals = pneumatics.command_from_action(start)  # p_in 0, p_out 10 kPa: a gap of 10 kPa
    gap = pascals[:, 1] - pascals[:, 0]
    assert np.array_equal(layer.advance(start, np.zeros(4)), start)
    moved = pneumatics.command_from_action(layer.advance(start, np.array([1.0, 0.0, -1.0, 0.5])))
    np.testing.assert_allclose(moved[:, 0] - pascals[:, 0], [700.0, -700.0], atol=1e-9)
    np.testing.assert_allclose(moved[:, 1] - moved[:, 0], gap * np.exp([0.0, 0.15]), rtol=1e-12)
    clipped = pneumatics.command_from_action(layer.advance(start, np.array([0.0, -4.0, 0.0, 0.0])))
    np.testing.assert_allclose(clipped[0], [0.0, gap[0] * np.exp(-0.3)], atol=1e-9)
    command = start
    for _ in range(200):  # 140 kPa down, the gap onto its floor: every chamber on its lower limit
        command = layer.advance(command, -np.ones(4))
    assert np.array_equal(pneumatics.command_from_action(command), np.broadcast_to(pneumatics.lower, (2, 2)))
    command = start
    for _ in range(60):  # the gap onto its 1 Pa floor (10 kPa * exp(-18))
        command = layer.advance(command, np.array([0.0, -1.0, 0.0, 0.0]))
    floor = pneumatics.command_from_action(command)[0]
    assert floor[1] - floor[0] == pytest.approx(1.0, rel=1e-6)
    grown = pneumatics.command_from_action(layer.advance(command, np.array([0.0, 1.0, 0.0, 0.0])))[0]
    assert grown[1] - grown[0] == pytest.approx(np.exp(0.3), rel=1e-6)
    for name, bad in (("rate", 0.0), ("rate", -1.0), ("rate", math.nan), ("gap_rate", 11.0), ("gap_rate", True)):
        with pytest.raises(ValueError, match=rf"{name} must be a number in \(0, "):
            PressureRateCommand(pneumatics, **{"rate": 1.0, "gap_rate": 0.1, name: bad})
    with pytest.raises(ValueError, match="finite"):
        layer.advance(start, np.array([np.nan, 0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match=r"2 n = 4 entries"):
        layer.advance(start, np.zeros(3))


def test_pressure_rate_vec_env_holds_and_observes_its_commands():
    """``PressureRateVecEnv`` steps the env with the command it holds (the chambers settle
    on it under zero actions) and appends it to the observation (its terminal
    observations and restarts: the next test)."""
    from apam_gym.integrations.sb3 import PressureRateVecEnv, make_sb3_vec_env

    venv = PressureRateVecEnv(make_sb3_vec_env("apam_gym/Single-v0", num_envs=2, max_episode_steps=30),
                              rate=2000.0, gap_rate=0.5)
    venv.seed(0)
    first = venv.reset()
    inner = venv.venv.observation_space.shape[0]
    assert first.shape == (2, inner + 2)
    np.testing.assert_allclose(first[:, inner:], np.repeat(venv.layer.start[None], 2, axis=0), rtol=1e-6)
    venv.step(np.array([[1.0, 0.0], [0.0, -1.0]]))
    command = venv.commands.copy()
    for _ in range(28):  # 0.56 s = 11 time constants of the chambers: exp(-11) of the step
        observation, _, done, _ = venv.step(np.zeros((2, 2)))
    assert not done.any()
    pressures = observation[:, 6:8]  # the observation's chamber rows (the env's docstring), in action units
    np.testing.assert_allclose(pressures, command, atol=1e-4)


@pytest.mark.parametrize("decay", [None, 0.9])
def test_pressure_rate_vec_env_restarts_its_commands_and_error_integral(decay):
    """``PressureRateVecEnv`` appends its command to the observation and to the terminal
    observation (the command of the last step) and restarts an ended episode, and only
    that one, at the starting command: two envs whose episodes end on different steps,
    random actions throughout, the commands followed by ``PressureRateCommand`` itself.
    With ``error_decay`` it appends after the command ``I_t = decay I_(t-1) + e_t``, e the
    apex's target error over POSITION_SCALE (found here in the env's own ``info``, not in
    the observation), ``I`` starting at each episode's first ``e``; bad decays raise."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from apam_gym.envs.observation import POSITION_SCALE
    from apam_gym.integrations.sb3 import PressureRateCommand, PressureRateVecEnv

    def error(info):
        return (info["target"] - info["apex_position"]) / POSITION_SCALE

    lengths = (5, 8)
    venv = PressureRateVecEnv(DummyVecEnv([lambda n=n: gym.make("apam_gym/Single-v0", max_episode_steps=n)
                                           for n in lengths]), rate=1500.0, gap_rate=0.4, error_decay=decay)
    venv.seed(1)
    observation = venv.reset()
    infos = venv.venv.reset_infos  # the DummyVecEnv's: the wrapper keeps none of its own
    inner = venv.venv.observation_space.shape[0]
    appended = 2 if decay is None else 4
    assert observation.shape == (2, inner + appended) and venv.observation_space.shape == (inner + appended,)
    expected = np.array([error(info) for info in infos])
    if decay is not None:
        np.testing.assert_allclose(observation[:, inner + 2:], expected, rtol=1e-5, atol=1e-6)
    commands = np.repeat(venv.layer.start[None], 2, axis=0)
    rng = np.random.default_rng(0)
    ends = np.zeros(2, dtype=int)
    for step in range(1, 18):
        actions = rng.uniform(-1.0, 1.0, size=(2, 2))
        commands = venv.layer.advance(commands, actions)
        observation, _, done, infos = venv.step(actions)
        for k in range(2):
            if done[k]:
                ends[k] += 1
                assert step % lengths[k] == 0
                terminal = infos[k]["terminal_observation"]
                np.testing.assert_allclose(terminal[inner:inner + 2], commands[k], rtol=1e-6)
                if decay is not None:
                    last = decay * expected[k] + error(infos[k])  # the last step's info
                    np.testing.assert_allclose(terminal[inner + 2:], last, rtol=1e-5, atol=1e-6)
                expected[k] = error(venv.venv.reset_infos[k])  # the next episode's first
                commands[k] = venv.layer.start
            else:
                expected[k] = (0.0 if decay is None else decay) * expected[k] + error(infos[k])
            np.testing.assert_allclose(observation[k, inner:inner + 2], commands[k], rtol=1e-6)
            if decay is not None:
                np.testing.assert_allclose(observation[k, inner + 2:], expected[k], rtol=1e-5, atol=1e-6)
    assert ends.tolist() == [3, 2]

    pneumatics = gym.make("apam_gym/Single-v0").unwrapped.pneumatics
    for bad in (1.0, -0.1, math.nan, True, "0.9"):
        with pytest.raises(ValueError, match=r"error_decay must be None or a number in \[0, 1\)"):
            PressureRateCommand(pneumatics, rate=1.0, gap_rate=0.1, error_decay=bad)
    plain = PressureRateCommand(pneumatics, rate=1.0, gap_rate=0.1)
    with pytest.raises(ValueError, match="exactly when the layer has error_decay"):
        plain.observe(np.zeros(10), plain.start, np.zeros(2))
