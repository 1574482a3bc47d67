"""The scoring harness (apam_gym.evaluate) and the model-based inverse controller
(agents/inverse.py)."""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import apam_gym  # noqa: F401  (registers the ids)
from agents.inverse import InverseController
from apam_gym.evaluate import CONDITIONS, EpisodeRecord, Evaluation, evaluate, stiffness_demonstration
from apam_gym.task.feasibility import Truss, inverse_pressures
from apam_gym.task.tracking import stiffness_direction


class Constant:
    """A policy that always returns one action, and records the first observations."""

    def __init__(self, action):
        self.action = action
        self.first = []

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        if episode_start is not None and np.any(episode_start):
            self.first.append(np.array(observation))
        return self.action, state


def test_evaluate_rejects_a_wrong_shaped_or_non_finite_action():
    with pytest.raises(ValueError, match=r"shape \(3,\).*\(4,\)"):
        evaluate(Constant(np.zeros(3)), "apam_gym/Triangle-v0", seeds=[0])
    with pytest.raises(ValueError, match="non-finite"):
        evaluate(Constant(np.array([0.0, np.nan, 0.0, 0.0])), "apam_gym/Triangle-v0", seeds=[0])
    with pytest.raises(ValueError, match="unknown condition"):
        evaluate(Constant(np.zeros(4)), "apam_gym/Triangle-v0", seeds=[0], conditions=["windy"])
    with pytest.raises(ValueError, match=r"load must be in \(0, 1e4\] N"):
        stiffness_demonstration(Constant(np.zeros(4)), "apam_gym/Triangle-v0", load=-7.5)
    with pytest.raises(ValueError, match=r"hold_time must be in \(0, 1e4\] s"):
        stiffness_demonstration(Constant(np.zeros(4)), "apam_gym/Triangle-v0", hold_time=0.0)
    with pytest.raises(ValueError, match=r"sets \['load_force'\] itself"):
        stiffness_demonstration(Constant(np.zeros(4)), "apam_gym/Triangle-v0", load_force=(0.0, -1.0))


def test_every_policy_meets_the_same_seeded_episodes():
    """Two policies on the same seeds see the same first observations (targets, loads and
    goals are the seed's), and the records' errors are those of the env's info."""
    first, second = Constant(np.zeros(4)), Constant(np.full(4, 0.5))
    a = evaluate(first, "apam_gym/Triangle-v0", seeds=[3, 4])
    b = evaluate(second, "apam_gym/Triangle-v0", seeds=[3, 4])
    assert all(np.array_equal(x, y) for x, y in zip(first.first, second.first, strict=True))
    env = gym.make("apam_gym/Triangle-v0")
    env.reset(seed=3)
    errors = [env.step(np.zeros(4))[4]["apex_error"] for _ in range(200)]
    record = a.records[0]
    assert record.steps == 200
    assert record.final_error == pytest.approx(errors[-1], rel=0, abs=1e-15)
    assert record.tracking_rmse == pytest.approx(math.sqrt(np.mean(np.square(errors))), rel=1e-12)
    assert a.records[0].final_error != b.records[0].final_error


def test_mismatch_conditions_scale_the_simulated_scene():
    kwargs = CONDITIONS["mismatch -20%"].kwargs_for("apam_gym/Triangle-v0")
    env = gym.make("apam_gym/Triangle-v0", **kwargs).unwrapped
    nominal = gym.make("apam_gym/Triangle-v0").unwrapped
    assert env.scene.apams[0].actuator.radius == pytest.approx(0.8 * nominal.scene.apams[0].actuator.radius)
    assert env.scene.nodes[env.scene.apex].mass == pytest.approx(0.8 * nominal.scene.nodes[nominal.scene.apex].mass)
    assert env.pneumatics.time_constant[0, 0] == pytest.approx(0.8 * nominal.pneumatics.time_constant[0, 0])


