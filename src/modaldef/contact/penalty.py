"""Penalty contact (paper 3.4.2): a force proportional to the penetration at every violating point.

f_n = max(0, k (-gap) - c v_n) along the contact normal at each penetrating render vertex, applied
to both bodies' rigid and modal parts and held over the step (zero-order hold in the modes).
Friction: within mu f_n h over the step at each point, an impulse at the start against its slip
there, then a held force against the slip it would have at the end of the step without friction
(see :func:`penalty_stage`), each clamped where it would reverse its slip (the clamped heuristic,
without a linear solve: penalty contact is the cheap option) and scaled back where it would add
energy.

Stability: a force held over the step and evaluated at its start is an explicit scheme.  Along an
eigenvector of the points' inverse-mass matrix W (rigid translation and rotation and the modes, at
the contact points along their normals) with eigenvalue w, the penetration x and its rate obey
x'' = -w (k x + c x') sampled every h; with a = k w h^2 and b = c w h the step map has determinant
1 - b + a/2 and is stable only for a/2 < b < 2: the damping must exceed k h / 2 (without it the
held spring gains energy every step), and c w h < 2 in the stiffest direction (the most compliant
set of points: a soft body's corner, through its modes, is many times lighter than the body).
:func:`penalty_defaults` picks k and c from these bounds.
"""
from __future__ import annotations

import numpy as np

from .rows import Rows, apply_impulse, contact_rows, generalized, linearize, response_times, tangent_basis

# the default stiffness puts the fastest contact oscillation at omega h = FREQ_DT (a = FREQ_DT^2)
FREQ_DT = 0.5
# points within this fraction of a body's size of one of its extreme planes count as one flat
# support (a face the body may come to rest on)
SUPPORT_BAND = 0.01


def support_compliance(body) -> float:
    """The largest eigenvalue [1/kg] of the inverse-mass matrix W = J M^-1 J^T (rigid frame and
    modes, modal gains 1) of the normal rows of a set of points the body may rest on: each flat
    support (the render vertices within SUPPORT_BAND x size of an extreme plane along a body axis or
    a principal axis, normal to it) and each single render vertex (any direction).  Eigenvalues of a
    subset of rows are bounded by those of the set, so this bounds the body on any part of such a
    support; W = A A^T with A (n, 6 + n_modes), so its largest eigenvalue is that of A^T A."""
    X = body.render_rest
    Bp = body.render_basis
    m = body.mass
    L = np.linalg.cholesky(body.inertia_inv)           # I^-1 = L L^T
    # single vertices: the largest eigenvalue of each point's 3x3 compliance, any direction
    Xs = np.zeros((len(X), 3, 3))
    Xs[:, 0, 1], Xs[:, 0, 2], Xs[:, 1, 2] = -X[:, 2], X[:, 1], -X[:, 0]
    Xs[:, 1, 0], Xs[:, 2, 0], Xs[:, 2, 1] = X[:, 2], -X[:, 1], X[:, 0]
    C = np.eye(3) / m + np.einsum("pij,jk,plk->pil", Xs, body.inertia_inv, Xs) + \
        np.einsum("pik,pjk->pij", Bp, Bp)
    out = float(np.linalg.eigvalsh(C)[:, -1].max(initial=0.0))
    dirs = np.concatenate([np.eye(3), np.asarray(body.principal_axes, float).T])
    band = SUPPORT_BAND * body.size
    for d in np.concatenate([dirs, -dirs]):
        s = X @ d
        idx = np.nonzero(s <= s.min() + band)[0]
        A = np.concatenate([np.tile(d / np.sqrt(m), (len(idx), 1)), np.cross(X[idx], d) @ L,
                            np.einsum("pik,i->pk", Bp[idx], d)], axis=1)
        out = max(out, float(np.linalg.eigvalsh(A.T @ A)[-1]))
    return out


