"""Drawn robots (domain randomisation, ``task.randomization``): a robot's scene and tables
from the nominal ones and its scale factors, the substeps every robot of a randomisation
can take, and ``RobotBatch``, trusses of different robots behind ``BatchWorld``'s interface.

A drawn robot is built, not patched: its scene is the nominal one with the drawn values
(``Scene.with_overrides``, the path of ``gym.make(radius=...)``), so a robot drawn at
factor f is the fixed mismatch f; only its member models come by scaling the nominal
tables (``MemberModel.scaled``), not by tabulating anew. A robot's one-truss batch takes
about 1 ms to build (its scene checked, pymunk's bodies and joints), once per episode
(``python -m apam_gym.reports.bench randomization`` measures a reset and a step with
randomisation on and off). The trusses of a ``RobotBatch`` are one-truss batches
(``sim.shards.BatchShards``, a shard per truss, the shards grouped over its threads): the
single env's world is the same one-truss batch, so the single env and truss k of the
vector env follow the same robot alike. ``BendingRobots`` does the same for the
bending device, whose devices each have a pymunk space of their own anyway.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from apam_gym.model.pneumatics import Pneumatics
from apam_gym.scene import BendingDevice, Scene
from apam_gym.sim.batch_world import BatchWorld
from apam_gym.sim.bending_world import BendingWorld
from apam_gym.sim.shards import BatchShards
from apam_gym.sim.stability import default_substeps
from apam_gym.sim.truss import TrussTables, truss_tables
from apam_gym.task.randomization import NOMINAL, Randomization, RobotDraw, draw_arrays

__all__ = ["BendingRobots", "RobotBatch", "robot_substeps", "robot_tables"]


def robot_tables(tables: TrussTables, draw: RobotDraw) -> TrussTables:
    """The truss tables of robot ``draw`` of the nominal ``tables``' scene (the nominal
    tables themselves for the nominal robot)."""
    if draw.is_nominal:
        return tables
    scene = tables.scene.with_overrides(**draw.scene_overrides(tables.scene))
    models: dict[int, object] = {}  # alike APAMs keep one model
    scaled = tuple(models.setdefault(id(model), model.scaled(draw.geometry)) for model in tables.member_models)
    return truss_tables(scene, tables.taut_margin, scaled)


def robot_substeps(tables: TrussTables, randomization: Randomization) -> int:
    """The substeps per env step of every robot ``randomization`` draws of ``tables``'
    scene: its scene's fixed count, else the larger of the nominal robot's default count
    and its stiffest robot's (``Randomization.stiffest``), so that no draw needs more."""
    _check_geometry(tables.scene, randomization.geometry)
    if tables.scene.substeps > 0:
        return tables.scene.substeps
    stiffest = robot_tables(tables, randomization.stiffest())
    counts = [default_substeps(t, tables.taut_margin)[0] for t in (tables, stiffest)]
    count = max(counts)
    if count > tables.scene.max_substeps:
        raise ValueError(f"scene {tables.scene.name!r}: the randomisation's stiffest robot needs {count} substeps "
                         f"per env step, more than max_substeps = {tables.scene.max_substeps}: narrow "
                         f"randomization.geometry or randomization.apex_mass, or raise max_substeps")
    return count


def _check_geometry(scene: Scene, geometry: tuple[float, float]) -> None:
    """Refuse a geometry range whose robots the scene cannot build: every APAM's built
    length (its nodes' distance) must lie within its drawn limits (the disk stack and
    ``cells * L0``), and the stack within the contact regime (``min_cell_length < 2 L0 / pi``)."""
    lowest = 0.0
    for member in scene.apams:
        spec = member.actuator
        a, b = (np.array(scene.nodes[i].position) for i in member.nodes)
        lowest = max(lowest, float(np.hypot(*(b - a))) / (spec.cells * spec.membrane_length),
                     np.pi * spec.min_cell_length / (2 * spec.membrane_length))
    if geometry[0] <= lowest:
        raise ValueError(f"randomization.geometry must stay above {lowest:.4g} for scene {scene.name!r} (its "
                         f"APAMs are built at lengths a smaller membrane could not reach), got {geometry!r}")


