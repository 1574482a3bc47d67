"""One truss of the batch engine as a ``TrussWorld``: the single env's world."""

from __future__ import annotations

import numpy as np

from apam_gym.model.member_model import TAUT_MARGIN
from apam_gym.model.pneumatics import Pneumatics
from apam_gym.scene import Scene
from apam_gym.sim.batch_world import BatchWorld
from apam_gym.sim.truss import TrussTables
from apam_gym.sim.truss_world import StepReport, TrussWorld

__all__ = ["BatchedWorld"]


class BatchedWorld(TrussWorld):
    """One truss stepped as a ``BatchWorld`` of one: the single env's world.

    The statics of a state are ``TrussWorld``'s (``contacts``, ``omega_max``...), the
    queries of every env step the batch's compiled code (``lengths``,
    ``tensions_and_stiffnesses``, ``apex_stiffness``), the dynamics the batch's (its fixed
    substeps per scene, ``substeps = 0`` meaning the scene's default, and its compiled
    substep loop), so the single env and every truss of the vector env integrate alike,
    bit for bit from the same state. ``AdaptiveWorld`` is the same world at substeps
    chosen within each step. ``space`` is the batch's.
    """

    def __init__(self, scene: Scene, *, taut_margin: float = TAUT_MARGIN, tables: TrussTables | None = None,
                 substeps: int | None = None) -> None:
        """``substeps``: the count per env step instead of the scene's bound's
        (``BatchWorld``'s)."""
        super().__init__(scene, taut_margin=taut_margin, tables=tables)
        self.substeps = substeps
        self._build()

    def _build(self) -> None:
        self.batch = self._new_batch()
        self.space = self.batch.space
        self._statics = self.batch.statics_arguments  # (the compiled statics' arguments: the same tables')

    def _new_batch(self) -> BatchWorld:
        return BatchWorld(self.scene, 1, taut_margin=self.taut_margin, tables=self.tables, substeps=self.substeps)

    @property
    def pressures(self) -> np.ndarray:
        """(n, 2) chamber pressures (Pa): the batch's, which it steps (a view)."""
        return self.batch.pressures[0]

    @pressures.setter
    def pressures(self, value: np.ndarray) -> None:
        self.batch.pressures[0] = np.asarray(value, dtype=float).reshape(-1, 2)

    def positions(self) -> np.ndarray:
        """(nodes, 2) node positions (m)."""
        return self.batch.positions[0].copy()

    def velocities(self) -> np.ndarray:
        """(nodes, 2) node velocities (m/s); zero for grounded nodes."""
        return self.batch.velocities[0].copy()

    def set_state(self, positions: np.ndarray, velocities: np.ndarray, pressures: np.ndarray) -> None:
        """Place the nodes and set the chamber pressures (fixed nodes keep their place): a
        fresh start of the leapfrog, the joints' warm starts cleared."""
        self.batch.set_state(np.zeros(1, dtype=int), np.asarray(positions, dtype=float)[None],
                             np.asarray(velocities, dtype=float)[None],
                             np.asarray(pressures, dtype=float).reshape(1, -1, 2))

    def step(self, command: np.ndarray, pneumatics: Pneumatics) -> StepReport:
        """One env step toward ``command`` (n, 2) Pa under ``external_force``
        (``BatchWorld.step``); the failure, if any, is the batch's reason."""
        substeps, reasons = self.batch.step(np.asarray(command, dtype=float)[None],
                                            np.asarray(self.external_force, dtype=float)[None], pneumatics)
        return StepReport(substeps, reasons[0])

    def substeps_per_step(self) -> int:
        return self.batch.substeps_per_step()

    # the queries of every env step, answered by the batch's compiled code (the vector
    # env's), checked against independent computations (tests/sim/test_batch_world.py)
    def lengths(self, positions: np.ndarray | None = None) -> np.ndarray:
        """(n,) APAM member lengths (m)."""
        return self.batch.lengths(None if positions is None else np.asarray(positions, dtype=float)[None])[0]

    def tensions_and_stiffnesses(self, lengths: np.ndarray | None = None, pressures: np.ndarray | None = None
                                 ) -> tuple[np.ndarray, np.ndarray]:
        """(n,) tensions (N) and axial stiffnesses (N/m) as the simulation applies them."""
        lengths = self.lengths() if lengths is None else np.asarray(lengths, dtype=float)
        pressures = self.pressures if pressures is None else np.asarray(pressures, dtype=float)
        tensions, stiffnesses = self.batch.tensions_and_stiffnesses(lengths[None], pressures[None])
        return tensions[0], stiffnesses[0]

    def apex_stiffness(self, direction: np.ndarray) -> float:
        """World.apex_stiffness at the current state (``BatchWorld.apex_stiffness``)."""
        self.batch.load[0] = self.external_force
        return float(self.batch.apex_stiffness(np.asarray(direction, dtype=float).reshape(1, 2))[0])

    def __getstate__(self) -> dict:
        state = {name: value for name, value in self.__dict__.items() if name in _WORLD_STATE}
        state["batch"] = self.batch.dynamic_state()
        return state

    def __setstate__(self, state: dict) -> None:
        batch = state.pop("batch")
        self.__dict__.update(state)
        self._build()
        self.batch.restore_dynamic_state(batch)


# what a BatchedWorld pickles of its TrussWorld attributes: the scene, its tables and the apex
# load; the batch is rebuilt from the scene, its state restored
_WORLD_STATE = frozenset({"scene", "tables", "members", "rigid", "free", "taut_margin", "member_models",
                          "min_lengths", "max_lengths", "damping", "masses", "inverse_masses", "guides",
                          "external_force", "substeps"})
