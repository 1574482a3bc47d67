"""Trusses held by several ``BatchWorld`` s, stepped on several threads: ``BatchShards``
has the interface of ``BatchWorld`` the vector env steps, over consecutive ranges of its
trusses each held by a batch of their own (a shard).

Why threads: a batch's substep loop (``substep_loop._substeps``) and its apex statics
(``apex_stiffness.apex_stiffnesses``) are compiled with ``nogil=True`` and make up most of
a step (at 128 triangles the loop is 94 % of ``BatchWorld.step``, the statics a further
eighth of it); pymunk's spaces are independent and the loop calls chipmunk's step itself,
so one thread per shard steps the shards side by side. The small compiled calls around
them keep the GIL: released and taken again around every one, the threads would queue
for it at every call. The shards of a step are run by the calling thread (the first
group) and a pool's threads (the others), then joined. A step hands its shards over once:
each thread also takes its shard's apex statics after the step (``step``'s
``directions``), since every hand-over costs a pool round trip and a thread's wake-up.

Independence: no truss of a batch acts on another (separate bodies and joints, no shapes;
the joints' shared static body has infinite mass), and every batch of a scene takes the
same substeps, so a truss's trajectory is the same bits in a batch of one, of ``N`` or in
any shard: ``tests/sim/test_shards.py`` holds the vector env's trajectories at 1, 2 and 3
threads to each other. ``RobotBatch`` (drawn robots) is one shard per truss, grouped over
the threads.

What a thread costs: ``python -m apam_gym.reports.bench threads`` prints the vector env's
rates at 1 to all cores' threads (docs/benchmarks/throughput.md). A ``BatchShards`` has
the part of ``BatchWorld``'s interface the vector env uses, not the batch's internals (its
space, joints, substep loop): code that reaches into ``env.unwrapped.world`` for those
takes ``num_threads=1``.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, wait
from typing import Any

import numpy as np

from apam_gym.model.pneumatics import Pneumatics
from apam_gym.scene import Scene
from apam_gym.sim.batch_world import BatchWorld, grid_origins
from apam_gym.sim.truss import TrussTables

__all__ = ["MIN_WORK_PER_THREAD", "BatchShards", "available_cores", "check_threads", "default_threads",
           "shard_sizes"]

# The least work a thread of the default count takes (``default_threads``), in member-
# substeps per env step (trusses x substeps x members, rigid ones included): below it a
# thread's hand-over (a pool round trip, about 80 us here, and the step waiting for its
# slower shard) outweighs what it saves. From the threaded rows of two runs of
# ``python -m apam_gym.reports.bench threads`` (2 threads on 2 cores against 1): at 64
# trusses the single (1,216 a step) 0.79x to 0.80x, the triangle (3,072) 0.78x to 0.88x,
# the tripod (4,416) 0.96x to 1.18x, the tower (93,312) 1.31x to 1.73x; at 256 every id
# gains (the single's 4,864: 1.22x to 1.36x). 4,000 keeps the first three on one thread.
MIN_WORK_PER_THREAD = 4_000


def available_cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # (not on every platform)
        return os.cpu_count() or 1


def default_threads(num_trusses: int, work_per_truss: int) -> int:
    """The vector env's default ``num_threads``: a thread per available core, but no more
    than one per ``MIN_WORK_PER_THREAD`` of the step's work (``work_per_truss``: a truss's
    member-substeps per env step), and at least one."""
    return max(1, min(available_cores(), num_trusses * work_per_truss // MIN_WORK_PER_THREAD, num_trusses))


def check_threads(num_threads: Any, num_trusses: int, work_per_truss: int) -> int:
    """``num_threads`` checked (an integer in [1, num_trusses]); None: ``default_threads``."""
    if num_threads is None:
        return default_threads(num_trusses, work_per_truss)
    if not isinstance(num_threads, int | np.integer) or isinstance(num_threads, bool) \
            or not 1 <= num_threads <= num_trusses:
        raise ValueError(f"num_threads must be None or an integer in [1, num_envs] = [1, {num_trusses}], "
                         f"got {num_threads!r}")
    return int(num_threads)


def shard_sizes(num_trusses: int, parts: int) -> list[int]:
    """``num_trusses`` split into ``parts`` consecutive ranges as equal as can be (the
    first ones one larger)."""
    base, extra = divmod(num_trusses, parts)
    return [base + (k < extra) for k in range(parts)]


class BatchShards:
    """``BatchWorld``'s interface (the part the vector env steps) over trusses held by
    several batches, ``worlds``, each holding a consecutive range of them (in order),
    stepped on ``num_threads`` threads (each a consecutive group of the worlds).

    ``BatchShards.of_scene`` splits one scene's trusses into a shard per thread; the
    drawn robots' ``RobotBatch`` holds a one-truss batch per truss. State arrays
    (``positions``, ``velocities``, ``pressures``: ``(N, ...)``) are gathered from the
    shards after every change; ``load`` (N, 2) is the apex loads, set by the caller."""

    def __init__(self, tables: TrussTables, worlds: Sequence[BatchWorld], num_threads: int = 1) -> None:
        self.tables, self.scene = tables, tables.scene
        self.member_models = tables.member_models
        self.start_positions = np.array([node.position for node in self.scene.nodes], dtype=float)
        self.worlds = list(worlds)
        self.num_trusses = N = sum(w.num_trusses for w in self.worlds)
        if not 1 <= num_threads <= len(self.worlds):
            raise ValueError(f"num_threads must be in [1, {len(self.worlds)}] (the shards), got {num_threads!r}")
        self.num_threads = num_threads
        self._set_slices()
        self.load = np.zeros((N, 2))
        # the apex stiffnesses step took with it (directions, loads, stiffnesses), None
        # once a state moves (apex_stiffness)
        self._measured: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._pool: ThreadPoolExecutor | None = None
        self._pool_pid = os.getpid()
        self._gather()
        self._gather_limits()

    @classmethod
    def of_scene(cls, scene: Scene, num_trusses: int, num_threads: int, tables: TrussTables) -> BatchShards:
        """``num_trusses`` trusses of ``scene`` in ``num_threads`` shards as equal as can be."""
        origins = grid_origins(num_trusses)  # (every truss at its place in one batch: the same bits)
        starts = np.cumsum([0, *shard_sizes(num_trusses, num_threads)])
        worlds = [BatchWorld(scene, int(b - a), tables=tables, origins=origins[a:b])
                  for a, b in itertools.pairwise(starts)]
        return cls(tables, worlds, num_threads)

    def _set_slices(self) -> None:
        starts = np.cumsum([0, *(w.num_trusses for w in self.worlds)])
        self._slices = [slice(int(a), int(b)) for a, b in itertools.pairwise(starts)]
        self._shard_of = np.repeat(np.arange(len(self.worlds)), [w.num_trusses for w in self.worlds])
        self._first = starts[:-1]
        groups = shard_sizes(len(self.worlds), self.num_threads)
        bounds = np.cumsum([0, *groups])
        self._groups = [range(int(a), int(b)) for a, b in itertools.pairwise(bounds)]

    # -- threads -------------------------------------------------------------------------
    def _run(self, work: Callable[[int], Any]) -> list[Any]:
        """``work(j)`` of every shard j, in shard order: each group of shards on a thread
        of its own, the first on the calling one."""
        if self.num_threads == 1:
            return [work(j) for j in range(len(self.worlds))]
        if self._pool is None or self._pool_pid != os.getpid():  # (a forked copy has none of its threads)
            self._pool = ThreadPoolExecutor(self.num_threads - 1, thread_name_prefix="apam_gym-shard")
            self._pool_pid = os.getpid()

        def group(shards: range) -> list[Any]:
            return [work(j) for j in shards]

        futures = [self._pool.submit(group, shards) for shards in self._groups[1:]]
        try:
            results = group(self._groups[0])
        finally:  # every thread joined before anything goes on, an error or not: none steps past it
            wait(futures)
        for future in futures:
            results.extend(future.result())  # (the first error, raised)
        return results

    def close(self) -> None:
        """Stop the pool's threads (a later step starts them again)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_pool"] = None  # (threads are not copied: a copy starts its own)
        return state

    # -- state -------------------------------------------------------------------------
    def _gather(self) -> None:
        self.positions = np.concatenate([w.positions for w in self.worlds])
        self.velocities = np.concatenate([w.velocities for w in self.worlds])
        self.pressures = np.concatenate([w.pressures for w in self.worlds])

    def _gather_limits(self) -> None:
        """The length limits: the scene's (n,) where every shard is of its tables, else
        (N, n) every truss's own (its shard's)."""
        if all(w.tables is self.tables for w in self.worlds):
            self.min_lengths, self.max_lengths = self.tables.min_lengths, self.tables.max_lengths
            return
        self.min_lengths = np.concatenate([np.broadcast_to(w.min_lengths, (w.num_trusses, len(w.min_lengths)))
                                           for w in self.worlds])
        self.max_lengths = np.concatenate([np.broadcast_to(w.max_lengths, (w.num_trusses, len(w.max_lengths)))
                                           for w in self.worlds])

    def set_state(self, trusses: np.ndarray, positions: np.ndarray, velocities: np.ndarray,
                  pressures: np.ndarray) -> None:
        """``BatchWorld.set_state`` of trusses ``trusses`` (indices), each in its shard."""
        trusses = np.asarray(trusses, dtype=int).reshape(-1)
        self._measured = None
        shards = self._shard_of[trusses]
        for j in np.unique(shards).tolist():
            rows = np.flatnonzero(shards == j)
            self.worlds[j].set_state(trusses[rows] - self._first[j], positions[rows], velocities[rows],
                                     pressures[rows])
        self._gather()

    def _pneumatics(self, shard: int, pneumatics: Pneumatics) -> Pneumatics:
        """The pneumatics shard ``shard`` steps with (a ``RobotBatch``'s: its robot's)."""
        return pneumatics

    def step(self, command: np.ndarray, load: np.ndarray, pneumatics: Pneumatics,
             directions: np.ndarray | None = None) -> tuple[int, list[str | None]]:
        """``BatchWorld.step`` of every shard toward its rows of ``command`` (N, n, 2) Pa
        under its rows of ``load`` (N, 2) N (each shard's batch clips its rows to its
        pneumatics' limits); the substeps taken and every truss's reason (or None).

        With ``directions`` (N, 2), each shard's thread also takes its trusses' apex
        stiffness along them after its step, which ``apex_stiffness`` then returns while
        the state, the loads and the directions are the step's: one hand-over to the
        threads per env step instead of two."""
        self.load = np.array(load, dtype=float).reshape(self.num_trusses, 2)
        self._measured = None

        def work(j: int) -> tuple[int, list[str | None], np.ndarray | None]:
            rows, world = self._slices[j], self.worlds[j]
            substeps, reasons = world.step(command[rows], self.load[rows], self._pneumatics(j, pneumatics))
            return substeps, reasons, None if directions is None else world.apex_stiffness(directions[rows])

        results = self._run(work)
        self._gather()
        if directions is not None:
            self._measured = (np.array(directions, dtype=float), self.load.copy(),
                              np.concatenate([stiffness for _, _, stiffness in results]))
        return results[0][0], [reason for _, reasons, _ in results for reason in reasons]

    @property
    def step_start(self) -> tuple[np.ndarray, np.ndarray]:
        starts = [w.step_start for w in self.worlds]
        return np.concatenate([s[0] for s in starts]), np.concatenate([s[1] for s in starts])

    @property
    def start_pressures(self) -> np.ndarray:
        return np.concatenate([w.start_pressures for w in self.worlds])

    def substeps_per_step(self) -> int:
        return self.worlds[0].substeps_per_step()

    # -- queries -----------------------------------------------------------------------
    def lengths(self) -> np.ndarray:
        """(N, n) APAM lengths (m)."""
        return np.concatenate([w.lengths() for w in self.worlds])

    def tensions_and_stiffnesses(self, lengths: np.ndarray, pressures: np.ndarray
                                 ) -> tuple[np.ndarray, np.ndarray]:
        """(N, n) every truss's tensions (N) and axial stiffnesses (N/m) by its shard's model."""
        parts = [w.tensions_and_stiffnesses(lengths[rows], pressures[rows])
                 for w, rows in zip(self.worlds, self._slices, strict=True)]
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])

    def apex_stiffness(self, directions: np.ndarray) -> np.ndarray:
        """(N,) every truss's apex stiffness (N/m) along its direction, under its ``load``:
        the one ``step`` took with its ``directions`` where nothing has moved since (no
        ``set_state``, the same loads and directions; a truss's stiffness is a function of
        its own state, so it is the same bits), else taken again."""
        measured = self._measured
        if measured is not None and np.array_equal(measured[0], directions) and np.array_equal(measured[1], self.load):
            return measured[2].copy()

        def work(j: int) -> np.ndarray:
            rows, world = self._slices[j], self.worlds[j]
            world.load = self.load[rows].copy()
            return world.apex_stiffness(directions[rows])

        return np.concatenate(self._run(work))
