"""Members on their length limits and nodes on the ground (``TrussWorld.contacts``): the
limit holds only while its reaction has the limit's sign, and ``TrussWorld.apex_stiffness``
with a member on its limit matches a load probe of the world stepped directly."""

from __future__ import annotations

import math
from functools import cache
from typing import NamedTuple

import numpy as np
import pytest

from apam_gym.model import statics
from apam_gym.model.pneumatics import Pneumatics
from apam_gym.scene import Scene, load_scene, scene_from_dict
from apam_gym.sim.single_truss import BatchedWorld
from apam_gym.sim.truss_world import TrussWorld
from tests.envs.support import G, documented_command

# A member resting on a length limit is a constraint while the limit's reaction holds it
# there (TrussWorld.contacts): these probe the simulator itself, the world stepped directly.
# Settle 150 steps at a fixed 200 substeps per step, then 40 at 1000 (the probe's own
# substep), then 40 more from there under F + dF e and under F - dF e: k_fd = 2 dF / (e .
# (u+ - u-)). The substep is fixed because a soft joint holding a member on its limit gives
# way by about one substep's kick (h^2 F / m) and chatters by that: 1.4e-5 m of apex motion
# on the triangle case at the adaptive 68 substeps per step, 1.6e-6 m at 200, 6e-8 m at
# 1000 (measured on World, the adaptive integrator before it ran on the batch engine),
# against 2 dF / k ~ 2e-4 m. dF = 0.04 N: the probe's error on the
# triangle was 4e-6 at 0.02 N, 3e-5 at 0.04 N and 8e-5 at 0.1 N (the central difference's
# truncation grows as dF^2, the settle's residual motion weighs more as dF shrinks), and
# 0.04 N is under a two-hundredth of the smallest limit reaction (9.7 N), which keeps every
# limit held.
LIMIT_SUBSTEPS = (200, 1000)
LIMIT_PROBE = 0.04  # N
LIMIT_CASES = {
    # scene, action, load (N), probed direction, member on its limit, which limit, damping
    # (N s/m; for a quick settle, not the equilibrium)
    # full vacuum pulls the APAM onto its disk stack; 7.9 kPa inside and 8 kPa outside push
    # it onto its taut membrane
    "single-stack": ("single", (-1.0, 0.0), (0.0, -2.0), (0.6, -0.8), 0, "min", 8.0),
    "single-taut": ("single", (0.8, -0.2), (0.0, -2.0), (0.6, -0.8), 0, "max", 8.0),
    # left APAM inflated (p_in > p_out) onto its taut membrane; the apex swings about it
    "triangle-taut": ("triangle", (1.0, -1.0, 0.7, 0.5), (0.0, -2.0), (0.0, -1.0), 0, "max", 20.0),
    # middle APAM at full vacuum on its disk stack, the apex 20 mm above its base
    "tripod-stack": ("tripod", (0.7, 0.5, -1.0, -1.0, 0.7, 0.5), (0.0, -2.0), (0.8, -0.6), 1, "min",
                     15.0),
    # the upper left APAM at full vacuum on its disk stack, the rigid chord in the statics
    "tower-stack": ("tower", (0.75, 1.0) * 3 + (-1.0, -1.0, 0.75, 1.0), (0.5, -1.0), (0.5, -1.0), 3,
                    "min", 40.0),
}
# |k_fd / k - 1| measured: triangle 1.9e-5, tripod 6.7e-6, tower 2.1e-5 (the settle's
# residual motion and the dF^2 truncation). 2e-4 is 8x the worst and 70x below the
# smallest error of the bugs it is there to catch: the limit ignored (the old
# apex_stiffness, the model stiffness of every member: 29, 47 and 65 % off), the held
# member's geometric stiffness from its model tension instead of its total force (75 to
# 240 %), or left out (1.4, 12 and 47 %).
LIMIT_PROBE_TOLERANCE = 2e-4


def _pneumatics(scene: Scene) -> Pneumatics:
    specs = [member.actuator for member in scene.apams]
    return Pneumatics.from_limits([s.limits for s in specs], [s.tau_inner for s in specs],
                                  [s.tau_outer for s in specs])


def _hold(scene: Scene, state: tuple, command: np.ndarray, load, steps: int) -> TrussWorld:
    """The batch engine's world of ``scene`` (at its fixed substeps) from ``state``
    (positions, velocities, pressures) after holding ``command`` (Pa) and the apex
    ``load`` (N) for ``steps`` env steps."""
    world = BatchedWorld(scene)
    world.set_state(*state)
    world.external_force = np.asarray(load, dtype=float)
    pneumatics = _pneumatics(scene)
    for _ in range(steps):
        report = world.step(command, pneumatics)
        assert report.failure is None, report.failure
    return world


