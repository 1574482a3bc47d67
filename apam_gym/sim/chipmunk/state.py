"""The step-to-step state of a pymunk space that pymunk does not let a copy keep.

Why this module exists: a world pickles by rebuilding its pymunk space (pymunk cannot
pickle a space whose bodies the compiled loop writes through) and setting the node
positions and velocities. But
pymunk's solver (Munk2D, a Chipmunk 7 fork) carries more from one step to the next, and
a copy that loses it continues differently in the last bits (1e-21 to 1e-14 m after a few
steps of a truss resting on a joint):

- every joint's accumulated impulse, its warm start: the next step first applies it
  scaled by ``dt / dt_previous``, then iterates from it (PinJoint and SlideJoint
  ``jnAcc``, GrooveJoint ``jAcc``). pymunk exposes only its magnitude
  (``Constraint.impulse``), and its own pickle of a constraint drops it;
- the space's step counter (``stamp``, which ages cached contacts) and its last step
  length (``curr_dt``: while it is 0, as in a fresh space, every warm start is dropped);
- each body's bias velocity (``v_bias``, ``w_bias``): the contacts' position correction,
  applied by the next step's position update;
- the cached arbiters (contact warm starts, by contact), and which of them took part in
  the last step (those are reset to "normal" at the next step; the others keep their
  "cached" state, which decides whether a contact made again applies its warm start).

``save(space)`` returns all of it as plain data (picklable), ``restore(space, state)``
writes it into a space rebuilt in the same way (same bodies, constraints and shapes, in
the same order), after positions and velocities are set.

The joint, body and space structs are opaque in pymunk's cffi declarations, so their
fields are read and written at the offsets of Munk2D's struct layouts (its public header
``chipmunk/chipmunk_structs.h``; 64-bit, double precision). Every access first checks
that layout against the values pymunk's API reports for the same object (a joint's
bodies, anchors, distance or limits, error bias, and ``|jnAcc|`` = ``impulse``; a body's
mass, position and velocity; the space's settings, counters, body and constraint
arrays), and raises ``LayoutError`` where they differ: a pymunk whose layout changed
refuses to copy a world instead of silently corrupting its state. The arbiter struct is
declared in pymunk's cffi definitions and is accessed by field name.
"""

from __future__ import annotations

import math
from typing import Any

import pymunk
from pymunk._chipmunk import ffi, lib

from apam_gym.sim.chipmunk import layout as chipmunk

__all__ = ["LayoutError", "anchor_address", "constraint_array", "groove_normal", "restore", "save",
           "warm_start_addresses"]


class LayoutError(RuntimeError):
    """pymunk's memory layout is not the one this module was written for."""


# -- Munk2D struct layouts (chipmunk_structs.h), in units of 8 bytes -------------------
# struct cpConstraint: klass, space, a, b, next_a, next_b (pointers 0-5), maxForce 6,
# errorBias 7, maxBias 8, collideBodies 9 (cpBool + padding), preSolve, postSolve,
# userData (10-12): 13 words, then the joint's own fields.
_CONSTRAINT_A, _CONSTRAINT_B = 2, 3
_MAX_FORCE, _ERROR_BIAS, _MAX_BIAS = 6, 7, 8
_HEADER = 13
# struct cpPinJoint: anchorA, anchorB, dist, r1, r2, n, nMass, jnAcc, bias
_PIN = {"anchor_a": _HEADER, "anchor_b": _HEADER + 2, "distance": _HEADER + 4,
        "accumulated": _HEADER + 12}
# struct cpSlideJoint: anchorA, anchorB, min, max, r1, r2, n, nMass, jnAcc, bias
_SLIDE = {"anchor_a": _HEADER, "anchor_b": _HEADER + 2, "min": _HEADER + 4,
          "max": _HEADER + 5, "accumulated": _HEADER + 13}
# struct cpGrooveJoint: grv_n, grv_a, grv_b, anchorB, grv_tn, clamp, r1, r2, k (2x2), jAcc,
# bias
_GROOVE = {"normal": _HEADER, "groove_a": _HEADER + 2, "groove_b": _HEADER + 4, "anchor_b": _HEADER + 6,
           "accumulated": _HEADER + 19}
# struct cpBody: apam_gym.sim.chipmunk.layout's byte offsets (the one statement of its layout), in words
_BODY_MASS, _BODY_POSITION, _BODY_VELOCITY, _BODY_ANGLE, _BODY_BIAS = (
    offset // 8 for offset in (chipmunk.MASS, chipmunk.POSITION, chipmunk.VELOCITY, chipmunk.ANGLE,
                               chipmunk.VELOCITY_BIAS))
