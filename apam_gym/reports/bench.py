"""Benchmark commands: error against run time of the simulator.

``python -m apam_gym.reports.bench accuracy`` runs, per scene, a scripted pressure trajectory
that visits the stiff region (cells near L0 under a large pressure difference) and the
extremes (an inflated beam pushing the actuator onto its taut limit, full vacuum inside
with zero outside collapsing it onto its disk stack, the largest pressure difference),
through the simulator at fixed substep counts and in the adaptive mode, and compares the
apex trajectory with the high-accuracy reference (``apam_gym.sim.reference``). It prints a
Markdown table per scene and writes a log-log plot (error on x, time on y).

Wall time is the minimum over several runs after a warm-up run (DiffEqDevTools'
work-precision convention), per simulated second; the real-time factor is simulated
time over wall time.

``python -m apam_gym.reports.bench reference`` runs the same trajectory through the reference
with each of its tolerances tightened in turn and prints how far the apex moves: the
error bar of the reference itself. ``python -m apam_gym.reports.bench regularisation`` prints
the force the taut-end regularisation removes. ``python -m apam_gym.reports.bench paper`` writes
the paper's figures from the model (``apam_gym.reports.paper``) and prints the numbers they assert.
``python -m apam_gym.reports.bench convergence`` prints the simulator's order of
convergence on a smooth trajectory.
``python -m apam_gym.reports.bench feasibility`` prints, per registered id, the apex stiffness
the chamber limits allow over its target disk for every load its task draws
(``apam_gym.task.feasibility``), against the id's stiffness goal range.
``python -m apam_gym.reports.bench speed`` prints, per registered id, env steps per second through
``gym.make`` and of ``env.unwrapped.step`` against the bare-pymunk floor at the same
substeps (``apam_gym.reports.speed``). ``python -m apam_gym.reports.bench bender-accuracy`` runs
the bending device against its scipy reference (``apam_gym.reports.bender_accuracy``).
``python -m apam_gym.reports.bench randomization`` prints the cost of domain randomisation: a
reset and a step with drawn robots, and with noise and delay, against none.
``python -m apam_gym.reports.bench threads`` prints the native vector env's steps per second
at 64 and 256 trusses on 1 to all cores' threads, against one thread timed beside it, and
what as many processes with an env of their own reach together against one alone
(``apam_gym.reports.threads``).

Every command takes ``--docs [PAGE]``: after printing, it writes what it printed into its
block ``<!-- bench:<command>:start -->`` ... ``<!-- bench:<command>:end -->`` of its docs page
(``DOCS_PAGES``, or PAGE), with the command and the date (``apam_gym.reports.docs_tables``).
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from apam_gym.envs.apam_env import ApamEnv, start_pressures
from apam_gym.model.actuator import Apam
from apam_gym.model.member_model import TAUT_MARGIN, member_model
from apam_gym.model.pneumatics import Pneumatics
from apam_gym.reports.docs_tables import add_docs_option, capture, check_block, command_line, write_block
from apam_gym.scene import Scene, available_scenes
from apam_gym.sim.adaptive_world import AdaptiveWorld
from apam_gym.sim.batch_world import BatchWorld
from apam_gym.sim.reference import ReferenceChatterError, ReferenceSimulation
from apam_gym.sim.single_truss import BatchedWorld
from apam_gym.task.feasibility import Truss
from apam_gym.task.feasibility_grid import FeasibilityGrid, feasibility_grid

__all__ = ["AccuracyRow", "ConvergenceRow", "ReferenceRow", "accuracy_rows", "adaptive_comparison",
           "convergence_rows", "main", "reference_rows", "scripted_commands"]

FIXED_SUBSTEPS = (1, 2, 5, 10, 20, 50, 100, 200, 400, 800)
# Fractions of the vector env's default substeps at which the accuracy table runs its world
# too (the rows "vector env at N"): what its count buys. The tower's count is set by its
# accuracy (RIGID_BATCH_STABILITY); the others' by stability, which a fraction fails.
VECTOR_FRACTIONS = (1 / 2, 2 / 3)
# The page whose block `bench:<command>` holds each command's output (`--docs`).
DOCS_PAGES = {
    "accuracy": "docs/benchmarks/accuracy.md",
    "regularisation": "docs/numerics.md",
    "reference": "docs/benchmarks/accuracy.md",
    "convergence": "docs/benchmarks/convergence.md",
    "paper": "docs/paper.md",
    "feasibility": "docs/feasibility.md",
    "speed": "docs/benchmarks/throughput.md",
    "randomization": "docs/benchmarks/throughput.md",
    "threads": "docs/benchmarks/throughput.md",
    "bender-accuracy": "docs/benchmarks/accuracy.md",
}
PHASE_SECONDS = 0.4


def scripted_commands(pneumatics: Pneumatics, time_step: float,
                      phase_seconds: float = PHASE_SECONDS) -> np.ndarray:
    """Commands (K, n, 2): every APAM runs through six phases together, then one alone.

    Phases: start pressures (p_in = 0, p_out mid-range); stiff near L0 (p_in at 3/4 of
    its maximum, p_out at its maximum: the rest length is close to L0 and the difference
    stiffens it); inflated beam (p_in maximum, p_out at 1/4: it pushes onto its taut
    limit); full vacuum inside with zero outside (collapse); the largest difference
    (vacuum inside, maximum outside); start pressures. All members together keep the
    symmetric scenes symmetric, so the trajectory does not hinge on which way a truss
    snaps through a singular configuration (a chaotic, ill-posed benchmark). Then the
    last APAM alone collapses (the others at their start pressures), which pulls the
    truss over onto its ground (the tripod's apex reaches it only this way; the triangle
    and the tower already in the collapse phase), and everything returns to the start.
    """
    lower, upper = pneumatics.lower, pneumatics.upper
    start = start_pressures(pneumatics)
    phases = [
        start,
        np.column_stack([0.75 * upper[:, 0], upper[:, 1]]),
        np.column_stack([upper[:, 0], lower[:, 1] + 0.25 * (upper[:, 1] - lower[:, 1])]),
        lower.copy(),
        np.column_stack([lower[:, 0], upper[:, 1]]),
        start,
        np.vstack([start[:-1], lower[-1:]]),
        start,
    ]
    per_phase = max(1, round(phase_seconds / time_step))
    return np.repeat(np.array(phases), per_phase, axis=0)


def _benchmark_trajectory(scene_name: str) -> tuple[Scene, Pneumatics, np.ndarray, np.ndarray]:
    """The scene, its pneumatics, the scripted commands and the (zero) apex loads."""
    env = ApamEnv(scene_name)
    scene, pneumatics = env.scene, env.pneumatics
    commands = scripted_commands(pneumatics, scene.time_step)
    return scene, pneumatics, commands, np.zeros((len(commands), 2))


def _run_reference(scene: Scene, pneumatics: Pneumatics, commands: np.ndarray,
                   loads: np.ndarray, **settings):
    """The reference run of the trajectory from the start pressures."""
    return ReferenceSimulation(scene, pneumatics, **settings).run(start_pressures(pneumatics),
                                                                  commands, loads)


def simulate(scene: Scene, pneumatics: Pneumatics, commands: np.ndarray,
             loads: np.ndarray, start: np.ndarray | None = None) -> tuple[np.ndarray, int, str | None]:
    """Apex positions (K+1, 2) of the pymunk simulator, total substeps, failure reason;
    from rest at the scene's positions and ``start`` pressures (default: the env's): at
    the scene's fixed ``substeps`` the default engine's world (``BatchedWorld``, as
    ``gym.make(..., substeps=N)``), at ``substeps = 0`` the adaptive one
    (``AdaptiveWorld``, ``integrator="adaptive"``)."""
    world = BatchedWorld(scene) if scene.substeps > 0 else AdaptiveWorld(scene)
    positions = np.array([node.position for node in scene.nodes])
    world.set_state(positions, np.zeros_like(positions),
                    start_pressures(pneumatics) if start is None else start)
    apex = [world.positions()[scene.apex]]
    substeps = 0
    for command, load in zip(commands, loads, strict=True):
        world.external_force = load
        report = world.step(command, pneumatics)
        substeps += report.substeps
        if report.failure is not None:
            return np.array(apex), substeps, report.failure
        apex.append(world.positions()[scene.apex])
    return np.array(apex), substeps, None


def simulate_batch(scene: Scene, pneumatics: Pneumatics, commands: np.ndarray,
                   loads: np.ndarray) -> tuple[np.ndarray, int, str | None]:
    """``simulate`` through the vector env's world (``BatchWorld``, one truss) at the
    scene's substeps (0: the batch's default): apex positions, total substeps of the
    steps completed (a failed step is undone, as the vector env undoes it), failure
    reason."""
    world = BatchWorld(scene, 1)
    positions = np.array([node.position for node in scene.nodes])
    world.set_state(np.arange(1), positions[None], np.zeros((1, *positions.shape)),
                    start_pressures(pneumatics)[None])
    apex = [world.positions[0, scene.apex].copy()]
    substeps = 0
    for command, load in zip(commands, loads, strict=True):
        taken, reasons = world.step(command[None], load[None], pneumatics)
        if reasons[0] is not None:
            return np.array(apex), substeps, reasons[0]
        substeps += taken
        apex.append(world.positions[0, scene.apex].copy())
    return np.array(apex), substeps, None


CONVERGENCE_SUBSTEPS = (10, 20, 40, 80)


@dataclass(frozen=True)
class ConvergenceRow:
    substeps: int
    max_error: float  # m
    order: float | None  # log2 of the error ratio to the previous row
    failure: str | None


def convergence_rows(scene_name: str, substeps: Sequence[int] = CONVERGENCE_SUBSTEPS
                     ) -> list[ConvergenceRow]:
    """Largest apex error against the reference at doubling fixed substeps, on a smooth
    trajectory: every APAM from p_in = 0, p_out = 10 kPa, the even members to (3, 14) kPa
    and the odd ones held for 0.3 s, then the other way round, damping on, no member
    reaching a limit; the observed order of each doubling."""
    env = ApamEnv(scene_name)
    scene, pneumatics = env.scene, env.pneumatics
    n = pneumatics.n
    start = np.column_stack([np.zeros(n), np.full(n, 10_000.0)])
    moved = np.array([[3_000.0, 14_000.0] if i % 2 == 0 else [0.0, 10_000.0] for i in range(n)])
    held = round(0.3 / scene.time_step)
    commands = np.concatenate([np.repeat(moved[None], held, axis=0),
                               np.repeat(np.roll(moved, 1, axis=0)[None], held, axis=0)])
    loads = np.zeros((len(commands), 2))
    reference = ReferenceSimulation(scene, pneumatics).run(start, commands, loads)
    rows: list[ConvergenceRow] = []
    for count in substeps:
        apex, _, failure = simulate(replace(scene, substeps=count), pneumatics, commands, loads, start)
        error = float(np.max(np.linalg.norm(apex - reference.positions[: len(apex), scene.apex], axis=1)))
        previous = rows[-1] if rows else None
        order = (math.log2(previous.max_error / error)
                 if previous and previous.failure is None and failure is None and error > 0 else None)
        rows.append(ConvergenceRow(count, error, order, failure))
    return rows


def _format_convergence_table(scene_name: str, rows: list[ConvergenceRow]) -> str:
    lines = [f"### {scene_name}", "", "| substeps | max apex error (m) | order |", "|---:|---:|---:|"]
    for row in rows:
        if row.failure is not None:
            lines.append(f"| {row.substeps} | failed: {row.failure} | - |")
        else:
            order = "-" if row.order is None else f"{row.order:.2f}"
            lines.append(f"| {row.substeps} | {row.max_error:.3g} | {order} |")
    return "\n".join(lines)


@dataclass(frozen=True)
class AccuracyRow:
    scene: str
    setting: str
    substeps_per_step: float
    rms_error: float  # m
    max_error: float  # m
    wall_per_simulated_second: float  # s
    failure: str | None

    @property
    def real_time_factor(self) -> float:
        return 1.0 / self.wall_per_simulated_second


def accuracy_rows(scene_name: str, repeats: int = 3, fixed: Sequence[int] = FIXED_SUBSTEPS,
                  vector_fractions: Sequence[float] = VECTOR_FRACTIONS) -> tuple[list[AccuracyRow], dict]:
    """Rows of the accuracy table of one scene, and facts about its reference run: the
    simulator at each ``fixed`` count and adaptive (``simulate``), the vector env's world at its default and at
    each of ``vector_fractions`` of its default count."""
    scene, pneumatics, commands, loads = _benchmark_trajectory(scene_name)
    started = time.perf_counter()
    try:
        reference = _run_reference(scene, pneumatics, commands, loads)
    except ReferenceChatterError as error:
        return [], {"reference_failure": str(error), "scene": scene_name}
    reference_seconds = time.perf_counter() - started
    reference_apex = reference.positions[:, scene.apex]
    displacement = reference_apex - reference_apex[0]
    facts = {
        "reference_seconds": reference_seconds,
        "reference_evaluations": reference.evaluations,
        "reference_events": reference.events,
        "rms_displacement": float(np.sqrt(np.mean(np.sum(displacement**2, axis=1)))),
        "simulated_seconds": len(commands) * scene.time_step,
    }
    rows = []
    default = BatchWorld(scene, 1).substeps_per_step()
    fractions = [("vector", max(round(fraction * default), 1)) for fraction in vector_fractions]
    for setting in [*fixed, 0, "vector", *fractions]:
        if setting == "vector":  # the vector env's world at its default (fixed per scene)
            def run(commands=commands, loads=loads):
                return simulate_batch(scene, pneumatics, commands, loads)
        elif isinstance(setting, tuple):  # ... and at a fixed count below it
            counted = replace(scene, substeps=setting[1])

            def run(commands=commands, loads=loads, counted=counted):
                return simulate_batch(counted, pneumatics, commands, loads)
        else:
            configured = replace(scene, substeps=setting)

            def run(commands=commands, loads=loads, configured=configured):
                return simulate(configured, pneumatics, commands, loads)
        run(commands[:5], loads[:5])  # warm-up
        times = []
        for _ in range(repeats):
            started = time.perf_counter()
            apex, substeps, failure = run()
            times.append(time.perf_counter() - started)
        if failure is None and np.all(np.isfinite(apex)):
            error = np.linalg.norm(apex - reference_apex, axis=1)
            rms, worst = float(np.sqrt(np.mean(error**2))), float(np.max(error))
        else:
            rms = worst = float("nan")
        rows.append(AccuracyRow(
            scene=scene_name,
            setting=(f"vector env at {setting[1]}" if isinstance(setting, tuple) else
                     {0: "adaptive", "vector": "vector env"}.get(setting, f"fixed {setting}")),
            substeps_per_step=substeps / max(len(apex) - 1, 1),
            rms_error=rms, max_error=worst,
            wall_per_simulated_second=min(times) / facts["simulated_seconds"],
            failure=failure,
        ))
    return rows, facts


def adaptive_comparison(rows: list[AccuracyRow]) -> tuple[AccuracyRow, AccuracyRow | None]:
    """The adaptive row and the cheapest fixed row at least as accurate (None if none is)."""
    adaptive = next(row for row in rows if row.setting == "adaptive")
    as_accurate = [row for row in rows if row.setting.startswith("fixed") and row.failure is None
                   and row.rms_error <= adaptive.rms_error]
    cheapest = min(as_accurate, key=lambda row: row.wall_per_simulated_second, default=None)
    return adaptive, cheapest


def _format_table(rows: list[AccuracyRow], facts: dict) -> str:
    lines = [
        f"### {rows[0].scene}: {facts['simulated_seconds']:.1f} s simulated, RMS apex "
        f"displacement {1e3 * facts['rms_displacement']:.2f} mm; reference "
        f"{facts['reference_evaluations']} evaluations, {facts['reference_events']} limit "
        f"events, {facts['reference_seconds']:.1f} s",
        "",
        "| setting | substeps/step | RMS error (mm) | max error (mm) | RMS / RMS displacement "
        "| wall time per sim. s (ms) | real-time factor |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for row in rows:
        if row.failure is not None:
            error_cells = f"failed: {row.failure} | - | -"
        else:
            error_cells = (f"{1e3 * row.rms_error:.4f} | {1e3 * row.max_error:.4f} | "
                           f"{100 * row.rms_error / facts['rms_displacement']:.3f} %")
        lines.append(f"| {row.setting} | {row.substeps_per_step:.1f} | {error_cells} | "
                     f"{1e3 * row.wall_per_simulated_second:.1f} | {row.real_time_factor:.1f} |")
    adaptive, cheapest = adaptive_comparison(rows)
    if adaptive.failure is None:
        against = ("no fixed setting is as accurate" if cheapest is None else
                   f"the cheapest fixed setting as accurate is {cheapest.setting}: adaptive takes "
                   f"{adaptive.wall_per_simulated_second / cheapest.wall_per_simulated_second:.2f}x "
                   f"its wall time")
        lines += ["", f"Adaptive: RMS error {1e3 * adaptive.rms_error:.3f} mm, "
                      f"{100 * adaptive.rms_error / facts['rms_displacement']:.2f} % of the RMS "
                      f"displacement; {against}."]
    vector = next((row for row in rows if row.setting == "vector env"), None)
    if vector is not None and vector.failure is None:
        lines += ["", f"Vector env (its default, {vector.substeps_per_step:.0f} substeps per step for "
                      f"every truss): RMS error {1e3 * vector.rms_error:.3f} mm, "
                      f"{100 * vector.rms_error / facts['rms_displacement']:.2f} % of the RMS displacement."]
    return "\n".join(lines)


def _plot(all_rows: list[list[AccuracyRow]], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6.5, 4.5))
    for rows in all_rows:
        ok = [r for r in rows if r.failure is None and r.setting.startswith("fixed")]
        line, = axis.loglog([1e3 * r.rms_error for r in ok],
                            [1e3 * r.wall_per_simulated_second for r in ok], "o-",
                            label=rows[0].scene)
        for r in ok:
            axis.annotate(r.setting.split()[-1], (1e3 * r.rms_error, 1e3 * r.wall_per_simulated_second),
                          fontsize=7, xytext=(3, 3), textcoords="offset points")
        adaptive = [r for r in rows if r.setting == "adaptive" and r.failure is None]
        for r in adaptive:
            axis.loglog([1e3 * r.rms_error], [1e3 * r.wall_per_simulated_second], "*",
                        markersize=14, color=line.get_color())
        for r in rows:
            if r.setting == "vector env" and r.failure is None:
                axis.loglog([1e3 * r.rms_error], [1e3 * r.wall_per_simulated_second], "D",
                            markersize=8, color=line.get_color())
    axis.set_xlabel("RMS apex error against the reference (mm)")
    axis.set_ylabel("wall time per simulated second (ms)")
    axis.set_title("apam_gym simulator: error against run time\n(points: fixed substeps, "
                   "stars: adaptive, diamonds: vector env, one truss)")
    axis.grid(True, which="both", alpha=0.3)
    axis.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=120)


# The reference's settings, each tightened by itself, against its defaults.
REFERENCE_VARIANTS = (
    ("defaults: rtol 1e-10, atol 1e-13, rest_speed 1e-4 m/s, contact_slack 1e-12 m", {}),
    ("rtol 1e-12, atol 1e-15", {"rtol": 1e-12, "atol": 1e-15}),
    ("rest_speed 1e-5 m/s", {"rest_speed": 1e-5}),
    ("contact_slack 1e-13 m", {"contact_slack": 1e-13}),
)


@dataclass(frozen=True)
class ReferenceRow:
    variant: str
    events: int
    evaluations: int
    seconds: float
    max_difference: float  # m, apex against the defaults' run
    rms_difference: float  # m


def reference_rows(scene_name: str) -> list[ReferenceRow]:
    """The accuracy trajectory through the reference with each of ``REFERENCE_VARIANTS``:
    how far the reference itself moves when a tolerance is tightened."""
    scene, pneumatics, commands, loads = _benchmark_trajectory(scene_name)
    rows, baseline = [], None
    for variant, settings in REFERENCE_VARIANTS:
        started = time.perf_counter()
        result = _run_reference(scene, pneumatics, commands, loads, **settings)
        seconds = time.perf_counter() - started
        apex = result.positions[:, scene.apex]
        baseline = apex if baseline is None else baseline
        difference = np.linalg.norm(apex - baseline, axis=1)
        rows.append(ReferenceRow(variant, result.events, result.evaluations, seconds,
                                 float(np.max(difference)),
                                 float(np.sqrt(np.mean(difference**2)))))
    return rows


def _format_reference_table(scene_name: str, rows: list[ReferenceRow]) -> str:
    lines = [f"### {scene_name}", "",
             "| reference settings | limit events | evaluations | time (s) | max apex change (um) "
             "| RMS apex change (um) |",
             "|---|---:|---:|---:|---:|---:|"]
    lines += [f"| {r.variant} | {r.events} | {r.evaluations} | {r.seconds:.1f} | "
              f"{1e6 * r.max_difference:.2g} | {1e6 * r.rms_difference:.2g} |" for r in rows]
    return "\n".join(lines)


def regularisation_table() -> str:
    """The force the taut-end regularisation removes, for the paper's 4-cell actuator."""
    apam = Apam(radius=0.0254, membrane_length=0.0381, cells=4)
    model = member_model(apam)
    shortfalls = (TAUT_MARGIN, 5e-3, 1e-3, 1e-4)
    lines = [
        f"taut_length = {1e3 * model.taut_length:.3f} mm of {1e3 * apam.max_length:.1f} mm; "
        f"tabulation error of dV/dl below it: {model.tabulation_error():.1e} (relative)",
        "",
        "| p_in (kPa) | p_out (kPa) | " + " | ".join(
            f"1 - L/Lmax = {x:g}: exact T, removed" for x in shortfalls) + " |",
        "|---:|---:|" + "---:|" * len(shortfalls),
    ]
    for p_in, p_out in ((15e3, 20e3), (0.0, 20e3), (-101_325.0, 20e3)):
        lengths = apam.max_length * (1 - np.array(shortfalls))
        removed = model.regularisation_error(lengths, p_in, p_out)
        exact = apam.tension(lengths, p_in, p_out)
        cells = " | ".join(f"{t:.4g} N, {r:.3g} N" for t, r in zip(exact, removed, strict=True))
        lines.append(f"| {p_in / 1e3:g} | {p_out / 1e3:g} | {cells} |")
    return "\n".join(lines)


