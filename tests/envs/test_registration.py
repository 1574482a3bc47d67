"""The registered ids: one table, the full task by default, no double registration, the
``module:`` form in a fresh interpreter, and the documented defaults (the docstrings'
tables of TaskConfig, ActuatorSpec and ApamEnv) equal to the code."""

from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
import math
import re
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import apam_gym
from apam_gym.envs.apam_env import ApamEnv
from apam_gym.scene import ActuatorSpec, Scene, load_scene
from apam_gym.task.randomization import Randomization
from apam_gym.task.tracking import TaskConfig
from tests.envs.support import APAMS, GOAL_RANGES, IDS, NAMES, START_PRESSURE, documented_action, run_python

# The documented default task of every id (README's table of ids, ApamEnv's Arguments):
# random loads up to 3 N and a random stiffness goal in the id's range (N/m). Written out
# here, not read from the registry.
LOAD_RANDOM_MAX = 3.0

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
        fields = {f.name: f.default if f.default is not dataclasses.MISSING else f.default_factory()
                  for f in dataclasses.fields(cls)}
        assert set(documented) == set(fields), cls
        if "randomization" in documented:  # (a mapping of Randomization's fields)
            documented["randomization"] = Randomization.of(documented["randomization"])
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
    action = documented_action(np.tile(START_PRESSURE, (n, 1))).astype(np.float32)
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
    assert run_python(code, tmp_path).split() == ["apam_gym/Triangle-v0", "(16,)"]
