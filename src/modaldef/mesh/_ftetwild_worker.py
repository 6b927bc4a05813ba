"""Run fTetWild in a child process: `python -m modaldef.mesh._ftetwild_worker IN.npz OUT.npz EDGE EPS`.

fTetWild can abort the whole process on some inputs and writes scratch files into the working
directory; a child process in a scratch folder contains both.
"""
import sys

import numpy as np


def main() -> int:
    src, dst, edge, eps = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
    import pytetwild

    with np.load(src, allow_pickle=False) as d:
        v, f = d["vertices"], d["faces"]
    nodes, tets = pytetwild.tetrahedralize(v, f.astype(np.int32), edge_length_abs=edge, epsilon=eps, quiet=True)
    np.savez(dst, nodes=np.asarray(nodes, np.float64), tets=np.asarray(tets, np.int64).reshape(-1, 4))
    return 0


if __name__ == "__main__":
    sys.exit(main())