@dataclass(frozen=True)
class FeasibilityRow:
    """One registered id's feasibility over its task's target disk and load bound."""

    env_id: str
    target_radius: float  # m
    load_max: float  # N
    goal_range: tuple[float, float]  # N/m, the id's default stiffness_goal_range
    grid: FeasibilityGrid
    start: np.ndarray  # apex start (m)
    min_lengths: np.ndarray  # m, the APAM length limits
    max_lengths: np.ndarray

    @property
    def inside(self) -> bool:
        """The goal range lies strictly inside the worst-case achievable range."""
        low, high = self.goal_range
        return self.grid.feasible and self.grid.worst_low < low <= high < self.grid.worst_high


def feasibility_rows() -> list[FeasibilityRow]:
    """Per registered id, with its default task: the achievable apex stiffness along the
    load over the grid of ``apam_gym.task.feasibility_grid.feasibility_grid`` (targets over the
    disk and its boundary, loads up to the bound and the directions of worst case),
    from the member models the env simulates."""
    import gymnasium as gym

    from apam_gym import ENVIRONMENTS
    rows = []
    for name in ENVIRONMENTS:
        env_id = f"apam_gym/{name}-v0"
        env = gym.make(env_id).unwrapped
        config = env.task_config
        truss = Truss.from_scene(env.scene, env.model.members)
        grid = feasibility_grid(truss, config.target_radius, config.load_random_max,
                                config.stiffness_direction)
        rows.append(FeasibilityRow(env_id, config.target_radius, config.load_random_max,
                                   config.stiffness_goal_range, grid, truss.start[env.scene.apex],
                                   truss.min_lengths, truss.max_lengths))
        env.close()
    return rows