class RobotBatch(BatchShards):
    """``num_trusses`` trusses, each its own drawn robot (a one-truss ``BatchWorld``), with
    the interface of ``BatchWorld`` the vector env steps (``BatchShards``, on
    ``num_threads`` threads). ``set_robots`` gives trusses new robots. Its length limits
    are every truss's own (N, n) (the scene's (n,) while every robot is nominal), as a fixed
    mismatch's env scales its observation by its robot's; its member models are the
    nominal robot's (what a model-based controller knows: ``EnvConfig.model``)."""

    def __init__(self, tables: TrussTables, num_trusses: int, randomization: Randomization,
                 num_threads: int = 1, substeps: int | None = None) -> None:
        """``substeps``: ``robot_substeps(tables, randomization)``, where the caller has it
        (the vector env, for its thread count); computed here if None."""
        self.substeps = robot_substeps(tables, randomization) if substeps is None else substeps
        self.draws = [NOMINAL] * num_trusses
        super().__init__(tables, [self._world(tables, NOMINAL) for _ in range(num_trusses)], num_threads)
        self.pneumatics = [self.scene.pneumatics] * num_trusses

    def _world(self, tables: TrussTables, draw: RobotDraw) -> BatchWorld:
        tables = robot_tables(tables, draw)
        return BatchWorld(tables.scene, 1, taut_margin=tables.taut_margin, tables=tables, substeps=self.substeps)

    def set_robots(self, trusses: np.ndarray, draws: list[RobotDraw]) -> None:
        """Give trusses ``trusses`` the robots ``draws`` (new one-truss batches)."""
        self._measured = None  # (their statics are their new robots')
        for k, draw in zip(np.asarray(trusses, dtype=int).tolist(), draws, strict=True):
            if draw != self.draws[k] or draw != NOMINAL:
                self.worlds[k] = self._world(self.tables, draw)
                self.pneumatics[k] = self.worlds[k].scene.pneumatics
            self.draws[k] = draw
        self._gather_limits()

    def _pneumatics(self, shard: int, pneumatics: Pneumatics) -> Pneumatics:
        """Its robot's (the chambers at its own time constants)."""
        return self.pneumatics[shard]

    @property
    def factors(self) -> dict[str, np.ndarray]:
        """(N,) every truss's drawn factor of each parameter (``RobotDraw``'s fields)."""
        return draw_arrays(self.draws)


def _drawn_device(device: BendingDevice, draw: RobotDraw, substeps: int) -> BendingDevice:
    return dataclasses.replace(device, **draw.device_overrides(device), substeps=substeps)


class BendingRobots:
    """``count`` bending devices, each its own drawn robot (a one-device ``BendingWorld``),
    with the interface of ``BendingWorld`` the bender's env core steps. Every robot takes the
    substeps of the randomisation's corner that needs the most (the largest and the
    smallest geometry, the lightest tip, the heaviest damping: the frequency bound and the
    explicit damping's rate bound). A query of given states (``tip_stiffness(poses=...)``,
    the stiffness goal of a target) is the nominal device's: the task's targets are."""

    def __init__(self, device: BendingDevice, count: int, randomization: Randomization) -> None:
        for low_or_high in randomization.geometry:
            if device.min_cell_length >= 2 * device.membrane_length * low_or_high / math.pi:
                raise ValueError(f"randomization.geometry must stay above "
                                 f"{math.pi * device.min_cell_length / (2 * device.membrane_length):.4g} for this "
                                 f"device (its disk stack within the contact regime), got {randomization.geometry!r}")
        corners = [RobotDraw(geometry=g, apex_mass=randomization.apex_mass[0], damping=randomization.damping[1])
                   for g in randomization.geometry]
        self.substeps = device.substeps or max(BendingWorld(_drawn_device(device, c, 0), 1).substeps_per_step()
                                               for c in corners)
        self.device, self.count = device, count
        self.nominal = BendingWorld(dataclasses.replace(device, substeps=self.substeps), 1)
        self.worlds = [self.nominal] * count
        self.draws = [NOMINAL] * count
        self.failed = np.zeros(count, dtype=bool)

    def set_robot(self, n: int, draw: RobotDraw) -> None:
        """Device ``n`` becomes robot ``draw`` (a new world, straight and at rest)."""
        self.worlds[n] = BendingWorld(_drawn_device(self.device, draw, self.substeps), 1)
        self.draws[n] = draw

    def reset(self, n: int, poses: np.ndarray | None = None) -> None:
        self.worlds[n].reset(0, poses)
        self.failed[n] = False

    @property
    def poses(self) -> np.ndarray:
        return np.concatenate([w.poses for w in self.worlds])

    @property
    def velocities(self) -> np.ndarray:
        return np.concatenate([w.velocities for w in self.worlds])

    def cell_coordinates(self) -> np.ndarray:
        return np.concatenate([w.cell_coordinates() for w in self.worlds])

    def substeps_per_step(self) -> int:
        return self.substeps

    def step(self, pressures: np.ndarray, tip_loads: np.ndarray) -> None:
        """``BendingWorld.step`` of every device at its robot's parameters."""
        for n, world in enumerate(self.worlds):
            world.step(pressures[n:n + 1], tip_loads[n:n + 1])
            self.failed[n] = world.failed[0]

    def tip_stiffness(self, direction=None, *, poses=None, pressures=None, tip_loads=None) -> np.ndarray:
        """Every device's tip stiffness at its present state by its own robot's model; given
        states, the nominal device's (``BendingWorld.tip_stiffness``)."""
        if poses is not None:
            return self.nominal.tip_stiffness(direction, poses=poses, pressures=pressures, tip_loads=tip_loads)
        return np.concatenate([w.tip_stiffness(direction) for w in self.worlds])

    @property
    def factors(self) -> dict[str, np.ndarray]:
        return draw_arrays(self.draws)