def penalty_defaults(bodies, dt: float, stiffness: float | None = None, damping: float | None = None,
                     pairs: bool = False) -> tuple[float, float]:
    """(stiffness [N/m per point], damping [N s/m per point]) of penalty contact: the given ones,
    the missing ones derived from the bodies and the step dt [s].

    w: the largest :func:`support_compliance` of the bodies (with body pairs, the sum of the two
    largest: a pair contact's rows move both bodies).  Stiffness k = FREQ_DT^2 / (w dt^2): the
    fastest contact oscillation of the most compliant support, sqrt(k w), is FREQ_DT / dt.  The
    rigid bounce on n points is slower, sqrt(k n / m) (m / n >= 1 / w), and the static sinking
    m g / (k n) = g dt^2 (w m / n) / FREQ_DT^2 a multiple of g dt^2 set by the body's shape and
    modes (0.19 mm for a soft 0.2 m box on its face at dt = 1 ms).  Damping c = 2 sqrt(k / w):
    critical in that fastest direction (c w dt = 2 FREQ_DT = 1, half the explicit limit of 2;
    slower directions are less damped), at most
    1 / (w dt) for a given stiffness (c w dt <= 1), and at least k dt (twice the k dt / 2 below
    which the held spring gains energy; a stiffness above 1 / (w dt^2) leaves no stable damping)."""
    seen: dict = {}
    for b in bodies.bodies:                    # bodies of one model share their supports
        if id(b.model) not in seen:
            seen[id(b.model)] = support_compliance(b)
    w = sorted((seen[id(b.model)] for b in bodies.bodies), reverse=True)
    w = w[0] + (w[1] if pairs and len(w) > 1 else 0.0)
    k = float(stiffness) if stiffness is not None else FREQ_DT ** 2 / (w * dt * dt)
    if damping is not None:
        return k, float(damping)
    c = min(2.0 * np.sqrt(k / w), 1.0 / (w * dt))
    return k, float(max(c, k * dt))


def penalty_stage(bodies, transitions, state, contacts, h: float, stiffness: float, damping: float,
                  ext=None):
    """Penalty contact over the next h [s]: (the start state, `state` with the friction impulses
    applied (`state` itself when there are none), (F, tau, g) of the held penalty and friction
    forces, f_n (m,)) for the penetrating `contacts`.  ext: the other (F, tau, g) held over the step
    (gravity, loads), for the slip at its end.

    Friction at each point with f_n > 0, within its budget mu f_n h over the step, in two parts (as
    the constraint force stage delivers a sticking contact's friction): an impulse at the start
    against the point's slip there, clamped so that it does not reverse it, then, with what is left
    of the budget, a held force against the slip the point would have at the end of the step
    without friction (the held normal forces, ext and the free motion of frames and modes over
    the step), clamped the same way.  A sliding point spends its budget on the impulse (kinetic
    friction); a sticking point is stopped at the start and held still over the step, so its
    friction does no work.  One held force against the start slip would let the normal forces'
    torques and the modes reverse the slip within the step unseen (a period-2 chatter of mm/s at
    rest), and one against the end slip alone does positive work whenever the slip reverses
    within the step (the point moves by about h v0 / 2 along the force): a resting box rocks on
    its contact springs at mm/s for ever."""
    n_modes = state.modal.shape[1]
    B = bodies.n_bodies
    if len(contacts) == 0:
        return state, (np.zeros((B, 3)), np.zeros((B, 3)), np.zeros(n_modes)), np.zeros(0)
    lin_n = linearize(bodies, state, contact_rows(contacts))
    vn = _row_motion(bodies, lin_n, state)[0]
    fn = np.maximum(0.0, stiffness * (-contacts.gap) - damping * vn)
    F, tau, g = generalized(bodies, lin_n, fn, n_modes)
    fric = np.nonzero((contacts.friction > 0) & (fn > 0))[0]
    if not len(fric):
        return state, (F, tau, g), fn
    c = contacts.take(fric)
    t1, t2 = tangent_basis(c.normal)
    lin = linearize(bodies, state, Rows.concatenate([contact_rows(c, t1, -np.inf), contact_rows(c, t2, -np.inf)]))
    budget = h * c.friction * fn[fric]                          # [N s] per point
    # the impulse at the start, against the start slip; scaled back as a whole where it would add
    # kinetic energy (v0 . p + p K1 p / 2 > 0: the per-point clamp does not see how the points'
    # impulses combine)
    v0 = _row_motion(bodies, lin, state)[0]
    imp, left = _clamped(bodies, lin, v0, budget, (1.0, 1.0, 1.0))
    s = _no_gain(float(v0 @ imp), 0.5 * float(imp @ response_times(bodies, lin, imp, 1.0, 1.0, 1.0)))
    imp *= s
    left = budget - s * (budget - left)
    start = state
    if np.any(imp):
        start = apply_impulse(bodies, state, lin, imp)
    # the held force, against the end slip without friction, scaled back where it would do positive
    # work over the step (f . (dx + K_pos f) > 0, dx the slip over the step without it)
    held = (F, tau, g) if ext is None else (F + ext[0], tau + ext[1], g + ext[2])
    tr = transitions(h)
    v1, dx = _row_motion(bodies, lin, start, held, tr, h)
    f, _ = _clamped(bodies, lin, v1, left, (1.0, 1.0, tr.hold[1] / h))
    if np.any(f):
        f /= h
        f *= _no_gain(float(dx @ f), float(f @ response_times(bodies, lin, f, 0.5 * h * h, 0.5 * h * h,
                                                                 tr.hold[0])))
    Ft, taut, gt = generalized(bodies, lin, f, n_modes)
    return start, (F + Ft, tau + taut, g + gt), fn