def test_inverse_pressures_hold_the_target_with_the_goal_stiffness():
    """The model inverse, checked independently: at the pressures it returns, the model's
    tensions at the target's lengths balance gravity and the load (force residual), and the
    statics apex stiffness along the direction is the goal."""
    env = gym.make("apam_gym/Triangle-v0").unwrapped
    truss = Truss.from_scene(env.scene, env.model.members)
    target = np.array([0.005, 0.09])
    load = np.array([1.0, -2.0])
    direction = stiffness_direction(load, (0.0, -1.0))
    found = inverse_pressures(truss, target, load, direction, goal=180.0)
    assert found.reason is None and not found.projected
    positions = np.array([node.position for node in env.scene.nodes])
    positions[env.scene.apex] = target
    world = env.world
    world.set_state(positions, np.zeros_like(positions), found.pressures)
    world.external_force = load
    tension, _ = world.tensions_and_stiffnesses()
    units = (target - positions[world.members[:, 0]]) / world.lengths()[:, None]
    force = -(tension[:, None] * units).sum(axis=0) + env.scene.nodes[env.scene.apex].mass * np.array(
        env.scene.gravity) + load
    assert np.max(np.abs(force)) <= 1e-9
    assert world.apex_stiffness(direction) == pytest.approx(180.0, rel=1e-9)
    assert np.all(found.pressures >= env.pneumatics.lower - 1e-6)
    assert np.all(found.pressures <= env.pneumatics.upper + 1e-6)


def test_inverse_controller_meets_its_nominal_figure_on_the_triangle():
    """The issue's figure on 5 seeded episodes of the default task: final apex error at most
    1 mm and stiffness-goal error at most 5 % (measured on 20 seeds: at most 0.25 mm and
    1.2 %)."""
    controller = InverseController(gym.make("apam_gym/Triangle-v0"))
    result = evaluate(controller, "apam_gym/Triangle-v0", seeds=range(5))
    for record in result.records:
        assert record.failure is None
        assert record.final_error <= 1e-3
        assert record.stiffness_error <= 0.05
        assert record.success


def test_inverse_controller_holds_its_targets_under_20_percent_mismatch():
    """The issue's mismatch figure: with the nominal model on an env whose APAM geometry,
    apex mass and time constants are 20 % larger, the final apex error stays within 3 mm
    (measured on 20 seeds: at most 1.06 mm; with the aim integral alone at 2/s, 0.3 to
    3.6 mm)."""
    controller = InverseController(gym.make("apam_gym/Triangle-v0"))
    result = evaluate(controller, "apam_gym/Triangle-v0", seeds=range(5), conditions=["mismatch +20%"])
    assert [r.failure for r in result.records] == [None] * 5
    assert max(r.final_error for r in result.records) <= 3e-3


def test_inverse_controller_holds_a_guided_apex_that_is_soft_along_its_guide():
    """Single-v0's apex slides on a vertical guide; a stiffness goal along a load that is
    mostly horizontal asks for an APAM stiffness under 1 N/m along the guide, where a
    moved aim hardly changes the pressures. The feedback force acts through the tension
    and holds the apex within the task's 5 mm anyway (measured on 20 seeds: at most
    4.3 mm; feedback through the aim alone left 13.2 and 11.8 mm on seeds 0 and 3)."""
    controller = InverseController(gym.make("apam_gym/Single-v0"))
    result = evaluate(controller, "apam_gym/Single-v0", seeds=range(5))
    assert max(r.final_error for r in result.records) <= 5e-3


def test_inverse_controller_keeps_the_stiffness_direction_of_the_observed_load():
    """The feedback force enters the model inverse as a load, but the stiffness goal's
    direction is the observed load's, as the env measures it. Without a load (the paper's
    200 g case) the direction is the task's default; taking it from the feedback force
    turned it with every small correction and left a median stiffness-goal error of 18 %
    (measured now: below 0.05 % on 20 seeds)."""
    controller = InverseController(gym.make("apam_gym/Triangle-v0"))
    result = evaluate(controller, "apam_gym/Triangle-v0", seeds=range(3), conditions=["paper mass 200 g"])
    assert max(r.stiffness_error for r in result.records) <= 0.01
    assert all(r.success for r in result.records)


def test_stiffness_integral_unwinds_from_beyond_the_achievable_range():
    """A stiffness correction that has carried the goal past the top of what the chamber
    limits allow (800 N/m asked, 31 to 920 N/m achievable at the fixed target, the
    correction at 0.9 ln 2) must unwind once the measured stiffness is too high. Frozen
    while the goal was projected, it stayed there and left the apex 15 % too stiff."""
    env = gym.make("apam_gym/Triangle-v0", target="fixed", load="none", stiffness_goal="constant",
                   stiffness_goal_value=800.0)
    controller = InverseController(env)
    observation, info = env.reset(seed=0)
    controller.predict(observation, episode_start=np.array([True]))
    controller._log_goal_correction = 0.9 * math.log(2.0)
    for _ in range(150):  # measured: within 0.03 % after 140 steps (3 s)
        action, _ = controller.predict(observation)
        observation, _, _, _, info = env.step(action)
    assert abs(info["apex_stiffness"] / 800.0 - 1.0) <= 0.02
    assert info["apex_error"] <= 1e-3


