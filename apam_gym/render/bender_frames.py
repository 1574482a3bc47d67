"""pygame-ce picture of the bending device (imported only when asked for: ``BenderEnv``'s
``rgb_array`` frames and the paper's Fig. 14 frames).

Every cell is drawn to scale between its two disks: on each side the membrane at that
side's chord (the paper's cell profile, ``render.geometry.membrane_outline``), the outer
chamber between it and the tube's line coloured by that side's pressure (chamber 0 on
the +x side, the tied chambers 1 and 2 opposite), the inner chamber between the two
membranes by the inner pressure; an outer chamber at or below the inner pressure lies
empty against the tube (the inflated beam). Around it: the clamped base, the target, the
tip load as an arrow, a scale bar and the pressures.
"""

from __future__ import annotations

import numpy as np
import pygame

from apam_gym.render.geometry import membrane_outline
from apam_gym.render.renderer import (
    BACKGROUND,
    DISK,
    GROUND,
    INK,
    LOAD,
    MEMBRANE,
    TARGET,
    draw_arrow,
    draw_cross,
    pressure_colour,
)
from apam_gym.scene import BendingDevice

__all__ = ["FRAME_SIZE", "device_frame"]

FRAME_SIZE = (480, 480)
"""Width and height of every frame (px)."""
OUTLINE_POINTS = 13
LOAD_PIXELS_PER_NEWTON = 400.0  # the tip loads are tenths of a newton


def _view(device: BendingDevice) -> tuple[np.ndarray, float]:
    """The frame's lower-left corner (m) and scale (px/m): the device's whole reach, every
    cell taut, about its base, the same in every frame of a device."""
    reach = device.cells * device.membrane_length + device.radius
    width = FRAME_SIZE[0] * 0.9
    scale = width / (2 * reach)
    corner = np.array(device.base) - [reach / 0.9, 0.35 * reach / 0.9]
    return corner, scale


def device_frame(device: BendingDevice, poses: np.ndarray, target: np.ndarray | None, commands, load=None,
                 caption: str | None = None) -> np.ndarray:
    """(H, W, 3) uint8 frame of ``device`` at the disks' ``poses`` ((cells + 1, 3), the
    base's first), chambers at ``commands`` ``(p_in, p_near, p_opposite)`` (Pa), with a
    ``target`` (m, or None), a tip ``load`` (N, or None) and a ``caption``."""
    if not pygame.font.get_init():
        pygame.font.init()
    surface = pygame.Surface(FRAME_SIZE)
    surface.fill(BACKGROUND)
    corner, scale = _view(device)

    def pixels(points) -> list[tuple[float, float]]:
        points = np.atleast_2d(points)
        xy = (points - corner) * scale
        return [(float(x), FRAME_SIZE[1] - float(y)) for x, y in xy]

    R, L0 = device.radius, device.membrane_length
    p_in, near, opposite = (float(p) for p in commands)
    lowest, highest = device.inner_min, max(device.inner_max, device.outer_max)
    poses = np.asarray(poses, dtype=float)
    sides = np.stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])], axis=1)
    membranes = []
    for i in range(len(poses) - 1):
        lines = []
        for sign, p_out in ((1.0, near), (-1.0, opposite)):
            start, end = poses[i, :2] + sign * R * sides[i], poses[i + 1, :2] + sign * R * sides[i + 1]
            chord = float(np.linalg.norm(end - start))
            along = (end - start) / max(chord, 1e-12)
            inward = -sign * np.array([along[1], -along[0]])  # toward the device's axis
            if p_out > p_in and chord > 0:
                outline = membrane_outline(R, L0, min(chord, L0), OUTLINE_POINTS)
            else:  # an empty outer chamber: the membrane against the tube
                outline = np.array([[0.0, R], [chord, R]])
            line = start + outline[:, :1] * along + (R - outline[:, 1:]) * inward
            pygame.draw.polygon(surface, pressure_colour(p_out, lowest, highest),
                                pixels(np.vstack([[start, end], line[::-1]])))
            lines.append(line)
        pygame.draw.polygon(surface, pressure_colour(p_in, lowest, highest),
                            pixels(np.vstack([lines[0], lines[1][::-1]])))
        membranes += lines
    for line in membranes:
        pygame.draw.lines(surface, MEMBRANE, False, pixels(line), 2)
    for i, pose in enumerate(poses):
        ends = [pose[:2] + R * sides[i], pose[:2] - R * sides[i]]
        pygame.draw.line(surface, GROUND if i == 0 else DISK, *pixels(ends), 7 if i == 0 else 4)
    if target is not None:
        draw_cross(surface, TARGET, pixels(target)[0])
    if load is not None and np.hypot(*load) > 0:
        tip = np.array(pixels(poses[-1, :2])[0])
        draw_arrow(surface, LOAD, tip, tip + LOAD_PIXELS_PER_NEWTON * np.array([load[0], -load[1]]), 3)
    font = pygame.font.SysFont(None, 18)
    text = f"p_in {p_in / 1e3:+.1f} kPa   chamber 0 {near / 1e3:.1f} kPa   chambers 1+2 {opposite / 1e3:.1f} kPa"
    surface.blit(font.render(text, True, INK), (10, FRAME_SIZE[1] - 22))
    bar = 0.05  # m
    y = FRAME_SIZE[1] - 40
    pygame.draw.line(surface, INK, (10, y), (10 + bar * scale, y), 3)
    surface.blit(font.render("5 cm", True, INK), (14 + bar * scale, y - 7))
    if caption:
        surface.blit(pygame.font.SysFont(None, 22).render(caption, True, INK), (10, 10))
    return np.transpose(pygame.surfarray.array3d(surface), (1, 0, 2)).copy()

