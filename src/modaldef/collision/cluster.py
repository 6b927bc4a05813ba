"""Contact clustering (paper 3.4.2): nearby contact points of one body pair become one contact."""
from __future__ import annotations

import numpy as np


def cluster(points: np.ndarray, group: np.ndarray, gap: np.ndarray, radius: float):
    """Cluster labels (m,) and one representative per cluster (the deepest point), (n_clusters,).

    points (m, 3) world; group (m,) int: points of different groups never merge (the body pair);
    radius [m]: the cell size of the grid that defines the clusters (0: every point its own cluster).
    """
    m = len(points)
    if m == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    if radius <= 0:
        return np.arange(m), np.arange(m)
    cells = np.floor(points / radius).astype(np.int64)
    keys = np.concatenate([group[:, None].astype(np.int64), cells], axis=1)
    # labels of the distinct rows, in their sorted order (np.unique(axis=0) does the same, 5x slower)
    order = np.lexsort(keys.T[::-1])
    k = keys[order]
    new = np.ones(m, bool)
    new[1:] = np.any(k[1:] != k[:-1], axis=1)
    labels = np.empty(m, np.int64)
    labels[order] = np.cumsum(new) - 1
    order = np.lexsort((gap, labels))
    first = np.ones(m, bool)
    first[1:] = labels[order[1:]] != labels[order[:-1]]
    return labels, order[first]