def test_inverse_controller_pulls_an_unreachable_aim_back_into_reach():
    """An integral that would aim beyond the model's reach (here 45 mm straight up, past
    the taut membranes) is pulled back onto the reachable part of the line to the target: the
    model inverse then succeeds (no reason), the projection is reported, and the integral
    shrinks with the aim (anti-windup)."""
    env = gym.make("apam_gym/Triangle-v0")
    observation, _ = env.reset(seed=0)
    controller = InverseController(env)
    controller.predict(observation, episode_start=np.array([True]))
    controller._integral = np.array([0.0, 0.045])
    controller.predict(observation)
    assert controller.reason is None and controller.projected
    assert 0 < controller._integral[1] < 0.04


def test_inverse_controller_uses_only_the_model_and_the_observation():
    """The controller's actions depend on the observation alone (given its model): the
    same observation gives the same action whatever the simulator's state."""
    env = gym.make("apam_gym/Triangle-v0")
    observation, _ = env.reset(seed=0)
    controller = InverseController(env)
    first, _ = controller.predict(observation, episode_start=np.array([True]))
    env.unwrapped.world.set_state(env.unwrapped.world.positions() + 0.01, env.unwrapped.world.velocities(),
                                  env.unwrapped.world.pressures)
    again, _ = InverseController(env).predict(observation, episode_start=np.array([True]))
    assert np.array_equal(first, again)
    assert first.shape == env.action_space.shape and np.all(np.abs(first) <= 1)


def test_compare_runs_every_controller_on_the_same_episodes(tmp_path, capsys):
    from agents.compare import ZeroAction, main

    main(["--episodes", "1", "--first-seed", "3", "--conditions", "nominal", "--plots", str(tmp_path / "c_")])
    out = capsys.readouterr().out
    assert "| inverse on `apam_gym/Triangle-v0`" in out and "| zero action on" in out
    # the episode of seed 3: the zero action's row but for its compute time
    alone = evaluate(ZeroAction(gym.make("apam_gym/Triangle-v0")), "apam_gym/Triangle-v0", seeds=[3])
    assert alone.markdown("zero action").splitlines()[2].rsplit("|", 2)[0] in out
    assert "| inverse: stiffness goal (N/m) |" in out and "| zero action: stiffness goal (N/m) |" in out
    assert (tmp_path / "c_trajectories.png").stat().st_size > 0
    assert (tmp_path / "c_error_vs_compute.png").stat().st_size > 0


def test_compare_makes_every_env_with_its_make_kwargs(capsys):
    """``--make stiffness_goal=true`` on the bending device: the inverse controller's row is
    the episode of that seed with the goal (``evaluate`` with the same kwarg, run here),
    its stiffness-goal error filled; the shipped PPO model, trained without the goal's two
    observations, is left out; with ``--docs`` or without ``=`` the command refuses."""
    from agents.bender_inverse import BenderInverseController
    from agents.compare import main

    main(["--env", "apam_gym/Bender-v0", "--make", "stiffness_goal=true", "--episodes", "1", "--first-seed", "1005",
          "--quiet"])
    out = capsys.readouterr().out
    assert "| inverse on `apam_gym/Bender-v0`" in out and "| ppo on" not in out
    env_id = "apam_gym/Bender-v0"
    alone = evaluate(BenderInverseController(gym.make(env_id, stiffness_goal=True)), env_id, seeds=[1005],
                     stiffness_goal=True)
    record = alone.records[0]
    assert record.success and record.stiffness_error < 0.1
    assert alone.markdown("inverse").splitlines()[2].rsplit("|", 2)[0] in out
    for bad in (["--make", "stiffness_goal"], ["--make", "stiffness_goal=true", "--docs"]):
        with pytest.raises(SystemExit):
            main(["--env", env_id, "--episodes", "1", "--quiet", *bad])


