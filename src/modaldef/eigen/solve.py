"""Generalized symmetric eigensolver K w = lambda M w for the lowest elastic modes.

Strategy (plain callables): shift-invert with one sparse Cholesky of K - sigma M (sigma < 0, so
the matrix is positive definite even for free bodies) and a block Lanczos method that applies
the inverse to many vectors per back-solve (:mod:`modaldef.eigen.lanczos`).  The rigid-body
subspace of a free body, given by the caller, is kept out of the Krylov basis, so only elastic
modes appear.  When a large share of all the modes is wanted (all of them included: with every
mode, modal analysis is the linear system exactly), a dense generalized eigensolve (LAPACK, on
the M-orthogonal complement of the rigid modes) replaces the Lanczos run, whose Krylov basis
would grow to the whole space (many times slower).  :func:`check_n_modes` is the one check of a
mode count.  :func:`solve_modes_arpack` is the slower single-vector reference
(scipy ``eigsh``).
"""
from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from threadpoolctl import threadpool_limits

from ..errors import ModaldefWarning, OptionError
from .lanczos import CLUSTER_RTOL, block_lanczos, relative_residuals

# Thread pools: CHOLMOD's BLAS (system OpenBLAS) uses both cores for the factor and the
# back-solves; the BLAS bundled with numpy/scipy is kept to one thread, because its idle
# threads spin and slow the CHOLMOD calls that follow (measured on 2 cores: two numpy threads
# made the block back-solves ~25% slower and the orthogonalization no faster).  CHOLMOD's 8-column
# back-solve does use the second BLAS thread: 0.206 -> 0.167 s on a quiet machine (but 1 thread is
# faster when other work shares the cores).  The second core also serves half of the Lanczos
# products, through a worker thread (lanczos.THREADS).
THREAD_LIMITS = {"libscipy_openblas": 1, "libopenblas": 2}

# Block size of the Lanczos method (vectors per back-solve), chosen by measurement on a 200k-tet
# box with 40 modes: a block back-solve costs ~0.2 s + ~0.01 s per vector there, but the Krylov
# basis needed grows with the block (b=8: 248 vectors, 12: 312, 16: 368; b=1 ~120) and so does the
# full reorthogonalization (~2 n N^2 flops); 8 to 12 is the flat optimum.
DEFAULT_BLOCK = 8

# sigma is moved (one more factorization, at most MAX_REFACTOR times) when it turns out more
# than SIGMA_FAR times the lowest eigenvalue below it: the low modes would then be crowded
# together in the shift-inverted spectrum (slow) and lose digits in lambda = sigma + 1/theta.
SIGMA_FAR = 10.0
# ... and then put at this fraction of the lowest eigenvalue, below it.
SIGMA_FRACTION = 0.1
MAX_REFACTOR = 2

# Fill-reducing ordering of the sparse Cholesky.  CHOLMOD's own nested dissection (METIS bisection,
# constrained minimum degree on the leaves) measured on the 200k-tet box (104,544 DOFs): nnz(L)
# 88.4 M, factor 3.95 s, 8-column back-solve 0.164 s; its default (AMD, then METIS when the fill is
# large) 87.1 M, 4.14 s, 0.208 s; AMD alone 153 M, 9.8 s, 0.276 s.  The back-solves dominate the
# Lanczos time, so nested dissection is the default.
ORDERING = "nesdis"
ORDERINGS = ("nesdis", "metis", "amd", "colamd", "natural", "default", "best")

# Dense path (method 'auto'): a request for at least DENSE_FRACTION of the available elastic modes
# is served by one dense generalized eigensolve (LAPACK dsygvd) instead of the Lanczos run, whose
# Krylov basis then nears the size of the space.  Measured on 2 shared cores, clamped box meshes,
# all modes dense vs the Lanczos run for some: 288 DOFs 0.04 s vs 0.16 s for 72 modes; 1,080 DOFs
# 0.54 s vs 0.29 s for 108 modes, 2.6 s for 270, 11.6 s for 540; 3,888 DOFs ~24 s vs 10 s for 388.
DENSE_FRACTION = 0.25
# ... on at most this many DOFs: two dense n x n matrices and the dsygvd workspace, ~5 n^2 doubles
# (9 GB here), and some minutes (all modes, one BLAS thread: 1,080 DOFs 0.54 s, 2,688 DOFs 6.3 s,
# cubic growth).  Larger meshes keep the Lanczos run; a request for all their modes is refused.
DENSE_MAX_DOFS = 15_000
METHODS = ("auto", "lanczos", "dense")


