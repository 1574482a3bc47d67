"""Shapes for drawing a truss: an APAM cell's inner membrane and a scene's reach (numpy only).

The renderer draws each APAM from the same geometry the model integrates (paper section
III-B, Fig. 4), so a picture shows the state the physics is in. One cell of length ``l``
between two disks of radius ``R`` has an inner membrane of length ``L0``; in the cell's
local frame ``x`` runs along the axis from one disk face (``x = 0``) to the next
(``x = l``) and ``y`` is the distance from the axis:

* free-arc regime, ``l > 2 L0 / pi``: a circular arc of length ``L0`` and half angle
  ``theta`` (``l = L0 sin(theta) / theta``, eq. 12) from rim ``(0, R)`` to rim ``(l, R)``,
  its centre at ``y = c = R + r cos(theta)`` (eq. 13) *outside* the tube, so the arc bows
  in towards the axis: the hourglass of Fig. 2;
* contact regime, ``l <= 2 L0 / pi``: the surplus ``s = (L0 - pi l / 2) / 2`` lies flat on
  each disk face, from the rim in to ``y = c = R - s``, and the rest is a half circle of
  diameter ``l`` between those two points, bowing in to ``c - l / 2`` (after eq. 7).

The inner chamber is what the membrane encloses around the axis; the outer chamber lies
between the membrane and the outer tube, a cylinder of radius ``R`` (paper section II).
"""

from __future__ import annotations

import numpy as np

from apam_gym.scene import Scene

__all__ = ["arc_half_angle", "membrane_outline", "reach_box"]

# Below this half angle 1 - sin(theta)/theta comes from its Taylor series (4 terms,
# truncation below 3e-18), where the closed form would lose its digits to cancellation.
_SERIES_BELOW = 0.1


def _shortfall(theta: np.ndarray) -> np.ndarray:
    """1 - sin(theta)/theta, accurate to rounding from theta = 0 up."""
    t2 = theta * theta
    series = t2 * (1 / 6 - t2 * (1 / 120 - t2 * (1 / 5040 - t2 / 362880)))
    return np.where(theta < _SERIES_BELOW, series, 1 - np.sinc(theta / np.pi))


def arc_half_angle(cell_length: float, membrane_length: float) -> float:
    """Half angle theta of the free arc, the root of l = L0 sin(theta)/theta in [0, pi/2].

    Newton from theta = sqrt(6 (1 - l / L0)), which lies below the root (the shortfall is
    convex and below theta^2 / 6 there), so after one step the iterates fall monotonically.
    """
    shortfall = 1.0 - cell_length / membrane_length
    if not 0.0 <= shortfall <= 1.0 - 2.0 / np.pi + 1e-12:
        raise ValueError(f"cell_length must be in [2 L0 / pi, L0] = [{2 * membrane_length / np.pi!r}, "
                         f"{membrane_length!r}] m for a free arc, got {cell_length!r}")
    if shortfall == 0.0:
        return 0.0
    theta = np.sqrt(6.0 * shortfall)
    for _ in range(30):
        slope = theta / 3 if theta < 1e-4 else (np.sin(theta) - theta * np.cos(theta)) / theta**2
        step = (float(_shortfall(np.array(theta))) - shortfall) / slope
        theta = float(np.clip(theta - step, 1e-300, np.pi / 2))
        if abs(step) <= 4e-16 * theta:
            break
    return theta