def test_stiffness_demonstration_deflects_by_load_over_stiffness():
    """The paper's stiffness demonstration at a small load, against the linear spring: the
    inverse controller holds the target at a low and a high goal, the command is then held
    under 0.3 N, and the settled deflection is load / k_apex (measured within 6 % and 1 %;
    the bound also catches an apex stiffness off by the 10 % the success test allows). The
    stiffer goal deflects less, by the ratio of the goals."""
    env_id = "apam_gym/Triangle-v0"
    records = stiffness_demonstration(InverseController(gym.make(env_id)), env_id, goals=(130.0, 500.0), load=0.3)
    for record in records:
        assert record.apex_error <= 1e-3
        assert record.stiffness == pytest.approx(record.goal, rel=0.05)
        assert record.ratio == pytest.approx(1.0, abs=0.1)
        assert not record.at_limit and not record.grounded
    low, high = records
    assert high.deflection < low.deflection
    assert low.deflection / high.deflection == pytest.approx(high.stiffness / low.stiffness, rel=0.15)


def test_paper_load_collapses_the_compliant_truss_and_not_the_stiff_one():
    """The paper's Fig. 13 on the triangle: under the 7.5 N load, the command held, the
    truss at the low goal (the task's 120 N/m) collapses onto the ground, and the truss at
    the high goal (near the most the chamber limits allow there) stands, deflected by a
    little more than load / k (softening: measured 12.5 mm for 9.7 mm linear)."""
    env_id = "apam_gym/Triangle-v0"
    low, high = stiffness_demonstration(InverseController(gym.make(env_id)), env_id)
    assert low.goal == 120.0 and high.goal > 5 * low.goal
    assert low.grounded
    assert not high.grounded and high.deflection < 0.3 * low.deflection


def test_deflection_table_prints_a_still_apex_as_zero_and_no_ratio_without_a_linear_deflection():
    """A zero-action truss collapsed on its ground, held rigidly there (apex stiffness
    inf, so no linear deflection), moves by rounding under the load: its row reads a
    deflection of 0.0, not -0.0, and "-" for the undefined ratio; a compliant record's
    row keeps its figures (52.0 mm against 40.0 mm linear: 1.30)."""
    from apam_gym.evaluate import DeflectionRecord, deflection_markdown

    held = DeflectionRecord("x", 120.0, math.inf, 0.095, 7.5, -2e-17, 0.0, False, True)
    compliant = DeflectionRecord("x", 187.5, 187.5, 0.0, 7.5, 0.052, 0.040, False, False)
    rows = deflection_markdown([held, compliant], "zero action").splitlines()[2:]
    assert rows == ["| 120 | inf | 95.00 | 7.5 | 0.0 | 0.0 | - | no | yes |",
                    "| 188 | 187.5 | 0.00 | 7.5 | 52.0 | 40.0 | 1.30 | no | no |"]


def test_the_true_model_of_a_drawn_robot_is_the_robot_its_episode_meets():
    """Under drawn robots the true-model controller is built, episode by episode, on the
    robot the env draws at that seed: its make kwargs give a scene of that robot's values."""
    from agents.compare import is_robot_condition, true_model

    env_id = "apam_gym/Triangle-v0"
    condition = "randomized robot +-20%"
    assert is_robot_condition(condition) and is_robot_condition("mismatch -10%")
    assert not is_robot_condition("sensor noise") and not is_robot_condition("paper load 7.5 N")
    drawn = gym.make(env_id, **CONDITIONS[condition].kwargs_for(env_id))
    for seed in (4, 11):
        robot = drawn.reset(seed=seed)[1]["robot"]
        fixed = gym.make(env_id, **true_model(env_id, condition, seed)).unwrapped
        scene = fixed.scene
        nominal = gym.make(env_id).unwrapped.scene
        assert scene.apams[0].actuator.radius == pytest.approx(nominal.apams[0].actuator.radius * robot["geometry"])
        assert scene.nodes[scene.apex].mass == pytest.approx(nominal.nodes[nominal.apex].mass * robot["apex_mass"])
        assert scene.apams[0].actuator.damping == pytest.approx(nominal.apams[0].actuator.damping * robot["damping"])


def test_robustness_plot_draws_every_controller_against_the_mismatch_factor(tmp_path):
    from agents.compare import _robustness_plot, mismatch_factor

    assert [mismatch_factor(c) for c in ("nominal", "mismatch +10%", "mismatch -20%", "sensor noise")] == [
        1.0, 1.1, 0.8, None]

    def evaluation(conditions):
        records = tuple(EpisodeRecord("x", c, 0, 1, 0.001, 0.001, 0.001, 0.0, True, 0.0, 0.0, None)
                        for c in conditions)
        from apam_gym.evaluate import Summary
        return Evaluation("x", records, tuple(Summary.of(c, [r]) for c, r in zip(conditions, records, strict=True)))

    conditions = ["nominal", "mismatch +10%", "mismatch -10%", "sensor noise"]
    results = {"a": {"inverse": evaluation(conditions), "ppo": evaluation(conditions)},
               "b": {"inverse": evaluation(["nominal"])}}
    path = _robustness_plot(results, ["a", "b"], str(tmp_path / "c_"))
    assert path == str(tmp_path / "c_robustness.png") and (tmp_path / "c_robustness.png").stat().st_size > 0
    assert _robustness_plot({"b": results["b"]}, ["b"], str(tmp_path / "d_")) is None  # no mismatch run


