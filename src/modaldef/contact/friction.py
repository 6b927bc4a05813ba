"""Friction at contacts: the paper's clamped Coulomb heuristic and an exact Coulomb option.

Both solve one tangential problem  r = K x + c  for the multipliers x (2m,) of m contacts (t1 rows
then t2 rows), K (2m, 2m) the tangential response (symmetric PSD), c (2m,) the slip without friction
(a velocity for impulses, a displacement over the step for held forces), each contact's (x_t1, x_t2)
limited to a disk of the given radius (mu times its normal multiplier: the Coulomb budget).

clamped (paper 3.4.2): a force against the predicted slip with magnitude mu * (normal force), limited
to the force that would cause no slipping.  The no-slip forces are solved for all contacts together
(K lam* = -c, so contacts that share a body do not each stop the same slip); a contact whose no-slip
force lies inside its disk sticks with it, any other slides at its budget against its predicted slip;
a sliding force never reverses its contact's slip (it is cut back to the force that stops it there).
coulomb: maximal dissipation inside the Coulomb cone,  min 1/2 x^T K x + c^T x  s.t. |x_i| <= radius_i
(the disk as a regular polygon of `n_facets` sides around it, at most 0.5 % wider for 32), solved by
the contact solver; the constraint stage alternates it with the normal problem (staggered
projections, Kaufman et al. 2008).

Neither may add energy: friction's share of the energy change is  c.x + alpha x^T K x  (alpha = 1/2
for impulses, the kinetic energy they change; 1 for a force held over a step, its work x . r); a
solution that would raise it is scaled back along the ray to the origin (inside every disk) until
it does not (:func:`no_gain`; the exact Coulomb solution never needs it).
"""
from __future__ import annotations

import numpy as np

FRICTION_MODELS = ("clamped", "coulomb")


def _pinv_solve(K: np.ndarray, rhs: np.ndarray, rcond: float = 1e-7, symmetric: bool = False) -> np.ndarray:
    """Minimum-norm least-squares K x = rhs (K symmetric PSD, maybe singular), leaving out the
    directions stiffer than 1/rcond times the softest (they cannot slip, and their round-off would
    come back amplified): (K + rcond k_max I) x = rhs, k_max the largest diagonal entry, so each
    direction of K with eigenvalue s is solved by s / (s + rcond k_max) (exactly, to that
    fraction, where s >> rcond k_max; not at all in the null space).  One LU solve: several times
    cheaper than an eigendecomposition at these sizes.  symmetric: K is already symmetric and may
    be overwritten (the caller's scratch copy)."""
    n = len(rhs)
    if n == 0:
        return np.zeros(0)
    if symmetric:                      # K is a symmetric array the caller lets us overwrite
        M = K
    else:
        M = K + K.T
        M *= 0.5
    M.ravel()[::n + 1] += rcond * max(float(K.diagonal().max()), 1e-300)
    # M is positive definite by construction: LAPACK's Cholesky solve, called directly (numpy's
    # solve costs three times as much at these sizes); LU if round-off says otherwise
    _, x, info = _posv()(M, rhs)
    return x if info == 0 else np.linalg.solve(M, rhs)


_POSV: list = []


def _posv():
    if not _POSV:
        from scipy.linalg import lapack

        _POSV.append(lapack.get_lapack_funcs("posv", dtype=np.float64))
    return _POSV[0]


