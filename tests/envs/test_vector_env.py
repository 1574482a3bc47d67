"""The native vector env (apam_gym/envs/apam_vector_env.py) against the single env's
physics and API: spaces and seeding, observations, the same trajectories bit for bit (and
alike on the adaptive integrator), autoreset, copies, and a failing truss truncated alone."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.envs.apam_env import ApamEnv
from tests.sim.support import IDS


@pytest.mark.parametrize("env_id", IDS)
def test_vector_env_spaces_seeding_and_steps(env_id):
    """gym.make_vec uses the native vector env; its spaces are the single env's batched,
    a seed fixes every draw, observations stay in the space and finite."""
    env = gym.make_vec(env_id, num_envs=4)
    single = gym.make(env_id)
    assert type(env).__name__ == "ApamVectorEnv"
    assert env.single_observation_space == single.observation_space
    assert env.single_action_space == single.action_space
    first, _ = env.reset(seed=7)
    again, info = env.reset(seed=7)
    assert np.array_equal(first, again)
    assert env.observation_space.contains(first)
    assert info["_apex_error"].all()
    env.action_space.seed(0)
    for _ in range(5):
        observation, reward, terminated, _truncated, info = env.step(env.action_space.sample())
        assert np.all(np.isfinite(observation)) and np.all(np.isfinite(reward))
        assert reward.shape == (4,) and not terminated.any()
        total = sum(info["reward_terms"].values())
        assert np.allclose(total, reward, rtol=0, atol=1e-12)


def test_vector_truss_observation_matches_the_single_env():
    """A truss of the vector env and the single env, given the same state, observe the
    same (the same rows, scales, clipping), and the reward terms agree."""
    env = gym.make_vec("apam_gym/Triangle-v0", num_envs=2, target="fixed", load="constant",
                       load_force=(0.5, -1.0), stiffness_goal="constant")
    single = ApamEnv("triangle", target="fixed", load="constant", load_force=(0.5, -1.0),
                     stiffness_goal="constant")
    vector_obs, _ = env.reset(seed=0)
    single_obs, _ = single.reset(seed=0)
    assert np.allclose(vector_obs[0], single_obs, rtol=0, atol=1e-12)
    action = np.full(4, 0.3)
    for _ in range(30):
        vector_obs, vector_reward, *_ = env.step(np.repeat(action[None], 2, axis=0))
        single_obs, single_reward, *_ = single.step(action)
    # both integrate the same equations (the single env adaptively): agreement to 1e-4
    # of the observation's order-one scale, against changes of order 0.1 per step
    assert np.max(np.abs(vector_obs[0] - single_obs)) <= 1e-3
    assert abs(vector_reward[0] - single_reward) <= 1e-2


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("num_envs", [1, 4])
def test_vector_env_is_the_single_env_bit_for_bit(env_id, num_envs):
    """The vector env's trusses and single envs (their default integrator, the batch
    engine), on the same seeds and random actions for 150 steps (limits and ground in
    play), give the same observations, rewards and infos bit for bit. One truss with the
    default task seeded as the single env is (the two draw targets, loads and goals from
    the generator in the same order); four with a fixed task, each its own actions: the
    first truss sits at the space's origin as the single env's does and matches bit for
    bit; the others sit elsewhere in the shared space, where pymunk's coordinates round
    differently, and follow their single envs' apex to 1e-6 m (test_batch_world_follows_
    the_world measured 1e-7 m at worst, a node resting on the ground)."""
    kwargs = {} if num_envs == 1 else {"target": "fixed", "load": "constant", "stiffness_goal": "constant"}
    vector = gym.make_vec(env_id, num_envs=num_envs, **kwargs)
    singles = [gym.make(env_id, **kwargs) for _ in range(num_envs)]
    vector.reset(seed=3)
    for single in singles:
        single.reset(seed=3)
    rng = np.random.default_rng(7)
    for _ in range(150):
        actions = rng.uniform(-1, 1, size=(num_envs, *singles[0].action_space.shape)).astype(np.float32)
        observations, rewards, _, _, info = vector.step(actions)
        for k, single in enumerate(singles):
            observation, reward, *_, single_info = single.step(actions[k])
            if k == 0:
                assert np.array_equal(observations[0], observation) and rewards[0] == reward
                assert np.array_equal(info["pressures"][0], single_info["pressures"])
            assert np.max(np.abs(info["apex_position"][k] - single_info["apex_position"])) <= 1e-6
            assert info["substeps"][k] == single_info["substeps"]


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("num_envs", [1, 4])
def test_vector_env_follows_the_adaptive_single_env(env_id, num_envs):
    """The vector env's trusses and single envs on World's adaptive substeps
    (``integrator="adaptive"``), on the same seeds and random actions (150 steps, limits
    and ground in play), move their apex alike: two integrators of the same equations,
    which differ by their integration errors (the accuracy bench bounds each by 0.5 mm
    RMS). Measured RMS difference 0.005 to 0.095 mm (the largest: the tower's four
    trusses, with spikes to 2.3 mm where a limit is met a substep apart); the bound
    0.25 mm. A wrong load, damping, force sign or body order moves the apex by
    millimetres."""
    kwargs = {} if num_envs == 1 else {"target": "fixed", "load": "constant", "stiffness_goal": "constant"}
    vector = gym.make_vec(env_id, num_envs=num_envs, **kwargs)
    singles = [gym.make(env_id, integrator="adaptive", **kwargs) for _ in range(num_envs)]
    vector.reset(seed=3)
    for single in singles:
        single.reset(seed=3)
    rng = np.random.default_rng(7)
    differences = []
    for _ in range(150):
        actions = rng.uniform(-1, 1, size=(num_envs, *singles[0].action_space.shape)).astype(np.float32)
        _, _, _, _, info = vector.step(actions)
        for k, single in enumerate(singles):
            *_, single_info = single.step(actions[k])
            differences.append(np.hypot(*(info["apex_position"][k] - single_info["apex_position"])))
    assert math.sqrt(np.mean(np.square(differences))) <= 0.25e-3


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_autoreset(mode):
    """Episodes end by truncation after max_episode_steps; NEXT_STEP resets on the next
    step (reward 0, the start observation), SAME_STEP within the step with final_obs."""
    env = gym.make_vec("apam_gym/Triangle-v0", num_envs=3, max_episode_steps=5, autoreset_mode=mode)
    env.reset(seed=1)
    action = np.zeros((3, 4))
    for step in range(5):
        observation, reward, _, truncated, info = env.step(action)
        assert truncated.all() == (step == 4)
    if mode is AutoresetMode.SAME_STEP:
        assert info["_final_obs"].all()
        assert not np.array_equal(np.stack(info["final_obs"]), observation)
        assert np.allclose(observation[:, :2], 0.0)  # the apex at its start
        assert "apex_error" in info["final_info"]
    else:
        observation, reward, _terminated, truncated, info = env.step(action)
        assert np.all(reward == 0.0) and not truncated.any()
        assert np.allclose(observation[:, :2], 0.0)


@pytest.mark.parametrize("copy_with", ["pickle", "deepcopy"])
def test_a_copied_vector_env_steps_its_own_space_alike(copy_with):
    """A copy of the vector env rebuilds its pymunk space (the compiled loop writes through
    the addresses of its bodies, which a plain copy would share with the original) and
    restores the batch's state: it continues bit for bit with the original on the same
    actions, and stepping one leaves the other as it was."""
    import copy
    import pickle
    env = gym.make_vec("apam_gym/Tripod-v0", num_envs=3)
    env.reset(seed=2)
    rng = np.random.default_rng(2)
    for _ in range(20):
        env.step(rng.uniform(-1, 1, size=env.action_space.shape))
    other = pickle.loads(pickle.dumps(env)) if copy_with == "pickle" else copy.deepcopy(env)
    assert other.unwrapped.world.space is not env.unwrapped.world.space
    held = other.unwrapped.world.positions.copy()
    action = rng.uniform(-1, 1, size=env.action_space.shape)
    env.step(action)
    assert np.array_equal(other.unwrapped.world.dynamic_state()["positions"], held)  # (read from pymunk)
    expected = env.step(action)[0]
    other.step(action)
    assert np.array_equal(other.step(action)[0], expected)


@pytest.mark.parametrize("env_id", IDS)
def test_a_failing_truss_is_truncated_alone(env_id):
    """A truss that fails (here: its apex load turns NaN for a step, so that its member
    forces would) is truncated with its reason and restarted; the others continue exactly as in a batch without the
    failure, no NaN leaves the env, and the restarted truss goes on stepping. Two ways
    this failed before: on Single-v0 the NaN velocities reached the static body through
    the guide's groove joint, and from it every truss; on the tower the joints' NaN
    impulses reached the bodies' angles, through which pymunk places a body, so the
    truss could not be restored."""

    kwargs = {"target": "fixed", "load": "none", "stiffness_goal": "none"}
    env = gym.make_vec(env_id, num_envs=3, **kwargs)
    calm = gym.make_vec(env_id, num_envs=3, **kwargs)
    env.reset(seed=0)
    calm.reset(seed=0)
    env.unwrapped._loads[1] = np.nan  # (no load task: nothing draws it anew)
    action = np.full((3, *env.single_action_space.shape), 0.2)
    observation, _, _, truncated, info = env.step(action)
    expected, *_ = calm.step(action)
    assert truncated.tolist() == [False, True, False]
    assert info["numerical_failure"].tolist() == [False, True, False]
    assert "non-finite" in info["failure_reason"][1]
    assert np.array_equal(observation[[0, 2]], expected[[0, 2]])
    assert np.all(np.isfinite(observation))
    for _ in range(5):  # truss 1 restarts (NEXT_STEP) and steps on
        observation, _, _, truncated, info = env.step(action)
        expected, *_ = calm.step(action)
        assert not info["numerical_failure"].any()
        assert np.all(np.isfinite(observation))
        assert np.array_equal(observation[[0, 2]], expected[[0, 2]])
