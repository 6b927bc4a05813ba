"""Render-surface embedding: each render vertex = barycentric combination of one tet's nodes.

Also the boundary surface of a tet mesh (the default render surface for tet input).
"""
from __future__ import annotations

import numpy as np


def barycentric(nodes: np.ndarray, tets: np.ndarray, tet_ids: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (n_points, 4) of points (n_points, 3) in tets[tet_ids] (n_points,)."""
    X = nodes[tets[tet_ids]]                       # (n, 4, 3)
    T = np.transpose(X[:, 1:] - X[:, :1], (0, 2, 1))  # (n, 3, 3) columns = edges
    rhs = (points - X[:, 0])[..., None]
    lam = np.linalg.solve(T, rhs)[..., 0]          # (n, 3)
    return np.concatenate([1.0 - lam.sum(axis=1, keepdims=True), lam], axis=1)


def locate_points(nodes: np.ndarray, tets: np.ndarray, points: np.ndarray, k: int = 16,
                  chunk: int = 50_000) -> tuple[np.ndarray, np.ndarray]:
    """Tet and barycentric coordinates for every point: (n_points,) int64, (n_points, 4) float64.

    A point inside the mesh gets the tet that contains it; a point outside (fTetWild's envelope,
    a lattice edge) gets the nearby tet it is least outside of, with extrapolated coordinates
    (still an exact affine map there).  Candidates: the k tets with the nearest centroids,
    widened for points that none of them contains.
    """
    from scipy.spatial import cKDTree  # here: importing scipy.spatial costs ~0.1 s

    points = np.asarray(points, dtype=np.float64)
    cent = nodes[tets].mean(axis=1)
    tree = cKDTree(cent)
    k = int(min(k, len(tets)))
    out_tet = np.empty(len(points), dtype=np.int64)
    out_bary = np.empty((len(points), 4))
    for s in range(0, len(points), chunk):
        p = points[s:s + chunk]
        _, cand = tree.query(p, k=k)
        cand = cand.reshape(len(p), k)
        best_t, best_b, best_score = _best_candidate(nodes, tets, p, cand)
        # Points no candidate contains: retry with more candidates.
        miss = best_score < -1e-9
        if miss.any() and k < len(tets):
            k2 = int(min(len(tets), 8 * k))
            _, cand2 = tree.query(p[miss], k=k2)
            t2, b2, s2 = _best_candidate(nodes, tets, p[miss], cand2.reshape(miss.sum(), k2))
            better = s2 > best_score[miss]
            idx = np.where(miss)[0][better]
            best_t[idx], best_b[idx] = t2[better], b2[better]
        out_tet[s:s + chunk], out_bary[s:s + chunk] = best_t, best_b
    return out_tet, out_bary


def _best_candidate(nodes, tets, p, cand):
    n, k = cand.shape
    b = barycentric(nodes, tets, cand.ravel(), np.repeat(p, k, axis=0)).reshape(n, k, 4)
    score = b.min(axis=2)          # >= 0 inside; the larger, the less outside
    j = np.argmax(score, axis=1)
    r = np.arange(n)
    return cand[r, j].astype(np.int64), b[r, j], score[r, j]


# Faces of a tet opposite corner 0..3, ordered so their normals point out of a positive tet.
TET_FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])


def boundary_faces(tets: np.ndarray) -> np.ndarray:
    """Outward-oriented boundary triangles (n_faces, 3) of a positively oriented tet mesh."""
    faces = tets[:, TET_FACES].reshape(-1, 3)
    srt = np.sort(faces, axis=1).astype(np.int64)
    n = int(tets.max()) + 1
    if n < (1 << 21):
        # one int64 key per face (21 bits per index) is much faster to sort than rows
        key = (srt[:, 0] << 42) | (srt[:, 1] << 21) | srt[:, 2]
        order = np.argsort(key, kind="stable")
        k = key[order]
        dup = np.zeros(len(k), dtype=bool)
        same = k[1:] == k[:-1]
        dup[1:] |= same
        dup[:-1] |= same
        keep = np.empty(len(k), dtype=bool)
        keep[order] = ~dup
        return faces[keep]
    _, inv, counts = np.unique(srt, axis=0, return_inverse=True, return_counts=True)
    return faces[counts[inv.ravel()] == 1]


def node_embedding(tets: np.ndarray, node_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Embedding of mesh nodes themselves: a tet containing each node and a one-hot bary."""
    n_nodes = int(tets.max()) + 1
    owner = np.full(n_nodes, -1, dtype=np.int64)
    corner = np.zeros(n_nodes, dtype=np.int64)
    for a in range(4):  # last writer wins; any incident tet will do
        owner[tets[:, a]] = np.arange(len(tets))
        corner[tets[:, a]] = a
    bary = np.zeros((len(node_ids), 4))
    bary[np.arange(len(node_ids)), corner[node_ids]] = 1.0
    return owner[node_ids], bary