def _state(world: TrussWorld) -> tuple:
    return world.positions(), world.velocities(), world.pressures


class LimitProbe(NamedTuple):
    base: TrussWorld
    plus: TrussWorld
    minus: TrussWorld
    direction: np.ndarray


@cache
def _limit_probe(case: str) -> LimitProbe:
    name, action, load, direction, _, _, damping = LIMIT_CASES[case]
    options = {"damping": damping, "tau_inner": 0.0, "tau_outer": 0.0}
    coarse, fine = (load_scene(name).with_overrides(substeps=n, **options) for n in LIMIT_SUBSTEPS)
    command = documented_command(action)
    rest = np.array([node.position for node in coarse.nodes])
    settled = _hold(coarse, (rest, np.zeros_like(rest), command), command, load, 150)
    base = _hold(fine, _state(settled), command, load, 40)
    e = np.array(direction) / np.linalg.norm(direction)
    plus, minus = (_hold(fine, _state(base), command, np.array(load) + s * LIMIT_PROBE * e, 40)
                   for s in (1.0, -1.0))
    return LimitProbe(base, plus, minus, e)


def _limit_reaction(world: TrussWorld, member: int) -> tuple[float, float]:
    """The reaction (as a tension, N: + pulls) a length limit of ``member`` must give for the
    free nodes to balance their weights, the apex load and the model tensions, with the
    rigid members and guides taking what they can (least squares over their directions),
    and the residual force (N) left over. Built here from scratch."""
    positions = world.positions()
    free = list(world.free)
    tensions, _ = world.tensions_and_stiffnesses()
    force = np.zeros_like(positions)
    for node in free:
        force[node] = world.scene.nodes[node].mass * np.array([0.0, -G])
    force[world.scene.apex] += world.external_force
    columns = []
    for (a, b), tension in zip(world.members, tensions, strict=True):
        toward_b = (positions[b] - positions[a]) / math.dist(positions[a], positions[b])
        force[a] += tension * toward_b
        force[b] -= tension * toward_b
    for a, b in [*world.rigid, world.members[member]]:  # the held member's reaction last
        column = np.zeros_like(positions)
        toward_b = (positions[b] - positions[a]) / math.dist(positions[a], positions[b])
        column[a], column[b] = toward_b, -toward_b
        columns.append(column[free].ravel())
    for node, guide in world.guides:
        column = np.zeros_like(positions)
        column[node] = (-guide[1], guide[0])
        columns.append(column[free].ravel())
    C = np.array(columns).T
    reactions = np.linalg.lstsq(C, -force[free].ravel(), rcond=None)[0]
    residual = float(np.linalg.norm(force[free].ravel() + C @ reactions))
    return float(reactions[len(world.rigid)]), residual


def _stiffness_ignoring_limits(world: TrussWorld, direction: np.ndarray) -> float:
    """The apex stiffness as the world's apex_stiffness gave it before it knew of limits: the
    members' model stiffnesses and tensions, the rigid members' tensions from statics
    without the limits."""
    positions = world.positions()
    tension, stiffness = world.tensions_and_stiffnesses()
    free = list(world.free)
    rigid_tension = np.zeros(len(world.rigid))
    if len(world.rigid):
        external = world.gravity_forces()
        external[world.scene.apex] += world.external_force
        f = external[free].ravel() - statics.jacobian(positions, world.members, free).T @ tension
        C = statics.constraint_matrix(positions, world.rigid, free, world.guides)
        rigid_tension = np.linalg.lstsq(C.T, f, rcond=None)[0][: len(world.rigid)]
    return statics.apex_stiffness(
        positions, np.vstack([world.members, world.rigid]), free, world.scene.apex,
        np.concatenate([stiffness, np.zeros(len(world.rigid))]),
        np.concatenate([tension, rigid_tension]), direction, world.rigid, world.guides)


def _stiffness_held_at(world: TrussWorld, direction: np.ndarray, force: str) -> float:
    """TrussWorld.apex_stiffness recomputed by numpy (``model.statics``) with the held members'
    geometric stiffness from a chosen force: ``"total"`` (model tension plus the limit's
    reaction: what TrussWorld.apex_stiffness takes),
    ``"model"`` (the reaction left out) or ``"none"`` (no geometric term)."""
    positions = world.positions()
    tension, stiffness = world.tensions_and_stiffnesses()
    held = world.contacts()
    index = list(held.members)
    tension[index] = {"total": tension[index] + held.member_reactions, "model": tension[index],
                      "none": 0.0}[force]
    return statics.apex_stiffness(
        positions, np.vstack([world.members, world.rigid]), world.free, world.scene.apex,
        np.concatenate([stiffness, np.zeros(len(world.rigid))]),
        np.concatenate([tension, held.rigid_tensions]), direction,
        np.vstack([world.rigid, world.members[index]]), world.guides)