def _format_feasibility_table(rows: list[FeasibilityRow]) -> str:
    def where(start: np.ndarray, case: tuple[np.ndarray, np.ndarray]) -> str:
        target, load = case
        dx, dy = np.round(1e3 * (target - start), 9) + 0.0  # no "-0.0"
        load = np.round(load, 9) + 0.0
        return f"target {dx:+.1f}, {dy:+.1f} mm; load {load[0]:+.2f}, {load[1]:+.2f} N"

    lines = [
        "| id | target disk | loads | grid | APAM lengths (mm) | lowest achievable, worst case (N/m) "
        "| highest achievable, worst case (N/m) | goal range (N/m) | inside |",
        "|---|---|---|---:|---|---|---|---|---|",
    ]
    notes = []
    for row in rows:
        grid = row.grid
        lengths = ", ".join(f"{1e3 * a:.1f}-{1e3 * b:.1f}" for a, b in grid.length_range)
        limits = sorted({(round(1e3 * a, 1), round(1e3 * b, 1))
                         for a, b in zip(row.min_lengths, row.max_lengths, strict=True)})
        limit_text = "; ".join(f"{a:g}-{b:g}" for a, b in limits)
        if grid.feasible:
            low_case, high_case = grid.worst_cases()
            low = f"{grid.worst_low:.1f} ({where(row.start, low_case)})"
            high = f"{grid.worst_high:.1f} ({where(row.start, high_case)})"
        else:
            low = high = "infeasible: " + grid.reasons[0]
        lines.append(
            f"| `{row.env_id}` | {1e3 * row.target_radius:g} mm | up to {row.load_max:g} N "
            f"| {len(grid.targets)} x {len(grid.loads)} | {lengths} (limits {limit_text}) "
            f"| {low} | {high} | {row.goal_range[0]:g} to {row.goal_range[1]:g} "
            f"| {'yes' if row.inside else 'NO'} |")
        if np.any(grid.held):
            notes.append(f"{row.env_id}: {int(np.sum(grid.held))} grid points load the apex "
                         "exactly along its guide's normal, which the guide holds (an infinite "
                         "stiffness at any pressure; a set of loads of probability 0), left out.")
    return "\n".join(lines + (["", *notes] if notes else []))


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m apam_gym.reports.bench", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)
    accuracy = commands.add_parser("accuracy", help="simulator error against run time")
    accuracy.add_argument("--scene", action="append", choices=available_scenes(),
                          help="scene(s) to run (default: all)")
    accuracy.add_argument("--repeats", type=int, default=3, help="timed runs per setting")
    accuracy.add_argument("--plot", default="runs/accuracy.png", help="where to write the plot")
    commands.add_parser("regularisation", help="force removed by the taut-end regularisation")
    reference = commands.add_parser("reference", help="the reference against its own tolerances")
    reference.add_argument("--scene", action="append", choices=available_scenes(),
                           help="scene(s) to run (default: all)")
    convergence = commands.add_parser("convergence", help="order of convergence on a smooth trajectory")
    convergence.add_argument("--scene", action="append", choices=available_scenes(),
                             help="scene(s) to run (default: all)")
    paper = commands.add_parser("paper", help="the paper's figures from the model, and their numbers")
    paper.add_argument("--out", default="docs/paper", help="directory for the PNGs")
    commands.add_parser("feasibility", help="apex stiffness the chamber limits allow, per id, "
                                          "against its stiffness goal range")
    bender = commands.add_parser("bender-accuracy", help="the bending device against its scipy reference")
    bender.add_argument("--steps", type=int, default=25, help="steps of 0.02 s of each scripted trajectory")
    bender.add_argument("--trajectory", action="append", choices=("free", "taut", "stack", "collapse"),
                        help="the scripted trajectories (default: all; apam_gym.reports.bender_accuracy)")
    speed = commands.add_parser("speed", help="env steps per second against the bare-pymunk floor")
    speed.add_argument("--steps", type=int, default=1000,
                       help="timed env steps per repeat of a single env (a vector env: a twentieth, at least 10)")
    speed.add_argument("--repeats", type=int, default=3, help="timed repeats (median)")
    speed.add_argument("--plot", default="runs/speed.png", help="PNG of vector env steps/s against trusses")
    speed.add_argument("--train-steps", type=int, default=32_768,
                       help="PPO timesteps of the env's share of a training run (0: skip)")
    threads = commands.add_parser("threads", help="the vector env on 1 to all cores' threads against one "
                                                  "(apam_gym.sim.shards)")
    threads.add_argument("--steps", type=int, default=50, help="timed vector steps per repeat")
    threads.add_argument("--repeats", type=int, default=7, help="timed repeats, every count in turn (median)")
    randomization = commands.add_parser("randomization", help="the cost of domain randomisation: reset and step "
                                                              "with drawn robots, noise and delay against none")
    randomization.add_argument("--steps", type=int, default=400, help="timed single-env steps per repeat")
    randomization.add_argument("--repeats", type=int, default=5, help="timed repeats, in turn (median)")
    for name, command in commands.choices.items():
        add_docs_option(command, DOCS_PAGES[name])
    args = parser.parse_args(argv)
    if getattr(args, "plot", None):  # (accuracy, speed)
        Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
    if args.docs is not None:
        check_block(args.docs, f"bench:{args.command}")
    with capture(args.docs is not None) as printed:
        _run(args)
    if printed is not None:
        write_block(args.docs, f"bench:{args.command}", printed.getvalue(), command_line(parser.prog, argv))


