"""Fixed (anchored) nodes: boxes and id files, and the free-component check."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import MeshError, OptionError, _ids
from ..fileio import read_text


def nodes_in_boxes(nodes: np.ndarray, boxes) -> np.ndarray:
    """Sorted ids of nodes inside any box (x0, y0, z0, x1, y1, z1), bounds inclusive."""
    sel = np.zeros(len(nodes), dtype=bool)
    for i, b in enumerate(boxes):
        b = np.asarray(b, dtype=float).ravel()
        if b.shape != (6,) or not np.all(np.isfinite(b)):
            raise OptionError(f"--fix-box {i + 1} needs 6 finite numbers X0 Y0 Z0 X1 Y1 Z1, got {list(b)}")
        lo, hi = np.minimum(b[:3], b[3:]), np.maximum(b[:3], b[3:])
        hit = np.all((nodes >= lo) & (nodes <= hi), axis=1)
        if not hit.any():
            bb_lo, bb_hi = nodes.min(axis=0), nodes.max(axis=0)
            raise OptionError(f"--fix-box {' '.join(f'{v:g}' for v in b)} contains no node; the mesh spans "
                              f"[{bb_lo[0]:.4g}, {bb_hi[0]:.4g}] x [{bb_lo[1]:.4g}, {bb_hi[1]:.4g}] x "
                              f"[{bb_lo[2]:.4g}, {bb_hi[2]:.4g}]")
        sel |= hit
    return np.where(sel)[0].astype(np.int64)


def read_node_ids(path: str | Path, n_nodes: int) -> np.ndarray:
    """0-based node ids from a text file (whitespace or comma separated, '#' comments)."""
    path = Path(path)
    text = read_text(path, f"--fix-nodes file '{path}'", "write the 0-based node ids as plain text")
    tokens = [t for line in text.splitlines() for t in line.split("#", 1)[0].replace(",", " ").split()]
    try:
        ids = np.array([int(t) for t in tokens], dtype=np.int64)
    except OverflowError:
        raise OptionError(f"--fix-nodes file '{path}' holds ids too large for a mesh "
                          f"(mesh has {n_nodes} nodes, ids are 0-based)") from None
    except ValueError:
        raise OptionError(f"--fix-nodes file '{path}' must hold integer node ids (0-based)") from None
    if ids.size == 0:
        raise OptionError(f"--fix-nodes file '{path}' holds no node ids")
    bad = ids[(ids < 0) | (ids >= n_nodes)]
    if bad.size:
        raise OptionError(f"--fix-nodes file '{path}': ids {_ids(bad)} are out of range (mesh has {n_nodes} "
                          "nodes, ids are 0-based)")
    return np.unique(ids)


def node_components(tets: np.ndarray, n_nodes: int) -> np.ndarray:
    """Connected-component label (n_nodes,) int64 of the node graph (tets sharing nodes connect)."""
    rows = np.repeat(tets[:, 0], 3)
    cols = tets[:, 1:].ravel()
    g = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_nodes, n_nodes))
    _, labels = connected_components(g, directed=False)
    return labels.astype(np.int64)


def check_anchored(components: np.ndarray, fixed: np.ndarray, tets: np.ndarray) -> None:
    """An anchored body must anchor every component: a free piece would have rigid modes."""
    if fixed.size == 0:
        return
    anchored = np.unique(components[fixed])
    free = np.setdiff1d(np.unique(components), anchored)
    if free.size:
        tet_comp = components[tets[:, 0]]
        counts = [int((tet_comp == c).sum()) for c in free[:3]]
        first_tets = [int(np.where(tet_comp == c)[0][0]) for c in free[:3]]
        raise MeshError(f"{free.size} of {len(np.unique(components))} mesh components have no fixed node "
                        f"(sizes {counts} tets, containing tets {first_tets}); they would float away: "
                        "fix a node in each (--fix-box) or remove them from the mesh")
