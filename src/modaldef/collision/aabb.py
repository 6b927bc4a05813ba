"""Axis-aligned bounding-box hierarchy: topology from the rest shape, boxes refit each step.

The tree owns no geometry (libigl style): :func:`build_tree` takes primitive boxes once and returns
the topology; :func:`refit` takes the primitives' current boxes and returns every node's box,
bottom-up one level at a time (van den Bergen's refit: the topology never changes, which stays good
because modal deformation is small); :func:`query_pairs` walks two trees at once.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AABBTree:
    """Binary tree over n_prims primitives, node 0 the root.

    left, right (n_nodes,) child ids (-1 at leaves); prim (n_nodes,) the primitive of a leaf (-1
    inside); leaf_nodes (n_prims,) the leaf of each primitive; levels: the internal nodes of each
    depth, deepest first (the refit order).
    """

    left: np.ndarray
    right: np.ndarray
    prim: np.ndarray
    leaf_nodes: np.ndarray
    levels: tuple

    @property
    def n_nodes(self) -> int:
        return int(self.left.shape[0])


def face_boxes(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi), each (n_faces, 3): the boxes of triangles `faces` (n_faces, 3) on `vertices`."""
    tri = vertices[faces]
    return tri.min(axis=1), tri.max(axis=1)


def build_tree(lo: np.ndarray, hi: np.ndarray) -> AABBTree:
    """Topology by median splits of the box centres along the widest axis (one primitive per leaf)."""
    n = int(lo.shape[0])
    if n == 0:
        raise ValueError("cannot build an AABB tree over no primitives")
    centre = 0.5 * (lo + hi)
    left = np.full(2 * n - 1, -1, np.int64)
    right = np.full(2 * n - 1, -1, np.int64)
    prim = np.full(2 * n - 1, -1, np.int64)
    depth = np.zeros(2 * n - 1, np.int64)
    stack = [(0, np.arange(n), 0)]
    next_id = 1
    while stack:
        node, ids, d = stack.pop()
        depth[node] = d
        if len(ids) == 1:
            prim[node] = ids[0]
            continue
        c = centre[ids]
        axis = int(np.argmax(c.max(axis=0) - c.min(axis=0)))
        half = len(ids) // 2
        order = np.argpartition(c[:, axis], half)
        a, b = ids[order[:half]], ids[order[half:]]
        left[node], right[node] = next_id, next_id + 1
        next_id += 2
        stack.append((int(left[node]), a, d + 1))
        stack.append((int(right[node]), b, d + 1))
    leaf_nodes = np.empty(n, np.int64)
    is_leaf = prim >= 0
    leaf_nodes[prim[is_leaf]] = np.nonzero(is_leaf)[0]
    internal = np.nonzero(~is_leaf)[0]
    levels = tuple(internal[depth[internal] == d] for d in range(int(depth.max()), -1, -1)
                   if np.any(depth[internal] == d))
    return AABBTree(left, right, prim, leaf_nodes, levels)


def refit(tree: AABBTree, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Node boxes (n_nodes, 3) x 2 from the primitives' current boxes (n_prims, 3) x 2."""
    nlo = np.empty((tree.n_nodes, 3))
    nhi = np.empty((tree.n_nodes, 3))
    nlo[tree.leaf_nodes] = lo
    nhi[tree.leaf_nodes] = hi
    L, R = tree.left, tree.right
    for lvl in tree.levels:
        nlo[lvl] = np.minimum(nlo[L[lvl]], nlo[R[lvl]])
        nhi[lvl] = np.maximum(nhi[L[lvl]], nhi[R[lvl]])
    return nlo, nhi


def query_pairs(ta: AABBTree, boxes_a, tb: AABBTree, boxes_b, margin: float = 0.0):
    """Primitive pairs (ia (n,), ib (n,)) whose boxes overlap within `margin`, walking both trees
    breadth-first (the larger of two internal boxes is opened first)."""
    alo, ahi = boxes_a
    blo, bhi = boxes_b
    i = np.zeros(1, np.int64)
    j = np.zeros(1, np.int64)
    out_a, out_b = [], []
    while len(i):
        keep = np.all((alo[i] - margin <= bhi[j]) & (blo[j] - margin <= ahi[i]), axis=1)
        i, j = i[keep], j[keep]
        if not len(i):
            break
        la, lb = ta.prim[i] >= 0, tb.prim[j] >= 0
        both = la & lb
        if np.any(both):
            out_a.append(ta.prim[i[both]])
            out_b.append(tb.prim[j[both]])
        size_a = np.sum(ahi[i] - alo[i], axis=1)
        size_b = np.sum(bhi[j] - blo[j], axis=1)
        open_a = ~la & (lb | (size_a >= size_b))
        open_b = ~both & ~open_a
        ia, ja = i[open_a], j[open_a]
        ib, jb = i[open_b], j[open_b]
        i = np.concatenate([ta.left[ia], ta.right[ia], ib, ib])
        j = np.concatenate([ja, ja, tb.left[jb], tb.right[jb]])
    if not out_a:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(out_a), np.concatenate(out_b)