def test_reach_counts_the_nominal_model_only_where_the_true_model_reaches():
    from agents.compare import reach_markdown

    def record(condition, seed, error):
        return EpisodeRecord("x", condition, seed, 1, error, error, error, 0.0, True, 0.0, 0.0, None)

    def evaluation(errors):
        records = tuple(record("mismatch -20%", seed, e) for seed, e in enumerate(errors))
        from apam_gym.evaluate import Summary
        return Evaluation("x", records, (Summary.of("mismatch -20%", records),))

    table = reach_markdown(evaluation([0.001, 0.004, 0.004, 0.002]), evaluation([0.001, 0.001, 0.01, 0.01]))
    assert "| mismatch -20% | 4 | 2 | 2 | 1 of 2 |" in table


def test_main_job_holds_the_target_with_the_stiffness_goal(capsys):
    from apam_gym.__main__ import main

    main(["--steps", "200", "--frame", ""])
    out = capsys.readouterr().out
    final = float(out.split("final error ")[1].split(" mm")[0])
    assert final <= 1.0  # mm, the model inverse at steady state (measured 0.33 mm)


@pytest.mark.parametrize("config", ["apam_gym.yml", "robust.yml"])
def test_the_ppo_config_is_a_valid_zoo_config(tmp_path, config):
    """Every entry of configs/ppo/apam_gym.yml (and robust.yml) has the zoo's keys or PPO's own arguments
    (a misspelt one would reach PPO as an error only at training time), its callbacks
    build, and its env_kwargs are options the env accepts; a ``lin_`` schedule goes from
    its value to 0 as the zoo's does, anything else is refused; its vec_env_wrappers wrap
    the id's vec env (every truss id's: the pressure-rate layer; the bending device trains
    on its absolute actions)."""
    import inspect

    import yaml
    from stable_baselines3 import PPO

    from agents.ppo import CONFIG, ZOO_KEYS, config_callbacks, load_hyperparameters, wrap_vec_env
    from apam_gym.integrations.sb3 import PressureRateVecEnv, make_sb3_vec_env

    arguments = set(inspect.signature(PPO.__init__).parameters) - {"self", "env"}
    path = CONFIG.with_name(config)
    with open(path) as stream:
        ids = list(yaml.safe_load(stream))
    assert {"apam_gym/Single-v0", "apam_gym/Triangle-v0"} <= set(ids)
    for env_id in ids:
        entry = load_hyperparameters(env_id, path)
        assert set(entry) - ZOO_KEYS <= arguments, env_id
        config_callbacks(entry)  # builds, or raises
        inner = make_sb3_vec_env(env_id, num_envs=1, **entry.get("env_kwargs", {}))
        venv = wrap_vec_env(inner, entry.get("vec_env_wrapper"))
        if env_id == "apam_gym/Bender-v0":
            assert entry.get("vec_env_wrapper") is None and venv.reset().shape == (1, 24)
        else:
            assert isinstance(venv, PressureRateVecEnv), env_id
            integral = 0 if venv.layer.error_decay is None else 2  # the command, then the error integral
            assert venv.reset().shape == (1, inner.observation_space.shape[0] + inner.action_space.shape[0]
                                          + integral)
        venv.close()
    (tmp_path / "lin.yml").write_text("apam_gym/Single-v0: {learning_rate: lin_0.001, clip_range: 0.2}\n")
    schedule = load_hyperparameters("apam_gym/Single-v0", tmp_path / "lin.yml")["learning_rate"]
    assert (schedule(1.0), schedule(0.25), schedule(0.0)) == (0.001, 0.00025, 0.0)
    (tmp_path / "bad.yml").write_text("apam_gym/Single-v0: {learning_rate: exp_0.001}\n")
    with pytest.raises(ValueError, match="learning_rate must be a number or lin_"):
        load_hyperparameters("apam_gym/Single-v0", tmp_path / "bad.yml")
    with pytest.raises(ValueError, match="fully qualified"):
        config_callbacks({"callback": "EvalCallback"})