# struct cpSpace: iterations (int) 0, gravity 1-2, damping 3, idleSpeedThreshold 4,
# sleepTimeThreshold 5, collisionSlop 6, collisionBias 7, collisionPersistence (uint) 8,
# userData 9, stamp (uint) 10, curr_dt 11, dynamicBodies 12, staticBodies, rousedBodies,
# sleepingComponents, shapeIDCounter 16, staticShapes, dynamicShapes, constraints 19,
# arbiters 20 (struct cpArray: int num, int max, void **arr)
_SPACE_STAMP, _SPACE_DT, _SPACE_BODIES, _SPACE_IDS = 10, 11, 12, 16
_SPACE_CONSTRAINTS, _SPACE_ARBITERS = 19, 20
# struct cpArbiter's value fields (declared in pymunk's cdef, so accessed by name; those
# this pymunk declares); its contacts and shapes are saved apart
_ARBITER_FIELDS = tuple(
    name for name in ("e", "u", "surface_vr", "n", "swapped", "stamp", "state", "processCollision")
    if name in {field for field, _ in ffi.typeof("struct cpArbiter").fields})


def _address(pointer: Any) -> int:
    return int(ffi.cast("uintptr_t", pointer))


def _words(pointer: Any) -> Any:
    return ffi.cast("double *", pointer)


def _pointers(pointer: Any) -> Any:
    return ffi.cast("uintptr_t *", pointer)


def _same(value: float, expected: float) -> bool:
    return value == expected or (math.isnan(value) and math.isnan(expected))


def _check(condition: bool, what: str) -> None:
    if not condition:
        raise LayoutError(
            f"pymunk {pymunk.version}: {what} does not read back as pymunk reports it, so "
            "its memory layout is not the Munk2D layout apam_gym/sim/chipmunk/state.py was "
            "written for (pymunk 7.4): a world cannot be copied exactly with this pymunk"
        )


def _check_fields(words: Any, fields: dict[str, int], constraint: pymunk.Constraint,
                  name: str) -> None:
    for attribute, index in fields.items():
        if attribute in ("accumulated", "normal"):  # (not in pymunk's view; groove_normal checks the normal)
            continue
        value = getattr(constraint, attribute)
        if isinstance(value, tuple):  # a Vec2d
            _check(_same(words[index], value[0]) and _same(words[index + 1], value[1]),
                   f"{name}.{attribute}")
        else:
            _check(_same(words[index], value), f"{name}.{attribute}")


def _joint(constraint: pymunk.Constraint) -> tuple[Any, int, int]:
    """The constraint's memory as doubles, the index of its accumulated impulse and its
    size (1 or 2), after checking the layout against pymunk's view of it."""
    name = type(constraint).__name__
    raw = constraint._constraint
    words, pointers = _words(raw), _pointers(raw)
    _check(pointers[_CONSTRAINT_A] == _address(constraint.a._body)
           and pointers[_CONSTRAINT_B] == _address(constraint.b._body), f"{name} bodies")
    _check(_same(words[_MAX_FORCE], constraint.max_force)
           and _same(words[_ERROR_BIAS], constraint.error_bias)
           and _same(words[_MAX_BIAS], constraint.max_bias), f"{name} settings")
    if isinstance(constraint, pymunk.PinJoint):
        fields, size = _PIN, 1
    elif isinstance(constraint, pymunk.SlideJoint):
        fields, size = _SLIDE, 1
    elif isinstance(constraint, pymunk.GrooveJoint):
        fields, size = _GROOVE, 2
    else:
        raise NotImplementedError(f"saving the warm start of a {name} is not implemented")
    _check_fields(words, fields, constraint, name)
    index = fields["accumulated"]
    if size == 1:
        magnitude = abs(words[index])
    else:  # cpvlength
        magnitude = math.sqrt(words[index] * words[index] + words[index + 1] * words[index + 1])
    # NaN alike: a truss that blew up leaves NaN impulses, which a reset then clears
    _check(_same(magnitude, constraint.impulse), f"{name} accumulated impulse")
    return words, index, size


def _body(body: pymunk.Body) -> Any:
    words = _words(body._body)
    position, velocity = body.position, body.velocity
    _check(_same(words[_BODY_MASS], body.mass) and _same(words[_BODY_ANGLE], body.angle)
           and _same(words[_BODY_POSITION], position.x) and _same(words[_BODY_POSITION + 1], position.y)
           and _same(words[_BODY_VELOCITY], velocity.x) and _same(words[_BODY_VELOCITY + 1], velocity.y),
           "a body")
    return words


def _array(pointer: int) -> list[int]:
    """The elements of a struct cpArray (int num, int max, void **arr)."""
    header = ffi.cast("int *", pointer)
    num, size = header[0], header[1]
    _check(0 <= num <= size, "a space's array")
    arr = ffi.cast("uintptr_t **", pointer)[1]
    return [arr[i] for i in range(num)]


