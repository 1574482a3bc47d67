"""Stress tests of the simulation: extreme pressures, masses, time constants, loads,
singular configurations and random scenes (DESIGN.md section 5).

Every case runs episodes through ``assert_sane``, which checks after every ``reset`` and
``step`` that

* no NaN or inf appears anywhere in the observation (flat array or Dict) or in ``info``
  (recursively, including ``reward_terms``), and the reward is finite;
* every APAM length lies within its hard limits ``[cells * min_cell_length, cells * L0]``
  up to ``LENGTH_TOLERANCE`` (pymunk joints are soft);
* every chamber pressure lies within its chamber's limits;
* the kinetic energy stays below an independent bound on the work the pressures, the
  apex load and gravity can do (``energy_bound``);

and no exception escapes. A numerical failure (truncation with ``info["numerical_failure"]``
and a ``failure_reason``) is accepted only in the cases that say so; it is a failure for
ordinary actions on the shipped scenes.

Run with ``-s`` to see the worst length overshoot, the worst kinetic-energy ratio and the
largest substep count met over the run (printed when the module finishes).
"""

from __future__ import annotations

import math
import numbers
import os
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache, lru_cache
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.actuator import VACUUM_PA, Apam
from apam_gym.env import ApamEnv
from apam_gym.pneumatics import MATERIALS
from apam_gym.scene import Scene, scene_from_dict
from apam_gym.world import TAUT_MARGIN

IDS = ("Single", "Triangle", "Tripod", "Tower")

# Relative tolerance on the hard length limits: a length must lie within
# [min_length * (1 - tol), max_length * (1 + tol)]. pymunk's SlideJoint is a soft,
# velocity-level constraint: it acts only once the limit is already violated and then
# removes the error at the joint's error_bias rate, so under a sustained force a joint
# settles a little past its limit: 1.4 % past the maximum was seen under a large
# tension, and up to 1.7 % here under a 500 N apex load (test_extreme_loads, the largest
# steady joint force in this file). 2 % of the limit allows for that (0.4 mm on a 20 mm
# disk stack, 3 mm on a 152 mm taut membrane; the world's own substep rule aims at
# 0.05 mm per substep); more is a member passing through its disk stack or stretching
# its membrane at an impact the substeps did not resolve, not joint softness.
LENGTH_TOLERANCE = 0.02
# Pressures come from an exact, clipped first-order response: they must lie within
# the chamber limits up to rounding.
PRESSURE_TOLERANCE = 1e-9  # relative to the chamber's range

REQUIRED_INFO = ("apex_position", "target", "apex_error", "apex_stiffness", "pressures",
                 "lengths", "tensions", "load", "substeps", "reward_terms",
                 "numerical_failure")


# -- statistics reported at the end of the module ------------------------------------------

@dataclass
class _Worst:
    value: float = -math.inf
    where: str = ""

    def update(self, value: float) -> None:
        if value > self.value:
            self.value = float(value)
            self.where = os.environ.get("PYTEST_CURRENT_TEST", "?").split(" ")[0]


STATS = {
    "overshoot above max_length (relative)": _Worst(),
    "undershoot below min_length (relative)": _Worst(),
    "kinetic energy / bound": _Worst(),
    "substeps": _Worst(),
}


@pytest.fixture(scope="module", autouse=True)
def _report_stats(request):
    yield
    capture = request.config.pluginmanager.getplugin("capturemanager")
    with capture.global_and_fixture_disabled():
        print("\nstress statistics:")
        for name, worst in STATS.items():
            print(f"  worst {name}: {worst.value:.6g}  ({worst.where})")


# -- the energy bound ----------------------------------------------------------------------

