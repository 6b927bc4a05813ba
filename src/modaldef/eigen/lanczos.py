"""Block shift-invert Lanczos for the lowest eigenpairs of K w = lambda M w.

The operator is S = (K - sigma M)^-1 M, self-adjoint in the M inner product, with eigenvalues
theta = 1 / (lambda - sigma): the lowest lambda are the largest theta.  One step applies S to a
whole block of b vectors with a single multi-column back-solve (several times cheaper per vector
than b single solves), M-orthogonalizes the result (three-term recurrence, then one full pass
against the rigid modes and the whole basis) and appends it.  The orthogonalization coefficients
are the columns of T = Q^T M S Q, so Rayleigh-Ritz is a small dense eigenproblem, and the Krylov
relation S Q = Q T + Q_next E gives every Ritz pair's true residual for the price of one sparse
product with the last block.  The basis grows until the wanted pairs converge; a thick restart
(keep the best Ritz vectors, continue from the last block) caps its memory.

Shapes: n DOFs, Q (n, m) M-orthonormal basis, MQ = M Q, T (m, m), rigid R (n, r).
"""
from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.linalg import blas

# A Ritz value belongs to the cluster of the last wanted one if it is this close (relative).
CLUSTER_RTOL = 1e-6
# A residual within this factor of the round-off level of K w counts as converged: a mode
# far below the top of the spectrum (a slender beam's first bending mode) cannot reach tol.
ROUNDOFF_FACTOR = 10.0
# Stop when the worst residual improved less than this factor over this many blocks.
STALL_FACTOR, STALL_BLOCKS = 2.0, 4

# Threads for the memory-bound tall products (the full reorthogonalization, the sparse products
# with M and K, the Ritz vectors): their rows are split in halves, the second half on a worker
# thread (numpy's BLAS and scipy's sparse kernels release the GIL; scipy's f2py BLAS wrappers and
# CHOLMOD's back-solve through scikit-sparse do not, so the back-solve runs alone).  Measured on 2
# shared cores, 200k-tet box, 40 modes: one full pass at basis 200 ~40 ms -> ~29 ms when the other
# core is free; Lanczos orthogonalization 2.12 -> 1.90 s and the whole Lanczos 10.1 -> 8.9 s
# (medians, 3 interleaved rounds, light load), orthogonalization lower in 8 of 8 fresh-process
# pairs under more load.  The gain is capped by CHOLMOD's second BLAS thread, which spins for a
# while after each back-solve on the core the worker wants.  1 turns the split off.
# SPLIT_MIN_ROWS: smaller problems stay on one thread (a hand-off costs ~0.1 ms).
THREADS = 2 if (os.cpu_count() or 1) >= 2 else 1
SPLIT_SPARSE = True
SPLIT_MIN_ROWS = 20_000
# Take the page faults of the basis columns on the worker during each back-solve (see _prefault):
# orthogonalization 2.08-2.15 -> 1.69-2.01 s on the 200k-tet box (3 fresh-process pairs).
PREFAULT = True
_POOL: dict[int, ThreadPoolExecutor] = {}  # by process id: a forked child makes its own


@dataclass
class LanczosResult:
    """Ritz pairs of the lowest eigenvalues, refined by Rayleigh-Ritz with the exact K and M.

    eigenvalues (k,) ascending; vectors (n, k) M-orthonormal; residuals (k,) relative;
    floors (k,) the round-off level of each residual.
    """

    eigenvalues: np.ndarray
    vectors: np.ndarray
    residuals: np.ndarray
    floors: np.ndarray
    info: dict = field(default_factory=dict)


def _sym(A: np.ndarray) -> np.ndarray:
    return (A + A.T) * 0.5


def _mm(A: np.ndarray, B: np.ndarray, trans_a: bool = False) -> np.ndarray:
    """A @ B (or A^T @ B) for tall F-ordered A: BLAS dgemm directly, which streams a tall-skinny
    A about twice as fast as numpy's matmul does here (these products are memory-bound)."""
    return blas.dgemm(1.0, A, B, trans_a=trans_a)


