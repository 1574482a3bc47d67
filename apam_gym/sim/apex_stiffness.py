"""The apex stiffness and the held contacts of a state, compiled with numba: every truss of
a ``BatchWorld`` in one call, and one truss for ``TrussWorld.apex_stiffness_at`` and
``contacts`` (both integrators answer with it).

Pure physics (numpy and numba, no pymunk). Per truss: the contact candidates (an APAM
within ``contact_fraction`` of its stroke of a limit, a free node as near the ground),
their reactions with the rigid members' and guides' from the least-squares statics (the
normal equations of the held constraints), dropping the most wrong contact until every
unilateral reaction holds; then the tangent stiffness (the APAMs with their total
tension, the rigid members' geometric stiffness from their tensions) and the compliance
along the direction under the held constraints, a KKT solve; ``inf`` where the
constraints alone hold the apex along it. Where those systems are exactly singular
(dependent constraints; a mechanism, such as an APAM of zero axial stiffness), the truss
takes the least-squares formulation instead: the reactions as the minimum-norm solution
of the statics, the compliance on the null space of the held constraints
(``statics.directional_stiffness``; 0 for a mechanism). Every truss is answered here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from apam_gym.sim.substep_kernels import tension_and_stiffness

__all__ = ["apex_stiffnesses"]


@njit(cache=True, error_model="numpy")
def _solve(A, b, out):
    """``out = A^-1 b`` by Gaussian elimination with partial pivoting, on copies; False
    where a pivot is exactly zero (where LAPACK's gesv reports a singular matrix)."""
    m = A.shape[0]
    M = A.copy()
    x = b.copy()
    for c in range(m):
        pivot, best = c, abs(M[c, c])
        for r in range(c + 1, m):
            if abs(M[r, c]) > best:
                pivot, best = r, abs(M[r, c])
        if best == 0.0:
            return False
        if pivot != c:
            for q in range(m):
                M[c, q], M[pivot, q] = M[pivot, q], M[c, q]
            x[c], x[pivot] = x[pivot], x[c]
        for r in range(c + 1, m):
            factor = M[r, c] / M[c, c]
            if factor != 0.0:
                for q in range(c, m):
                    M[r, q] -= factor * M[c, q]
                x[r] -= factor * x[c]
    for c in range(m - 1, -1, -1):
        total = x[c]
        for q in range(c + 1, m):
            total -= M[c, q] * out[q]
        out[c] = total / M[c, c]
    return True


@njit(cache=True, error_model="numpy")
def _multipliers(C, active, v, out):
    """The least-squares multipliers of ``v`` (d,) on the active rows ``Ca`` of ``C``:
    ``out = (Ca Ca^T + I_inactive)^-1 Ca v`` (zero on inactive rows); False where that
    system is exactly singular (``_minimum_norm_multipliers`` then)."""
    R, d = C.shape
    A = np.zeros((R, R))
    rhs = np.zeros(R)
    for p in range(R):
        if not active[p]:
            A[p, p] = 1.0
            continue
        for e in range(d):
            rhs[p] += C[p, e] * v[e]
        for q in range(R):
            if active[q]:
                total = 0.0
                for e in range(d):
                    total += C[p, e] * C[q, e]
                A[p, q] = total
    return _solve(A, rhs, out)


@njit(cache=True, error_model="numpy")
def _active_rows(C, active):
    """The active rows of ``C`` (a new array)."""
    count = 0
    for row in range(C.shape[0]):
        if active[row]:
            count += 1
    rows = np.empty((count, C.shape[1]))
    count = 0
    for row in range(C.shape[0]):
        if active[row]:
            rows[count] = C[row]
            count += 1
    return rows


@njit(cache=True, error_model="numpy")
def _minimum_norm_multipliers(C, active, v, out):
    """``_multipliers`` where the active rows depend on each other: the least-squares,
    minimum-norm solution of ``Ca^T out = v`` (LAPACK's gelsd, through numpy's lstsq),
    zero on inactive rows."""
    rows = _active_rows(C, active)
    out[:] = 0.0
    if rows.shape[0] == 0:
        return
    solution = np.linalg.lstsq(np.ascontiguousarray(rows.T), v.copy())[0]
    count = 0
    for row in range(C.shape[0]):
        if active[row]:
            out[row] = solution[count]
            count += 1


@njit(cache=True, error_model="numpy")
def _reduced_stiffness(K, C, active, load, held_tolerance, rcond, mechanism_residual):
    """The stiffness along ``load`` (d,: the unit direction on the apex's two degrees of
    freedom) on the null space of the active rows of ``C``, step by step
    ``statics.directional_stiffness``: the rows normalised, their null space from the
    SVD at scipy's ``null_space`` tolerance, ``inf`` where the constraints alone hold the
    load, 0 for a mechanism (the reduced stiffness does not resist it), at its tolerances
    (``statics.HELD_TOLERANCE``, ``REDUCED_RCOND``, ``MECHANISM_RESIDUAL``)."""
    d = K.shape[0]
    rows = _active_rows(C, active)
    kept = 0
    for p in range(rows.shape[0]):
        norm = math.sqrt(np.sum(rows[p] ** 2))
        if norm > 0:
            rows[kept] = rows[p] / norm
            kept += 1
    if kept == 0:
        free_motions = np.eye(d)
    else:
        _, s, vh = np.linalg.svd(rows[:kept], full_matrices=True)
        tolerance = np.max(s) * np.finfo(np.float64).eps * max(kept, d)
        rank = 0
        for value in s:
            if value > tolerance:
                rank += 1
        free_motions = np.ascontiguousarray(vh[rank:].T)
    reduced_load = free_motions.T @ load
    load_norm = math.sqrt(np.sum(reduced_load ** 2))
    if load_norm <= held_tolerance * math.sqrt(np.sum(load ** 2)):
        return math.inf
    reduced = free_motions.T @ K @ free_motions
    scale = max(np.max(np.abs(reduced)) if reduced.size else 0.0, 1e-300)
    solution = np.linalg.lstsq(reduced / scale, reduced_load, rcond)[0] / scale
    residual = math.sqrt(np.sum((reduced @ solution - reduced_load) ** 2))
    compliance = np.sum(reduced_load * solution)
    if residual > mechanism_residual * load_norm or compliance == 0.0:
        return 0.0
    return 1.0 / compliance


@njit(cache=True, nogil=True, error_model="numpy")
def apex_stiffnesses(positions, pressures, load, directions, free_nodes, apex_free, member_a, member_b,
                     member_group, model_scalars, model_values, model_tangents, min_lengths, max_lengths,
                     rigid_a, rigid_b, guide_nodes, guide_directions, has_ground, ground, ground_scale, weights,
                     contact_fraction, reaction_tolerance, held_tolerance, reduced_rcond, mechanism_residual,
                     stiffness, held_rows, held_reactions):
    """Every truss's apex stiffness (N/m) along its unit direction into ``stiffness``
    (module docstring), and its held constraints into ``held_rows`` (N, R) with their reactions
    into ``held_reactions`` (N, R; 0 where not held): rows rigid members, APAMs, guides,
    ground nodes."""
    N, nodes = positions.shape[0], positions.shape[1]
    F, n, r = free_nodes.shape[0], member_a.shape[0], rigid_a.shape[0]
    G = guide_nodes.shape[0]
    d = 2 * F
    R = r + n + G + (F if has_ground else 0)
    members_at, guides_at = r, r + n
    ground_at = guides_at + G
    dof = np.full(nodes, -1)
    for j in range(F):
        dof[free_nodes[j]] = 2 * j
    C = np.zeros((R, d))
    active = np.zeros(R, dtype=np.bool_)
    sign = np.zeros(R)
    lengths, ux, uy, tension, axial = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    rigid_lengths, rux, ruy = np.empty(r), np.empty(r), np.empty(r)
    f, reactions = np.empty(d), np.empty(R)
    K = np.zeros((d, d))
    system = np.zeros((d + R, d + R))
    right, solution = np.zeros(d + R), np.empty(d + R)
    direction_load, multipliers = np.zeros(d), np.empty(R)
    for k in range(N):
        C[:, :] = 0.0
        for i in range(n):
            a, b = member_a[i], member_b[i]
            dx, dy = positions[k, b, 0] - positions[k, a, 0], positions[k, b, 1] - positions[k, a, 1]
            L = math.sqrt(dx * dx + dy * dy)
            lengths[i], ux[i], uy[i] = L, dx / L, dy / L
            tension[i], axial[i] = tension_and_stiffness(L, pressures[k, i, 0], pressures[k, i, 1], member_group[i],
                                                         model_scalars, model_values, model_tangents)
        for q in range(r):
            a, b = rigid_a[q], rigid_b[q]
            dx, dy = positions[k, b, 0] - positions[k, a, 0], positions[k, b, 1] - positions[k, a, 1]
            L = math.sqrt(dx * dx + dy * dy)
            rigid_lengths[q], rux[q], ruy[q] = L, dx / L, dy / L
        # constraint rows: rigid members, APAMs (held on a limit), guides, ground nodes
        for row in range(R):
            if row < guides_at:
                if row < members_at:
                    a, b, cx, cy = rigid_a[row], rigid_b[row], rux[row], ruy[row]
                else:
                    i = row - members_at
                    a, b, cx, cy = member_a[i], member_b[i], ux[i], uy[i]
                if dof[b] >= 0:
                    C[row, dof[b]] += cx
                    C[row, dof[b] + 1] += cy
                if dof[a] >= 0:
                    C[row, dof[a]] -= cx
                    C[row, dof[a] + 1] -= cy
            elif row < ground_at:
                q = row - guides_at
                node = guide_nodes[q]
                C[row, dof[node]] = -guide_directions[q, 1]
                C[row, dof[node] + 1] = guide_directions[q, 0]
            else:
                C[row, 2 * (row - ground_at) + 1] = 1.0
        for row in range(R):
            active[row] = True
            sign[row] = 0.0
        for i in range(n):
            margin = contact_fraction * (max_lengths[i] - min_lengths[i])
            taut = lengths[i] >= max_lengths[i] - margin
            collapsed = lengths[i] <= min_lengths[i] + margin
            active[members_at + i] = taut or collapsed
            # signed reaction > 0 where a contact holds: taut pulls (+), a disk stack
            # pushes (-), the ground pushes up (its row's multiplier negative)
            sign[members_at + i] = 1.0 if taut else -1.0
        if has_ground:
            for j in range(F):
                active[ground_at + j] = positions[k, free_nodes[j], 1] <= ground + contact_fraction * ground_scale[j]
                sign[ground_at + j] = -1.0
        scale = 0.0
        for j in range(F):
            f[2 * j], f[2 * j + 1] = weights[j, 0], weights[j, 1]
        f[2 * apex_free] += load[k, 0]
        f[2 * apex_free + 1] += load[k, 1]
        for e in range(d):
            scale = max(scale, abs(f[e]))
        for i in range(n):
            scale = max(scale, abs(tension[i]))
            a, b = member_a[i], member_b[i]
            if dof[a] >= 0:
                f[dof[a]] += tension[i] * ux[i]
                f[dof[a] + 1] += tension[i] * uy[i]
            if dof[b] >= 0:
                f[dof[b]] -= tension[i] * ux[i]
                f[dof[b] + 1] -= tension[i] * uy[i]
        threshold = reaction_tolerance * scale
        while True:
            if not _multipliers(C, active, f, reactions):
                _minimum_norm_multipliers(C, active, f, reactions)
            worst, lowest = -1, math.inf
            for row in range(R):
                if active[row] and sign[row] != 0.0 and sign[row] * reactions[row] < lowest:
                    worst, lowest = row, sign[row] * reactions[row]
            if worst < 0 or lowest > threshold:
                break
            active[worst] = False
        for row in range(R):
            held_rows[k, row] = active[row]
            held_reactions[k, row] = reactions[row] if active[row] else 0.0
        # the tangent stiffness: APAMs with their total tension (model plus the limit's
        # reaction where held), rigid members' geometric stiffness from their tensions
        K[:, :] = 0.0
        for i in range(n + r):
            if i < n:
                a, b, cx, cy, L = member_a[i], member_b[i], ux[i], uy[i], lengths[i]
                held = reactions[members_at + i] if active[members_at + i] else 0.0
                along, across = axial[i], (tension[i] + held) / L
            else:
                q = i - n
                a, b, cx, cy, L = rigid_a[q], rigid_b[q], rux[q], ruy[q], rigid_lengths[q]
                along, across = 0.0, reactions[q] / L
            b00 = along * cx * cx + across * (1.0 - cx * cx)
            b01 = along * cx * cy - across * cx * cy
            b11 = along * cy * cy + across * (1.0 - cy * cy)
            for p, sp in ((a, -1.0), (b, 1.0)):
                for q2, sq in ((a, -1.0), (b, 1.0)):
                    if dof[p] >= 0 and dof[q2] >= 0:
                        s = sp * sq
                        K[dof[p], dof[q2]] += s * b00
                        K[dof[p], dof[q2] + 1] += s * b01
                        K[dof[p] + 1, dof[q2]] += s * b01
                        K[dof[p] + 1, dof[q2] + 1] += s * b11
        # the compliance under the held constraints: [[K, Ca^T], [Ca, -I_inactive]]
        system[:, :] = 0.0
        for p in range(d):
            for q in range(d):
                system[p, q] = K[p, q]
        for row in range(R):
            if active[row]:
                for e in range(d):
                    system[e, d + row] = C[row, e]
                    system[d + row, e] = C[row, e]
            else:
                system[d + row, d + row] = -1.0
        right[:] = 0.0
        direction_load[:] = 0.0
        direction_load[2 * apex_free] = directions[k, 0]
        direction_load[2 * apex_free + 1] = directions[k, 1]
        for e in range(d):
            right[e] = direction_load[e]
        if not _solve(system, right, solution):
            stiffness[k] = _reduced_stiffness(K, C, active, direction_load, held_tolerance, reduced_rcond,
                                              mechanism_residual)
            continue
        compliance = 0.0
        for e in range(d):
            compliance += direction_load[e] * solution[e]
        # held: the load lies in the constraints' row space (its part on the free
        # motions, ``load - projection``, below held_tolerance of it)
        if not _multipliers(C, active, direction_load, multipliers):
            stiffness[k] = _reduced_stiffness(K, C, active, direction_load, held_tolerance, reduced_rcond,
                                              mechanism_residual)
            continue
        residual, norm = 0.0, 0.0
        for e in range(d):
            projection = 0.0
            for row in range(R):
                if active[row]:
                    projection += C[row, e] * multipliers[row]
            residual += (direction_load[e] - projection) ** 2
            norm += direction_load[e] ** 2
        if math.sqrt(residual) <= held_tolerance * math.sqrt(norm):
            stiffness[k] = math.inf
        else:
            stiffness[k] = 1.0 / compliance
