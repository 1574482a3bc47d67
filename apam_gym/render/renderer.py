"""pygame-ce picture of a truss of APAMs (imported only when an env has a render mode).

Every APAM is drawn to scale as its stack of cells: the disks (length 2R across the axis),
the outer tube (radius R) and the inner membrane at the member's current length, from the
model's geometry (`apam_gym.render.geometry.membrane_outline`), with the inner and outer chambers
filled by their pressures. Around it: the ground, grounded-node anchors, guide rails,
rigid bars, the target, the apex load as an arrow with its size, a scale bar, the time and
a legend. The view is fitted once per scene to the truss's whole reach
(`apam_gym.render.geometry.reach_box`), so every frame of an episode has the same scale and size.

``python -m apam_gym.render.renderer DIR`` writes one frame per scene to ``DIR/<scene>.png``.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pygame

from apam_gym.model.pneumatics import Pneumatics
from apam_gym.render.geometry import membrane_outline, reach_box
from apam_gym.scene import ActuatorSpec, Scene
from apam_gym.sim.truss_world import TrussWorld

__all__ = ["FRAME_SIZE", "TrussRenderer", "draw_arrow", "draw_cross", "pressure_colour", "write_scene_frames"]

FRAME_SIZE = (640, 480)
"""Width and height of every frame (px); divisible by 16, as video encoders want."""
LEGEND_HEIGHT = 88  # px, the strip under the view
VIEW_MARGIN = 14  # px around the reach box
OUTLINE_POINTS = 17  # points per membrane arc: smooth at the largest drawn cells (~60 px)

BACKGROUND = (250, 250, 246)
LEGEND_BACKGROUND = (236, 236, 230)
INK = (35, 35, 35)
GROUND = (110, 105, 95)
GUIDE = (150, 150, 150)
DISK = (40, 40, 48)
TUBE = (95, 95, 105)
MEMBRANE = (25, 25, 30)
RIGID = (120, 120, 125)
NODE = (20, 20, 20)
TARGET = (0, 140, 60)
LOAD = (190, 30, 150)

# Colour map of the chamber pressures: full vacuum to 0 Pa to the highest command.
VACUUM_COLOUR = (35, 85, 185)
ZERO_COLOUR = (226, 226, 218)
HIGH_COLOUR = (215, 70, 25)

LOAD_PIXELS_PER_NEWTON = 14.0  # the load arrow's length (px per N), the same in every scene
DISK_THICKNESS = 5  # px: the disks' thickness is not to scale, their length is
HOLD_STIFFNESS = 800.0  # N/m per member in the frames of write_scene_frames
SCALE_BAR_CHOICES = (0.01, 0.02, 0.05, 0.1, 0.2, 0.5)  # m


def pressure_colour(pressure: float, lowest: float, highest: float) -> tuple[int, int, int]:
    """Colour of a chamber at ``pressure`` (Pa): blue for vacuum, grey at 0, red above.

    The two sides are scaled separately, vacuum by ``lowest`` (< 0) and overpressure by
    ``highest`` (> 0), so that 0 Pa, the atmosphere, always has the same neutral grey.
    """
    if pressure < 0:
        level, end = (pressure / lowest if lowest < 0 else 0.0), VACUUM_COLOUR
    else:
        level, end = (pressure / highest if highest > 0 else 0.0), HIGH_COLOUR
    level = float(np.clip(level, 0.0, 1.0))
    return tuple(round(z + level * (e - z)) for z, e in zip(ZERO_COLOUR, end, strict=True))


def _nice_scale_bar(pixels_per_metre: float, longest: float = 120.0) -> float:
    """The longest of SCALE_BAR_CHOICES (m) that fits in ``longest`` pixels."""
    fitting = [m for m in SCALE_BAR_CHOICES if m * pixels_per_metre <= longest]
    return fitting[-1] if fitting else SCALE_BAR_CHOICES[0]


def _length_label(metres: float) -> str:
    return f"{100 * metres:g} cm" if metres < 1 else f"{metres:g} m"


class TrussRenderer:
    """Draws a truss (a TrussWorld) into a fixed-size frame: rgb_array returns it, human shows it."""

    def __init__(self, scene: Scene, mode: str, fps: int) -> None:
        self.mode = mode
        self.fps = fps
        self.scene = scene
        width, height = FRAME_SIZE
        self.view = pygame.Rect(0, 0, width, height - LEGEND_HEIGHT)
        positions = np.array([node.position for node in scene.nodes], dtype=float)
        fixed = [i for i, node in enumerate(scene.nodes) if node.fixed]
        ground = getattr(scene, "ground", None)  # a scene field added with the ground contact
        self.ground = float(ground) if ground is not None else (
            float(positions[fixed, 1].min()) if fixed else None)
        low, high = reach_box(scene)
        if self.ground is not None:  # the view ends just under the ground (anything lower is cut)
            low = np.array([low[0], max(low[1], self.ground)])
            high = np.array([high[0], max(high[1], self.ground)])
        radius = max(m.actuator.radius for m in scene.apams)
        low, high = low - radius, high + radius  # the disks stick out by R across a member
        if self.ground is not None:
            low[1] = min(low[1], self.ground - 0.4 * radius)  # room for the ground's hatching
        span = np.maximum(high - low, 1e-3)
        self.scale = float(min((self.view.width - 2 * VIEW_MARGIN) / span[0],
                               (self.view.height - 2 * VIEW_MARGIN) / span[1]))
        self.origin = (low + high) / 2
        pygame.font.init()
        self.font = pygame.font.Font(None, 18)
        self.small_font = pygame.font.Font(None, 15)
        if mode == "human":
            pygame.display.init()
            self.screen = pygame.display.set_mode(FRAME_SIZE)
            pygame.display.set_caption(f"apam_gym: {scene.name}")
            self.clock = pygame.time.Clock()
        self.surface = pygame.Surface(FRAME_SIZE)

    # -- coordinates -------------------------------------------------------------------
    def pixels(self, points: np.ndarray) -> np.ndarray:
        """World points (m, y up) to frame pixels (x right, y down), as floats; (..., 2)."""
        offset = (np.asarray(points, dtype=float) - self.origin) * self.scale
        return np.stack([self.view.centerx + offset[..., 0], self.view.centery - offset[..., 1]], axis=-1)

    def pixel(self, point: np.ndarray) -> tuple[int, int]:
        """One world point (m) to the frame pixel (column, row) it falls in."""
        x, y = self.pixels(point)
        return round(float(x)), round(float(y))

    # -- the frame ---------------------------------------------------------------------
    def draw(self, world: TrussWorld, target: np.ndarray, load: np.ndarray, pneumatics: Pneumatics,
             time: float | None = None) -> np.ndarray | None:
        """Draw the state; returns the (H, W, 3) uint8 frame in rgb_array mode, else None."""
        surface = self.surface
        surface.fill(BACKGROUND)
        surface.set_clip(self.view)
        positions = world.positions()
        scene = world.scene
        lowest, highest = float(np.min(pneumatics.lower)), float(np.max(pneumatics.upper))
        for i, node in enumerate(scene.nodes):
            if node.guide is not None and not node.fixed:
                self._draw_guide(positions[i], np.asarray(node.guide, dtype=float))
        self._draw_ground()  # over the guide rails: they end at the ground
        for i, (a, b) in enumerate(world.members):
            self._draw_apam(scene.apams[i].actuator, positions[a], positions[b],
                            world.pressures[i], lowest, highest)
        for a, b in world.rigid:
            self._draw_rigid(positions[a], positions[b])
        for i, node in enumerate(scene.nodes):
            if node.fixed:
                self._draw_anchor(positions[i])
            pygame.draw.circle(surface, NODE, self.pixel(positions[i]), 6 if i == scene.apex else 4)
        self._draw_target(np.asarray(target, dtype=float))
        self._draw_load(positions[scene.apex], np.asarray(load, dtype=float), np.asarray(target, dtype=float))
        self._draw_scale_bar()
        if time is not None:
            surface.blit(self.font.render(f"{scene.name}   t = {time:.2f} s", True, INK), (10, 8))
        surface.set_clip(None)
        self._draw_legend(lowest, highest)
        if self.mode == "human":
            pygame.event.pump()
            self.screen.blit(surface, (0, 0))
            pygame.display.flip()
            self.clock.tick(self.fps)
            return None
        return np.transpose(np.array(pygame.surfarray.pixels3d(surface)), axes=(1, 0, 2)).copy()

    def _draw_ground(self) -> None:
        if self.ground is None:
            return
        y = self.pixel((0.0, self.ground))[1]
        pygame.draw.rect(self.surface, (232, 229, 220), (0, y, self.view.width, self.view.bottom - y))
        for x in range(-20, self.view.width + 20, 10):
            pygame.draw.line(self.surface, GROUND, (x, y + 12), (x + 12, y), 1)
        pygame.draw.rect(self.surface, BACKGROUND, (0, y + 13, self.view.width, self.view.bottom))
        pygame.draw.line(self.surface, GROUND, (0, y), (self.view.width, y), 2)

    def _draw_guide(self, point: np.ndarray, direction: np.ndarray) -> None:
        """The rail a guided node slides on: a dashed line through it, across the view."""
        direction = direction / np.linalg.norm(direction)
        reach = 2 * max(self.view.size) / self.scale
        start, end = self.pixels(point - reach * direction), self.pixels(point + reach * direction)
        steps = int(np.hypot(*(end - start)) // 8)
        for k in range(0, steps, 2):
            a = start + (end - start) * k / steps
            b = start + (end - start) * (k + 1) / steps
            pygame.draw.line(self.surface, GUIDE, a, b, 2)

    def _draw_apam(self, actuator: ActuatorSpec, start: np.ndarray, end: np.ndarray, pressures: np.ndarray,
                   lowest: float, highest: float) -> None:
        """The cells of one APAM between its nodes, to scale, chambers coloured by pressure."""
        R, L0, cells = actuator.radius, actuator.membrane_length, actuator.cells
        length = float(np.linalg.norm(end - start))
        if length <= 0:
            return
        axis = (end - start) / length
        normal = np.array([-axis[1], axis[0]])
        cell = min(length / cells, L0)
        p_in, p_out = float(pressures[0]), float(pressures[1])
        if p_out > p_in:
            outline = membrane_outline(R, L0, cell, OUTLINE_POINTS)
        else:  # inflated beam (paper II-B): the empty outer chamber, membrane against the tube
            outline = np.array([[0.0, R], [cell, R]])
        inner = np.vstack([outline, outline[::-1] * [1.0, -1.0]])
        tube = np.array([[0.0, R], [cell, R], [cell, -R], [0.0, -R]])
        inner_colour = pressure_colour(p_in, lowest, highest)
        outer_colour = pressure_colour(p_out, lowest, highest)

        def frame_pixels(local: np.ndarray, k: int) -> np.ndarray:
            x = local[:, :1] + k * length / cells
            return self.pixels(start + x * axis + local[:, 1:] * normal)

        for k in range(cells):  # every fill before any line, so that no fill covers a line
            pygame.draw.polygon(self.surface, outer_colour, frame_pixels(tube, k))
            pygame.draw.polygon(self.surface, inner_colour, frame_pixels(inner, k))
        for side in (1.0, -1.0):
            pygame.draw.line(self.surface, TUBE, *self.pixels(start + side * R * normal + [[0.0, 0.0], end - start]), 2)
            for k in range(cells):
                pygame.draw.lines(self.surface, MEMBRANE, False, frame_pixels(outline * [1.0, side], k), 2)
        for k in range(cells + 1):
            centre = start + k * (length / cells) * axis
            pygame.draw.line(self.surface, DISK, self.pixels(centre + R * normal),
                             self.pixels(centre - R * normal), DISK_THICKNESS)

    def _draw_rigid(self, start: np.ndarray, end: np.ndarray) -> None:
        a, b = self.pixel(start), self.pixel(end)
        pygame.draw.line(self.surface, INK, a, b, 11)
        pygame.draw.line(self.surface, RIGID, a, b, 7)

    def _draw_anchor(self, point: np.ndarray) -> None:
        """A grounded node: a pin on a hatched foot."""
        x, y = self.pixel(point)
        triangle = [(x, y), (x - 10, y + 14), (x + 10, y + 14)]
        pygame.draw.polygon(self.surface, (175, 170, 160), triangle)
        pygame.draw.polygon(self.surface, INK, triangle, 2)
        pygame.draw.line(self.surface, INK, (x - 15, y + 15), (x + 15, y + 15), 2)
        for dx in range(-15, 15, 6):
            pygame.draw.line(self.surface, INK, (x + dx, y + 22), (x + dx + 6, y + 16), 1)

    def _draw_target(self, target: np.ndarray) -> None:
        x, y = self.pixel(target)
        pygame.draw.circle(self.surface, TARGET, (x, y), 9, 2)
        for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            pygame.draw.line(self.surface, TARGET, (x + 4 * dx, y + 4 * dy), (x + 15 * dx, y + 15 * dy), 2)

    def _draw_load(self, apex: np.ndarray, load: np.ndarray, target: np.ndarray) -> None:
        """The load as an arrow onto the apex, its length proportional to the force.

        Its size is written beside the arrow, on the side away from the target's cross-hair.
        """
        force = float(np.linalg.norm(load))
        if force == 0:
            return
        tip = self.pixels(apex)
        direction = np.array([load[0], -load[1]]) / force  # pixel y points down
        tip = tip - 7 * direction  # stop at the node's rim
        tail = tip - LOAD_PIXELS_PER_NEWTON * force * direction
        draw_arrow(self.surface, LOAD, tail, tip, 3)
        label = self.font.render(f"{force:.1f} N", True, LOAD)
        side = np.array([-direction[1], direction[0]])
        middle = (tail + tip) / 2
        side = -side if np.dot(side, self.pixels(target) - middle) > 0 else side
        half_extent = abs(side[0]) * label.get_width() / 2 + abs(side[1]) * label.get_height() / 2
        centre = middle + (half_extent + 6) * side
        _blit_on_patch(self.surface, label, label.get_rect(center=(float(centre[0]), float(centre[1]))))

    def _draw_scale_bar(self) -> None:
        metres = _nice_scale_bar(self.scale)
        pixels = round(metres * self.scale)
        right, y = self.view.right - 14, 24
        left = right - pixels
        pygame.draw.line(self.surface, INK, (left, y), (right, y), 3)
        for x in (left, right):
            pygame.draw.line(self.surface, INK, (x, y - 5), (x, y + 5), 2)
        label = self.font.render(_length_label(metres), True, INK)
        self.surface.blit(label, label.get_rect(midbottom=((left + right) / 2, y - 5)))

    # -- the legend --------------------------------------------------------------------
    def _draw_legend(self, lowest: float, highest: float) -> None:
        surface, font, small = self.surface, self.font, self.small_font
        top = self.view.bottom
        pygame.draw.rect(surface, LEGEND_BACKGROUND, (0, top, self.view.width, LEGEND_HEIGHT))
        pygame.draw.line(surface, GROUND, (0, top), (self.view.width, top), 1)
        # Colour bar, linear in pressure.
        left, width, bar_top = 12, 200, top + 28
        surface.blit(font.render("chamber pressure (kPa)", True, INK), (left, top + 9))
        for x in range(width):
            pressure = lowest + (highest - lowest) * (x + 0.5) / width
            pygame.draw.line(surface, pressure_colour(pressure, lowest, highest),
                             (left + x, bar_top), (left + x, bar_top + 14))
        pygame.draw.rect(surface, INK, (left, bar_top, width, 15), 1)
        for kpa in _pressure_ticks(lowest / 1e3, highest / 1e3):
            x = left + width * (kpa * 1e3 - lowest) / (highest - lowest)
            pygame.draw.line(surface, INK, (x, bar_top + 14), (x, bar_top + 19), 1)
            label = small.render(f"{kpa:g}", True, INK)
            surface.blit(label, label.get_rect(midtop=(x, bar_top + 21)))
        surface.blit(small.render("vacuum", True, INK), (left, top + LEGEND_HEIGHT - 14))
        atmosphere = left + width * (0.0 - lowest) / (highest - lowest)
        if lowest < 0 < highest:
            label = small.render("atm.", True, INK)
            surface.blit(label, label.get_rect(midtop=(atmosphere, top + LEGEND_HEIGHT - 14)))
        # A cell glyph naming the two chambers.
        self._draw_cell_glyph(pygame.Rect(236, top + 10, 34, 52), lowest, highest)
        text_left = 282
        geometries = {(m.actuator.radius, m.actuator.membrane_length, m.actuator.cells) for m in self.scene.apams}
        lines = ["inner chamber: inside the membrane", "outer chamber: membrane to tube"]
        if len(geometries) == 1:
            ((radius, membrane_length, cells),) = geometries
            lines += [f"to scale: disks 2R = {200 * radius:.1f} cm,",
                      f"{cells} cells of L0 = {100 * membrane_length:.2f} cm"]
        else:
            lines += ["APAMs drawn to scale"]
        for row, line in enumerate(lines):
            surface.blit(small.render(line, True, INK), (text_left, top + 10 + 17 * row))
        self._draw_symbol_keys(pygame.Rect(500, top + 14, 140, LEGEND_HEIGHT - 14))

    def _draw_symbol_keys(self, box: pygame.Rect) -> None:
        """The symbols of this scene, one a row: target and load, then what the scene has."""
        surface, small = self.surface, self.small_font
        x = box.left
        keys = ["target", "load"]
        keys += ["rigid bar"] if self.scene.rigid_members else []
        keys += ["guide rail"] if any(n.guide is not None and not n.fixed for n in self.scene.nodes) else []
        keys += ["grounded node"] if any(n.fixed for n in self.scene.nodes) else []
        for row, key in enumerate(keys):
            y = box.top + 18 * row
            if key == "target":
                draw_cross(surface, TARGET, (x + 8, y))
                text = "target"
            elif key == "load":
                draw_arrow(surface, LOAD, np.array([x - 2.0, y]), np.array([x + 18.0, y]), 3)
                text = "load, length ~ force"
            elif key == "rigid bar":
                pygame.draw.line(surface, INK, (x - 1, y), (x + 17, y), 9)
                pygame.draw.line(surface, RIGID, (x, y), (x + 16, y), 5)
                text = "rigid bar"
            elif key == "guide rail":
                for dx in (0, 8):
                    pygame.draw.line(surface, GUIDE, (x + dx, y), (x + dx + 5, y), 2)
                text = "guide rail"
            else:
                triangle = [(x + 8, y - 6), (x + 2, y + 3), (x + 14, y + 3)]
                pygame.draw.polygon(surface, (175, 170, 160), triangle)
                pygame.draw.polygon(surface, INK, triangle, 1)
                pygame.draw.line(surface, INK, (x, y + 5), (x + 16, y + 5), 2)
                text = "grounded node"
            surface.blit(small.render(text, True, INK), (x + 24, y - 5))

    def _draw_cell_glyph(self, box: pygame.Rect, lowest: float, highest: float) -> None:
        """One contracted cell on its side, inner chamber at vacuum, outer at overpressure."""
        R, L0 = 1.0, 1.5
        outline = membrane_outline(R, L0, 0.75 * L0, OUTLINE_POINTS)
        pixels_per_unit = box.height / (2 * R)

        def to_box(local: np.ndarray) -> list[tuple[float, float]]:
            # cell axis vertical, like a standing APAM: local x up, y across
            return [(box.centerx + py * pixels_per_unit, box.bottom - px * pixels_per_unit * box.height
                     / (0.75 * L0 * pixels_per_unit)) for px, py in local]

        tube = np.array([[0.0, R], [0.75 * L0, R], [0.75 * L0, -R], [0.0, -R]])
        inner = np.vstack([outline, outline[::-1] * [1.0, -1.0]])
        pygame.draw.polygon(self.surface, pressure_colour(0.6 * highest, lowest, highest), to_box(tube))
        pygame.draw.polygon(self.surface, pressure_colour(0.6 * lowest, lowest, highest), to_box(inner))
        for side in (1.0, -1.0):
            pygame.draw.lines(self.surface, MEMBRANE, False, to_box(outline * [1.0, side]), 2)
            pygame.draw.line(self.surface, TUBE, *to_box(tube[:2] * [1.0, side]), 1)
        for x in (0.0, 0.75 * L0):
            pygame.draw.line(self.surface, DISK, *to_box(np.array([[x, R], [x, -R]])), 4)

    def close(self) -> None:
        if self.mode == "human":
            pygame.display.quit()


def _pressure_ticks(lowest_kpa: float, highest_kpa: float) -> list[float]:
    """Round tick values (kPa) on the colour bar: multiples of 50, 0 and the ends' neighbours."""
    ticks = [float(k) for k in range(int(np.ceil(lowest_kpa / 50)) * 50, int(highest_kpa) + 1, 50)]
    top = float(np.floor(highest_kpa))
    if all(abs(top - t) >= 12 for t in ticks):
        ticks.append(top)
    return ticks


