"""The substep choice of the batch: a bound on the largest natural frequency a scene's
truss can reach in any state (every length between its limits, every pressure within the
chamber limits), from which ``BatchWorld`` takes its one substep length per scene."""

from __future__ import annotations

import math

import numpy as np

from apam_gym.scene import Scene

__all__ = ["scene_omega_bound"]

_SAMPLES = 4001  # lengths per member on which scene_omega_bound takes the model's maximum
_GRID = 401  # lattice points per axis of a single free node's positions (scene_omega_bound)
_GRID_MARGIN = 1.05  # on omega^2, for member directions between lattice points


def _member_tables(scene: Scene, member_models, lower: np.ndarray, upper: np.ndarray
                   ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per member, on ``_SAMPLES`` lengths between its limits (and its taut length, where
    the regularised model's curvature is largest): the lengths, and bounds over the
    chamber limits ``lower``/``upper`` ((n, 2), Pa) on its axial stiffness K and on
    |tension| / L, G (N/m): tension ``-p_in A + g dV/dl`` and stiffness
    ``g d2V/dl2 / cells`` with ``g = min(p_in - p_out, 0)``, so
    ``|g| <= p_out_max - p_in_min``."""
    tables = []
    for model, spec, low, high in zip(member_models, [m.actuator for m in scene.apams], lower, upper,
                                      strict=True):
        lengths = np.union1d(np.linspace(spec.min_length, spec.max_length, _SAMPLES), [model.taut_length])
        slope, curvature = model.cell_slopes(lengths / model.apam.cells)
        gap = max(high[1] - low[0], 0.0)
        tension = max(abs(low[0]), abs(high[0])) * model._area + gap * np.abs(slope)
        tables.append((lengths, gap * np.abs(curvature) / model.apam.cells, tension / lengths))
    return tables


def _member_bounds(scene: Scene, member_models, lower: np.ndarray, upper: np.ndarray) -> list[float]:
    """Per member, the largest ``K + G`` over its lengths (``_member_tables``)."""
    return [float(np.max(axial + geometric))
            for _, axial, geometric in _member_tables(scene, member_models, lower, upper)]


def _running_max(values: np.ndarray, window: int) -> np.ndarray:
    """Each entry's largest value within ``window`` entries either side."""
    padded = np.pad(values, window, mode="edge")
    return np.lib.stride_tricks.sliding_window_view(padded, 2 * window + 1).max(axis=1)


def _single_node_omega_bound(scene: Scene, member_models, lower: np.ndarray, upper: np.ndarray,
                             grid: int = _GRID) -> float:
    """``scene_omega_bound`` for a truss whose only free node carries every member (the
    other ends fixed): over a ``grid`` x ``grid`` lattice of the node's positions where
    every member length lies within its limits, the largest eigenvalue of
    ``sum_i K_i u_i u_i^T + G_i (I - u_i u_i^T)`` over the node's mass (each member's
    tangent stiffness lies between minus and plus its block: ``World._omega_bound``). Each
    ``K_i``, ``G_i`` is its bound's largest value over the lengths within one lattice
    diagonal of the point's, so the lattice misses no peak in length; ``_GRID_MARGIN`` on
    omega^2 covers the members' directions between lattice points."""
    node = scene.free_nodes[0]
    anchors = np.array([scene.nodes[b if a == node else a].position for a, b in (m.nodes for m in scene.apams)])
    tables = _member_tables(scene, member_models, lower, upper)
    low_lengths = np.array([m.actuator.min_length for m in scene.apams])
    high_lengths = np.array([m.actuator.max_length for m in scene.apams])
    box_low = np.max(anchors - high_lengths[:, None], axis=0)
    box_high = np.min(anchors + high_lengths[:, None], axis=0)
    xs, ys = np.linspace(box_low[0], box_high[0], grid), np.linspace(box_low[1], box_high[1], grid)
    reach = math.hypot(xs[1] - xs[0], ys[1] - ys[0])
    points = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    valid = np.ones(len(points), dtype=bool)
    xx, xy, yy = np.zeros(len(points)), np.zeros(len(points)), np.zeros(len(points))
    for anchor, low, high, (lengths, axial, geometric) in zip(anchors, low_lengths, high_lengths, tables,
                                                             strict=True):
        offset = points - anchor
        length = np.hypot(offset[:, 0], offset[:, 1])
        valid &= (length >= low - reach) & (length <= high + reach) & (length > 0)
        window = max(math.ceil(reach / (lengths[1] - lengths[0])), 1)
        index = np.clip(np.searchsorted(lengths, length), 0, len(lengths) - 1)
        k, g = _running_max(axial, window)[index], _running_max(geometric, window)[index]
        safe = np.where(length > 0, length, 1.0)
        ux, uy = offset[:, 0] / safe, offset[:, 1] / safe
        xx += g + (k - g) * ux * ux
        xy += (k - g) * ux * uy
        yy += g + (k - g) * uy * uy
    if not np.any(valid):
        raise ValueError(f"scene {scene.name!r}: no position of its free node puts every member within its limits")
    largest = (xx + yy) / 2 + np.hypot((xx - yy) / 2, xy)
    return math.sqrt(_GRID_MARGIN * float(np.max(largest[valid])) / scene.nodes[node].mass)


def scene_omega_bound(scene: Scene, member_models, lower: np.ndarray, upper: np.ndarray) -> float:
    """A bound (rad/s) on the largest natural frequency of the scene's truss in any state.

    One free node carrying every member, the others fixed (single, triangle, tripod):
    ``_single_node_omega_bound``, the eigenvalue bound over a lattice of its positions.
    Otherwise block Gershgorin on the mass-normalised stiffness matrix with
    ``_member_bounds``, a free node's row the sum over its members of the bound over its
    mass, plus over the geometric mean of the two masses where the other end is free too."""
    free = scene.free_nodes
    if len(free) == 1 and not scene.rigid_members and all(free[0] in m.nodes for m in scene.apams):
        return _single_node_omega_bound(scene, member_models, lower, upper)
    masses = [node.mass for node in scene.nodes]
    fixed = [node.fixed for node in scene.nodes]
    rate = [0.0] * len(scene.nodes)
    for (a, b), bound in zip([m.nodes for m in scene.apams], _member_bounds(scene, member_models, lower, upper),
                             strict=True):
        for p, q in ((a, b), (b, a)):
            if not fixed[p]:
                rate[p] += bound / masses[p] + (0.0 if fixed[q] else bound / math.sqrt(masses[p] * masses[q]))
    return math.sqrt(max(rate[i] for i in scene.free_nodes))