def test_training_script_runs_end_to_end(tmp_path):
    """agents/ppo.py trains 2,048 steps on the native vector env, with its evaluation and
    checkpoint callbacks and the config's vec_env_wrapper, writes the model, the
    normalisation statistics and the facts of the run, and the result loads as a policy
    for evaluate."""
    from agents.ppo import PPOPolicy, checkpoint_statistics, train

    facts = train("apam_gym/Single-v0", seed=1, timesteps=2048, out=tmp_path, eval_freq=1024)
    assert facts["timesteps"] == 2048 and facts["wall_seconds"] > 0
    # the config's pressure-rate layer, recorded for PPOPolicy (which must rebuild it: the
    # model's observation has the held command appended)
    assert list(facts["vec_env_wrapper"][0]) == ["apam_gym.integrations.sb3.PressureRateVecEnv"]
    for name in ("model.zip", "vecnormalize.pkl", "training.json"):
        assert (tmp_path / name).stat().st_size > 0
    checkpoints = sorted((tmp_path / "checkpoints").glob("ppo_*_steps.zip"))
    assert checkpoints
    statistics = checkpoint_statistics(checkpoints[-1])  # saved beside it, or an error
    result = evaluate(PPOPolicy(tmp_path), "apam_gym/Single-v0", seeds=[0])
    assert result.records[0].steps == 200
    # resumed from a checkpoint, training goes on with the statistics saved with it (fresh
    # ones would have counted only the resumed run's 1,024 steps and one reset)
    import pickle

    with open(statistics, "rb") as stream:
        counted = pickle.load(stream).obs_rms.count
    assert counted >= 1024
    resumed = train("apam_gym/Single-v0", seed=1, timesteps=1024, out=tmp_path / "resumed",
                    resume=checkpoints[-1], eval_freq=1024)
    assert resumed["timesteps"] == 1024
    with open(tmp_path / "resumed" / "vecnormalize.pkl", "rb") as stream:
        assert pickle.load(stream).obs_rms.count >= counted + 1024
    with pytest.raises(ValueError, match="checkpoint"):
        train("apam_gym/Single-v0", timesteps=64, out=tmp_path / "bad", resume=tmp_path / "model.zip")


SHIPPED = sorted(p for p in (Path(__file__).resolve().parents[1] / "agents" / "models").glob("*-v0*")
                 if (p / "model.zip").exists())


@pytest.mark.parametrize("directory", SHIPPED, ids=[p.name for p in SHIPPED])
def test_shipped_ppo_models_beat_the_zero_action(directory):
    """Each shipped PPO model loads with its statistics (and its command layer, where it
    was trained with one) and tracks the target better than the zero action on 5 seeded
    episodes (the zero action's RMSE is 72 to 87 mm in the comparison: the truss sags onto
    its limits). Each also meets the task on most of them (95 % to 100 % of the
    comparison's 20): a model that no longer does, or an env change that breaks it, fails
    here."""
    from agents.compare import ZeroAction
    from agents.ppo import PPOPolicy

    env_id = f"apam_gym/{directory.name.removesuffix('-robust')}"
    ppo = evaluate(PPOPolicy(directory), env_id, seeds=range(5))
    zero = evaluate(ZeroAction(gym.make(env_id)), env_id, seeds=range(5))
    assert ppo.summaries[0].tracking_rmse < 0.5 * zero.summaries[0].tracking_rmse
    assert sum(record.success for record in ppo.records) >= 3


def _leaves(state) -> list[np.ndarray]:
    """Copies of the arrays of a policy state (nested tuples of arrays, or None)."""
    if state is None:
        return []
    if isinstance(state, tuple):
        return [leaf for part in state for leaf in _leaves(part)]
    return [np.array(state)]


