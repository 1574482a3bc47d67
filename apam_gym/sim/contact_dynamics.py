"""Event-driven integration of a mechanism with unilateral limits, by Lagrange multipliers:
the machinery the independent references share (``sim.reference`` for the trusses,
``sim.bending_reference`` for the bending device).

A subclass says what its coordinates, forces and limits are; this class integrates. With
``G = dg/dq`` of the bilateral constraints and the active limits, ``M a = f + G^T lam``
and ``G a = -dG/dt v`` give the accelerations; scipy's ``solve_ivp`` integrates between
events. Events are a limit being reached and an active limit's multiplier changing sign
(it releases). At a contact the coordinates are projected onto the limits they touch, and
Moreau's perfectly inelastic impact law gives the new velocities: the least kinetic-energy
change that moves nothing into a limit, a complementarity problem over the touching
limits (a limit the impact leaves separating faster than ``REST_SPEED`` is dropped). The
limits left at rest stay active where their multiplier holds (the acceleration-level
complementarity problem). Commands and loads change at env-step boundaries, where the
integration restarts and the resting contacts are decided again.

A subclass provides ``inverse_mass`` (per coordinate: a diagonal mass matrix),
``contacts`` (the limits' keys), ``rtol``, ``atol``, ``method``, ``rest_speed`` and
``contact_slack``, and the hooks ``_node_state`` (coordinates to its state arrays),
``_bilateral_rows``, ``_contact_row``, ``_contact_value``, ``_forces`` and, for a limit
with a lower side only, ``_lower_only``.
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.integrate import solve_ivp

__all__ = ["CONTACT_SLACK", "MAX_EVENTS_PER_STEP", "REST_SPEED", "SIMULTANEOUS", "ContactDynamics",
           "ReferenceChatterError"]

# More limit events than this within one env step means contacts chattering (Zeno).
MAX_EVENTS_PER_STEP = 200
# After an impact, a limit separating slower than this (m/s) counts as a resting contact.
# A driven multi-contact (the apex of the triangle pushed into the corner of its two taut
# limits) otherwise bounces from one limit to the other ever faster and never settles: an
# impact on one leaves the other separating, slowly, and the drive brings it straight
# back. Treating such a separation as resting moves a node by about
# REST_SPEED^2 / (2 * acceleration), 5e-11 m at 100 m/s^2.
REST_SPEED = 1e-4
# Members this close (m) to a limit and moving into it when another member's contact
# fires join that impact (a symmetric truss reaches mirror limits at the same instant).
SIMULTANEOUS = 1e-9
# A limit is reached this far (m) past it, or past where its member was released (an active
# limit is held at the acceleration level and drifts, by ~1e-14 m), so that an integration
# starts strictly inside its event surfaces and misses no quick re-contact. Contacts are
# projected back onto their limits, so each bounce of a driven contact gains a speed of
# about sqrt(2 a CONTACT_SLACK) (1.4e-5 m/s at 100 m/s^2), which must stay below REST_SPEED.
CONTACT_SLACK = 1e-12


class ReferenceChatterError(RuntimeError):
    """The event-driven reference cannot resolve its contacts: they chatter (more than
    ``MAX_EVENTS_PER_STEP`` events in one env step), or their complementarity problem
    has no solution (limits that depend on each other, in a singular configuration)."""


class ContactDynamics:
    """The event-driven integrator of the module docstring: a base for the references."""

    inverse_mass: np.ndarray
    contacts: range
    evaluations: int = 0
    events: int = 0

    def _bilateral_rows(self, positions, velocities) -> tuple[list, list, list]:
        """Rows, bias terms and residuals of the bilateral constraints (none by default)."""
        return [], [], []

    def _lower_only(self, key) -> bool:
        """Whether limit ``key`` has a lower side only (a ground); none by default."""
        return False

    def _constraints(self, positions, velocities, active):
        """Rows G, bias terms (``d2g/dt2 = G a + bias``) and residuals ``g`` of the
        bilateral constraints and the active limits, and what each row is."""
        rows, bias, residuals = self._bilateral_rows(positions, velocities)
        kinds = [None] * len(rows)
        for i, side in active.items():
            value, row, curvature, limits, _ = self._contact_row(i, positions, velocities)
            rows.append(row)
            bias.append(curvature)
            residuals.append(value - limits[1 if side == "max" else 0])
            kinds.append((i, side))
        return (np.array(rows).reshape(-1, len(self.inverse_mass)), np.array(bias),
                np.array(residuals), kinds)

    # -- dynamics ----------------------------------------------------------------------
    def _accelerations(self, y, pressures, load, active):
        half = len(y) // 2
        q, v = y[:half], y[half:]
        positions, velocities = self._node_state(q, v)
        f, lengths = self._forces(positions, velocities, pressures, load)
        G, bias, _, kinds = self._constraints(positions, velocities, active)
        if len(G) == 0:
            return self.inverse_mass * f, np.zeros(0), kinds, lengths
        W = G * self.inverse_mass  # G M^-1
        lam = np.linalg.solve(W @ G.T, -bias - W @ f)
        return self.inverse_mass * (f + G.T @ lam), lam, kinds, lengths

    @staticmethod
    def _complementarity(A: np.ndarray, b: np.ndarray, signs: np.ndarray
                         ) -> tuple[np.ndarray, frozenset[int]]:
        """Solve ``w = A x + b`` with the bilateral rows (the first ``len(A) - len(signs)``)
        held, ``w = 0``, and each limit row ``i`` either held (``w_i = 0`` with
        ``signs_i x_i <= 0``: the limit pulls a stretched member back, pushes a compressed
        one out) or free (``x_i = 0`` with ``signs_i w_i <= 0``: not moving into it).

        The limits are few (one per APAM), so every held subset is tried, the largest
        first. Where G has full row rank, ``A = G M^-1 G^T`` is positive definite and the
        solution unique: the minimum of ``x'Ax / 2 + b'x`` over the allowed signs (at a
        degenerate point, where a held multiplier is zero, the held side is reported).
        Returns ``x`` and the held limit rows (indices into ``signs``).
        """
        bilateral = len(A) - len(signs)
        limits = range(len(signs))
        # Violations in the units of w: a multiplier x_i counts as the w_i = A_ii x_i it
        # makes, both relative to the data (1e-9 of the largest |b|).
        scale = float(np.max(np.abs(b), initial=0.0)) or 1.0
        effect = np.diag(A)[bilateral:]
        for size in range(len(signs), -1, -1):
            for held in itertools.combinations(limits, size):
                rows = [*range(bilateral), *(bilateral + i for i in held)]
                x = np.zeros(len(A))
                if rows:
                    try:
                        x[rows] = np.linalg.solve(A[np.ix_(rows, rows)], -b[rows])
                    except np.linalg.LinAlgError:
                        continue
                w = A @ x + b
                pull = signs * x[bilateral:] * effect
                push = signs * w[bilateral:]
                free = [i for i in limits if i not in held]
                violation = max(max((pull[i] for i in held), default=0.0),
                                max((push[i] for i in free), default=0.0))
                if violation <= 1e-9 * scale:
                    return x, frozenset(held)
        raise ReferenceChatterError(
            "reference: the contact problem has no solution (dependent limits?)")

    def _limit_problem(self, y, touching: dict[int, str]):
        """G, the curvature bias, the residuals, ``G M^-1`` and the limit signs of the
        bilateral constraints and the limits in ``touching``, at state ``y``."""
        half = len(y) // 2
        positions, velocities = self._node_state(y[:half], y[half:])
        G, bias, residuals, _ = self._constraints(positions, velocities, touching)
        signs = np.array([1.0 if side == "max" else -1.0 for side in touching.values()])
        return G, bias, residuals, G * self.inverse_mass, signs

    def _project_positions(self, y, touching: dict[int, str]) -> np.ndarray:
        """Move the nodes (least mass-weighted change, Newton) onto the bilateral
        constraints and the limits in ``touching``: removes the drift of constraints held
        at the acceleration level, so that every contact is made exactly at its limit."""
        half = len(y) // 2
        y = y.copy()
        for _ in range(3):
            G, _, residuals, W, _ = self._limit_problem(y, touching)
            if len(G) == 0 or np.max(np.abs(residuals)) < 1e-15:
                break
            # least squares: contacts may be dependent (a node on the ground at the end
            # of a member on its limit in line with another)
            y[:half] -= W.T @ np.linalg.lstsq(W @ G.T, residuals, rcond=None)[0]
        return y

    def _resolve_contacts(self, y, pressures, load, touching: dict[int, str]
                          ) -> tuple[np.ndarray, dict[int, str]]:
        """The limits in ``touching`` are at zero gap: apply the impact, then choose which
        stay active.

        Impact (Moreau's perfectly inelastic law, which pymunk's velocity-level joints
        approximate): the post-impact velocity is the least-kinetic-energy change that
        moves no member further into its limit; a limit the impact leaves separating
        faster than ``rest_speed`` is dropped. The others are resting contacts, at zero
        relative speed: they stay active where their multiplier holds the member (the
        acceleration-level complementarity problem) and release where it would not.
        """
        half = len(y) // 2
        y = self._project_positions(y, touching)
        G, _, _, W, signs = self._limit_problem(y, touching)
        if len(G) == 0:
            return y, {}
        v = y[half:]
        impulse, _ = self._complementarity(W @ G.T, G @ v, signs)
        v = v + self.inverse_mass * (G.T @ impulse)
        separation = -signs * (G @ v)[len(G) - len(signs):]
        resting = {i: side for (i, side), speed in zip(touching.items(), separation, strict=True)
                   if speed < self.rest_speed}
        G, _, _, W, signs = self._limit_problem(y, resting)
        if len(G):  # resting contacts move at exactly zero relative speed
            v = v - self.inverse_mass * (G.T @ np.linalg.solve(W @ G.T, G @ v))
        y = np.concatenate([y[:half], v])
        if not resting:
            return y, {}
        G, bias, _, W, signs = self._limit_problem(y, resting)
        f, _ = self._forces(*self._node_state(y[:half], v), pressures, load)
        _, held = self._complementarity(W @ G.T, W @ f + bias, signs)
        return y, {i: side for k, (i, side) in enumerate(resting.items()) if k in held}

    # -- integration -------------------------------------------------------------------
    def _step(self, y: np.ndarray, active: dict[int, str], state_pressure, load, end: float, step: int
              ) -> tuple[np.ndarray, dict[int, str]]:
        """Integrate one env step of length ``end`` from state ``y`` with the limits in
        ``active`` held, ``state_pressure(time)`` the pressures within it and ``load`` its
        load: every limit reached or released on the way resolved as an event. Returns the
        state at the step's end and the limits active there; counts ``evaluations`` and
        ``events``."""
        half = len(y) // 2
        t, step_events = 0.0, 0
        if active:  # the commands and the load jump here: which contacts still hold?
            y, active = self._resolve_contacts(y, state_pressure(0.0), load, active)
        while t < end * (1 - 1e-12):
            def rhs(time, state, active=active, load=load):
                a, _, _, _ = self._accelerations(state, state_pressure(time), load, active)
                return np.concatenate([state[half:], a])

            event_functions = self._events(t, y, active, state_pressure, load)
            solution = solve_ivp(rhs, (t, end), y, method=self.method, rtol=self.rtol,
                                 atol=self.atol, events=event_functions or None)
            self.evaluations += solution.nfev
            if solution.status < 0:
                raise RuntimeError(f"reference integration failed: {solution.message}")
            y = solution.y[:, -1]
            t = float(solution.t[-1])
            if solution.status == 1:  # an event: a limit reached or released
                self.events += 1
                step_events += 1
                if step_events > MAX_EVENTS_PER_STEP:
                    raise ReferenceChatterError(
                        f"reference integration: more than {MAX_EVENTS_PER_STEP} limit events "
                        f"in env step {step} (contacts chattering)")
                fired = next(k for k, times in enumerate(solution.t_events) if len(times))
                member, side, kind = event_functions[fired].meta
                if kind == "reach":
                    touching = {**active, **self._arriving(y, active), member: side}
                else:
                    touching = {i: s for i, s in active.items() if i != member}
                y, active = self._resolve_contacts(y, state_pressure(t), load, touching)
        return y, active

    def _arriving(self, y, active: dict[int, str]) -> dict[int, str]:
        """Inactive contacts within ``SIMULTANEOUS`` of a limit and moving into it: they
        arrive together with the one whose event fired (a symmetric truss reaches both
        mirror limits at one instant) and take part in the same impact."""
        half = len(y) // 2
        positions, velocities = self._node_state(y[:half], y[half:])
        arriving = {}
        for i in self.contacts:
            if i in active:
                continue
            L, _, _, (low, high), along = self._contact_row(i, positions, velocities)
            if L >= high - SIMULTANEOUS and along > 0:
                arriving[i] = "max"
            elif L <= low + SIMULTANEOUS and along < 0:
                arriving[i] = "min"
        return arriving

    def _events(self, t, y, active, state_pressure, load):
        """Terminal event functions from time ``t`` and state ``y``: each inactive contact
        reaching either limit, each active limit's multiplier turning to release."""
        half = len(y) // 2
        start, _ = self._node_state(y[:half], y[half:])
        _, start_multipliers, kinds, _ = self._accelerations(y, state_pressure(t), load, active)
        functions = []
        memo: dict[str, object] = {"key": None, "multipliers": None}

        def multipliers(time, state):
            """The active limits' multipliers at (time, state), computed once for all the
            release functions scipy evaluates there in turn."""
            key = (time, state.tobytes())
            if memo["key"] != key:
                memo["key"] = key
                memo["multipliers"] = self._accelerations(state, state_pressure(time), load, active)[1]
            return memo["multipliers"]

        for i in self.contacts:
            if i in active:
                side = active[i]
                index = kinds.index((i, side))  # (its row, after the bilateral constraints')
                sign = 1.0 if side == "max" else -1.0
                # A multiplier accepted as holding to within rounding may start on the
                # releasing side of zero: its surface starts there, so that it still fires.
                offset = max(sign * start_multipliers[index], 0.0)

                def release(time, state, index=index, sign=sign, offset=offset):
                    return sign * multipliers(time, state)[index] - offset

                release.direction = 1.0
                release.meta = (i, side, "release")
                release.terminal = True
                functions.append(release)
                continue
            # A member (node) just released from a limit (the ground) sits on it, to within
            # its drift: its surface moves out to where it is, so the start is strictly
            # inside it.
            value, _, _, (low, high), _ = self._contact_row(i, start, np.zeros_like(start))
            low = min(low, value) - self.contact_slack
            high = max(high, value) + self.contact_slack

            def reach_max(time, state, i=i, high=high):
                positions, _ = self._node_state(state[:half], state[half:])
                return self._contact_value(i, positions) - high

            def reach_min(time, state, i=i, low=low):
                positions, _ = self._node_state(state[:half], state[half:])
                return self._contact_value(i, positions) - low

            sides = ((reach_max, "max", 1.0), (reach_min, "min", -1.0))
            if self._lower_only(i):  # (a ground)
                sides = sides[1:]
            for function, side, direction in sides:
                function.direction = direction
                function.terminal = True
                function.meta = (i, side, "reach")
                functions.append(function)
        return functions
