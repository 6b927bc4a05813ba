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


def daqp_solver(K, c, lower, upper, A=None, a_upper=None, polish=None, active: bool = False):
    """min 1/2 x^T K x + c^T x  s.t. lower <= x <= upper (and A x <= a_upper); x (n,).

    polish (n, n): a matrix K0 (K less a regularization) to polish the solution with on the
    active set the solver ends on (:func:`polish`).  active: return (x, the active set) instead,
    the active set (variables at a bound (n,), rows of A held (n_A,)) for a later `polish`."""
    n = len(c)
    if n == 0:
        return (np.zeros(0), (np.zeros(0, bool), np.zeros(0, bool))) if active else np.zeros(0)
    solve = _DAQP[0] if _DAQP else _daqp_solve()
    K = np.asarray(K, float)
    d = K.diagonal()
    scale = max(float(d.max()), -float(d.min()), 1e-300)
    H = K + K.T
    H *= 0.5 / scale
    H.ravel()[::n + 1] += 1e-11                  # (a view: H is a fresh contiguous array)
    f = np.asarray(c, float) * (1.0 / scale)
    lo = np.maximum(lower, -_BIG)
    up = np.minimum(upper, _BIG)
    if A is None or len(A) == 0:
        Am = _NO_ROWS.get(n)
        if Am is None:
            Am = _NO_ROWS.setdefault(n, np.zeros((0, n)))
        bu, bl = up, lo
    else:
        Am = np.ascontiguousarray(A, dtype=float)
        bu = np.concatenate([up, np.asarray(a_upper, float)])
        bl = np.concatenate([lo, np.full(len(Am), -_BIG)])
    x, _, flag, info = solve(H, f, Am, bu, bl)
    if flag < 1:
        # retry with a proximal regularisation (rank-deficient K with many contacts)
        H.ravel()[::n + 1] += 1e-8
        x, _, flag, info = solve(H, f, Am, bu, bl, eps_prox=1e-6)
        if flag < 1:
            x = _fallback(K, c, lower, upper, A)
            return (x, None) if active else x
    x = np.minimum(np.maximum(np.asarray(x, float), lower), upper)
    lam = np.asarray(info["lam"], float)
    act = (lam[:n] != 0, lam[n:] != 0)
    if polish is not None:
        x = _polish(polish, c, x, lower, upper, A, a_upper, *act)
    return (x, act) if active else x


def polish(K, c, x, lower, upper, A=None, a_upper=None, act=None) -> np.ndarray:
    """x polished with K on the active set `act` a solver returned (see :func:`_polish`); x as it
    is when there is none (the solver's fallback)."""
    if act is None:
        return x
    return _polish(K, c, x, lower, upper, A, a_upper, *act)


_DAQP: list = []
_NO_ROWS: dict = {}


def _daqp_solve():
    _DAQP.append(_daqp().solve)
    return _DAQP[0]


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
    M[:nf, :nf] = K.take(F, 0).take(F, 1)
    rhs = np.zeros(nf + ng)
    rhs[:nf] = -r[F]
    if ng:
        AG = A.take(G, 0).take(F, 1)
        M[:nf, nf:] = AG.T
        M[nf:, :nf] = AG
        rhs[nf:] = a_upper[G] - A[G] @ x
    # (directions 1e-9 times softer than the stiffest are left alone: the residual there is
    # round-off, and inverting it would throw the solution about)
    d = lstsq_min_norm(M, rhs, 1e-9)[:nf]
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


def lstsq_min_norm(M, rhs, rcond: float) -> np.ndarray:
    """Minimum-norm least-squares solution of M x = rhs (M (m, n), rhs (m,); rank by
    column-pivoted QR: LAPACK gelsy, the fastest for these small dense systems), directions below
    rcond of the largest left out.  LAPACK is called directly: scipy.linalg.lstsq's checks and
    copies cost more than the solve at these sizes."""
    M = np.asarray(M, float)
    m, n = M.shape
    gelsy, lwork = _gelsy(m, n, rcond)
    b = np.zeros((max(m, n), 1))
    b[:m, 0] = rhs
    _, x, _, _, info = gelsy(M, b, np.zeros((n, 1), np.int32), rcond, lwork, False, False)
    if info < 0:                                      # pragma: no cover - a LAPACK usage error
        raise ValueError(f"illegal value in argument {-info} of LAPACK gelsy")
    return x[:n, 0]


_GELSY: dict = {}


def _gelsy(m: int, n: int, rcond: float):
    """(LAPACK dgelsy, its optimal work size) for an (m, n) system, kept by shape."""
    got = _GELSY.get((m, n, rcond))
    if got is None:
        from scipy.linalg import lapack

        gelsy, query = lapack.get_lapack_funcs(("gelsy", "gelsy_lwork"), dtype=np.float64)
        work, info = query(m, n, 1, rcond)
        if len(_GELSY) > 512:
            _GELSY.clear()
        got = _GELSY[(m, n, rcond)] = (gelsy, max(int(work), 1))
    return got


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
