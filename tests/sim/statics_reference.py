"""An independent computation of the statics of a state, in numpy (least squares by LAPACK's
gelsd, ``model.statics.apex_stiffness``): the held contacts and their reactions, and the
apex stiffness, as World computed them in Python before the compiled kernel
(``sim.apex_stiffness``) answered for both integrators. The tests hold the kernel to it
(tests/sim/test_batch_world.py)."""

from __future__ import annotations

import numpy as np

from apam_gym.model.statics import apex_stiffness, constraint_matrix, jacobian, member_geometry
from apam_gym.sim.truss_world import CONTACT_FRACTION, REACTION_TOLERANCE, Contacts

_GROUND_GUIDE = np.array([1.0, 0.0])  # a node on the ground is a node on a horizontal guide


def reference_contacts(self, positions: np.ndarray, lengths: np.ndarray, tension: np.ndarray,
                   load: np.ndarray) -> Contacts:
    """The held contacts and their reactions at a state, by numpy's least squares."""
    stroke = self.max_lengths - self.min_lengths
    margin = CONTACT_FRACTION * stroke
    # (index, sign): the reaction times the sign is positive where the contact holds
    members = [(i, 1.0) if L >= high - d else (i, -1.0)
               for i, (L, low, high, d) in enumerate(zip(
                   lengths.tolist(), self.min_lengths.tolist(), self.max_lengths.tolist(),
                   margin.tolist(), strict=True))
               if L >= high - d or L <= low + d]
    ground = self.scene.ground
    nodes = [] if ground is None else [
        node for node, scale in zip(self.free, self.tables.ground_scale, strict=True)
        if positions[node][1] <= ground + CONTACT_FRACTION * scale]
    external = self.gravity_forces()
    external[self.scene.apex] += load
    free = list(self.free)
    f = external[free].ravel() - jacobian(positions, self.members, free).T @ tension
    force_scale = max(float(np.max(np.abs(external[free]), initial=0.0)),
                      float(np.max(np.abs(tension), initial=0.0)))
    n_rigid = len(self.rigid)
    while True:
        held = np.array([i for i, _ in members], dtype=int)
        rows = constraint_matrix(
            positions, np.vstack([self.rigid, self.members[held].reshape(-1, 2)]), free,
            self.guides + tuple((node, _GROUND_GUIDE) for node in nodes))
        reactions = np.linalg.lstsq(rows.T, f, rcond=None)[0] if len(rows) else np.zeros(0)
        # a ground row is +y, its reaction on the node -w: upward where w < 0
        ground_at = n_rigid + len(members) + len(self.guides)
        signed = ([sign * reactions[n_rigid + k] for k, (_, sign) in enumerate(members)]
                  + [-reactions[ground_at + k] for k in range(len(nodes))])
        if not signed or min(signed) > REACTION_TOLERANCE * force_scale:
            break
        worst = int(np.argmin(signed))
        if worst < len(members):
            del members[worst]
        else:
            del nodes[worst - len(members)]
    return Contacts(
        members=tuple(i for i, _ in members),
        member_reactions=reactions[n_rigid:n_rigid + len(members)].copy(),
        ground_nodes=tuple(nodes),
        ground_reactions=-reactions[ground_at:ground_at + len(nodes)],
        rigid_tensions=reactions[:n_rigid].copy(),
    )

def reference_apex_stiffness(self, positions: np.ndarray, pressures: np.ndarray,
                         load: np.ndarray, direction: np.ndarray) -> float:
    """The apex stiffness at a state by numpy and scipy (``model.statics``), the held
    contacts by ``reference_contacts``."""
    lengths = member_geometry(positions, self.members)[0]
    pairs = [model.tension_and_stiffness(float(L), float(p[0]), float(p[1]))
             for model, L, p in zip(self.member_models, lengths, pressures, strict=True)]
    tension, stiffness = np.array([t for t, _ in pairs]), np.array([k for _, k in pairs])
    held = reference_contacts(self, positions, lengths, tension, load)
    total = tension.copy()
    total[list(held.members)] += held.member_reactions
    return apex_stiffness(
        positions, np.vstack([self.members, self.rigid]), self.free, self.scene.apex,
        np.concatenate([stiffness, np.zeros(len(self.rigid))]),
        np.concatenate([total, held.rigid_tensions]), direction,
        np.vstack([self.rigid, self.members[list(held.members)].reshape(-1, 2)]),
        self.guides + tuple((node, _GROUND_GUIDE) for node in held.ground_nodes),
    )