def _replay_through_training_stack(directory: Path, facts: dict) -> int:
    """Seven steps of ``PPOPolicy(directory)`` beside the training stack it was trained in
    (VecNormalize over the command layer, the model's own action; a recurrent model's LSTM
    state carried and restarted at each episode start), across the end of a 4-step
    episode: the commands must be the ones the stack applies, and the state handed in
    must not change. Returns, for a recurrent model, the steps after an episode's first
    where the model's action without its memory differs (0 otherwise)."""
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.ppo import PPOPolicy, wrap_vec_env
    from apam_gym.integrations.sb3 import make_sb3_vec_env

    policy = PPOPolicy(directory)
    layered = wrap_vec_env(make_sb3_vec_env(facts["env_id"], num_envs=1, max_episode_steps=4), facts["vec_env_wrapper"])
    stack = VecNormalize.load(str(directory / "vecnormalize.pkl"), layered)
    stack.training, stack.norm_reward = False, False
    stack.seed(5)
    normalised = stack.reset()
    inner = layered.venv.observation_space.shape[0]
    state, memory, start, ends, forgetful = None, None, True, 0, 0
    for _ in range(7):
        starts = np.array([start])
        action, memory = policy.model.predict(normalised, state=memory, episode_start=starts, deterministic=True)
        if policy.recurrent and not start:  # the same observation without the memory
            alone, _ = policy.model.predict(normalised, state=None, episode_start=starts, deterministic=True)
            forgetful += int(not np.allclose(alone, action, rtol=1e-6, atol=1e-6))
        raw = stack.get_original_obs()[0, :inner]
        handed = _leaves(state)
        command, state_out = policy.predict(raw, state=state, episode_start=starts)
        for part, copy in zip(_leaves(state), handed, strict=True):
            np.testing.assert_array_equal(part, copy)
        stack.step_async(action)
        applied = layered.commands[0].copy()
        normalised, _, done, _ = stack.step_wait()
        np.testing.assert_allclose(command, applied, rtol=1e-12, atol=1e-12)
        state, start = state_out, bool(done[0])
        ends += int(done[0])
    assert ends == 1
    return forgetful


@pytest.mark.parametrize("model", ["Triangle-v0", "Single-v0-robust"])
def test_ppo_policy_applies_the_models_command_layer(model):
    """``PPOPolicy`` on a model trained inside ``PressureRateVecEnv`` commands what the
    training stack (VecNormalize over the layer, the model's action) applies, step by
    step on the same observations and across an episode's end (the command, and the
    error integral of a layer with one, restart at ``episode_start``); the state handed in
    is not changed. The shipped Triangle model, and the robust single with an error integral."""
    import json

    from agents.ppo import MODELS, PPOPolicy

    directory = MODELS / model
    policy = PPOPolicy(directory)
    assert policy.layer is not None and (policy.layer.error_decay is None) == (model == "Triangle-v0")
    assert _replay_through_training_stack(directory, json.loads((directory / "training.json").read_text())) == 0


def test_ppo_policy_carries_a_recurrent_models_memory(tmp_path):
    """A recurrent model (configs/ppo/robust_lstm.yml: sb3-contrib's RecurrentPPO, trained
    here for 2,048 steps) through ``PPOPolicy`` commands what the training stack applies
    when the model's LSTM state is carried from step to step and restarted at
    ``episode_start``, across an episode's end, and leaves the state handed in unchanged.
    Fails if PPOPolicy drops the memory: the model's action without it differs on most
    steps (counted on the same observations)."""
    from agents.ppo import PPOPolicy, train

    config = Path(__file__).resolve().parents[1] / "configs" / "ppo" / "robust_lstm.yml"
    facts = train("apam_gym/Triangle-v0", seed=0, timesteps=2048, out=tmp_path, eval_freq=4096, config=config)
    assert facts["algorithm"] == "RecurrentPPO"
    assert PPOPolicy(tmp_path).recurrent
    assert _replay_through_training_stack(tmp_path, facts) >= 4


@pytest.mark.slow
def test_bender_inverse_controller_holds_the_tip_in_95_percent_of_nominal_episodes():
    """The issue's figure for apam_gym/Bender-v0: the model-based inverse controller ends
    within 2 mm of the target in >= 95 % of seeded nominal episodes of the default task
    (random reachable targets, random tip loads up to 0.05 N held 1 s, gravity): here all
    of 10 (90 s; ``python -m agents.compare --env apam_gym/Bender-v0`` runs 20, seeds 0
    to 19, and met 20; seeds 100 to 119 met 20 with final errors 0.001 to 0.3 mm), without
    a numerical failure."""
    from agents.bender_inverse import BenderInverseController

    controller = BenderInverseController(gym.make("apam_gym/Bender-v0"))
    result = evaluate(controller, "apam_gym/Bender-v0", seeds=range(100, 110))
    assert all(record.failure is None for record in result.records)
    within = [record.final_error <= 2e-3 for record in result.records]
    assert all(within), [round(1e3 * record.final_error, 3) for record in result.records]
    assert all(record.success == ok for record, ok in zip(result.records, within, strict=True))


