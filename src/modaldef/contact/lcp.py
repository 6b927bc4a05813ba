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


def daqp_solver(K, c, lower, upper, A=None, a_upper=None) -> np.ndarray:
    """min 1/2 x^T K x + c^T x  s.t. lower <= x <= upper (and A x <= a_upper); x (n,)."""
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
    x, _, flag, _ = daqp.solve(H, f, Am, np.ascontiguousarray(bu), np.ascontiguousarray(bl))
    if flag < 1:
        # retry with a proximal regularisation (rank-deficient K with many contacts)
        x, _, flag, _ = daqp.solve(H + 1e-8 * np.eye(n), f, Am, np.ascontiguousarray(bu),
                                   np.ascontiguousarray(bl), eps_prox=1e-6)
        if flag < 1:
            return _fallback(K, c, lower, upper, A)
    return np.clip(np.asarray(x, float), lower, upper)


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
