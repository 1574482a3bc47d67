"""The scenes and the start states the batched-world tests share (tests/sim/, tests/envs/test_vector_env.py)."""

from __future__ import annotations

import numpy as np

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.envs.apam_env import ApamEnv, start_pressures

SCENES = ("single", "triangle", "tripod", "tower")
IDS = tuple(f"apam_gym/{name}-v0" for name in ("Single", "Triangle", "Tripod", "Tower"))


def start_state(env: ApamEnv, count: int):
    positions = np.array([node.position for node in env.scene.nodes])
    return (np.repeat(positions[None], count, axis=0), np.zeros((count, *positions.shape)),
            np.repeat(start_pressures(env.pneumatics)[None], count, axis=0))