def _project_out(W: np.ndarray, Q: np.ndarray, MQ: np.ndarray) -> np.ndarray:
    """W <- W - Q (MQ^T W) in place (W F-ordered float64); returns the coefficients Q^T M W."""
    C = blas.dgemm(1.0, MQ, W, trans_a=True)
    out = blas.dgemm(-1.0, Q, C, 1.0, W, overwrite_c=True)
    if out is not W:  # not F-contiguous: BLAS worked on a copy
        W[...] = out
    return C


def _worker() -> ThreadPoolExecutor:
    pid = os.getpid()
    if pid not in _POOL:
        _POOL.clear()
        _POOL[pid] = ThreadPoolExecutor(max_workers=1, thread_name_prefix="modaldef-lanczos")
    return _POOL[pid]


def _prefault(arrays: tuple[np.ndarray, ...], cols: slice) -> Future:
    """Write zeros to arrays[i][:, cols] on the worker thread, returning once it has started.

    The first write to fresh memory costs page faults (~1-3 ms per MB here, transparent huge pages
    included), and the back-solve that follows holds the GIL while leaving the second core mostly
    idle (CHOLMOD's 8-column solve gains only ~16% from a second BLAS thread).  The worker takes the
    GIL before the solve starts and releases it inside numpy's fill, so the faults are taken during
    the solve.  The caller waits on the future before it writes the columns.
    """
    started = threading.Event()

    def run() -> None:
        started.set()
        for A in arrays:
            A[:, cols].fill(0.0)

    fut = _worker().submit(run)
    started.wait()
    return fut


def _row_halves(A: sp.csr_matrix, h: int) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """Rows [0, h) and [h, n) of CSR A as two CSR matrices sharing A's data and indices."""
    A = sp.csr_matrix(A)
    cut = int(A.indptr[h])
    out = []
    for rows, part, ptr in ((h, slice(0, cut), A.indptr[:h + 1]), (A.shape[0] - h, slice(cut, None), A.indptr[h:] - cut)):
        B = sp.csr_matrix((A.data[part], A.indices[part], ptr), shape=(rows, A.shape[1]))
        # The constructor copies a view of less than half its array ("pruning"): put the views back.
        B.data, B.indices = A.data[part], A.indices[part].astype(B.indices.dtype, copy=False)
        out.append(B)
    return out[0], out[1]