@pytest.mark.parametrize("case", list(LIMIT_CASES))
def test_apex_stiffness_with_a_member_on_its_limit_matches_a_load_probe(case):
    """A member resting on its disk stack or held taut by its membrane is rigid in that
    direction while the limit's reaction holds it: TrussWorld.apex_stiffness must give the
    stiffness the simulator shows under a small extra apex load (k_fd, LIMIT_CASES above),
    to LIMIT_PROBE_TOLERANCE where it is finite. On the single scene the limit and the
    guide hold the mass in every direction: the model says inf, and the probe's mass does
    not move (1e-12 m, against the 4e-5 to 9e-5 m the member's model stiffness would give)."""
    name, _, _, _, member, limit, _ = LIMIT_CASES[case]
    base, plus, minus, e = _limit_probe(case)
    stroke = base.max_lengths[member] - base.min_lengths[member]
    end = base.min_lengths[member] if limit == "min" else base.max_lengths[member]
    for state in (base, plus, minus):
        # at rest, on the limit (measured: 1e-7 of the stroke beyond it at most), the limit
        # carrying a reaction of its sign (a stack pushes, a membrane pulls), far above the
        # probe's 0.04 N, with which everything balances; and the world finds it
        assert np.max(np.abs(state.velocities())) < 1e-5
        assert abs(state.lengths()[member] - end) < 1e-6 * stroke
        reaction, residual = _limit_reaction(state, member)
        assert (reaction if limit == "max" else -reaction) > 200 * LIMIT_PROBE
        assert residual < 1e-6 * abs(reaction)
        contacts = state.contacts()
        assert contacts.members == (member,) and contacts.ground_nodes == ()
        assert contacts.member_reactions[0] == pytest.approx(reaction, rel=1e-6)
    model = base.apex_stiffness(e)
    # (the compiled statics against numpy's: to rounding, 1e-9 relative as in
    # tests/sim/test_batch_world.py; measured 1e-15 here)
    assert model == pytest.approx(_stiffness_held_at(base, e, "total"), rel=1e-9)
    ignoring = _stiffness_ignoring_limits(base, e)
    assert 0 < ignoring < math.inf
    moved = (plus.positions()[base.scene.apex] - minus.positions()[base.scene.apex]) @ e
    if name == "single":
        assert model == math.inf
        assert abs(moved) < 1e-12 and 2 * LIMIT_PROBE / ignoring > 1e-5
        return
    measured = 2 * LIMIT_PROBE / moved
    assert measured == pytest.approx(model, rel=LIMIT_PROBE_TOLERANCE)
    # the probe tells the limit (the old apex_stiffness) and the held member's geometric
    # term from its total force (from the model tension alone, or none)
    for bug in (ignoring, _stiffness_held_at(base, e, "model"), _stiffness_held_at(base, e, "none")):
        assert abs(bug / measured - 1) > 10 * LIMIT_PROBE_TOLERANCE, bug


def _placed(scene: Scene, apex_position, pressures, load=(0.0, 0.0)) -> TrussWorld:
    """A world of ``scene`` (the batch engine's; the statics are TrussWorld's, one code for
    both integrators) with its apex placed
    at ``apex_position``, at rest, at the chamber ``pressures`` (Pa) under the apex ``load``
    (N): statics only, no step."""
    world = BatchedWorld(scene)
    positions = np.array([node.position for node in scene.nodes])
    positions[scene.apex] = apex_position
    world.set_state(positions, np.zeros_like(positions), np.array(pressures, dtype=float))
    world.external_force = np.array(load, dtype=float)
    return world


