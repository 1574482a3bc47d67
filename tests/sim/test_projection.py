"""The projection onto the length limits (``substep_kernels.project_onto_limits``) against
the constrained least-squares problem it solves, solved independently by scipy."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apam_gym.sim.substep_kernels import project_onto_limits

PRECISION = 1e-9


def _two_limits_on_one_node(angle_deg: float):
    """Node 2 (free, unit mass) held by two limits from fixed nodes 0 and 1 whose length
    gradients at node 2 are ``angle_deg`` apart: the first 1e-3 shorter than its lower
    limit (a member on its disk stack), the second 1e-3 longer than its upper limit (a
    taut one), as in a random scene where 50 Gauss-Seidel sweeps left 1.5 % of the stroke
    beyond the stack."""
    angle = math.radians(angle_deg)
    X = np.array([[-1.0, 0.0], [-2 * math.cos(angle), -2 * math.sin(angle)], [0.0, 0.0]])
    limits = dict(limit_a=np.array([0, 1], dtype=np.int64), limit_b=np.array([2, 2], dtype=np.int64),
                  limit_low=np.array([1.001, 0.5]), limit_high=np.array([3.0, 1.999]),
                  limit_precision=np.full(2, PRECISION))
    return X, limits


def _project(X, limits, iterations=50):
    X = X.copy()
    project_onto_limits(X, limits["limit_a"], limits["limit_b"], limits["limit_low"], limits["limit_high"],
                        limits["limit_precision"], np.array([0.0, 0.0, 1.0]), np.zeros((3, 2)),
                        np.zeros(3, dtype=bool), np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0),
                        iterations)
    return X


def _nearest_circle_intersection(c0, r0, c1, r1, point):
    """The intersection of circles (c0, r0) and (c1, r1) nearest to ``point`` (closed form)."""
    d = np.linalg.norm(c1 - c0)
    along = (d * d + r0 * r0 - r1 * r1) / (2 * d)
    u = (c1 - c0) / d
    normal = np.array([-u[1], u[0]])
    half = math.sqrt(r0 * r0 - along * along)
    candidates = [c0 + along * u + sign * half * normal for sign in (1.0, -1.0)]
    return min(candidates, key=lambda c: np.linalg.norm(c - point))


def _excesses(X, limits):
    L = np.hypot(*(X[limits["limit_b"]] - X[limits["limit_a"]]).T)
    return np.maximum(L - limits["limit_high"], limits["limit_low"] - L)


@pytest.mark.parametrize("angle_deg", [12.0, 3.0, 60.0])
def test_near_parallel_limits_reach_their_precision_at_the_nearest_point(angle_deg):
    """Both limits end within their precision, and node 2 lands on the nearest point of the
    feasible set (the two circles' intersection, to 1e-9 m). At 12 degrees the sweeps alone
    contract the excess by cos^2 = 0.957 a sweep and leave 1e-4 m after 50; at 3 degrees
    by 0.997."""
    X, limits = _two_limits_on_one_node(angle_deg)
    projected = _project(X, limits)
    assert np.all(_excesses(projected, limits) <= PRECISION * 1.01)

    # Each limit's own projection leaves the other beyond its bound, so both are active at
    # the nearest feasible point: the intersection of the two circles nearest to node 2.
    for q in range(2):
        alone = {k: v[q:q + 1] for k, v in limits.items()}
        assert _excesses(_project(X, alone), limits)[1 - q] > 1e-4
    nearest = _nearest_circle_intersection(X[0], limits["limit_low"][0], X[1], limits["limit_high"][1], X[2])
    np.testing.assert_allclose(projected[2], nearest, atol=1e-9)
    np.testing.assert_array_equal(projected[:2], X[:2])  # the fixed nodes stay


def test_one_violated_limit_is_projected_by_the_sweeps_alone():
    """A single limit beyond its bound is projected exactly along its gradient (no fallback
    needed): node 2 moves 1e-3 away from node 0 and nothing else."""
    X, limits = _two_limits_on_one_node(12.0)
    limits["limit_high"][1] = 3.0  # the second member slack
    projected = _project(X, limits)
    np.testing.assert_allclose(projected[2], [1e-3, 0.0], atol=1e-12)
