"""Surface input: open surfaces need --embed; soups, open and multi-piece surfaces embed fine."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

import modaldef
from modaldef.cli.main import main
from modaldef.mesh.shapes import make_shape
from modaldef.mesh.types import SurfaceMesh


def _open_bowl() -> SurfaceMesh:
    s = trimesh.creation.icosphere(subdivisions=2)
    keep = s.triangles_center[:, 2] < 0.3             # cut the cap off: an open bowl
    return SurfaceMesh(np.asarray(s.vertices), np.asarray(s.faces)[keep])


def test_open_surface_without_embed_is_refused_with_a_hint(tmp_path, capsys):
    bowl = _open_bowl()
    path = tmp_path / "bowl.obj"
    trimesh.Trimesh(bowl.vertices, bowl.faces, process=False).export(path)
    code = main(["precompute", str(path), "-o", str(tmp_path / "m.npz"), "-q"])
    err = capsys.readouterr().err
    assert code == 2 and "open" in err and "--embed" in err and "Traceback" not in err
    code = main(["precompute", str(path), "-o", str(tmp_path / "m.npz"), "-q", "--embed", "--lattice", "6", "--modes", "4"])
    assert code == 0
    m = modaldef.load(tmp_path / "m.npz")
    assert m.n_render_vertices == len(bowl.vertices) and m.n_rigid_modes == 6


def test_polygon_soup_in_many_pieces_embeds_and_keeps_its_vertices():
    blob = make_shape("blob:0.6:2")
    # unweld every triangle (a soup), and add a loose open strip floating inside the body
    v = blob.vertices[blob.faces].reshape(-1, 3)
    f = np.arange(len(v)).reshape(-1, 3)
    strip = np.array([[-0.1, -0.05, 0.0], [0.1, -0.05, 0.0], [0.1, 0.05, 0.0], [-0.1, 0.05, 0.0]])
    v = np.vstack([v, strip])
    f = np.vstack([f, len(v) - 4 + np.array([[0, 1, 2], [0, 2, 3]])])
    soup = SurfaceMesh(v, f, source="soup")
    m = modaldef.precompute(soup, embed=True, lattice=7, modes=6, min_resolution=None)
    np.testing.assert_array_equal(m.render_vertices, v)
    assert m.n_rigid_modes == 6                       # one connected lattice
    rng = np.random.default_rng(0)
    A, b = rng.normal(size=(3, 3)) * 1e-2, rng.normal(size=3)
    u = (m.render_matrix() @ (m.rest_positions @ A.T + b).ravel()).reshape(-1, 3)
    np.testing.assert_allclose(u, v @ A.T + b, atol=1e-12)


def test_closed_surface_is_tetrahedralized_and_its_vertices_embedded():
    ico = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    surf = SurfaceMesh(np.asarray(ico.vertices), np.asarray(ico.faces))
    m = modaldef.precompute(surf, max_tets=1500, modes=6, min_resolution=None)
    assert m.n_tets <= 1.25 * 1500 * 1.15
    assert m.volume == pytest.approx(ico.volume, rel=0.02)
    np.testing.assert_array_equal(m.render_vertices, surf.vertices)
    # the user's vertices lie on or within a hair of fTetWild's re-meshed boundary
    assert m.render_bary.min() > -0.05


def test_tet_input_embedded_keeps_region_tags_and_file_materials():
    # A tet mesh with two tagged halves and per-tet materials (as a .veg or tagged .msh gives):
    # embedded in a lattice, every lattice tet takes the tag and material of the input tet at its
    # centroid, so materials by tag still apply.
    from modaldef.mesh.shapes import box
    from modaldef.mesh.types import TetMesh

    b = box(1.0, 0.5, 0.5, 4, 2, 2)
    left = b.nodes[b.tets].mean(axis=1)[:, 0] < 0.5
    mats = {"young": np.where(left, 2e5, 8e5), "poisson": np.full(b.n_tets, 0.3),
            "density": np.where(left, 500.0, 1500.0)}
    mesh = TetMesh(b.nodes, b.tets, tet_regions=np.where(left, 1, 2).astype(np.int64), tet_materials=mats)
    m = modaldef.precompute(mesh, embed=True, lattice=8, modes=4)
    x = m.rest_positions[m.tets].mean(axis=1)[:, 0]
    inside = (x > 0.02) & (x < 0.98) & (np.abs(x - 0.5) > 0.08)
    np.testing.assert_array_equal(m.tet_regions[inside], np.where(x[inside] < 0.5, 1, 2))
    np.testing.assert_array_equal(m.tet_young[inside], np.where(x[inside] < 0.5, 2e5, 8e5))
    np.testing.assert_array_equal(m.tet_density[inside], np.where(x[inside] < 0.5, 500.0, 1500.0))
    # a materials file by tag overrides region 2 only
    m2 = modaldef.precompute(mesh, embed=True, lattice=8, modes=4,
                             materials={"region": [{"tag": 2, "young": 3e6}]})
    np.testing.assert_array_equal(m2.tet_young[inside], np.where(x[inside] < 0.5, 2e5, 3e6))