def _pressure_vertices(lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Points of the pressure box where |T| can be largest, as (k, 2) [p_in, p_out].

    At a fixed length T = -p_in A + min(p_in - p_out, 0) V'(L) is linear in the pressures
    on each side of the line p_in = p_out, so |T| over the box [inner_min, inner_max] x
    [0, outer_max] is largest at a vertex of one of the two pieces: a corner of the box,
    or an end of the segment of the box on that line.
    """
    (in_lo, out_lo), (in_hi, out_hi) = lower, upper
    points = [(in_lo, out_lo), (in_lo, out_hi), (in_hi, out_lo), (in_hi, out_hi)]
    start, stop = max(in_lo, out_lo), min(in_hi, out_hi)
    if start <= stop:
        points += [(start, start), (stop, stop)]
    return np.array(points, dtype=float)


def _member_max_tension(apam: Apam, min_length: float, max_length: float,
                        lower: np.ndarray, upper: np.ndarray, taut_margin: float) -> float:
    """Largest |T| (N) the simulation can apply to a member anywhere in its stroke.

    Computed from the exact model (``Apam.tension``), not the simulation's table. Below
    ``taut_length`` the simulation applies the model; above it the model's tangent line
    at ``taut_length`` (smaller in magnitude than the diverging model). For fixed
    pressures T is monotonic in L (V' falls monotonically), so the largest |T| lies at an
    end of the stroke; a grid is evaluated anyway, which costs nothing and does not rely
    on that. The stroke is widened by LENGTH_TOLERANCE, the lengths ``assert_sane`` admits.
    """
    taut = apam.cells * apam.membrane_length * (1 - taut_margin)
    vertices = _pressure_vertices(lower, upper)
    p_in, p_out = vertices[:, 0:1], vertices[:, 1:2]
    grid = np.linspace(min_length * (1 - LENGTH_TOLERANCE), taut, 513)[None, :]
    below = np.abs(apam.tension(grid, p_in, p_out))
    # The linear extension, at its far end (|T| of a line is largest at an end).
    far = max_length * (1 + LENGTH_TOLERANCE)
    t_taut = apam.tension(np.full(len(vertices), taut), vertices[:, 0], vertices[:, 1])
    k_taut = apam.stiffness(np.full(len(vertices), taut), vertices[:, 0], vertices[:, 1])
    above = np.abs(t_taut + k_taut * (far - taut))
    return float(max(below.max(), above.max()))


@lru_cache(maxsize=256)
def _static_energy_bound(scene: Scene, taut_margin: float,
                         lower: bytes, upper: bytes) -> tuple[float, float, float]:
    """(member work, gravity work, excursion) bounds of a scene; see ``energy_bound``."""
    n = len(scene.apams)
    lower_arr = np.frombuffer(lower).reshape(n, 2)
    upper_arr = np.frombuffer(upper).reshape(n, 2)
    work = 0.0
    reach = 0.0
    for i, member in enumerate(scene.apams):
        spec = member.actuator
        t_max = _member_max_tension(spec.apam, spec.min_length, spec.max_length,
                                    lower_arr[i], upper_arr[i], taut_margin)
        stroke = spec.max_length * (1 + LENGTH_TOLERANCE) - spec.min_length * (1 - LENGTH_TOLERANCE)
        work += t_max * stroke
        reach += spec.max_length * (1 + LENGTH_TOLERANCE)
    for rigid in scene.rigid_members:
        a, b = rigid.nodes
        reach += math.dist(scene.nodes[a].position, scene.nodes[b].position)
    # Every free node hangs from a grounded node by a chain of members, so it stays within
    # `reach` of that node, and so did its start: no node moves farther than 2 * reach.
    excursion = 2 * reach
    weight = 0.0
    if scene.gravity is not None:
        weight = sum(node.mass for node in scene.nodes if not node.fixed) * math.hypot(*scene.gravity)
    return work, weight * excursion, excursion


def energy_bound(env, load_magnitude: float) -> float:
    """An upper bound (J) on the kinetic energy of a run started from rest.

    The nodes start at rest, and kinetic energy can only come from work done on them:

    * member i's force is at most ``T_max_i`` (``_member_max_tension``: the largest
      |tension| over the stroke at every pressure the chambers can hold), so one stroke
      releases at most ``T_max_i * (max_length_i - min_length_i)``;
    * the apex load (held constant in these cases, magnitude at most ``load_magnitude``)
      and gravity do at most ``|F| * d`` and ``sum(m) |g| * d``, with ``d`` the largest
      excursion of a node (twice the sum of the member lengths, see above);
    * the damping, the (inelastic) length limits and the guides remove energy or do no
      work.

    So the bound is the energy of one full stroke of every member at its largest force,
    plus the work of the loads over the largest excursion. A kinetic energy above it means
    the integrator is creating energy (an instability), since repeated pumping strokes are
    damped and end on inelastic limits.
    """
    env = env.unwrapped
    lower = np.ascontiguousarray(env.pneumatics.lower, dtype=float)
    upper = np.ascontiguousarray(env.pneumatics.upper, dtype=float)
    taut_margin = float(getattr(env.world, "taut_margin", TAUT_MARGIN))
    work, gravity, excursion = _static_energy_bound(env.scene, taut_margin,
                                                    lower.tobytes(), upper.tobytes())
    return work + gravity + load_magnitude * excursion


# Largest |load| seen so far per env (the energy bound uses it).
_LARGEST_LOAD: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


# -- the checker ---------------------------------------------------------------------------

def _non_finite(value, path: str = "") -> list[str]:
    """Paths of every non-finite float inside ``value`` (dicts, sequences, arrays)."""
    if isinstance(value, dict):
        return [p for k, v in value.items() for p in _non_finite(v, f"{path}[{k!r}]")]
    if isinstance(value, (list, tuple)):
        return [p for i, v in enumerate(value) for p in _non_finite(v, f"{path}[{i}]")]
    if isinstance(value, np.ndarray):
        if value.dtype == object:
            return [p for i, v in enumerate(value.ravel()) for p in _non_finite(v, f"{path}[{i}]")]
        if np.issubdtype(value.dtype, np.number) and not np.all(np.isfinite(value)):
            return [f"{path}={value!r}"]
        return []
    if isinstance(value, (bool, np.bool_, str, type(None))):
        return []
    if isinstance(value, numbers.Number):
        return [] if math.isfinite(float(value)) else [f"{path}={value!r}"]
    raise AssertionError(f"unexpected type {type(value).__name__} at {path}: {value!r}")


def assert_sane(env, obs, info, reward: float | None = None) -> None:
    """The checks every stress case makes after every reset and step (module docstring)."""
    env = env.unwrapped
    world = env.world
    bad = _non_finite(obs, "obs") + _non_finite(info, "info")
    assert not bad, f"non-finite values: {bad}"
    assert env.observation_space.contains(obs) or _shape_matches(env.observation_space, obs), (
        f"observation {obs!r} does not fit {env.observation_space}")
    if reward is not None:
        assert math.isfinite(reward), f"reward {reward!r}"
    missing = [key for key in REQUIRED_INFO if key not in info]
    assert not missing, f"info lacks {missing}"
    if info["numerical_failure"]:
        reason = info.get("failure_reason")
        assert isinstance(reason, str) and reason, f"failure without a reason: {reason!r}"
    assert isinstance(info["substeps"], int) and info["substeps"] >= 0
    if env.scene.substeps == 0:
        assert info["substeps"] <= env.scene.max_substeps, info["substeps"]
    STATS["substeps"].update(info["substeps"])

    lengths = np.asarray(info["lengths"])
    lo, hi = world.min_lengths, world.max_lengths
    STATS["overshoot above max_length (relative)"].update(np.max(lengths / hi - 1))
    STATS["undershoot below min_length (relative)"].update(np.max(1 - lengths / lo))
    inside = (lengths >= lo * (1 - LENGTH_TOLERANCE)) & (lengths <= hi * (1 + LENGTH_TOLERANCE))
    assert np.all(inside), (
        f"lengths {lengths} outside [{lo}, {hi}] +- {LENGTH_TOLERANCE:.0%}: relative "
        f"overshoot {np.max(lengths / hi - 1):.4g}, undershoot {np.max(1 - lengths / lo):.4g}")
    np.testing.assert_allclose(lengths, world.lengths(), rtol=1e-12, atol=1e-15)

    pressures = np.asarray(info["pressures"])
    span = env.pneumatics.upper - env.pneumatics.lower
    slack = PRESSURE_TOLERANCE * span
    assert pressures.shape == env.pneumatics.lower.shape
    assert np.all(pressures >= env.pneumatics.lower - slack), pressures
    assert np.all(pressures <= env.pneumatics.upper + slack), pressures

    load = float(np.hypot(*info["load"]))
    largest = max(_LARGEST_LOAD.get(env, 0.0), load)
    _LARGEST_LOAD[env] = largest
    kinetic = world.kinetic_energy()
    bound = energy_bound(env, largest)
    assert math.isfinite(kinetic) and kinetic >= 0
    STATS["kinetic energy / bound"].update(kinetic / bound)
    assert kinetic <= bound, f"kinetic energy {kinetic:.6g} J above the bound {bound:.6g} J"


def _shape_matches(space: gym.Space, obs) -> bool:
    """Shapes agree (contains() also fails on dtype, which is not what is checked here)."""
    if isinstance(space, gym.spaces.Dict):
        return set(space.spaces) == set(obs) and all(
            _shape_matches(space[k], obs[k]) for k in space.spaces)
    return np.shape(obs) == space.shape


# -- running episodes ----------------------------------------------------------------------

@dataclass
class Run:
    """What an episode did: per-step substeps, apex positions, lengths; the failure."""

    substeps: list[int] = field(default_factory=list)
    apex: list[np.ndarray] = field(default_factory=list)
    lengths: list[np.ndarray] = field(default_factory=list)
    stiffness: list[float] = field(default_factory=list)
    failure: str | None = None
    last_info: dict | None = None

    @property
    def max_substeps(self) -> int:
        return max(self.substeps, default=0)


Policy = Callable[[int], np.ndarray]


def run_episode(env, steps: int, policy: Policy, *, seed: int = 0,
                allow_failure: bool = False) -> Run:
    """Reset (seeded) and step ``steps`` times with ``policy(t)``, checking everything.

    ``env`` should be unwrapped (no TimeLimit) for runs longer than the registered limit.
    A numerical failure ends the run; unless ``allow_failure`` it fails the test.
    """
    _LARGEST_LOAD.pop(env.unwrapped, None)
    obs, info = env.reset(seed=seed)
    assert_sane(env, obs, info)
    run = Run()
    for t in range(steps):
        action = policy(t)
        obs, reward, terminated, truncated, info = env.step(action)
        try:
            assert_sane(env, obs, info, reward)
        except AssertionError as error:
            raise AssertionError(f"after step {t} (reset seed {seed}, action "
                                 f"{np.asarray(action).tolist()}): {error}") from None
        assert terminated is False
        run.substeps.append(info["substeps"])
        run.apex.append(info["apex_position"])
        run.lengths.append(info["lengths"])
        run.stiffness.append(info["apex_stiffness"])
        run.last_info = info
        if info["numerical_failure"]:
            assert truncated is True
            run.failure = f"step {t}: {info['failure_reason']}"
            assert allow_failure, f"numerical failure at {run.failure}"
            break
        assert truncated is False, f"truncated at step {t} without a numerical failure"
    return run


def make(env_id: str, **kwargs) -> ApamEnv:
    """The registered env, unwrapped (no TimeLimit, no checker), with overrides."""
    return gym.make(f"apam_gym/{env_id}-v0", **kwargs).unwrapped


def bang_bang(env, seed: int) -> Policy:
    """Actions drawn from {-1, +1}^(2 n) at random every step (seeded)."""
    rng = np.random.default_rng(seed)
    shape = env.action_space.shape
    return lambda t: rng.choice([-1.0, 1.0], size=shape)


def constant(action) -> Policy:
    action = np.asarray(action, dtype=float)
    return lambda t: action


def actions_for(env, p_in, p_out) -> np.ndarray:
    """The action commanding (p_in, p_out) (Pa) to every APAM."""
    n = env.unwrapped.pneumatics.n
    command = np.column_stack([np.broadcast_to(p_in, n), np.broadcast_to(p_out, n)])
    return env.unwrapped.pneumatics.action_from_command(command)


def write_scene(tmp_path: Path, name: str, nodes: list[dict], apams: list[dict],
                gravity=(0.0, -9.81), **extra) -> str:
    data = {"name": name, "apex": "apex", "nodes": nodes, "apams": apams,
            "gravity": None if gravity is None else list(gravity), **extra}
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return str(path)


# -- bang-bang on every id -----------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("env_id", IDS)
def test_bang_bang_10000_steps(env_id):
    """Random corners of the action box every step for 10,000 steps (200 s simulated)."""
    env = make(env_id)
    run = run_episode(env, 10_000, bang_bang(env, seed=1), seed=1)
    assert len(run.substeps) == 10_000


# -- pressures -----------------------------------------------------------------------------

def _inner_for_rest_length(apam: Apam, p_out: float, inner_max: float, fraction: float) -> float:
    """The p_in in (0, min(p_out, inner_max)) whose rest length is fraction * cells * L0.

    With 0 < p_in < p_out the rest length rises from L_crit (p_in = 0) to cells * L0
    (p_in -> p_out), so the largest p_out - p_in with the cells that near L0 is reached
    with p_out at its maximum and this p_in.
    """
    top = min(p_out, inner_max)
    target = fraction * apam.max_length
    return brentq(lambda p: apam.rest_length(p, p_out) - target, 0.0, top * (1 - 1e-12),
                  xtol=1e-9, rtol=1e-14)


@pytest.mark.parametrize(("env_id", "fraction", "material"),
                         [(env_id, 0.99, material) for env_id in IDS
                          for material in ("ldpe", "reinforced_nylon")]
                         + [(env_id, 0.999, "ldpe") for env_id in ("Single", "Triangle")])
def test_largest_pressure_difference_near_taut(env_id, fraction, material):
    """Pressures whose rest length is within 1 % (0.1 %) of cells * L0 with the largest
    p_out - p_in that allows it, held; then the inner chamber to vacuum with the outer at
    its maximum (the largest difference of all) from that stiff, nearly taut state."""
    env = make(env_id, material=material)
    limits = MATERIALS[material]
    apam = env.scene.apam_models[0]
    p_in = _inner_for_rest_length(apam, limits.outer_max, limits.inner_max, fraction)
    assert apam.rest_length(p_in, limits.outer_max) == pytest.approx(
        fraction * apam.max_length, rel=1e-9)
    near_taut = actions_for(env, p_in, limits.outer_max)
    widest = actions_for(env, VACUUM_PA, limits.outer_max)
    run = run_episode(env, 120, lambda t: near_taut if t < 80 else widest)
    # The case did what it says: the longest member reached the taut end.
    longest = max(np.max(lengths / env.world.max_lengths) for lengths in run.lengths[:80])
    assert longest > 0.95
    assert run.max_substeps > 1


@pytest.mark.parametrize("env_id", IDS)
def test_full_vacuum_collapse(env_id):
    """Full vacuum inside and 0 Pa outside: every member pulls toward its disk stack."""
    env = make(env_id, inner_min=VACUUM_PA)
    run = run_episode(env, 100, constant(-np.ones(env.action_space.shape)))
    assert np.allclose(run.last_info["pressures"], [[VACUUM_PA, 0.0]] * env.pneumatics.n,
                       rtol=1e-3)
    if env_id == "Single":  # nothing holds it up: it collapses onto the disk stack
        assert run.lengths[-1][0] == pytest.approx(env.world.min_lengths[0],
                                                   rel=LENGTH_TOLERANCE)


@pytest.mark.parametrize("period", [1, 5])
@pytest.mark.parametrize("env_id", IDS)
def test_inflated_beam_and_back(env_id, period):
    """p_in > p_out (an inflated beam pushing) and back to p_in < p_out, alternating."""
    env = make(env_id)
    n = env.pneumatics.n
    inflated = np.tile([1.0, -1.0], n)  # p_in = max, p_out = 0
    pulled = np.tile([-1.0, 1.0], n)  # p_in = vacuum, p_out = max
    run = run_episode(env, 80, lambda t: inflated if (t // period) % 2 == 0 else pulled)
    assert len(run.substeps) == 80


# -- masses, time constants, stiffness goals -----------------------------------------------

@cache
def _settled_substeps(env_id: str, apex_mass: float | None = None) -> int:
    """Fewest substeps per env step while holding the starting pressures for 1 s.

    Once the truss has settled the adaptive substeps follow the stiffness per mass alone
    (no motion to resolve): their minimum over the last steps is that floor.
    """
    env = make(env_id) if apex_mass is None else make(env_id, apex_mass=apex_mass)
    env.reset(seed=0)
    hold = env.pneumatics.action_from_command(env.world.pressures)
    run = run_episode(env, 50, constant(hold), seed=0)
    return min(run.substeps[-10:])


@pytest.mark.parametrize("apex_mass", [0.01, 0.001])
@pytest.mark.parametrize("env_id", IDS)
def test_light_nodes(env_id, apex_mass):
    """A 10 g and a 1 g apex: the adaptive substeps must rise (with the stiffness per
    mass) above the 200 g apex's; then bang-bang actions, where a run capped at
    max_substeps may fail numerically, but must then say so."""
    assert _settled_substeps(env_id, apex_mass) > _settled_substeps(env_id)
    env = make(env_id, apex_mass=apex_mass)
    run = run_episode(env, 60, bang_bang(env, seed=2), seed=2, allow_failure=True)
    assert run.max_substeps <= env.scene.max_substeps


@pytest.mark.parametrize("env_id", ["Single", "Triangle"])
def test_light_node_with_too_few_substeps(env_id):
    """A 1 g apex with max_substeps far below what stability needs: the run may fail,
    and must then report it, never returning NaN (the checks above)."""
    env = make(env_id, apex_mass=0.001, max_substeps=5)
    run = run_episode(env, 100, bang_bang(env, seed=3), seed=3, allow_failure=True)
    assert run.max_substeps <= 5


TAUS = [0.0, 0.001, 0.01, 1.0, 10.0]


@pytest.mark.parametrize(("tau_inner", "tau_outer"),
                         [(tau, tau) for tau in TAUS] + [(0.0, 10.0), (10.0, 0.0)])
@pytest.mark.parametrize("env_id", ["Single", "Triangle"])
def test_time_constants(env_id, tau_inner, tau_outer):
    """Chamber time constants from instantaneous (0) to 10 s under bang-bang actions."""
    env = make(env_id, tau_inner=tau_inner, tau_outer=tau_outer)
    run_episode(env, 80, bang_bang(env, seed=4), seed=4)


@pytest.mark.parametrize(("env_id", "observation_mode"),
                         [(env_id, "flat") for env_id in IDS] + [("Triangle", "goal")])
def test_largest_stiffness_goal(env_id, observation_mode):
    """The largest stiffness goal the schema allows, 1e9 N/m, in both observation modes."""
    env = make(env_id, stiffness_goal="constant", stiffness_goal_value=1e9,
               observation_mode=observation_mode)
    run = run_episode(env, 60, bang_bang(env, seed=5), seed=5)
    terms = run.last_info["reward_terms"]
    assert run.last_info["stiffness_goal"] == 1e9
    assert -0.5 * math.log(1000.0) - 1e-12 <= terms["stiffness"] <= 0.0


# -- loads ---------------------------------------------------------------------------------

@pytest.mark.parametrize("force", [(0.0, -500.0), (0.0, 500.0), (500.0, 0.0), (-500.0, 0.0)])
@pytest.mark.parametrize("env_id", IDS)
def test_extreme_loads(env_id, force):
    """500 N on a 200 g apex (~250 times its weight): the truss collapses or over-extends
    onto its length limits and must stay there; bang-bang actions meanwhile."""
    env = make(env_id, load="constant", load_force=force)
    run = run_episode(env, 60, bang_bang(env, seed=6), seed=6)
    np.testing.assert_array_equal(run.last_info["load"], force)


# -- singular configurations ---------------------------------------------------------------

def _triangle_nodes(apex, half_width=0.06, apex_mass=0.2) -> list[dict]:
    return [
        {"name": "left", "position": [-half_width, 0.0], "fixed": True},
        {"name": "right", "position": [half_width, 0.0], "fixed": True},
        {"name": "apex", "position": list(apex), "mass": apex_mass},
    ]


TRIANGLE_APAMS = [{"nodes": ["left", "apex"]}, {"nodes": ["right", "apex"]}]


def _every_direction_finite(env) -> None:
    for angle in np.linspace(0, 2 * math.pi, 8, endpoint=False):
        k = env.unwrapped.world.apex_stiffness(np.array([math.cos(angle), math.sin(angle)]))
        assert math.isfinite(k), (angle, k)


@pytest.mark.parametrize("gravity", [None, (0.0, -9.81)])
@pytest.mark.parametrize("policy", ["hold", "bang_bang"])
def test_apex_collinear_with_base(tmp_path, gravity, policy):
    """The apex on the line of its base nodes (members 0.1 m, the truss flat): K loses
    rank along the normal unless the members are in tension."""
    path = write_scene(tmp_path, "flat", _triangle_nodes((0.0, 0.0), half_width=0.1),
                       TRIANGLE_APAMS, gravity)
    env = ApamEnv(scene=path)
    env.reset(seed=0)
    _every_direction_finite(env)
    chosen = constant(np.zeros(4)) if policy == "hold" else bang_bang(env, seed=7)
    run_episode(env, 80, chosen, seed=0)
    _every_direction_finite(env)


@pytest.mark.parametrize("level", ["zero", "inflated"])
@pytest.mark.parametrize("env_id", IDS)
def test_singular_stiffness_matrix(env_id, level):
    """p_in = p_out in every APAM: zero axial stiffness everywhere; at 0 Pa zero tension
    too, so K = 0 (the truss is a mechanism); at 20 kPa every member is an inflated beam
    pushing (negative geometric stiffness). The apex stiffness must be a number, and 0
    for the mechanism. inner_min = 0 makes the action corners command exactly equal
    pressures (-1: 0 Pa in both chambers, +1: 20 kPa in both), tau = 0 at once."""
    env = make(env_id, tau_inner=0.0, tau_outer=0.0, inner_min=0.0)
    sign = -1.0 if level == "zero" else 1.0
    run = run_episode(env, 50, constant(np.full(env.action_space.shape, sign)))
    pressures = run.last_info["pressures"]
    np.testing.assert_array_equal(pressures[:, 0], pressures[:, 1])
    _, stiffness = env.world.tensions_and_stiffnesses()
    np.testing.assert_array_equal(stiffness, 0.0)
    if level == "zero" and not env.scene.rigid_members:  # K = 0: no direction resisted
        np.testing.assert_array_equal(run.stiffness, 0.0)
    _every_direction_finite(env)


@pytest.mark.parametrize("push", [-5.0, -100.0])
def test_apex_pushed_through_base_line(push):
    """A downward load on the triangle's apex, with every chamber at 0 Pa (no tension, no
    stiffness), drives it through the line of its base nodes: the members shorten to the
    half base, 6 cm, then lengthen again until they hang taut below it."""
    env = make("Triangle", load="constant", load_force=(0.0, push), inner_min=0.0)
    run = run_episode(env, 100, constant(-np.ones(env.action_space.shape)))
    ys = np.array([apex[1] for apex in run.apex])
    assert ys.min() < 0.0, "the apex did not pass through its base line"
    _every_direction_finite(env)


@pytest.mark.parametrize("case", ["hanging", "upward_gravity"])
@pytest.mark.parametrize("policy", ["hold", "bang_bang"])
def test_inverted_triangle(tmp_path, case, policy):
    """The inverted truss: the apex below its base (hanging), or gravity reversed."""
    if case == "hanging":
        path = write_scene(tmp_path, "hanging", _triangle_nodes((0.0, -0.085)), TRIANGLE_APAMS)
    else:
        path = write_scene(tmp_path, "upward", _triangle_nodes((0.0, 0.085)), TRIANGLE_APAMS,
                           gravity=(0.0, 9.81))
    env = ApamEnv(scene=path)
    chosen = constant(np.zeros(4)) if policy == "hold" else bang_bang(env, seed=8)
    run_episode(env, 80, chosen)
    _every_direction_finite(env)


# -- random scenes -------------------------------------------------------------------------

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
    }


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow],
          derandomize=True, database=None)
@given(data=triangle_scenes(), seed=st.integers(0, 2**16))
def test_random_scenes(data, seed):
    """Random valid scenes over the schema's ranges, 50 bang-bang steps each. A numerical
    failure is accepted here (extreme geometries), but it must be reported."""
    scene = scene_from_dict(data)
    env = ApamEnv(scene=scene)
    run_episode(env, 50, bang_bang(env, seed=seed), seed=seed, allow_failure=True)
