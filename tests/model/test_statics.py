"""Truss statics (apam_gym/model/statics.py) against finite differences and closed forms.

The internal nodal force of a truss is computed here from scratch (each member pulls
its end nodes together with its tension), so the checks of the Jacobian and the
stiffness matrix do not reuse the code they test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from apam_gym.model.statics import (
    apex_stiffness,
    constraint_matrix,
    directional_stiffness,
    jacobian,
    member_geometry,
    stiffness_matrix,
)

# Five nodes, the first two grounded, six members (one between grounded and free nodes
# in every direction, and members between free nodes).
POSITIONS = np.array([[0.0, 0.0], [0.13, 0.01], [0.03, 0.09], [0.11, 0.12], [0.06, 0.2]])
FREE = [2, 3, 4]
MEMBERS = np.array([[0, 2], [1, 3], [2, 1], [2, 3], [3, 4], [4, 2], [0, 4]])


def _lengths(positions: np.ndarray, members: np.ndarray) -> np.ndarray:
    delta = positions[members[:, 1]] - positions[members[:, 0]]
    return np.sqrt(np.sum(delta * delta, axis=1))


def _with_dofs(positions: np.ndarray, free: list[int], dofs: np.ndarray) -> np.ndarray:
    moved = positions.copy()
    moved[free] = dofs.reshape(-1, 2)
    return moved


def _internal_force(positions, members, free, tension_of_length):
    """Force (2F,) the members exert on the free nodes: a tension pulls the ends together."""
    force = np.zeros_like(positions)
    lengths = _lengths(positions, members)
    tensions = tension_of_length(lengths)
    for (a, b), L, T in zip(members, lengths, tensions, strict=True):
        toward_b = (positions[b] - positions[a]) / L
        force[a] += T * toward_b
        force[b] -= T * toward_b
    return force[free].ravel()


def _central_difference(function, x: np.ndarray, step: float) -> np.ndarray:
    columns = []
    for j in range(len(x)):
        dx = np.zeros_like(x)
        dx[j] = step
        columns.append((function(x + dx) - function(x - dx)) / (2 * step))
    return np.stack(columns, axis=-1)


def test_member_geometry_gives_lengths_and_unit_vectors_from_a_to_b():
    lengths, units = member_geometry(POSITIONS, MEMBERS)
    np.testing.assert_allclose(lengths, _lengths(POSITIONS, MEMBERS), rtol=1e-15)
    np.testing.assert_allclose(np.hypot(units[:, 0], units[:, 1]), 1.0, rtol=1e-15)
    delta = POSITIONS[MEMBERS[:, 1]] - POSITIONS[MEMBERS[:, 0]]
    np.testing.assert_allclose(units * lengths[:, None], delta, atol=1e-16)


def test_jacobian_equals_finite_differences_of_member_lengths():
    x0 = POSITIONS[FREE].ravel()
    numeric = _central_difference(
        lambda x: _lengths(_with_dofs(POSITIONS, FREE, x), MEMBERS), x0, 1e-6)
    J = jacobian(POSITIONS, MEMBERS, FREE)
    assert J.shape == (len(MEMBERS), 2 * len(FREE))
    np.testing.assert_allclose(J, numeric, atol=1e-8)


@pytest.mark.parametrize(
    ("k", "T0"),
    [
        (np.array([250.0, 400.0, 90.0, 1200.0, 30.0, 600.0, 75.0]), np.zeros(7)),  # axial only
        (np.zeros(7), np.array([3.0, -2.0, 7.5, -4.0, 1.0, 12.0, -6.0])),  # geometric only
        (np.array([250.0, 400.0, 90.0, 1200.0, 30.0, 600.0, 75.0]),
         np.array([3.0, -2.0, 7.5, -4.0, 1.0, 12.0, -6.0])),
    ],
    ids=["axial", "geometric", "both"],
)
def test_stiffness_matrix_is_the_derivative_of_the_internal_force(k, T0):
    """K = -d(f_internal)/dx for members with T = T0 + k (L - L0), L0 the current lengths.

    With T linear in L the exact derivative of the nodal force has exactly the axial
    term k n n^T and the geometric term (T/L)(I - n n^T), so the finite difference
    checks both, and their signs, independently of the code under test.
    """
    L0 = _lengths(POSITIONS, MEMBERS)
    x0 = POSITIONS[FREE].ravel()

    def force(x):
        return _internal_force(_with_dofs(POSITIONS, FREE, x), MEMBERS, FREE,
                               lambda L: T0 + k * (L - L0))

    numeric = -_central_difference(force, x0, 1e-6)
    K = stiffness_matrix(POSITIONS, MEMBERS, FREE, k, T0)
    scale = np.max(np.abs(numeric))
    np.testing.assert_allclose(K, numeric, atol=1e-6 * scale)
    np.testing.assert_allclose(K, K.T, atol=1e-12 * scale)


@pytest.mark.parametrize("tension", [-3.0, 0.0, 5.0])
@pytest.mark.parametrize("angle", [90.0, 60.0, -45.0, 30.0])
def test_single_spring_on_a_vertical_guide(tension, angle):
    """Node on a vertical guide, held by a vertical spring: the guide takes every
    horizontal force, so along e the stiffness is k / e_y^2 (k for e vertical), for any
    tension (its geometric stiffness acts only sideways)."""
    k, L = 420.0, 0.1
    positions = np.array([[0.0, 0.0], [0.0, L]])
    members = np.array([[0, 1]])
    guides = [(1, np.array([0.0, 1.0]))]
    e = np.array([math.cos(math.radians(angle)), math.sin(math.radians(angle))])
    result = apex_stiffness(positions, members, [1], 1, np.array([k]), np.array([tension]), e,
                            guides=guides)
    assert result == pytest.approx(k / e[1] ** 2, rel=1e-10)


@pytest.mark.parametrize("tension", [-4.0, 0.0, 6.0])
@pytest.mark.parametrize(("half_width", "height"), [(0.06, 0.085), (0.08, 0.03), (0.02, 0.12)])
def test_symmetric_two_bar_truss_matches_the_closed_form(half_width, height, tension):
    """Apex on two equal bars from (-a, 0) and (a, 0): with alpha the angle of a bar to
    the horizontal, each bar adds k sin^2(alpha) (axial) + (T/L) cos^2(alpha) (geometric)
    vertically and k cos^2(alpha) + (T/L) sin^2(alpha) horizontally; by symmetry the two
    directions decouple."""
    k = 300.0
    positions = np.array([[-half_width, 0.0], [half_width, 0.0], [0.0, height]])
    members = np.array([[0, 2], [1, 2]])
    L = math.hypot(half_width, height)
    sin, cos = height / L, half_width / L
    vertical = 2 * k * sin**2 + 2 * tension / L * cos**2
    horizontal = 2 * k * cos**2 + 2 * tension / L * sin**2
    stiffness = np.full(2, k)
    tensions = np.full(2, tension)
    for e, expected in (((0.0, -1.0), vertical), ((0.0, 1.0), vertical),
                        ((1.0, 0.0), horizontal)):
        result = apex_stiffness(positions, members, [2], 2, stiffness, tensions, np.array(e))
        assert result == pytest.approx(expected, rel=1e-10)


def test_mechanism_gives_zero_stiffness():
    # Collinear bars without tension: the apex is free to move sideways (vertically).
    positions = np.array([[-0.05, 0.0], [0.05, 0.0], [0.0, 0.0]])
    members = np.array([[0, 2], [1, 2]])
    result = apex_stiffness(positions, members, [2], 2, np.full(2, 300.0), np.zeros(2),
                            np.array([0.0, -1.0]))
    assert result == 0.0
    # ... but it resists motion along the bars.
    along = apex_stiffness(positions, members, [2], 2, np.full(2, 300.0), np.zeros(2),
                           np.array([1.0, 0.0]))
    assert along == pytest.approx(600.0, rel=1e-10)
    # One bar alone, no tension: a pendulum, free perpendicular to the bar.
    pendulum = apex_stiffness(np.array([[0.0, 0.0], [0.0, 0.1]]), np.array([[0, 1]]), [1], 1,
                              np.array([300.0]), np.array([0.0]), np.array([1.0, 0.0]))
    assert pendulum == 0.0


@pytest.mark.parametrize("rigid_tension", [-2.0, 0.0, 3.0])
def test_rigid_member_enters_as_a_constraint_with_its_geometric_stiffness(rigid_tension):
    """Apex on a vertical rigid bar (length L) and a horizontal spring (k, tension Ts):
    the bar forbids vertical motion, so the horizontal stiffness is k plus the bar's
    geometric stiffness T_r / L (the spring's own geometric term acts vertically)."""
    k, L, spring_tension = 250.0, 0.1, 4.0
    positions = np.array([[0.0, 0.0], [-0.07, L], [0.0, L]])
    rigid = np.array([[0, 2]])
    members = np.vstack([np.array([[1, 2]]), rigid])
    result = apex_stiffness(positions, members, [2], 2, np.array([k, 0.0]),
                            np.array([spring_tension, rigid_tension]), np.array([1.0, 0.0]),
                            rigid_members=rigid)
    assert result == pytest.approx(k + rigid_tension / L, rel=1e-10)
    C = constraint_matrix(positions, rigid, [2])
    np.testing.assert_allclose(C, [[0.0, 1.0]], atol=1e-15)


def test_directional_stiffness_is_one_over_the_compliance():
    K = np.array([[500.0, 120.0], [120.0, 300.0]])
    e = np.array([0.6, -0.8])
    expected = 1.0 / (e @ np.linalg.solve(K, e))
    assert directional_stiffness(K, np.zeros((0, 2)), 0, e) == pytest.approx(expected, rel=1e-12)


def test_a_direction_the_constraints_hold_is_infinitely_stiff():
    """Single-like: a node on a vertical guide on a vertical spring. Across the guide the
    constraint alone holds the node, whatever K: inf (was rounding noise: 1.6e17 N/m,
    -3.2e17 N/m, or 0 as for a mechanism, with tensions -3, 5 and 0 N). Just off that
    direction the stiffness is k / e_y^2, finite and huge, not inf (HELD_TOLERANCE is 1e-8
    of the load: e_y = 1e-6 is far above it)."""
    k, L = 420.0, 0.1
    positions = np.array([[0.0, 0.0], [0.0, L]])
    members = np.array([[0, 1]])
    guides = [(1, np.array([0.0, 1.0]))]
    for tension in (-3.0, 0.0, 5.0):
        for e in ((1.0, 0.0), (-1.0, 0.0)):
            result = apex_stiffness(positions, members, [1], 1, np.array([k]), np.array([tension]),
                                    np.array(e), guides=guides)
            assert result == math.inf
    e_y = 1e-6
    e = np.array([math.sqrt(1 - e_y**2), e_y])
    result = apex_stiffness(positions, members, [1], 1, np.array([k]), np.array([5.0]), e, guides=guides)
    assert result == pytest.approx(k / e_y**2, rel=1e-6)
    # a guide and a rigid member on the same node hold it in every direction, K or not
    K = np.zeros((2, 2))
    C = np.array([[1.0, 0.0], [0.0, 2.5]])  # rows of any scale
    for angle in np.linspace(0.0, 2 * math.pi, 7):
        assert directional_stiffness(K, C, 0, np.array([math.cos(angle), math.sin(angle)])) == math.inf


def test_directional_stiffness_of_a_mechanism_is_zero():
    """A free motion that K does not resist and that moves the apex along e: 0.0. K
    resists x only (no constraints), or the constraint holds x and K resists nothing
    else; along x in the first case the stiffness is K_xx."""
    K = np.array([[300.0, 0.0], [0.0, 0.0]])
    assert directional_stiffness(K, np.zeros((0, 2)), 0, np.array([0.0, 1.0])) == 0.0
    assert directional_stiffness(K, np.zeros((0, 2)), 0, np.array([0.6, 0.8])) == 0.0
    assert directional_stiffness(K, np.zeros((0, 2)), 0, np.array([1.0, 0.0])) == pytest.approx(300.0, rel=1e-12)
    held_x = np.array([[1.0, 0.0]])
    assert directional_stiffness(np.diag([300.0, 0.0]), held_x, 0, np.array([0.6, 0.8])) == 0.0
    assert directional_stiffness(np.zeros((2, 2)), np.zeros((0, 2)), 0, np.array([1.0, 0.0])) == 0.0


@pytest.mark.parametrize("rigid_tension", [-8.0, 0.0, 12.0])
@pytest.mark.parametrize("angle", [0.0, 35.0, -70.0, 100.0])
def test_apex_on_a_rigid_bar_and_a_spring_matches_the_closed_form(rigid_tension, angle):
    """Two bars to the apex, one rigid (a member held on a length limit is one): the apex
    moves only along the tangent t of the rigid bar's circle, where the spring (k, tension
    T_s, unit n_s) gives k (t.n_s)^2 + (T_s / L_s)(1 - (t.n_s)^2) and the rigid bar its
    geometric T_r / L_r; a load along e does work (e.t) per unit of that motion, so
    k_e = K_tt / (e.t)^2, and inf along the rigid bar (e.t = 0)."""
    k, spring_tension = 350.0, 6.0
    positions = np.array([[-0.06, 0.0], [0.07, 0.01], [0.02, 0.11]])
    rigid = np.array([[0, 2]])
    members = np.vstack([np.array([[1, 2]]), rigid])
    (L_s, L_r), units = member_geometry(positions, np.array([[1, 2], [0, 2]]))
    n_s, n_r = units
    t = np.array([-n_r[1], n_r[0]])
    K_tt = k * (t @ n_s) ** 2 + spring_tension / L_s * (1 - (t @ n_s) ** 2) + rigid_tension / L_r
    e = np.array([math.cos(math.radians(angle)), math.sin(math.radians(angle))])
    result = apex_stiffness(positions, members, [2], 2, np.array([k, 0.0]),
                            np.array([spring_tension, rigid_tension]), e, rigid_members=rigid)
    assert math.isfinite(result)
    assert result == pytest.approx(K_tt / (e @ t) ** 2, rel=1e-9)
    along = apex_stiffness(positions, members, [2], 2, np.array([k, 0.0]),
                           np.array([spring_tension, rigid_tension]), n_r, rigid_members=rigid)
    assert along == math.inf