def _run(args: argparse.Namespace) -> None:
    """The command `args` names: print its tables (and write its plots)."""
    if args.command == "bender-accuracy":
        from apam_gym.reports.bender_accuracy import TRAJECTORIES, bender_accuracy_rows, format_bender_accuracy_table
        for kind in args.trajectory or TRAJECTORIES:
            print(format_bender_accuracy_table(bender_accuracy_rows(args.steps, kind=kind), args.steps, kind),
                  end="\n\n", flush=True)
    if args.command == "paper":
        from apam_gym.reports import paper_figures
        paper_figures.main(args.out)
    if args.command == "reference":
        for name in args.scene or available_scenes():
            print(_format_reference_table(name, reference_rows(name)), end="\n\n", flush=True)
    if args.command == "convergence":
        for name in args.scene or available_scenes():
            print(_format_convergence_table(name, convergence_rows(name)), end="\n\n", flush=True)
    if args.command == "feasibility":
        print(_format_feasibility_table(feasibility_rows()))
    if args.command == "speed":
        from apam_gym import ENVIRONMENTS
        from apam_gym.reports.speed import (
            BENDER_SIZES,
            BREAKDOWN_SIZES,
            VECTOR_SIZES,
            bender_row,
            format_bender_table,
            format_breakdown_table,
            format_single_env_table,
            format_vector_env_table,
            plot_vector_rows,
            single_env_row,
            training_shares,
            vector_env_row,
            vector_step_breakdown,
        )

        ids = [f"apam_gym/{name}-v0" for name in ENVIRONMENTS]
        print(format_bender_table([bender_row(size, max(args.steps // 50, 5), args.repeats)
                                   for size in BENDER_SIZES]), end="\n\n", flush=True)
        print(format_single_env_table([single_env_row(i, args.steps, args.repeats) for i in ids]),
              end="\n\n", flush=True)
        vector_rows = []
        for env_id in ids:
            for size in VECTOR_SIZES:
                vector_rows.append(vector_env_row(env_id, size, max(args.steps // 20, 10), args.repeats))
        print(format_vector_env_table(vector_rows), end="\n\n", flush=True)
        plot_vector_rows(vector_rows, args.plot)
        print(f"plot written to {args.plot}\n")
        print(format_breakdown_table([vector_step_breakdown(env_id, size, max(args.steps // 5, 10))
                                      for env_id in ids for size in BREAKDOWN_SIZES]), end="\n\n", flush=True)
        if args.train_steps > 0:
            for env_id in ("apam_gym/Single-v0", "apam_gym/Triangle-v0"):
                runs = training_shares(env_id, args.repeats, timesteps=args.train_steps)
                share = runs[len(runs) // 2]
                print(f"- SB3 PPO on {env_id}, {share.num_envs} trusses, {share.timesteps:,} steps: "
                      f"{share.wall_seconds:.1f} s wall ({share.timesteps / share.wall_seconds:,.0f} steps/s), "
                      f"the env {share.env_seconds:.2f} s = {100 * share.env_share:.1f} %; on average "
                      f"{share.grounded:.1f} of the {share.num_envs} trusses rested on their ground (the warm-up "
                      f"step before the run: {1e3 * share.first_step_seconds:.0f} ms); the median of {len(runs)} "
                      f"runs: {', '.join(f'{100 * run.env_share:.1f}' for run in runs)} %", flush=True)
    if args.command == "threads":
        from apam_gym import ENVIRONMENTS
        from apam_gym.reports.threads import (
            THREAD_SIZES,
            format_process_table,
            format_thread_table,
            format_training_thread_table,
            process_row,
            thread_counts,
            thread_rows,
            training_thread_rows,
        )

        print(format_thread_table([row for name in ENVIRONMENTS for size in THREAD_SIZES
                                   for row in thread_rows(f"apam_gym/{name}-v0", size, thread_counts(), args.steps,
                                                          args.repeats)]), end="\n\n", flush=True)
        # the machine's ceiling: as many processes as the threads' largest count, 256 trusses each
        print(format_process_table([process_row(f"apam_gym/{name}-v0", THREAD_SIZES[-1], max(thread_counts()),
                                                args.steps, 2 * args.repeats) for name in ENVIRONMENTS]),
              end="\n\n", flush=True)
        print(format_training_thread_table(training_thread_rows()), flush=True)
    if args.command == "randomization":
        from apam_gym.reports.randomization_cost import RANDOMIZATIONS, format_randomization_table, randomization_row

        # (the ids of the robust baselines; the tower's built lengths allow no geometry below 0.93)
        print(format_randomization_table([randomization_row(f"apam_gym/{name}-v0", kind, args.steps, args.repeats)
                                          for name in ("Single", "Triangle", "Tripod") for kind in RANDOMIZATIONS]),
              flush=True)
    if args.command == "regularisation":
        print(regularisation_table())
    if args.command == "accuracy":
        all_rows = []
        for name in args.scene or available_scenes():
            rows, facts = accuracy_rows(name, args.repeats)
            if not rows:
                print(f"### {name}: no reference: {facts['reference_failure']}\n", flush=True)
                continue
            print(_format_table(rows, facts), end="\n\n", flush=True)
            all_rows.append(rows)
        _plot(all_rows, args.plot)
        print(f"plot written to {args.plot}")


if __name__ == "__main__":
    main()