def test_a_length_limit_holds_only_while_its_reaction_has_the_limit_sign():
    """The single scene's mass placed on the disk stack at full vacuum (the model pulls
    with T): the stack pushes with T + m g and holds it, so the stiffness is inf along the
    member as across the guide. An upward load above T + m g would need the stack to pull:
    the limit does not hold, and the stiffness along the member is the model's k. On the
    taut membrane with an inflated member (T = -p_in A < 0, k = 0) the membrane pulls with
    -T - m g; a downward load above that needs it to push: no limit, and k = 0 leaves a
    mechanism along the guide (0). A member is on a limit within 1e-3 of its stroke (world
    CONTACT_FRACTION): at 0.5e-3 inside it still counts, at 2e-3 it does not."""
    scene = load_scene("single")
    low, high = BatchedWorld(scene).min_lengths[0], BatchedWorld(scene).max_lengths[0]
    stroke, weight = high - low, 0.2 * G
    down, across = np.array([0.0, -1.0]), np.array([1.0, 0.0])
    vacuum = [[-101325.0, 10e3]]
    for inside in (0.0, 0.5e-3):
        world = _placed(scene, (0.0, low + inside * stroke), vacuum)
        (T,), (k,) = world.tensions_and_stiffnesses()
        assert T > 0 and k > 0
        contacts = world.contacts()
        assert contacts.members == (0,)
        assert contacts.member_reactions[0] == pytest.approx(-(T + weight), rel=1e-12)
        assert world.apex_stiffness(down) == math.inf and world.apex_stiffness(across) == math.inf
        world.external_force = np.array([0.0, T + weight + 1.0])
        assert world.contacts().members == ()
        assert world.apex_stiffness(down) == pytest.approx(k, rel=1e-12)
        assert world.apex_stiffness(across) == math.inf  # the guide
    world = _placed(scene, (0.0, low + 2e-3 * stroke), vacuum)
    assert world.contacts().members == ()
    assert 0 < world.apex_stiffness(down) < math.inf

    inflated = [[15e3, 0.0]]
    world = _placed(scene, (0.0, high), inflated)
    (T,), (k,) = world.tensions_and_stiffnesses()
    assert T < 0 and k == 0
    assert world.contacts().members == (0,)
    assert world.contacts().member_reactions[0] == pytest.approx(-T - weight, rel=1e-12)
    assert world.apex_stiffness(down) == math.inf
    world.external_force = np.array([0.0, T + weight - 1.0])  # pushes the mass down
    assert world.contacts().members == ()
    assert world.apex_stiffness(down) == 0.0


def test_a_node_resting_on_the_ground_is_held_while_the_ground_pushes_up():
    """An apex on the ground line between two horizontal APAMs (equal pressures, so
    their tensions T cancel along x): the ground carries the weight and holds the apex
    vertically, and the members resist along x with their axial stiffness, so k = 2 k_m
    along x, inf along y, 2 k_m / e_x^2 along e. Lifted by an upward load above its weight
    the apex leaves the ground's hold: then y is resisted by the members' geometric
    stiffness 2 T / L only, K = diag(2 k_m, 2 T / L) and k_e = 1 / (e^T K^-1 e). A scene
    without a ground, same state: the geometric case at once."""
    data = {
        "name": "flat", "gravity": [0.0, -G], "ground": 0.0, "apex": "apex",
        "nodes": [{"name": "left", "position": [-0.06, 0.0], "fixed": True},
                  {"name": "right", "position": [0.06, 0.0], "fixed": True},
                  {"name": "apex", "position": [0.0, 0.03], "mass": 0.2}],
        "apams": [{"nodes": ["left", "apex"]}, {"nodes": ["right", "apex"]}],
    }
    pressures = [[-50e3, 10e3]] * 2
    e = np.array([0.6, -0.8])
    for ground in (0.0, None):
        scene = scene_from_dict({**data, "ground": ground})
        world = _placed(scene, (0.0, 0.0), pressures)
        (T, _), (k, _) = world.tensions_and_stiffnesses()
        assert T > 0 and k > 0
        geometric = np.diag([2 * k, 2 * T / 0.06])
        lifted = 1 / (e @ np.linalg.solve(geometric, e))
        contacts = world.contacts()
        assert contacts.members == ()
        if ground is None:
            assert contacts.ground_nodes == ()
            assert world.apex_stiffness(e) == pytest.approx(lifted, rel=1e-12)
            continue
        assert contacts.ground_nodes == (2,)
        assert contacts.ground_reactions[0] == pytest.approx(0.2 * G, rel=1e-12)
        assert world.apex_stiffness(np.array([1.0, 0.0])) == pytest.approx(2 * k, rel=1e-12)
        assert world.apex_stiffness(np.array([0.0, -1.0])) == math.inf
        assert world.apex_stiffness(e) == pytest.approx(2 * k / 0.36, rel=1e-12)
        world.external_force = np.array([0.0, 0.2 * G + 1.0])
        assert world.contacts().ground_nodes == ()
        assert world.apex_stiffness(e) == pytest.approx(lifted, rel=1e-12)
