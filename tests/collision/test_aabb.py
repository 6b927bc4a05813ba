"""AABB tree (build once, refit), closest points and clustering against slow, obvious references."""
from __future__ import annotations

import numpy as np

from modaldef.collision.aabb import build_tree, face_boxes, query_pairs, refit, refit_stack
from modaldef.collision.cluster import cluster
from modaldef.collision.narrow import closest_point_triangle
from modaldef.mesh.shapes import make_shape
from modaldef.mesh.embedding import boundary_faces


def _surface(spec):
    m = make_shape(spec)
    faces = boundary_faces(m.tets)
    return m.nodes, faces


def test_tree_query_matches_brute_force_after_refit():
    rng = np.random.default_rng(1)
    Va, Fa = _surface("sphere:0.5:4")
    Vb, Fb = Va + [0.8, 0.1, 0.0], Fa
    ta = build_tree(*face_boxes(Va, Fa))
    tb = build_tree(*face_boxes(Vb, Fb))
    # deform both, refit (topology unchanged), query
    Va2 = Va * (1 + 0.05 * rng.normal(size=Va.shape))
    Vb2 = Vb + 0.02 * rng.normal(size=Vb.shape)
    ba, bb = face_boxes(Va2, Fa), face_boxes(Vb2, Fb)
    na, nb = refit(ta, *ba), refit(tb, *bb)
    # every node box contains its children's boxes (empty ones are NaN), the root holds the mesh
    inner = np.arange(ta.first_leaf)
    for child in (2 * inner + 1, 2 * inner + 2):
        full = ~np.isnan(na[0][child, 0])
        assert np.all(na[0][inner[full]] <= na[0][child[full]] + 1e-15)
        assert np.all(na[1][inner[full]] >= na[1][child[full]] - 1e-15)
    assert np.allclose(na[0][0], Va2.min(axis=0)) and np.allclose(na[1][0], Va2.max(axis=0))
    assert sorted(ta.leaf_prim[ta.leaf_prim >= 0].tolist()) == list(range(len(Fa)))
    # the stacked refit straight from vertices gives the same boxes
    tf = build_tree(*face_boxes(Va, Fa), faces=Fa)
    slo, shi = refit_stack(tf, np.stack([Va2, Va2 + 1.0]))
    assert np.array_equal(slo[0], na[0], equal_nan=True) and np.array_equal(shi[1], na[1] + 1.0, equal_nan=True)
    margin = 0.01
    ia, ib = query_pairs(ta, na, tb, nb, margin)
    got = set(zip(ia.tolist(), ib.tolist()))
    ov = np.all((ba[0][:, None] - margin <= bb[1][None]) & (bb[0][None] - margin <= ba[1][:, None]), axis=2)
    want = set(zip(*[x.tolist() for x in np.nonzero(ov)]))
    assert got == want and len(want) > 0


def test_closest_point_triangle_against_sampling():
    rng = np.random.default_rng(2)
    n = 200
    a, b, c = rng.normal(size=(3, n, 3))
    p = rng.normal(size=(n, 3)) * 2
    q, w = closest_point_triangle(p, a, b, c)
    assert np.allclose(w.sum(axis=1), 1) and np.all(w >= -1e-12)
    assert np.allclose(q, w[:, :1] * a + w[:, 1:2] * b + w[:, 2:] * c)
    # dense barycentric sampling never beats the closed form
    u, v = np.meshgrid(np.linspace(0, 1, 60), np.linspace(0, 1, 60))
    keep = (u + v) <= 1
    u, v = u[keep], v[keep]
    samples = a[:, None] * (1 - u - v)[None, :, None] + b[:, None] * u[None, :, None] + c[:, None] * v[None, :, None]
    d_best = np.min(np.linalg.norm(samples - p[:, None], axis=2), axis=1)
    d = np.linalg.norm(q - p, axis=1)
    assert np.all(d <= d_best + 1e-12)
    assert np.all(d >= d_best - 0.05 * np.linalg.norm(b - a, axis=1))


def test_cluster_one_representative_per_cell_deepest():
    pts = np.array([[0.01, 0, 0], [0.02, 0, 0], [0.5, 0, 0], [0.01, 0, 0]])
    group = np.array([0, 0, 0, 1])
    gap = np.array([-1e-3, -2e-3, 0.0, -5e-3])
    labels, rep = cluster(pts, group, gap, radius=0.1)
    assert len(rep) == 3
    assert labels[0] == labels[1] != labels[2]
    assert 1 in rep and 0 not in rep            # the deeper of the first two
    labels, rep = cluster(pts, group, gap, radius=0.0)
    assert len(rep) == 4


def test_face_pairs_brute_force_and_tree_walk_agree():
    # the collision stage tests the faces near the overlap of the root boxes all at once, or walks
    # the trees when there are many: both find every overlapping pair
    from modaldef.collision.detect import CollisionModel, Geometry, SurfaceGroup, face_pairs
    from modaldef.collision.narrow import surface_topology

    Va, Fa = _surface("sphere:0.5:4")
    rng = np.random.default_rng(3)
    groups = []
    for V, F in ((Va, Fa), (Va, Fa)):
        tree = build_tree(*face_boxes(V, F), faces=F)
        groups.append(SurfaceGroup(np.array([len(groups)]), V, None, tree, surface_topology(F, len(V))))
    cm = CollisionModel(tuple(groups), (), True, np.array([0, 1]), np.array([0, 0]))
    Vb = Va + [0.93, 0.05, 0.0] + 0.005 * rng.normal(size=Va.shape)
    verts = [Va, Vb]
    geom = Geometry(None, verts, np.array([V.min(axis=0) for V in verts]), np.array([V.max(axis=0) for V in verts]))
    margin = 0.01
    ba, bb = face_boxes(Va, Fa), face_boxes(Vb, Fa)
    ov = np.all((ba[0][:, None] - margin <= bb[1][None]) & (bb[0][None] - margin <= ba[1][:, None]), axis=2)
    want = set(zip(*[x.tolist() for x in np.nonzero(ov)]))
    for brute in (1 << 30, 0):
        ia, ib = face_pairs(cm, geom, 0, 1, margin, brute=brute)
        assert set(zip(ia.tolist(), ib.tolist())) == want and len(want) > 0
