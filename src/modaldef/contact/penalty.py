"""Penalty contact (paper 3.4.2): a force proportional to the penetration at every violating point.

f_n = max(0, k (-gap) - c v_n) along the contact normal at each penetrating render vertex, applied
to both bodies' rigid and modal parts and held over the step (zero-order hold in the modes).
Friction: mu f_n opposite the tangential velocity, scaled down at each point where it would reverse
that velocity within the step (the clamped heuristic, without a linear solve: penalty contact is
the cheap option).  Stiff penalties are only stable while the contact frequency sqrt(k n / m) stays
well below 1/dt (the paper's caveat).
"""
from __future__ import annotations

import numpy as np

from .rows import contact_rows, generalized, linearize, response_times, row_velocities, tangent_basis


def penalty_forces(bodies, transitions, state, contacts, h: float, stiffness: float, damping: float):
    """(F, tau, g) of the penalty and friction forces of penetrating `contacts`, and f_n (m,)."""
    n_modes = state.modal.shape[1]
    B = bodies.n_bodies
    zero = (np.zeros((B, 3)), np.zeros((B, 3)), np.zeros(n_modes))
    if len(contacts) == 0:
        return zero, np.zeros(0)
    rn = contact_rows(contacts)
    vn = row_velocities(bodies, state, rn)
    fn = np.maximum(0.0, stiffness * (-contacts.gap) - damping * vn)
    F, tau, g = generalized(bodies, linearize(bodies, state, rn), fn, n_modes)
    fric = np.nonzero((contacts.friction > 0) & (fn > 0))[0]
    if len(fric):
        c = contacts.take(fric)
        t1, t2 = tangent_basis(c.normal)
        from .rows import Rows

        rt = Rows.concatenate([contact_rows(c, t1, -np.inf), contact_rows(c, t2, -np.inf)])
        m = len(fric)
        vt = row_velocities(bodies, state, rt)
        v2 = np.stack([vt[:m], vt[m:]], axis=1)
        speed = np.linalg.norm(v2, axis=1)
        dirn = -v2 / np.maximum(speed, 1e-300)[:, None]
        f2 = (c.friction * fn[fric])[:, None] * dirn * (speed > 0)[:, None]
        lam = np.concatenate([f2[:, 0], f2[:, 1]])
        lin = linearize(bodies, state, rt)
        dv = response_times(bodies, lin, lam, h, h, transitions(h).hold[1])
        dv2 = np.stack([dv[:m], dv[m:]], axis=1)
        along = -np.einsum("ij,ij->i", dv2, dirn)            # speed removed by friction this step
        scale = np.where(along > speed, speed / np.maximum(along, 1e-300), 1.0)
        lam *= np.concatenate([scale, scale])
        Ft, taut, gt = generalized(bodies, lin, lam, n_modes)
        F, tau, g = F + Ft, tau + taut, g + gt
    return (F, tau, g), fn
