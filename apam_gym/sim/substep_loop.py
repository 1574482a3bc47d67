"""The batch's compiled substep loop: one call per env step for every truss of a
``BatchWorld`` (``_substeps``), and the compiled helpers it runs between pymunk's steps.

How it reaches pymunk (where a force callback per member would cost a Python call per
member and substep):

- **One compiled loop per env step for the whole batch** (``_substeps``). Before each of
  pymunk's substeps it reads every node body's position, velocity and contact bias
  velocity in place (``apam_gym.sim.chipmunk.layout``), computes the positions pymunk's position
  update is about to reach, every truss's member forces there in one compiled call
  (``substep.member_forces``), and writes them as body forces; then it calls
  ``cpSpaceStep`` itself. pymunk moves every body first and sums the body forces into
  the velocities after its constraints' pre-step, so the forces are evaluated at the
  new positions, as per-member force callbacks would evaluate them, and the scheme is
  the same leapfrog: bit for bit what a force callback inside pymunk's step gives
  (tests/sim/test_substep_loop.py), without a Python call per substep. pymunk moves no
  position after that, so the same call also projects an overshooting truss onto its
  limits, and the loop writes those positions back once the substep is done.
- **An idle length limit is left out of pymunk's step.** A member's ``SlideJoint`` acts
  only while its length is outside its limits: inside them pymunk's pre-step zeroes its
  impulse and direction, and its impulses are then exactly zero, yet pymunk still pays
  its pre-step (a ``pow`` among it) and its solver iterations every substep. The loop
  hands pymunk's step an array of the space's constraints without every member joint
  that was inside its limits at the last substep and will be inside them, by more than
  ``IDLE_MARGIN`` of its stroke, at the positions this substep's pre-step reads
  (``_select_joints``): the step does the same arithmetic on every body, in the same
  order, as with all of them (tests/sim/test_substep_loop.py holds the loop to pymunk's own
  API bit for bit). Most member joints are idle most of the time.
- **The ground is a joint under every free node** (``ground_joint``), not pymunk's
  contact shapes. pymunk's contact of a circle with a segment costs it about 0.3 us a
  node-substep (its collision detection, arbiter bookkeeping and contact solve): more
  than half of a triangle's substep when its apex rests on the ground, as it mostly does
  in training. The joint is the same constraint: a ``SlideJoint`` from an anchor
  ``GROUND_ANCHOR_DEPTH`` under the node to the node, acting while the node is below the
  ground (the contact's overlap) on its vertical velocity alone (the loop moves the anchor
  under the node's position before each substep, so the joint is vertical to the last
  bit: frictionless), without position correction of its own (``max_bias`` 0): the loop
  corrects a depth below ``GROUND_SLOP`` as the contact does, by a bias velocity that the
  next position update spends (``v_bias``, the contact's split impulse, at the collision
  bias rate). The node comes to rest a slop deep, inside the joint's reach, as on the
  contact. A joint above the ground is idle and left out of the step like a member's; a
  joint on the ground whose node no other joint acts on in the substep (its members'
  joints idle, no rigid member or guide) is left out too, and the loop stops the node's
  velocity into the ground itself, which is what pymunk's iterations do with a
  constraint alone (``_stop_lone_ground_nodes``): a grounded truss whose members are
  inside their limits, as in training they mostly are, then costs pymunk's solver
  nothing.
- **A guide alone is the loop's too.** A guide's ``GrooveJoint`` acts in every state, on
  the velocity across its groove; where no other joint acts at its node in the substep
  (its members' and ground joints idle, no rigid member, the node between the groove's
  ends) it is left out of pymunk's step, and the loop sets that velocity to the joint's
  bias velocity, which is what pymunk's iterations reach with it alone
  (``_hold_lone_guided_nodes``): the single's mass, whose member is mostly inside its
  limits, then costs pymunk's solver nothing either.
- **One substep length for the batch, fixed per scene.** ``substeps = 0`` (the default)
  takes ``ceil(time_step * omega_scene / BATCH_STABILITY)`` equal substeps per env step
  (``RIGID_BATCH_STABILITY`` with rigid members),
  ``omega_scene`` a bound on the largest natural frequency the scene can reach in any
  state (every length between its limits, every pressure within the chamber limits:
  ``scene_omega_bound``). Every truss is then stable in every state, so none makes the
  others take more substeps, and none fails for want of them. The margin was chosen on
  the accuracy bench (``python -m apam_gym.reports.bench accuracy`` prints the row): a fixed
  count leaves contact timing to the projection, where the adaptive substeps
  (``AdaptiveWorld``) shorten near a limit.
- **A failure stays with its truss.** A truss whose state turns non-finite is frozen
  at its step's start for the rest of the step (its forces zero, its bodies held), so that
  the shared space never sees a NaN, and reported failed; ``check`` names the failures of
  the others (a limit's joint or the ground given way, the workspace left:
  ``failure_reason``).
- **A truss placed anew starts afresh**: its first substep from its true
  velocities, then the leapfrog's missing half kick from that substep's measured kick,
  the member damping integrated exactly in it (``_start_leapfrog``).

"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from apam_gym.sim.chipmunk import layout as chipmunk
from apam_gym.sim.joint_table import GROUND_ANCHOR_DEPTH
from apam_gym.sim.substep_kernels import kick_was_impact, member_forces, record_kicks, truss_checks


@njit(cache=True, nogil=True, error_model="numpy")
def _substeps(step_address, space_address, bodies, substeps, h, start_pressures, command, decay, pressures, load,
              external, previous_h, start_positions, records, row_guides, row_guided, kick_constants,
              force_arguments, limit_joints):
    """One env step of the batch: ``substeps`` of pymunk's steps of length ``h``, the
    member forces of each computed at its new positions (``substep.member_forces``), in
    compiled code throughout. The chambers relax exactly toward ``command`` from
    ``start_pressures`` (``relax_pressures``, its factors ``decay``): each substep applies
    the pressures of its end time, left in ``pressures`` (N, n, 2).

    pymunk's step moves every body first (``p += (v + v_bias) h``, cpBodyUpdatePosition)
    and sums the body forces into the velocities after its constraints' pre-step, so the
    forces written before the step at the positions it is about to reach are the forces
    of the leapfrog at the new positions; pymunk moves no position after that, so a truss
    projected onto its limits (``member_forces``'s ``projected``) is written back after the
    step. A node found below the ground's slack (``landed``), projected onto it, keeps no
    velocity into it (a guided node none along its guide). Before each step every ground
    joint's anchor moves under its node (``_place_ground_anchors``); after it, a node
    deeper than the slop gets the contact's bias velocity (``_correct_ground_depths``).
    A truss ``member_forces`` froze is held at its step's start, at rest. A truss placed
    anew (``fresh``) takes its first substep from its true velocities and then gets the
    leapfrog's missing half kick (``_start_leapfrog``). Each
    step runs the space's
    constraints without the idle member and ground joints (``_select_joints``: the space
    points at ``limit_joints``'s array for the loop, at its own again after it), and
    resolves the ground joints and guides it left out for being alone
    (``_stop_lone_ground_nodes``, ``_hold_lone_guided_nodes``).
    Returns the damping history's substep length (``previous_h``; negative: none)."""
    a = force_arguments  # (named once here: a reference-counted read per use in the loop)
    origins, free_nodes, member_a, member_b, has_ground, damped = (a.origins, a.free_nodes, a.member_a, a.member_b,
                                                                   a.has_ground, a.damped)
    fresh, frozen, positions, velocities = a.fresh, a.frozen, a.positions, a.velocities
    forces, overshoot, projected, landed = a.forces, a.overshoot, a.projected, a.landed
    min_lengths, max_lengths, ground_height, impact_acceleration = kick_constants
    R, F = bodies.shape[0], free_nodes.shape[0]
    N, n = command.shape[0], command.shape[1]
    # only a space as the batch built it: its own array in place, holding its C constraints
    # (a constraint added since, such as the speed bench's springs, runs with all the others)
    C = limit_joints.addresses.shape[0]
    select = (chipmunk.load_word(limit_joints.slot) == limit_joints.own
              and chipmunk.load_int(limit_joints.own) == C)
    if select:
        chipmunk.store_word(limit_joints.slot, limit_joints.header)
    limit_joints.idle[:] = False  # (a state written between steps may have moved any joint)
    limit_joints.alone[:] = False  # (none without the selection: pymunk then runs every joint)
    for j in range(substeps):
        for k in range(N):
            for i in range(n):
                for c in range(2):
                    start, goal = start_pressures[k, i, c], command[k, i, c]
                    relaxed = goal + (start - goal) * decay[j, i, c]
                    pressures[k, i, c] = min(max(relaxed, min(start, goal)), max(start, goal))
        for r in range(R):
            where = bodies[r]
            vx, vy = chipmunk.load(where + chipmunk.VELOCITY), chipmunk.load(where + chipmunk.VELOCITY + 8)
            records[r, 0] = chipmunk.load(where + chipmunk.POSITION) + (
                vx + chipmunk.load(where + chipmunk.VELOCITY_BIAS)) * h
            records[r, 1] = chipmunk.load(where + chipmunk.POSITION + 8) + (
                vy + chipmunk.load(where + chipmunk.VELOCITY_BIAS + 8)) * h
            records[r, 2], records[r, 3] = vx, vy
        has_previous = previous_h > 0
        history_h = previous_h if has_previous else 1.0
        first = j == 0
        member_forces(records, pressures, load, external, h, history_h, has_previous, first, start_positions,
                      force_arguments)
        if damped:
            previous_h = h
        for r in range(R):
            chipmunk.store(bodies[r] + chipmunk.FORCE, forces[r, 0])
            chipmunk.store(bodies[r] + chipmunk.FORCE + 8, forces[r, 1])
        _place_ground_anchors(records, limit_joints)
        if select:
            _select_joints(records, limit_joints)
        chipmunk.space_step(step_address, space_address, h)
        _stop_lone_ground_nodes(records, bodies, limit_joints)
        _hold_lone_guided_nodes(records, bodies, h, limit_joints)
        if landed.any() or overshoot.any():
            for r in range(R):
                where = bodies[r]
                chipmunk.place_body(where, projected[r, 0], projected[r, 1])
                if landed[r]:
                    vx, vy = chipmunk.load(where + chipmunk.VELOCITY), chipmunk.load(where + chipmunk.VELOCITY + 8)
                    if row_guided[r]:
                        along = vx * row_guides[r, 0] + vy * row_guides[r, 1]
                        if along * row_guides[r, 1] < 0:
                            vx, vy = 0.0, 0.0
                    elif vy < 0:
                        vy = 0.0
                    chipmunk.store(where + chipmunk.VELOCITY, vx)
                    chipmunk.store(where + chipmunk.VELOCITY + 8, vy)
        _correct_ground_depths(bodies, frozen, F, h, limit_joints)
        for k in range(frozen.shape[0]):
            if frozen[k]:
                for f in range(F):
                    node, r = free_nodes[f], k * F + f
                    records[r, 0] = start_positions[k, node, 0] + origins[k, 0]
                    records[r, 1] = start_positions[k, node, 1] + origins[k, 1]
                    records[r, 2], records[r, 3] = 0.0, 0.0
                chipmunk.write_bodies(bodies[k * F:(k + 1) * F], records[k * F:(k + 1) * F])
        if j == 0:
            for k in range(N):
                if fresh[k] and not frozen[k]:
                    _start_leapfrog(bodies[k * F:(k + 1) * F], origins[k], velocities[k], free_nodes, member_a,
                                    member_b, min_lengths, max_lengths, has_ground, ground_height,
                                    h * impact_acceleration, h, positions[k].copy())
    if select:
        chipmunk.store_word(limit_joints.slot, limit_joints.own)
    return previous_h


@njit(cache=True)
def _place_ground_anchors(records, joints):
    """Every ground joint's anchor under its node's position at ``records`` (what the
    step's pre-step will read), so that the joint is vertical to the last bit. A
    non-finite position (a truss ``member_forces`` froze) leaves the anchor where it
    was: the anchor is on the static body, whose spin pymunk moves by the anchor's lever
    arm times the joint's impulse, zero or not (``0 * NaN``), and through the static
    body a NaN reaches every truss. With its node's position NaN the joint is inert."""
    for c in range(joints.addresses.shape[0]):
        if joints.ground[c]:
            x = records[joints.record_b[c], 0]
            if math.isfinite(x):
                chipmunk.store(joints.anchor_x[c], x)


@njit(cache=True)
def _stop_lone_ground_nodes(records, bodies, joints):
    """The ground joints ``_select_joints`` left to the loop (``alone``: every member joint
    at the node inside its limits by ``IDLE_MARGIN`` at ``records``, no other joint at
    it), resolved as pymunk's solver resolves one constraint on its own: where the joint
    acts (its node below the ground at ``records``, the positions its pre-step reads),
    the node's velocity into the ground stops (to rounding the same velocity pymunk's
    iterations reach: the first solves it, the others apply nothing). A resting node
    whose members are all inside their limits, as the training's grounded trusses
    mostly are, then costs pymunk nothing."""
    for c in range(joints.addresses.shape[0]):
        if joints.alone[c] and joints.ground[c]:
            r = joints.record_b[c]
            if records[r, 1] - joints.anchor_a[c, 1] < GROUND_ANCHOR_DEPTH:
                where = bodies[r] + chipmunk.VELOCITY + 8
                if chipmunk.load(where) < 0:
                    chipmunk.store(where, 0.0)


@njit(cache=True)
def _hold_lone_guided_nodes(records, bodies, h, joints):
    """The guides ``_select_joints`` left to the loop (``alone``: every member joint and the
    ground joint at the node inside their limits by ``IDLE_MARGIN`` at ``records``, no
    rigid member there, the node between the groove's ends), resolved as pymunk's solver
    resolves a GrooveJoint on its own (on the static body, anchored at its node body's
    centre): the node's velocity across the groove becomes the joint's bias velocity,
    which pulls it back onto the groove's line from where the pre-step finds it
    (``records``) at the joint's error bias, ``-(1 - joint_error_bias ** h) / h`` times its
    distance off the line; along the groove it keeps its velocity. (pymunk's first
    iteration reaches this, to rounding, from any warm start; the others apply nothing.)
    A guided node whose member is inside its limits, as the single's mostly is, then
    costs pymunk nothing."""
    if joints.guide_rows.shape[0] == 0:
        return
    rate = -(1.0 - math.pow(joints.joint_error_bias, h)) / h
    for c in joints.guide_rows:
        if joints.alone[c]:
            r = joints.record_b[c]
            nx, ny = joints.guide_normal[c, 0], joints.guide_normal[c, 1]
            bias = rate * (records[r, 0] * nx + records[r, 1] * ny - joints.guide_offset[c])
            where = bodies[r] + chipmunk.VELOCITY
            vx, vy = chipmunk.load(where), chipmunk.load(where + 8)
            change = bias - (vx * nx + vy * ny)
            chipmunk.store(where, vx + change * nx)
            chipmunk.store(where + 8, vy + change * ny)


@njit(cache=True)
def _correct_ground_depths(bodies, frozen, F, h, joints):
    """pymunk's contact position correction for the ground joints (which have none of
    their own): a node deeper than ``ground_slop`` below the ground at the end of the
    substep gets the bias velocity cpArbiterPreStep gives its contact,
    ``-(1 - joint_error_bias ** h) * (depth + slop) / h`` up (the contact's split
    impulse: the next position update spends it, no velocity keeps it), so it comes to
    rest a slop deep, inside the joint's reach. A frozen truss is held as it is."""
    bias = 1.0 - math.pow(joints.joint_error_bias, h)
    for c in range(joints.addresses.shape[0]):
        if joints.ground[c]:
            r = joints.record_b[c]
            if frozen[r // F]:
                continue
            where = bodies[r]
            depth = chipmunk.load(where + chipmunk.POSITION + 8) - (joints.anchor_a[c, 1] + GROUND_ANCHOR_DEPTH)
            if depth + joints.ground_slop < 0:
                chipmunk.store(where + chipmunk.VELOCITY_BIAS + 8, -bias * (depth + joints.ground_slop) / h)


@njit(cache=True)
def _select_joints(records, joints):
    """The constraints pymunk's coming step runs, into ``joints.elements`` in the space's
    order: all but the idle member and ground joints, those inside their limits by
    ``IDLE_MARGIN`` (a ground joint's node above the ground) at ``records``' positions
    (what the step's pre-step will read) and at the last substep's. Such a joint's last
    pre-step found it inside, so its impulse and direction are zero and stay so; the
    pre-step it skips would find it inside again; with a zero direction its cached
    impulse and its iterations apply nothing (SlideJoint's ``applyImpulse`` returns at
    once; its cached impulse adds +0.0 to the velocities,
    which changes none but a -0.0, and a node's velocity is never -0.0 unless gravity
    has a -0.0 component). What the skipped pre-step would have written besides (its
    anchors, mass and bias) is written again by the next pre-step that runs it before
    anything reads it, and ``pymunk_state`` saves only the impulse. The batch's joints
    carry no pre- or post-solve callbacks and its space does not sleep
    (``BatchWorld._build_limit_joints``), the two other things a left-out joint would
    miss.

    A ground joint that would run is left out too where nothing else acts at its node in
    the coming step (``alone``: every member joint there inside its limits by
    ``IDLE_MARGIN`` at ``records``, which its pre-step then finds inactive; no rigid
    member or guide there; no shapes in the space, whose contacts could act on it, as
    the batch builds none): the loop resolves it (``_stop_lone_ground_nodes``), and its
    accumulated impulse is zeroed, so that the step that next runs it starts it without a
    warm start from before the loop took it over. So is a guide where nothing else acts
    at its node (its member joints and its ground joint there inside their limits by
    ``IDLE_MARGIN`` at ``records``, no rigid member there, its node strictly between its
    groove's ends at ``records``, where pymunk's pre-step finds the groove unclamped):
    ``_hold_lone_guided_nodes`` resolves it. A rigid member's pin or a guide with an end
    whose state is not finite is left out altogether (its truss is frozen and written
    back after the step): those joints have no inactive branch, and the NaN would reach
    the static body."""
    C = joints.addresses.shape[0]
    for c in range(C):
        run = True
        if not (joints.member[c] or joints.ground[c]):
            # a rigid member's pin or a guide: left out where an end's state is not finite (its
            # truss is frozen, and written back after the step), for unlike a SlideJoint it has
            # no inactive branch, and its NaN impulse on the static body (times a zero inverse
            # mass, 0 * NaN) would reach every truss
            for r in (joints.record_a[c], joints.record_b[c]):
                if r >= 0 and not (math.isfinite(records[r, 0]) and math.isfinite(records[r, 1])):
                    run = False
        else:
            a, b = joints.record_a[c], joints.record_b[c]
            if joints.ground[c]:  # its anchor under its node (_place_ground_anchors)
                length = records[b, 1] - joints.anchor_a[c, 1]
            else:
                ax, ay = (records[a, 0], records[a, 1]) if a >= 0 else (joints.anchor_a[c, 0], joints.anchor_a[c, 1])
                bx, by = (records[b, 0], records[b, 1]) if b >= 0 else (joints.anchor_b[c, 0], joints.anchor_b[c, 1])
                length = math.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
            inside = joints.inner_low[c] < length < joints.inner_high[c]
            run = not (inside and joints.idle[c])
            joints.idle[c] = inside
        joints.runs[c] = run
    count = 0
    for c in range(C):
        alone = False
        if joints.runs[c] and not joints.held[c] and not joints.contacts[0]:
            if joints.ground[c]:
                alone = True
            elif joints.guide[c]:  # and its node between the groove's ends (else pymunk clamps it there)
                r = joints.record_b[c]
                across = records[r, 0] * joints.guide_normal[c, 1] - records[r, 1] * joints.guide_normal[c, 0]
                alone = joints.guide_low[c] < across < joints.guide_high[c]
            if alone:
                for p in range(joints.partner_start[c], joints.partner_start[c + 1]):
                    if not joints.idle[joints.partner_rows[p]]:
                        alone = False
        joints.alone[c] = alone
        if alone:  # resolved by the loop, from a fresh warm start when it runs again
            chipmunk.store(joints.accumulated[c], 0.0)
            if joints.guide[c]:
                chipmunk.store(joints.accumulated[c] + 8, 0.0)
        elif joints.runs[c]:
            joints.elements[count] = joints.addresses[c]
            count += 1
    joints.counts[0] = count


@njit(cache=True, error_model="numpy")
def _finish_step(bodies, origins, free_nodes, positions, velocities, velocities_at_forces, member_a, member_b,
                 min_lengths, max_lengths, has_ground, ground_height, landing, kicks, kick_valid, ground_scale,
                 workspace, frozen, tolerance, finite, far, beyond, below):
    """The end of an env step, in one compiled call: every truss's state read from its
    bodies into ``positions``/``velocities`` (which held the last substep's, before its
    kick: ``velocities_at_forces`` is scratch), that substep's kick recorded
    (``record_kicks``) and the checks run (``truss_checks``, whose count of failing trusses
    it returns)."""
    F = free_nodes.shape[0]
    for k in range(positions.shape[0]):
        for f in range(F):
            velocities_at_forces[k, f, 0] = velocities[k, free_nodes[f], 0]
            velocities_at_forces[k, f, 1] = velocities[k, free_nodes[f], 1]
    _read_trusses(bodies, origins, free_nodes, positions, velocities)
    record_kicks(positions, velocities, velocities_at_forces, free_nodes, member_a, member_b, min_lengths,
                 max_lengths, has_ground, ground_height, landing, kicks, kick_valid)
    return truss_checks(positions, velocities, free_nodes, member_a, member_b, min_lengths, max_lengths,
                        has_ground, ground_height, ground_scale, workspace, frozen, tolerance, finite, far,
                        beyond, below)


@njit(cache=True)
def _read_trusses(bodies, origins, free_nodes, positions, velocities):
    """Every truss's free-node positions (relative to its origin) and velocities from its
    bodies (truss-major) into ``positions`` and ``velocities`` (N, nodes, 2)."""
    F = free_nodes.shape[0]
    for k in range(positions.shape[0]):
        for f in range(F):
            where, node = bodies[k * F + f], free_nodes[f]
            positions[k, node, 0] = chipmunk.load(where + chipmunk.POSITION) - origins[k, 0]
            positions[k, node, 1] = chipmunk.load(where + chipmunk.POSITION + 8) - origins[k, 1]
            velocities[k, node, 0] = chipmunk.load(where + chipmunk.VELOCITY)
            velocities[k, node, 1] = chipmunk.load(where + chipmunk.VELOCITY + 8)


@njit(cache=True, error_model="numpy")
def _start_leapfrog(bodies, origin, velocities_before, free_nodes, member_a, member_b, min_lengths, max_lengths,
                    has_ground, ground_height, landing, h, X):
    """After a truss's first substep, taken from its true velocities (``velocities_before``,
    nodes x 2): add the leapfrog's missing half kick, ``h kick / 2`` to the positions and
    ``kick / 2`` to the velocities, where the kick is the substep's velocity change with
    the member damping integrated exactly in it. A kick that
    was an impact (``substep.kick_was_impact``) is left as it is. (An undamped
    half kick of the free forces instead throws an overdamped light node at ``h F / 2 m``,
    where it should creep at ``F / c``.) ``X`` (nodes x 2) is scratch holding the fixed
    nodes' positions."""
    F = free_nodes.shape[0]
    kicks = np.zeros_like(X)
    for f in range(F):
        node, where = free_nodes[f], bodies[f]
        X[node, 0] = chipmunk.load(where + chipmunk.POSITION) - origin[0]
        X[node, 1] = chipmunk.load(where + chipmunk.POSITION + 8) - origin[1]
        kicks[node, 0] = chipmunk.load(where + chipmunk.VELOCITY) - velocities_before[node, 0]
        kicks[node, 1] = chipmunk.load(where + chipmunk.VELOCITY + 8) - velocities_before[node, 1]
    if kick_was_impact(X, kicks, free_nodes, member_a, member_b, min_lengths, max_lengths, has_ground,
                       ground_height, landing):
        return
    for f in range(F):
        node, where = free_nodes[f], bodies[f]
        chipmunk.place_body(where, chipmunk.load(where + chipmunk.POSITION) + h * kicks[node, 0] / 2,
                            chipmunk.load(where + chipmunk.POSITION + 8) + h * kicks[node, 1] / 2)
        chipmunk.store(where + chipmunk.VELOCITY, chipmunk.load(where + chipmunk.VELOCITY) + kicks[node, 0] / 2)
        chipmunk.store(where + chipmunk.VELOCITY + 8,
                       chipmunk.load(where + chipmunk.VELOCITY + 8) + kicks[node, 1] / 2)


