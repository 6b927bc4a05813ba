"""Object-object narrow phase against closed forms: signed distances to a coarse box."""
from __future__ import annotations

import numpy as np

from modaldef.collision.narrow import Surface, surface_topology, vertex_face_gaps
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
    V, F = _box_surface()
    nb = surface_topology(F, len(V)).neighbours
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
    surf = Surface(V, surface_topology(F, len(V)))
    n = len(p)
    cand_v = np.repeat(np.arange(n), len(F))
    cand_f = np.tile(np.arange(len(F)), n)
    v, f, w, q, nrm, sn, gap = vertex_face_gaps(p, surf, cand_v, cand_f, margin)
    exact = _box_signed_distance(p[v])
    assert np.allclose(gap, exact, atol=1e-12)
    # every point within the margin is reported, and none beyond it
    assert set(v.tolist()) == set(np.nonzero(_box_signed_distance(p) < margin)[0].tolist())


def test_faces_far_from_a_vertex_do_not_make_it_deep():
    # the candidate pairs come from face boxes: a big face of A may pair this vertex with faces of B
    # on the far side only; behind their plane it would read as ~0.2 m deep.  It is 5 mm deep.
    V, F = _box_surface()
    surf = Surface(V, surface_topology(F, len(V)))
    far = np.nonzero(np.all(V[F][:, :, 0] < -HALF + 1e-9, axis=1))[0]          # the -x side
    p = np.array([[HALF - 0.005, 0.01, 0.02]])                                  # just inside +x
    r = vertex_face_gaps(p, surf, np.zeros(len(far), np.int64), far, 0.01)
    assert r is not None and np.isclose(r[6][0], -0.005, atol=1e-12)
    # and a point outside, next to the +x side, paired only with the -x side: not a contact
    r = vertex_face_gaps(p + [0.01, 0, 0], surf, np.zeros(len(far), np.int64), far, 0.002)
    assert r is None


def test_surface_normals_on_demand_match_the_whole_mesh_sums():
    V, F = _box_surface()
    rng = np.random.default_rng(6)
    V = V + 0.01 * rng.normal(size=V.shape)
    surf = Surface(V, surface_topology(F, len(V)))
    fa = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    vn = np.zeros_like(V)
    area = np.zeros(len(V))
    for k in range(3):
        np.add.at(vn, F[:, k], fa)
        np.add.at(area, F[:, k], np.linalg.norm(fa, axis=1) / 6.0)
    vn /= np.linalg.norm(vn, axis=1, keepdims=True)
    ids = np.array([0, 5, 7, len(V) - 1])
    assert np.allclose(surf.vertex_normals(ids), vn[ids]) and np.allclose(surf.vertex_areas(ids), area[ids])
    # angle-weighted normals of a flat-faced corner point along its diagonal (undeformed box)
    flat = Surface(_box_surface()[0], surface_topology(F, len(V)))
    corner = int(np.argmax(np.sum(_box_surface()[0], axis=1)))
    assert np.allclose(flat.vertex_pseudo(np.array([corner])), np.ones(3) / np.sqrt(3))
