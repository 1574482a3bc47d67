"""Domain randomisation (``randomization=``): drawn robots, observation noise and actuation
delay in the single env and the vector env (issue 31)."""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest

import apam_gym  # noqa: F401
from apam_gym.scene import load_scene
from apam_gym.sim.robot_batch import robot_substeps, robot_tables
from apam_gym.sim.stability import default_substeps
from apam_gym.task.randomization import FACTOR_BOUNDS, NOMINAL, Randomization, RobotDraw

RANGES = {"geometry": (0.8, 1.2), "apex_mass": (0.7, 1.3), "time_constants": (0.5, 2.0), "damping": (0.0, 2.0)}


def _vector(env_id: str, num_envs: int, **kwargs):
    return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)


def _episode(env, seed: int, actions: np.ndarray) -> tuple[list, list]:
    observation, info = env.reset(seed=seed)
    observations, infos = [observation], [info]
    for action in actions:
        observation, _, _, _, info = env.step(action)
        observations.append(observation)
        infos.append(info)
    return observations, infos


def test_draws_lie_in_their_ranges_and_follow_the_seed():
    env = gym.make("apam_gym/Triangle-v0", randomization=RANGES)
    draws = []
    for seed in range(40):
        _, info = env.reset(seed=seed)
        draws.append(info["robot"])
        for name, (low, high) in RANGES.items():
            assert low <= info["robot"][name] <= high
    for name, (low, high) in RANGES.items():  # uniform: the 40 draws spread over the range
        values = np.array([d[name] for d in draws])
        assert values.min() < low + 0.2 * (high - low) and values.max() > high - 0.2 * (high - low)
    again = gym.make("apam_gym/Triangle-v0", randomization=RANGES)
    assert [again.reset(seed=seed)[1]["robot"] for seed in range(40)] == draws
    # an unseeded reset continues the seeded stream: a new robot per episode
    env.reset(seed=0)
    assert env.reset()[1]["robot"] != draws[0]


def test_a_drawn_robot_is_simulated_as_its_scene():
    """The robot of each reset is the env's world: its member models, masses, limits,
    damping and its chambers' time constants are the scaled scene's."""
    env = gym.make("apam_gym/Triangle-v0", randomization=RANGES)
    scene = load_scene("triangle")
    nominal = scene.apams[0].actuator
    _, info = env.reset(seed=5)
    u, robot = env.unwrapped, info["robot"]
    world = u.world
    assert world.member_models[0].apam.radius == pytest.approx(nominal.radius * robot["geometry"], rel=1e-15)
    assert world.max_lengths == pytest.approx(nominal.cells * nominal.membrane_length * robot["geometry"])
    assert world.masses[scene.apex] == pytest.approx(scene.nodes[scene.apex].mass * robot["apex_mass"])
    assert world.damping == pytest.approx(nominal.damping * robot["damping"])
    assert u._robot_pneumatics.time_constant == pytest.approx(nominal.tau_inner * robot["time_constants"])
    # what a model-based controller knows stays the nominal robot
    assert u.model.members[0].apam.radius == nominal.radius


@pytest.mark.parametrize("env_id", ["apam_gym/Triangle-v0", "apam_gym/Single-v0"])
def test_a_zero_width_range_at_one_is_the_nominal_env_bit_for_bit(env_id):
    actions = np.random.default_rng(0).uniform(-1, 1, (30, gym.make(env_id).action_space.shape[0]))
    zero = {**{name: (1.0, 1.0) for name in FACTOR_BOUNDS}, "position_noise": 0.0, "pressure_noise": 0.0,
            "action_delay": 0}
    plain, plain_infos = _episode(gym.make(env_id), 3, actions)
    same, same_infos = _episode(gym.make(env_id, randomization=zero), 3, actions)
    for a, b, ia, ib in zip(plain, same, plain_infos, same_infos, strict=True):
        assert np.array_equal(a, b)
        assert np.array_equal(ia["apex_position"], ib["apex_position"]) and "robot" not in ib
    vector_plain = _vector(env_id, 3)
    vector_same = _vector(env_id, 3, randomization=zero)
    for v in (vector_plain, vector_same):
        v.reset(seed=3)
    for action in actions[:10]:
        batch = np.repeat(action[None], 3, axis=0)
        assert np.array_equal(vector_plain.step(batch)[0], vector_same.step(batch)[0])


