"""validate_tet_mesh: safe repairs warn, everything else names the offending nodes or tets."""
from __future__ import annotations

import time
import warnings

import numpy as np
import pytest

from modaldef.errors import MeshError, ModaldefWarning
from modaldef.mesh.shapes import box
from modaldef.mesh.types import TetMesh
from modaldef.mesh.validate import signed_volumes, validate_tet_mesh


@pytest.fixture
def cube() -> TetMesh:
    """Unit cube, 2x2x2 cells, 48 positive tets, with region tags and per-tet materials."""
    m = box(1, 1, 1, 2, 2, 2)
    n = m.n_tets
    return TetMesh(m.nodes, m.tets, tet_regions=np.arange(n) % 2,
                   tet_materials={"young": np.linspace(1e6, 2e6, n), "poisson": np.full(n, 0.3),
                                  "density": np.full(n, 1000.0)}, source="cube.msh")


def _replace(m: TetMesh, **kw) -> TetMesh:
    d = dict(nodes=m.nodes, tets=m.tets, tet_regions=m.tet_regions, tet_materials=m.tet_materials, source=m.source)
    d.update(kw)
    return TetMesh(**d)


def _no_warnings(fn, *args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return fn(*args, **kw)


def test_single_tet_volume(single_tet):
    """Closed form: the unit right tet has volume 1/6, and its mirror image -1/6."""
    assert signed_volumes(single_tet.nodes, single_tet.tets)[0] == pytest.approx(1 / 6)
    assert signed_volumes(single_tet.nodes, single_tet.tets[:, [1, 0, 2, 3]])[0] == pytest.approx(-1 / 6)


def test_clean_mesh_passes_unchanged(cube):
    clean, node_map = _no_warnings(validate_tet_mesh, cube)
    np.testing.assert_array_equal(clean.nodes, cube.nodes)
    np.testing.assert_array_equal(clean.tets, cube.tets)
    np.testing.assert_array_equal(node_map, np.arange(cube.n_nodes))
    assert clean.tets.dtype == np.int64 and node_map.dtype == np.int64 and clean.nodes.dtype == np.float64
    np.testing.assert_array_equal(clean.tet_regions, cube.tet_regions)
    np.testing.assert_array_equal(clean.tet_materials["young"], cube.tet_materials["young"])
    assert signed_volumes(clean.nodes, clean.tets).sum() == pytest.approx(1.0)  # the unit cube
    assert clean.source == "cube.msh"


def test_input_is_not_mutated(cube):
    nodes, tets = cube.nodes.copy(), cube.tets.copy()
    flipped = _replace(cube, tets=cube.tets[:, [1, 0, 2, 3]])
    with pytest.warns(ModaldefWarning):
        validate_tet_mesh(flipped)
    np.testing.assert_array_equal(cube.nodes, nodes)
    np.testing.assert_array_equal(cube.tets, tets)


def test_empty_mesh():
    with pytest.raises(MeshError, match="empty"):
        validate_tet_mesh(TetMesh(np.zeros((0, 3)), np.zeros((0, 4), np.int64)))
    with pytest.raises(MeshError, match="empty"):
        validate_tet_mesh(TetMesh(np.zeros((4, 3)), np.zeros((0, 4), np.int64)))


def test_wrong_shapes(cube):
    with pytest.raises(MeshError, match=r"nodes have shape \(27, 2\), expected \(n_nodes, 3\)"):
        validate_tet_mesh(_replace(cube, nodes=cube.nodes[:, :2]))
    with pytest.raises(MeshError, match=r"tets have shape \(48, 3\), expected \(n_tets, 4\)"):
        validate_tet_mesh(_replace(cube, tets=cube.tets[:, :3]))
    with pytest.raises(MeshError, match=r"tet_regions has shape \(47,\)"):
        validate_tet_mesh(_replace(cube, tet_regions=cube.tet_regions[:-1]))


def test_nan_coordinate_names_the_nodes(cube):
    nodes = cube.nodes.copy()
    nodes[5, 1] = np.nan
    nodes[11, 2] = np.inf
    with pytest.raises(MeshError, match=r"mesh 'cube\.msh': nodes 5, 11 have NaN or infinite coordinates"):
        validate_tet_mesh(_replace(cube, nodes=nodes))


def test_index_out_of_range_names_the_tets(cube):
    tets = cube.tets.copy()
    tets[3, 2] = cube.n_nodes
    tets[17, 0] = -1
    with pytest.raises(MeshError, match=r"tets 3, 17 use node indices outside 0\.\.26"):
        validate_tet_mesh(_replace(cube, tets=tets))


def test_repeated_index_names_the_tets(cube):
    tets = cube.tets.copy()
    tets[9, 3] = tets[9, 0]
    with pytest.raises(MeshError, match=r"tet 9 repeats a node"):
        validate_tet_mesh(_replace(cube, tets=tets))


def test_duplicate_tet_names_the_copy(cube):
    tets = np.vstack([cube.tets, cube.tets[[4]][:, [1, 2, 0, 3]]])  # same nodes, even permutation
    regions = np.r_[cube.tet_regions, 0]
    with pytest.raises(MeshError, match=r"tet 48 duplicates an earlier tet"):
        validate_tet_mesh(_replace(cube, tets=tets, tet_regions=regions, tet_materials=None))


def test_zero_volume_tet_relative_to_mesh_scale(cube):
    """A flat tet is caught at any scale; a tiny but real tet in a tiny mesh is not."""
    nodes = np.vstack([cube.nodes, [[0.25, 0.25, 0.0], [0.5, 0.5, 0.0]]])  # on the z=0 plane with 0, 1
    flat = np.vstack([cube.tets, [[0, 2, cube.n_nodes, cube.n_nodes + 1]]])
    with pytest.raises(MeshError, match=r"tet 48 has zero volume"):
        validate_tet_mesh(TetMesh(nodes, flat))
    for scale in (1e-6, 1e6):
        clean, _ = _no_warnings(validate_tet_mesh, _replace(cube, nodes=cube.nodes * scale))
        assert signed_volumes(clean.nodes, clean.tets).sum() == pytest.approx(scale ** 3)


def test_mixed_inverted_tets_are_named(cube):
    tets = cube.tets.copy()
    tets[[3, 17]] = tets[[3, 17]][:, [1, 0, 2, 3]]
    with pytest.raises(MeshError, match=r"tets 3, 17 are inverted \(negative volume\) while 46 are not: "
                                        r"fix the mesh orientation"):
        validate_tet_mesh(_replace(cube, tets=tets))


def test_all_inverted_are_reoriented_with_a_warning(cube):
    flipped = _replace(cube, tets=cube.tets[:, [1, 0, 2, 3]])
    with pytest.warns(ModaldefWarning, match="all 48 tets were inverted"):
        clean, node_map = validate_tet_mesh(flipped)
    vol = signed_volumes(clean.nodes, clean.tets)
    assert np.all(vol > 0)
    np.testing.assert_allclose(vol, signed_volumes(cube.nodes, cube.tets), rtol=1e-12)
    np.testing.assert_array_equal(np.sort(clean.tets, axis=1), np.sort(cube.tets, axis=1))  # same tets
    np.testing.assert_array_equal(clean.tet_regions, cube.tet_regions)
    np.testing.assert_array_equal(node_map, np.arange(cube.n_nodes))


def test_all_inverted_without_reorient_is_an_error(cube):
    flipped = _replace(cube, tets=cube.tets[:, [1, 0, 2, 3]])
    with pytest.raises(MeshError, match=r"tets 0, 1, 2, 3, 4 \(and 43 more\) are inverted"):
        validate_tet_mesh(flipped, reorient=False)


def test_unreferenced_nodes_dropped_and_node_map(cube):
    """Insert 3 stray nodes at positions 0, 10 and the end: node_map sends every old node home."""
    n = cube.n_nodes
    stray = np.array([[9.0, 9, 9], [8, 8, 8], [7, 7, 7]])
    nodes = np.vstack([stray[:1], cube.nodes[:9], stray[1:2], cube.nodes[9:], stray[2:]])
    old_of_new = np.r_[np.arange(1, 10), np.arange(11, n + 2)]  # index in `nodes` of cube node i
    tets = old_of_new[cube.tets]
    with pytest.warns(ModaldefWarning, match="dropped 3 nodes that no tet uses"):
        clean, node_map = validate_tet_mesh(_replace(cube, nodes=nodes, tets=tets))
    assert node_map.shape == (n + 3,)
    np.testing.assert_array_equal(node_map[[0, 10, n + 2]], [-1, -1, -1])
    np.testing.assert_array_equal(node_map[old_of_new], np.arange(n))
    np.testing.assert_array_equal(clean.nodes, cube.nodes)
    np.testing.assert_array_equal(clean.tets, cube.tets)
    kept = node_map >= 0
    np.testing.assert_array_equal(clean.nodes[node_map[kept]], nodes[kept])
    np.testing.assert_array_equal(clean.tet_materials["young"], cube.tet_materials["young"])


def test_float_tets_with_integer_values_are_accepted(cube):
    clean, _ = _no_warnings(validate_tet_mesh, _replace(cube, tets=cube.tets.astype(np.float64)))
    assert clean.tets.dtype == np.int64
    with pytest.raises(MeshError, match="non-integer"):
        validate_tet_mesh(_replace(cube, tets=cube.tets + 0.5))


def test_200k_tets_validate_fast():
    m = box(1, 1, 1, 30, 30, 37)  # 199,800 tets
    flipped = TetMesh(m.nodes, m.tets[:, [1, 0, 2, 3]])
    t0 = time.perf_counter()
    with pytest.warns(ModaldefWarning):
        clean, _ = validate_tet_mesh(flipped)
    elapsed = time.perf_counter() - t0
    assert clean.n_tets == 199_800
    assert signed_volumes(clean.nodes, clean.tets).sum() == pytest.approx(1.0)
    assert elapsed < 1.0, f"validation of 200k tets took {elapsed:.2f} s"
