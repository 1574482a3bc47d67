"""Save and restore (issue 10, part 4): a pickled or deep-copied env continues exactly.

``World`` pickles by rebuilding its pymunk space; ``apam_gym/sim/chipmunk/state.py`` carries
what pymunk keeps between steps and does not copy: the joints' accumulated impulses (the
Single's guide, the Tower's rigid member, the length limits while active), the bias
velocities, the step counter and length, and the cached contact arbiters (the ground).
Here every registered id runs with loads and with actions that drive its members onto
their length limits and off again, is copied, and the copies must continue bit for bit.
The contact path is also checked on plain pymunk spaces (a circle resting on a segment,
bouncing balls whose contacts break and form again).
"""

from __future__ import annotations

import copy
import math
import pickle

import gymnasium as gym
import numpy as np
import pymunk
import pytest

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.sim.chipmunk import state as pymunk_state

IDS = tuple(f"apam_gym/{name}-v0" for name in ("Single", "Triangle", "Tripod", "Tower"))
BEFORE, AFTER = 50, 200


def _limit_actions(env, count: int, seed: int) -> np.ndarray:
    """Blocks of 5 to 20 steps in which every APAM is driven to a length limit: inner
    chamber at full pressure and outer vented (the taut membrane) or inner at full vacuum
    and outer at full pressure (the disk stack), with a little noise; the block before
    the copy extends every member."""
    rng = np.random.default_rng(seed)
    n = env.action_space.shape[0] // 2
    actions: list[np.ndarray] = []
    while len(actions) < count:
        sign = rng.choice([-1.0, 1.0], size=n)
        block = np.clip(np.repeat(sign, 2) * np.tile([1.0, -1.0], n)
                        + rng.normal(0.0, 0.1, size=2 * n), -1.0, 1.0)
        actions.extend([block] * int(rng.integers(5, 21)))
    actions[BEFORE - 15:BEFORE] = [np.tile([0.95, -0.95], n)] * 15
    return np.array(actions[:count], dtype=np.float32)