class _Rows:
    """The tall products of one Lanczos run, split over two threads by row halves (or not)."""

    def __init__(self, n: int, threads: int, mats: dict[str, sp.csr_matrix]):
        self.on = threads > 1 and n >= SPLIT_MIN_ROWS
        self.n, self.h = n, n // 2
        self.rows = (slice(0, self.h), slice(self.h, n))
        self.mats = mats
        self.halves = {k: _row_halves(A, self.h) for k, A in mats.items()} if self.on and SPLIT_SPARSE else {}

    def both(self, fn: Callable[[int, slice], object]) -> tuple:
        """(fn(0, rows0), fn(1, rows1)), the second on the worker thread."""
        fut = _worker().submit(fn, 1, self.rows[1])
        try:
            r0 = fn(0, self.rows[0])
        finally:
            r1 = fut.result()
        return r0, r1

    def project_out(self, W: np.ndarray, Q: np.ndarray, MQ: np.ndarray) -> np.ndarray:
        """_project_out(W, Q, MQ) (W F-ordered, updated in place), rows split over the threads."""
        if not self.on or Q.shape[1] < 2 * W.shape[1]:
            return _project_out(W, Q, MQ)
        # W^T MQ (not MQ^T W): numpy streams the tall operand faster that way round.
        p0, p1 = self.both(lambda i, s: np.matmul(W[s].T, MQ[s]))
        C = np.ascontiguousarray((p0 + p1).T)

        def update(i: int, s: slice) -> None:
            t = np.empty((s.stop - s.start, W.shape[1]), order="F")
            np.matmul(Q[s], C, out=t)
            W[s] -= t

        self.both(update)
        return C

    def mm(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """A @ B for tall A (n, k) and small B (k, j), F-ordered, rows split over the threads."""
        if not self.on:
            return _mm(A, B)
        out = np.empty((self.n, B.shape[1]), order="F")
        self.both(lambda i, s: np.matmul(A[s], B, out=out[s]))
        return out

    def spmm(self, key: str, X: np.ndarray) -> np.ndarray:
        """mats[key] @ X (X (n, j)) as an F-ordered array, rows split over the threads."""
        if key not in self.halves:
            return np.asfortranarray(self.mats[key] @ X)
        Xc = np.ascontiguousarray(X)
        out = np.empty((self.n, Xc.shape[1]), order="F")
        halves = self.halves[key]

        def part(i: int, s: slice) -> None:
            out[s] = halves[i] @ Xc

        self.both(part)
        return out


def relative_residuals(KW: np.ndarray, MW: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """||K w - lam M w|| / (||K w|| + |lam| ||M w||) per column, from the products K W and M W."""
    num = np.linalg.norm(KW - MW * lam, axis=0)
    den = np.linalg.norm(KW, axis=0) + np.abs(lam) * np.linalg.norm(MW, axis=0)
    return num / np.where(den > 0, den, 1.0)


def rayleigh_ritz(K: sp.spmatrix, M: sp.spmatrix, V: np.ndarray, R: np.ndarray | None = None,
                  MR: np.ndarray | None = None, absK: Callable[[], sp.spmatrix] | None = None,
                  tol_floor: float = 0.0, rows: _Rows | None = None, n_floor: int | None = None):
    """Exact Rayleigh-Ritz in span(V) (n, k): eigenvalues ascending, M-orthonormal vectors, residuals.

    V is M-orthogonalized against R first (rigid modes never come back).  Returns
    (lam, V, res, floor), floor (k,) = the residual that round-off alone gives (eps |K| |w|),
    computed with absK() = |K| if given and one of the first n_floor residuals (default: all)
    exceeds tol_floor, else zeros (one sparse product with k columns: skipped when all converged).
    rows: the threads of the products with K and M (a _Rows over {"K": K, "M": M}).
    """
    rows = rows or _Rows(V.shape[0], 1, {"K": K, "M": M})
    V = np.array(V, order="F", copy=True)
    if R is not None:
        _project_out(V, R, MR)
    MV = rows.spmm("M", V)
    # Cholesky-QR in the M inner product (a second pass if V was far from M-orthonormal), then
    # the small symmetric eigenproblem gives the Ritz pairs.
    for _ in range(2):
        G = _sym(_mm(V, MV, True))
        if np.abs(G - np.eye(len(G))).max() < 1e-14:
            break
        L = np.linalg.cholesky(G)
        V = np.asfortranarray(sla.solve_triangular(L, V.T, lower=True).T)
        MV = np.asfortranarray(sla.solve_triangular(L, MV.T, lower=True).T)
    KV = rows.spmm("K", V)
    lam, Z = np.linalg.eigh(_sym(_mm(V, KV, True)))
    V, MV, KV = rows.mm(V, Z), rows.mm(MV, Z), rows.mm(KV, Z)
    res = relative_residuals(KV, MV, lam)
    floor = np.zeros_like(res)
    if absK is not None and res[:n_floor].max() > tol_floor:
        den = np.linalg.norm(KV, axis=0) + np.abs(lam) * np.linalg.norm(MV, axis=0)
        floor = np.finfo(float).eps * np.linalg.norm(absK() @ np.abs(V), axis=0) / np.where(den > 0, den, 1.0)
    return lam, np.asfortranarray(V), res, floor


def block_lanczos(solve: Callable[[np.ndarray], np.ndarray], K: sp.spmatrix, M: sp.spmatrix,
                  sigma: float, n_want: int, *, rigid: np.ndarray | None = None, block_size: int = 8,
                  max_basis: int | None = None, tol: float = 1e-10, max_blocks: int | None = None,
                  rng: np.random.Generator | None = None, start: np.ndarray | None = None,
                  progress: Callable[[float, str], None] | None = None,
                  give_up: Callable[[np.ndarray], bool] | None = None,
                  threads: int | None = None) -> LanczosResult:
    """Lowest `n_want` eigenpairs of K w = lambda M w, M-orthogonal to `rigid`.

    solve(B) returns (K - sigma M)^-1 B for B (n, b) F-ordered.  K, M: (n, n) CSR.  rigid: (n, r)
    M-orthonormal, excluded from the search.  Stops when the true relative residuals of the
    n_want lowest pairs, and of every Ritz pair in the cluster of the last one, are <= tol (or
    within ROUNDOFF_FACTOR of their round-off level), or when they stop improving.
    start: optional (n, s) vectors to put in the first block (e.g. Ritz vectors of a previous run).
    give_up(lam_ritz): called once after a few blocks with the current Ritz values (upper bounds
    of the eigenvalues); if it returns True the run stops early with info['gave_up'] set.
    threads: for the tall products (default THREADS; 1: all on the calling thread).
    """
    t0 = time.perf_counter()
    rng = rng or np.random.default_rng(0)
    n = K.shape[0]
    r = 0 if rigid is None else rigid.shape[1]
    n_space = n - r
    MR = None if rigid is None else np.asfortranarray(M @ rigid)
    rows = _Rows(n, THREADS if threads is None else int(threads), {"K": K, "M": M})
    b = int(max(1, min(block_size, n_space)))
    if max_basis is None:
        # Measured: a basis of 2.5 n_want (at least n_want + 20 b) restarts once or twice without
        # costing blocks (40 modes, b=8: 31 blocks as unrestarted) and keeps the O(n m) work per
        # block down; memory, 2 n max_basis doubles for Q and MQ, stays under ~1 GB.
        max_basis = min(max(int(2.5 * n_want), n_want + 20 * b), max(int(1e9 / (16 * n)), n_want + 4 * b))
    m_max = int(max(max_basis, n_want + 3 * b))
    if n_space <= 1.5 * m_max:
        m_max = n_space  # small problem: the whole space, no restart
    max_blocks = max_blocks or max(200, 50 * (n_want // b + 1))

    Q = np.empty((n, m_max + b), order="F")
    MQ = np.empty((n, m_max + b), order="F")
    T = np.zeros((m_max + b, m_max + b))

    def cholqr(Qn: np.ndarray, MQn: np.ndarray, B: np.ndarray):
        """One Cholesky-QR step in the M inner product; keeps W = Qn B."""
        L = np.linalg.cholesky(_sym(_mm(Qn, MQn, True)))
        Qn = sla.solve_triangular(L, Qn.T, lower=True).T
        MQn = sla.solve_triangular(L, MQn.T, lower=True).T
        return Qn, MQn, L.T @ B

    def orthonormalize(W: np.ndarray, m: int, raw_norm: np.ndarray, n_out: int):
        """M-orthonormal basis of W (n, w), already M-orthogonal to rigid + Q[:, :m].

        Returns (Qn, MQn, B): Qn (n, n_out), B (n_out, w) with W = Qn B up to round-off.
        Directions of W that are numerically zero (breakdown: an invariant subspace was found)
        are replaced by random ones, so the block stays full; n_out < w drops the smallest.
        """
        w = W.shape[1]
        if n_out > w:  # zero columns become random directions below
            W = np.concatenate([W, np.zeros((n, n_out - w))], axis=1)
        MW = rows.spmm("M", W)
        s2, U = np.linalg.eigh(_sym(_mm(W, MW, True)))
        s2, U = s2[::-1][:n_out], U[:, ::-1][:, :n_out]
        s = np.sqrt(np.maximum(s2, 0.0))
        scale = max(float(raw_norm.max()), float(s.max()), 1e-300)
        ok = s > 1e-13 * scale
        Qn = _mm(W, U / np.where(ok, s, 1.0))
        B = (U * s).T[:, :w]
        if ok.all() and s.min() >= 1e-3 * scale:
            return Qn, _mm(MW, U / s), B
        B[~ok] = 0.0
        if not ok.all():
            Qn[:, ~ok] = rng.standard_normal((n, int((~ok).sum())))
        # Lost digits against the basis: clean once more, then Cholesky-QR (W = Qn B still holds).
        for _ in range(1 if ok.all() else 2):
            if rigid is not None:
                _project_out(Qn, rigid, MR)
            rows.project_out(Qn, Q[:, :m], MQ[:, :m])
        MQn = rows.spmm("M", Qn)
        d = np.sqrt(np.einsum("ij,ij->j", Qn, MQn))
        Qn, MQn, B = Qn / d, MQn / d, B * d[:, None]
        for _ in range(1 if ok.all() else 2):
            Qn, MQn, B = cholqr(Qn, MQn, B)
        return np.asfortranarray(Qn), np.asfortranarray(MQn), B

    # First block: random (or the given start vectors), M-orthogonal to the rigid modes.
    X = rng.standard_normal((n, b))
    if start is not None and start.shape[1]:
        s_cols = min(b, start.shape[1])
        X[:, :s_cols] = start[:, :s_cols]
    X = np.asfortranarray(X)
    if rigid is not None:
        _project_out(X, rigid, MR)
    Qn, MQn, _ = orthonormalize(X, 0, np.linalg.norm(X, axis=0), b)
    Q[:, :b], MQ[:, :b] = Qn, MQn
    p, m = 0, b           # columns [0, p) applied (their S-image is known); [p, m) is the last block
    n_blocks = n_solved = n_restarts = n_checks = 0
    gave_up = False
    abs_cache: list[sp.spmatrix] = []

    def abs_K() -> sp.spmatrix:
        if not abs_cache:
            abs_cache.append(abs(K))
        return abs_cache[0]

    best = None           # (lam, V, res, floor) of the latest true check
    acc = None            # per Ritz index: the residual that counts as converged
    mw = None             # ||M w|| of the wanted Ritz vectors (refreshed at each true check)
    last_q = np.inf       # worst residual / acceptable residual at the latest true check
    worst_hist: list[float] = []
    rho = None            # calibration of the residual prediction (see below)
    lam1_prev = None
    frac = 0.0
    hist = []
    t_solve = t_orth = t_check = 0.0
    touched = m           # columns [0, touched) of Q and MQ have been written (their pages exist)
    theta, Y, k_chk = np.ones(0), np.zeros((0, 0)), 0   # Ritz data of the latest block

    while True:
        if m > m_max:
            # Thick restart: keep the best Ritz vectors, continue from the last block.
            keep = int(min(p - 1, max(k_chk + b, (m_max - b) // 2)))
            Yk = Y[:, :keep]
            Qk = rows.mm(Q[:, :p], Yk)
            MQk = rows.mm(MQ[:, :p], Yk)
            last_Q, last_MQ = Q[:, p:m].copy(), MQ[:, p:m].copy()
            coup = T[p:m, :p] @ Yk
            w = m - p
            T[:] = 0.0
            T[:keep, :keep] = np.diag(theta[:keep])
            T[keep:keep + w, :keep] = coup
            Q[:, :keep], MQ[:, :keep] = Qk, MQk
            Q[:, keep:keep + w], MQ[:, keep:keep + w] = last_Q, last_MQ
            p, m = keep, keep + w
            n_restarts += 1
            mw = None
            del Qk, MQk, last_Q, last_MQ

        # Apply S to the last block: one multi-column back-solve.
        # Meanwhile the worker takes the page faults of the columns the new block will fill.
        touch = None
        if rows.on and PREFAULT and m >= touched and m + b <= Q.shape[1]:
            touch, touched = _prefault((Q, MQ), slice(m, m + b)), m + b
        t = time.perf_counter()
        W = np.asfortranarray(solve(MQ[:, p:m]))
        t_solve += time.perf_counter() - t
        n_blocks += 1
        n_solved += m - p

        # M-orthogonalize: first against the blocks it couples to (three-term recurrence, with
        # the known coefficients E = T[p:m, :p], then the current block twice), then one full
        # pass against the rigid modes and the whole basis removes what round-off left.
        t = time.perf_counter()
        w = m - p
        C = np.zeros((m, w))
        E = T[p:m, :p]
        nz = np.flatnonzero(np.any(E != 0.0, axis=0))
        if nz.size:
            lo = int(nz[0])
            W = blas.dgemm(-1.0, Q[:, lo:p], E[:, lo:p], 1.0, W, trans_b=True, overwrite_c=True)
            C[lo:p] = E[:, lo:p].T
        for _ in range(2):
            C[p:m] += _project_out(W, Q[:, p:m], MQ[:, p:m])
        if rigid is not None:
            _project_out(W, rigid, MR)
        C += rows.project_out(W, Q[:, :m], MQ[:, :m])
        T[:m, p:m] = C
        if touch is not None:
            touch.result()  # before any write to the new columns
        raw = np.sqrt(np.sum(C * C, axis=0))
        b_new = min(b, n_space - m)
        p = m
        if b_new > 0:
            Qn, MQn, B = orthonormalize(W, m, raw, b_new)
            Q[:, m:m + b_new], MQ[:, m:m + b_new] = Qn, MQn
            T[m:m + b_new, p - w:p] = B
            m += b_new
        t_orth += time.perf_counter() - t

        # Rayleigh-Ritz with T = Q^T M S Q (upper triangle from the latest columns).
        Tp = np.triu(T[:p, :p])
        Tp = Tp + np.triu(Tp, 1).T
        theta, Y = np.linalg.eigh(Tp)
        theta, Y = theta[::-1], Y[:, ::-1]
        lam = sigma + 1.0 / theta

        # Wanted set: n_want lowest, extended over the cluster of the last one, plus one guard.
        k = min(n_want, p)
        while k < p and abs(lam[k] - lam[n_want - 1]) <= CLUSTER_RTOL * abs(lam[n_want - 1]):
            k += 1
        k_chk = min(k + 1, p)

        # Ask once whether to give up (a far sigma), when the lowest Ritz value has settled.
        if give_up is not None and p >= min(n_want + b, n_space) and n_blocks >= 3:
            settled = lam1_prev is not None and abs(lam[0] - lam1_prev) <= 1e-2 * abs(lam[0])
            if settled or n_blocks >= 12:
                cb, give_up = give_up, None
                if cb(lam[:k]):
                    gave_up = True
                    break
        lam1_prev = float(lam[0])
        full = p >= n_space
        if p < k and not full:
            continue
        # Residual estimates from the Krylov relation S Q = Q T + Q_next E:
        # K w - lam M w = -(lam - sigma) (K - sigma M) Q_next E y, exact up to round-off, for the
        # price of one sparse product with the last block; ||K w|| + |lam| ||M w|| ~ 2 |lam| ||M w||.
        # Between those products, ||(K - sigma M) Q_next c|| <= rho ||c|| with rho calibrated at the
        # last one predicts them (no sparse product) until the prediction nears the target.
        if mw is None or len(mw) < k:
            mw = np.linalg.norm(rows.mm(MQ[:, :p], Y[:, :k]), axis=0)
        need = np.full(k, tol) if acc is None else np.pad(acc, (0, max(0, k - len(acc))), mode="edge")[:k]
        scale = np.abs(lam[:k] - sigma) / np.maximum(2.0 * np.abs(lam[:k]) * mw[:k], 1e-300)
        exact = True
        if m > p:
            c = T[p:m, :p] @ Y[:, :k]
            cn = np.linalg.norm(c, axis=0)
            pred = None if rho is None else rho * cn * scale
            if pred is None or np.max(pred / need) <= 100.0 or n_blocks % 4 == 0 or n_blocks >= max_blocks:
                Z = rows.spmm("K", Q[:, p:m]) - sigma * MQ[:, p:m]
                zc = np.sqrt(np.maximum(np.einsum("ik,ik->k", c, _mm(Z, Z, True) @ c), 0))
                rho = float(np.max(zc / np.maximum(cn, 1e-300)))
                est = zc * scale
            else:
                est, exact = pred, False
        else:
            est = np.zeros(k)
        worst = float(np.max(est / need))
        worst_hist.append(worst)
        hist.append((p, float(est.max())))

        if progress is not None:
            done = int(np.sum(est <= need))
            f = 1.0 - float(np.clip(np.log10(max(worst, 1.0)) / -np.log10(tol), 0.0, 1.0))
            frac = max(frac, 0.5 * done / k + 0.5 * f * f)
            progress(min(frac, 0.99), f"block Lanczos: {done}/{k} modes converged, basis {p}")

        stalled = (len(worst_hist) > STALL_BLOCKS and worst < 1e6
                   and worst_hist[-1 - STALL_BLOCKS] < STALL_FACTOR * worst)
        if (worst <= 1.0 and exact) or full or stalled or n_blocks >= max_blocks:
            # True check with the exact K and M (and the round-off level of every residual).
            t = time.perf_counter()
            n_checks += 1
            # Floors only if a wanted pair misses tol (not for the guard pair k_chk - 1 alone).
            best = rayleigh_ritz(K, M, rows.mm(Q[:, :p], Y[:, :k_chk]), rigid, MR, abs_K, tol, rows, n_floor=k)
            _, _, res, floor = best
            acc = np.maximum(tol, ROUNDOFF_FACTOR * floor)
            q = float(np.max(res[:k] / acc[:k]))
            t_check += time.perf_counter() - t
            if q <= 1.0 or full or n_blocks >= max_blocks or q > last_q / STALL_FACTOR:
                break
            last_q = q
            mw = None  # stale: the Ritz vectors have moved
            worst_hist.clear()

    if best is None:  # gave up before any true check
        best = rayleigh_ritz(K, M, rows.mm(Q[:, :p], Y[:, :k_chk]), rigid, MR, rows=rows)
        acc = np.full(k_chk, tol)
    lam_c, V, res, floor = best
    converged = bool(np.all(res[:k] <= acc[:k]))
    n_polish = 0
    if not converged and not gave_up:
        # Polish: one subspace-iteration step (V <- S V, Rayleigh-Ritz) damps the high-frequency
        # round-off that the long Krylov recurrences leave in the Ritz vectors; it brings modes far
        # below the top of the spectrum down to their round-off level.
        t = time.perf_counter()
        V2 = np.asfortranarray(solve(rows.spmm("M", V)))
        t_solve += time.perf_counter() - t
        n_solved += V.shape[1]
        n_polish = 1
        pol = rayleigh_ritz(K, M, V2, rigid, MR, abs_K, tol, rows, n_floor=k)
        acc2 = np.maximum(tol, ROUNDOFF_FACTOR * pol[3])
        if np.max(pol[2][:k] / acc2[:k]) < np.max(res[:k] / acc[:k]):
            lam_c, V, res, floor = pol
            acc = acc2
        converged = bool(np.all(res[:k] <= acc[:k]))
    info = {"n_blocks": n_blocks, "n_backsolves": n_solved, "block_size": b, "basis_size": p,
            "n_restarts": n_restarts, "n_true_checks": n_checks, "polished": bool(n_polish),
            "converged": converged,
            "roundoff_limited": bool(np.any(acc[:k] > tol)), "gave_up": gave_up, "n_cluster": k,
            "lanczos_s": time.perf_counter() - t0, "backsolve_s": t_solve, "orthogonalize_s": t_orth,
            "check_s": t_check, "history": hist}
    return LanczosResult(lam_c, V, res, floor, info)
