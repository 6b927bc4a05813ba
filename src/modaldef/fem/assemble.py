"""Global stiffness and mass assembly (vectorized, node-pair blocks).

Every tet contributes 16 node-pair 3x3 blocks.  The sparsity pattern over node pairs is found
once (sort + unique), blocks are summed with bincount, and the result is built as a BSR matrix
with 3x3 blocks and converted to CSR; this is several times faster than COO -> CSR over 144
scalar entries per tet.
"""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .element import element_mass_weights, element_stiffness, shape_gradients

# Element stiffness chunks are shared between the calling thread and one worker thread (numpy's
# broadcast products release the GIL); 1 keeps them all on the calling thread.  Measured on 2
# shared cores (box 32^3, 196,608 tets, fresh processes, interleaved pairs): the "assemble K, M"
# stage 0.74-1.00 s -> 0.57-0.73 s (medians), lower in 16 of 16 pairs at a load of ~2, but in
# only 6 of 12 when other work kept both cores busy (the worker then has no core to run on).
THREADS = 2 if (os.cpu_count() or 1) >= 2 else 1
_POOL: dict[int, ThreadPoolExecutor] = {}  # by process id: a forked child makes its own


@dataclass(frozen=True)
class PairPattern:
    """Node-pair sparsity: for each of the n_tets*16 (a, b) pairs, its slot in the block list."""

    n_nodes: int
    slot: np.ndarray      # (n_tets*16,) int64 index into the unique pair list
    indptr: np.ndarray    # (n_nodes+1,) BSR row pointers
    indices: np.ndarray   # (n_pairs,) BSR block column indices


def pair_pattern(tets: np.ndarray, n_nodes: int) -> PairPattern:
    """Unique node pairs of the mesh, as a BSR pattern with 3x3 blocks."""
    rows = np.repeat(tets, 4, axis=1).ravel()   # (n_tets*16,) a
    cols = np.tile(tets, (1, 4)).ravel()        # (n_tets*16,) b
    # The pattern from scipy's COO -> CSR (a counting sort by row, duplicates summed in C++),
    # then each pair's slot by binary search in the sorted pair keys: ~3x faster than
    # np.unique(return_inverse=True) over the n_tets*16 keys (0.12 s vs 0.34 s at 200k tets).
    A = sp.csr_matrix((np.ones(len(rows), np.int32), (rows, cols)), shape=(n_nodes, n_nodes))
    A.sort_indices()
    indptr = A.indptr.astype(np.int64)
    indices = A.indices.astype(np.int64)
    key_u = np.repeat(np.arange(n_nodes, dtype=np.int64), np.diff(indptr)) * n_nodes + indices
    slot = np.searchsorted(key_u, rows.astype(np.int64) * n_nodes + cols)
    return PairPattern(n_nodes, slot, indptr, indices)


def _blocks_to_csr(pat: PairPattern, blocks: np.ndarray) -> sp.csr_matrix:
    """Sum (n_tets*16, 3, 3) blocks into their pair slots; return the (3n, 3n) CSR matrix."""
    n_pairs = len(pat.indices)
    flat = blocks.reshape(len(pat.slot), 9)
    data = np.empty((n_pairs, 9))
    for c in range(9):
        data[:, c] = np.bincount(pat.slot, weights=flat[:, c], minlength=n_pairs)
    n = 3 * pat.n_nodes
    A = sp.bsr_matrix((data.reshape(n_pairs, 3, 3), pat.indices, pat.indptr), shape=(n, n))
    return A.tocsr()


def assemble_stiffness(nodes: np.ndarray, tets: np.ndarray, young: np.ndarray, poisson: np.ndarray,
                       pattern: PairPattern | None = None) -> sp.csr_matrix:
    """Global stiffness K (3n, 3n) CSR, node-major DOFs (x0, y0, z0, x1, ...)."""
    pat = pattern or pair_pattern(tets, len(nodes))
    vol, G = shape_gradients(nodes, tets)
    young = np.broadcast_to(np.asarray(young, float), vol.shape)
    poisson = np.broadcast_to(np.asarray(poisson, float), vol.shape)
    # Process in chunks that keep the (chunk, 4, 4, 3, 3) temporaries in cache (measured: 8k
    # tets a chunk ~25 % faster than 50k).
    blocks = np.empty((len(tets), 4, 4, 3, 3))
    step = 8192
    chunks = [slice(s, s + step) for s in range(0, len(tets), step)]

    def run(part: list[slice]) -> None:
        for e in part:
            blocks[e] = element_stiffness(vol[e], G[e], young[e], poisson[e])

    if THREADS > 1 and len(chunks) > 1:
        pid = os.getpid()
        if pid not in _POOL:
            _POOL.clear()
            _POOL[pid] = ThreadPoolExecutor(max_workers=1, thread_name_prefix="modaldef-assemble")
        fut = _POOL[pid].submit(run, chunks[1::2])
        try:
            run(chunks[::2])
        finally:
            fut.result()
    else:
        run(chunks)
    return _blocks_to_csr(pat, blocks)


def assemble_mass(nodes: np.ndarray, tets: np.ndarray, density: np.ndarray, rule: str = "consistent",
                  pattern: PairPattern | None = None) -> sp.csr_matrix:
    """Global mass M (3n, 3n) CSR for the given rule ('consistent', 'lumped', 'onepoint')."""
    from .element import tet_volumes

    w = element_mass_weights(rule)
    vol = tet_volumes(nodes, tets)
    rv = np.broadcast_to(np.asarray(density, float), vol.shape) * vol
    if rule == "lumped":
        diag = np.bincount(tets.ravel(), weights=np.repeat(rv / 4.0, 4), minlength=len(nodes))
        return sp.diags(np.repeat(diag, 3)).tocsr()
    pat = pattern or pair_pattern(tets, len(nodes))
    coef = (rv[:, None, None] * w[None]).ravel()  # (n_tets*16,): every block is coef * I3
    n_pairs = len(pat.indices)
    data = np.zeros((n_pairs, 3, 3))
    d = np.bincount(pat.slot, weights=coef, minlength=n_pairs)
    for i in range(3):
        data[:, i, i] = d
    n = 3 * pat.n_nodes
    return sp.bsr_matrix((data, pat.indices, pat.indptr), shape=(n, n)).tocsr()


def reduce_dofs(A: sp.spmatrix, free_dofs: np.ndarray) -> sp.csr_matrix:
    """Rows and columns `free_dofs` of A: the system with fixed DOFs removed."""
    A = sp.csr_matrix(A)
    return A[free_dofs][:, free_dofs].tocsr()
