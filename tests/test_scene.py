"""Scene schema and YAML loading (apam_gym/scene.py): shipped scenes, round trip,
overrides through ``gym.make`` and clear errors for bad scene files."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pymunk
import pytest
import yaml

import apam_gym  # noqa: F401  (registers the environments)
from apam_gym.scene import Scene, available_scenes, load_scene, scene_from_dict, scene_to_dict

REPO = Path(__file__).resolve().parents[1]
SHIPPED = ("single", "tower", "triangle", "tripod")


def _triangle_dict() -> dict:
    """A valid scene mapping (the shipped triangle), to break one key at a time."""
    with open(REPO / "apam_gym" / "scenes" / "triangle.yaml", encoding="utf-8") as stream:
        return yaml.safe_load(stream)


def _write(tmp_path: Path, data: dict, name: str = "scene.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


# -- shipped scenes ----------------------------------------------------------------------


def test_the_four_scenes_are_shipped_and_linked_from_configs():
    assert set(SHIPPED) <= set(available_scenes())
    link = REPO / "configs" / "scenes"
    assert link.is_symlink()
    assert link.resolve() == (REPO / "apam_gym" / "scenes").resolve()


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_scene_loads_and_is_consistent(name):
    scene = load_scene(name)
    assert isinstance(scene, Scene)
    assert scene.name == name
    assert not scene.nodes[scene.apex].fixed
    assert scene.nodes[scene.apex].mass == pytest.approx(0.2)  # the paper's 200 g
    assert scene.gravity == (0.0, -9.81)
    for member in scene.apams:
        a, b = member.nodes
        length = math.dist(scene.nodes[a].position, scene.nodes[b].position)
        spec = member.actuator
        assert spec.min_length <= length <= spec.max_length
        # the paper's geometry: R = 2.54 cm, L0 = 3.81 cm
        assert (spec.radius, spec.membrane_length) == (0.0254, 0.0381)
    # loading by path gives the same scene as loading by name
    assert load_scene(REPO / "apam_gym" / "scenes" / f"{name}.yaml") == scene


@pytest.mark.parametrize("name", SHIPPED)
def test_scene_to_dict_round_trips_to_an_equal_scene(name, tmp_path):
    scene = load_scene(name)
    assert scene_from_dict(scene_to_dict(scene)) == scene
    # ... also through a YAML file
    assert load_scene(_write(tmp_path, scene_to_dict(scene))) == scene


def test_actuator_defaults_apply_unless_a_member_overrides_them(tmp_path):
    data = _triangle_dict()
    data["actuator"] = {"cells": 3, "damping": 2.5}
    data["apams"][1]["damping"] = 0.5
    scene = load_scene(_write(tmp_path, data))
    assert [m.actuator.cells for m in scene.apams] == [3, 3]
    assert [m.actuator.damping for m in scene.apams] == [2.5, 0.5]


# -- overrides via gym.make --------------------------------------------------------------


def test_make_overrides_reach_the_scene_and_the_world():
    env = gym.make("apam_gym/Triangle-v0", apex_mass=0.5, damping=3.0, cells=5, time_step=0.01)
    scene = env.unwrapped.scene
    assert scene.nodes[scene.apex].mass == 0.5
    assert env.unwrapped.world.masses[scene.apex] == 0.5
    assert all(m.actuator.damping == 3.0 and m.actuator.cells == 5 for m in scene.apams)
    assert scene.time_step == 0.01
    # the engine integrates the damping itself (pymunk's spring damping is not used): it
    # applies the member forces as body forces, with no spring, on both integrators
    for integrator in ("batch", "adaptive"):
        world = gym.make("apam_gym/Triangle-v0", damping=3.0, integrator=integrator).unwrapped.world
        assert list(world.damping) == [3.0, 3.0]
        assert not [c for c in world.space.constraints if hasattr(c, "damping")]
    assert all(a.cells == 5 for a in env.unwrapped.model.apams)
    # the registered scene itself is untouched
    assert load_scene("triangle").nodes[2].mass == 0.2


def test_gravity_none_removes_the_gravity_term():
    env = gym.make("apam_gym/Single-v0", gravity=None)
    world = env.unwrapped.world
    assert env.unwrapped.scene.gravity is None
    assert tuple(world.space.gravity) == (0.0, 0.0)
    np.testing.assert_array_equal(world.gravity_forces(), 0.0)


@pytest.mark.parametrize("name", ["Single", "Triangle", "Tripod", "Tower"])
def test_observation_size_follows_the_task(name):
    n = {"Single": 1, "Triangle": 2, "Tripod": 3, "Tower": 5}[name]
    for kwargs, extra, has_goal in (
        ({"load": "none", "stiffness_goal": "none"}, 0, False),
        ({"load": "constant", "stiffness_goal": "none"}, 2, False),
        ({"load": "none", "stiffness_goal": "constant"}, 2, True),
        ({"load": "random", "stiffness_goal": "random"}, 4, True),
        ({}, 4, True),  # the default task: random loads and a random goal
    ):
        env = gym.make(f"apam_gym/{name}-v0", **kwargs)
        assert env.observation_space.shape == (6 + 3 * n + extra,)
        assert env.action_space.shape == (2 * n,)
        observation, info = env.reset(seed=0)
        assert observation.shape == (6 + 3 * n + extra,)
        assert ("stiffness_goal" in info) == has_goal
        if kwargs.get("stiffness_goal") == "constant":
            assert info["stiffness_goal"] == 300.0


def test_grounded_scenes_stand_on_a_ground_and_single_has_none():
    """Triangle, Tripod and Tower declare a ground through their grounded nodes; the world
    builds it (a ground joint under every free node: a SlideJoint from a static anchor
    GROUND_ANCHOR_DEPTH under it, with no greatest length) and nothing for Single."""
    from apam_gym.sim.joint_table import GROUND_ANCHOR_DEPTH
    from apam_gym.sim.single_truss import BatchedWorld

    def ground_joints(world: BatchedWorld) -> list:
        return [c for c in world.space.constraints if isinstance(c, pymunk.SlideJoint)
                and c.a is world.space.static_body and c.max == math.inf and c.min == GROUND_ANCHOR_DEPTH]

    for name in ("triangle", "tripod", "tower"):
        scene = load_scene(name)
        assert scene.ground == 0.0
        assert all(node.position[1] == scene.ground for node in scene.nodes if node.fixed)
        world = BatchedWorld(scene)
        joints = ground_joints(world)
        assert sorted(id(joint.b) for joint in joints) == sorted(id(body) for body in world.space.bodies)
        assert len(joints) == len(scene.free_nodes) and not world.space.shapes
    scene = load_scene("single")
    assert scene.ground is None
    assert not ground_joints(BatchedWorld(scene))


# -- bad scene files ---------------------------------------------------------------------


def _broken(change) -> dict:
    data = copy.deepcopy(_triangle_dict())
    change(data)
    return data


BAD_SCENES = {
    "negative mass": (lambda d: d["nodes"][2].update(mass=-0.2), r"nodes\[2\]\.mass"),
    "zero mass on a free node": (lambda d: d["nodes"][2].update(mass=0.0), r"nodes\[2\]\.mass"),
    "unknown scene key": (lambda d: d.update(colour="red"), r"colour"),
    "unknown node key": (lambda d: d["nodes"][0].update(colour="red"), r"colour.*nodes\[0\]"),
    "unknown actuator key": (lambda d: d["apams"][0].update(stiffness=3), r"stiffness.*apams\[0\]"),
    "missing apex": (lambda d: d.pop("apex"), r"missing.*apex"),
    "missing node position": (lambda d: d["nodes"][1].pop("position"), r"missing.*position"),
    "missing member nodes": (lambda d: d["apams"][0].pop("nodes"), r"missing.*nodes"),
    "membrane longer than the diameter": (
        lambda d: d["apams"][0].update(membrane_length=0.06), r"membrane_length"),
    "member length beyond its limits": (
        lambda d: d["nodes"][2].update(position=[0.0, 0.5]), r"apams\[0\] length"),
    "member shorter than the disk stack": (
        lambda d: d["nodes"][2].update(position=[-0.05, 0.0]), r"apams\[0\] length"),
    "unknown node in a member": (lambda d: d["apams"][1].update(nodes=["left", "nowhere"]),
                                 r"apams\[1\]\.nodes"),
    "duplicate node name": (lambda d: d["nodes"][1].update(name="left"), r"nodes\[1\]\.name"),
    "fixed apex": (lambda d: d.update(apex="left"), r"apex"),
    "unknown material": (lambda d: d["apams"][0].update(material="steel"), r"material 'steel'"),
    "non-numeric mass": (lambda d: d["nodes"][2].update(mass="heavy"), r"nodes\[2\]\.mass"),
    "negative damping": (lambda d: d["apams"][0].update(damping=-1.0), r"damping"),
    "bad gravity": (lambda d: d.update(gravity=[0.0]), r"gravity"),
    "ground above a node": (lambda d: d.update(ground=0.05), r"ground.*\['left', 'right'\]"),
    "non-numeric ground": (lambda d: d.update(ground="table"), r"ground"),
    "stiffness goals out of order": (lambda d: d.update(stiffness_goals=[300.0, 100.0]),
                                     r"stiffness_goals.*1 <= low <= high <= 1e9"),
}


@pytest.mark.parametrize("case", sorted(BAD_SCENES))
def test_bad_scene_yaml_raises_value_error_naming_the_key(case, tmp_path):
    change, pattern = BAD_SCENES[case]
    path = _write(tmp_path, _broken(change))
    with pytest.raises(ValueError, match=pattern):
        load_scene(path)
    # the same error when the scene file is handed to gym.make
    with pytest.raises(ValueError, match=pattern):
        gym.make("apam_gym/Triangle-v0", scene=str(path))


def test_unknown_scene_name_lists_the_shipped_scenes():
    with pytest.raises(ValueError, match=r"scene must be one of .*triangle"):
        load_scene("pentagon")
    with pytest.raises(ValueError, match=r"scene"):
        gym.make("apam_gym/Triangle-v0", scene="pentagon")


def test_a_valid_custom_yaml_scene_runs_through_make(tmp_path):
    data = _triangle_dict()
    data["name"] = "wide"
    data["nodes"][0]["position"] = [-0.07, 0.0]
    data["nodes"][1]["position"] = [0.07, 0.0]
    env = gym.make("apam_gym/Triangle-v0", scene=str(_write(tmp_path, data)))
    assert env.unwrapped.scene.name == "wide"
    env.reset(seed=0)
    observation, _, _, truncated, _ = env.step(env.action_space.sample())
    assert np.all(np.isfinite(observation)) and not truncated


# -- the bending device's scene ----------------------------------------------------------


def _bender_dict() -> dict:
    with open(REPO / "apam_gym" / "scenes" / "bender.yaml", encoding="utf-8") as stream:
        return yaml.safe_load(stream)


def test_the_bender_scene_is_the_papers_device_with_a_10_g_tip():
    from apam_gym.scene import BendingDevice, load_device

    device = load_device("bender")
    # the paper's APAM geometry, six cells clamped upright under gravity; every other field
    # the schema's default (the file states them so a reader can change them)
    assert (device.radius, device.membrane_length, device.cells) == (0.0254, 0.0381, 6)
    assert device.tip_mass == 0.01 and device.base == (0.0, 0.0) and device.base_angle == 0.0
    assert device == BendingDevice(tip_mass=0.01, description=device.description)
    assert available_scenes("bending_device") == ("bender",)
    assert "bender" not in available_scenes() and set(SHIPPED) == set(available_scenes("truss"))


def test_a_device_scene_round_trips_and_runs_through_make(tmp_path):
    from apam_gym.scene import device_from_dict, device_to_dict, load_device

    data = _bender_dict()
    data.update(name="short", cells=4, base_angle=0.3, gravity=None)
    path = _write(tmp_path, data)
    device = load_device(path)
    assert (device.name, device.cells, device.base_angle, device.gravity) == ("short", 4, 0.3, None)
    assert device_from_dict(device_to_dict(device)) == device
    env = gym.make("apam_gym/Bender-v0", scene=str(path), tip_mass=0.02)
    device = env.unwrapped.config.device
    # the file's fields, a kwarg over them, the pneumatics' limits
    assert (device.cells, device.base_angle, device.tip_mass) == (4, 0.3, 0.02)
    assert device.inner_max == env.unwrapped.config.pneumatics.upper[0, 0]
    observation, _ = env.reset(seed=0)
    assert observation.shape == env.observation_space.shape == (7 + 3 + 2 * 4 + 2,)


BAD_DEVICES = {
    "unknown key": ({"colour": "red"}, r"unknown key\(s\) \['colour'\] in scene"),
    "pressure limit": ({"inner_max": 1e4}, r"unknown key\(s\) \['inner_max'\]"),
    "cells": ({"cells": 0}, r"cells must be an integer in \[1, 64\]"),
    "tip mass": ({"tip_mass": -0.01}, r"tip_mass must be a finite number >= 0"),
    "base": ({"base": [0.0]}, r"base must be a pair of finite numbers"),
    "kind": ({"kind": "arm"}, r"kind must be one of \['truss', 'bending_device'\]"),
    "radius": ({"radius": -1.0}, r"radius"),
    "solver iterations": ({"solver_iterations": 0}, r"solver_iterations must be an integer in \[1, 1000\]"),
}


@pytest.mark.parametrize("case", sorted(BAD_DEVICES))
def test_bad_device_yaml_names_the_field(case, tmp_path):
    from apam_gym.scene import load_device

    change, pattern = BAD_DEVICES[case]
    path = _write(tmp_path, {**_bender_dict(), **change})
    with pytest.raises(ValueError, match=pattern):
        load_device(path)
    with pytest.raises(ValueError, match=pattern):
        gym.make("apam_gym/Bender-v0", scene=str(path))


def test_a_truss_and_a_device_refuse_each_others_scene():
    from apam_gym.scene import load_device

    with pytest.raises(ValueError, match=r"'bender' is a bending device, not a truss"):
        load_scene("bender")
    with pytest.raises(ValueError, match=r"'bender' is a bending device"):
        gym.make("apam_gym/Triangle-v0", scene="bender")
    with pytest.raises(ValueError, match=r"'triangle' is a truss, not a bending device"):
        load_device("triangle")
    with pytest.raises(ValueError, match=r"'triangle' is a truss"):
        gym.make("apam_gym/Bender-v0", scene="triangle")
