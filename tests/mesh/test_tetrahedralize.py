"""tetrahedralize (fTetWild): the solid the surface encloses, in positive tets, of the asked size.

fTetWild costs seconds per run (the 2,562-vertex blob about 5-6 s with the default size), so the
blob runs once per module and the other checks use small icospheres (about 1 s each).
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest
import trimesh

from modaldef.errors import MeshError, ModaldefWarning, OptionError
from modaldef.mesh.shapes import make_shape
from modaldef.mesh.tetrahedralize import DEFAULT_MAX_TETS, tetrahedralize
from modaldef.mesh.types import SurfaceMesh, TetMesh
from modaldef.mesh.validate import signed_volumes


def _enclosed(s: SurfaceMesh) -> float:
    return trimesh.Trimesh(s.vertices, s.faces, process=False).volume


def _sphere(subdivisions: int, radius: float = 1.0) -> SurfaceMesh:
    ico = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return SurfaceMesh(np.asarray(ico.vertices, float), np.asarray(ico.faces, np.int64), source="sphere")


def _mean_edge(m: TetMesh) -> float:
    pairs = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    return float(np.mean([np.linalg.norm(m.nodes[m.tets[:, i]] - m.nodes[m.tets[:, j]], axis=1).mean()
                          for i, j in pairs]))


def _check_tet_mesh(m: TetMesh) -> np.ndarray:
    assert m.nodes.dtype == np.float64 and m.tets.dtype == np.int64 and m.tets.shape[1] == 4
    used = np.zeros(m.n_nodes, bool)
    used[m.tets.ravel()] = True
    assert used.all()
    vol = signed_volumes(m.nodes, m.tets)
    assert np.all(vol > 0), f"{np.count_nonzero(vol <= 0)} tets not positive"
    return vol


@pytest.fixture(scope="module")
def blob_and_tets():
    blob = make_shape("blob")
    assert blob.n_vertices == 2562
    with warnings.catch_warnings():
        warnings.simplefilter("error", ModaldefWarning)  # the default size is reachable: no warning
        return blob, tetrahedralize(blob)


def test_blob_volume_and_orientation(blob_and_tets):
    blob, m = blob_and_tets
    vol = _check_tet_mesh(m)
    assert vol.sum() == pytest.approx(_enclosed(blob), rel=0.01)
    assert m.source == blob.source


def test_blob_default_size_is_about_5k(blob_and_tets):
    _, m = blob_and_tets
    assert 0.4 * DEFAULT_MAX_TETS <= m.n_tets <= 1.25 * DEFAULT_MAX_TETS


def _winding_number(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Generalized winding number (Van Oosterom-Strackee solid angles): 1 inside, 0 outside."""
    a, b, c = (vertices[faces[:, k]][None] - points[:, None] for k in range(3))  # (n_points, n_faces, 3)
    la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
    det = np.einsum("pfi,pfi->pf", a, np.cross(b, c))
    den = (la * lb * lc + np.einsum("pfi,pfi->pf", a, b) * lc + np.einsum("pfi,pfi->pf", b, c) * la
           + np.einsum("pfi,pfi->pf", c, a) * lb)
    return np.arctan2(det, den).sum(axis=1) / (2 * np.pi)


def test_blob_tets_fill_the_body(blob_and_tets):
    """Tet centroids lie inside the blob, and the bounding boxes agree within the envelope."""
    blob, m = blob_and_tets
    diag = np.linalg.norm(np.ptp(blob.vertices, axis=0))
    centroids = m.nodes[m.tets].mean(axis=1)[::10]
    assert np.all(_winding_number(blob.vertices, blob.faces, centroids) > 0.5)
    np.testing.assert_allclose(m.nodes.min(axis=0), blob.vertices.min(axis=0), atol=3e-3 * diag)
    np.testing.assert_allclose(m.nodes.max(axis=0), blob.vertices.max(axis=0), atol=3e-3 * diag)


def test_max_tets_is_respected_roughly():
    s = _sphere(3)
    small = tetrahedralize(s, max_tets=4000)
    large = tetrahedralize(s, max_tets=30000)
    assert small.n_tets <= 1.25 * 4000
    assert large.n_tets <= 1.25 * 30000
    assert large.n_tets > 2 * small.n_tets
    for m in (small, large):
        assert _check_tet_mesh(m).sum() == pytest.approx(_enclosed(s), rel=0.01)


def test_unreachable_cap_warns():
    """The surface detail sets a floor (fTetWild follows it within its envelope): say so."""
    with pytest.warns(ModaldefWarning, match=r"more than max_tets=50"):
        m = tetrahedralize(_sphere(2), max_tets=50)
    _check_tet_mesh(m)


def test_tet_size_sets_the_edge_length():
    s = _sphere(3)
    m = tetrahedralize(s, tet_size=0.15)
    assert 0.1 < _mean_edge(m) < 0.2


def test_scale_invariant():
    """A millimetre sphere and a kilometre sphere give the same mesh up to scale.

    (Up to fTetWild's thread-order nondeterminism: tet counts vary ~10 % from run to run.)
    """
    s = _sphere(2)
    small = tetrahedralize(_sphere(2, radius=1e-3), max_tets=1500)
    large = tetrahedralize(_sphere(2, radius=1e3), max_tets=1500)
    assert abs(small.n_tets - large.n_tets) <= 0.3 * large.n_tets
    assert _check_tet_mesh(small).sum() == pytest.approx(_enclosed(s) * 1e-9, rel=0.01)
    assert _check_tet_mesh(large).sum() == pytest.approx(_enclosed(s) * 1e9, rel=0.01)


def test_polygon_soup_works():
    s = _sphere(2)
    soup = SurfaceMesh(s.vertices[s.faces].reshape(-1, 3), np.arange(3 * len(s.faces)).reshape(-1, 3), source="soup")
    m = tetrahedralize(soup, max_tets=2000)
    assert _check_tet_mesh(m).sum() == pytest.approx(_enclosed(s), rel=0.01)


def test_flat_surface_is_refused_clearly():
    quad = SurfaceMesh(np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]), np.array([[0, 1, 2], [0, 2, 3]]),
                       source="quad.obj")
    with pytest.raises(MeshError, match=r"surface 'quad\.obj' is flat .*--embed"):
        tetrahedralize(quad)


def test_bad_options():
    s = _sphere(1)
    with pytest.raises(OptionError, match="max_tets"):
        tetrahedralize(s, max_tets=0)
    with pytest.raises(OptionError, match="tet_size"):
        tetrahedralize(s, tet_size=-1.0)
    with pytest.raises(OptionError, match=r"asks for about .* tets"):
        tetrahedralize(s, tet_size=1e-5)
