"""The bending device's simulator against its scipy reference
(``python -m apam_gym.reports.bench bender-accuracy``).

Scripted trajectories from the straight device at rest (the inner chamber at 0 Pa, the
outer ones at mid-range, as ``apam_gym/Bender-v0`` starts), with gravity and a 10 g tip
mass, 0.02 s steps (``TRAJECTORIES``):

- ``free``: the inner chamber eased down to -6 kPa, chamber 0 up by 3 kPa and the opposite
  pair down by 2 kPa and back, under a swinging tip load: off every limit;
- ``taut``: inflated to +8 kPa inside, chamber 0 eased up to 18 kPa and the opposite pair
  vented over 0.3 s: the far edges go taut one after another, and the device rocks on them;
- ``stack``: the same under -15 kPa inside: it bends the other way, onto its disk stack;
- ``collapse``: -60 kPa inside at once, the outer chambers vented: every cell slams onto
  its stack.

The simulator runs at its default substeps and at fractions of them, and at its default
substeps with more solver iterations; the table gives the RMS and largest tip error
against the reference (``sim.bending_reference``, through the limits: its events are the
limits reached and released) at the step boundaries, against the RMS tip motion.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from apam_gym.scene import load_device
from apam_gym.sim.bending_reference import BendingReference
from apam_gym.sim.bending_world import BendingWorld

__all__ = ["TRAJECTORIES", "BenderAccuracyRow", "bender_accuracy_rows", "format_bender_accuracy_table",
           "scripted_trajectory"]

TRAJECTORIES = ("free", "taut", "stack", "collapse")


def scripted_trajectory(steps: int, kind: str = "free") -> tuple[np.ndarray, np.ndarray]:
    """(steps, 4) chamber pressures ``(p_in, p_0, p_1, p_2)`` (Pa) and (steps, 2) tip loads
    (N) of the module docstring's trajectory ``kind``."""
    if kind not in TRAJECTORIES:
        raise ValueError(f"kind must be one of {list(TRAJECTORIES)}, got {kind!r}")
    if kind == "free":
        t = np.arange(steps) / steps
        swing = np.sin(np.pi * t)
        pressures = np.column_stack([-6e3 * np.sin(np.pi * t / 2) ** 2, 10e3 + 3e3 * swing, 10e3 - 2e3 * swing,
                                     10e3 - 2e3 * swing])
        loads = np.column_stack([0.02 * np.sin(2 * np.pi * t), np.full(steps, -0.01)])
        return pressures, loads
    if kind == "collapse":
        return np.tile([-60e3, 0.0, 0.0, 0.0], (steps, 1)), np.zeros((steps, 2))
    ramp = np.clip(np.arange(steps) / 15, 0.0, 1.0)
    ramp = ramp * ramp * (3 - 2 * ramp)  # (smoothstep over 15 steps)
    inner = 8e3 if kind == "taut" else -15e3
    pressures = np.column_stack([inner * ramp, 10e3 + 8e3 * ramp, 10e3 * (1 - ramp), 10e3 * (1 - ramp)])
    return pressures, np.zeros((steps, 2))


@dataclass(frozen=True)
class BenderAccuracyRow:
    setting: str
    substeps: int
    rms_error: float  # m, the tip at the step boundaries
    max_error: float  # m
    rms_motion: float  # m, the reference's tip from its start
    wall_seconds: float


def bender_accuracy_rows(steps: int = 25, fractions=(1.0, 0.5), kind: str = "free", iterations=(40, 100)
                         ) -> list[BenderAccuracyRow]:
    """The simulator at ``fractions`` of its default substeps, at its default substeps with
    pymunk's solver at ``iterations`` a substep in place of the device's 20, and the
    reference's own row, on trajectory ``kind``."""
    device = load_device("bender")
    world = BendingWorld(device)
    start = world.poses[0]
    pressures, loads = scripted_trajectory(steps, kind)
    reference = BendingReference(device)
    began = time.perf_counter()
    truth = reference.run(start, pressures, loads)
    reference_seconds = time.perf_counter() - began
    motion = np.linalg.norm(truth[:, -1, :2] - truth[0, -1, :2], axis=1)
    rms_motion = float(np.sqrt(np.mean(motion**2)))
    rows = []
    default = world.substeps_per_step()
    settings = [(fraction, device.solver_iterations) for fraction in fractions]
    settings += [(1.0, count) for count in iterations]
    for fraction, count in settings:
        substeps = max(1, round(default * fraction))
        world = BendingWorld(dataclasses.replace(device, substeps=substeps, solver_iterations=count))
        began = time.perf_counter()
        tips = [world.poses[0, -1, :2]]
        for k in range(steps):
            world.step(pressures[k], loads[k])
            tips.append(world.poses[0, -1, :2])
        seconds = time.perf_counter() - began
        label = "default" if fraction == 1.0 else f"fixed {substeps}"
        if count != device.solver_iterations:
            label += f", {count} solver iterations"
        if world.failed.any():
            rows.append(BenderAccuracyRow(label, substeps, np.nan, np.nan, rms_motion, seconds))
            continue
        error = np.linalg.norm(np.array(tips) - truth[:, -1, :2], axis=1)
        rows.append(BenderAccuracyRow(label, substeps, float(np.sqrt(np.mean(error**2))), float(error.max()),
                                      rms_motion, seconds))
    rows.append(BenderAccuracyRow(f"reference ({reference.evaluations:,} evaluations, {reference.events} limit "
                                  "events)", 0, 0.0, 0.0, rms_motion, reference_seconds))
    return rows


def format_bender_accuracy_table(rows: list[BenderAccuracyRow], steps: int, kind: str = "free") -> str:
    lines = [f"`apam_gym/Bender-v0`'s device, {steps} steps of the `{kind}` trajectory "
             f"(RMS tip motion {1e3 * rows[0].rms_motion:.1f} mm):", "",
             "| setting | substeps | RMS tip error (mm) | largest (mm) | of the RMS motion | wall (s) |",
             "|---|---:|---:|---:|---:|---:|"]
    for row in rows:
        if np.isnan(row.rms_error):
            lines.append(f"| {row.setting} | {row.substeps} | failed | | | {row.wall_seconds:.2f} |")
        elif row.substeps == 0:
            lines.append(f"| {row.setting} | | | | | {row.wall_seconds:.1f} |")
        else:
            lines.append(f"| {row.setting} | {row.substeps} | {1e3 * row.rms_error:.5f} | {1e3 * row.max_error:.5f} "
                         f"| {row.rms_error / row.rms_motion:.1e} | {row.wall_seconds:.2f} |")
    return "\n".join(lines)
