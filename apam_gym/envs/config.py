"""The kwargs of ``gym.make`` and ``gym.make_vec``, checked once: the one configuration the
single env and the native vector env are built from (``EnvConfig``), and what follows from
it without a simulator: the pneumatics, the spaces, the starting pressures and the model a
controller may know (``EnvModel``)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np
from gymnasium import spaces

from apam_gym.model import statics
from apam_gym.model.actuator import Apam
from apam_gym.model.member_model import MemberModel
from apam_gym.model.pneumatics import Pneumatics
from apam_gym.scene import SCENE_OVERRIDES, Scene, load_scene
from apam_gym.task.tracking import TaskConfig

__all__ = ["INTEGRATORS", "OBSERVATION_MODES", "RENDER_MODES", "EnvConfig", "EnvModel", "reset_pressures",
           "start_pressures"]

# the single env's worlds (its ``integrator`` kwarg): one truss of the vector env's engine,
# and the same engine at adaptive substeps (AdaptiveWorld)
INTEGRATORS = ("batch", "adaptive")
OBSERVATION_MODES = ("flat", "goal")
RENDER_MODES = ("rgb_array", "human")
_TASK_OPTIONS = frozenset(f.name for f in dataclasses.fields(TaskConfig))


@dataclass(frozen=True)
class EnvConfig:
    """Everything an env of the package is built from: the scene (with its overrides), the
    task configuration, the pneumatics, and the env's own options. ``from_kwargs`` takes
    ``gym.make``'s kwargs and checks each one, naming the field and what it allows."""

    scene: Scene
    task: TaskConfig
    pneumatics: Pneumatics
    observation_mode: str = "flat"
    reset_noise: float = 0.0
    integrator: str = "batch"
    render_mode: str | None = None

    @classmethod
    def from_kwargs(cls, scene: str | Scene = "triangle", *, render_mode: str | None = None,
                    observation_mode: str = "flat", reset_noise: float = 0.0, integrator: str = "batch",
                    **options: Any) -> EnvConfig:
        """The configuration of ``gym.make(id, **kwargs)``: ``scene`` a name, a YAML path or a
        Scene; ``options`` the scene overrides (``SCENE_OVERRIDES``) and TaskConfig's fields.
        An unknown kwarg or a value out of its range raises ValueError naming it."""
        unknown = set(options) - SCENE_OVERRIDES - _TASK_OPTIONS
        if unknown:
            raise ValueError(
                f"unknown option(s) {sorted(unknown)}; allowed: scene, render_mode, "
                f"observation_mode, reset_noise, integrator, {sorted(SCENE_OVERRIDES | _TASK_OPTIONS)}"
            )
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {sorted(INTEGRATORS)}, got {integrator!r}")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be None or one of {list(RENDER_MODES)}, got {render_mode!r}")
        if observation_mode not in OBSERVATION_MODES:
            raise ValueError(f"observation_mode must be 'flat' or 'goal', got {observation_mode!r}")
        if not (isinstance(reset_noise, (int, float)) and 0.0 <= reset_noise <= 1.0):
            raise ValueError(f"reset_noise must be in [0, 1], got {reset_noise!r}")
        base = scene if isinstance(scene, Scene) else load_scene(scene)
        scene_changes = {k: v for k, v in options.items() if k in SCENE_OVERRIDES}
        scene = base.with_overrides(**scene_changes) if scene_changes else base
        task_options = {k: v for k, v in options.items() if k in _TASK_OPTIONS}
        if scene.stiffness_goals is not None:  # the scene's feasible goals by default
            task_options.setdefault("stiffness_goal_range", scene.stiffness_goals)
        return cls(scene, TaskConfig().replace(task_options), scene.pneumatics, observation_mode,
                   float(reset_noise), integrator, render_mode)

    @property
    def apams(self) -> int:
        """The number of APAMs n (the action has 2 n entries)."""
        return len(self.scene.apams)

    def action_space(self) -> spaces.Box:
        """``Box(-1, 1, (2 n,), float32)``: every chamber's command, mapped onto its range."""
        return spaces.Box(-1.0, 1.0, shape=(2 * self.apams,), dtype=np.float32)

    def observation_space(self) -> spaces.Space:
        """One env's observation space: the flat Box, or the goal mode's Dict (the rows of
        ``ApamEnv``'s docstring)."""
        def box(size: int) -> spaces.Box:
            return spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float64)

        n = self.apams
        extra = 2 * self.task.has_load + 2 * self.task.has_stiffness_goal
        if self.observation_mode == "flat":
            return box(6 + 3 * n + extra)
        goal = 2 + self.task.has_stiffness_goal
        return spaces.Dict({
            "observation": box(4 + 3 * n + extra),
            "achieved_goal": box(goal),
            "desired_goal": box(goal),
        })

    def model(self, members: tuple[MemberModel, ...]) -> EnvModel:
        """What a model-based controller may know, with the simulation's member models."""
        return EnvModel(self.scene, self.scene.apam_models, self.pneumatics, members, self.task)


@dataclass(frozen=True)
class EnvModel:
    """What a model-based controller may know about an env (``env.unwrapped.model``):
    the scene, each APAM's model and the simulation's member models, the pneumatics
    (limits, time constants), and the task configuration, which fixes the observation's
    layout (the rows of the env's docstring, with the module's scales)."""

    scene: Scene
    apams: tuple[Apam, ...]
    pneumatics: Pneumatics
    members: tuple[MemberModel, ...]
    task: TaskConfig

    @property
    def statics(self) -> ModuleType:
        """The statics functions (a property, not a field: a module cannot be pickled)."""
        return statics


def reset_pressures(pneumatics: Pneumatics, reset_noise: float, rng: np.random.Generator,
                    count: int | None = None) -> np.ndarray:
    """The pressures an episode starts from: ``start_pressures``, each chamber spread
    uniformly within ``reset_noise`` of its range around them (none at 0); one (n, 2), or
    ``count`` of them (count, n, 2)."""
    pressures = start_pressures(pneumatics)
    if count is not None:
        pressures = np.repeat(pressures[None], count, axis=0)
    if reset_noise > 0:
        spread = reset_noise * (pneumatics.upper - pneumatics.lower) / 2
        pressures = pneumatics.clip(pressures + rng.uniform(-1.0, 1.0, size=pressures.shape) * spread)
    return pressures


def start_pressures(pneumatics: Pneumatics) -> np.ndarray:
    """The starting chamber pressures (n, 2): p_in = 0, p_out at the middle of its range.

    With p_in = 0 every member's rest length is then the model's L_crit.
    """
    return np.column_stack([np.zeros(pneumatics.n),
                            0.5 * (pneumatics.lower[:, 1] + pneumatics.upper[:, 1])])
