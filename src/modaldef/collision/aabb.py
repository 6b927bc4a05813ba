"""Axis-aligned bounding-box hierarchy: topology from the rest shape, boxes refit each step.

The tree owns no geometry (libigl style): :func:`build_tree` takes primitive boxes once and returns
the topology; :func:`refit` takes the primitives' current boxes and returns every node's box,
bottom-up one level at a time (van den Bergen's refit: the topology never changes, which stays good
because modal deformation is small); :func:`query_pairs` walks two trees at once.

Layout: a complete binary tree in heap order (node i has children 2i+1 and 2i+2; the 2^depth leaves
are the last nodes), built by median splits, with the leaves past the primitives left empty.  An
empty box is NaN: it overlaps nothing, and the refit's fmin/fmax skip it.  So a level is refit from
the one below with two strided slices, for one body or a stack of bodies sharing the topology, and
a refit costs a few numpy calls per level whatever the mesh.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AABBTree:
    """Complete binary tree over n_prims primitives in heap order, node 0 the root.

    depth: levels below the root; leaf_prim (2^depth,) the primitive of each leaf in order (-1:
    empty); leaf_faces (2^depth, 3) optional: for triangle primitives, the corners of each leaf's
    triangle (-1 rows for empty leaves), so leaf boxes come straight from the vertices.
    """

    depth: int
    leaf_prim: np.ndarray
    leaf_faces: np.ndarray | None = None

    @property
    def n_leaves(self) -> int:
        return 1 << self.depth

    @property
    def n_nodes(self) -> int:
        return 2 * self.n_leaves - 1

    @property
    def first_leaf(self) -> int:
        return self.n_leaves - 1

    def prim(self, nodes: np.ndarray) -> np.ndarray:
        """Primitive of each node (-1: internal or empty)."""
        j = nodes - self.first_leaf
        out = np.full(len(nodes), -1, np.int64)
        leaf = j >= 0
        out[leaf] = self.leaf_prim[j[leaf]]
        return out


def face_boxes(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi), each (n_faces, 3): the boxes of triangles `faces` (n_faces, 3) on `vertices`."""
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    return np.minimum(np.minimum(a, b), c), np.maximum(np.maximum(a, b), c)


def build_tree(lo: np.ndarray, hi: np.ndarray, faces: np.ndarray | None = None) -> AABBTree:
    """Topology by median splits of the box centres along the widest axis (one primitive per leaf).

    faces (n_prims, 3): the triangles, when the primitives are triangles (see :func:`refit_stack`)."""
    n = int(lo.shape[0])
    if n == 0:
        raise ValueError("cannot build an AABB tree over no primitives")
    depth = int(np.ceil(np.log2(n))) if n > 1 else 0
    centre = 0.5 * (lo + hi)
    leaf_prim = np.full(1 << depth, -1, np.int64)
    # each node of r levels holds at most 2^r primitives: ceil(n/2) go left, the rest right
    stack = [(0, np.arange(n), depth)]
    while stack:
        first, ids, r = stack.pop()
        if r == 0:
            leaf_prim[first] = ids[0]
            continue
        c = centre[ids]
        axis = int(np.argmax(c.max(axis=0) - c.min(axis=0)))
        half = (len(ids) + 1) // 2
        if half < len(ids):
            order = np.argpartition(c[:, axis], half - 1) if half > 0 else np.arange(len(ids))
        else:
            order = np.arange(len(ids))
        left, right = ids[order[:half]], ids[order[half:]]
        span = 1 << (r - 1)
        stack.append((first, left, r - 1))
        if len(right):
            stack.append((first + span, right, r - 1))
    leaf_faces = None
    if faces is not None:
        leaf_faces = np.where(leaf_prim[:, None] >= 0, np.asarray(faces)[np.maximum(leaf_prim, 0)], -1)
    return AABBTree(depth, leaf_prim, leaf_faces)


def _levels(tree: AABBTree, lo: np.ndarray, hi: np.ndarray):
    """Fill the internal levels of heap-ordered node boxes (..., n_nodes, 3) in place, bottom-up."""
    for d in range(tree.depth - 1, -1, -1):
        a, b = (1 << d) - 1, (1 << (d + 1)) - 1          # level d is [a, b), its children [b, 2b + 1)
        np.fmin(lo[..., b:2 * b + 1:2, :], lo[..., b + 1:2 * b + 1:2, :], out=lo[..., a:b, :])
        np.fmax(hi[..., b:2 * b + 1:2, :], hi[..., b + 1:2 * b + 1:2, :], out=hi[..., a:b, :])
    return lo, hi


