"""pymunk's bodies and its step from compiled code: the batch's substep loop without Python.

``BatchWorld`` steps its space many times per env step, and between two of pymunk's steps
it reads every body, computes every member force and writes them back. Through Python
(``pymunk.batch`` and a force callback) those calls cost far more than the physics at
small batches (``python -m apam_gym.reports.bench speed``: 30 us per truss-substep at one truss
that way, 10 us with this module). This module lets a numba function do it all: it
reads and writes the fields of pymunk's ``cpBody`` structs in place and calls
``cpSpaceStep`` through its address.

Munk2D (the Chipmunk2D that pymunk 7 is built on) declares its structs private and pymunk
exposes them as opaque, so the field offsets below are Munk2D's ``chipmunk_structs.h``
and ``check_layout`` proves them on the running pymunk before any use: it writes every
field through pymunk's API and reads it back from memory, and it checks the one field no
API sets, the contact solver's bias velocity, through a contact's correction (see there).
A pymunk whose layout differs is refused with an error, never misread.

The compiled side sees plain integers: the address of ``cpSpaceStep``, of the space and of
every body. ``load``, ``store`` and ``space_step`` are numba intrinsics that turn them into
memory accesses and a call, so the functions that use them can be cached.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic
from pymunk._chipmunk import ffi, lib

__all__ = [
    "ANGLE",
    "ANGULAR_VELOCITY",
    "FORCE",
    "LAYOUT",
    "MASS",
    "POSITION",
    "TORQUE",
    "TRANSFORM",
    "VELOCITY",
    "VELOCITY_BIAS",
    "address",
    "body_addresses",
    "check_layout",
    "clear_words",
    "layout_mismatches",
    "load",
    "load_int",
    "load_word",
    "place_body",
    "set_word",
    "space_step",
    "space_step_address",
    "store",
    "store_word",
    "write_bodies",
]

# Byte offsets of cpBody's fields (Munk2D's chipmunk_structs.h, 64-bit, double precision:
# two function pointers, then m, m_inv, i, i_inv, cog, p, v, f, a, w, t, transform,
# userData, v_bias, w_bias). apam_gym.sim.chipmunk.state reads the same struct at these.
MASS = 16  # cpFloat m
POSITION = 64  # cpVect p
VELOCITY = 80  # cpVect v
FORCE = 96  # cpVect f: summed into the velocity update, cleared after it
ANGLE = 112  # cpFloat a, then w (angular velocity) at 120
ANGULAR_VELOCITY = 120
TORQUE = 128  # cpFloat t: summed into the spin update, cleared after it
TRANSFORM = 136  # cpTransform (a, b, c, d, tx, ty): body.position reads tx, ty
VELOCITY_BIAS = 192  # cpVect v_bias: the contacts' position correction, spent by the next step


@intrinsic
def load(typingctx, where):
    """The float64 at address ``where`` (an integer)."""
    def codegen(context, builder, signature, args):
        return builder.load(builder.inttoptr(args[0], ir.DoubleType().as_pointer()))
    return types.float64(types.int64), codegen


@intrinsic
def store(typingctx, where, value):
    """Write the float64 ``value`` at address ``where``."""
    def codegen(context, builder, signature, args):
        builder.store(args[1], builder.inttoptr(args[0], ir.DoubleType().as_pointer()))
        return context.get_dummy_value()
    return types.void(types.int64, types.float64), codegen


@intrinsic
def load_int(typingctx, where):
    """The C int (int32) at address ``where``, as an int64."""
    def codegen(context, builder, signature, args):
        value = builder.load(builder.inttoptr(args[0], ir.IntType(32).as_pointer()))
        return builder.sext(value, ir.IntType(64))
    return types.int64(types.int64), codegen


@intrinsic
def load_word(typingctx, where):
    """The int64 at address ``where`` (a pointer, say)."""
    def codegen(context, builder, signature, args):
        return builder.load(builder.inttoptr(args[0], ir.IntType(64).as_pointer()))
    return types.int64(types.int64), codegen


@intrinsic
def store_word(typingctx, where, value):
    """Write the int64 ``value`` at address ``where``."""
    def codegen(context, builder, signature, args):
        builder.store(args[1], builder.inttoptr(args[0], ir.IntType(64).as_pointer()))
        return context.get_dummy_value()
    return types.void(types.int64, types.int64), codegen


@intrinsic
def space_step(typingctx, function, space, dt):
    """Call ``cpSpaceStep(space, dt)`` through the function's address."""
    def codegen(context, builder, signature, args):
        pointer = ir.IntType(8).as_pointer()
        step_type = ir.FunctionType(ir.VoidType(), [pointer, ir.DoubleType()])
        builder.call(builder.inttoptr(args[0], step_type.as_pointer()),
                     [builder.inttoptr(args[1], pointer), args[2]])
        return context.get_dummy_value()
    return types.void(types.int64, types.int64, types.float64), codegen


def address(pointer) -> int:
    """The address a cffi pointer holds, as an integer."""
    return int(ffi.cast("uintptr_t", pointer))


def set_word(where: int, value: int) -> None:
    """Write the pointer-sized ``value`` at address ``where``, from Python."""
    ffi.cast("uintptr_t *", where)[0] = value


def space_step_address() -> int:
    return address(ffi.addressof(lib, "cpSpaceStep"))


def body_addresses(bodies) -> np.ndarray:
    """(R,) int64 addresses of the cpBody structs behind pymunk bodies."""
    return np.array([address(body._body) for body in bodies], dtype=np.int64)


