"""The batch's substep loop through pymunk's own API: the reference the compiled loop
(``batch_world._substeps``) is held to bit for bit (tests/test_vector_env.py)."""

from __future__ import annotations

import numpy as np
import pymunk

from apam_gym.model.pneumatics import relax_pressures
from apam_gym.sim.batch_world import BatchWorld
from apam_gym.sim.chipmunk import state as pymunk_state
from apam_gym.sim.joint_table import GROUND_ANCHOR_DEPTH, IDLE_MARGIN
from apam_gym.sim.substep_kernels import member_forces
from apam_gym.sim.truss import GROUND_SLOP, JOINT_ERROR_BIAS


def substeps_through_pymunks_api(world: BatchWorld, time_constant: np.ndarray, used: dict[str, int] | None = None):
    """``batch_world._substeps`` done with pymunk's own API, the way the batch did it
    before its loop was compiled: the pressure schedule from ``relax_pressures``,
    ``Space.step`` per substep, the member forces computed
    in a force callback (a zero spring's, which pymunk calls after its position update)
    from the positions pymunk reports and set as ``Body.force``; the projection, the
    landing and the frozen trusses written back through ``Body.position`` and
    ``Body.velocity``; each ground joint's anchor set under its node's coming position
    through ``SlideJoint.anchor_a``, and the ground's bias velocity written into the
    body's ``v_bias`` (which pymunk's API does not expose: through pymunk_state's checked
    view of the body). A ground joint whose node no other joint acts on in the coming
    substep (every member joint there inside its limits by ``IDLE_MARGIN``, no rigid
    member or guide) is made inert for that substep (its least length 0) and its node's
    velocity into the ground stopped after it, where the joint would have acted; a guide
    whose node no other joint acts on (its member joints and ground joint there inside
    their limits, no rigid member, the node between its groove's ends) is made inert
    (its warm start zeroed through pymunk_state's view of the joint, its ``max_force`` 0)
    and its node's velocity across the groove set to the joint's bias velocity after it.
    ``used`` counts the branches taken. Install it as the batch's ``substep_loop``."""
    used = {"projected": 0, "landed": 0, "frozen": 0} if used is None else used
    bodies = [body for truss in world.bodies for body in truss]
    spring = pymunk.DampedSpring(world.space.static_body, bodies[0], (0.0, 0.0), (0.0, 0.0), 0.0, 0.0, 0.0)
    world.space.add(spring)
    errors = []
    F = len(world.free)
    # (joint, body, its record, the body's memory) of every ground joint
    grounds = [(joint, world.bodies[k][j], k * F + j, pymunk_state._body(world.bodies[k][j]))
               for k, joints in enumerate(world.ground_joints) for j, joint in enumerate(joints)]
    bias_index = pymunk_state._BODY_BIAS
    memories = [pymunk_state._body(body) for body in bodies]
    row_of = {id(body): r for r, body in enumerate(bodies)}
    n = len(world.members)
    margin = IDLE_MARGIN * world.stroke

    def joints_at(k: int, body, itself=None) -> list | None:
        """(member joint, idle between) of truss k's joints (but ``itself``) at ``body``;
        None where a rigid member or guide holds it."""
        mine = [(other, world.min_lengths[i] + margin[i], world.max_lengths[i] - margin[i]) if i < n else None
                for i, other in enumerate(world.joints[k]) if other is not itself and body in (other.a, other.b)]
        return None if any(entry is None for entry in mine) else mine

    partners = [joints_at(k, world.bodies[k][j])  # per ground joint
                for k, joints in enumerate(world.ground_joints) for j in range(len(joints))]

    # per guide: (joint, its record, its normal, its line's offset, its memory, its partners:
    # (member or ground joint, idle between) at its node, None where a rigid member holds it)
    guides = []
    first_guide = n + len(world.rigid)
    for k, joints in enumerate(world.joints):
        for joint in joints[first_guide:]:
            j = world.bodies[k].index(joint.b)
            mine = joints_at(k, joint.b, itself=joint)
            if mine is not None and world.ground_joints[k]:
                mine.append((world.ground_joints[k][j],
                             GROUND_ANCHOR_DEPTH + IDLE_MARGIN * world._ground_scale[j], np.inf))
            nx, ny = pymunk_state.groove_normal(joint)
            words, index, _ = pymunk_state._joint(joint)
            guides.append((joint, k * F + j, (nx, ny), joint.groove_a.x * nx + joint.groove_a.y * ny,
                           (words, index), mine))

    def coming(body, anchor, predicted):
        """A joint end's position at the coming pre-step."""
        return tuple(anchor) if body.body_type == pymunk.Body.STATIC else predicted[row_of[id(body)]]

    def inside(joint, low, high, predicted):
        (ax, ay), (bx, by) = coming(joint.a, joint.anchor_a, predicted), coming(joint.b, joint.anchor_b, predicted)
        return low < np.sqrt((bx - ax) * (bx - ax) + (by - ay) * (by - ay)) < high

    def run(step_address, space_address, addresses, substeps, h, start_pressures, command, decay, pressures, load,
            external, previous_h, start_positions, records, row_guides, row_guided, kick_constants, arguments,
            limit_joints):
        ends = (np.arange(1, substeps + 1) * h)[:, None, None, None]
        ends[-1] = world.span  # (BatchWorld.advance's: an env step, or a part of one)
        schedule = relax_pressures(start_pressures[None], command[None], ends, time_constant)
        a = arguments
        origins, free, damped, fresh, frozen = a.origins, a.free_nodes, a.damped, a.fresh, a.frozen
        member_a, member_b, velocities = a.member_a, a.member_b, a.velocities
        min_lengths, max_lengths, ground_height, impact_acceleration = kick_constants
        has_ground = a.has_ground
        forces, overshoot, projected, landed = a.forces, a.overshoot, a.projected, a.landed
        history = {"h": previous_h, "substep": 0}

        def force(_, distance):
            try:
                for r, body in enumerate(bodies):
                    records[r] = (*body.position, *body.velocity)
                j, ph = history["substep"], history["h"]
                member_forces(records, pressures, load, external, h, ph if ph > 0 else 1.0, ph > 0, j == 0,
                              start_positions, arguments)
                if damped:
                    history["h"] = h
                for r, body in enumerate(bodies):
                    body.force = tuple(forces[r])
            except BaseException as error:  # pymunk would swallow it
                errors.append(error)
            return 0.0

        spring.force_func = force
        for j in range(substeps):
            pressures[:] = schedule[j]
            history["substep"] = j
            predicted = [(body.position.x + (body.velocity.x + memory[bias_index]) * h,
                          body.position.y + (body.velocity.y + memory[bias_index + 1]) * h)
                         for body, memory in zip(bodies, memories, strict=True)]
            alone = []
            for (joint, _, r, _), mine in zip(grounds, partners, strict=True):
                if np.isfinite(predicted[r][0]):  # under the position pymunk's update reaches
                    joint.anchor_a = (predicted[r][0], joint.anchor_a.y)
                if mine is not None and all(inside(other, low, high, predicted) for other, low, high in mine):
                    joint.min = 0.0
                    alone.append((joint, r))
            lone_guides = []
            for joint, r, (nx, ny), offset, (words, index), mine in guides:
                px, py = predicted[r]
                (ax, ay), (bx, by) = joint.groove_a, joint.groove_b
                first, last = ax * ny - ay * nx, bx * ny - by * nx
                if (mine is not None and first < px * ny - py * nx < last
                        and all(inside(other, low, high, predicted) for other, low, high in mine)):
                    words[index], words[index + 1] = 0.0, 0.0
                    joint.max_force = 0.0
                    lone_guides.append((joint, r, nx, ny, offset))
            world.space.step(h)
            for joint, r in alone:
                joint.min = GROUND_ANCHOR_DEPTH
                vx, vy = bodies[r].velocity
                if predicted[r][1] - joint.anchor_a.y < GROUND_ANCHOR_DEPTH and vy < 0:
                    used["alone"] = used.get("alone", 0) + 1
                    bodies[r].velocity = (vx, 0.0)
            rate = -(1.0 - JOINT_ERROR_BIAS ** h) / h
            for joint, r, nx, ny, offset in lone_guides:
                used["guide alone"] = used.get("guide alone", 0) + 1
                joint.max_force = np.inf
                px, py = predicted[r]
                bias = rate * (px * nx + py * ny - offset)
                vx, vy = bodies[r].velocity
                change = bias - (vx * nx + vy * ny)
                bodies[r].velocity = (vx + change * nx, vy + change * ny)
            assert not errors, errors
            if landed.any() or overshoot.any():
                used["projected"] += 1
                for r, body in enumerate(bodies):
                    body.position = tuple(projected[r])
                    if landed[r]:
                        used["landed"] += 1
                        vx, vy = body.velocity
                        if row_guided[r]:
                            if (vx * row_guides[r, 0] + vy * row_guides[r, 1]) * row_guides[r, 1] < 0:
                                vx, vy = 0.0, 0.0
                        elif vy < 0:
                            vy = 0.0
                        body.velocity = (vx, vy)
            coefficient = 1.0 - JOINT_ERROR_BIAS ** h
            for joint, body, r, memory in grounds:  # cpArbiterPreStep's bias of the contact
                depth = body.position.y - (joint.anchor_a.y + GROUND_ANCHOR_DEPTH)
                if not frozen[r // F] and depth + GROUND_SLOP < 0:
                    used["ground bias"] = used.get("ground bias", 0) + 1
                    memory[bias_index + 1] = -coefficient * (depth + GROUND_SLOP) / h
            for k in np.flatnonzero(frozen).tolist():
                used["frozen"] += 1
                for f, node in enumerate(free.tolist()):
                    body = bodies[k * F + f]
                    body.angle, body.angular_velocity = 0.0, 0.0
                    body.position = tuple(start_positions[k, node] + origins[k])
                    body.velocity = (0.0, 0.0)
            if j == 0:  # World._start_leapfrog for the trusses placed anew
                for k in np.flatnonzero(fresh & ~frozen).tolist():
                    mine = bodies[k * F:(k + 1) * F]
                    X = world.positions[k].copy()
                    kicks = np.zeros_like(X)
                    for node, body in zip(free.tolist(), mine, strict=True):
                        X[node] = np.array(body.position) - origins[k]
                        kicks[node] = np.array(body.velocity) - velocities[k, node]
                    landing = h * impact_acceleration
                    delta = X[member_b] - X[member_a]
                    L = np.hypot(delta[:, 0], delta[:, 1])
                    along = np.abs(np.sum(delta * (kicks[member_b] - kicks[member_a]), axis=1)) / np.where(L > 0, L, 1)
                    outside = ((L < min_lengths) | (L > max_lengths)) & (L > 0)
                    grounded = (X[free, 1] <= ground_height) & (np.abs(kicks[free, 1]) > landing)
                    if np.any(outside & (along > landing)) or (has_ground and np.any(grounded)):
                        continue
                    used["started"] = used.get("started", 0) + 1
                    for node, body in zip(free.tolist(), mine, strict=True):
                        x, y = body.position
                        body.position = (x + h * kicks[node, 0] / 2, y + h * kicks[node, 1] / 2)
                        vx, vy = body.velocity
                        body.velocity = (vx + kicks[node, 0] / 2, vy + kicks[node, 1] / 2)
        return history["h"]

    return run
