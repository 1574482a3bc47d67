"""Scene schema: the truss a world is built from, as small frozen dataclasses.

A scene is read from YAML (``apam_gym/scenes/*.yaml``, shipped with the package and
linked from ``configs/scenes``) and validated key by key: an unknown key, a missing
field or a non-physical value raises ValueError naming the key and the allowed range.
All values are SI (m, kg, s, Pa, N); there are no unit-suffixed keys in scenes.

Example (``triangle.yaml``):

```yaml
name: triangle
gravity: [0.0, -9.81]
apex: apex
nodes:
  - {name: left, position: [-0.06, 0.0], fixed: true}
  - {name: right, position: [0.06, 0.0], fixed: true}
  - {name: apex, position: [0.0, 0.085], mass: 0.2}
apams:
  - {nodes: [left, apex]}
  - {nodes: [right, apex]}
```

Every APAM takes the scene's ``actuator`` defaults (the paper's geometry: R = 2.54 cm,
L0 = 3.81 cm, 4 cells, LDPE limits) unless its own entry overrides a field.

The paper's other robot, its soft bending device, has a schema of its own
(``BendingDevice``): its file says ``kind: bending_device`` (a truss's ``kind`` is
``truss``, the default) and holds the device's fields; ``load_device`` reads it
(``bender.yaml``), ``load_scene`` reads trusses only, and each refuses the other's file
by name.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from apam_gym.model.actuator import VACUUM_PA, Apam
from apam_gym.model.bending import BendingCell
from apam_gym.model.pneumatics import ChamberLimits, Pneumatics, material_limits

__all__ = [
    "ActuatorSpec",
    "ApamMember",
    "BendingDevice",
    "Node",
    "RigidMember",
    "Scene",
    "available_scenes",
    "load_device",
    "load_scene",
    "scene_from_dict",
]

Vector = tuple[float, float]


def _fail(key: str, allowed: str, value: Any) -> ValueError:
    return ValueError(f"{key} must be {allowed}, got {value!r}")


def _number(key: str, value: Any, *, low: float | None = None, high: float | None = None,
            low_open: bool = False) -> float:
    """A finite float in the given range, or a ValueError naming the key and the range."""
    lo = "-inf" if low is None else repr(low)
    hi = "inf" if high is None else repr(high)
    allowed = f"a finite number in {'(' if low_open else '['}{lo}, {hi}]"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(key, allowed, value)
    value = float(value)
    if not math.isfinite(value):
        raise _fail(key, allowed, value)
    if low is not None and (value < low or (low_open and value == low)):
        raise _fail(key, allowed, value)
    if high is not None and value > high:
        raise _fail(key, allowed, value)
    return value


def _vector(key: str, value: Any) -> Vector:
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != 2:
        raise _fail(key, "a pair of finite numbers [x, y]", value)
    return (_number(f"{key}[0]", value[0]), _number(f"{key}[1]", value[1]))


@dataclass(frozen=True)
class ActuatorSpec:
    """Geometry, limits, pneumatics and damping of one APAM member.

    | field                | meaning                                            | default   |
    |----------------------|----------------------------------------------------|-----------|
    | `radius`             | disk radius R (m)                                  | 0.0254    |
    | `membrane_length`    | membrane length L0 per cell (m), < 2 R             | 0.0381    |
    | `cells`              | cells in series                                    | 4         |
    | `min_cell_length`    | collapsed cell: the disk stack (m), < 2 L0 / pi    | 0.005     |
    | `material`           | pressure-limit preset (`ldpe`, `reinforced_nylon`) | `ldpe`    |
    | `inner_min`          | inner-chamber floor (Pa), overrides the material   | material  |
    | `inner_max`          | inner-chamber maximum (Pa)                         | material  |
    | `outer_max`          | outer-chamber maximum (Pa)                         | material  |
    | `tau_inner`          | inner-chamber time constant (s), 0 = instantaneous | 0.05      |
    | `tau_outer`          | outer-chamber time constant (s)                    | 0.05      |
    | `damping`            | axial viscous damping (N s / m)                    | 5.0       |
    """

    radius: float = 0.0254
    membrane_length: float = 0.0381
    cells: int = 4
    min_cell_length: float = 0.005
    material: str = "ldpe"
    inner_min: float | None = None
    inner_max: float | None = None
    outer_max: float | None = None
    tau_inner: float = 0.05
    tau_outer: float = 0.05
    damping: float = 5.0

    def __post_init__(self) -> None:
        _ = self.apam  # the geometry checks live in Apam
        limit = 2 * self.membrane_length / math.pi
        _number("min_cell_length", self.min_cell_length, low=0.0, high=limit, low_open=True)
        if self.min_cell_length >= limit:
            raise _fail("min_cell_length", f"in (0, 2 * membrane_length / pi = {limit!r}) m",
                        self.min_cell_length)
        _ = self.limits  # the material name and limit checks live in ChamberLimits
        _number("tau_inner", self.tau_inner, low=0.0, high=3600.0)
        _number("tau_outer", self.tau_outer, low=0.0, high=3600.0)
        _number("damping", self.damping, low=0.0, high=1e6)

    @property
    def apam(self) -> Apam:
        return Apam(radius=self.radius, membrane_length=self.membrane_length, cells=self.cells)

    @property
    def limits(self) -> ChamberLimits:
        preset = material_limits(self.material)
        overrides = {
            name: value
            for name in ("inner_min", "inner_max", "outer_max")
            if (value := getattr(self, name)) is not None
        }
        return dataclasses.replace(preset, **overrides)

    @property
    def min_length(self) -> float:
        """cells * min_cell_length (m): the fully collapsed actuator."""
        return self.cells * self.min_cell_length

    @property
    def max_length(self) -> float:
        """cells * L0 (m): the taut membrane."""
        return self.cells * self.membrane_length


@dataclass(frozen=True)
class Node:
    """A truss node: a point mass, or a grounded point when ``fixed``.

    ``guide`` is a direction along which a free node is constrained to slide (the
    vertical guide of the single-actuator scene), or None for a free planar node.
    """

    name: str
    position: Vector
    mass: float = 0.0
    fixed: bool = False
    guide: Vector | None = None


@dataclass(frozen=True)
class RigidMember:
    """A rigid bar between two nodes (index pair into Scene.nodes)."""

    nodes: tuple[int, int]


@dataclass(frozen=True)
class ApamMember:
    """An APAM between two nodes (index pair into Scene.nodes) with its actuator spec."""

    nodes: tuple[int, int]
    actuator: ActuatorSpec


@dataclass(frozen=True)
class Scene:
    """A planar truss of nodes, rigid members and APAM members.

    | field            | meaning                                                  |
    |------------------|----------------------------------------------------------|
    | `name`           | scene name                                               |
    | `nodes`          | the nodes; at least one free node                        |
    | `apex`           | index of the node whose position is tracked              |
    | `apams`          | APAM members (at least one)                              |
    | `rigid_members`  | rigid bars                                               |
    | `gravity`        | gravitational acceleration (m/s^2), None when off        |
    | `time_step`      | env step (s)                                             |
    | `substeps`       | pymunk steps per env step; 0 = chosen from the stiffness |
    | `max_substeps`   | the ceiling of the substeps per env step (the adaptive   |
    |                  | mode's cap; a larger default batch count is refused)     |
    | `ground`         | height y (m) of a horizontal, frictionless ground that   |
    |                  | no free node passes below; None: no ground               |
    | `stiffness_goals`| default range (N/m) of the task's random stiffness goals |
    |                  | for this truss (None: TaskConfig's); the shipped scenes' |
    |                  | are feasible (``python -m apam_gym.reports.bench feasibility``)  |
    | `description`    | free text                                                |
    """

    name: str
    nodes: tuple[Node, ...]
    apex: int
    apams: tuple[ApamMember, ...]
    rigid_members: tuple[RigidMember, ...] = ()
    gravity: Vector | None = (0.0, -9.81)
    time_step: float = 0.02
    substeps: int = 0
    max_substeps: int = 2000
    ground: float | None = None
    stiffness_goals: tuple[float, float] | None = None
    description: str = ""

    @property
    def free_nodes(self) -> tuple[int, ...]:
        return tuple(i for i, node in enumerate(self.nodes) if not node.fixed)

    @property
    def apam_models(self) -> tuple[Apam, ...]:
        return tuple(member.actuator.apam for member in self.apams)

    @property
    def pneumatics(self) -> Pneumatics:
        """Every APAM's chambers: their limits and time constants."""
        specs = [member.actuator for member in self.apams]
        return Pneumatics.from_limits([s.limits for s in specs], [s.tau_inner for s in specs],
                                      [s.tau_outer for s in specs])

    def with_overrides(self, **changes: Any) -> Scene:
        """A copy with scene fields, or ``actuator`` fields for every APAM, replaced.

        Scene keys: ``gravity``, ``time_step``, ``substeps``, ``max_substeps``,
        ``apex_mass``; actuator keys: every ActuatorSpec field. Anything else raises.
        """
        scene_keys = SCENE_OVERRIDES - _ACTUATOR_KEYS - {"apex_mass"}
        actuator_keys = _ACTUATOR_KEYS
        unknown = set(changes) - SCENE_OVERRIDES
        if unknown:
            raise ValueError(
                f"unknown scene override(s) {sorted(unknown)}; allowed: {sorted(SCENE_OVERRIDES)}"
            )
        data = scene_to_dict(self)
        for key in scene_keys & set(changes):
            data[key] = changes[key]
        if "apex_mass" in changes:  # checked here, so that the error names the kwarg
            data["nodes"][self.apex]["mass"] = _number("apex_mass", changes["apex_mass"],
                                                       low=1e-4, high=1e3)
        for member in data["apams"]:
            member.update({k: changes[k] for k in actuator_keys & set(changes)})
        data.pop("actuator", None)
        return scene_from_dict(data)


_SCENE_KEYS = {"name", "description", "nodes", "apex", "apams", "rigid_members", "gravity",
               "time_step", "substeps", "max_substeps", "ground", "stiffness_goals", "actuator"}
_NODE_KEYS = {"name", "position", "mass", "fixed", "guide"}
_ACTUATOR_KEYS = {f.name for f in dataclasses.fields(ActuatorSpec)}
SCENE_OVERRIDES = frozenset(
    {"gravity", "time_step", "substeps", "max_substeps", "apex_mass"} | _ACTUATOR_KEYS)
"""Keys Scene.with_overrides (and so gym.make) accepts: scene fields, the apex mass, and
every ActuatorSpec field (applied to every APAM)."""


@dataclass(frozen=True)
class BendingDevice:
    """A bending device: ``cells`` cells of ``radius`` R and ``membrane_length`` L0 (m) on
    a disk stack of ``min_cell_length`` (m), disks of ``disk_mass`` (kg), a ``tip_mass``
    (kg) on the last, clamped at ``base`` (m) with its axis at ``base_angle`` (rad from
    +y, counter-clockwise); ``shear_stiffness`` (N/m) and the damping of the cells' gap
    (N s/m), bend (N m s) and shear (N s/m) rates; ``gravity`` (m/s^2, or None);
    ``time_step`` (s) and ``substeps`` per step (0: ``substeps_per_step``'s bound); the
    pressure limits (Pa) the frequency bound covers: inner in ``[inner_min,
    inner_max]``, outer chambers in ``[0, outer_max]``; ``quadrature_points`` strips per
    chamber sector; ``solver_iterations`` of pymunk's solver a substep (its edge joints and
    disk contacts: 20; a collapse of every cell at once wants more,
    docs/benchmarks/accuracy.md); a ``name`` and free-text ``description``, as a truss scene's.

    Read from YAML by ``load_device`` (``apam_gym/scenes/bender.yaml``, its file marked
    ``kind: bending_device``); the pressure limits are the pneumatics' (the env sets them
    from its material), not a scene key."""

    name: str = "bender"
    cells: int = 6
    radius: float = 0.0254
    membrane_length: float = 0.0381
    min_cell_length: float = 0.005
    disk_mass: float = 0.005
    tip_mass: float = 0.0
    base: tuple[float, float] = (0.0, 0.0)
    base_angle: float = 0.0
    shear_stiffness: float = 2.0e4
    gap_damping: float = 0.5
    bend_damping: float = 5.0e-3
    shear_damping: float = 0.5
    gravity: tuple[float, float] | None = (0.0, -9.81)
    time_step: float = 0.02
    substeps: int = 0
    inner_min: float = VACUUM_PA
    inner_max: float = 20_000.0
    outer_max: float = 20_000.0
    # Gauss-Legendre strips per chamber sector: 8 give every wrench within 2.6e-4 of 24's
    # (model.bending's, 1e-15 of exact) on random bent and sheared devices, at half the
    # step's cost (the strips were two thirds of it); the settled tip moved by 0.4 um
    quadrature_points: int = 8
    solver_iterations: int = 20
    description: str = ""

    def __post_init__(self) -> None:
        for name in ("name", "description"):
            if not isinstance(getattr(self, name), str):
                raise ValueError(f"{name} must be a string, got {getattr(self, name)!r}")
        if isinstance(self.cells, bool) or not isinstance(self.cells, int) or not 1 <= self.cells <= 64:
            raise ValueError(f"cells must be an integer in [1, 64], got {self.cells!r}")
        for name in ("disk_mass", "shear_stiffness", "time_step"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        for name in ("tip_mass", "gap_damping", "bend_damping", "shear_damping"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, int) or not 0 <= self.substeps <= 100_000:
            raise ValueError(f"substeps must be an integer in [0, 100000] (0 = the bound's), got {self.substeps!r}")
        if isinstance(self.quadrature_points, bool) or not isinstance(self.quadrature_points, int) or not (
                2 <= self.quadrature_points <= 64):
            raise ValueError(f"quadrature_points must be an integer in [2, 64], got {self.quadrature_points!r}")
        if isinstance(self.solver_iterations, bool) or not isinstance(self.solver_iterations, int) or not (
                1 <= self.solver_iterations <= 1000):
            raise ValueError(f"solver_iterations must be an integer in [1, 1000], got {self.solver_iterations!r}")
        for name in ("base", "gravity"):
            value = getattr(self, name)
            if value is None and name == "gravity":
                continue
            if (isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2
                    or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                               for v in value)):
                raise ValueError(f"{name} must be a pair of finite numbers" + (" or None" if name == "gravity" else "")
                                 + f", got {value!r}")
            object.__setattr__(self, name, (float(value[0]), float(value[1])))
        if isinstance(self.base_angle, bool) or not isinstance(self.base_angle, (int, float)) or not math.isfinite(
                self.base_angle):
            raise ValueError(f"base_angle must be a finite number (rad), got {self.base_angle!r}")
        _ = self.cell  # (checks the geometry: BendingCell's errors name the field)

    @property
    def masses(self) -> np.ndarray:
        """(cells,) the disks' masses above the base (kg): ``disk_mass``, the tip's with
        ``tip_mass`` more."""
        masses = np.full(self.cells, self.disk_mass)
        masses[-1] += self.tip_mass
        return masses

    @property
    def cell(self) -> BendingCell:
        return BendingCell(radius=self.radius, membrane_length=self.membrane_length,
                           min_cell_length=self.min_cell_length)


def _check_keys(where: str, data: Any, allowed: set[str], required: set[str]) -> None:
    if not isinstance(data, Mapping):
        raise ValueError(f"{where} must be a mapping, got {data!r}")
    unknown = set(data) - allowed
    if unknown:
        raise ValueError(f"unknown key(s) {sorted(unknown)} in {where}; allowed: {sorted(allowed)}")
    missing = required - set(data)
    if missing:
        raise ValueError(f"missing key(s) {sorted(missing)} in {where}")


def _actuator(where: str, data: Mapping[str, Any]) -> ActuatorSpec:
    _check_keys(where, data, _ACTUATOR_KEYS, set())
    try:
        return ActuatorSpec(**data)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{where}: {error}") from None


def scene_from_dict(data: Mapping[str, Any]) -> Scene:
    """Validate a scene mapping (as read from YAML) and build the Scene."""
    _check_keys("scene", data, _SCENE_KEYS, {"name", "nodes", "apex", "apams"})
    nodes = []
    names: dict[str, int] = {}
    if not isinstance(data["nodes"], Sequence) or len(data["nodes"]) < 2:
        raise _fail("nodes", "a list of at least 2 nodes", data["nodes"])
    for i, raw in enumerate(data["nodes"]):
        where = f"nodes[{i}]"
        _check_keys(where, raw, _NODE_KEYS, {"name", "position"})
        name = str(raw["name"])
        if name in names:
            raise ValueError(f"{where}.name {name!r} is used twice; node names must be unique")
        fixed = raw.get("fixed", False)
        if not isinstance(fixed, bool):
            raise _fail(f"{where}.fixed", "true or false", fixed)
        mass = _number(f"{where}.mass", raw.get("mass", 0.0), low=0.0, high=1e3)
        if not fixed and mass < 1e-4:
            raise _fail(f"{where}.mass", "in [0.0001, 1000] kg for a free node", mass)
        guide = raw.get("guide")
        if guide is not None:
            gx, gy = _vector(f"{where}.guide", guide)
            norm = math.hypot(gx, gy)
            if norm == 0 or fixed:
                raise _fail(f"{where}.guide", "a non-zero direction, on a free node", guide)
            guide = (gx / norm, gy / norm)
        names[name] = i
        nodes.append(Node(name, _vector(f"{where}.position", raw["position"]), mass, fixed, guide))

    def node_pair(where: str, pair: Any) -> tuple[int, int]:
        if not isinstance(pair, Sequence) or isinstance(pair, str) or len(pair) != 2:
            raise _fail(where, "a pair of node names", pair)
        if any(name not in names for name in pair):
            raise _fail(where, f"names of nodes among {sorted(names)}", pair)
        a, b = names[pair[0]], names[pair[1]]
        if a == b or (nodes[a].fixed and nodes[b].fixed):
            raise _fail(where, "two distinct nodes, not both fixed", pair)
        if math.dist(nodes[a].position, nodes[b].position) <= 0:
            raise _fail(where, "two nodes at different positions", pair)
        return a, b

    defaults = data.get("actuator", {}) or {}
    _check_keys("actuator", defaults, _ACTUATOR_KEYS, set())
    if not isinstance(data["apams"], Sequence) or not data["apams"]:
        raise _fail("apams", "a non-empty list of APAM members", data["apams"])
    apams = []
    for i, raw in enumerate(data["apams"]):
        where = f"apams[{i}]"
        _check_keys(where, raw, _ACTUATOR_KEYS | {"nodes"}, {"nodes"})
        pair = node_pair(f"{where}.nodes", raw["nodes"])
        spec = _actuator(where, {**defaults, **{k: v for k, v in raw.items() if k != "nodes"}})
        length = math.dist(nodes[pair[0]].position, nodes[pair[1]].position)
        if not spec.min_length <= length <= spec.max_length:
            raise _fail(f"{where} length (distance of its nodes)",
                        f"in [{spec.min_length!r}, {spec.max_length!r}] m", length)
        apams.append(ApamMember(pair, spec))
    rigid = tuple(
        RigidMember(node_pair(f"rigid_members[{i}]", pair))
        for i, pair in enumerate(data.get("rigid_members", []) or [])
    )
    if data["apex"] not in names or nodes[names[data["apex"]]].fixed:
        raise _fail("apex", f"the name of a free node among {sorted(names)}", data["apex"])
    gravity = data.get("gravity", (0.0, -9.81))
    gravity = None if gravity is None else _vector("gravity", gravity)
    if gravity == (0.0, 0.0):
        gravity = None
    substeps = data.get("substeps", 0)
    if isinstance(substeps, bool) or not isinstance(substeps, int) or not 0 <= substeps <= 100_000:
        raise _fail("substeps", "an integer in [0, 100000] (0 = adaptive)", substeps)
    max_substeps = data.get("max_substeps", 2000)
    if isinstance(max_substeps, bool) or not isinstance(max_substeps, int) or not (
        1 <= max_substeps <= 100_000
    ):
        raise _fail("max_substeps", "an integer in [1, 100000]", max_substeps)
    ground = data.get("ground")
    if ground is not None:
        ground = _number("ground", ground, low=-100.0, high=100.0)
        below = [node.name for node in nodes if node.position[1] < ground]
        if below:
            raise _fail("ground", f"at or below every node (nodes {below} start below it)", ground)
    goals = data.get("stiffness_goals")
    if goals is not None:
        low, high = _vector("stiffness_goals", goals)
        if not 1.0 <= low <= high <= 1e9:
            raise _fail("stiffness_goals", "[low, high] with 1 <= low <= high <= 1e9 N/m", goals)
        goals = (low, high)
    return Scene(
        name=str(data["name"]),
        description=str(data.get("description", "")),
        nodes=tuple(nodes),
        apex=names[data["apex"]],
        apams=tuple(apams),
        rigid_members=rigid,
        gravity=gravity,
        time_step=_number("time_step", data.get("time_step", 0.02), low=1e-5, high=1.0),
        substeps=substeps,
        max_substeps=max_substeps,
        ground=ground,
        stiffness_goals=goals,
    )


def scene_to_dict(scene: Scene) -> dict[str, Any]:
    """The plain mapping scene_from_dict reads back into an equal Scene."""
    return {
        "name": scene.name,
        "description": scene.description,
        "nodes": [
            {k: v for k, v in dataclasses.asdict(node).items() if v is not None}
            for node in scene.nodes
        ],
        "apex": scene.nodes[scene.apex].name,
        "apams": [
            {"nodes": [scene.nodes[i].name for i in member.nodes],
             **{k: v for k, v in dataclasses.asdict(member.actuator).items() if v is not None}}
            for member in scene.apams
        ],
        "rigid_members": [[scene.nodes[i].name for i in m.nodes] for m in scene.rigid_members],
        "gravity": scene.gravity,
        "time_step": scene.time_step,
        "substeps": scene.substeps,
        "max_substeps": scene.max_substeps,
        "ground": scene.ground,
        "stiffness_goals": scene.stiffness_goals,
    }


def _scene_dir() -> Path:
    return Path(str(resources.files("apam_gym") / "scenes"))


# a scene file's ``kind``: the robot it describes and the loader that reads it
SCENE_KINDS = ("truss", "bending_device")
# the keys of a bending device's scene file: BendingDevice's fields but the pneumatics'
_DEVICE_KEYS = ({f.name for f in dataclasses.fields(BendingDevice)} - {"inner_min", "inner_max", "outer_max"}
                | {"kind"})


def _read(name_or_path: str | Path) -> dict[str, Any]:
    """A scene file's mapping, by shipped name or path, with its ``kind`` checked."""
    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml"):
        names = sorted(p.stem for p in _scene_dir().glob("*.yaml"))
        if str(name_or_path) not in names:
            raise ValueError(f"scene must be one of {names} or a path to a .yaml file, got {name_or_path!r}")
        path = _scene_dir() / f"{name_or_path}.yaml"
    with open(path, encoding="utf-8") as stream:
        data = yaml.safe_load(stream)
    if not isinstance(data, Mapping):
        raise ValueError(f"scene {str(name_or_path)!r} must be a mapping, got {data!r}")
    kind = data.get("kind", "truss")
    if kind not in SCENE_KINDS:
        raise _fail("kind", f"one of {list(SCENE_KINDS)}", kind)
    return dict(data)


def available_scenes(kind: str = "truss") -> tuple[str, ...]:
    """Names of the scenes of ``kind`` (``"truss"`` or ``"bending_device"``) shipped with
    the package."""
    if kind not in SCENE_KINDS:
        raise _fail("kind", f"one of {list(SCENE_KINDS)}", kind)
    return tuple(sorted(p.stem for p in _scene_dir().glob("*.yaml") if _read(p).get("kind", "truss") == kind))


def load_scene(name_or_path: str | Path) -> Scene:
    """Load a shipped truss scene by name (``"triangle"``) or any truss scene YAML file by
    path."""
    data = _read(name_or_path)
    if data.pop("kind", "truss") != "truss":
        raise ValueError(f"scene {str(name_or_path)!r} is a bending device, not a truss: load it with "
                         "load_device, or gym.make('apam_gym/Bender-v0', scene=...)")
    return scene_from_dict(data)


def device_from_dict(data: Mapping[str, Any]) -> BendingDevice:
    """Validate a bending device's mapping (as read from YAML) and build the BendingDevice;
    an unknown key, or a field out of its range, raises ValueError naming it."""
    _check_keys("scene", data, _DEVICE_KEYS, {"name", "kind"})
    if data["kind"] != "bending_device":
        raise _fail("kind", "'bending_device' in a bending device's scene", data["kind"])
    # (BendingDevice takes YAML's lists for its pairs: it stores them as tuples of floats)
    return BendingDevice(**{key: value for key, value in data.items() if key != "kind"})


def device_to_dict(device: BendingDevice) -> dict[str, Any]:
    """The plain mapping device_from_dict reads back into an equal BendingDevice (the
    pneumatics' pressure limits left out)."""
    data = {key: value for key, value in dataclasses.asdict(device).items() if key in _DEVICE_KEYS}
    return {**data, "kind": "bending_device"}


def load_device(name_or_path: str | Path) -> BendingDevice:
    """Load a shipped bending device by name (``"bender"``) or any bending device's scene
    YAML file (``kind: bending_device``) by path."""
    data = _read(name_or_path)
    if data.get("kind", "truss") != "bending_device":
        raise ValueError(f"scene {str(name_or_path)!r} is a truss, not a bending device (kind: bending_device): "
                         "load it with load_scene")
    return device_from_dict(data)