def _row_motion(bodies, lin, state, held=None, tr=None, h: float = 0.0):
    """(velocities (n_rows,), displacements (n_rows,)) of the rows of `lin` (made at `state`'s
    positions): at `state` (h = 0), or at the end of a step of h [s] from it under the held
    (F, tau, g) with the modal transition tr, and over that step; exact in the translation and
    the modes, to first order in the rotation over the step (the lever arms of the start)."""
    v = np.zeros(lin.n_rows)
    dx = np.zeros(lin.n_rows)
    z, zd = state.modal
    if h:
        F, tau, g = held
        z1 = tr.col_z[0] * z + tr.col_v[0] * zd + tr.hold[0] * g
        zd = tr.col_z[1] * z + tr.col_v[1] * zd + tr.hold[1] * g
    for b, (sel, _, Jt, Jr, Jm) in lin.entries.items():
        s = bodies.modes_of(b)
        m, Iw, L, vel = bodies.mass[b], lin.Iw[b], state.angular_momentum[b], state.velocity[b]
        if h:
            v[sel] += Jt @ (vel + h * F[b] / m) + Jr @ (Iw @ (L + h * tau[b])) + Jm @ zd[s]
            dx[sel] += Jt @ (h * vel + 0.5 * h * h * F[b] / m) + Jr @ (Iw @ (h * L + 0.5 * h * h * tau[b])) \
                + Jm @ (z1[s] - z[s])
        else:
            v[sel] += Jt @ vel + Jr @ (Iw @ L) + Jm @ zd[s]
    return v, dx


def _no_gain(a: float, b: float) -> float:
    """The largest s in [0, 1] with s a + s^2 b <= 0 (b >= 0): the scale of a friction whose
    energy change at full size is a + b (contact.friction.no_gain)."""
    if a + b <= 1e-15 * (abs(a) + abs(b)):
        return 1.0
    return min(max(-a / b, 0.0), 1.0) if (a < 0 and b > 0) else 0.0


def _clamped(bodies, lin, v, budget, gains):
    """(friction (2m,) on the tangent rows [t1 (m), t2 (m)] as impulses [N s], the budget left
    (m,)): each point's budget against its slip v (2m,), scaled down at the points where the
    response of all of them (gains: (c_t, c_r, c_m) of rows.responses, the velocity change per
    unit impulse, or per unit h f of a force f held over the step) would reverse the slip."""
    m = len(budget)
    v2 = np.stack([v[:m], v[m:]], axis=1)
    speed = np.linalg.norm(v2, axis=1)
    dirn = -v2 / np.maximum(speed, 1e-300)[:, None]
    p2 = budget[:, None] * dirn * (speed > 0)[:, None]
    lam = np.concatenate([p2[:, 0], p2[:, 1]])
    dv = response_times(bodies, lin, lam, *gains)
    along = -(dv[:m] * dirn[:, 0] + dv[m:] * dirn[:, 1])        # slip removed by the friction
    scale = np.where(along > speed, speed / np.maximum(along, 1e-300), 1.0)
    lam *= np.concatenate([scale, scale])
    return lam, budget * (1.0 - scale * (speed > 0))