def test_a_zero_width_range_elsewhere_is_the_fixed_mismatch_bit_for_bit():
    """A robot drawn at factors f is ``gym.make`` with the scene's values times f (the
    evaluate module's fixed mismatches), where both take the same substeps."""
    factors = {"geometry": 1.1, "apex_mass": 0.9, "time_constants": 1.2, "damping": 0.8}
    scene = load_scene("triangle")
    actuator = scene.apams[0].actuator
    drawn = gym.make("apam_gym/Triangle-v0", randomization={k: (v, v) for k, v in factors.items()})
    fixed = gym.make("apam_gym/Triangle-v0", **RobotDraw(**factors).scene_overrides(scene))
    assert fixed.unwrapped.world.max_lengths[0] == pytest.approx(actuator.cells * actuator.membrane_length * 1.1)
    actions = np.random.default_rng(1).uniform(-1, 1, (60, 4))
    a, ia = _episode(drawn, 2, actions)
    b, ib = _episode(fixed, 2, actions)
    assert ia[-1]["substeps"] == ib[-1]["substeps"]
    for x, y, i, j in zip(a, b, ia, ib, strict=True):
        assert np.array_equal(x, y)
        assert np.array_equal(i["pressures"], j["pressures"]) and i["apex_stiffness"] == j["apex_stiffness"]


def test_scaled_member_model_is_the_tabulated_model_of_the_scaled_geometry():
    from apam_gym.model.actuator import Apam
    from apam_gym.model.member_model import MemberModel

    nominal = MemberModel(Apam(radius=0.0254, membrane_length=0.0381, cells=4))
    for factor in (0.6, 0.93, 1.37):
        scaled = nominal.scaled(factor)
        tabulated = MemberModel(Apam(radius=0.0254 * factor, membrane_length=0.0381 * factor, cells=4))
        lengths = np.linspace(0.01, 1.02 * 4 * 0.0381 * factor, 400)  # contact, arc and taut regimes
        for length in lengths:
            for p_in, p_out in ((-5e4, 1e4), (0.0, 2e4)):
                t, k = scaled.tension_and_stiffness(length, p_in, p_out)
                t0, k0 = tabulated.tension_and_stiffness(length, p_in, p_out)
                assert t == pytest.approx(t0, rel=1e-12, abs=1e-12)
                assert k == pytest.approx(k0, rel=1e-10, abs=1e-9)
        assert scaled.kernel_scalars == pytest.approx(tabulated.kernel_scalars, rel=1e-14)
    assert nominal.scaled(1.0) is nominal


@pytest.mark.parametrize("scene_name", ["triangle", "tripod", "single"])
def test_every_drawn_robot_is_stable_at_the_randomisation_substeps(scene_name):
    """No draw needs more substeps than the randomisation's count (its stiffest robot's)."""
    from apam_gym.sim.truss import truss_tables

    tables = truss_tables(load_scene(scene_name))
    randomization = Randomization(**RANGES)
    count = robot_substeps(tables, randomization)
    assert count >= default_substeps(tables, tables.taut_margin)[0]
    rng = np.random.default_rng(0)
    for _ in range(6):
        robot = randomization.draw(rng)
        assert default_substeps(robot_tables(tables, robot), tables.taut_margin)[0] <= count


