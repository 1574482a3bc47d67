"""Truss kinematics and statics: member lengths, the Jacobian, the stiffness matrix.

Pure numpy and scipy. Positions are ``(N, 2)`` arrays of node positions (m); members are
``(M, 2)`` integer arrays of node index pairs ``(a, b)``; ``free`` lists the indices of
the nodes that move. Degrees of freedom are ordered ``[x_f0, y_f0, x_f1, y_f1, ...]`` over
the free nodes.

Member tension T is positive when the member pulls its nodes together, so the internal
force on the nodes is ``-J^T T`` with ``J = dL/dx``, and the tangent stiffness is

    K = sum_i k_i J_i^T J_i + (T_i / L_i) (I - n_i n_i^T)   (on the member's node blocks)

(member stiffness plus geometric stiffness; a member in tension stiffens the node
sideways). Rigid members and guides are linear constraints ``C u = 0`` on the
displacements (so is an APAM held on a length limit, and a node resting on a ground: the
world passes those as rigid members and horizontal guides while their reactions hold
them there); the apex compliance along a unit direction e is that of K restricted to the
free motions ``u = N q`` (N a basis of the null space of C) under ``f = e`` at the apex,
and the apex stiffness along e is ``k_e = 1 / (e . u_apex)`` (docs/architecture.md section 3): inf
where the constraints alone hold the apex along e, 0 for a mechanism.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.linalg import null_space

__all__ = [
    "apex_stiffness",
    "constraint_matrix",
    "directional_stiffness",
    "jacobian",
    "member_geometry",
    "stiffness_matrix",
]

# directional_stiffness answers inf where the part of the apex load on the free motions is
# below this fraction of the load. The null-space basis of the normalised constraint rows
# is exact to about eps * cond(C) (1e-16 for a guide, 1e-10 for a constraint set with a
# condition number of 1e6), so a held direction gives at most that; a direction with a
# free part of 1e-8 would have a stiffness 1e16 times that of its free motion, rigid for
# any purpose in double precision.
HELD_TOLERANCE = 1e-8
# directional_stiffness's solve of the reduced stiffness: singular values below this
# fraction of the largest count as zero (lstsq's rcond), and a residual above this fraction
# of the reduced load means K does not resist it (a mechanism, stiffness 0)
REDUCED_RCOND = 1e-13
MECHANISM_RESIDUAL = 1e-6


def member_geometry(positions: np.ndarray, members: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lengths (M,) and unit vectors (M, 2) from node a to node b of every member."""
    members = np.asarray(members, dtype=int).reshape(-1, 2)
    delta = positions[members[:, 1]] - positions[members[:, 0]]
    lengths = np.hypot(delta[:, 0], delta[:, 1])
    units = delta / np.where(lengths > 0, lengths, 1.0)[:, None]
    return lengths, units


def _dof_index(free: Sequence[int], n_nodes: int) -> np.ndarray:
    """Map node index -> first DOF index, -1 for fixed nodes."""
    index = np.full(n_nodes, -1, dtype=int)
    index[np.asarray(free, dtype=int)] = 2 * np.arange(len(free))
    return index


def jacobian(positions: np.ndarray, members: np.ndarray, free: Sequence[int]) -> np.ndarray:
    """J = dL/dx (M, 2F): the change of each member length per free-node displacement."""
    members = np.asarray(members, dtype=int).reshape(-1, 2)
    _, units = member_geometry(positions, members)
    dof = _dof_index(free, len(positions))
    J = np.zeros((len(members), 2 * len(free)))
    for i, (a, b) in enumerate(members):
        if dof[b] >= 0:
            J[i, dof[b] : dof[b] + 2] += units[i]
        if dof[a] >= 0:
            J[i, dof[a] : dof[a] + 2] -= units[i]
    return J


def stiffness_matrix(
    positions: np.ndarray,
    members: np.ndarray,
    free: Sequence[int],
    axial_stiffness: np.ndarray,
    tensions: np.ndarray,
) -> np.ndarray:
    """Tangent stiffness K (2F, 2F) of the members: axial plus geometric terms."""
    members = np.asarray(members, dtype=int).reshape(-1, 2)
    lengths, units = member_geometry(positions, members)
    dof = _dof_index(free, len(positions))
    K = np.zeros((2 * len(free), 2 * len(free)))
    for i, (a, b) in enumerate(members):
        outer = np.outer(units[i], units[i])
        block = axial_stiffness[i] * outer + tensions[i] / lengths[i] * (np.eye(2) - outer)
        for p, sp in ((a, -1.0), (b, 1.0)):
            for q, sq in ((a, -1.0), (b, 1.0)):
                if dof[p] >= 0 and dof[q] >= 0:
                    K[dof[p] : dof[p] + 2, dof[q] : dof[q] + 2] += sp * sq * block
    return K