def refit(tree: AABBTree, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Node boxes (n_nodes, 3) x 2 (heap order; NaN: empty) from the primitives' current boxes
    (n_prims, 3) x 2."""
    nlo = np.full((tree.n_nodes, 3), np.nan)
    nhi = np.full((tree.n_nodes, 3), np.nan)
    used = tree.leaf_prim >= 0
    f = tree.first_leaf
    nlo[f:][used] = lo[tree.leaf_prim[used]]
    nhi[f:][used] = hi[tree.leaf_prim[used]]
    return _levels(tree, nlo, nhi)


def leaf_boxes_stack(tree: AABBTree, vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Leaf boxes (n_stack, n_leaves, 3) x 2 of a stack of deformed copies (n_stack, n_verts, 3) of
    one triangle mesh (the tree built with its faces); an empty leaf reads a NaN vertex."""
    G, n = vertices.shape[0], vertices.shape[1]
    V = np.empty((G, n + 1, 3), vertices.dtype)
    V[:, :n] = vertices
    V[:, n] = np.nan
    F = np.where(tree.leaf_faces >= 0, tree.leaf_faces, n)
    a, b, c = V[:, F[:, 0]], V[:, F[:, 1]], V[:, F[:, 2]]
    return np.minimum(np.minimum(a, b), c), np.maximum(np.maximum(a, b), c)


def refit_stack(tree: AABBTree, vertices: np.ndarray, leaves=None) -> tuple[np.ndarray, np.ndarray]:
    """Node boxes (n_stack, n_nodes, 3) x 2 of a stack of deformed copies (n_stack, n_verts, 3) of one
    triangle mesh: the leaf boxes (:func:`leaf_boxes_stack`, or `leaves` if already made), then the
    levels."""
    llo, lhi = leaf_boxes_stack(tree, vertices) if leaves is None else leaves
    G = llo.shape[0]
    lo = np.empty((G, tree.n_nodes, 3), llo.dtype)
    hi = np.empty((G, tree.n_nodes, 3), lhi.dtype)
    f = tree.first_leaf
    lo[:, f:], hi[:, f:] = llo, lhi
    return _levels(tree, lo, hi)


def query_pairs(ta: AABBTree, boxes_a, tb: AABBTree, boxes_b, margin: float = 0.0):
    """Primitive pairs (ia (n,), ib (n,)) whose boxes overlap within `margin`, walking both trees
    breadth-first (the larger of two internal boxes is opened first)."""
    alo, ahi = boxes_a
    blo, bhi = boxes_b
    fa, fb = ta.first_leaf, tb.first_leaf
    i = np.zeros(1, np.int64)
    j = np.zeros(1, np.int64)
    out_a, out_b = [], []
    while len(i):
        # NaN (empty) boxes compare false: they drop out here
        ai_lo, ai_hi, bj_lo, bj_hi = alo[i], ahi[i], blo[j], bhi[j]
        keep = (ai_lo[:, 0] - margin <= bj_hi[:, 0]) & (bj_lo[:, 0] - margin <= ai_hi[:, 0])
        for k in (1, 2):
            keep &= (ai_lo[:, k] - margin <= bj_hi[:, k]) & (bj_lo[:, k] - margin <= ai_hi[:, k])
        i, j = i[keep], j[keep]
        if not len(i):
            break
        la, lb = i >= fa, j >= fb
        both = la & lb
        if np.any(both):
            out_a.append(ta.leaf_prim[i[both] - fa])
            out_b.append(tb.leaf_prim[j[both] - fb])
        da, db = ahi[i] - alo[i], bhi[j] - blo[j]
        size_a = da[:, 0] + da[:, 1] + da[:, 2]
        size_b = db[:, 0] + db[:, 1] + db[:, 2]
        open_a = ~la & (lb | (size_a >= size_b))
        open_b = ~both & ~open_a
        ia, ja = i[open_a], j[open_a]
        ib, jb = i[open_b], j[open_b]
        i = np.concatenate([2 * ia + 1, 2 * ia + 2, ib, ib])
        j = np.concatenate([ja, ja, 2 * jb + 1, 2 * jb + 2])
    if not out_a:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(out_a), np.concatenate(out_b)