@pytest.mark.parametrize("env_id", ["apam_gym/Triangle-v0", "apam_gym/Tripod-v0"])
def test_truss_k_of_the_vector_env_meets_the_single_envs_robot_of_seed_plus_k(env_id):
    """Same robots, episode after episode (the vector env's autoreset), and without loads
    (the task's own draws do not move a truss) the same trajectory bit for bit."""
    kwargs = {"randomization": RANGES, "load": "none",
              "max_episode_steps": 4}
    vector = _vector(env_id, 3, **kwargs)
    _, info = vector.reset(seed=7)
    n = vector.single_action_space.shape[0]
    actions = np.random.default_rng(2).uniform(-1, 1, (9, n))
    rows = [[], [], []]
    for k in range(3):
        rows[k].append({name: info["robot"][name][k] for name in RANGES})
    observations = []
    for action in actions:
        observation, _, _, _, info = vector.step(np.repeat(action[None], 3, axis=0))
        observations.append(observation)
        for k in range(3):
            rows[k].append({name: info["robot"][name][k] for name in RANGES})
    for k in range(3):
        single = gym.make(env_id, **kwargs)
        observation, info = single.reset(seed=7 + k)
        robots, singles = [info["robot"]], []
        for action in actions:
            if len(singles) % 5 == 4:  # NEXT_STEP: the step after the 4th is the reset
                observation, info = single.reset()
            else:
                observation, _, _, _, info = single.step(action)
            robots.append(info["robot"])
            singles.append(observation)
        assert robots == rows[k]
        for t in (0, 1, 2, 3):  # the first episode (the second starts from the task's own targets)
            assert np.array_equal(singles[t][:4], observations[t][k][:4])  # apex position, velocity
            rows_of_the_truss = slice(6, 6 + 3 * n // 2)  # pressures, lengths (not the task's goal)
            assert np.array_equal(singles[t][rows_of_the_truss], observations[t][k][rows_of_the_truss])


@pytest.mark.parametrize("delay", [1, 3])
def test_the_delay_delays_by_exactly_its_steps(delay):
    """The commands that reach the world are the actions' of ``delay`` steps before, the
    reset's pressures until then, in the single env and every truss of the vector env."""
    env = gym.make("apam_gym/Triangle-v0", randomization={"action_delay": delay})
    u = env.unwrapped
    reached = []
    step = u.world.step
    u.world.step = lambda command, pneumatics: (reached.append(np.array(command)), step(command, pneumatics))[1]
    _, info = env.reset(seed=0)
    start = info["pressures"].copy()
    actions = np.random.default_rng(3).uniform(-1, 1, (8, 4))
    for action in actions:
        env.step(action)
    for t, command in enumerate(reached):
        expected = start if t < delay else u.pneumatics.command_from_action(actions[t - delay])
        assert np.array_equal(command, expected)
    vector = _vector("apam_gym/Triangle-v0", 2, randomization={"action_delay": delay})
    seen = []
    batch_step = vector.world.step
    vector.world.step = lambda command, load, pneumatics: (seen.append(np.array(command)),
                                                           batch_step(command, load, pneumatics))[1]
    _, info = vector.reset(seed=0)
    start = info["pressures"].copy()
    batches = np.stack([actions, actions[::-1]], axis=1)
    for batch in batches:
        vector.step(batch)
    for t, command in enumerate(seen):
        expected = start if t < delay else vector.pneumatics.command_from_action(batches[t - delay])
        assert np.array_equal(command, expected)


def test_noise_moves_the_observation_only():
    noise = {"position_noise": 2e-4, "pressure_noise": 300.0}
    actions = np.random.default_rng(4).uniform(-1, 1, (200, 4))
    clean, clean_infos = _episode(gym.make("apam_gym/Triangle-v0"), 1, actions)
    noisy, noisy_infos = _episode(gym.make("apam_gym/Triangle-v0", randomization=noise), 1, actions)
    for i, j in zip(clean_infos, noisy_infos, strict=True):
        for key in ("apex_position", "pressures", "lengths", "tensions", "apex_stiffness", "apex_error"):
            assert np.array_equal(i[key], j[key]), key
    difference = np.array(noisy) - np.array(clean)
    u = gym.make("apam_gym/Triangle-v0").unwrapped
    span = u.pneumatics.upper - u.pneumatics.lower
    # the rows' scales (ApamEnv's table): apex / 0.05 m, pressures 2 p / span, lengths 2 L / stroke
    assert np.std(difference[:, 0:2]) == pytest.approx(2e-4 / 0.05, rel=0.1)
    assert np.array_equal(difference[:, 2:4], np.zeros_like(difference[:, 2:4]))  # velocities: not observed noisy
    assert np.std(difference[:, 6:10] / (2 / span.ravel())) == pytest.approx(300.0, rel=0.1)
    stroke = u.world.max_lengths - u.world.min_lengths
    assert np.std(difference[:, 10:12] / (2 / stroke)) == pytest.approx(2e-4, rel=0.1)


def test_a_randomised_env_copies_and_continues_bit_for_bit():
    env = gym.make("apam_gym/Triangle-v0", randomization={**RANGES, "action_delay": 2, "position_noise": 1e-4})
    env.reset(seed=9)
    actions = np.random.default_rng(5).uniform(-1, 1, (20, 4))
    for action in actions[:10]:
        env.step(action)
    twin = copy.deepcopy(env)
    for action in actions[10:]:
        a, b = env.step(action), twin.step(action)
        assert np.array_equal(a[0], b[0]) and a[4]["robot"] == b[4]["robot"]


@pytest.mark.parametrize(("value", "field"), [
    ({"geometry": (1.2, 0.8)}, "randomization.geometry"),
    ({"geometry": (0.2, 1.0)}, "randomization.geometry"),
    ({"apex_mass": (0.5, 9.0)}, "randomization.apex_mass"),
    ({"time_constants": 1.1}, "randomization.time_constants"),
    ({"damping": (-0.1, 1.0)}, "randomization.damping"),
    ({"damping": (float("nan"), 1.0)}, "randomization.damping"),
    ({"position_noise": -1e-3}, "randomization.position_noise"),
    ({"pressure_noise": 1e6}, "randomization.pressure_noise"),
    ({"action_delay": 1.5}, "randomization.action_delay"),
    ({"action_delay": -1}, "randomization.action_delay"),
    ({"mass": (0.9, 1.1)}, "unknown randomization field"),
    ("geometry", "randomization must be a mapping"),
])
def test_bad_randomization_raises_naming_the_field(value, field):
    for make in (lambda: gym.make("apam_gym/Triangle-v0", randomization=value),
                 lambda: _vector("apam_gym/Triangle-v0", 2, randomization=value)):
        with pytest.raises(ValueError, match=field):
            make()


def test_the_draws_are_in_the_vector_envs_info_arrays():
    vector = _vector("apam_gym/Triangle-v0", 4, randomization=RANGES)
    _, info = vector.reset(seed=0)
    assert set(info["robot"]) == set(NOMINAL.as_dict()) and info["_robot"].all()
    assert all(info["robot"][name].shape == (4,) for name in RANGES)
    assert len(set(info["robot"]["geometry"].tolist())) == 4
    plain = _vector("apam_gym/Triangle-v0", 4)
    assert "robot" not in plain.reset(seed=0)[1]


# -- the bending device -------------------------------------------------------------------

BENDER_RANGES = {"geometry": (0.9, 1.1), "apex_mass": (0.5, 1.5), "time_constants": (0.8, 1.2), "damping": (0.8, 1.2)}


def test_a_drawn_bending_device_is_the_fixed_device_bit_for_bit():
    """A bender drawn at factors f (zero-width ranges) moves as ``gym.make`` with the
    device's fields and time constants times f, the same substeps (``substeps`` fixed in
    both), bit for bit. (Their tasks differ: the drawn device's targets are the nominal
    device's reach, as its observation's origin is the nominal device's start.)"""
    from apam_gym.scene import load_device

    factors = {"geometry": 1.05, "apex_mass": 1.3, "time_constants": 0.9, "damping": 1.1}
    device = load_device("bender")
    fixed_kwargs = {**RobotDraw(**factors).device_overrides(device), "tau_inner": 0.05 * 0.9,
                    "tau_outer": 0.05 * 0.9}
    drawn = gym.make("apam_gym/Bender-v0", substeps=400, load="none",
                     randomization={k: (v, v) for k, v in factors.items()})
    fixed = gym.make("apam_gym/Bender-v0", substeps=400, load="none", **fixed_kwargs)
    actions = np.random.default_rng(6).uniform(-1, 1, (12, 3))
    _, ia = _episode(drawn, 3, actions)
    _, ib = _episode(fixed, 3, actions)
    assert ia[0]["robot"] == pytest.approx(factors, rel=1e-15)
    for i, j in zip(ia, ib, strict=True):
        for key in ("tip_position", "tip_angle", "pressures", "cell_coordinates"):
            assert np.array_equal(i[key], j[key]), key
    nominal = _episode(gym.make("apam_gym/Bender-v0", substeps=400, load="none"), 3, actions)[1]
    assert not np.array_equal(ia[-1]["tip_position"], nominal[-1]["tip_position"])


def test_bender_row_k_meets_the_single_envs_device_of_seed_plus_k_and_noise_and_delay_act():
    vector = _vector("apam_gym/Bender-v0", 2, randomization=BENDER_RANGES, max_episode_steps=3)
    _, info = vector.reset(seed=4)
    robots = [[{n: info["robot"][n][k] for n in BENDER_RANGES}] for k in range(2)]
    for _ in range(4):  # into the second episode
        _, _, _, _, info = vector.step(np.zeros((2, 3)))
        for k in range(2):
            robots[k].append({n: info["robot"][n][k] for n in BENDER_RANGES})
    for k in range(2):
        single = gym.make("apam_gym/Bender-v0", randomization=BENDER_RANGES)
        first = single.reset(seed=4 + k)[1]["robot"]
        second = single.reset()[1]["robot"]
        assert robots[k][:4] == [first] * 4 and robots[k][4] == second
    # noise: the observation moves, the state does not; delay: commands reach the world late
    actions = np.random.default_rng(7).uniform(-1, 1, (6, 3))
    clean, clean_infos = _episode(gym.make("apam_gym/Bender-v0"), 1, actions)
    noisy, noisy_infos = _episode(gym.make("apam_gym/Bender-v0", randomization={"position_noise": 1e-3,
                                                                                  "pressure_noise": 100.0}), 1, actions)
    for i, j in zip(clean_infos, noisy_infos, strict=True):
        assert np.array_equal(i["tip_position"], j["tip_position"]) and np.array_equal(i["pressures"], j["pressures"])
    assert not np.array_equal(np.array(clean), np.array(noisy))
    delayed = gym.make("apam_gym/Bender-v0", randomization={"action_delay": 2})
    _, info = delayed.reset(seed=1)
    start = info["pressures"].copy()
    for t, action in enumerate(actions):
        info = delayed.step(action)[4]
        if t < 2:  # the chambers still relax toward the reset's commands: they stay there
            assert np.array_equal(info["pressures"], start)
    # the chambers' pressures follow the commands alone: delayed by 2, the same as 2 steps before
    plain = gym.make("apam_gym/Bender-v0")
    plain.reset(seed=1)
    for action in actions[:4]:
        reference = plain.step(action)[4]
    assert np.array_equal(reference["pressures"], info["pressures"])
    assert not np.array_equal(info["pressures"], start)


def test_bad_bender_randomization_raises_naming_the_field():
    with pytest.raises(ValueError, match=r"randomization\.geometry"):
        gym.make("apam_gym/Bender-v0", randomization={"geometry": (0.1, 1.0)})
    with pytest.raises(ValueError, match="unknown randomization field"):
        gym.make("apam_gym/Bender-v0", randomization={"tip": (1.0, 1.0)})


def test_drawn_robots_of_a_scene_of_several_actuators_are_refused():
    """One factor per parameter for every APAM: a scene whose APAMs differ would be
    flattened onto its first APAM's values, so it is refused, naming why."""
    from apam_gym.scene import scene_from_dict, scene_to_dict

    data = scene_to_dict(load_scene("triangle"))
    data.pop("actuator", None)
    data["apams"][1]["damping"] = 2.0
    scene = scene_from_dict(data)
    assert scene.apams[0].actuator != scene.apams[1].actuator
    with pytest.raises(ValueError, match="share one actuator"):
        gym.make("apam_gym/Triangle-v0", scene=scene, randomization={"geometry": (0.9, 1.1)})
    gym.make("apam_gym/Triangle-v0", scene=scene, randomization={"position_noise": 1e-4})  # (noise alone is fine)
