"""Object-object narrow phase: vertex / triangle closest points, signed gaps, overlap normals.

For two bodies A and B, every render vertex of A near a triangle of B (from the AABB pairs) gets
its closest point on B; it is inside B when it lies behind B's surface there, judged by the
pseudo-normal of the feature the closest point lies on (Baerentzen & Aanaes 2005): the face normal
inside a face, the sum of the two face normals on an edge, the angle-weighted normal at a vertex.
With these the sign is exact for a closed surface (an interpolated vertex normal is not, in general,
at edges and corners).  The contact normal of a pair is the discrete gradient of the overlap volume: n = normalize(n_B(c) - n_A(v)), the
direction in which moving A out of B removes overlap fastest (for the overlapping volume V,
dV/dx_A = integral of n_A over the part of A's surface inside B = - integral of n_B over the part of
B's surface inside A, paper 3.4.2 "a normal based on their overlap"); a cluster's normal is the
area-weighted sum of its pairs' normals.  Vertices of B against triangles of A are treated the same
way and flipped, so both sides of an overlap vote.

Per-vertex quantities (normals, areas, pseudo-normals) of a deformed surface are computed only for
the vertices a query touches (:class:`Surface`, from the one-ring of each vertex), not for the
whole mesh every step.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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


@dataclass(frozen=True)
class SurfaceTopology:
    """Frozen connectivity of a closed triangle surface: faces (n_faces, 3); neighbours (n_faces, 3)
    the face across the edge opposite each corner (-1 on a boundary); the one-ring of each vertex as
    CSR, ring_ptr (n_verts + 1,) into ring_face and ring_corner (3 n_faces,) (the face and the
    vertex's corner in it)."""

    faces: np.ndarray
    neighbours: np.ndarray
    ring_ptr: np.ndarray
    ring_face: np.ndarray
    ring_corner: np.ndarray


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


def surface_topology(faces: np.ndarray, n_verts: int) -> SurfaceTopology:
    """Neighbours and one-rings of `faces` over n_verts vertices."""
    faces = np.asarray(faces, np.int64)
    flat = faces.ravel()
    order = np.argsort(flat, kind="stable")
    ptr = np.zeros(n_verts + 1, np.int64)
    ptr[1:] = np.cumsum(np.bincount(flat, minlength=n_verts))
    return SurfaceTopology(faces, edge_neighbours(faces), ptr, order // 3, order % 3)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (n, 3) arrays (np.cross is several times slower for these)."""
    out = np.empty(a.shape)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.sqrt(np.einsum("ij,ij->i", v, v)), 1e-300)[:, None]


class Surface:
    """One deformed state of a closed surface: vertices (n_verts, 3) on a :class:`SurfaceTopology`.
    Face area vectors (normal times twice the area) and per-vertex quantities only for the faces
    and vertices asked, each computed once (both sides of a body pair ask for many of the same)."""

    def __init__(self, vertices: np.ndarray, topology: SurfaceTopology):
        self.vertices = vertices
        self.topology = topology
        nf, nv = len(topology.faces), len(vertices)
        self._area = np.empty((nf, 3))
        self._have = np.zeros(nf, bool)
        self._vn = np.empty((nv, 3))          # unit area-weighted vertex normals
        self._va = np.empty(nv)               # a third of the incident faces' areas
        self._have_v = np.zeros(nv, bool)

    def face_area(self, f: np.ndarray) -> np.ndarray:
        """(len(f), 3) area vectors of faces f (each computed once)."""
        need = f[~self._have[f]]
        if len(need):
            need = np.unique(need)
            F, V = self.topology.faces[need], self.vertices
            a = V[F[:, 0]]
            self._area[need] = _cross(V[F[:, 1]] - a, V[F[:, 2]] - a)
            self._have[need] = True
        return self._area[f]

    def face_normals(self, f: np.ndarray) -> np.ndarray:
        return _unit(self.face_area(f))

    def _ring(self, ids: np.ndarray):
        t = self.topology
        start, count = t.ring_ptr[ids], t.ring_ptr[ids + 1] - t.ring_ptr[ids]
        seg = np.repeat(np.arange(len(ids)), count)
        pos = np.arange(len(seg)) - np.repeat(np.cumsum(count) - count, count) + np.repeat(start, count)
        return seg, t.ring_face[pos], t.ring_corner[pos]

    @staticmethod
    def _sum(seg, vals, n):
        out = np.zeros((n, vals.shape[1]))
        np.add.at(out, seg, vals)
        return out

    def _vertex_data(self, ids: np.ndarray) -> None:
        need = ids[~self._have_v[ids]]
        if not len(need):
            return
        need = np.unique(need)
        seg, f, _ = self._ring(need)
        fa = self.face_area(f)
        vn = self._sum(seg, fa, len(need))
        self._vn[need] = _unit(vn)
        self._va[need] = np.bincount(seg, np.sqrt(np.einsum("ij,ij->i", fa, fa)), minlength=len(need)) / 6.0
        self._have_v[need] = True

    def vertex_normals(self, ids: np.ndarray) -> np.ndarray:
        """(len(ids), 3) area-weighted unit normals."""
        self._vertex_data(ids)
        return self._vn[ids]

    def vertex_areas(self, ids: np.ndarray) -> np.ndarray:
        """(len(ids),) a third of the incident faces' areas."""
        self._vertex_data(ids)
        return self._va[ids]

    def vertex_pseudo(self, ids: np.ndarray) -> np.ndarray:
        """(len(ids), 3) angle-weighted unit normals (the pseudo-normals of the vertices)."""
        seg, f, k = self._ring(ids)
        F, V = self.topology.faces, self.vertices
        p = V[F[f, k]]
        e1 = V[F[f, (k + 1) % 3]] - p
        e2 = V[F[f, (k + 2) % 3]] - p
        fa = self.face_area(f)
        na = np.sqrt(np.einsum("ij,ij->i", fa, fa))
        ang = np.arctan2(na, np.einsum("ij,ij->i", e1, e2))
        fn = fa / np.maximum(na, 1e-300)[:, None]
        return _unit(self._sum(seg, ang[:, None] * fn, len(ids)))

    def pseudo_normals(self, w: np.ndarray, face: np.ndarray) -> np.ndarray:
        """(m, 3) pseudo-normals at points with barycentric weights w (m, 3) on `face` (m,): the
        closest-point routine writes exact zeros outside the feature a point lands on."""
        zero = w == 0.0
        nz = zero.sum(axis=1)
        out = self.face_normals(face)
        e = np.nonzero(nz == 1)[0]
        if len(e):
            k = np.argmax(zero[e], axis=1)
            other = self.topology.neighbours[face[e], k]
            out[e] += np.where((other >= 0)[:, None], self.face_normals(np.maximum(other, 0)), out[e])
        v = np.nonzero(nz == 2)[0]
        if len(v):
            k = np.argmax(~zero[v], axis=1)
            out[v] = self.vertex_pseudo(self.topology.faces[face[v], k])
        return out

    def interpolated_normals(self, w: np.ndarray, face: np.ndarray) -> np.ndarray:
        """(m, 3) unit vertex normals interpolated at barycentric w (m, 3) on `face` (m,)."""
        F = self.topology.faces[face]
        vn = self.vertex_normals(F.ravel()).reshape(len(face), 3, 3)
        return _unit(np.einsum("ij,ijk->ik", w, vn))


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


def vertex_face_gaps(points_a: np.ndarray, surf_b: Surface, cand_vert, cand_face, margin: float,
                     chunk: int = 1 << 20):
    """For candidate (point of A, face of B) pairs: per point its closest point on B.

    The candidates come from face boxes, so a point's nearest candidate need not be its nearest
    point on B: a point that reads as inside and further than `margin` from every candidate (truly
    deep, or behind the plane of a far face while its own near faces were not asked) is measured
    again against all of B's faces (in chunks of `chunk` pairs).

    Returns (point (m,), face (m,), weights (m, 3) on the face's corners, closest (m, 3), B's
    interpolated unit normal there (m, 3), B's unit pseudo-normal there (m, 3), gap (m,)) for the
    points within `margin` of B (gap < 0: inside B, by the pseudo-normal), or None.
    """
    if not len(cand_vert):
        return None
    faces_b, verts_b = surf_b.topology.faces, surf_b.vertices
    nf = len(faces_b)
    key = np.unique(cand_vert * np.int64(nf) + cand_face)
    cv, cf, w, q, d2 = _nearest(points_a, key // nf, key % nf, verts_b, faces_b)

    def sign_normals(cv, cf, w, q):
        return surf_b.pseudo_normals(w, cf)

    sn = sign_normals(cv, cf, w, q)
    inside = np.einsum("ij,ij->i", points_a[cv] - q, sn) < 0
    deep = np.nonzero(inside & (d2 > margin * margin))[0]
    if len(deep):
        per = max(1, chunk // nf)
        parts = []
        for s in range(0, len(deep), per):
            ids = cv[deep[s:s + per]]
            parts.append(_nearest(points_a, np.repeat(ids, nf), np.tile(np.arange(nf), len(ids)),
                                  verts_b, faces_b))
        dv, dfc, dw, dq, dd2 = (np.concatenate(x) for x in zip(*parts))
        cf[deep], w[deep], q[deep], d2[deep] = dfc, dw, dq, dd2
        sn[deep] = sign_normals(dv, dfc, dw, dq)
        inside[deep] = np.einsum("ij,ij->i", points_a[dv] - dq, sn[deep]) < 0
    dist = np.sqrt(d2)
    gap = np.where(inside, -dist, dist)
    near = np.nonzero(gap < margin)[0]
    if not len(near):
        return None
    cv, cf, w, q, gap, sn = cv[near], cf[near], w[near], q[near], gap[near], sn[near]
    sn /= np.maximum(np.linalg.norm(sn, axis=1, keepdims=True), 1e-300)
    return cv, cf, w, q, surf_b.interpolated_normals(w, cf), sn, gap
