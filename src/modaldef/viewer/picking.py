"""Picking on the deformed render surface: rays and points in, surface points out.

viser reports a click as a ray and a drag start as a world hit point; these functions turn
either into a *surface point*: a render face and barycentric weights, which names the same
material point however the object deforms.  Arrays in, arrays out; nothing is mutated.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SurfacePoint:
    """A material point on the render surface: face `face` at barycentric weights `bary` (3,)."""

    face: int
    bary: np.ndarray

    def vertex_ids(self, faces: np.ndarray) -> np.ndarray:
        """(3,) render-vertex ids of the face."""
        return faces[self.face]

    def position(self, vert_pos: np.ndarray, faces: np.ndarray) -> np.ndarray:
        """(3,) position of the point on a surface with vertices `vert_pos` (n_verts, 3)."""
        return self.bary @ vert_pos[faces[self.face]]


def ray_triangles(origin, direction, vert_pos: np.ndarray, faces: np.ndarray) -> tuple[int, float, np.ndarray] | None:
    """First hit of a ray with a triangle mesh (Moller-Trumbore over all faces, both sides).

    origin, direction (3,); vert_pos (n_verts, 3); faces (n_faces, 3).  Returns (face, t, bary (3,))
    with the hit at origin + t * direction (t > 0), or None when the ray misses.
    """
    o = np.asarray(origin, np.float64)
    d = np.asarray(direction, np.float64)
    d = d / max(np.linalg.norm(d), 1e-300)
    tri = np.asarray(vert_pos, np.float64)[faces]  # (n_faces, 3, 3)
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-14 * (np.einsum("ij,ij->i", e1, e1) + 1e-300)
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = o - tri[:, 0]
    u = np.einsum("ij,ij->i", s, p) * inv
    qv = np.cross(s, e1)
    v = (qv @ d) * inv
    t = np.einsum("ij,ij->i", e2, qv) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    if not hit.any():
        return None
    idx = np.flatnonzero(hit)
    k = idx[np.argmin(t[idx])]
    return int(k), float(t[k]), np.array([1.0 - u[k] - v[k], u[k], v[k]])


def closest_point_on_triangles(p, tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest points to `p` (3,) on triangles `tri` (m, 3, 3): (points (m, 3), bary (m, 3)).

    Ericson's region tests (Real-Time Collision Detection, 5.1.5), vectorized.
    """
    p = np.asarray(p, np.float64)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp, cp = p - b, p - c
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    m = len(tri)
    bary = np.zeros((m, 3))
    done = np.zeros(m, bool)

    def put(mask, w):
        nonlocal done
        mask = mask & ~done
        bary[mask] = w[mask] if np.ndim(w) == 2 else w
        done |= mask

    with np.errstate(divide="ignore", invalid="ignore"):
        put((d1 <= 0) & (d2 <= 0), np.array([1.0, 0, 0]))
        put((d3 >= 0) & (d4 <= d3), np.array([0.0, 1, 0]))
        put((d6 >= 0) & (d5 <= d6), np.array([0.0, 0, 1]))
        t = d1 / (d1 - d3)
        put((vc <= 0) & (d1 >= 0) & (d3 <= 0), np.stack([1 - t, t, 0 * t], 1))
        t = d2 / (d2 - d6)
        put((vb <= 0) & (d2 >= 0) & (d6 <= 0), np.stack([1 - t, 0 * t, t], 1))
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        put((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), np.stack([0 * t, 1 - t, t], 1))
        den = va + vb + vc
        v, w = vb / den, vc / den
        put(np.ones(m, bool), np.stack([1 - v - w, v, w], 1))
    bary = np.nan_to_num(bary, nan=1.0 / 3.0)
    return np.einsum("ij,ijk->ik", bary, tri), bary


def nearest_surface_point(p, vert_pos: np.ndarray, faces: np.ndarray, vert_faces=None,
                          n_candidates: int = 16) -> tuple[SurfacePoint, float]:
    """The surface point nearest to `p` (3,) and its distance.

    Candidates are the faces around the `n_candidates` nearest vertices (`vert_faces`: a CSR-like
    (indptr, face_ids) vertex-to-face map from :func:`vertex_faces`; built here when None).
    """
    p = np.asarray(p, np.float64)
    vert_pos = np.asarray(vert_pos, np.float64)
    if vert_faces is None:
        vert_faces = vertex_faces(faces, len(vert_pos))
    indptr, face_ids = vert_faces
    d2 = np.einsum("ij,ij->i", vert_pos - p, vert_pos - p)
    k = min(n_candidates, len(vert_pos))
    near = np.argpartition(d2, k - 1)[:k]
    cand = np.unique(np.concatenate([face_ids[indptr[v]:indptr[v + 1]] for v in near]))
    if len(cand) == 0:
        raise ValueError("the render surface has no faces around the picked point")
    pts, bary = closest_point_on_triangles(p, vert_pos[faces[cand]])
    dist = np.linalg.norm(pts - p, axis=1)
    j = int(np.argmin(dist))
    return SurfacePoint(int(cand[j]), bary[j]), float(dist[j])


def vertex_faces(faces: np.ndarray, n_verts: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertex-to-face map: (indptr (n_verts+1,), face_ids) with vertex v's faces in face_ids[indptr[v]:indptr[v+1]]."""
    flat = np.asarray(faces, np.int64).ravel()
    order = np.argsort(flat, kind="stable")
    counts = np.bincount(flat, minlength=n_verts)
    indptr = np.concatenate([[0], np.cumsum(counts)])
    return indptr, order // 3


def ray_point_distance(origin, direction, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distances of `points` (m, 3) from a ray, and their parameters t along the unit direction."""
    o = np.asarray(origin, np.float64)
    d = np.asarray(direction, np.float64)
    d = d / max(np.linalg.norm(d), 1e-300)
    rel = np.asarray(points, np.float64).reshape(-1, 3) - o
    t = rel @ d
    perp = rel - np.maximum(t, 0.0)[:, None] * d
    return np.linalg.norm(perp, axis=1), t
