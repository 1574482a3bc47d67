"""The batch's joints as its compiled loop sees them: a truss's bodies and joints in a
space (``truss_joints``), the ground as a joint under a node (``ground_joint``), and the
table of the space's constraints the loop hands pymunk's step (``LimitJoints``, built by
``limit_joints``)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pymunk

from apam_gym.sim.chipmunk import layout as chipmunk
from apam_gym.sim.chipmunk import state as pymunk_state
from apam_gym.sim.truss import GROUND_SLOP, JOINT_ERROR_BIAS, RIGID_ERROR_BIAS, TrussTables

__all__ = ["GROUND_ANCHOR_DEPTH", "IDLE_MARGIN", "LimitJoints", "ground_joint", "limit_joints", "truss_joints"]

# Depth (m) of a ground joint's anchor under its node (``ground_joint``): any length beyond
# the deepest a node goes before the batch reports the ground given way (a fraction of a
# stroke: below its anchor the joint would push it down); at 1 m its length rounds to
# 1e-16 m.
GROUND_ANCHOR_DEPTH = 1.0
# Fraction of a member's stroke next to each of its limits where the loop does not count
# its SlideJoint idle (``_select_joints``): idle is strictly inside both limits by more than
# this. The loop's length of the joint differs from the one pymunk's pre-step computes from
# the same positions by rounding alone, some 1e-17 m (1e-16 of a stroke); 1e-9 of a 13 cm
# stroke is 0.13 nm. A ground joint is idle above the ground by this fraction of its
# node's ground scale (the shortest stroke of its members), where its length
# rounds to 1e-16 m.
IDLE_MARGIN = 1e-9


def truss_joints(space: pymunk.Space, tables: TrussTables, origin: np.ndarray
                 ) -> tuple[list[pymunk.Body], list[pymunk.Constraint], list[pymunk.SlideJoint]]:
    """One truss of ``tables`` added to ``space`` with its origin at ``origin`` (m): its free
    nodes' bodies (point masses, in ``tables.free``'s order), its joints (a ``SlideJoint``
    per APAM member between its length limits, a ``PinJoint`` per rigid member, a
    ``GrooveJoint`` per guide, in that order, each at ``JOINT_ERROR_BIAS``, the pins at
    ``RIGID_ERROR_BIAS``) and its ground
    joints (``ground_joint``, one per free node; none without a ground), added ground
    first, as pymunk solves its contacts before its joints. A fixed node is a point of the
    space's static body."""
    scene, static = tables.scene, space.static_body
    start = [origin + np.array(node.position, dtype=float) for node in scene.nodes]
    bodies: dict[int, pymunk.Body] = {}
    for node in tables.free:
        body = pymunk.Body(scene.nodes[node].mass, math.inf)
        body.position = tuple(start[node])
        bodies[node] = body
    space.add(*bodies.values())

    def attach(i: int) -> tuple[pymunk.Body, tuple[float, float]]:
        body = bodies.get(i)
        return (static, tuple(start[i])) if body is None else (body, (0.0, 0.0))

    ground = ([] if scene.ground is None else
              [ground_joint(static, body, origin[1] + scene.ground) for body in bodies.values()])
    joints: list[pymunk.Constraint] = []
    for (a, b), low, high in zip(tables.members.tolist(), tables.min_lengths, tables.max_lengths, strict=True):
        (body_a, anchor_a), (body_b, anchor_b) = attach(a), attach(b)
        joints.append(pymunk.SlideJoint(body_a, body_b, anchor_a, anchor_b, float(low), float(high)))
    for a, b in tables.rigid.tolist():
        (body_a, anchor_a), (body_b, anchor_b) = attach(a), attach(b)
        joints.append(pymunk.PinJoint(body_a, body_b, anchor_a, anchor_b))
    for i, direction in tables.guides:
        joints.append(pymunk.GrooveJoint(static, bodies[i], tuple(start[i] - 10 * direction),
                                         tuple(start[i] + 10 * direction), (0.0, 0.0)))
    for joint in joints:
        joint.error_bias = RIGID_ERROR_BIAS if isinstance(joint, pymunk.PinJoint) else JOINT_ERROR_BIAS
    space.add(*ground, *joints)
    return list(bodies.values()), joints, ground


def ground_joint(static_body: pymunk.Body, body: pymunk.Body, height: float) -> pymunk.SlideJoint:
    """The ground at ``height`` (m) under ``body`` as a joint: a ``SlideJoint`` from an
    anchor ``GROUND_ANCHOR_DEPTH`` under the body (on ``static_body``) to the body, that
    depth its least length and no greatest. It acts while the body is below the ground,
    and with ``max_bias`` 0 only on the velocity into it: perfectly inelastic, and
    frictionless while the anchor is under the body (``BatchWorld``'s loop moves it there
    before every substep). Its ``error_bias`` is the joints' (``JOINT_ERROR_BIAS``), unused
    without a bias."""
    x = body.position.x
    joint = pymunk.SlideJoint(static_body, body, (x, height - GROUND_ANCHOR_DEPTH), (0.0, 0.0),
                              GROUND_ANCHOR_DEPTH, math.inf)
    joint.error_bias = JOINT_ERROR_BIAS
    joint.max_bias = 0.0
    return joint


