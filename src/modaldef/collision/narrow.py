"""Object-object narrow phase: vertex / triangle closest points, signed gaps, overlap normals.

For two bodies A and B, every render vertex of A near a triangle of B (from the AABB pairs) gets
its closest point on B; it is inside B when it lies behind B's surface there (the interpolated
vertex normal at the closest point, a pseudo-normal at edges and corners).  The contact normal of
a pair is the discrete gradient of the overlap volume: n = normalize(n_B(c) - n_A(v)), the
direction in which moving A out of B removes overlap fastest (for the overlapping volume V,
dV/dx_A = integral of n_A over the part of A's surface inside B = - integral of n_B over the part of
B's surface inside A, paper 3.4.2 "a normal based on their overlap"); a cluster's normal is the
area-weighted sum of its pairs' normals.  Vertices of B against triangles of A are treated the same
way and flipped, so both sides of an overlap vote.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def closest_point_triangle(p, a, b, c):
    """Closest points (n, 3) on triangles (a, b, c) (n, 3 each) to points p (n, 3), and their
    barycentric weights (n, 3) on (a, b, c) (Ericson, Real-Time Collision Detection 5.1.5)."""
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    n = len(p)
    w = np.zeros((n, 3))
    done = np.zeros(n, bool)

    def put(mask, wa, wb, wc):
        m = mask & ~done
        w[m, 0], w[m, 1], w[m, 2] = wa[m], wb[m], wc[m]
        done[m] = True

    one, zero = np.ones(n), np.zeros(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        put((d1 <= 0) & (d2 <= 0), one, zero, zero)
        put((d3 >= 0) & (d4 <= d3), zero, one, zero)
        t = d1 / (d1 - d3)
        put((vc <= 0) & (d1 >= 0) & (d3 <= 0), 1 - t, t, zero)
        put((d6 >= 0) & (d5 <= d6), zero, zero, one)
        t = d2 / (d2 - d6)
        put((vb <= 0) & (d2 >= 0) & (d6 <= 0), 1 - t, zero, t)
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        put((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), zero, 1 - t, t)
        den = va + vb + vc
        den = np.where(den == 0, 1.0, den)
        v, ww = vb / den, vc / den
        put(np.ones(n, bool), 1 - v - ww, v, ww)
    q = w[:, 0:1] * a + w[:, 1:2] * b + w[:, 2:3] * c
    return q, w


def vertex_face_incidence(faces: np.ndarray, n_verts: int) -> sp.csr_matrix:
    """(n_verts, n_faces) 0/1 incidence, for area-weighted vertex normals by one product."""
    rows = faces.ravel()
    cols = np.repeat(np.arange(len(faces)), 3)
    return sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_verts, len(faces)))


def normals(vertices: np.ndarray, faces: np.ndarray, incidence: sp.csr_matrix):
    """Face area vectors (n_faces, 3) (normal times twice the area) and unit vertex normals (n_verts, 3)."""
    tri = vertices[faces]
    fa = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    vn = incidence @ fa
    vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)
    return fa, vn


def vertex_face_gaps(verts_a, vn_a, area_a, verts_b, faces_b, vn_b, cand_vert, cand_face, margin):
    """For candidate (vertex of A, face of B) pairs: per vertex of A its closest point on B.

    Returns (vert (m,), face (m,), weights (m, 3) on face_b's corners, closest (m, 3), normal (m, 3),
    gap (m,), weight (m,)) for vertices within `margin` of B (gap < 0: inside B); the normal points
    from B to A (the direction A separates in) and the gap is measured along it.
    """
    if not len(cand_vert):
        return None
    key = np.unique(cand_vert * np.int64(len(faces_b)) + cand_face)
    cv, cf = key // len(faces_b), key % len(faces_b)
    p = verts_a[cv]
    tri = verts_b[faces_b[cf]]
    q, w = closest_point_triangle(p, tri[:, 0], tri[:, 1], tri[:, 2])
    d2 = np.einsum("ij,ij->i", p - q, p - q)
    # nearest face per vertex: sort by (vertex, distance), keep the first of each vertex
    order = np.lexsort((d2, cv))
    first = np.ones(len(order), bool)
    first[1:] = cv[order[1:]] != cv[order[:-1]]
    sel = order[first]
    cv, cf, w, q, d2 = cv[sel], cf[sel], w[sel], q[sel], d2[sel]
    p = verts_a[cv]
    nb = np.einsum("ij,ijk->ik", w, vn_b[faces_b[cf]])
    nb /= np.maximum(np.linalg.norm(nb, axis=1, keepdims=True), 1e-300)
    inside = np.einsum("ij,ij->i", p - q, nb) < 0
    n = nb - vn_a[cv]
    nn = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(nn > 1e-12, n / np.maximum(nn, 1e-300), nb)
    dist = np.sqrt(d2)
    gap = np.where(inside, -dist, dist)
    near = gap < margin
    if not np.any(near):
        return None
    return cv[near], cf[near], w[near], q[near], n[near], gap[near], area_a[cv[near]]
