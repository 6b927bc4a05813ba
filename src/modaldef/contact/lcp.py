"""Contact problems as convex QPs, solved by DAQP (a maintained dual active-set QP solver, MIT).

The mixed LCP  w = K lam + c,  lower <= lam <= upper,  w >= 0 where lam = lower, w <= 0 where
lam = upper, w = 0 in between  (contacts: lam >= 0, w >= 0, lam w = 0; joints: free lam, w = 0)
is exactly the KKT system of  min 1/2 lam^T K lam + c^T lam  s.t. lower <= lam <= upper  when K is
symmetric positive semi-definite, which contact response matrices are.  An active-set method ends
on an exact active set, so complementarity holds to round-off (an interior-point or ADMM solver
would give it only to a tolerance), and small dense problems like these take microseconds.
Why DAQP: MIT licence, numpy wheels on PyPI, no other dependencies, dense small problems are its
design point; quadprog is GPL, OSQP/Clarabel are first-order/interior-point (complementarity to a
tolerance), qpsolvers is only a front end.  Solvers are plain callables ``solver(K, c, lower,
upper, A=None, a_upper=None) -> lam`` so another can be swapped in.
"""
from __future__ import annotations

import numpy as np

from ..errors import ModaldefError

_BIG = 1e30


def _daqp():
    try:
        import daqp
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise ModaldefError("constraint contact needs the 'daqp' package (pip install daqp)") from exc
    return daqp


def daqp_solver(K, c, lower, upper, A=None, a_upper=None, polish=None) -> np.ndarray:
    """min 1/2 x^T K x + c^T x  s.t. lower <= x <= upper (and A x <= a_upper); x (n,).

    polish (n, n): a matrix K0 (K less a regularization) to polish the solution with on the
    active set the solver ends on (:func:`polish`)."""
    daqp = _daqp()
    n = len(c)
    if n == 0:
        return np.zeros(0)
    scale = max(float(np.max(np.abs(np.diag(K)))), 1e-300)
    H = np.ascontiguousarray(0.5 * (K + K.T) / scale + 1e-11 * np.eye(n))
    f = np.ascontiguousarray(c / scale, dtype=float)
    lo = np.where(np.isfinite(lower), lower, -_BIG).astype(float)
    up = np.where(np.isfinite(upper), upper, _BIG).astype(float)
    if A is None or len(A) == 0:
        Am = np.zeros((0, n))
        bu, bl = up, lo
    else:
        Am = np.ascontiguousarray(A, dtype=float)
        bu = np.concatenate([up, np.asarray(a_upper, float)])
        bl = np.concatenate([lo, np.full(len(Am), -_BIG)])
    x, _, flag, info = daqp.solve(H, f, Am, np.ascontiguousarray(bu), np.ascontiguousarray(bl))
    if flag < 1:
        # retry with a proximal regularisation (rank-deficient K with many contacts)
        x, _, flag, info = daqp.solve(H + 1e-8 * np.eye(n), f, Am, np.ascontiguousarray(bu),
                                      np.ascontiguousarray(bl), eps_prox=1e-6)
        if flag < 1:
            return _fallback(K, c, lower, upper, A)
    x = np.clip(np.asarray(x, float), lower, upper)
    if polish is not None:
        lam = np.asarray(info["lam"], float)
        x = _polish(polish, c, x, lower, upper, A, a_upper, lam[:n] != 0, lam[n:] != 0)
    return x


def _polish(K, c, x, lower, upper, A, a_upper, at_bound, active):
    """x moved to the exact minimizer of 1/2 x^T K x + c^T x on the active set the solver ended on
    (the variables at bounds kept, the active rows of A x <= a_upper held as equalities): one
    minimum-norm least-squares KKT solve in double precision.  An active-set solver's answer is
    exact only to its tolerances, and a regularized K leaves its own residual eps x; for resting
    contact both are a slow creep (the held points drift by the residual every step).  Kept only
    when it stays feasible."""
    free = ~at_bound & (x > lower) & (x < upper) if np.any(np.isfinite(lower) | np.isfinite(upper)) else ~at_bound
    F = np.nonzero(free)[0]
    if not len(F):
        return x
    K = 0.5 * (K + K.T)
    r = K @ x + c
    G = np.nonzero(active)[0] if A is not None and len(A) else np.zeros(0, np.int64)
    nf, ng = len(F), len(G)
    M = np.zeros((nf + ng, nf + ng))
    M[:nf, :nf] = K[np.ix_(F, F)]
    rhs = np.zeros(nf + ng)
    rhs[:nf] = -r[F]
    if ng:
        AG = A[np.ix_(G, F)]
        M[:nf, nf:] = AG.T
        M[nf:, :nf] = AG
        rhs[nf:] = a_upper[G] - A[G] @ x
    # (directions 1e-9 times softer than the stiffest are left alone: the residual there is
    # round-off, and inverting it would throw the solution about)
    d = np.linalg.lstsq(M, rhs, rcond=1e-9)[0][:nf]
    y = x.copy()
    y[F] += d
    tol_x = 1e-12 * (float(np.max(np.abs(x))) + 1e-300)
    if np.any(y[F] < lower[F] - tol_x) or np.any(y[F] > upper[F] + tol_x):
        return x
    y = np.clip(y, lower, upper)
    if A is not None and len(A):
        slack = a_upper - A @ y
        size = np.abs(a_upper) + np.abs(A) @ np.abs(y)
        tol = 1e-9 * (size + float(np.max(size, initial=0.0)))
        if np.any(slack < -tol):
            return x
    return y


def _fallback(K, c, lower, upper, A):
    """When DAQP gives up (cycling on a badly scaled, rank-deficient K): the bound-constrained QP as
    a bounded least-squares problem, min |L^T x + L^-1 c|^2 with K + eps I = L L^T (scipy's
    lsq_linear); with extra constraints (friction polygons), no force."""
    if A is not None and len(A):
        return np.zeros(len(c))
    from scipy.optimize import lsq_linear

    n = len(c)
    Ks = 0.5 * (K + K.T) + 1e-10 * max(float(np.max(np.abs(np.diag(K)))), 1e-300) * np.eye(n)
    L = np.linalg.cholesky(Ks)
    rhs = -np.linalg.solve(L, c)
    res = lsq_linear(L.T, rhs, bounds=(lower, upper), method="bvls")
    return np.clip(res.x, lower, upper)


SOLVERS = {"daqp": daqp_solver}


def get_solver(name: str):
    """The QP/LCP solver callable for `name`."""
    try:
        return SOLVERS[name]
    except KeyError:
        raise ModaldefError(f"unknown contact solver {name!r}; choose one of {', '.join(SOLVERS)}") from None
