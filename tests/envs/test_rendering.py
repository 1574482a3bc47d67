"""The env's render modes: rgb_array frames, human rendering headless, no render mode,
and the renderer and pygame imported only for a render mode."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

from tests.envs.support import IDS, run_python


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
    flags = json.loads(run_python(code, tmp_path).strip().splitlines()[-1])
    assert flags == {"without": [False, False], "with": [True, True]}
