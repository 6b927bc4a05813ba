"""Object-object narrow phase against closed forms: signed distances to a coarse box."""
from __future__ import annotations

import numpy as np

from modaldef.collision.narrow import (edge_neighbours, normals, pseudo_normals, vertex_face_gaps,
                                       vertex_face_incidence)
from modaldef.mesh.embedding import boundary_faces
from modaldef.mesh.shapes import make_shape

HALF = 0.1


def _box_surface():
    m = make_shape("box:0.2,0.2,0.2:2,2,2")
    faces = boundary_faces(m.tets)
    used = np.unique(faces)
    remap = np.full(len(m.nodes), -1)
    remap[used] = np.arange(len(used))
    return m.nodes[used] - m.nodes[used].mean(axis=0), remap[faces]


def _box_signed_distance(p):
    """Exact signed distance to the axis-aligned cube of half-size HALF (negative inside)."""
    q = np.abs(p) - HALF
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(q.max(axis=1), 0.0)
    return outside + inside


def test_edge_neighbours_are_mutual_on_a_closed_surface():
    _, F = _box_surface()
    nb = edge_neighbours(F)
    assert np.all(nb >= 0)
    for f in range(len(F)):
        for k in range(3):
            g = nb[f, k]
            edge = {F[f, (k + 1) % 3], F[f, (k + 2) % 3]}
            assert edge <= set(F[g].tolist()) and f in nb[g]


def test_vertex_gaps_match_the_exact_signed_distance_near_edges_and_corners():
    # points within the margin of the surface, crowded at the corners and edges, where interpolated
    # vertex normals misjudge inside and outside
    V, F = _box_surface()
    rng = np.random.default_rng(5)
    margin = 0.01
    corner = np.sign(rng.normal(size=(300, 3))) * HALF
    edge = corner * np.where(rng.integers(0, 3, size=(300, 1)) == np.arange(3), rng.uniform(-1, 1, (300, 3)), 1.0)
    p = np.concatenate([corner, edge]) + rng.uniform(-margin, margin, size=(600, 3))
    fa, vn = normals(V, F, vertex_face_incidence(F, len(V)))
    pseudo = pseudo_normals(V, F, fa) + (edge_neighbours(F),)
    n = len(p)
    cand_v = np.repeat(np.arange(n), len(F))
    cand_f = np.tile(np.arange(len(F)), n)
    # the point set plays body A's vertices (its own normals do not enter the gap)
    r = vertex_face_gaps(p, np.zeros((n, 3)), np.ones(n), V, F, vn, cand_v, cand_f, margin, pseudo)
    v, f, w, q, nrm, gap, wt = r
    exact = _box_signed_distance(p[v])
    assert np.allclose(gap, exact, atol=1e-12)
    # every point within the margin is reported, and none beyond it
    assert set(v.tolist()) == set(np.nonzero(_box_signed_distance(p) < margin)[0].tolist())


def test_faces_far_from_a_vertex_do_not_make_it_deep():
    # the candidate pairs come from face boxes: a big face of A may pair this vertex with faces of B
    # on the far side only; behind their plane it would read as ~0.2 m deep.  It is 5 mm deep.
    V, F = _box_surface()
    fa, vn = normals(V, F, vertex_face_incidence(F, len(V)))
    pseudo = pseudo_normals(V, F, fa) + (edge_neighbours(F),)
    far = np.nonzero(np.all(V[F][:, :, 0] < -HALF + 1e-9, axis=1))[0]          # the -x side
    p = np.array([[HALF - 0.005, 0.01, 0.02]])                                  # just inside +x
    r = vertex_face_gaps(p, np.zeros((1, 3)), np.ones(1), V, F, vn, np.zeros(len(far), np.int64), far,
                         0.01, pseudo)
    assert r is not None and np.isclose(r[5][0], -0.005, atol=1e-12)
    # and a point outside, next to the +x side, paired only with the -x side: not a contact
    r = vertex_face_gaps(p + [0.01, 0, 0], np.zeros((1, 3)), np.ones(1), V, F, vn, np.zeros(len(far), np.int64),
                         far, 0.002, pseudo)
    assert r is None
