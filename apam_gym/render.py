"""pygame-ce rendering of a truss (imported only when an env has a render mode)."""

from __future__ import annotations

import numpy as np
import pygame

from apam_gym.pneumatics import Pneumatics
from apam_gym.scene import Scene
from apam_gym.world import World

__all__ = ["TrussRenderer"]

SIZE = 480
BACKGROUND = (250, 250, 247)
GROUND = (90, 90, 90)
RIGID = (70, 70, 70)
NODE = (30, 30, 30)
TARGET = (0, 150, 70)
LOAD = (200, 120, 0)


def _pressure_colour(level: float) -> tuple[int, int, int]:
    """Blue (range minimum) to red (range maximum)."""
    level = float(np.clip(level, 0.0, 1.0))
    return (int(40 + 200 * level), 70, int(240 - 200 * level))


class TrussRenderer:
    """Draws nodes, members (APAM width by outer pressure, colour by inner), target, load."""

    def __init__(self, scene: Scene, mode: str, fps: int) -> None:
        self.mode = mode
        self.fps = fps
        positions = np.array([node.position for node in scene.nodes])
        reach = max(m.actuator.max_length for m in scene.apams)
        low = positions.min(axis=0) - 0.6 * reach
        high = positions.max(axis=0) + 0.6 * reach
        self.scale = SIZE / float(np.max(high - low))
        self.origin = (low + high) / 2
        if mode == "human":
            pygame.display.init()
            self.screen = pygame.display.set_mode((SIZE, SIZE))
            pygame.display.set_caption(f"apam_gym: {scene.name}")
            self.clock = pygame.time.Clock()
        self.surface = pygame.Surface((SIZE, SIZE))

    def _pixel(self, point: np.ndarray) -> tuple[int, int]:
        x, y = (np.asarray(point) - self.origin) * self.scale
        return int(SIZE / 2 + x), int(SIZE / 2 - y)

    def draw(self, world: World, target: np.ndarray, load: np.ndarray,
             pneumatics: Pneumatics) -> np.ndarray | None:
        surface = self.surface
        surface.fill(BACKGROUND)
        positions = world.positions()
        scene = world.scene
        fixed = [i for i, node in enumerate(scene.nodes) if node.fixed]
        ground_y = min(positions[i][1] for i in fixed)
        left, right = self._pixel((positions[:, 0].min() - 1, ground_y)), self._pixel(
            (positions[:, 0].max() + 1, ground_y))
        pygame.draw.line(surface, GROUND, (0, left[1] + 4), (SIZE, right[1] + 4), 3)
        levels = (world.pressures - pneumatics.lower) / (pneumatics.upper - pneumatics.lower)
        for (a, b), level in zip(world.members, levels, strict=True):
            width = max(2, int(4 + 10 * level[1]))
            pygame.draw.line(surface, _pressure_colour(level[0]), self._pixel(positions[a]),
                             self._pixel(positions[b]), width)
        for a, b in world.rigid:
            pygame.draw.line(surface, RIGID, self._pixel(positions[a]), self._pixel(positions[b]), 4)
        for i, point in enumerate(positions):
            pygame.draw.circle(surface, NODE, self._pixel(point), 7 if i == scene.apex else 5)
        tx, ty = self._pixel(target)
        pygame.draw.line(surface, TARGET, (tx - 8, ty), (tx + 8, ty), 3)
        pygame.draw.line(surface, TARGET, (tx, ty - 8), (tx, ty + 8), 3)
        if np.any(load):
            start = self._pixel(positions[scene.apex])
            end = self._pixel(positions[scene.apex] + 0.005 * np.asarray(load))
            pygame.draw.line(surface, LOAD, start, end, 3)
            pygame.draw.circle(surface, LOAD, end, 4)
        if self.mode == "human":
            pygame.event.pump()
            self.screen.blit(surface, (0, 0))
            pygame.display.flip()
            self.clock.tick(self.fps)
            return None
        return np.transpose(np.array(pygame.surfarray.pixels3d(surface)), axes=(1, 0, 2)).copy()

    def close(self) -> None:
        if self.mode == "human":
            pygame.display.quit()
