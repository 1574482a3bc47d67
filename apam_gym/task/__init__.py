"""The task: apex targets, loads, stiffness goals, reward terms and success
(``tracking``), and what the chamber limits allow (``feasibility``). No pymunk, no
gymnasium."""

from apam_gym.task.tracking import (
    LOADS,
    STIFFNESS_GOALS,
    TARGETS,
    Task,
    TaskConfig,
    reward_terms,
    stiffness_direction,
)

__all__ = ["LOADS", "STIFFNESS_GOALS", "TARGETS", "Task", "TaskConfig", "reward_terms", "stiffness_direction"]