class LimitJoints(NamedTuple):
    """The space's constraints as ``_select_joints`` hands them to pymunk's step: C of
    them, in the order cpSpaceStep runs them (``pymunk_state.constraint_array``)."""

    slot: int  # address of the space's constraints pointer
    own: int  # address of the space's own struct cpArray of them
    header: int  # address of ``words``: the struct cpArray the loop points the space at
    words: np.ndarray  # (2,) int64: num and max (two C ints, ``counts``), the address of ``elements``
    counts: np.ndarray  # (2,) int32 view of words[0]: num and max
    elements: np.ndarray  # (C,) int64: the constraints pymunk's next step runs
    addresses: np.ndarray  # (C,) int64: every constraint of the space
    member: np.ndarray  # (C,) bool: a member's SlideJoint (these and the ground's may be idle)
    ground: np.ndarray  # (C,) bool: a ground joint (``ground_joint``; its node is its record_b)
    record_a: np.ndarray  # (C,) int64: the body record of its first end, -1 for a fixed node
    record_b: np.ndarray
    anchor_a: np.ndarray  # (C, 2) a fixed end's position in the space (a ground joint's: its y)
    anchor_b: np.ndarray
    anchor_x: np.ndarray  # (C,) int64: the address of a ground joint's anchor x (0 for the others)
    inner_low: np.ndarray  # (C,) lengths (m) strictly between which it is idle
    inner_high: np.ndarray
    idle: np.ndarray  # (C,) bool: inside its limits at the last substep (scratch)
    partner_start: np.ndarray  # (C + 1,) int64: a ground row's member rows at its node (a guide row's,
    partner_rows: np.ndarray  # and its node's ground row) are partner_rows[partner_start[c]:partner_start[c + 1]]
    held: np.ndarray  # (C,) bool: a ground or guide row the loop never resolves: another joint always holds
    # its node (a rigid member; for a ground row, a guide too), or a guide not as the batch builds them
    accumulated: np.ndarray  # (C,) int64: the address of a ground joint's accumulated impulse, or of the x of a
    # guide's (its y follows); 0 for the others
    guide: np.ndarray  # (C,) bool: a guide's GrooveJoint (its node is its record_b)
    guide_rows: np.ndarray  # (G,) int64: the guides' rows (a scene without guides has none to visit)
    guide_normal: np.ndarray  # (C, 2) a guide's groove normal, as pymunk keeps it (grv_n)
    guide_offset: np.ndarray  # (C,) the groove's line: position . normal = offset
    guide_low: np.ndarray  # (C,) its ends: position x normal strictly between these (pymunk's clamp 0)
    guide_high: np.ndarray
    runs: np.ndarray  # (C,) bool: in the coming step (scratch)
    alone: np.ndarray  # (C,) bool: a ground or guide joint the loop resolves itself in the coming step (scratch)
    contacts: np.ndarray  # (1,) bool: the space holds shapes (none of the batch's): no joint is alone
    joint_error_bias: float  # JOINT_ERROR_BIAS: the guides' (and pymunk's contact bias per substep is
    # 1 - this ** h, which the loop gives the ground)
    ground_slop: float  # the depth (m) the ground leaves uncorrected (GROUND_SLOP)