def membrane_outline(radius: float, membrane_length: float, cell_length: float,
                     points: int = 33) -> np.ndarray:
    """The inner membrane of one cell as (x, y) points in the cell's frame (module docstring).

    From rim ``(0, R)`` to rim ``(l, R)``, the upper half (mirror ``y`` for the lower one).
    The polyline's length is ``L0`` in both regimes: the free arc has ``points`` points;
    the contact shape adds one point on each disk face where the membrane leaves it.
    """
    R, L0, l = float(radius), float(membrane_length), float(cell_length)
    if not (R > 0 and 0 < L0 < 2 * R):
        raise ValueError(f"need radius > 0 and 0 < membrane_length < 2 radius, got R = {R!r}, L0 = {L0!r}")
    if not 0.0 <= l <= L0:
        raise ValueError(f"cell_length must be in [0, membrane_length = {L0!r}] m, got {l!r}")
    if points < 3:
        raise ValueError(f"points must be >= 3, got {points!r}")
    if l > 2 * L0 / np.pi:
        theta = arc_half_angle(l, L0)
        t = np.linspace(-1.0, 1.0, points)
        # x = l/2 + r sin(theta t), y = R - r (cos(theta t) - cos(theta)) with r = L0 / (2 theta),
        # written with sinc so that it stays exact as theta -> 0 (the taut, straight membrane).
        x = l / 2 + L0 / 2 * t * np.sinc(theta * t / np.pi)
        sag = L0 / 2 * theta * (1 - t * t) / 2 * np.sinc(theta * (1 + t) / (2 * np.pi)) * np.sinc(
            theta * (1 - t) / (2 * np.pi))
        outline = np.column_stack([x, R - sag])
        outline[[0, -1], 0] = (0.0, l)  # the rims exactly, not to rounding
        return outline
    centre = R - (L0 - np.pi * l / 2) / 2
    psi = np.linspace(0.0, np.pi, points)
    half_circle = np.column_stack([l / 2 * (1 - np.cos(psi)), centre - l / 2 * np.sin(psi)])
    return np.vstack([[0.0, R], half_circle, [l, R]])


def reach_box(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners of a box that holds every node over the truss's whole motion.

    Interval propagation: a grounded node is a point, a free node starts unbounded, and
    each member clips each end to the other end's box grown by the member's longest
    length (an APAM's ``cells * L0``, a rigid bar's own length); a guided node is also
    clipped to its guide line. Repeated to a fixed point this bounds every node, so a
    view fitted to the box keeps one scale over an episode however far the truss folds.
    """
    positions = np.array([node.position for node in scene.nodes], dtype=float)
    low = np.where([[node.fixed] * 2 for node in scene.nodes], positions, -np.inf)
    high = np.where([[node.fixed] * 2 for node in scene.nodes], positions, np.inf)
    links = [(a, b, m.actuator.max_length) for m in scene.apams for a, b in [m.nodes]]
    links += [(a, b, float(np.linalg.norm(positions[a] - positions[b])))
              for m in scene.rigid_members for a, b in [m.nodes]]
    for _ in range(2 * len(scene.nodes) + 2):
        before = (low.copy(), high.copy())
        for a, b, reach in links:
            for i, j in ((a, b), (b, a)):
                low[j] = np.maximum(low[j], low[i] - reach)
                high[j] = np.minimum(high[j], high[i] + reach)
        for i, node in enumerate(scene.nodes):
            if node.guide is not None and not node.fixed:
                low[i], high[i] = _clip_to_line(positions[i], np.array(node.guide, dtype=float),
                                                low[i], high[i])
        if np.array_equal(before[0], low) and np.array_equal(before[1], high):
            break
    unbounded = ~np.isfinite(low) | ~np.isfinite(high)  # a node no member reaches stays put
    low[unbounded], high[unbounded] = positions[unbounded], positions[unbounded]
    return low.min(axis=0), high.max(axis=0)


def _clip_to_line(point: np.ndarray, direction: np.ndarray, low: np.ndarray,
                  high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The box around the part of the line point + s direction that lies in [low, high]."""
    s_low, s_high = -np.inf, np.inf
    for k in range(2):
        if direction[k] != 0:
            ends = sorted(((low[k] - point[k]) / direction[k], (high[k] - point[k]) / direction[k]))
            s_low, s_high = max(s_low, ends[0]), min(s_high, ends[1])
    if not s_low <= s_high:  # the box misses the line: keep the box (cannot happen for a valid scene)
        return low, high
    with np.errstate(invalid="ignore"):  # inf * 0 on an axis the guide does not move along
        ends = point + np.array([[s_low], [s_high]]) * direction
    ends[:, direction == 0] = point[direction == 0]
    return ends.min(axis=0), ends.max(axis=0)