def test_bender_inverse_controller_uses_only_the_model_and_the_observation():
    """Its commands for a target and a load are the ones whose settled tip (the model's
    statics, recomputed here) lies on the target, to 0.01 mm, and it reads nothing of the
    simulator: a fresh controller on a fresh env gives the same action for the same
    observation."""
    from agents.bender_inverse import BenderInverseController

    env = gym.make("apam_gym/Bender-v0")
    observation, info = env.reset(seed=104)
    controller = BenderInverseController(env)
    action, _ = controller.predict(observation)
    other, _ = BenderInverseController(gym.make("apam_gym/Bender-v0")).predict(observation)
    np.testing.assert_array_equal(action, other)
    commands = controller.commands_for(info["target"], info["load"])
    tip = env.unwrapped.config.new_task().settled_tip(commands, info["load"])
    assert np.hypot(*(tip[:2] - info["target"])) < 1e-5


def test_a_settled_apex_gives_away_its_robots_geometry_and_mass():
    """The estimate (agents/robot_estimate.py) from a settled state of a drawn triangle:
    its geometry factor and apex mass, from the observation alone, within 1e-5 (measured
    1e-8 and 1e-7 relative: the balance it solves is the simulator's statics); a scene
    whose apex is not its only free node is refused."""
    from agents.robot_estimate import balance_residual, estimate_rows

    (row,) = estimate_rows("apam_gym/Triangle-v0", [3])
    assert abs(row["robot"]["geometry"] - 1) > 0.01  # (a robot off the nominal one)
    assert row["geometry"] == pytest.approx(row["robot"]["geometry"], abs=1e-5)
    assert row["apex_mass"] == pytest.approx(row["robot"]["apex_mass"], rel=1e-5)
    assert row["residual"] < 1e-6 and row["speed"] < 1e-5
    with pytest.raises(ValueError, match="only free node"):
        balance_residual(gym.make("apam_gym/Tower-v0").unwrapped.model, np.zeros(2), np.zeros((5, 2)), np.zeros(2),
                         1.0, 0.2)


def test_pick_checkpoint_scores_every_checkpoint_as_evaluate_does(tmp_path):
    """A run of two checkpoints (the shipped robust triangle's files, saved as agents.ppo
    saves them) and a final model: a row each, the success rates evaluate gives."""
    import shutil

    from agents.pick_checkpoint import checkpoint_rows
    from agents.ppo import MODELS, PPOPolicy

    shipped = MODELS / "Triangle-v0-robust"
    (tmp_path / "checkpoints").mkdir()
    for steps in (100, 200):
        shutil.copy(shipped / "model.zip", tmp_path / "checkpoints" / f"ppo_{steps}_steps.zip")
        shutil.copy(shipped / "vecnormalize.pkl", tmp_path / "checkpoints" / f"ppo_vecnormalize_{steps}_steps.pkl")
    for name in ("model.zip", "vecnormalize.pkl", "training.json"):
        shutil.copy(shipped / name, tmp_path / name)
    rows = checkpoint_rows(tmp_path, "apam_gym/Triangle-v0", [101], ["nominal", "mismatch -20%"], first=150)
    expected = [s.success_rate for s in evaluate(PPOPolicy(shipped), "apam_gym/Triangle-v0", [101],
                                                 ["nominal", "mismatch -20%"]).summaries]
    assert rows == [("200", expected), ("final", expected)]


def test_pick_checkpoint_command_scores_a_shipped_model_on_the_conditions_named(capsys):
    """``--conditions`` picks the columns (a shipped model's directory: its one row, the
    rates evaluate gives); a name evaluate does not know is refused, naming the known ones."""
    from agents.pick_checkpoint import main
    from agents.ppo import MODELS, PPOPolicy

    shipped = MODELS / "Triangle-v0-robust"
    main([str(shipped), "--env", "apam_gym/Triangle-v0", "--first-seed", "101", "--episodes", "2",
          "--conditions", "mismatch -20%,nominal"])
    header, _, row = capsys.readouterr().out.strip().splitlines()
    expected = [100 * s.success_rate for s in evaluate(PPOPolicy(shipped), "apam_gym/Triangle-v0", [101, 102],
                                                       ["mismatch -20%", "nominal"]).summaries]
    assert header == "| checkpoint (steps) | mismatch -20% | nominal | worst |"
    assert row == f"| final | {expected[0]:.3g} % | {expected[1]:.3g} % | {min(expected):.3g} % |"
    with pytest.raises(SystemExit):
        main([str(shipped), "--env", "apam_gym/Triangle-v0", "--conditions", "mismatch -30%"])
    assert "mismatch -30%" in capsys.readouterr().err