@dataclass
class EigenResult:
    """eigenvalues (k,) ascending [(rad/s)^2]; vectors (n, k) M-orthonormal; residuals (k,)
    relative, ||K w - lambda M w|| / (||K w|| + |lambda| ||M w||)."""

    eigenvalues: np.ndarray
    vectors: np.ndarray
    residuals: np.ndarray
    info: dict = field(default_factory=dict)


class _NotPositiveDefinite(Exception):
    pass


def _superlu(A: sp.csc_matrix):
    # Symmetric mode with diagonal pivots: the LDU of an SPD matrix, with less fill than the
    # default; all-positive pivots without row swaps prove A positive definite (inertia).
    lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                   options={"SymmetricMode": True})
    if not (np.array_equal(lu.perm_r, lu.perm_c) and np.all(lu.U.diagonal() > 0)):
        raise _NotPositiveDefinite
    return lu.solve


def factorize(A: sp.spmatrix, backend: str = "auto", ordering: str = ORDERING):
    """Return (solve, backend_name): solve(B) = A^-1 B for SPD A (n, n), B (n,) or (n, b).

    backend: 'cholmod' (supernodal, scikit-sparse), 'superlu' (scipy, slower) or 'auto'
    (CHOLMOD if installed, else SuperLU with a warning).  ordering: CHOLMOD's fill-reducing
    ordering ('nesdis', 'metis', 'amd', 'default', ...; CHOLMOD's default is used if the
    library was built without METIS).  Raises OptionError if A is not positive definite.
    """
    A = sp.csc_matrix(A, dtype=np.float64)
    if backend not in ("auto", "cholmod", "superlu"):
        raise OptionError(f"unknown factorization backend {backend!r}; use 'auto', 'cholmod' or 'superlu'")
    if ordering not in ORDERINGS:
        raise OptionError(f"unknown ordering {ordering!r}; use one of {', '.join(ORDERINGS)}")
    cholesky = None
    if backend in ("auto", "cholmod"):
        try:
            from sksparse.cholmod import CholmodError, CholmodNotPositiveDefiniteError, cholesky
        except ImportError:
            if backend == "cholmod":
                raise OptionError("backend 'cholmod' needs scikit-sparse: pip install 'scikit-sparse<0.5' "
                                  "(it builds against libsuitesparse-dev)") from None
            warnings.warn("scikit-sparse (CHOLMOD) is not installed: falling back to SuperLU, which is "
                          "much slower and uses more memory; pip install 'scikit-sparse<0.5'",
                          ModaldefWarning, stacklevel=3)
    try:
        if cholesky is None:
            return _superlu(A), "superlu"
        try:
            try:
                f = cholesky(A, mode="supernodal", ordering_method=ordering)
            except CholmodNotPositiveDefiniteError:
                raise
            except CholmodError:
                if ordering == "default":
                    raise
                # CHOLMOD built without METIS (no nested dissection): its default ordering.
                f = cholesky(A, mode="supernodal")
        except CholmodNotPositiveDefiniteError:
            raise _NotPositiveDefinite from None
        return f, "cholmod"
    except _NotPositiveDefinite:
        raise OptionError("K - sigma M is not positive definite: sigma must lie below the lowest "
                          "eigenvalue (and below 0 for a free body); leave sigma=None to choose it") from None


