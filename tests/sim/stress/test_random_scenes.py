"""Random valid scenes (hypothesis): no numerical failure under ``run_episode``'s checks
(harness.py)."""

from __future__ import annotations

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.envs.apam_env import ApamEnv
from apam_gym.model.actuator import VACUUM_PA
from apam_gym.model.pneumatics import MATERIALS
from apam_gym.scene import scene_from_dict
from tests.sim.stress.harness import bang_bang, run_episode


@st.composite
def actuator_specs(draw) -> dict:
    """An ActuatorSpec mapping anywhere in the schema's ranges (valid by construction)."""
    radius = draw(st.floats(0.005, 0.1))
    membrane_length = radius * draw(st.floats(0.05, 0.999))  # < 2 R
    min_cell_length = 2 * membrane_length / math.pi * draw(st.floats(0.02, 0.98))
    spec = {
        "radius": radius,
        "membrane_length": membrane_length,
        "cells": draw(st.integers(1, 6)),
        "min_cell_length": min_cell_length,
        "material": draw(st.sampled_from(sorted(MATERIALS))),
        "tau_inner": draw(st.one_of(st.just(0.0), st.floats(0.0, 10.0))),
        "tau_outer": draw(st.one_of(st.just(0.0), st.floats(0.0, 10.0))),
        "damping": draw(st.one_of(st.just(0.0), st.floats(0.0, 100.0))),
    }
    if draw(st.booleans()):
        spec["inner_min"] = draw(st.floats(VACUUM_PA, -1e3))
    return spec


@st.composite
def triangle_scenes(draw) -> dict:
    """A triangle-like scene: two grounded base nodes and an apex on two APAMs, the
    positions built from member lengths drawn inside each member's limits."""
    specs = [draw(actuator_specs()), draw(actuator_specs())]
    lengths = []
    for spec in specs:
        low = spec["cells"] * spec["min_cell_length"]
        high = spec["cells"] * spec["membrane_length"]
        lengths.append(low + (high - low) * draw(st.floats(0.01, 0.99)))
    a, b = lengths
    # Base width strictly inside the triangle inequality |a - b| < w < a + b.
    width = abs(a - b) + (a + b - abs(a - b)) * draw(st.floats(0.02, 0.98))
    x = (a * a - b * b + width * width) / (2 * width)  # apex abscissa from the left node
    y = math.sqrt(max(a * a - x * x, 0.0)) * draw(st.sampled_from([1.0, -1.0]))
    gravity = draw(st.sampled_from([None, (0.0, -9.81), (0.0, 9.81), (3.0, -9.0)]))
    ground = {"ground": 0.0} if y > 0 and draw(st.booleans()) else {}
    return {
        "name": "random",
        "apex": "apex",
        "nodes": [
            {"name": "left", "position": [0.0, 0.0], "fixed": True},
            {"name": "right", "position": [width, 0.0], "fixed": True},
            {"name": "apex", "position": [x, y], "mass": draw(st.floats(1e-3, 1.0))},
        ],
        "apams": [{"nodes": ["left", "apex"], **specs[0]}, {"nodes": ["right", "apex"], **specs[1]}],
        "gravity": None if gravity is None else list(gravity),
        "time_step": draw(st.sampled_from([0.005, 0.02, 0.05])),
        **ground,
    }


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow],
          derandomize=True, database=None)
@given(data=triangle_scenes(), seed=st.integers(0, 2**16))
def test_random_scenes(data, seed):
    """Random valid scenes over the schema's ranges, 50 bang-bang steps each, without a
    numerical failure: members microns to decimetres long, 1 g to 1 kg nodes, 0 to 100
    N s/m of damping. (Before the world projected members back onto their limits, 9 of
    these 25 ended in "a length limit's joint gave way", 4 of them at step 0 or 1.)"""
    scene = scene_from_dict(data)
    env = ApamEnv(scene=scene)
    run_episode(env, 50, bang_bang(env, seed=seed), seed=seed, energy=False)