def _assert_same(a, b, where: str) -> None:
    """Bit-for-bit equality of observations, rewards and infos."""
    if isinstance(a, dict):
        assert set(a) == set(b), where
        for key in a:
            _assert_same(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, where
        same = bool(np.array_equal(a, b))
        assert same, f"{where}: {a[a != b]} != {b[a != b]}"
    else:
        assert type(a) is type(b) and a == b, f"{where}: {a!r} != {b!r}"


def _warm_starts(world) -> dict[str, float]:
    """The largest accumulated impulse of each kind of joint (the ground joints as
    "ground"), and pymunk's contacts (none: the engine's ground is joints)."""
    ground = {id(joint) for truss in world.batch.ground_joints for joint in truss}
    out: dict[str, float] = {}
    for constraint in world.space.constraints:
        if not isinstance(constraint, pymunk.DampedSpring):
            name = "ground" if id(constraint) in ground else type(constraint).__name__
            out[name] = max(out.get(name, 0.0), constraint.impulse)
    out["arbiters"] = len(world.space._get_arbiters())
    return out


# a minute or more each for the trusses (5 envs x 250 steps), so collected first (conftest.py)
@pytest.mark.parametrize(("env_id", "integrator"),
                         [(i, "batch") if "Single" in i else pytest.param(i, "batch", marks=pytest.mark.slow)
                          for i in IDS] + [("apam_gym/Single-v0", "adaptive"),
                                           pytest.param("apam_gym/Tower-v0", "adaptive", marks=pytest.mark.slow)])
def test_copies_continue_bit_exactly(env_id, integrator):
    """On both integrators: the copy rebuilds its space and restores the batch's dynamic
    state (``BatchWorld.dynamic_state``, pymunk's solver state through ``pymunk_state``)."""
    # (one step more than the run: the wrapped copies are not truncated where the
    # unwrapped ones are not)
    env = gym.make(env_id, load="random", max_episode_steps=BEFORE + AFTER + 1, integrator=integrator)
    env.reset(seed=0)
    actions = _limit_actions(env, BEFORE + AFTER, seed=1)
    for action in actions[:BEFORE]:
        env.step(action)

    def in_play(warm: dict[str, float]) -> bool:
        """Warm starts in play: a length limit holding a member, the guide (Single) and
        the rigid member (Tower) carrying load, a node on the ground (a ground joint
        holding it, or a cached contact)."""
        return (warm["SlideJoint"] > 0 and (warm.get("GrooveJoint", 1.0) > 0) and (warm.get("PinJoint", 1.0) > 0)
                and (env.unwrapped.scene.ground is None or warm.get("ground", 0.0) > 0 or warm["arbiters"] > 0))

    # the copy is taken with warm starts in play: at the first step from BEFORE on that
    # has them (the last block before it extends every member onto its taut limit; on the
    # batch engine the triangle's limits carry impulses again from step 93)
    start = BEFORE
    while not in_play(_warm_starts(env.unwrapped.world)) and start < BEFORE + 60:
        env.step(actions[start])
        start += 1
    warm = _warm_starts(env.unwrapped.world)
    assert in_play(warm), warm
    if env_id.endswith("Single-v0"):
        assert "GrooveJoint" in warm
    if env_id.endswith("Tower-v0"):
        assert "PinJoint" in warm
    copies = {
        "pickle": pickle.loads(pickle.dumps(env)),
        "deepcopy": copy.deepcopy(env),
        "pickle of unwrapped": pickle.loads(pickle.dumps(env.unwrapped)),
        "deepcopy of unwrapped": copy.deepcopy(env.unwrapped),
    }
    limits_hit = 0
    for k, action in enumerate(actions[start:]):
        expected = env.step(action)
        world = env.unwrapped.world
        lengths = world.lengths()
        limits_hit += int(np.any(lengths >= world.max_lengths) or np.any(lengths <= world.min_lengths))
        for name, other in copies.items():
            got = other.step(action)
            for part, a, b in zip(("observation", "reward", "terminated", "truncated", "info"),
                                  expected, got, strict=True):
                _assert_same(a, b, f"{name}, step {k}, {part}")
    assert limits_hit > AFTER // 10  # the limits acted through the continuation
    # the copies answer the statics of their state as the original does (a copy rebuilt
    # without the compiled statics' arguments would fail here)
    held = env.unwrapped.world.contacts()
    for name, other in copies.items():
        theirs = other.unwrapped.world.contacts()
        assert theirs.members == held.members and theirs.ground_nodes == held.ground_nodes, name
        np.testing.assert_array_equal(theirs.member_reactions, held.member_reactions, err_msg=name)


# -- the contact path on plain pymunk spaces ---------------------------------------------


def _resting_space() -> tuple[pymunk.Space, list[pymunk.Body]]:
    """A circle resting on a segment, a box on it with two contacts (friction, rotating),
    a pinned point mass and a slide joint between circle and box."""
    space = pymunk.Space()
    space.gravity = (0.0, -9.81)
    space.iterations = 20
    ground = pymunk.Segment(space.static_body, (-10.0, 0.0), (10.0, 0.0), 0.0)
    ball = pymunk.Body(1.0, pymunk.moment_for_circle(1.0, 0.0, 0.1))
    ball.position = (0.0, 0.1)
    box = pymunk.Body(2.0, pymunk.moment_for_box(2.0, (0.4, 0.2)))
    box.position, box.angle = (1.0, 0.3), 0.2
    bob = pymunk.Body(0.5, math.inf)
    bob.position = (-1.0, 0.5)
    shapes = [ground, pymunk.Circle(ball, 0.1), pymunk.Poly.create_box(box, (0.4, 0.2)),
              pymunk.Circle(bob, 0.05)]
    for shape, friction in zip(shapes, (0.7, 0.5, 0.9, 0.0), strict=True):
        shape.friction = friction
    space.add(*shapes, ball, box, bob,
              pymunk.PinJoint(space.static_body, bob, (-1.5, 1.0), (0.0, 0.0)),
              pymunk.SlideJoint(ball, box, (0.0, 0.0), (0.0, 0.0), 0.5, 0.9))
    return space, [ball, box, bob]


def _bouncing_space() -> tuple[pymunk.Space, list[pymunk.Body]]:
    """Two elastic balls pressed onto a segment by varying forces: contacts break and form
    again within pymunk's collision persistence (cached arbiters made again)."""
    space = pymunk.Space()
    space.gravity = (0.0, -9.81)
    space.collision_slop = 0.0
    ground = pymunk.Segment(space.static_body, (-10.0, 0.0), (10.0, 0.0), 0.0)
    ball = pymunk.Body(1.0, math.inf)
    ball.position = (0.0, 0.3)
    spinning = pymunk.Body(1.0, pymunk.moment_for_circle(1.0, 0.0, 0.05))
    spinning.position = (1.0, 0.12)
    shapes = [ground, pymunk.Circle(ball, 0.05), pymunk.Circle(spinning, 0.05)]
    for shape, elasticity in zip(shapes, (0.8, 0.8, 0.9), strict=True):
        shape.elasticity, shape.friction = elasticity, 0.5
    space.add(*shapes, ball, spinning)
    return space, [ball, spinning]


def _resting_drive(k: int, bodies: list[pymunk.Body]) -> None:
    bodies[1].apply_impulse_at_local_point((0.3 * math.sin(k), 2.0 if k % 37 == 0 else 0.0))
    bodies[2].force = (3.0 * math.cos(0.1 * k), 0.0)


def _bouncing_drive(k: int, bodies: list[pymunk.Body]) -> None:
    bodies[0].force = (0.5 * math.sin(0.05 * k), -20.0 * (1 + math.sin(0.37 * k)))
    bodies[1].force = (0.0, -15.0 * (1 + math.cos(0.23 * k)))


def _copy(build, bodies: list[pymunk.Body], state: dict | None):
    space, copies = build()
    for body, original in zip(copies, bodies, strict=True):
        body.position, body.velocity = original.position, original.velocity
        body.angle, body.angular_velocity = original.angle, original.angular_velocity
    if state is not None:
        pymunk_state.restore(space, pickle.loads(pickle.dumps(state)))
    return space, copies


def _first_difference(build, drive, save_at: int, steps: int, restore: bool = True,
                      edit=None, dt: float | None = None) -> tuple[int | None, dict]:
    """Run a space ``save_at`` steps of ``dt`` (None: two step lengths, alternating in runs
    of 7), copy it (restoring the saved state, edited by ``edit``, or not at all) and
    continue both: the first step at which they differ (None: none) and the saved state."""
    lengths = [dt or (1 / 240 if (k // 7) % 2 else 1 / 600) for k in range(save_at + steps)]
    space, bodies = build()
    for k in range(save_at):
        drive(k, bodies)
        space.step(lengths[k])
    state = pymunk_state.save(space)
    used = state if edit is None else edit(state)
    other, copies = _copy(build, bodies, used if restore else None)
    for k in range(save_at, save_at + steps):
        drive(k, bodies)
        drive(k, copies)
        space.step(lengths[k])
        other.step(lengths[k])
        if any(a.position != b.position or a.velocity != b.velocity or a.angle != b.angle
               or a.angular_velocity != b.angular_velocity
               for a, b in zip(bodies, copies, strict=True)):
            return k - save_at, state
    return None, state


@pytest.mark.parametrize("save_at", [50, 137, 400])
def test_restored_contacts_continue_bit_exactly(save_at):
    difference, state = _first_difference(_resting_space, _resting_drive, save_at, 300)
    assert state["arbiters"] and state["active"]  # contacts were in play
    assert difference is None
    # without the restored state the copy drifts: the test can see the difference
    assert _first_difference(_resting_space, _resting_drive, save_at, 300, restore=False)[0] is not None


def test_contacts_made_again_continue_bit_exactly():
    def all_active(state):  # as pymunk's own Space pickle restores them
        return dict(state, active=len(state["arbiters"]))

    cached = distinguished = 0
    for save_at in range(100, 500, 3):
        difference, state = _first_difference(_bouncing_space, _bouncing_drive, save_at, 60,
                                              dt=1 / 500)
        assert difference is None, save_at
        if any(a["state"] == 3 for a in state["arbiters"]):  # CP_ARBITER_STATE_CACHED
            cached += 1
            distinguished += _first_difference(_bouncing_space, _bouncing_drive, save_at, 60,
                                               edit=all_active, dt=1 / 500)[0] is not None
    # contacts were cached at the copy, and at least one of them was made again with its
    # old warm start where a cached arbiter is restored as one of the last step's
    assert cached >= 5 and distinguished >= 1, (cached, distinguished)


def test_a_different_layout_is_refused(monkeypatch):
    space, _ = _resting_space()
    space.step(0.01)
    pymunk_state.save(space)
    wrong = dict(pymunk_state._PIN, accumulated=pymunk_state._PIN["accumulated"] + 1)
    monkeypatch.setattr(pymunk_state, "_PIN", wrong)
    with pytest.raises(pymunk_state.LayoutError, match="PinJoint accumulated impulse"):
        pymunk_state.save(space)
    monkeypatch.setattr(pymunk_state, "_PIN", {"anchor_a": 14, "accumulated": 26})
    with pytest.raises(pymunk_state.LayoutError, match=r"PinJoint\.anchor_a"):
        pymunk_state.save(space)
