"""The reference integrator and the accuracy benchmark.

The reference is checked against a conservation law it does not build in (energy, with
damping off and pressures held), and the simulator against the reference.
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import lsq_linear

from apam_gym.envs.apam_env import ApamEnv, start_pressures
from apam_gym.model.statics import member_geometry
from apam_gym.reports.bench import (
    PHASE_SECONDS,
    REFERENCE_VARIANTS,
    VECTOR_FRACTIONS,
    accuracy_rows,
    convergence_rows,
    reference_rows,
    scripted_commands,
    simulate,
)
from apam_gym.sim.reference import ReferenceSimulation
from apam_gym.sim.stability import MOTION_FRACTION
from apam_gym.sim.truss import GROUND_SLOP


def _held(env: ApamEnv, pressures: np.ndarray, steps: int) -> np.ndarray:
    return np.repeat(np.asarray(pressures, dtype=float)[None], steps, axis=0)


def test_reference_conserves_energy_without_damping():
    # Single mass on its guide, no damping, instantaneous chambers held constant: the
    # tension is conservative, so KE + U(L) + m g y is constant, with U = integral of T dL.
    env = ApamEnv("single", damping=0.0, tau_inner=0.0, tau_outer=0.0)
    scene = env.scene
    pressures = np.array([[2_000.0, 12_000.0]])
    reference = ReferenceSimulation(scene, env.pneumatics)
    steps = 40
    result = reference.run(pressures, _held(env, pressures, steps), np.zeros((steps, 2)))
    model = reference.models[0]
    mass = scene.nodes[scene.apex].mass
    base = np.array(scene.nodes[0].position)
    start = np.array(scene.nodes[scene.apex].position)

    def potential(position):
        length = float(np.linalg.norm(position - base))
        stored, _ = quad(lambda L: model.tension(L, *pressures[0]), float(np.linalg.norm(start - base)),
                         length, epsabs=1e-13, epsrel=1e-12)
        return stored + mass * 9.81 * position[1]

    velocities = result.velocities[:, scene.apex]
    positions = result.positions[:, scene.apex]
    energy = np.array([0.5 * mass * float(v @ v) + potential(p)
                       for p, v in zip(positions, velocities, strict=True)])
    assert positions[:, 1].max() - positions[:, 1].min() > 0.005  # it really moves
    swing = max(0.5 * mass * float(v @ v) for v in velocities)
    assert swing > 1e-4
    assert np.max(np.abs(energy - energy[0])) < 1e-7 * swing


@pytest.mark.parametrize("scene_name", ["single", "triangle", "tripod", "tower"])
def test_simulator_is_second_order_on_a_smooth_trajectory(scene_name):
    """Pressure changes away from the limits, damping on (``bench.convergence_rows``): the
    pymunk simulator's largest apex error against the reference falls 4x per doubling of
    the substeps. Measured on the triangle: 2.2e-5, 5.8e-6, 1.5e-6, 3.7e-7 m at 10, 20, 40,
    80 substeps (orders 1.96 to 1.99). pymunk's own spring damping, which damps the kick it
    applies, made the scheme first order (2.9e-4 m at 10 substeps, halving per doubling);
    so does a force evaluated at the wrong time. Where members meet their length limits
    the contact instants move with the substep and the error is not a clean power of it
    (the accuracy bench's tables). The tower's rigid chord (orders 2.22, 2.18, 2.09 to
    1.5e-6 m at 80) was first order (orders 1.02 to 1.10, 3.7e-5 m at 80) while its pin
    joint kept a length error that decayed at pymunk's bias rate (``RIGID_ERROR_BIAS``),
    and again, at orders 1.0 to 1.5, while the damping's free accelerations left out the
    chord's tension (``substep_kernels._rigid_tensions``)."""
    rows = convergence_rows(scene_name)
    assert all(row.failure is None for row in rows)
    orders = [row.order for row in rows[1:]]
    assert min(orders) >= 1.8, orders
    assert rows[-1].max_error < 2e-6


def test_scripted_trajectory_visits_the_extremes():
    env = ApamEnv("tripod")
    commands = scripted_commands(env.pneumatics, env.scene.time_step)
    lower, upper = env.pneumatics.lower, env.pneumatics.upper
    assert np.any(np.all(commands == lower, axis=(1, 2)))  # full vacuum inside, zero outside
    assert np.any(commands[:, :, 0] > commands[:, :, 1])  # inflated beam
    assert np.any(np.all(commands[:, :, 0] == lower[:, 0], axis=1)
                  & np.all(commands[:, :, 1] == upper[:, 1], axis=1))  # largest difference


# Adaptive RMS apex error on the bench's trajectory (python -m apam_gym.reports.bench accuracy),
# measured with its ground contacts: single 0.0115, triangle 0.0084, tripod 0.0079, tower
# 0.160 mm (docs/benchmarks/accuracy.md; with the Gershgorin frequency bound, at about 5 %
# more substeps: 0.0054, 0.0032, 0.0030, 0.10). The project's bound is 1 % of the RMS
# displacement and 0.5 mm; each scene is also held to 3x its measured error, so a
# regression by an order of magnitude fails long before the bound. The tower's error is
# its rocking on its taut limits (hundreds of impacts) and moves by up to 4x with any
# change of the integrator that leaves its order alone: its second-order rigid chord
# (RIGID_ERROR_BIAS, the chord's tension in the damping) took it from 0.045 to 0.160 mm
# (0.135 and 0.175 with each of its two parts alone) where the smooth trajectory's error
# fell 25x (tests' test_simulator_is_second_order_on_a_smooth_trajectory); it is held to
# the project's bound.
ADAPTIVE_ERROR_BOUND_MM = {"single": 0.035, "triangle": 0.025, "tripod": 0.024, "tower": 0.5}
# The vector env's world at its default (one substep length per scene, BatchWorld) on the
# same trajectory: single 0.019, triangle 0.028, tripod 0.020, tower 0.147 mm (0.104 with
# the first-order chord); held to 3x, and to the project's bound.
VECTOR_ERROR_BOUND_MM = {"single": 0.057, "triangle": 0.084, "tripod": 0.06, "tower": 0.44}


@pytest.mark.parametrize("scene_name", sorted(ADAPTIVE_ERROR_BOUND_MM))
def test_adaptive_mode_and_the_vector_env_meet_the_accuracy_target(scene_name):
    rows, facts = accuracy_rows(scene_name, repeats=1, fixed=())
    adaptive = next(row for row in rows if row.setting == "adaptive")
    assert adaptive.failure is None
    assert adaptive.rms_error <= 0.01 * facts["rms_displacement"]
    assert adaptive.rms_error <= 0.5e-3
    assert adaptive.rms_error <= ADAPTIVE_ERROR_BOUND_MM[scene_name] * 1e-3
    vector = next(row for row in rows if row.setting == "vector env")
    assert vector.failure is None
    assert vector.rms_error <= 0.01 * facts["rms_displacement"]
    assert vector.rms_error <= 0.5e-3
    assert vector.rms_error <= VECTOR_ERROR_BOUND_MM[scene_name] * 1e-3
    # the vector env at fractions of its count: rows of their own; the tower's count is
    # set by its accuracy, which half of it does not keep (2.5 mm measured, against the
    # bound of 0.5 mm)
    fewer = [row for row in rows if row.setting.startswith("vector env at ")]
    counts = [round(fraction * vector.substeps_per_step) for fraction in VECTOR_FRACTIONS]
    assert [row.setting for row in fewer] == [f"vector env at {count}" for count in counts]
    # every completed step at that count (a failed one is undone); the scenes other than
    # the tower have their count from the stability bound, so a fraction of it fails
    assert [row.substeps_per_step for row in fewer] == counts
    assert scene_name == "tower" or all("too few" in row.failure for row in fewer)
    if scene_name == "tower":
        half = fewer[0]
        assert half.failure is None and half.substeps_per_step == counts[0]
        assert half.rms_error > 0.5e-3


def test_free_fall_onto_the_ground_matches_the_closed_form():
    # Every chamber at 0 Pa from t = 0 (instantaneous chambers): no tension, no stiffness,
    # no damping, so the triangle's apex falls freely, y = y0 - g t^2 / 2, lands on the
    # ground at t* = sqrt(2 y0 / g) = 0.132 s and stays there (a perfectly inelastic,
    # frictionless contact; the members, 6 cm long there, stay off their limits). The
    # reference (an event and Moreau's impact) and the simulator (pymunk's contact) must
    # both follow it: an elastic bounce, a ground at the wrong height or a sticky one fail.
    env = ApamEnv("triangle", damping=0.0, tau_inner=0.0, tau_outer=0.0, inner_min=0.0)
    scene, pneumatics = env.scene, env.pneumatics
    zero = np.zeros((pneumatics.n, 2))
    commands = _held(env, zero, 15)
    loads = np.zeros((len(commands), 2))
    y0, g = scene.nodes[scene.apex].position[1], 9.81
    t = scene.time_step * np.arange(len(commands) + 1)
    expected = np.maximum(y0 - g * t**2 / 2, scene.ground)
    reference = ReferenceSimulation(scene, pneumatics).run(zero, commands, loads)
    np.testing.assert_allclose(reference.positions[:, scene.apex, 1], expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(reference.positions[:, scene.apex, 0], 0.0, atol=1e-12)
    assert reference.events == 1
    apex, _, failure = simulate(scene, pneumatics, commands, loads, start=zero)
    assert failure is None
    # pymunk's contact is soft: the apex arrives within one substep's motion of the ground
    # (the adaptive substep keeps that below MOTION_FRACTION of the stroke, 2.6e-5 m;
    # measured 5.3e-6 m), and the contact then removes the depth at its bias rate, 50/s:
    # not an elastic bounce, not a contact at the wrong height
    stroke = scene.apams[0].actuator.max_length - scene.apams[0].actuator.min_length
    np.testing.assert_allclose(apex[:, 1], expected, rtol=0, atol=MOTION_FRACTION * stroke)
    depth = -apex[8:, 1]
    # (to 2.8e-9 m after 8 steps: GROUND_SLOP plus the sag of the weight in a substep)
    assert np.all(depth >= 0) and np.all(np.diff(depth) < 0) and depth[-1] < 5 * GROUND_SLOP


@pytest.mark.parametrize("scene_name", ["triangle", "tripod", "tower"])
def test_bench_trajectory_lands_every_grounded_scene_on_its_ground(scene_name):
    # The accuracy bench measures the simulator with ground contact in play: in the
    # reference some free node rests on the ground (to within its contact slack) for many
    # steps, and the simulator's nodes never sink below it by more than its soft contact's
    # give (measured up to 1.1e-5 m in the bang-bang soaks).
    env = ApamEnv(scene_name)
    scene, pneumatics = env.scene, env.pneumatics
    commands = scripted_commands(pneumatics, scene.time_step)
    loads = np.zeros((len(commands), 2))
    reference = ReferenceSimulation(scene, pneumatics).run(start_pressures(pneumatics),
                                                           commands, loads)
    lowest = reference.positions[:, list(scene.free_nodes), 1].min(axis=1)
    assert lowest.min() >= scene.ground - 1e-11
    assert np.sum(lowest < scene.ground + 1e-9) >= 20


def test_limit_complementarity_is_the_bounded_least_squares_optimum():
    # The impact and contact problem w = A x + b (bilateral rows w = 0; a limit row either
    # holds, w_i = 0 with s_i x_i <= 0, or is free, x_i = 0 with s_i w_i <= 0) is the KKT
    # system of min 1/2 x'Ax + b'x with s_i x_i <= 0. With A = L L' that is the bounded
    # least-squares problem min |L'x + L^-1 b|, which scipy's lsq_linear solves on its own.
    rng = np.random.default_rng(7)
    for trial in range(200):
        dof, bilateral, limits = 6, int(rng.integers(0, 3)), int(rng.integers(1, 5))
        G = rng.normal(size=(bilateral + limits, dof))
        inverse_mass = rng.uniform(0.5, 20.0, size=dof)
        A = (G * inverse_mass) @ G.T
        b = rng.normal(size=len(A))
        signs = rng.choice([-1.0, 1.0], size=limits)
        x, held = ReferenceSimulation._complementarity(A, b, signs)
        L = np.linalg.cholesky(A)
        lower = np.concatenate([np.full(bilateral, -np.inf), np.where(signs > 0, -np.inf, 0.0)])
        upper = np.concatenate([np.full(bilateral, np.inf), np.where(signs > 0, 0.0, np.inf)])
        optimum = lsq_linear(L.T, -np.linalg.solve(L, b), bounds=(lower, upper),
                             method="bvls", tol=1e-14).x
        assert np.allclose(x, optimum, atol=1e-9 * (1 + np.max(np.abs(optimum)))), trial
        assert held == {i for i in range(limits) if abs(optimum[bilateral + i]) > 1e-9}, trial


def test_tower_lock_rocks_off_its_limits_and_the_simulator_follows():
    # The inflated-beam phase drives all five tower APAMs onto their taut limits. The
    # locking impacts are inelastic but not a rigid lock: Moreau's impact law lets the
    # lower bay's members spring off their limits again, and the truss rocks. pymunk's
    # velocity-level joints, an independent contact model, must follow that rocking.
    env = ApamEnv("tower")
    scene, pneumatics = env.scene, env.pneumatics
    per_phase = round(PHASE_SECONDS / scene.time_step)
    commands = scripted_commands(pneumatics, scene.time_step)[: 3 * per_phase]
    loads = np.zeros((len(commands), 2))
    reference = ReferenceSimulation(scene, pneumatics).run(start_pressures(pneumatics),
                                                           commands, loads)
    maximum = np.array([m.actuator.max_length for m in scene.apams])
    members = np.array([m.nodes for m in scene.apams])
    stretch = np.array([member_geometry(p, members)[0] / maximum for p in reference.positions])
    lock_phase = stretch[2 * per_phase + 1:]
    taut = np.abs(lock_phase - 1) < 1e-9
    assert np.all(np.any(taut, axis=0))  # every member reaches its taut limit
    first_taut = np.argmax(taut, axis=0)
    left_again = [np.min(lock_phase[k:, i]) for i, k in enumerate(first_taut)]
    assert min(left_again) < 0.95  # and one springs off it again: the truss rocks
    assert reference.events > 20
    apex, _, failure = simulate(replace(scene, substeps=400), pneumatics, commands, loads)
    assert failure is None
    error = np.linalg.norm(apex - reference.positions[:, scene.apex], axis=1)[2 * per_phase + 1:]
    assert np.sqrt(np.mean(error**2)) < 1e-3


def test_contact_releases_when_the_command_jumps_at_a_step_boundary():
    # Instantaneous chambers: the inflated beam holds the single APAM on its taut limit,
    # then the command switches to vacuum inside at an env-step boundary. The force on the
    # limit changes sign there, with no zero crossing inside a step for an event to find:
    # the reference must still release the member, which collapses onto its disk stack,
    # as the pymunk simulator (its own, independent contact handling) also finds.
    env = ApamEnv("single", tau_inner=0.0, tau_outer=0.0)
    scene, pneumatics = env.scene, env.pneumatics
    lower, upper = pneumatics.lower, pneumatics.upper
    beam = np.column_stack([upper[:, 0], lower[:, 1] + 0.25 * (upper[:, 1] - lower[:, 1])])
    vacuum = np.column_stack([lower[:, 0], upper[:, 1]])
    commands = np.concatenate([_held(env, beam, 20), _held(env, vacuum, 20)])
    loads = np.zeros((len(commands), 2))
    reference = ReferenceSimulation(scene, pneumatics).run(start_pressures(pneumatics),
                                                           commands, loads)
    actuator = scene.apams[0].actuator
    members = np.array([scene.apams[0].nodes])
    lengths = np.array([member_geometry(p, members)[0][0] for p in reference.positions])
    assert np.all(np.abs(lengths[5:21] - actuator.max_length) < 1e-9)  # held taut
    assert abs(lengths[-1] - actuator.min_length) < 1e-9  # released and collapsed
    apex, _, failure = simulate(scene, pneumatics, commands, loads)
    assert failure is None
    assert np.max(np.abs(apex[25:] - reference.positions[25:, scene.apex])) < 1e-4


def test_reference_is_converged_in_its_own_tolerances():
    # Tightening the integration tolerance or either contact tolerance by 10x or more
    # moves the reference's apex by far less than the simulator errors it is used to
    # measure (0.01 mm and up): its own error bar.
    rows = reference_rows("single")
    assert [row.variant for row in rows] == [variant for variant, _ in REFERENCE_VARIANTS]
    assert rows[0].max_difference == 0.0
    for row in rows[1:]:
        assert row.max_difference < 1e-7, row


def test_reference_rejects_bad_tolerances():
    env = ApamEnv("single")
    for settings, field in (({"rtol": 0.0}, "rtol"), ({"rest_speed": -1.0}, "rest_speed"),
                            ({"contact_slack": 1e-6}, "contact_slack"),
                            ({"atol": float("nan")}, "atol")):
        with pytest.raises(ValueError, match=field):
            ReferenceSimulation(env.scene, env.pneumatics, **settings)


def test_the_reference_and_the_pure_physics_need_no_pymunk():
    """The reference integrators and the pure physics modules (docs/architecture.md) import
    without pymunk: the references are independent checks of the pymunk worlds, and the
    member model, statics and the batch's compiled kernels are shared by both."""
    modules = ["sim.reference", "sim.bending_reference", "sim.contact_dynamics", "model.bending",
               "model.member_model", "model.actuator", "model.membrane", "model.pneumatics",
               "model.statics", "task.feasibility", "task.tracking", "sim.substep_kernels", "sim.apex_stiffness"]
    code = ("import sys\n" + "".join(f"import apam_gym.{name}\n" for name in modules)
            + "print('pymunk' in sys.modules)\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False"
