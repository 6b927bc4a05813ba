"""Picking: ray-triangle hits and nearest surface points, checked against slow obvious versions."""
from __future__ import annotations

import numpy as np
import pytest

from modaldef.viewer.picking import (SurfacePoint, closest_point_on_triangles, nearest_surface_point,
                                     ray_point_distance, ray_triangles, vertex_faces)

SQUARE = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
SQUARE_FACES = np.array([[0, 1, 2], [0, 2, 3]])


def test_ray_hits_the_square_where_it_should():
    face, t, bary = ray_triangles([0.25, 0.75, 2.0], [0, 0, -1], SQUARE, SQUARE_FACES)
    assert face == 1 and t == pytest.approx(2.0)
    p = SurfacePoint(face, bary).position(SQUARE, SQUARE_FACES)
    np.testing.assert_allclose(p, [0.25, 0.75, 0.0], atol=1e-12)
    assert bary.sum() == pytest.approx(1.0) and (bary >= 0).all()


def test_ray_misses_and_hits_from_behind():
    assert ray_triangles([2.0, 2.0, 1.0], [0, 0, -1], SQUARE, SQUARE_FACES) is None   # beside it
    assert ray_triangles([0.5, 0.2, 1.0], [0, 0, 1], SQUARE, SQUARE_FACES) is None    # pointing away
    assert ray_triangles([0.5, 0.2, -1.0], [0, 0, 1], SQUARE, SQUARE_FACES) is not None  # back face


def slow_ray_hits(o, d, v, f):
    """Every hit (t, face) by plane intersection + same-side tests, one face at a time (slow, obvious)."""
    hits = []
    for i, (a, b, c) in enumerate(v[f]):
        n = np.cross(b - a, c - a)
        den = n @ d
        if abs(den) < 1e-15:
            continue
        t = n @ (a - o) / den
        p = o + t * d
        inside = all(np.cross(q1 - q0, p - q0) @ n >= -1e-12 for q0, q1 in ((a, b), (b, c), (c, a)))
        if t > 0 and inside:
            hits.append((t, i))
    return sorted(hits)


def test_first_hit_is_the_nearest(blob_model):
    v, f = blob_model.render_vertices, blob_model.render_faces
    rng = np.random.default_rng(1)
    for _ in range(5):
        o = rng.normal(size=3)
        o *= 1.5 / np.linalg.norm(o)
        d = -o + rng.normal(size=3) * 0.05
        d /= np.linalg.norm(d)
        ref = slow_ray_hits(o, d, v, f)
        got = ray_triangles(o, d, v, f)
        assert len(ref) >= 2 and got is not None       # through a closed surface: in and out
        face, t, bary = got
        assert face == ref[0][1] and t == pytest.approx(ref[0][0])
        np.testing.assert_allclose(SurfacePoint(face, bary).position(v, f), o + t * d, atol=1e-9)


def brute_closest(p, tri):
    """Closest point by dense sampling of the triangle (slow, obvious)."""
    s = np.linspace(0, 1, 201)
    u, w = np.meshgrid(s, s)
    keep = u + w <= 1
    b = np.stack([1 - u[keep] - w[keep], u[keep], w[keep]], 1)
    pts = b @ tri
    return pts[np.argmin(np.linalg.norm(pts - p, axis=1))]


def test_closest_point_matches_sampling():
    rng = np.random.default_rng(3)
    for _ in range(40):
        tri = rng.normal(size=(3, 3))
        p = rng.normal(size=3) * 2
        got, bary = closest_point_on_triangles(p, tri[None])
        ref = brute_closest(p, tri)
        assert np.linalg.norm(got[0] - p) <= np.linalg.norm(ref - p) + 1e-9
        assert np.linalg.norm(got[0] - ref) < 2e-2
        np.testing.assert_allclose(bary[0] @ tri, got[0], atol=1e-12)
        assert (bary[0] >= -1e-12).all() and bary[0].sum() == pytest.approx(1.0)


def test_nearest_surface_point_on_the_blob(blob_model):
    v, f = blob_model.render_vertices, blob_model.render_faces
    vf = vertex_faces(f, len(v))
    rng = np.random.default_rng(0)
    for i in rng.choice(len(f), 10, replace=False):
        b = rng.dirichlet([1, 1, 1])
        on = b @ v[f[i]]
        sp, dist = nearest_surface_point(on, v, f, vf)
        assert dist < 1e-9
        np.testing.assert_allclose(sp.position(v, f), on, atol=1e-9)


def test_vertex_faces_lists_each_incidence_once():
    indptr, ids = vertex_faces(SQUARE_FACES, 4)
    assert [sorted(ids[indptr[v]:indptr[v + 1]].tolist()) for v in range(4)] == [[0, 1], [0], [0, 1], [1]]


def test_ray_point_distance():
    d, t = ray_point_distance([0, 0, 0], [0, 0, 2], np.array([[1.0, 0, 5], [0, 0, -3]]))
    np.testing.assert_allclose(d, [1.0, 3.0])
    np.testing.assert_allclose(t, [5.0, -3.0])