def stop(K: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The multipliers (minimum norm) that cancel the slip c: K x = -c."""
    return _pinv_solve(K, -c)


def no_gain(K: np.ndarray, c: np.ndarray, x: np.ndarray, alpha: float | None) -> np.ndarray:
    """x scaled by the largest s in [0, 1] with  s c.x + alpha s^2 x^T K x <= 0  (friction adds no
    energy; see the module docstring)."""
    if len(x) == 0 or alpha is None:
        return x
    a = float(c @ x)
    b = alpha * float(x @ (K @ x))
    if a + b <= 1e-15 * (abs(a) + abs(b)):
        return x
    s = -a / b if (a < 0 and b > 0) else 0.0
    return x * min(max(s, 0.0), 1.0)


def clamped(K: np.ndarray, c: np.ndarray, radius: np.ndarray, alpha: float | None = 0.5,
            rounds: int = 4) -> np.ndarray:
    """Tangential multipliers (2m,) (pairs per contact: t1 rows then t2 rows) from the tangent
    response K (2m, 2m), the slip without friction c (2m,) and the disk radii (m,).

    The no-slip forces of the contacts still sticking are solved together (minimum-norm least
    squares: with more tangent rows than freedoms K is singular); a contact whose no-slip force
    leaves its disk slides with its radius against its slip, and the rest are re-solved with the
    sliding forces known, until no more contacts start to slide (at most `rounds` solves; past
    them, the no-slip forces left are clamped to their disks).  Then a sliding force that would
    reverse its contact's slip is cut back to the force that stops it, and the whole solution to no
    energy gain (:func:`no_gain` with `alpha`; None: leave that to the caller).
    """
    m = len(radius)
    if m == 0:
        return np.zeros(0)
    cap = np.maximum(radius, 0.0)
    slide = cap <= 0
    out = np.zeros(2 * m)                                    # [t1 of each contact, t2 of each]
    c1, c2 = c[:m], c[m:]
    # contacts slipping ten times faster than their budget could stop on its own slide from the start
    d = np.diagonal(K)
    stiff = d[:m] + d[m:]                                    # >= the 2x2 block's largest eigenvalue
    speed = np.hypot(c1, c2)
    sure = ~slide & (speed > 10.0 * cap * stiff)
    Kout = None                                              # the slip the sliding forces make
    if sure.any():
        k = cap[sure] / speed[sure]
        out[:m][sure] = -c1[sure] * k
        out[m:][sure] = -c2[sure] * k
        slide |= sure
        Kout = K @ out
    Ksym = K + K.T                      # (symmetrized once for all rounds: what _pinv_solve does)
    Ksym *= 0.5
    for round_ in range(rounds):
        stick = np.nonzero(~slide)[0]
        ns = len(stick)
        if not ns:
            break
        if ns == m:
            rows, Ks = None, Ksym.copy()
            rhs = -(c + Kout) if Kout is not None else -c
        else:
            rows = np.concatenate([stick, m + stick])
            Ks = Ksym.take(rows, 0).take(rows, 1)
            rhs = -(c[rows] + Kout[rows]) if Kout is not None else -c[rows]
        star = _pinv_solve(Ks, rhs, symmetric=True)
        s1, s2 = star[:ns], star[ns:]
        mag = np.hypot(s1, s2)
        cs = cap[stick]
        over = mag > cs * (1 + 1e-9)
        if not over.any():
            out[stick], out[m + stick] = s1, s2
            break
        if round_ == rounds - 1:
            # out of rounds: the rest keep their no-slip forces, clamped to their disks
            scale = np.where(over, cs / np.maximum(mag, 1e-300), 1.0)
            out[stick], out[m + stick] = s1 * scale, s2 * scale
            slide[stick[over]] = True
            break
        # the contacts furthest outside their disk slide first (the others may then stick): those
        # beyond the geometric mean of 1 and the largest excess, so a few rounds settle many contacts
        ratio = mag / np.maximum(cs, 1e-300)
        pick = over & (ratio >= np.sqrt(ratio[over].max()))
        worst = stick[pick]
        v1, v2 = c1[worst], c2[worst]
        sp = np.hypot(v1, v2)
        # sliding: the budget against the predicted slip (the no-slip direction when it is not moving)
        moving = sp > 0
        den = np.where(moving, -sp, mag[pick])
        den = np.where(den == 0, 1.0, den)
        w1 = np.where(moving, v1, s1[pick]) / den
        w2 = np.where(moving, v2, s2[pick]) / den
        out[worst], out[m + worst] = w1 * cap[worst], w2 * cap[worst]
        slide[worst] = True
        Kout = K @ out
    sl = np.nonzero(slide & (cap > 0))[0]
    if len(sl):
        # never reverse a sliding contact's slip: along its force, the slip it is left with must
        # not point the same way as the force (cut the force back to the one that stops it there)
        r = c + K @ out
        f1, f2 = out[sl], out[m + sl]
        mag = np.hypot(f1, f2)
        inv = 1.0 / np.maximum(mag, 1e-300)
        d1, d2 = f1 * inv, f2 * inv
        along = d1 * r[sl] + d2 * r[m + sl]
        kdd = d1 * d1 * K[sl, sl] + 2 * d1 * d2 * K[sl, m + sl] + d2 * d2 * K[m + sl, m + sl]
        cut = (along > 0) & (kdd > 0)
        if cut.any():
            new = np.maximum(mag - along / np.maximum(kdd, 1e-300), 0.0)
            sc_ = sl[cut]
            out[sc_], out[m + sc_] = d1[cut] * new[cut], d2[cut] * new[cut]
    return no_gain(K, c, out, alpha)


def polygon(n_facets: int = 32) -> np.ndarray:
    """(n_facets, 2) outward facet normals of a regular polygon circumscribing the unit disk."""
    a = 2 * np.pi * np.arange(n_facets) / n_facets
    return np.stack([np.cos(a), np.sin(a)], axis=1)


def cone_qp(K, c, radius, solver, alpha: float = 0.5, n_facets: int = 32) -> np.ndarray:
    """min 1/2 x^T K x + c^T x with each contact's (x_t1, x_t2) inside the polygonal disk of its
    radius; x (2m,) laid out like :func:`clamped`."""
    m = len(radius)
    if m == 0:
        return np.zeros(0)
    r = np.maximum(radius, 0.0)
    live = np.nonzero(r > 0)[0]
    out = np.zeros(2 * m)
    if not len(live):
        return out
    # contacts without budget carry no friction: leave them out of the QP
    idx = np.concatenate([live, m + live])
    Kl, cl, ml = K.take(idx, 0).take(idx, 1), c[idx], len(live)
    P = polygon(n_facets)
    A = np.zeros((ml * n_facets, 2 * ml))
    rows = np.arange(ml * n_facets)
    ci = np.repeat(np.arange(ml), n_facets)
    A[rows, ci] = np.tile(P[:, 0], ml)
    A[rows, ml + ci] = np.tile(P[:, 1], ml)
    ub = np.repeat(r[live], n_facets)
    inf = np.full(2 * ml, np.inf)
    x = solver(Kl, cl, -inf, inf, A, ub)
    # the solver meets the facets to its own tolerance: no contact past its polygon
    mag = np.hypot(x[:ml], x[ml:])
    lim = r[live] / np.cos(np.pi / n_facets)
    x *= np.tile(np.where(mag > lim, lim / np.maximum(mag, 1e-300), 1.0), 2)
    out[idx] = no_gain(Kl, cl, x, alpha)
    return out