def limit_joints(space, all_bodies, all_joints, ground_joints, members, rigid, free, origins, start_positions,
             min_lengths, max_lengths, ground_scale) -> LimitJoints:
    """``_select_joints``'s table of the space's constraints. The batch builds every
    one of them itself, without pre- or post-solve callbacks (a left-out joint's would
    not run), and its space never sleeps (cpSpaceStep would then edit the array)."""
    slot, own, addresses = pymunk_state.constraint_array(space)
    addresses = np.array(addresses, dtype=np.int64)
    C = len(addresses)
    row_of = {int(address): row for row, address in enumerate(addresses.tolist())}
    member = np.zeros(C, dtype=bool)
    ground = np.zeros(C, dtype=bool)
    records = np.full((2, C), -1, dtype=np.int64)
    anchors = np.zeros((2, C, 2))
    anchor_x = np.zeros(C, dtype=np.int64)
    inner = np.zeros((2, C))
    F = len(free)
    record_of = {node: j for j, node in enumerate(free.tolist())}
    margin = IDLE_MARGIN * (max_lengths - min_lengths)
    ground_margin = IDLE_MARGIN * ground_scale
    n = len(members)
    partners: list[list[int]] = [[] for _ in range(C)]
    held = np.zeros(C, dtype=bool)
    accumulated = np.zeros(C, dtype=np.int64)
    first_guide = n + len(rigid)

    def partners_at(body, k: int, itself=None) -> tuple[list[int], bool]:
        """The member rows of truss k's joints at ``body``, and whether one of its rigid
        members or guides (but ``itself``) holds it (its joints: members first, then rigid
        members, guides)."""
        rows, holds = [], False
        for i, other in enumerate(all_joints[k]):
            if other is not itself and body in (other.a, other.b):
                if i < n:
                    rows.append(row_of[chipmunk.address(other._constraint)])
                else:
                    holds = True
        return rows, holds

    for k, joints in enumerate(ground_joints):
        for j, joint in enumerate(joints):
            row = row_of[chipmunk.address(joint._constraint)]
            ground[row] = True
            records[1, row] = k * F + j
            anchors[0, row] = joint.anchor_a
            anchor_x[row] = pymunk_state.anchor_address(joint)
            (accumulated[row],) = pymunk_state.warm_start_addresses([joint], [])
            # its length is the node's height over its anchor
            inner[:, row] = GROUND_ANCHOR_DEPTH + ground_margin[j], math.inf
            partners[row], held[row] = partners_at(all_bodies[k][j], k)
    guide = np.zeros(C, dtype=bool)
    guide_normal = np.zeros((C, 2))
    guide_line = np.zeros((3, C))  # offset, low and high end
    for k, joints in enumerate(all_joints):
        record_of_body = {id(body): k * F + j for j, body in enumerate(all_bodies[k])}
        for joint in joints[n:first_guide]:  # a rigid member's pin: its ends' records (-1: fixed)
            row = row_of[chipmunk.address(joint._constraint)]
            records[:, row] = record_of_body.get(id(joint.a), -1), record_of_body.get(id(joint.b), -1)
        for joint in joints[first_guide:]:
            row = row_of[chipmunk.address(joint._constraint)]
            guide[row] = True
            records[1, row] = record_of_body[id(joint.b)]
            j = records[1, row] - k * F
            # (its impulse is a cpVect: its y follows its x)
            (accumulated[row], _) = pymunk_state.warm_start_addresses([joint], [])
            nx, ny = guide_normal[row] = pymunk_state.groove_normal(joint)
            (ax, ay), (bx, by) = joint.groove_a, joint.groove_b  # (on the static body: in the space)
            guide_line[:, row] = ax * nx + ay * ny, ax * ny - ay * nx, bx * ny - by * nx
            # its node's member rows and ground row; a rigid member there holds it always, and
            # _hold_lone_guided_nodes resolves only a groove as the batch builds it (on the static
            # body, anchored at its node's centre, with the batch's settings; read here, once)
            partners[row], holds = partners_at(joint.b, k, itself=joint)
            held[row] = holds or not (joint.a is space.static_body and joint.anchor_b == (0.0, 0.0)
                                      and joint.max_force == math.inf and joint.max_bias == math.inf
                                      and joint.error_bias == JOINT_ERROR_BIAS)
            if ground_joints[k]:
                partners[row].append(row_of[chipmunk.address(ground_joints[k][j]._constraint)])
    partner_start = np.cumsum([0] + [len(rows) for rows in partners]).astype(np.int64)
    partner_rows = np.array([row for rows in partners for row in rows], dtype=np.int64)
    for k, joints in enumerate(all_joints):
        for i, (ends, joint) in enumerate(zip(members.tolist(), joints[:len(members)], strict=True)):
            row = row_of[chipmunk.address(joint._constraint)]
            member[row] = True
            for side, node in enumerate(ends):
                if node in record_of:
                    records[side, row] = k * F + record_of[node]
                else:
                    anchors[side, row] = origins[k] + start_positions[node]
            inner[:, row] = min_lengths[i] + margin[i], max_lengths[i] - margin[i]
    for bodies in all_bodies:  # a joint's end is its body's position: no centre of gravity off it
        if any(tuple(body.center_of_gravity) != (0.0, 0.0) for body in bodies):
            raise RuntimeError("a node body's centre of gravity is off its position")
    elements = addresses.copy()
    words = np.array([0, elements.ctypes.data], dtype=np.int64)
    counts = words[:1].view(np.int32)
    counts[:] = C  # num and max
    return LimitJoints(slot, own, words.ctypes.data, words, counts, elements, addresses, member, ground,
                       records[0], records[1], anchors[0], anchors[1], anchor_x, inner[0], inner[1],
                       np.zeros(C, dtype=bool), partner_start, partner_rows, held, accumulated, guide,
                       np.flatnonzero(guide).astype(np.int64), guide_normal, guide_line[0], guide_line[1],
                       guide_line[2],
                       np.zeros(C, dtype=bool), np.zeros(C, dtype=bool), np.zeros(1, dtype=bool),
                       JOINT_ERROR_BIAS, GROUND_SLOP)