@njit(cache=True)
def place_body(where, x, y):
    """A body's position, as ``cpBodySetPosition`` sets it for a body whose centre of
    gravity is its origin and whose angle is zero: ``p`` and the transform's translation."""
    store(where + POSITION, x)
    store(where + POSITION + 8, y)
    store(where + TRANSFORM + 32, x)
    store(where + TRANSFORM + 40, y)


@njit(cache=True)
def write_bodies(bodies, state):
    """Body ``bodies[r]`` to position ``state[r, :2]`` and velocity ``state[r, 2:]``, its
    angle and spin zeroed (the nodes never turn; a truss that blew up leaves NaN in them
    through its joints' impulses, and pymunk places a body through its rotation)."""
    for r in range(bodies.shape[0]):
        where = bodies[r]
        store(where + ANGLE, 0.0)
        store(where + ANGULAR_VELOCITY, 0.0)
        store(where + TRANSFORM, 1.0)
        store(where + TRANSFORM + 8, 0.0)
        store(where + TRANSFORM + 16, 0.0)
        store(where + TRANSFORM + 24, 1.0)
        place_body(where, state[r, 0], state[r, 1])
        store(where + VELOCITY, state[r, 2])
        store(where + VELOCITY + 8, state[r, 3])


@njit(cache=True)
def clear_words(addresses):
    """Zero the float64 at every address of ``addresses`` (any shape)."""
    for where in addresses.ravel():
        store(where, 0.0)


@njit(cache=True)
def _read_field(where, offset, out):
    out[0] = load(where + offset)
    out[1] = load(where + offset + 8)


_checked: bool = False
# every offset above, by the name layout_mismatches checks it under
LAYOUT = {"mass": MASS, "position": POSITION, "velocity": VELOCITY, "force": FORCE, "angle": ANGLE,
          "torque": TORQUE, "transform": TRANSFORM, "velocity bias": VELOCITY_BIAS}


def check_layout() -> None:
    """Prove the offsets on the running pymunk (once per process), or raise RuntimeError
    naming every field that does not read back (``layout_mismatches``)."""
    global _checked
    if _checked:
        return
    mismatches = layout_mismatches(LAYOUT)
    if mismatches:
        raise RuntimeError(f"pymunk {pymunk.version} lays out its bodies differently from what "
                           f"apam_gym.sim.chipmunk.layout knows: " + "; ".join(mismatches))
    _checked = True


def layout_mismatches(offsets: dict[str, int]) -> list[str]:
    """What does not read back at ``offsets`` (byte offsets of cpBody's fields by name, as
    in ``LAYOUT``), an empty list where all do.

    Every field set through pymunk's API must read back from memory at its offset (the
    mass's pair: mass and inverse; the angle's: angle and angular velocity; the
    torque's: angular velocity and torque; the transform's rotation and translation, which
    pymunk derives from angle and position),
    and a state written by ``write_bodies`` must read back through the API. The bias
    velocity has no API: a circle pressed into a static segment deeper than the space's
    ``collision_slop`` gets one from its contact's correction, and the next step must
    move the body by exactly ``(v + v_bias) dt`` (cpBodyUpdatePosition), the prediction
    the batch's compiled loop makes."""
    space = pymunk.Space()
    space.gravity = (0.0, 0.0)
    body = pymunk.Body(2.0, math.inf)
    body.position = (0.25, -1.5)
    body.velocity = (0.5, -0.75)
    body.force = (3.0, 4.0)
    body.angle = 0.125
    body.angular_velocity = -0.625
    body.torque = 1.75
    circle = pymunk.Circle(body, 0.3)
    ground = pymunk.Segment(space.static_body, (-1.0, -1.55), (1.0, -1.55), 0.0)
    space.add(body, circle, ground)
    where = address(body._body)
    pair = np.empty(2)
    mismatches = []
    rotation = (math.cos(body.angle), math.sin(body.angle))
    for name, shift, expected in (
            ("mass", 0, (body.mass, 1.0 / body.mass)), ("position", 0, body.position),
            ("velocity", 0, body.velocity), ("force", 0, body.force),
            ("angle", 0, (body.angle, body.angular_velocity)), ("torque", -8, (body.angular_velocity, body.torque)),
            ("transform", 0, rotation), ("transform", 16, (-rotation[1], rotation[0])),  # a, b; c, d
            ("transform", 32, body.position)):  # tx, ty: what cpBodyGetPosition reads
        _read_field(where, offsets[name] + shift, pair)
        if tuple(pair.tolist()) != tuple(expected):
            mismatches.append(f"{name} at {offsets[name]}: read {tuple(pair.tolist())} at +{shift}, "
                              f"pymunk has {tuple(expected)}")
    body.angle = 0.0
    body.angular_velocity = 0.0
    body.force = (0.0, 0.0)
    body.torque = 0.0
    write_bodies(np.array([where], dtype=np.int64), np.array([[0.0, -1.5, 0.0, 0.0]]))
    if tuple(body.position) != (0.0, -1.5) or tuple(body.velocity) != (0.0, 0.0):
        mismatches.append(f"a written state read back as {tuple(body.position)}, {tuple(body.velocity)}")
    dt = 0.01
    space.step(dt)  # the circle overlaps the segment by 25 cm, past collision_slop: a bias
    _read_field(where, offsets["velocity bias"], pair)
    bias = pair.copy()
    p, v = np.array(body.position), np.array(body.velocity)
    space.step(dt)
    moved = tuple((np.array(body.position) - p).tolist())
    expected = tuple(((p + (v + bias) * dt) - p).tolist())
    if not bias[1] > 0 or moved != expected:
        mismatches.append(f"velocity bias at {offsets['velocity bias']}: read {tuple(bias.tolist())}, the step "
                          f"moved the body by {moved}, (v + v_bias) dt is {expected}")
    return mismatches
