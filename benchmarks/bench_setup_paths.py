"""Sparse Cholesky of the 200k-tet box through each way of getting CHOLMOD (see README "Set-up paths").

  PYTHONPATH=src python benchmarks/bench_setup_paths.py build A.npz
      # the clamped box:1,1,1:32,32,32, K + 1e3 M with the x = 0 face removed (104,544 DOFs)
  VENV/bin/python benchmarks/bench_setup_paths.py time BACKEND BLAS A.npz
      # BACKEND: scikit-sparse | sksparse-minimal | cholespy;  BLAS: as-installed | cmeel
      # (cmeel: cmeel-openblas's libopenblas.so.0 loaded RTLD_GLOBAL before the backend)

The `time` step needs only numpy, scipy, threadpoolctl and the backend, so it runs in a throwaway
venv that has no modaldef in it.  One factor (supernodal where the backend chooses) and one solve
with 8 right-hand sides; prints the times, the relative residual and the BLAS libraries loaded.
"""
import ctypes
import glob
import os
import sys
import time


def build(out: str) -> None:
    import numpy as np
    import scipy.sparse as sp

    from modaldef.fem.assemble import assemble_mass, assemble_stiffness, reduce_dofs
    from modaldef.mesh.shapes import box

    m = box(1, 1, 1, 32, 32, 32)
    K = assemble_stiffness(m.nodes, m.tets, 1e6, 0.3)
    M = assemble_mass(m.nodes, m.tets, 1000.0, "consistent")
    fixed = np.flatnonzero(m.nodes[:, 0] < 1e-12)
    keep = np.ones(3 * len(m.nodes), bool)
    keep[(3 * fixed[:, None] + np.arange(3)).ravel()] = False
    A = reduce_dofs(K + 1e3 * M, np.flatnonzero(keep)).tocsc()
    sp.save_npz(out, A)
    print(f"{len(m.tets)} tets, {A.shape[0]} DOFs, {A.nnz} nonzeros -> {out}")


def time_one(which: str, blas: str, path: str) -> None:
    if blas == "cmeel":
        so = glob.glob(os.path.join(sys.prefix, "lib/python3*/site-packages/cmeel.prefix/lib/libopenblas.so.0"))[0]
        ctypes.CDLL(so, mode=ctypes.RTLD_GLOBAL)
    import numpy as np
    import scipy.sparse as sp

    A = sp.load_npz(path).tocsc()
    n = A.shape[0]
    b = np.random.default_rng(0).standard_normal((n, 8))
    t0 = time.perf_counter()
    if which == "scikit-sparse":
        from sksparse.cholmod import cholesky
        f = cholesky(A, mode="supernodal", ordering_method="nesdis")
        t1 = time.perf_counter()
        x = f(b)
    elif which == "sksparse-minimal":
        from sksparse_minimal import SparseCholesky
        f = SparseCholesky(A)
        t1 = time.perf_counter()
        x = f.solve_A(b)
    elif which == "cholespy":
        from cholespy import CholeskySolverD, MatrixType
        f = CholeskySolverD(n, A.indptr.astype(np.int32), A.indices.astype(np.int32), A.data, MatrixType.CSC)
        t1 = time.perf_counter()
        x = np.zeros_like(b)
        f.solve(np.ascontiguousarray(b), x)
    else:
        raise SystemExit(f"unknown backend {which!r}")
    t2 = time.perf_counter()
    res = np.linalg.norm(A @ x - b) / np.linalg.norm(b)
    from threadpoolctl import threadpool_info
    libs = sorted({os.path.basename(i["filepath"]) for i in threadpool_info()})
    print(f"{which:17s} blas={blas:11s} factor {t1 - t0:7.2f} s  solve(8 rhs) {t2 - t1:6.2f} s  "
          f"rel.res {res:.1e}  BLAS pools {libs}  load {os.getloadavg()[0]:.1f}", flush=True)


if __name__ == "__main__":
    if sys.argv[1:2] == ["build"]:
        build(sys.argv[2])
    elif sys.argv[1:2] == ["time"]:
        time_one(*sys.argv[2:5])
    else:
        raise SystemExit(__doc__)
