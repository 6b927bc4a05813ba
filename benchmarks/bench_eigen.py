"""Micro-benchmark of the eigensolver alone: block Lanczos (solve_modes) vs scipy eigsh (solve_modes_arpack).

The box [0,1]^3 cut into N^3 cubes (6 tets each; N=32: 196,608 tets, 35,937 nodes), E=1e6, nu=0.3,
rho=1000, consistent mass, 40 modes, clamped at x=0 and free (rigid basis projected out).
Every (case, method) runs in a fresh process, so peak RSS is its own.

    python benchmarks/bench_eigen.py                       # both cases, both methods
    python benchmarks/bench_eigen.py --methods lanczos --block 8 12 16
    python benchmarks/bench_eigen.py --solves              # back-solve cost per vector by block size
    python benchmarks/bench_eigen.py --solves --solve-threads 1 2 --repeat 9   # b=8, CHOLMOD BLAS 1 vs 2 threads

Measured on 2 cores shared with other jobs (one run each, same invocation; repeated runs varied
by up to 2x with the load, the factorization most: 4.5 s when quieter), 40 modes:

| case (DOFs)        | method            | factor | rest   | back-solves        | max residual | peak RSS |
|--------------------|-------------------|--------|--------|--------------------|--------------|----------|
| clamped (104,544)  | block Lanczos b=8 | 7.2 s  | 11.8 s | 248 vectors in 31  | 3.4e-11      | 1.66 GB  |
| clamped            | eigsh (ARPACK)    | 7.9 s  | 15.4 s | 124 single         | 2.0e-12      | 1.23 GB  |
| free (107,811)     | block Lanczos b=8 | 5.9 s  | 11.7 s | 256 vectors in 32  | 4.4e-11      | 1.69 GB  |
| free               | eigsh (ARPACK)    | 5.8 s  | 23.8 s | 166 single         | 3.5e-13      | 1.27 GB  |

(peak RSS includes the ~0.53 GB of mesh and assembly.)  Block back-solve cost (--solves):
b=1 0.11 s, 4 0.24 s, 8 0.28 s, 12 0.31 s, 16 0.36 s, 24 0.45 s, 64 1.07 s; the Krylov basis
needed for 40 modes at 1e-10 grows with the block (b=1 ~120, 2: 140, 4: 180, 8: 248, 12: 312,
16: 368, 24: 456, 32: 544 vectors), which with the O(n N^2) full reorthogonalization makes
b = 8..12 the optimum.  Eigenvalues of both methods agree to 1e-14.

Threads (2 shared cores; --solves --solve-threads 1 2): the b=8 back-solve takes 0.206 s with
CHOLMOD's BLAS on 1 thread and 0.167 s on 2 on a quiet machine, but 1 thread wins when other work
runs (Lanczos back-solves 7.6 s vs 9.3 s, medians of 14 rounds at load 2-5).  scikit-sparse holds
the GIL in the solve, so two Python threads of 4 columns each take as long as the two run in turn
(0.41-0.46 s, ~2x one 8-column solve).  The Lanczos products split over a worker thread
(lanczos.THREADS) are what the second core does between back-solves.
"""
from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

import numpy as np


def _problem(cells: int, case: str):
    from modaldef.fem.assemble import assemble_mass, assemble_stiffness, pair_pattern, reduce_dofs
    from modaldef.mesh.shapes import box
    from modaldef.modes.rigid import rigid_basis

    mesh = box(1.0, 1.0, 1.0, cells, cells, cells)
    pat = pair_pattern(mesh.tets, mesh.n_nodes)
    K = assemble_stiffness(mesh.nodes, mesh.tets, 1e6, 0.3, pat)
    M = assemble_mass(mesh.nodes, mesh.tets, 1000.0, "consistent", pat)
    if case == "clamped":
        fixed = np.flatnonzero(mesh.nodes[:, 0] == 0.0)
        free = np.setdiff1d(np.arange(K.shape[0]), (3 * fixed[:, None] + np.arange(3)).ravel())
        return reduce_dofs(K, free), reduce_dofs(M, free), None, mesh
    return K, M, rigid_basis(mesh.nodes, M, np.zeros(mesh.n_nodes, np.int64)), mesh


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def child(cells: int, case: str, method: str, block: int, modes: int) -> dict:
    """One solve in this (fresh) process; returns timings, accuracy and peak RSS."""
    from modaldef.eigen import solve_modes, solve_modes_arpack

    t = time.perf_counter()
    K, M, R, mesh = _problem(cells, case)
    assemble_s = time.perf_counter() - t
    rss_before = _rss_mb()
    t = time.perf_counter()
    if method == "lanczos":
        res = solve_modes(K, M, modes, rigid_basis=R, block_size=block)
    else:
        res = solve_modes_arpack(K, M, modes, rigid_basis=R)
    total_s = time.perf_counter() - t
    V = res.vectors
    orth = float(np.abs(V.T @ (M @ V) - np.eye(modes)).max())
    rig = float(np.abs(R.T @ (M @ V)).max()) if R is not None else 0.0
    info = {k: v for k, v in res.info.items() if isinstance(v, (int, float, str, bool))}
    return {"case": case, "method": method, "block": block if method == "lanczos" else 1, "n_tets": mesh.n_tets,
            "n_dofs": K.shape[0], "assemble_s": assemble_s, "eigen_s": total_s, "max_residual": float(res.residuals.max()),
            "orthonormality": orth, "rigid_leak": rig, "rss_before_mb": rss_before, "peak_rss_mb": _rss_mb(),
            "eigenvalues": res.eigenvalues.tolist(), "info": info}