def constraint_matrix(
    positions: np.ndarray,
    rigid_members: np.ndarray,
    free: Sequence[int],
    guides: Sequence[tuple[int, np.ndarray]] = (),
) -> np.ndarray:
    """C (K, 2F): rows ``J_i`` for rigid members, and the normal of each guide's direction."""
    rows = [jacobian(positions, rigid_members, free)] if len(rigid_members) else []
    dof = _dof_index(free, len(positions))
    for node, direction in guides:
        row = np.zeros((1, 2 * len(free)))
        row[0, dof[node] : dof[node] + 2] = (-direction[1], direction[0])
        rows.append(row)
    return np.vstack(rows) if rows else np.zeros((0, 2 * len(free)))


def directional_stiffness(
    K: np.ndarray, C: np.ndarray, apex_dof: int, direction: np.ndarray
) -> float:
    """k_e = 1 / (e^T K^-1 e) at the apex, under the constraints C u = 0 (N/m).

    The displacements the constraints allow are ``u = N q``, N an orthonormal basis of
    the null space of C (its rows normalised first, so that the rank does not depend on
    their scale); the apex load e acts on them as ``N^T e`` and the compliance along e is
    ``(N^T e)^T (N^T K N)^-1 (N^T e)``.

    Parameters
    ----------
    K : ndarray, shape (2F, 2F)
        Tangent stiffness of the members (``stiffness_matrix``).
    C : ndarray, shape (K, 2F)
        Constraint rows (``constraint_matrix``); zero rows are ignored.
    apex_dof : int
        Index of the apex's x degree of freedom (its y is the next one).
    direction : ndarray, shape (2,)
        Unit direction e of the apex load.

    Returns
    -------
    float
        The stiffness along e (N/m). ``math.inf`` where the constraints alone hold the
        apex along e (the part of the load on the free motions, ``|N^T e|``, is below
        ``HELD_TOLERANCE`` of ``|e|``: for instance the horizontal direction of a node on
        a vertical guide); 0.0 for a mechanism along e (a free motion that moves the apex
        along e and that K does not resist). A negative value means the configuration
        is statically unstable along e (compressive geometric softening).
    """
    n = K.shape[0]
    load = np.zeros(n)
    load[apex_dof : apex_dof + 2] = direction
    C = np.asarray(C, dtype=float).reshape(-1, n)
    norms = np.linalg.norm(C, axis=1)
    rows = C[norms > 0] / norms[norms > 0, None]
    free_motions = null_space(rows) if len(rows) else np.eye(n)
    reduced_load = free_motions.T @ load
    if np.linalg.norm(reduced_load) <= HELD_TOLERANCE * np.linalg.norm(load):
        return math.inf  # the constraints alone hold the apex along e
    reduced = free_motions.T @ K @ free_motions
    scale = max(float(np.max(np.abs(reduced), initial=0.0)), 1e-300)
    solution = np.linalg.lstsq(reduced / scale, reduced_load, rcond=REDUCED_RCOND)[0] / scale
    residual = np.linalg.norm(reduced @ solution - reduced_load)
    compliance = float(reduced_load @ solution)
    if residual > MECHANISM_RESIDUAL * np.linalg.norm(reduced_load) or compliance == 0.0:
        return 0.0  # the load direction is not resisted: a mechanism
    return 1.0 / compliance


def apex_stiffness(
    positions: np.ndarray,
    members: np.ndarray,
    free: Sequence[int],
    apex: int,
    axial_stiffness: np.ndarray,
    tensions: np.ndarray,
    direction: np.ndarray,
    rigid_members: np.ndarray | None = None,
    guides: Sequence[tuple[int, np.ndarray]] = (),
) -> float:
    """The apex stiffness along ``direction`` (N/m) of the truss in its current state."""
    rigid_members = np.zeros((0, 2), dtype=int) if rigid_members is None else rigid_members
    K = stiffness_matrix(positions, members, free, axial_stiffness, tensions)
    C = constraint_matrix(positions, rigid_members, free, guides)
    apex_dof = 2 * list(free).index(apex)
    return directional_stiffness(K, C, apex_dof, np.asarray(direction, dtype=float))
