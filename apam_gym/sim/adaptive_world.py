"""The adaptive integrator: one truss of the batch engine with its substeps chosen within
each env step, ``integrator="adaptive"``.

The physics is the batch's, unchanged (``BatchWorld.advance``: the same compiled member
forces, damping, limits, ground and projection); what the adaptive world chooses is the
substep. An env step is split into ``ADAPTIVE_CHUNKS`` equal parts, each with the substep
``stability.adaptive_substep`` gives at its start: stable for the stiffness the part can
reach (``h omega_max <= STABILITY_MARGIN``, ``omega_max`` bounded by the step's own
pressures and lengths rather than by every state of the scene, as the batch's default
is), and, for every APAM and free node that can reach a limit within the part, short
enough that, arriving at the fastest it can, it moves at most ``MOTION_FRACTION`` of its
stroke per substep. That resolves impacts finer than the batch's fixed count, at several
times its substeps (the accuracy bench: ``python -m apam_gym.reports.bench accuracy``,
its ``adaptive`` rows).

Where the substep changes, the batch re-centres the leapfrog's half-step velocities by
the last smooth kick. After an impact (a kick in which a limit acted, which is no
acceleration) a change of substep first takes one substep of the old length: pymunk
warm-starts every joint with its last impulse times ``h_new / h_old``, right for a
resting contact's force, not for an impact's impulse, which its solver then cannot take
back (an impact followed by a 16x longer substep put 16 J into the triangle in one
substep).

pymunk's solver takes ``ADAPTIVE_SOLVER_ITERATIONS`` (20) in place of the batch's 7.
With a fixed ``scene.substeps`` the adaptive world steps as ``BatchedWorld`` (at those
iterations); with
``substeps = 0`` its count per part is capped at ``max_substeps / ADAPTIVE_CHUNKS``, and a
part that would need a substep longer than its stable one ends the step as a numerical
failure naming ``max_substeps``.
"""

from __future__ import annotations

import math

import numpy as np

from apam_gym.model.pneumatics import Pneumatics
from apam_gym.sim.batch_world import BatchWorld
from apam_gym.sim.single_truss import BatchedWorld
from apam_gym.sim.stability import adaptive_substep
from apam_gym.sim.truss_world import StepReport

__all__ = ["ADAPTIVE_CHUNKS", "ADAPTIVE_SOLVER_ITERATIONS", "AdaptiveWorld"]

# Parts of an env step, each with its own adaptive substep.
ADAPTIVE_CHUNKS = 4
# pymunk's constraint iterations per substep (the batch's default count takes
# BATCH_SOLVER_ITERATIONS = 7): coupled limits and rigid members need more to converge at
# the adaptive substeps' accuracy. On the accuracy bench's trajectory the tower's RMS apex
# error was 0.286 mm at 7, 0.152 at 10 and 0.045 at 20 (the triangle's 0.0085 at all three)
# with its rigid chord first order; second order (truss.RIGID_ERROR_BIAS) it is 0.21 at 7,
# 0.35 at 10 and 0.160 at 20, 30 and 50: its rocking on the taut limits, whose impacts move
# it, and no longer the iterations.
ADAPTIVE_SOLVER_ITERATIONS = 20


class AdaptiveWorld(BatchedWorld):
    """One truss of the batch engine stepped in substeps chosen four times an env step
    (the module docstring): ``integrator="adaptive"``. Everything but ``step`` is
    ``BatchedWorld``'s."""

    def _new_batch(self) -> BatchWorld:
        # (stepped through ``advance`` alone: the default count is not asked of the scene)
        return BatchWorld(self.scene, 1, taut_margin=self.taut_margin, tables=self.tables,
                          default_substeps=self.scene.substeps > 0, solver_iterations=ADAPTIVE_SOLVER_ITERATIONS)

    def substep_length(self, command: np.ndarray | None = None, span: float | None = None) -> float:
        """The adaptive substep (s) for the next ``span`` seconds from the current state
        (default: one part of an env step), toward ``command`` (None: the pressures held)."""
        return self._substep_lengths(command, self.scene.time_step / ADAPTIVE_CHUNKS if span is None else span)[0]

    def _substep_lengths(self, command: np.ndarray | None, span: float) -> tuple[float, float]:
        """``adaptive_substep``'s substep and the largest stable one, from the current state
        and the last substep's kick (doubled, for the pressures still changing; none after
        an impact or from a fresh start)."""
        accelerations, smooth = self.batch.kick_accelerations()
        kicks = (2 * accelerations[0]).tolist() if smooth[0] else None
        positions = self.batch.positions[0]
        return adaptive_substep(self.tables, command, self.pressures, span, positions.tolist(),
                                self.batch.velocities[0].tolist(), kicks, self.external_force)

    def step(self, command: np.ndarray, pneumatics: Pneumatics) -> StepReport:
        """One env step toward ``command`` (n, 2) Pa under ``external_force``: with a fixed
        ``scene.substeps`` the batch's step; otherwise ``ADAPTIVE_CHUNKS`` parts, each at
        the substep chosen at its start (the module docstring)."""
        if self.scene.substeps > 0:
            return super().step(command, pneumatics)
        batch = self.batch
        command = pneumatics.clip(np.asarray(command, dtype=float))
        commands = command[None]
        load = np.asarray(self.external_force, dtype=float)[None]
        chunks = ADAPTIVE_CHUNKS
        span = self.scene.time_step / chunks
        cap = max(self.scene.max_substeps // chunks, 1)
        total = 0
        for _ in range(chunks):
            wanted, stable = self._substep_lengths(command, span)
            substeps = min(max(math.ceil(span / wanted), 1), cap)
            parts = [(substeps, span)]
            last = batch.substep_length
            h = span / substeps
            if (last is not None and last != h and last < span and substeps > 1
                    and batch.kick_was_impact()[0]):
                # after an impact: one substep at the old length first (the module docstring)
                rest = min(max(math.ceil((span - last) / h), 1), cap - 1)
                parts = [(1, last), (rest, span - last)]
            if max(length / count for count, length in parts) > stable:
                needed = chunks * math.ceil(span / stable)
                return StepReport(total, f"max_substeps = {self.scene.max_substeps} is too few to integrate "
                                         f"this step stably: it needs at least {needed} substeps")
            for count, length in parts:
                reason = batch.advance(commands, load, pneumatics, count, length)[0]
                total += count
                if reason is not None:
                    return StepReport(total, reason)
        return StepReport(total, None)
