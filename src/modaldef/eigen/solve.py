"""Generalized symmetric eigensolver K w = lambda M w for the lowest elastic modes.

Strategy (a plain callable, selected by name): shift-invert with a sparse Cholesky of
K - sigma M (sigma < 0, so the matrix is positive definite even for free bodies), with the
rigid-body subspace (if any) projected out of the operator so that only elastic modes appear.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla


@dataclass
class EigenResult:
    """eigenvalues (k,) ascending [(rad/s)^2]; vectors (n, k) M-orthonormal; residuals (k,)
    relative, ||K w - lambda M w|| / (||K w|| + |lambda| ||M w||)."""

    eigenvalues: np.ndarray
    vectors: np.ndarray
    residuals: np.ndarray
    info: dict = field(default_factory=dict)


def factorize(A: sp.spmatrix):
    """Return a callable solving A x = b for SPD A: CHOLMOD (supernodal) if available, else SuperLU."""
    A = sp.csc_matrix(A)
    try:
        from sksparse.cholmod import cholesky
    except ImportError:  # pragma: no cover - the dependency is required, but fail soft
        lu = spla.splu(A)
        return lu.solve, "superlu"
    f = cholesky(A, mode="supernodal")
    return f, "cholmod"


def residuals(K, M, lam: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Relative residuals ||K w - lam M w|| / (||K w|| + |lam| ||M w||) per column."""
    KW = K @ W
    MW = M @ W
    num = np.linalg.norm(KW - MW * lam, axis=0)
    den = np.linalg.norm(KW, axis=0) + np.abs(lam) * np.linalg.norm(MW, axis=0)
    return num / np.where(den > 0, den, 1.0)


def estimate_shift(K: sp.spmatrix, M: sp.spmatrix) -> float:
    """A negative shift well below the lowest elastic eigenvalue, from a cheap scale estimate."""
    d = K.diagonal() / np.maximum(M.diagonal(), 1e-300)
    return -1e-4 * float(np.median(d))


def solve_modes(K: sp.spmatrix, M: sp.spmatrix, n_modes: int, *, rigid_basis: np.ndarray | None = None,
                sigma: float | None = None, tol: float = 1e-12, progress=None) -> EigenResult:
    """Lowest `n_modes` elastic eigenpairs of K w = lambda M w (K, M: (n, n) sparse SPD/PSD).

    rigid_basis: (n, r) M-orthonormal basis of the null space of K (free bodies), projected out.
    """
    n = K.shape[0]
    if sigma is None:
        sigma = estimate_shift(K, M)
    solve, backend = factorize(K - sigma * M)
    R = rigid_basis if rigid_basis is not None and rigid_basis.shape[1] else None
    MR = M @ R if R is not None else None

    def opinv(b):
        # ARPACK's shift-invert mode needs (K - sigma M)^-1 b; projecting the result onto the
        # M-complement of the rigid modes keeps the operator M-self-adjoint and sends rigid
        # directions to eigenvalue 0 of the operator (lambda = inf), so they never appear.
        y = np.asarray(solve(np.asarray(b).ravel())).ravel()
        if R is not None:
            y = y - R @ (MR.T @ y)
        return y

    op = spla.LinearOperator((n, n), matvec=opinv, dtype=np.float64)
    ncv = min(n - 1, max(2 * n_modes + 1, n_modes + 20))
    lam, V = spla.eigsh(K, k=n_modes, M=M, sigma=sigma, which="LM", OPinv=op, tol=tol, ncv=ncv)
    order = np.argsort(lam)
    lam, V = lam[order], V[:, order]
    # M-orthonormalize exactly, then Rayleigh-Ritz in the subspace: clean bases for repeated
    # eigenvalues and eigenvalues accurate to round-off.
    G = V.T @ (M @ V)
    L = np.linalg.cholesky((G + G.T) / 2)
    V = np.linalg.solve(L, V.T).T
    H = V.T @ (K @ V)
    lam, Q = np.linalg.eigh((H + H.T) / 2)
    V = V @ Q
    return EigenResult(lam, V, residuals(K, M, lam, V), {"backend": backend, "sigma": sigma})
