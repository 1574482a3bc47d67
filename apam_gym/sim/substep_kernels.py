"""The batched world's per-substep physics, compiled with numba: every truss's member
forces and projection onto the limits in one call per substep, and the model tensions,
the kick record and the failure checks of a step.

Pure physics (numpy and numba, no pymunk): ``BatchWorld`` (apam_gym/sim/batch_world.py)
hands these functions the records of every node body (read from pymunk by its compiled
substep loop) and the scene's constants as arrays (``sim.truss.kernel_tables``); the
statics' reference (tests/sim/statics_reference.py) and the energy ledger
(tests/sim/stress/harness.py) check them from outside. Truss by truss in scalar code:
numpy on arrays of a few members per truss spent most of a substep in
call overhead (CHANGELOG.md, 0.1.0, records the loop's timings before and after).

Records are ``(bodies, 4)`` rows ``(x, y, vx, vy)``; row ``k * F + j`` is the
``j``-th free node of truss ``k``, at ``origins[k]`` in the
shared space. Positions in ``positions``/``velocities`` ``(N, nodes, 2)`` are relative
to each truss's origin.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

__all__ = [
    "MODEL_FIELDS",
    "ForceArguments",
    "cell_slope_and_curvature",
    "kick_was_impact",
    "member_forces",
    "member_lengths",
    "model_tensions",
    "phi_chi",
    "record_kicks",
    "tension_and_stiffness",
    "truss_checks",
]

# The columns of a member model's scalar row (``BatchWorld``'s packing of a MemberModel):
# its table's grid (u0, du, intervals), the taut extension, the contact regime's
# geometry and the area and cells of its tension.
MODEL_FIELDS = ("radius", "membrane_length", "u0", "du", "intervals", "taut_cell_length", "taut_slope",
                "taut_curvature", "area", "cells")
# world.py's IMPACT_RATIO, IMPACT_FLOOR and SERIES_NORM arrive as arguments: numba freezes
# globals at compile time, and the cache would keep a changed value.


# member_forces' last argument: the batch's constants and persistent state arrays, prepared
# once (BatchWorld._build_force_arguments); the compiled loop reads some by name
ForceArguments = namedtuple("ForceArguments", [
    "origins", "free_nodes", "member_a", "member_b", "member_group", "model_scalars", "model_values",
    "model_tangents", "apex_free", "low_slack", "high_slack", "ground_slack", "has_ground", "damped",
    "damping", "root_damping", "w_diagonal", "pair_i", "pair_j", "pair_weight", "rigid_a", "rigid_b", "rigid_pair_r",
    "rigid_pair_i", "rigid_pair_weight", "rigid_weights", "rigid_work", "impact_ratio", "impact_floor",
    "series_norm", "limit_a", "limit_b", "limit_low", "limit_high", "limit_precision", "inverse_masses",
    "guides", "guided", "ground_nodes", "ground_heights", "ground_precision", "projection_iterations", "fresh",
    "frozen", "previous_velocities", "previous_damping", "positions", "velocities", "forces", "overshoot",
    "projected", "landed", "free_of", "work", "W", "X"])


@njit(cache=True, error_model="numpy")
def phi_chi(x):
    """``phi(x) = (1 - e^-x) / x`` and ``chi(x) = (x - 1 + e^-x) / x^2`` for x >= 0 (the exact
    damping's functions, world.py's docstring). Below 0.1, where the closed forms cancel,
    their Taylor series to x^7 (Horner): the omitted terms are below 3e-14 relative."""
    if x < 0.1:
        phi = 1 - x / 2 * (1 - x / 3 * (1 - x / 4 * (1 - x / 5 * (1 - x / 6 * (1 - x / 7 * (1 - x / 8))))))
        chi = 0.5 * (1 - x / 3 * (1 - x / 4 * (1 - x / 5 * (1 - x / 6 * (1 - x / 7 * (1 - x / 8 * (1 - x / 9)))))))
        return phi, chi
    decay = math.exp(-x)
    return (1.0 - decay) / x, (x - 1.0 + decay) / (x * x)


@njit(cache=True, error_model="numpy")
def cell_slope_and_curvature(l, g, model_scalars, model_values, model_tangents):
    """``MemberModel.cell_slope`` of model row ``g``: (dV/dl, d2V/dl2) at cell length ``l``:
    the contact regime's closed form, the Hermite table of the free arc, the linear taut
    extension. (Rows are indexed, not sliced: a slice is a reference-counted view.)"""
    if math.isnan(l):  # no regime holds it, and the table index of NaN is undefined
        return math.nan, math.nan
    R, L0 = model_scalars[g, 0], model_scalars[g, 1]
    if l <= 2 * L0 / math.pi:
        return (math.pi / 4 * (-2 * l * l + (L0 - 2 * R) * math.pi * l + 4 * R * L0 - L0 * L0),
                math.pi / 4 * (math.pi * L0 - 4 * l - 2 * math.pi * R))
    taut = model_scalars[g, 5]
    if l >= taut:
        return model_scalars[g, 6] + model_scalars[g, 7] * (l - taut), model_scalars[g, 7]
    u0, du, intervals = model_scalars[g, 2], model_scalars[g, 3], int(model_scalars[g, 4])
    u = math.sqrt(min(max((L0 - l) / L0, u0 * u0), 1.0))
    x = (u - u0) / du
    i = min(int(x), intervals - 1)
    t = x - i
    t2 = t * t
    t3 = t2 * t
    f0, f1, m0, m1 = model_values[g, i], model_values[g, i + 1], model_tangents[g, i], model_tangents[g, i + 1]
    value = (2 * t3 - 3 * t2 + 1) * f0 + (t3 - 2 * t2 + t) * m0 + (-2 * t3 + 3 * t2) * f1 + (t3 - t2) * m1
    derivative = (6 * t2 - 6 * t) * (f0 - f1) + (3 * t2 - 4 * t + 1) * m0 + (3 * t2 - 2 * t) * m1
    # dt/dl = (du/dl) / du, du/dl = -1 / (2 u L0)
    return value, derivative / (du * -2 * u * L0)


@njit(cache=True, error_model="numpy")
def tension_and_stiffness(length, p_in, p_out, g, model_scalars, model_values, model_tangents):
    """``MemberModel.tension_and_stiffness`` of model row ``g``: the tension (N) and axial
    stiffness (N/m) at ``length`` (m) and chamber pressures (Pa)."""
    cells = model_scalars[g, 9]
    slope, curvature = cell_slope_and_curvature(length / cells, g, model_scalars, model_values, model_tangents)
    gap = min(p_in - p_out, 0.0)
    return -p_in * model_scalars[g, 8] + gap * slope, gap * curvature / cells


@njit(cache=True, error_model="numpy")
def member_lengths(positions, member_a, member_b, lengths):
    """(M, n) lengths (m) of the members ``member_a[i]``-``member_b[i]`` at node
    positions (M, nodes, 2), into ``lengths``."""
    for k in range(positions.shape[0]):
        for i in range(member_a.shape[0]):
            a, b = member_a[i], member_b[i]
            lengths[k, i] = math.hypot(positions[k, b, 0] - positions[k, a, 0], positions[k, b, 1] - positions[k, a, 1])


@njit(cache=True, error_model="numpy")
def model_tensions(lengths, pressures, member_group, model_scalars, model_values, model_tangents, tensions,
                   stiffnesses):
    """``MemberModel.tensions_and_stiffnesses`` over (M, n) lengths and (M, n, 2)
    pressures: tensions (N) and axial stiffnesses (N/m) into the two outputs."""
    for k in range(lengths.shape[0]):
        for i in range(lengths.shape[1]):
            tensions[k, i], stiffnesses[k, i] = tension_and_stiffness(
                lengths[k, i], pressures[k, i, 0], pressures[k, i, 1], member_group[i], model_scalars,
                model_values, model_tangents)


@njit(cache=True, error_model="numpy")
def member_forces(records, pressures, load, external, h, previous_h, has_previous, use_fresh, start_positions,
                  arguments):
    """Every truss's member forces at the substep's new positions (``BatchWorld``'s
    substep loop).

    Reads the free nodes' state from ``records`` into ``positions``/``velocities``; a
    truss with a non-finite state is marked ``frozen`` and read as its step's start at
    rest; a truss whose tensions or load are not finite is marked ``frozen`` too, its
    forces left zero. Per member: the model tension at ``pressures`` (N, n, 2), plus, where the scene
    is damped, the exactly integrated damping tension over the substep ``h`` (its
    elongation acceleration measured from the last substep's kick, ``previous_*``, unless
    the kick departs from the free one, the rigid members' tensions in it
    (``_rigid_tensions``), by more than ``impact_ratio`` times it plus ``impact_floor``, or
    the truss is ``fresh``); ``S = h c^1/2 W c^1/2`` enters
    elementwise without member pairs, by its series to S^2 where every row sum is at most
    ``series_norm``, else by its eigen-decomposition. Writes every free node's force
    (tensions, the apex ``load``; zero on a frozen truss) into ``forces`` (bodies, 2),
    marks ``overshoot`` where a member is beyond its slack-widened limits or a node below
    the ground's, and leaves the velocities and damping tensions in ``previous_*`` for
    the next substep. ``arguments`` (a ``ForceArguments``) holds the batch's constants and
    its persistent state arrays, prepared once by ``BatchWorld`` (a call of more than 30
    arguments goes through a tuple numba builds at every call, with a reference count
    taken on every array: at one truss that cost more than the forces). Writes
    into ``projected`` (bodies, 2) every free node's position at
    the end of the substep (pymunk moves none after this call), projected onto the limits
    (``project_onto_limits``) where its truss overshot: the caller writes them back after the
    substep when any truss did. ``landed`` (bodies,) marks the nodes found below the
    ground's slack, which the caller projects onto it with no motion into it left
    (``batch_world._substeps``). ``free_of`` (nodes,) is every node's index
    among the free nodes (-1 for a fixed one); ``work`` (11, n), ``W`` (pairs,) and ``X``
    (nodes, 2) are scratch, allocated once by the caller: this runs every substep."""
    (origins, free_nodes, member_a, member_b, member_group, model_scalars, model_values, model_tangents,
     apex_free, low_slack, high_slack, ground_slack, has_ground, damped, damping, root_damping, w_diagonal, pair_i,
     pair_j, pair_weight, rigid_a, rigid_b, rigid_pair_r, rigid_pair_i, rigid_pair_weight, rigid_weights, rigid_work,
     impact_ratio, impact_floor, series_norm, limit_a, limit_b, limit_low, limit_high,
     limit_precision, inverse_masses, guides, guided, ground_nodes, ground_heights, ground_precision,
     projection_iterations, fresh, frozen, previous_velocities, previous_damping, positions, velocities, forces,
     overshoot, projected, landed, free_of, work, W, X) = arguments
    N, nodes = positions.shape[0], positions.shape[1]
    F, n, pairs = free_nodes.shape[0], member_a.shape[0], pair_i.shape[0]
    ux, uy, T, accelerations, x, y = work[0], work[1], work[2], work[3], work[4], work[5]
    inner, outer, out, phi_diagonal, chi_diagonal = work[6], work[7], work[8], work[9], work[10]
    # without pairs S is diagonal and the same for every truss: phi and chi once per call
    for i in range(n):
        phi_diagonal[i], chi_diagonal[i] = phi_chi(h * damping[i] * w_diagonal[i])
    for k in range(N):
        finite = True
        for j in range(F):
            r = k * F + j
            for c in range(4):
                if not math.isfinite(records[r, c]):
                    finite = False
        if not finite:
            frozen[k] = True
        for j in range(F):
            node, r = free_nodes[j], k * F + j
            if finite:
                positions[k, node, 0] = records[r, 0] - origins[k, 0]
                positions[k, node, 1] = records[r, 1] - origins[k, 1]
                velocities[k, node, 0] = records[r, 2]
                velocities[k, node, 1] = records[r, 3]
            else:
                positions[k, node, 0] = start_positions[k, node, 0]
                positions[k, node, 1] = start_positions[k, node, 1]
                velocities[k, node, 0] = 0.0
                velocities[k, node, 1] = 0.0
        beyond = False
        for i in range(n):
            a, b = member_a[i], member_b[i]
            dx = positions[k, b, 0] - positions[k, a, 0]
            dy = positions[k, b, 1] - positions[k, a, 1]
            L = math.sqrt(dx * dx + dy * dy)
            inverse = 1.0 / L if L > 0 else 1.0
            ux[i], uy[i] = dx * inverse, dy * inverse
            # tension_and_stiffness's tension alone: computing the unused stiffness here
            # made the whole call about 1.6x slower
            g = member_group[i]
            slope, _ = cell_slope_and_curvature(L / model_scalars[g, 9], g, model_scalars, model_values,
                                                model_tangents)
            p_in, p_out = pressures[k, i, 0], pressures[k, i, 1]
            T[i] = -p_in * model_scalars[g, 8] + min(p_in - p_out, 0.0) * slope
            if L < low_slack[i] or L > high_slack[i]:
                beyond = True
        if has_ground:
            for j in range(F):
                below = positions[k, free_nodes[j], 1] < ground_slack[j]
                landed[k * F + j] = below
                if below:
                    beyond = True
        overshoot[k] = beyond
        # pymunk moves no position after its position update: the end of the substep's positions
        # are these, projected where a limit was passed (step() writes them back)
        for node in range(nodes):
            X[node, 0], X[node, 1] = positions[k, node, 0], positions[k, node, 1]
        if beyond:
            project_onto_limits(X, limit_a, limit_b, limit_low, limit_high, limit_precision, inverse_masses, guides,
                           guided, ground_nodes, ground_heights, ground_precision, projection_iterations)
        for j in range(F):
            r = k * F + j
            projected[r, 0] = X[free_nodes[j], 0] + origins[k, 0]
            projected[r, 1] = X[free_nodes[j], 1] + origins[k, 1]
        if damped:
            for p in range(pairs):
                i, m = pair_i[p], pair_j[p]
                W[p] = (ux[i] * ux[m] + uy[i] * uy[m]) * pair_weight[p]
            for i in range(n):
                a, b = member_a[i], member_b[i]
                rate = (ux[i] * (velocities[k, b, 0] - velocities[k, a, 0])
                        + uy[i] * (velocities[k, b, 1] - velocities[k, a, 1]))
                x[i] = root_damping[i] * rate
                accelerations[i] = (ux[i] * (external[k, b, 0] - external[k, a, 0])
                                    + uy[i] * (external[k, b, 1] - external[k, a, 1]) - w_diagonal[i] * T[i])
            for p in range(pairs):
                i, m = pair_i[p], pair_j[p]
                accelerations[i] -= W[p] * T[m]
                accelerations[m] -= W[p] * T[i]
            if rigid_a.shape[0]:
                # the rigid members' tensions, which act in every state: against the model tensions
                # and the last substep's damping tensions, whose effect through them the measured
                # kicks carry too (the exact damping's matrix S has the members alone)
                for i in range(n):
                    out[i] = T[i] + (previous_damping[k, i] if has_previous else 0.0)
                _rigid_tensions(positions[k], velocities[k], external[k], out, rigid_a, rigid_b, ux, uy,
                                rigid_pair_r, rigid_pair_i, rigid_pair_weight, rigid_weights, rigid_work,
                                accelerations)
            if has_previous:
                # out: the measured elongation accelerations
                for i in range(n):
                    a, b = member_a[i], member_b[i]
                    kx_b = velocities[k, b, 0] - previous_velocities[k, b, 0]
                    kx_a = velocities[k, a, 0] - previous_velocities[k, a, 0]
                    ky_b = velocities[k, b, 1] - previous_velocities[k, b, 1]
                    ky_a = velocities[k, a, 1] - previous_velocities[k, a, 1]
                    out[i] = ((ux[i] * (kx_b - kx_a) + uy[i] * (ky_b - ky_a)) / previous_h
                              + w_diagonal[i] * previous_damping[k, i])
                for p in range(pairs):
                    i, m = pair_i[p], pair_j[p]
                    out[i] += W[p] * previous_damping[k, m]
                    out[m] += W[p] * previous_damping[k, i]
                smooth = not (use_fresh and fresh[k])
                for i in range(n):
                    if abs(out[i] - accelerations[i]) > impact_ratio * abs(accelerations[i]) + impact_floor:
                        smooth = False
                if smooth:
                    for i in range(n):
                        accelerations[i] = out[i]
            for i in range(n):
                y[i] = h * root_damping[i] * accelerations[i]
            if pairs == 0:
                for i in range(n):
                    out[i] = phi_diagonal[i] * x[i] + chi_diagonal[i] * y[i]
            else:
                largest = 0.0
                for i in range(n):
                    inner[i] = h * damping[i] * w_diagonal[i]  # the row sums of |S|
                for p in range(pairs):
                    off = abs(h * root_damping[pair_i[p]] * root_damping[pair_j[p]] * W[p])
                    inner[pair_i[p]] += off
                    inner[pair_j[p]] += off
                for i in range(n):
                    largest = max(largest, inner[i])
                if largest <= series_norm:
                    # x + y/2 - S (x/2 + y/6 - S (x/6 + y/24))
                    for i in range(n):
                        out[i] = x[i] / 6 + y[i] / 24
                    _times_s(h, damping, root_damping, w_diagonal, pair_i, pair_j, W, out, inner)
                    for i in range(n):
                        out[i] = x[i] / 2 + y[i] / 6 - inner[i]
                    _times_s(h, damping, root_damping, w_diagonal, pair_i, pair_j, W, out, outer)
                    for i in range(n):
                        out[i] = x[i] + y[i] / 2 - outer[i]
                else:
                    S = np.zeros((n, n))
                    for i in range(n):
                        S[i, i] = h * damping[i] * w_diagonal[i]
                    for p in range(pairs):
                        off = h * root_damping[pair_i[p]] * root_damping[pair_j[p]] * W[p]
                        S[pair_i[p], pair_j[p]] = off
                        S[pair_j[p], pair_i[p]] = off
                    eigenvalues, vectors = np.linalg.eigh(S)
                    for i in range(n):
                        out[i] = 0.0
                    for e in range(n):
                        phi, chi = phi_chi(max(eigenvalues[e], 0.0))
                        along_x, along_y = 0.0, 0.0
                        for i in range(n):
                            along_x += vectors[i, e] * x[i]
                            along_y += vectors[i, e] * y[i]
                        weight = phi * along_x + chi * along_y
                        for i in range(n):
                            out[i] += vectors[i, e] * weight
            for i in range(n):
                tension = root_damping[i] * out[i]
                previous_damping[k, i] = tension
                T[i] += tension
            for node in range(nodes):
                previous_velocities[k, node, 0] = velocities[k, node, 0]
                previous_velocities[k, node, 1] = velocities[k, node, 1]
        for j in range(F):
            r = k * F + j
            forces[r, 0] = 0.0
            forces[r, 1] = 0.0
        # non-finite forces freeze the truss: in the shared space a NaN impulse reaches the
        # static body, and through its joints every other truss
        for i in range(n):
            if not math.isfinite(T[i]):
                frozen[k] = True
        if not (math.isfinite(load[k, 0]) and math.isfinite(load[k, 1])):
            frozen[k] = True
        if frozen[k]:
            continue
        for i in range(n):
            # a member's tension pulls its end a toward b (+T u) and b toward a
            ja, jb = free_of[member_a[i]], free_of[member_b[i]]
            if ja >= 0:
                forces[k * F + ja, 0] += T[i] * ux[i]
                forces[k * F + ja, 1] += T[i] * uy[i]
            if jb >= 0:
                forces[k * F + jb, 0] -= T[i] * ux[i]
                forces[k * F + jb, 1] -= T[i] * uy[i]
        r = k * F + apex_free
        forces[r, 0] += load[k, 0]
        forces[r, 1] += load[k, 1]


@njit(cache=True, error_model="numpy", inline="always")
def _rigid_tensions(X, V, external, T, rigid_a, rigid_b, ux, uy, pair_r, pair_i, pair_weight, weights, work,
                    accelerations):
    """The rigid members' part of one truss's free elongation ``accelerations`` (n,): the
    tensions ``lam`` (r,) that hold every rigid member at its length (its length's second
    derivative zero) at positions ``X`` and velocities ``V`` (nodes, 2) under the
    ``external`` accelerations and the member tensions ``T`` (n,), from ``A lam = b``:
    ``A_rs = (u_r . u_s) weights_rs``, ``b_r`` the rigid member's elongation acceleration
    from ``external`` and ``T`` (through the couplings ``pair_*``: the shared nodes'
    inverse masses times ``u_r . u_i``) plus ``|v_perp|^2 / L``; each ``lam`` then enters
    the members' accelerations as a member's tension does. A rigid member acts in every
    state, so a kick it gives is no impact: left out, the damping's impact test
    (``member_forces``) rejects the measured kicks of the members it joins and their
    damping falls back to free accelerations that lack it, first order. ``work`` (4 + r, r)
    is scratch."""
    R = rigid_a.shape[0]
    rx, ry, b = work[0], work[1], work[2]
    for r in range(R):
        a, c = rigid_a[r], rigid_b[r]
        dx, dy = X[c, 0] - X[a, 0], X[c, 1] - X[a, 1]
        L = math.sqrt(dx * dx + dy * dy)
        inverse = 1.0 / L if L > 0 else 1.0
        rx[r], ry[r] = dx * inverse, dy * inverse
        vx, vy = V[c, 0] - V[a, 0], V[c, 1] - V[a, 1]
        across = vx * -ry[r] + vy * rx[r]
        b[r] = rx[r] * (external[c, 0] - external[a, 0]) + ry[r] * (external[c, 1] - external[a, 1]) + (
            across * across * inverse)
    for p in range(pair_r.shape[0]):
        r, i = pair_r[p], pair_i[p]
        b[r] -= (rx[r] * ux[i] + ry[r] * uy[i]) * pair_weight[p] * T[i]
    lam = work[3]
    if R == 1:
        lam[0] = b[0] / weights[0, 0] if weights[0, 0] > 0 else 0.0  # (0: both its ends fixed)
    else:
        A = work[4:4 + R]
        for r in range(R):
            for s in range(R):
                A[r, s] = (rx[r] * rx[s] + ry[r] * ry[s]) * weights[r, s]
        lam[:] = np.linalg.solve(A, b.copy())
    for p in range(pair_r.shape[0]):
        r, i = pair_r[p], pair_i[p]
        accelerations[i] -= (rx[r] * ux[i] + ry[r] * uy[i]) * pair_weight[p] * lam[r]


@njit(cache=True, error_model="numpy")
def _times_s(h, damping, root_damping, w_diagonal, pair_i, pair_j, W, v, result):
    """``result = S v`` with ``S = h c^1/2 W c^1/2`` from its diagonal and its pairs."""
    for i in range(v.shape[0]):
        result[i] = h * damping[i] * w_diagonal[i] * v[i]
    for p in range(pair_i.shape[0]):
        i, m = pair_i[p], pair_j[p]
        off = h * root_damping[i] * root_damping[m] * W[p]
        result[i] += off * v[m]
        result[m] += off * v[i]


@njit(cache=True, error_model="numpy")
def project_onto_limits(X, limit_a, limit_b, limit_low, limit_high, limit_precision, inverse_masses, guides,
                        guided, ground_nodes, ground_heights, ground_precision, iterations):
    """The projection onto the limits of one truss's node positions ``X`` (nodes, 2), in
    place (where a truss overshot): Gauss-
    Seidel sweeps of mass-weighted projections of every limited length
    (``limit_*``: the APAM limits, then the rigid members at their built length) and of
    the free nodes onto the ground, a ``guided`` node moving along its guide (``guides``
    (nodes, 2)) only, until nothing is beyond its limit by more than its precision or
    ``iterations`` sweeps."""
    start = X.copy()
    for _ in range(iterations):
        worst = 0.0
        for q in range(limit_a.shape[0]):
            a, b = limit_a[q], limit_b[q]
            dx, dy = X[b, 0] - X[a, 0], X[b, 1] - X[a, 1]
            L = math.sqrt(dx * dx + dy * dy)
            excess = L - limit_high[q] if L > limit_high[q] else (L - limit_low[q] if L < limit_low[q] else 0.0)
            if abs(excess) <= limit_precision[q] or L == 0:
                continue
            worst = max(worst, abs(excess) - limit_precision[q])
            ux, uy = dx / L, dy / L
            # gradients of L: -u at a, +u at b; along the guide for a guided node
            gax, gay, gbx, gby = -ux, -uy, ux, uy
            if guided[a]:
                along = gax * guides[a, 0] + gay * guides[a, 1]
                gax, gay = along * guides[a, 0], along * guides[a, 1]
            if guided[b]:
                along = gbx * guides[b, 0] + gby * guides[b, 1]
                gbx, gby = along * guides[b, 0], along * guides[b, 1]
            weight = inverse_masses[a] * (gax * gax + gay * gay) + inverse_masses[b] * (gbx * gbx + gby * gby)
            if weight <= 0:
                continue
            step_a, step_b = -excess * inverse_masses[a] / weight, -excess * inverse_masses[b] / weight
            X[a, 0] += step_a * gax
            X[a, 1] += step_a * gay
            X[b, 0] += step_b * gbx
            X[b, 1] += step_b * gby
        for q in range(ground_nodes.shape[0]):
            node = ground_nodes[q]
            excess = X[node, 1] - ground_heights[q]
            if excess >= -ground_precision[q]:
                continue
            worst = max(worst, -excess - ground_precision[q])
            gx, gy = (guides[node, 0], guides[node, 1]) if guided[node] else (0.0, 1.0)
            if gy == 0.0:
                continue
            X[node, 0] -= excess * gx / gy
            X[node, 1] -= excess
        if worst == 0.0:
            return
    # Gauss-Seidel converges as cos^2 of the angle between two active limits' gradients a
    # sweep: two near-parallel ones (a node held between a taut member and a stacked one
    # 12 degrees apart) kept 11 % of their excess after 50 sweeps. Newton on the active set
    # takes them onto their limits together, from where the sweeps started (not where they
    # drifted to along the limits).
    X[:, :] = start
    _project_active_set(X, start, limit_a, limit_b, limit_low, limit_high, limit_precision, inverse_masses, guides,
                        guided, ground_nodes, ground_heights, ground_precision, iterations)


@njit(cache=True, error_model="numpy")
def _project_active_set(X, start, limit_a, limit_b, limit_low, limit_high, limit_precision, inverse_masses, guides,
                        guided, ground_nodes, ground_heights, ground_precision, iterations):
    """``project_onto_limits``' fallback where its sweeps did not converge: the mass-weighted
    nearest point to ``start`` on every limit beyond or on its bound (within 2x its
    precision) at once, held at that bound from then on (dropping one that went slack
    made two near-parallel limits take turns), by projections of ``start`` onto the limits linearised at ``X``,
    ``X = start - W J^T (J W J^T)^-1 (e + J (start - X))`` (``J`` the limits' gradients,
    along the guide for a guided node, ``W`` the inverse masses, ``e`` the excesses), whose
    fixed point is the nearest point's first-order condition; until nothing is beyond its
    limit by more than its precision or ``iterations`` steps."""
    nodes, Q, G = X.shape[0], limit_a.shape[0], ground_nodes.shape[0]
    J = np.zeros((Q + G, 2 * nodes))
    e = np.zeros(Q + G)
    side = np.zeros(Q + G, dtype=np.int64)  # a limit once held stays held: 1 its upper bound, -1 its lower
    for _ in range(iterations):
        m, worst = 0, 0.0
        J[:, :] = 0.0
        for q in range(Q):
            a, b = limit_a[q], limit_b[q]
            dx, dy = X[b, 0] - X[a, 0], X[b, 1] - X[a, 1]
            L = math.sqrt(dx * dx + dy * dy)
            if L == 0:
                continue
            above, below = L - limit_high[q], L - limit_low[q]
            if side[q] == 0:
                side[q] = 1 if above >= -2 * limit_precision[q] else (-1 if below <= 2 * limit_precision[q] else 0)
            if side[q] == 0:
                continue
            excess = above if side[q] == 1 else below
            worst = max(worst, max(above, -below) - limit_precision[q])
            ux, uy = dx / L, dy / L
            for node, sign in ((a, -1.0), (b, 1.0)):
                gx, gy = sign * ux, sign * uy
                if guided[node]:
                    along = gx * guides[node, 0] + gy * guides[node, 1]
                    gx, gy = along * guides[node, 0], along * guides[node, 1]
                J[m, 2 * node] += gx
                J[m, 2 * node + 1] += gy
            e[m] = excess
            m += 1
        for q in range(G):
            node = ground_nodes[q]
            excess = X[node, 1] - ground_heights[q]
            if side[Q + q] == 0 and excess > 2 * ground_precision[q]:
                continue
            side[Q + q] = -1
            worst = max(worst, -excess - ground_precision[q])
            gx, gy = (guides[node, 1] * guides[node, 0], guides[node, 1] * guides[node, 1]) if guided[node] \
                else (0.0, 1.0)
            J[m, 2 * node], J[m, 2 * node + 1] = gx, gy
            e[m] = excess
            m += 1
        if worst <= 0.0 or m == 0:
            return
        A = np.zeros((m, m))
        for r in range(m):
            for c in range(m):
                total = 0.0
                for k in range(2 * nodes):
                    total += J[r, k] * inverse_masses[k // 2] * J[c, k]
                A[r, c] = total
        # the linearised limits at X, measured from the start: X = start - W J^T multipliers
        for r in range(m):
            for k in range(2 * nodes):
                e[r] += J[r, k] * (start[k // 2, k % 2] - X[k // 2, k % 2])
        multipliers = np.linalg.lstsq(A, e[:m])[0]
        for k in range(2 * nodes):
            step = 0.0
            for r in range(m):
                step += J[r, k] * multipliers[r]
            X[k // 2, k % 2] = start[k // 2, k % 2] - inverse_masses[k // 2] * step


@njit(cache=True, error_model="numpy")
def record_kicks(positions, velocities, velocities_at_forces, free_nodes, member_a, member_b, min_lengths,
                 max_lengths, has_ground, ground, landing, kicks, kick_valid):
    """The last substep's kick of every truss's free nodes (``velocities`` after it minus
    ``velocities_at_forces`` (N, F, 2) before it) into ``kicks``, and ``kick_valid``
    unless it was an impact (``kick_was_impact``): a member beyond a limit
    whose elongation rate the kick changed by more than ``landing``, or a node on the
    ground whose vertical velocity it did."""
    N, nodes = positions.shape[0], positions.shape[1]
    F = free_nodes.shape[0]
    full = np.zeros((nodes, 2))
    for k in range(N):
        for j in range(F):
            node = free_nodes[j]
            kicks[k, j, 0] = velocities[k, node, 0] - velocities_at_forces[k, j, 0]
            kicks[k, j, 1] = velocities[k, node, 1] - velocities_at_forces[k, j, 1]
            full[node, 0], full[node, 1] = kicks[k, j, 0], kicks[k, j, 1]
        kick_valid[k] = not kick_was_impact(positions[k], full, free_nodes, member_a, member_b, min_lengths,
                                            max_lengths, has_ground, ground, landing)


@njit(cache=True, error_model="numpy")
def kick_was_impact(X, kick, free_nodes, member_a, member_b, min_lengths, max_lengths, has_ground, ground,
                    landing):
    """Whether one truss's substep kick ``kick`` (nodes, 2; zero at fixed nodes), at the
    node positions ``X`` (nodes, 2) after it, was an impact: a member beyond a limit
    whose elongation rate it changed by more than ``landing``, or a node on the ground
    whose vertical velocity it did."""
    for i in range(member_a.shape[0]):
        a, b = member_a[i], member_b[i]
        dx, dy = X[b, 0] - X[a, 0], X[b, 1] - X[a, 1]
        L = math.sqrt(dx * dx + dy * dy)
        if L < min_lengths[i] or L > max_lengths[i]:
            along = (dx * (kick[b, 0] - kick[a, 0]) + dy * (kick[b, 1] - kick[a, 1])) / (L if L > 0 else 1.0)
            if abs(along) > landing:
                return True
    if has_ground:
        for j in range(free_nodes.shape[0]):
            if X[free_nodes[j], 1] <= ground and abs(kick[free_nodes[j], 1]) > landing:
                return True
    return False


@njit(cache=True, error_model="numpy")
def truss_checks(positions, velocities, free_nodes, member_a, member_b, min_lengths, max_lengths, has_ground,
                 ground, ground_scale, workspace, frozen, tolerance, finite, far, beyond, below):
    """Per truss, what ``BatchWorld.check`` names: a finite state, a node beyond the
    ``workspace`` (m), the largest excess of a length beyond its limits in units of its
    stroke and of a free node below the ground in units of its ``ground_scale`` (both
    0 when within; non-finite lengths count as within, the finiteness says it). Returns
    how many trusses fail: not finite, ``frozen``, far, or beyond ``tolerance``."""
    N, nodes = positions.shape[0], positions.shape[1]
    failing = 0
    for k in range(N):
        finite[k], far[k], beyond[k], below[k] = True, False, 0.0, 0.0
        for node in range(nodes):
            for c in range(2):
                if not (math.isfinite(positions[k, node, c]) and math.isfinite(velocities[k, node, c])):
                    finite[k] = False
                elif abs(positions[k, node, c]) > workspace:
                    far[k] = True
        for i in range(member_a.shape[0]):
            a, b = member_a[i], member_b[i]
            dx, dy = positions[k, b, 0] - positions[k, a, 0], positions[k, b, 1] - positions[k, a, 1]
            L = math.sqrt(dx * dx + dy * dy)
            excess = max(L - max_lengths[i], min_lengths[i] - L) / (max_lengths[i] - min_lengths[i])
            if math.isfinite(excess) and excess > beyond[k]:
                beyond[k] = excess
        if has_ground:
            for j in range(free_nodes.shape[0]):
                depth = (ground - positions[k, free_nodes[j], 1]) / ground_scale[j]
                if math.isfinite(depth) and depth > below[k]:
                    below[k] = depth
        if not finite[k] or frozen[k] or far[k] or beyond[k] > tolerance or below[k] > tolerance:
            failing += 1
    return failing
