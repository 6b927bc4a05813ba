"""Object-object narrow phase: vertex / triangle closest points, signed gaps, overlap normals.

For two bodies A and B, every render vertex of A near a triangle of B (from the AABB pairs) gets
its closest point on B; it is inside B when it lies behind B's surface there, judged by the
pseudo-normal of the feature the closest point lies on (Baerentzen & Aanaes 2005): the face normal
inside a face, the sum of the two face normals on an edge, the angle-weighted normal at a vertex.
With these the sign is exact for a closed surface (an interpolated vertex normal is not, in general,
at edges and corners).  The contact normal of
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


def edge_neighbours(faces: np.ndarray) -> np.ndarray:
    """(n_faces, 3) int64: the face across the edge opposite each corner (-1 on a boundary edge)."""
    n = len(faces)
    a = np.roll(faces, -1, axis=1).ravel()          # edge opposite corner k: (k+1, k+2)
    b = np.roll(faces, -2, axis=1).ravel()
    key = np.minimum(a, b) * np.int64(faces.max() + 1) + np.maximum(a, b)
    slot = np.arange(3 * n)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    out = np.full(3 * n, -1, np.int64)
    same = np.nonzero(ks[1:] == ks[:-1])[0]
    i, j = order[same], order[same + 1]
    out[i], out[j] = slot[j] // 3, slot[i] // 3
    return out.reshape(n, 3)


def pseudo_normals(vertices: np.ndarray, faces: np.ndarray, face_area: np.ndarray):
    """Unit face normals (n_faces, 3) and angle-weighted unit vertex normals (n_verts, 3), from the
    face area vectors (normal times twice the area)."""
    fn = face_area / np.maximum(np.linalg.norm(face_area, axis=1, keepdims=True), 1e-300)
    tri = vertices[faces]
    vn = np.zeros((len(vertices), 3))
    for k in range(3):
        e1 = tri[:, (k + 1) % 3] - tri[:, k]
        e2 = tri[:, (k + 2) % 3] - tri[:, k]
        ang = np.arctan2(np.linalg.norm(np.cross(e1, e2), axis=1), np.einsum("ij,ij->i", e1, e2))
        for c in range(3):
            vn[:, c] += np.bincount(faces[:, k], ang * fn[:, c], minlength=len(vertices))
    vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)
    return fn, vn


def inside_sign_normals(w: np.ndarray, face: np.ndarray, faces: np.ndarray, face_normals: np.ndarray,
                        vertex_pseudo: np.ndarray, neighbours: np.ndarray) -> np.ndarray:
    """(m, 3) pseudo-normals at closest points with barycentric weights w (m, 3) on `face` (m,):
    the closest-point routine writes exact zeros outside the feature it lands on."""
    zero = w == 0.0
    nz = zero.sum(axis=1)
    out = face_normals[face].copy()
    e = np.nonzero(nz == 1)[0]
    if len(e):
        k = np.argmax(zero[e], axis=1)
        other = neighbours[face[e], k]
        out[e] += np.where((other >= 0)[:, None], face_normals[np.maximum(other, 0)], face_normals[face[e]])
    v = np.nonzero(nz == 2)[0]
    if len(v):
        k = np.argmax(~zero[v], axis=1)
        out[v] = vertex_pseudo[faces[face[v], k]]
    return out


def _nearest(p, cv, cf, verts_b, faces_b):
    """For (vertex, face) pairs: per vertex the nearest face's (vertex ids, faces, weights, closest
    points, squared distances)."""
    tri = verts_b[faces_b[cf]]
    q, w = closest_point_triangle(p[cv], tri[:, 0], tri[:, 1], tri[:, 2])
    d = p[cv] - q
    d2 = np.einsum("ij,ij->i", d, d)
    # nearest face per vertex: sort by (vertex, distance), keep the first of each vertex
    order = np.lexsort((d2, cv))
    first = np.ones(len(order), bool)
    first[1:] = cv[order[1:]] != cv[order[:-1]]
    sel = order[first]
    return cv[sel], cf[sel], w[sel], q[sel], d2[sel]


def vertex_face_gaps(verts_a, vn_a, area_a, verts_b, faces_b, vn_b, cand_vert, cand_face, margin,
                     pseudo_b=None, chunk: int = 1 << 20):
    """For candidate (vertex of A, face of B) pairs: per vertex of A its closest point on B.

    pseudo_b: (face unit normals, angle-weighted vertex normals, edge neighbours) of B for the
    inside test (None: the interpolated vertex normal, inexact at edges and corners).  The
    candidates come from face boxes, so a vertex's nearest candidate need not be its nearest point
    on B: a vertex that reads as inside and further than `margin` from every candidate (truly deep,
    or behind the plane of a far face while its own near faces were not asked) is measured again
    against all of B's faces.

    Returns (vert (m,), face (m,), weights (m, 3) on face_b's corners, closest (m, 3), normal (m, 3),
    gap (m,), weight (m,)) for vertices within `margin` of B (gap < 0: inside B); the normal points
    from B to A (the direction A separates in) and the gap is measured along it.
    """
    if not len(cand_vert):
        return None
    nf = len(faces_b)
    key = np.unique(cand_vert * np.int64(nf) + cand_face)
    cv, cf, w, q, d2 = _nearest(verts_a, key // nf, key % nf, verts_b, faces_b)

    def inside_of(cv, cf, w, q):
        if pseudo_b is None:
            sn = np.einsum("ij,ijk->ik", w, vn_b[faces_b[cf]])
        else:
            sn = inside_sign_normals(w, cf, faces_b, *pseudo_b)
        return np.einsum("ij,ij->i", verts_a[cv] - q, sn) < 0

    inside = inside_of(cv, cf, w, q)
    deep = np.nonzero(inside & (d2 > margin * margin))[0]
    if len(deep):
        # measure the deep ones against every face (in chunks of `chunk` pairs)
        per = max(1, chunk // nf)
        parts = []
        for s in range(0, len(deep), per):
            ids = cv[deep[s:s + per]]
            parts.append(_nearest(verts_a, np.repeat(ids, nf), np.tile(np.arange(nf), len(ids)),
                                  verts_b, faces_b))
        dv, dfc, dw, dq, dd2 = (np.concatenate(x) for x in zip(*parts))
        cf[deep], w[deep], q[deep], d2[deep] = dfc, dw, dq, dd2
        inside[deep] = inside_of(dv, dfc, dw, dq)
    nb = np.einsum("ij,ijk->ik", w, vn_b[faces_b[cf]])
    nb /= np.maximum(np.linalg.norm(nb, axis=1, keepdims=True), 1e-300)
    n = nb - vn_a[cv]
    nn = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(nn > 1e-12, n / np.maximum(nn, 1e-300), nb)
    dist = np.sqrt(d2)
    gap = np.where(inside, -dist, dist)
    near = gap < margin
    if not np.any(near):
        return None
    return cv[near], cf[near], w[near], q[near], n[near], gap[near], area_a[cv[near]]
