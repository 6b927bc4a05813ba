"""Friction at contacts: the paper's clamped Coulomb heuristic and an exact Coulomb option.

clamped (paper 3.4.2): at each contact a force against the predicted tangential motion with
magnitude mu * (normal force), limited to the force that would cause no slipping.  The no-slip
forces are solved for all contacts together (K_tt lam* = -v_t, so contacts that share a body do not
each stop the same slip); a contact whose no-slip force lies inside its Coulomb disk sticks with it,
any other slides with mu * lam_n against its predicted slip.
coulomb: maximal dissipation inside the Coulomb cone, solved together with the normal problem by
staggered projections (Kaufman et al. 2008): alternate the normal QP with friction fixed and the
friction QP  min 1/2 lam_t^T K_tt lam_t + v_t^T lam_t  s.t. |lam_t,i| <= mu_i lam_n,i  (the disk as a
regular polygon of `n_facets` sides around it, at most 0.5 % wider for 32) until both stop
changing; each QP goes to the same solver.
"""
from __future__ import annotations

import numpy as np

FRICTION_MODELS = ("clamped", "coulomb")


def _pinv_solve(K: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Minimum-norm least-squares K x = rhs (K symmetric PSD, maybe singular)."""
    if len(rhs) == 0:
        return np.zeros(0)
    ev, U = np.linalg.eigh(0.5 * (K + K.T))
    keep = ev > 1e-9 * max(float(ev.max()), 1e-300)
    return U[:, keep] @ ((U[:, keep].T @ rhs) / ev[keep])


def clamped(Ktt: np.ndarray, vt: np.ndarray, lam_n: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Tangential multipliers (2m,) (pairs per contact: t1 rows then t2 rows) from the tangent
    response Ktt (2m, 2m), predicted tangential velocities vt (2m,), normal multipliers lam_n (m,).

    The no-slip forces of the contacts still sticking are solved together (minimum-norm least
    squares: with more tangent rows than freedoms K_tt is singular); a contact whose no-slip force
    leaves its Coulomb disk slides with mu lam_n against its slip, and the rest are re-solved with the
    sliding forces known, until no more contacts start to slide.
    """
    m = len(lam_n)
    if m == 0:
        return np.zeros(0)
    cap = mu * np.maximum(lam_n, 0.0)
    slide = cap <= 0
    out = np.zeros((m, 2))
    for _ in range(m + 1):
        stick = np.nonzero(~slide)[0]
        if not len(stick):
            break
        rows = np.concatenate([stick, m + stick])
        flat = np.concatenate([out[:, 0], out[:, 1]])
        rhs = -(vt[rows] + Ktt[rows] @ flat)
        star = _pinv_solve(Ktt[np.ix_(rows, rows)], rhs)
        s2 = np.stack([star[:len(stick)], star[len(stick):]], axis=1)
        mag = np.linalg.norm(s2, axis=1)
        over = mag > cap[stick] * (1 + 1e-9)
        if not np.any(over):
            out[stick] = s2
            break
        # the contacts furthest outside their disk slide first (the others may then stick)
        worst = stick[over & (mag / np.maximum(cap[stick], 1e-300) >= 0.999 * np.max(
            (mag / np.maximum(cap[stick], 1e-300))[over]))]
        v2 = np.stack([vt[worst], vt[m + worst]], axis=1)
        speed = np.linalg.norm(v2, axis=1)
        j = np.searchsorted(stick, worst)
        # sliding: mu lam_n against the predicted slip (the no-slip direction when it is not moving)
        dirn = np.where(speed[:, None] > 0, -v2 / np.maximum(speed, 1e-300)[:, None],
                        s2[j] / np.maximum(mag[j], 1e-300)[:, None])
        out[worst] = dirn * cap[worst][:, None]
        slide[worst] = True
    return np.concatenate([out[:, 0], out[:, 1]])


def polygon(n_facets: int = 32) -> np.ndarray:
    """(n_facets, 2) outward facet normals of a regular polygon circumscribing the unit disk."""
    a = 2 * np.pi * np.arange(n_facets) / n_facets
    return np.stack([np.cos(a), np.sin(a)], axis=1)


def cone_qp(Ktt, ct, lam_n, mu, solver, n_facets: int = 32) -> np.ndarray:
    """min 1/2 x^T Ktt x + ct^T x with each contact's (x_t1, x_t2) inside the polygonal disk of
    radius mu lam_n; x (2m,) laid out like :func:`clamped`."""
    m = len(lam_n)
    if m == 0:
        return np.zeros(0)
    P = polygon(n_facets)
    A = np.zeros((m * n_facets, 2 * m))
    rows = np.arange(m * n_facets)
    ci = np.repeat(np.arange(m), n_facets)
    A[rows, ci] = np.tile(P[:, 0], m)
    A[rows, m + ci] = np.tile(P[:, 1], m)
    ub = np.repeat(mu * np.maximum(lam_n, 0.0), n_facets)
    inf = np.full(2 * m, np.inf)
    return solver(Ktt, ct, -inf, inf, A, ub)