def _blit_on_patch(surface: pygame.Surface, label: pygame.Surface, box: pygame.Rect) -> None:
    """Text on a patch of background, legible over whatever is drawn beneath."""
    pygame.draw.rect(surface, BACKGROUND, box.inflate(4, 2), border_radius=3)
    surface.blit(label, box)


def draw_arrow(surface: pygame.Surface, colour, tail: np.ndarray, tip: np.ndarray, width: int) -> None:
    direction = tip - tail
    size = float(np.hypot(*direction))
    if size == 0:
        return
    direction = direction / size
    side = np.array([-direction[1], direction[0]])
    head = min(12.0, 0.6 * size)
    pygame.draw.line(surface, colour, tail, tip - 0.8 * head * direction, width)
    pygame.draw.polygon(surface, colour, [tip, tip - head * direction + 0.45 * head * side,
                                          tip - head * direction - 0.45 * head * side])


def draw_cross(surface: pygame.Surface, colour, centre: tuple[float, float]) -> None:
    x, y = centre
    pygame.draw.circle(surface, colour, (x, y), 6, 2)
    pygame.draw.line(surface, colour, (x - 10, y), (x + 10, y), 2)
    pygame.draw.line(surface, colour, (x, y - 10), (x, y + 10), 2)


def write_scene_frames(directory: str | Path, steps: int = 30, seed: int = 0) -> list[Path]:
    """One PNG per registered scene, ``directory/<scene>.png``, after a short seeded episode,
    and one of the bending device, ``directory/bender.png``.

    Every APAM is commanded the pressures whose rest length is its start length at a
    member stiffness of HOLD_STIFFNESS (``Apam.pressures_for``), under a constant 1 N, -3 N
    apex load: the truss stands near its start, sagging under its weight and the load,
    and its members' chambers differ in pressure where their lengths differ.
    """
    import gymnasium as gym

    from apam_gym import ENVIRONMENTS
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for id_name, (name, *_) in ENVIRONMENTS.items():
        env = gym.make(f"apam_gym/{id_name}-v0", render_mode="rgb_array", load="constant",
                       load_force=(1.0, -3.0))
        env.reset(seed=seed)
        model = env.unwrapped
        command = np.array([apam.pressures_for(length, 0.0, HOLD_STIFFNESS)
                            for apam, length in zip(model.scene.apam_models, model.world.lengths(), strict=True)])
        action = model.pneumatics.action_from_command(model.pneumatics.clip(command))
        for _ in range(steps):
            env.step(action)
        frame = env.render()
        env.close()
        path = directory / f"{name}.png"
        pygame.image.save(pygame.surfarray.make_surface(np.transpose(frame, (1, 0, 2))), path)
        written.append(path)
    # the bending device: bent under vacuum, one side pressurised, against a target
    env = gym.make("apam_gym/Bender-v0", render_mode="rgb_array", load="constant", load_force=(0.0, -0.03))
    env.reset(seed=seed)
    action = env.unwrapped.config.actions_from_commands(np.array([-12e3, 0.0, 15e3]))
    for _ in range(3 * steps):
        env.step(action)
    frame = env.render()
    env.close()
    path = directory / "bender.png"
    pygame.image.save(pygame.surfarray.make_surface(np.transpose(frame, (1, 0, 2))), path)
    written.append(path)
    return written


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m apam_gym.render.renderer [OUT]``: a frame of every registered scene."""
    parser = argparse.ArgumentParser(prog="python -m apam_gym.render.renderer",
                                     description="Write one frame of every registered scene (the README's frames).")
    parser.add_argument("out", nargs="?", default="docs/frames", help="directory of the PNGs (default docs/frames)")
    for written_path in write_scene_frames(parser.parse_args(argv).out):
        print(written_path)


if __name__ == "__main__":
    main()