def _space(space: pymunk.Space) -> tuple[Any, Any]:
    """The space's memory as doubles and as pointers, after checking the layout."""
    raw = space._space
    words, pointers, ints = _words(raw), _pointers(raw), ffi.cast("unsigned int *", raw)
    gravity = space.gravity
    _check(ints[0] == space.iterations and words[1] == gravity.x and words[2] == gravity.y
           and _same(words[3], space.damping) and _same(words[4], space.idle_speed_threshold)
           and _same(words[5], space.sleep_time_threshold)
           and _same(words[6], space.collision_slop) and _same(words[7], space.collision_bias)
           and ints[2 * 8] == space.collision_persistence
           and ints[2 * _SPACE_STAMP] == lib.cpSpaceGetTimestamp(raw)
           and _same(words[_SPACE_DT], space.current_time_step)
           and pointers[_SPACE_IDS] == lib.cpSpaceGetShapeIDCounter(raw), "the space")
    bodies = {_address(b._body) for b in space.bodies if b.body_type != pymunk.Body.STATIC}
    _check(set(_array(pointers[_SPACE_BODIES])) == bodies, "the space's bodies")
    constraints = [_address(c._constraint) for c in space.constraints]
    _check(sorted(_array(pointers[_SPACE_CONSTRAINTS])) == sorted(constraints),
           "the space's constraints")
    return words, pointers


def constraint_array(space: pymunk.Space) -> tuple[int, int, list[int]]:
    """Where the space keeps its constraints for cpSpaceStep, after checking its layout
    (``_space``, which also checks the array holds pymunk's constraints of the space): the
    address of its ``constraints`` pointer, the address of the struct cpArray it points
    at, and the cpConstraint addresses in that array's order, the order cpSpaceStep runs
    them in. (BatchWorld's substep loop points the space at an array of its own.)"""
    _, pointers = _space(space)
    return (_address(space._space) + 8 * _SPACE_CONSTRAINTS, int(pointers[_SPACE_CONSTRAINTS]),
            _array(pointers[_SPACE_CONSTRAINTS]))


def _cached_arbiters(space: pymunk.Space) -> list[Any]:
    return space._get_arbiters()


def _value(cdata: Any) -> Any:
    if isinstance(cdata, (int, float)):
        return cdata
    return (cdata.x, cdata.y)  # struct cpVect


def _set_value(target: Any, name: str, value: Any) -> None:
    if isinstance(value, tuple):
        field = getattr(target, name)
        field.x, field.y = value
    else:
        setattr(target, name, value)


_CONTACT_FIELDS = tuple(name for name, _ in ffi.typeof("struct cpContact").fields)


def save(space: pymunk.Space) -> dict[str, Any]:
    """The space's warm starts, step counter and length, bias velocities and cached
    arbiters (module docstring), as plain data."""
    if space.sleep_time_threshold != math.inf:
        raise NotImplementedError("saving a space whose bodies can sleep is not implemented")
    _, pointers = _space(space)
    raw = space._space
    shapes = list(space.shapes)
    index = {_address(shape._shape): i for i, shape in enumerate(shapes)}
    active = _array(pointers[_SPACE_ARBITERS])
    arbiters = {_address(arbiter): arbiter for arbiter in _cached_arbiters(space)}
    _check(set(active) <= set(arbiters), "the space's active arbiters")
    saved = []
    for address in active + [a for a in arbiters if a not in set(active)]:
        arbiter = arbiters[address]
        contacts = [{name: _value(getattr(arbiter.contacts[i], name)) for name in _CONTACT_FIELDS}
                    for i in range(arbiter.count)]
        saved.append({
            "shapes": (index[_address(arbiter.a)], index[_address(arbiter.b)]),
            "contacts": contacts,
            **{name: _value(getattr(arbiter, name)) for name in _ARBITER_FIELDS},
        })
    joints = []
    for constraint in space.constraints:
        if isinstance(constraint, pymunk.DampedSpring):  # recomputed every step
            joints.append(())
            continue
        words, i, size = _joint(constraint)
        joints.append(tuple(words[i + k] for k in range(size)))
    return {
        "stamp": lib.cpSpaceGetTimestamp(raw),
        "dt": space.current_time_step,
        "shape_ids": [lib.cpShapeGetHashID(shape._shape) for shape in shapes],
        "shape_counter": lib.cpSpaceGetShapeIDCounter(raw),
        "joints": joints,
        "biases": [tuple(_body(body)[_BODY_BIAS + k] for k in range(3))
                   for body in space.bodies],
        "arbiters": saved,
        "active": len(active),
    }