def solve_costs(cells: int, blocks: list[int], repeat: int, threads: list[int]) -> None:
    """Seconds per back-solve and per vector for several block sizes and thread counts of CHOLMOD's
    BLAS (min and median over repeats, interleaved)."""
    from threadpoolctl import threadpool_limits

    from modaldef.eigen.solve import THREAD_LIMITS, factorize

    K, M, _, _ = _problem(cells, "clamped")
    with threadpool_limits(limits=THREAD_LIMITS):
        t = time.perf_counter()
        solve, backend = factorize(K + 1000.0 * M)
        print(f"factor ({backend}): {time.perf_counter() - t:.2f} s")
        rng = np.random.default_rng(0)
        times: dict[tuple[int, int], list[float]] = {(b, th): [] for b in blocks for th in threads}
        for r in range(repeat):
            for b in blocks:
                B = np.asfortranarray(rng.standard_normal((K.shape[0], b)))
                for th in (threads if r % 2 == 0 else threads[::-1]):
                    with threadpool_limits(limits={"libopenblas": th}):
                        t = time.perf_counter()
                        solve(B)
                        times[(b, th)].append(time.perf_counter() - t)
    for b in blocks:
        for th in threads:
            best, med = min(times[(b, th)]), float(np.median(times[(b, th)]))
            print(f"block {b:3d}, {th} BLAS thread{'s' if th > 1 else ' '}: {best:.3f} s per solve (median {med:.3f}), "
                  f"{1e3 * best / b:6.1f} ms per vector")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cells", type=int, default=32)
    ap.add_argument("--modes", type=int, default=40)
    ap.add_argument("--cases", nargs="+", default=["clamped", "free"], choices=["clamped", "free"])
    ap.add_argument("--methods", nargs="+", default=["lanczos", "arpack"], choices=["lanczos", "arpack"])
    ap.add_argument("--block", type=int, nargs="+", default=[8])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--json", help="write all results to this file")
    ap.add_argument("--solves", action="store_true", help="only time back-solves by block size")
    ap.add_argument("--solve-threads", type=int, nargs="+", default=[2],
                    help="with --solves: thread counts of CHOLMOD's BLAS to compare (e.g. 1 2)")
    ap.add_argument("--child", nargs=3, metavar=("CASE", "METHOD", "BLOCK"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        print(json.dumps(child(a.cells, a.child[0], a.child[1], int(a.child[2]), a.modes)))
        return
    if a.solves:
        # One thread count: the cost by block size; several: the given block sizes only.
        blocks = sorted(set(a.block) | {1, 4, 8, 12, 16, 24, 32, 64}) if len(a.solve_threads) == 1 else a.block
        solve_costs(a.cells, blocks, max(a.repeat, 3), a.solve_threads)
        return
    rows = []
    for _ in range(a.repeat):
        for case in a.cases:
            for method in a.methods:
                for b in (a.block if method == "lanczos" else [1]):
                    out = subprocess.run([sys.executable, __file__, "--cells", str(a.cells), "--modes", str(a.modes),
                                          "--child", case, method, str(b)], capture_output=True, text=True, check=True)
                    r = json.loads(out.stdout.strip().splitlines()[-1])
                    rows.append(r)
                    i = r["info"]
                    print(f"{case:8s} {method:8s} b={r['block']:<3d} eigen {r['eigen_s']:6.2f} s "
                          f"(factor {i.get('factor_s', 0):5.2f}, rest {i.get('solve_s', 0):5.2f}) "
                          f"solves {i.get('n_backsolves', 0):4d} in {i.get('n_blocks', i.get('n_backsolves', 0)):3d} "
                          f"res {r['max_residual']:.1e} orth {r['orthonormality']:.1e} "
                          f"peak {r['peak_rss_mb']:6.0f} MB (after assembly {r['rss_before_mb']:6.0f})", flush=True)
    for case in a.cases:
        got = [r for r in rows if r["case"] == case]
        if len({r["method"] for r in got}) > 1:
            ref = np.array(next(r for r in got if r["method"] == "arpack")["eigenvalues"])
            for r in got:
                if r["method"] == "lanczos":
                    d = np.abs(np.array(r["eigenvalues"]) / ref - 1).max()
                    print(f"{case}: lanczos b={r['block']} vs arpack eigenvalues: max rel diff {d:.1e}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