def residuals(K, M, lam: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Relative residuals ||K w - lam M w|| / (||K w|| + |lam| ||M w||) per column."""
    return relative_residuals(K @ W, M @ W, lam)


def estimate_shift(K: sp.spmatrix, M: sp.spmatrix) -> float:
    """A negative shift, cheap first guess for sigma (no solve): -1e-4 x the median ratio
    diag(K) / diag(M), of the order of the lowest eigenvalue of a compact body's usual meshes.

    Only a guess: :func:`solve_modes` moves sigma closer if the eigenvalues turn out far above it.
    """
    d = K.diagonal() / np.maximum(M.diagonal(), 1e-300)
    d = d[d > 0]
    return -1e-4 * float(np.median(d)) if d.size else -1.0


def check_n_modes(n_modes, n_dofs: int, n_rigid: int = 0) -> int:
    """The one check of a requested mode count; returns the maximum, n_dofs - n_rigid.

    n_dofs: the DOFs of the system solved (the free ones, fixed DOFs removed); n_rigid: the
    rigid-body motions among them (6 per component of a free body), which are not elastic modes.
    Every elastic mode may be asked for (a dense solve serves them); more is refused with a
    message that names the maximum.
    """
    if isinstance(n_modes, bool) or not isinstance(n_modes, (int, np.integer)):
        raise OptionError(f"n_modes must be an integer, got {n_modes!r}")
    if n_modes < 1:
        raise OptionError(f"n_modes must be at least 1, got {n_modes}")
    avail = max(int(n_dofs) - int(n_rigid), 0)
    if n_modes > avail:
        if n_rigid:
            have = (f"the free body has only {avail} elastic DOFs ({n_dofs} DOFs less {n_rigid} "
                    "rigid-body motions)")
        else:
            have = f"the mesh has only {avail} free DOFs"
        raise OptionError(f"asked for {n_modes} modes but {have}: ask for at most {avail} modes "
                          "or use a finer mesh")
    return avail


def _dense_bytes(n: int) -> float:
    """Memory of a dense solve on n DOFs: K, M and the dsygvd workspace, ~5 n^2 doubles."""
    return 40.0 * n * n


def _choose_method(method: str, n_modes: int, n: int, r: int) -> str:
    """'dense' or 'lanczos' for a checked request of n_modes of the n - r elastic modes."""
    if method not in METHODS:
        raise OptionError(f"unknown eigensolver method {method!r}; use one of {', '.join(METHODS)}")
    avail = n - r
    if method != "auto":
        return method
    if n <= DENSE_MAX_DOFS and n_modes >= DENSE_FRACTION * avail:
        return "dense"
    if n_modes >= avail:
        raise OptionError(f"asked for all {avail} modes of a mesh with {n} DOFs: that needs a dense eigensolve, "
                          f"done on at most {DENSE_MAX_DOFS} DOFs (this one would need "
                          f"~{_dense_bytes(n) / 1e9:.0f} GB); ask for fewer modes or use a coarser mesh")
    return "lanczos"


def _apply_q(qr: np.ndarray, tau: np.ndarray, C: np.ndarray, side: str, trans: str) -> np.ndarray:
    """Q C, Q^T C, C Q or C Q^T (side 'L'/'R', trans 'N'/'T') for the Householder Q of
    scipy.linalg.qr(mode='raw'), without forming Q: O(r n m) for r reflectors."""
    C = np.asfortranarray(C)
    lwork = int(sla.lapack.dormqr(side, trans, qr, tau, C, -1)[1][0])
    out, _, info = sla.lapack.dormqr(side, trans, qr, tau, C, max(lwork, 1), overwrite_c=1)
    if info != 0:
        raise RuntimeError(f"LAPACK dormqr failed (info={info})")
    return out


def _solve_dense(K: sp.csr_matrix, M: sp.csr_matrix, n_modes: int, R: np.ndarray | None):
    """Lowest n_modes eigenpairs of K w = lambda M w by one dense solve (dsygvd), rigid modes out.

    With a rigid basis R (n, r), the problem is restricted to the M-orthogonal complement of R,
    {x : R^T M x = 0}, spanned by the last n - r columns Q2 of the Householder Q of M R:
    (Q2^T K Q2) y = lambda (Q2^T M Q2) y, both positive definite, and w = Q2 y.  The vectors are
    then M-orthonormal and M-orthogonal to R by construction.  Returns (all n - r eigenvalues
    ascending, W (n, n_modes), driver)."""
    n = K.shape[0]
    r = 0 if R is None else R.shape[1]
    Kd = K.toarray(order="F")
    Md = M.toarray(order="F")
    if r:
        (qr, tau), _ = sla.qr(np.asfortranarray(M @ R), mode="raw")
        qr = np.asfortranarray(qr)
        parts = []
        for A in (Kd, Md):
            A = _apply_q(qr, tau, A, "L", "T")        # Q^T A
            A = _apply_q(qr, tau, A, "R", "N")        # Q^T A Q
            parts.append(np.asfortranarray(A[r:, r:]))
            del A
        del Kd, Md
        Kd, Md = parts
    lam, Y = sla.eigh(Kd, Md, overwrite_a=True, overwrite_b=True, check_finite=False, driver="gvd")
    del Kd, Md
    Y = Y[:, :n_modes]
    if r:
        C = np.zeros((n, n_modes), order="F")
        C[r:] = Y
        W = _apply_q(qr, tau, C, "L", "N")
    else:
        W = Y
    return lam, np.ascontiguousarray(W), "gvd"


def _validate(K, M, n_modes, rigid_basis):
    """Shapes and counts; returns (K, M) as CSR float64 and the M-orthonormal rigid basis or None."""
    if not (sp.issparse(K) and sp.issparse(M)):
        raise OptionError(f"K and M must be scipy sparse matrices, got {type(K).__name__} and {type(M).__name__}")
    n = K.shape[0]
    if K.shape != (n, n) or M.shape != (n, n):
        raise OptionError(f"K and M must be square and of the same shape, got {K.shape} and {M.shape}")
    K = sp.csr_matrix(K, dtype=np.float64)
    M = sp.csr_matrix(M, dtype=np.float64)
    R = None
    if rigid_basis is not None and np.asarray(rigid_basis).size:
        R = np.asarray(rigid_basis, dtype=np.float64)
        if R.ndim != 2 or R.shape[0] != n:
            raise OptionError(f"rigid_basis must be (n_dofs, n_rigid) = ({n}, r), got {R.shape}")
        # Re-orthonormalize in M (cheap, r columns): only its span matters.
        MR = M @ R
        G = (R.T @ MR + (R.T @ MR).T) / 2
        ev = np.linalg.eigvalsh(G)
        if ev[0] <= 1e-10 * ev[-1]:
            raise OptionError(f"rigid_basis columns are linearly dependent (M-Gram eigenvalues {ev[0]:.3g} .. {ev[-1]:.3g})")
        L = np.linalg.cholesky(G)
        R = np.asfortranarray(sla.solve_triangular(L, R.T, lower=True).T)
    check_n_modes(n_modes, n, 0 if R is None else R.shape[1])
    return K, M, R


def solve_modes(K: sp.spmatrix, M: sp.spmatrix, n_modes: int, *, rigid_basis: np.ndarray | None = None,
                sigma: float | None = None, tol: float = 1e-10, block_size: int | None = None,
                max_basis: int | None = None, backend: str = "auto", method: str = "auto",
                progress: Callable[[float, str], None] | None = None, seed: int = 0) -> EigenResult:
    """Lowest `n_modes` elastic eigenpairs of K w = lambda M w (K, M: (n, n) sparse SPD/PSD).

    n_modes: 1 .. n - r, all the elastic modes included (r: the columns of rigid_basis).
    method: 'lanczos' (block shift-invert Lanczos; for nearly all modes its Krylov basis grows
    to the whole space, and it is then many times slower than the dense solve), 'dense' (one
    dense generalized eigensolve: n x n dense matrices) or 'auto': dense when n_modes is at
    least DENSE_FRACTION of the n - r available and n <= DENSE_MAX_DOFS (all modes of a larger
    mesh are refused), else Lanczos.  The dense path ignores sigma, tol, block_size, max_basis
    and backend; its info holds method, backend ('lapack'), driver, solve_s, converged,
    cluster_split and the largest residual.

    rigid_basis: (n, r) M-orthonormal basis of the null space of K (free bodies); the returned
    modes are M-orthogonal to it and none of them is rigid.  sigma: shift (below the lowest
    eigenvalue, and < 0 for a free body); None chooses it.  tol: the relative residual every
    returned pair reaches (or 10x its round-off level, if larger: a slender beam's first modes
    sit far below the top of the spectrum).  block_size: vectors per back-solve (default
    DEFAULT_BLOCK).  max_basis: Krylov basis size before a thick restart (memory: 2 x n x
    max_basis doubles; default max(2.5 n_modes, n_modes + 20 block_size), at most ~1 GB).  backend:
    'auto', 'cholmod' or 'superlu'.  progress(fraction, message) is called now and then.
    seed: of the random start block (results are reproducible).

    Returns eigenvalues (n_modes,) ascending, vectors (n, n_modes) with V^T M V = I, residuals
    (n_modes,).  Repeated eigenvalues come out as an M-orthonormal basis of the eigenspace: the
    cluster of the last wanted eigenvalue is converged whole (info['n_cluster'] counts it; if it
    extends past n_modes, info['cluster_split'] is True and only n_modes columns are returned).
    info: method ('lanczos'), backend, sigma (the shift used), factor_s, solve_s (all but
    factoring), n_backsolves (vectors), n_blocks = iterations (multi-column back-solves),
    block_size, basis_size,
    n_restarts, n_factorizations (> 1 when sigma was moved), converged, roundoff_limited (some
    residual could not reach tol; it is then within 10x of its round-off level, given in
    residual_floors, which are 0 where not needed), and the Lanczos time split (backsolve_s,
    orthogonalize_s, check_s).
    """
    t_start = time.perf_counter()
    K, M, R = _validate(K, M, n_modes, rigid_basis)
    r_rigid = 0 if R is None else R.shape[1]
    if _choose_method(method, n_modes, K.shape[0], r_rigid) == "dense":
        if progress is not None:
            progress(0.0, f"dense eigensolve, {K.shape[0] - r_rigid} DOFs")
        # One BLAS thread, as for the Lanczos products: 1,080 DOFs, all modes, 0.45-0.53 s on one
        # thread; two took 0.34 s on a quiet 2-core machine but 2.6 s while other work shared it.
        with threadpool_limits(limits=THREAD_LIMITS):
            lam_all, W, driver = _solve_dense(K, M, n_modes, R)
        lam = lam_all[:n_modes]
        res_d = residuals(K, M, lam, W)
        # Whether the last wanted eigenvalue's cluster of repeated ones extends past n_modes.
        split = n_modes < len(lam_all) and lam_all[n_modes] - lam[-1] <= CLUSTER_RTOL * abs(lam_all[n_modes])
        info = {"method": "dense", "backend": "lapack", "driver": driver, "n_dofs": int(K.shape[0]),
                "n_rigid": int(r_rigid), "converged": True, "cluster_split": bool(split),
                "max_residual": float(res_d.max()), "solve_s": time.perf_counter() - t_start}
        if progress is not None:
            progress(1.0, f"{n_modes} modes in {info['solve_s']:.1f} s (dense)")
        return EigenResult(lam, W, res_d, info)
    b = int(block_size or DEFAULT_BLOCK)
    if b < 1:
        raise OptionError(f"block_size must be at least 1, got {block_size}")
    if tol <= 0:
        raise OptionError(f"tol must be positive, got {tol}")
    auto_sigma = sigma is None
    sigma = float(estimate_shift(K, M) if auto_sigma else sigma)

    shown = [0.0]

    def report(frac: float, msg: str) -> None:
        # Never backwards, even when a refactorization starts the Lanczos run over.
        if progress is not None:
            shown[0] = max(shown[0], float(frac))
            progress(shown[0], msg)

    with threadpool_limits(limits=THREAD_LIMITS):
        factor_s = 0.0
        n_fact = 0
        start = None
        totals = {"n_blocks": 0, "n_backsolves": 0}
        while True:
            t = time.perf_counter()
            for attempt in range(6):
                try:
                    solve, used = factorize(K - sigma * M, backend)
                    break
                except OptionError:
                    # An automatic sigma too close to 0 for a free body (round-off makes
                    # K - sigma M indefinite): move it away; a user's sigma is refused.
                    if not auto_sigma or attempt == 5:
                        raise
                    sigma *= 1e3
            factor_s += time.perf_counter() - t
            n_fact += 1
            report(0.15, f"factorized K - sigma M ({used}, {factor_s:.1f} s)")
            new_sigma: list[float] = []

            def far(lam_ritz: np.ndarray, sigma=sigma, n_fact=n_fact, new_sigma=new_sigma) -> bool:
                # Ritz values are upper bounds of the eigenvalues: if even the lowest sits far
                # above |sigma|, move sigma (unless near-zero eigenvalues say this is a free body
                # without a rigid basis, where sigma must stay clear of 0).
                lo, hi = float(lam_ritz[0]), float(lam_ritz[-1])
                if n_fact <= MAX_REFACTOR and -sigma > SIGMA_FAR * lo and lo > 1e-6 * hi:
                    new_sigma.append(-SIGMA_FRACTION * lo)
                    return True
                return False

            res = block_lanczos(solve, K, M, sigma, n_modes, rigid=R, block_size=b, max_basis=max_basis,
                                tol=tol, rng=np.random.default_rng(seed), start=start,
                                progress=lambda f, msg: report(0.15 + 0.84 * f, msg), give_up=far)
            for key in totals:
                totals[key] += res.info[key]
            if not res.info["gave_up"]:
                break
            if not auto_sigma:
                warnings.warn(f"sigma={sigma:.4g} is far below the lowest eigenvalue (~{res.eigenvalues[0]:.4g} "
                              f"or less): moved to {new_sigma[0]:.4g} for speed and accuracy",
                              ModaldefWarning, stacklevel=2)
            # Refactor, starting from the Ritz vectors found so far.
            sigma = new_sigma[0]
            start = res.vectors
            del solve

    lam, V, r = res.eigenvalues[:n_modes], res.vectors[:, :n_modes], res.residuals[:n_modes]
    info = dict(res.info)
    info.pop("gave_up", None)
    info.update(totals, method="lanczos", iterations=totals["n_blocks"], backend=used, sigma=sigma, factor_s=factor_s,
                n_factorizations=n_fact,
                residual_floors=res.floors[:n_modes],
                solve_s=time.perf_counter() - t_start - factor_s,
                cluster_split=bool(info["n_cluster"] > n_modes))
    if not info["converged"]:
        warnings.warn(f"eigensolver stopped before convergence: largest residual {r.max():.2e} > tol {tol:.1e} "
                      f"(round-off level {res.floors[:n_modes].max():.1e})", ModaldefWarning, stacklevel=2)
    report(1.0, f"{n_modes} modes in {time.perf_counter() - t_start:.1f} s")
    return EigenResult(lam, np.ascontiguousarray(V), r, info)


def solve_modes_arpack(K: sp.spmatrix, M: sp.spmatrix, n_modes: int, *, rigid_basis: np.ndarray | None = None,
                       sigma: float | None = None, tol: float = 1e-12, backend: str = "auto") -> EigenResult:
    """Reference strategy: scipy ``eigsh`` shift-invert (one back-solve per Lanczos vector).

    Same contract as :func:`solve_modes`, several times slower; kept for comparisons.
    """
    t_start = time.perf_counter()
    K, M, R = _validate(K, M, n_modes, rigid_basis)
    n = K.shape[0]
    avail = n - (0 if R is None else R.shape[1])
    if n_modes >= avail:
        raise OptionError(f"the ARPACK reference returns at most {avail - 1} of the {avail} modes; "
                          "use solve_modes for all of them")
    if sigma is None:
        sigma = estimate_shift(K, M)
    with threadpool_limits(limits=THREAD_LIMITS):
        t = time.perf_counter()
        solve, backend = factorize(K - sigma * M, backend)
        factor_s = time.perf_counter() - t
        MR = M @ R if R is not None else None
        n_solves = [0]

        def opinv(b):
            # Projecting onto the M-complement of the rigid modes keeps the operator M-self-adjoint
            # and sends rigid directions to eigenvalue 0 of the operator, so they never appear.
            n_solves[0] += 1
            y = np.asarray(solve(np.asarray(b).ravel())).ravel()
            if R is not None:
                y = y - R @ (MR.T @ y)
            return y

        op = spla.LinearOperator((n, n), matvec=opinv, dtype=np.float64)
        ncv = min(n - 1, max(2 * n_modes + 1, n_modes + 20))
        lam, V = spla.eigsh(K, k=n_modes, M=M, sigma=sigma, which="LM", OPinv=op, tol=tol, ncv=ncv)
        # M-orthonormalize exactly, then Rayleigh-Ritz in the subspace.
        G = V.T @ (M @ V)
        L = np.linalg.cholesky((G + G.T) / 2)
        V = np.linalg.solve(L, V.T).T
        H = V.T @ (K @ V)
        lam, Q = np.linalg.eigh((H + H.T) / 2)
        V = V @ Q
    info = {"backend": backend, "sigma": sigma, "factor_s": factor_s, "n_backsolves": n_solves[0],
            "solve_s": time.perf_counter() - t_start - factor_s}
    return EigenResult(lam, V, residuals(K, M, lam, V), info)