def restore(space: pymunk.Space, state: dict[str, Any]) -> None:
    """Write ``save``'s state into a space built as the saved one was, after its bodies'
    positions and velocities are set, before it steps."""
    if space.sleep_time_threshold != math.inf:
        raise NotImplementedError("restoring a space whose bodies can sleep is not implemented")
    _, pointers = _space(space)
    raw = space._space
    shapes, constraints, bodies = list(space.shapes), list(space.constraints), list(space.bodies)
    if (len(constraints) != len(state["joints"]) or len(bodies) != len(state["biases"])
            or [lib.cpShapeGetHashID(shape._shape) for shape in shapes] != state["shape_ids"]
            or lib.cpSpaceGetShapeIDCounter(raw) != state["shape_counter"]):
        raise ValueError("the space was not built as the saved one: its bodies, constraints "
                         "or shapes differ")
    if _array(pointers[_SPACE_ARBITERS]) or _cached_arbiters(space):
        raise ValueError("restore needs a space that has not stepped")
    lib.cpSpaceSetTimestamp(raw, state["stamp"])
    lib.cpSpaceSetCurrentTimeStep(raw, state["dt"])
    for constraint, accumulated in zip(constraints, state["joints"], strict=True):
        if isinstance(constraint, pymunk.DampedSpring):
            continue
        words, i, size = _joint(constraint)
        if size != len(accumulated):
            raise ValueError("the space was not built as the saved one: its constraints differ")
        for k, value in enumerate(accumulated):
            words[i + k] = value
        _joint(constraint)  # |jnAcc| reads back as pymunk's impulse
    for body, bias in zip(bodies, state["biases"], strict=True):
        words = _body(body)
        for k, value in enumerate(bias):
            words[_BODY_BIAS + k] = value
    for saved in state["arbiters"]:
        a, b = saved["shapes"]
        arbiter = lib.cpArbiterNew(shapes[a]._shape, shapes[b]._shape)
        arbiter.count = len(saved["contacts"])
        contacts = lib.cpContactArrAlloc(arbiter.count)
        for i, contact in enumerate(saved["contacts"]):
            for name, value in contact.items():
                _set_value(contacts[i], name, value)
        arbiter.contacts = contacts  # copied into the space's buffer, then freed
        lib.cpSpaceAddCachedArbiter(raw, arbiter)  # also looks up its collision handlers
        for name in _ARBITER_FIELDS:
            _set_value(arbiter, name, saved[name])
    # cpSpaceAddCachedArbiter lists every arbiter as taking part in the last step; only
    # the first `active` did (save puts them first).
    arbiters = ffi.cast("int *", pointers[_SPACE_ARBITERS])
    _check(arbiters[0] == len(state["arbiters"]), "the space's active arbiters")
    arbiters[0] = state["active"]


def warm_start_addresses(constraints: list[pymunk.Constraint], bodies: list[pymunk.Body]) -> list[int]:
    """The addresses of the doubles that hold what a fresh space does not have: every
    joint's accumulated impulse (its warm start) and every body's bias velocities
    (``v_bias``, ``w_bias``), after checking each struct's layout. A batch zeroes a truss's
    when it places the truss anew (a reset, ``chipmunk.clear_words``) among others that go
    on, whose joints would otherwise warm-start the new episode with the old one's
    impulses."""
    addresses = []
    for constraint in constraints:
        words, index, size = _joint(constraint)
        addresses += [_address(words + index + k) for k in range(size)]
    for body in bodies:
        words = _body(body)
        addresses += [_address(words + _BODY_BIAS + k) for k in range(3)]
    return addresses


def groove_normal(joint: pymunk.GrooveJoint) -> tuple[float, float]:
    """A ``GrooveJoint``'s groove normal as pymunk keeps it (``grv_n``, the perpendicular of
    its groove's direction, in its body ``a``'s frame), after checking the joint's layout:
    ``BatchWorld``'s loop resolves a guide alone at its node with it."""
    if not isinstance(joint, pymunk.GrooveJoint):
        raise TypeError(f"groove_normal takes a GrooveJoint, got a {type(joint).__name__}")
    words, _, _ = _joint(joint)
    nx, ny = words[_GROOVE["normal"]], words[_GROOVE["normal"] + 1]
    (ax, ay), (bx, by) = joint.groove_a, joint.groove_b
    length = math.hypot(bx - ax, by - ay)
    _check(abs(nx + (by - ay) / length) <= 1e-12 and abs(ny - (bx - ax) / length) <= 1e-12,
           "GrooveJoint normal")
    return nx, ny


def anchor_address(joint: pymunk.SlideJoint) -> int:
    """The address of the x of a ``SlideJoint``'s first anchor (``anchor_a``, in its body
    ``a``'s frame), after checking the joint's layout: ``BatchWorld``'s loop moves a
    ground joint's anchor under its node before every substep."""
    if not isinstance(joint, pymunk.SlideJoint):
        raise TypeError(f"anchor_address takes a SlideJoint, got a {type(joint).__name__}")
    words, _, _ = _joint(joint)
    return _address(words + _SLIDE["anchor_a"])
