"""read_mesh / write_tet_mesh: every format round-trips, every bad file says what is wrong."""
from __future__ import annotations

import os
import stat

import meshio
import numpy as np
import pytest
import trimesh

from modaldef.errors import MeshError
from modaldef.mesh.io import SURFACE_EXTENSIONS, TET_EXTENSIONS, read_mesh, write_tet_mesh
from modaldef.mesh.shapes import box, make_shape
from modaldef.mesh.types import SurfaceMesh, TetMesh


@pytest.fixture(scope="module")
def tet_box() -> TetMesh:
    """A 3x2x2-cell box (72 tets) with two regions: x < 0.5 is 1, the rest 2."""
    m = box(1.0, 0.5, 0.5, 3, 2, 2)
    centroid_x = m.nodes[m.tets].mean(axis=1)[:, 0]
    return TetMesh(m.nodes, m.tets, tet_regions=np.where(centroid_x < 0.5, 1, 2).astype(np.int64))


@pytest.fixture(scope="module")
def blob() -> SurfaceMesh:
    return make_shape("blob:0.6:2")  # 162 vertices, closed


def _check_types(m: TetMesh) -> None:
    assert m.nodes.dtype == np.float64 and m.nodes.ndim == 2 and m.nodes.shape[1] == 3
    assert m.tets.dtype == np.int64 and m.tets.ndim == 2 and m.tets.shape[1] == 4
    assert m.tets.min() == 0 and m.tets.max() == m.n_nodes - 1
    assert m.tet_regions is None or m.tet_regions.dtype == np.int64


def _same_tets(a: TetMesh, b: TetMesh) -> None:
    """Same nodes and tets, exactly, in the same order."""
    np.testing.assert_array_equal(a.nodes, b.nodes)
    np.testing.assert_array_equal(a.tets, b.tets)


# ---------------------------------------------------------------------------------------------
# tet formats through meshio


MESHIO_FORMATS = [
    ("msh", "gmsh22", {"binary": False}, "gmsh:physical"),
    ("msh", "gmsh22", {"binary": True}, "gmsh:physical"),
    ("msh", "gmsh", {"binary": False}, None),  # meshio's 4.1 writer drops physical tags
    ("mesh", "medit", {}, "medit:ref"),
    ("vtk", "vtk", {}, "region"),
    ("vtu", "vtu", {}, "CellEntityIds"),
]


@pytest.mark.parametrize("ext, fmt, kwargs, region_key", MESHIO_FORMATS,
                         ids=["msh22-ascii", "msh22-binary", "msh41-ascii", "medit", "vtk", "vtu"])
def test_meshio_formats_round_trip(tmp_path, tet_box, ext, fmt, kwargs, region_key):
    cell_data = {}
    if region_key == "gmsh:physical":
        cell_data = {"gmsh:physical": [tet_box.tet_regions], "gmsh:geometrical": [tet_box.tet_regions]}
    elif region_key:
        cell_data = {region_key: [tet_box.tet_regions]}
    path = tmp_path / f"box.{ext}"
    meshio.write(path, meshio.Mesh(tet_box.nodes, [("tetra", tet_box.tets)], cell_data=cell_data),
                 file_format=fmt, **kwargs)
    m = read_mesh(path)
    assert isinstance(m, TetMesh)
    _check_types(m)
    _same_tets(m, tet_box)
    if region_key:
        np.testing.assert_array_equal(m.tet_regions, tet_box.tet_regions)
    else:
        assert m.tet_regions is None


def test_gmsh41_physical_tags_from_entities(tmp_path, tet_box):
    """A Gmsh 4.1 file as gmsh writes it: tets in two volumes with physical groups 7 and 9."""
    n, t = tet_box.n_nodes, tet_box.n_tets
    half = t // 2
    tet_rows = [f"{i + 1} " + " ".join(str(v + 1) for v in tet_box.tets[i]) for i in range(t)]
    lines = (["$MeshFormat", "4.1 0 8", "$EndMeshFormat",
              "$PhysicalNames", "2", '3 7 "soft"', '3 9 "hard"', "$EndPhysicalNames",
              "$Entities", "0 0 0 2", "1 0 0 0 1 1 1 1 7 0", "2 0 0 0 1 1 1 1 9 0", "$EndEntities",
              "$Nodes", f"1 {n} 1 {n}", f"3 1 0 {n}"] + [str(i + 1) for i in range(n)]
             + [" ".join(repr(float(v)) for v in p) for p in tet_box.nodes] + ["$EndNodes",
             "$Elements", f"2 {t} 1 {t}", f"3 1 4 {half}"] + tet_rows[:half]
             + [f"3 2 4 {t - half}"] + tet_rows[half:] + ["$EndElements"])
    path = tmp_path / "two_volumes.msh"
    path.write_text("\n".join(lines) + "\n")
    m = read_mesh(path)
    _same_tets(m, tet_box)
    np.testing.assert_array_equal(m.tet_regions, np.r_[np.full(half, 7), np.full(t - half, 9)])


def test_file_with_tets_and_triangles_uses_the_tets(tmp_path, tet_box):
    tris = np.array([[0, 1, 2], [1, 2, 3]])
    path = tmp_path / "mixed.msh"
    meshio.write(path, meshio.Mesh(tet_box.nodes, [("triangle", tris), ("tetra", tet_box.tets)],
                                   cell_data={"gmsh:physical": [np.array([5, 5]), tet_box.tet_regions],
                                              "gmsh:geometrical": [np.array([1, 1]), tet_box.tet_regions]}),
                 file_format="gmsh22", binary=False)
    m = read_mesh(path)
    assert isinstance(m, TetMesh)
    _same_tets(m, tet_box)
    np.testing.assert_array_equal(m.tet_regions, tet_box.tet_regions)


def test_volume_format_with_only_triangles_is_a_surface(tmp_path, blob):
    path = tmp_path / "surface.vtu"
    meshio.write(path, meshio.Mesh(blob.vertices, [("triangle", blob.faces)]))
    s = read_mesh(path)
    assert isinstance(s, SurfaceMesh)
    np.testing.assert_array_equal(s.vertices, blob.vertices)
    np.testing.assert_array_equal(s.faces, blob.faces)


def test_2d_mesh_is_refused(tmp_path):
    pts = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    path = tmp_path / "flat.msh"
    meshio.write(path, meshio.Mesh(pts, [("triangle", np.array([[0, 1, 2], [1, 3, 2]]))],
                                   cell_data={"gmsh:physical": [np.array([1, 1])],
                                              "gmsh:geometrical": [np.array([1, 1])]}),
                 file_format="gmsh22", binary=False)
    with pytest.raises(MeshError, match=r"flat\.msh.*2D mesh"):
        read_mesh(path)


def test_mesh_without_tets_or_triangles_is_refused(tmp_path):
    m = box(1, 1, 1, 1, 1, 1)
    hexa = np.array([[0, 4, 6, 2, 1, 5, 7, 3]])
    path = tmp_path / "hex.vtu"
    meshio.write(path, meshio.Mesh(m.nodes, [("hexahedron", hexa)]))
    with pytest.raises(MeshError, match=r"no tetrahedra and no triangles \(found hexahedron\)"):
        read_mesh(path)


@pytest.mark.parametrize("ext", ["msh", "mesh", "vtu", "vtk", "npz", "node"])
def test_write_tet_mesh_round_trips(tmp_path, tet_box, ext):
    path = tmp_path / f"out.{ext}"
    write_tet_mesh(path, tet_box)
    m = read_mesh(path)
    _check_types(m)
    _same_tets(m, tet_box)
    np.testing.assert_array_equal(m.tet_regions, tet_box.tet_regions)


def test_extension_is_case_insensitive(tmp_path, tet_box):
    path = tmp_path / "BOX.MSH"
    write_tet_mesh(tmp_path / "box.msh", tet_box)
    os.replace(tmp_path / "box.msh", path)
    _same_tets(read_mesh(path), tet_box)


# ---------------------------------------------------------------------------------------------
# TetGen .node / .ele


def _write_tetgen(tmp_path, m: TetMesh, base: int, attrs: int = 0, marker: bool = False,
                  regions: np.ndarray | None = None) -> None:
    n_nodes, n_tets = m.n_nodes, m.n_tets
    node_lines = ["# TetGen node file", f"{n_nodes} 3 {attrs} {int(marker)}"]
    for i, p in enumerate(m.nodes):
        cols = [str(i + base)] + [repr(float(v)) for v in p] + ["0.5"] * attrs + (["1"] if marker else [])
        node_lines.append("  ".join(cols) + ("   # first point" if i == 0 else ""))
    ele_lines = [f"{n_tets}  4  {0 if regions is None else 1}", ""]
    for i, t in enumerate(m.tets):
        cols = [str(i + base)] + [str(v + base) for v in t] + ([] if regions is None else [str(regions[i])])
        ele_lines.append(" ".join(cols))
    ele_lines.append("# generated by hand")
    (tmp_path / "mesh.node").write_text("\n".join(node_lines) + "\n")
    (tmp_path / "mesh.ele").write_text("\n".join(ele_lines) + "\n")


@pytest.mark.parametrize("base", [0, 1])
@pytest.mark.parametrize("given", ["node", "ele"])
def test_tetgen_numbering_attributes_and_regions(tmp_path, tet_box, base, given):
    _write_tetgen(tmp_path, tet_box, base, attrs=2, marker=True, regions=tet_box.tet_regions)
    m = read_mesh(tmp_path / f"mesh.{given}")
    _check_types(m)
    _same_tets(m, tet_box)
    np.testing.assert_array_equal(m.tet_regions, tet_box.tet_regions)


def test_tetgen_plain_has_no_regions(tmp_path, tet_box):
    _write_tetgen(tmp_path, tet_box, 1)
    m = read_mesh(tmp_path / "mesh.node")
    _same_tets(m, tet_box)
    assert m.tet_regions is None


def test_tetgen_missing_companion(tmp_path, tet_box):
    _write_tetgen(tmp_path, tet_box, 0)
    (tmp_path / "mesh.ele").unlink()
    with pytest.raises(MeshError, match=r"companion file 'mesh\.ele'"):
        read_mesh(tmp_path / "mesh.node")


def test_tetgen_wrong_column_count_names_the_line(tmp_path, tet_box):
    _write_tetgen(tmp_path, tet_box, 0)
    lines = (tmp_path / "mesh.ele").read_text().splitlines()
    lines[4] = lines[4] + " 99"  # data row 3 on file line 5
    (tmp_path / "mesh.ele").write_text("\n".join(lines) + "\n")
    with pytest.raises(MeshError, match=r"mesh\.ele' line 5: a tet row has 6 columns, expected 5"):
        read_mesh(tmp_path / "mesh.node")


def test_tetgen_2d_node_file(tmp_path):
    (tmp_path / "m.node").write_text("3 2 0 0\n0 0 0\n1 1 0\n2 0 1\n")
    (tmp_path / "m.ele").write_text("1 3 0\n0 0 1 2\n")
    with pytest.raises(MeshError, match="2D points"):
        read_mesh(tmp_path / "m.node")


# ---------------------------------------------------------------------------------------------
# Vega .veg


def _veg_text(m: TetMesh, second_set: np.ndarray) -> str:
    lines = ["# Vega mesh written by hand", "*VERTICES", f"{m.n_nodes} 3 0 0"]
    lines += [f"{i + 1} " + " ".join(repr(float(v)) for v in p) for i, p in enumerate(m.nodes)]
    lines += ["", "*ELEMENTS", "TET", f"{m.n_tets} 4 0"]
    lines += [f"{i + 1} " + " ".join(str(v + 1) for v in t) for i, t in enumerate(m.tets)]
    lines += ["", "*MATERIAL rubber", "ENU, 1100, 1e6, 0.45",
              "*MATERIAL steel", "ENU, 7800, 2.0E11, 0.3   # a comment",
              "*SOLVER", "implicitNewmark  # unknown section: skipped",
              "*SET hard"]
    ids = [str(i + 1) for i in second_set]
    lines += [", ".join(ids[k:k + 8]) + "," for k in range(0, len(ids), 8)]
    lines += ["*REGION", "allElements, rubber", "hard, steel"]
    return "\n".join(lines) + "\n"


def test_veg_materials_per_tet(tmp_path, tet_box):
    hard = np.flatnonzero(tet_box.tet_regions == 2)
    (tmp_path / "two.veg").write_text(_veg_text(tet_box, hard))
    m = read_mesh(tmp_path / "two.veg")
    _check_types(m)
    _same_tets(m, tet_box)
    is_hard = tet_box.tet_regions == 2
    np.testing.assert_array_equal(m.tet_materials["young"], np.where(is_hard, 2.0e11, 1e6))
    np.testing.assert_array_equal(m.tet_materials["poisson"], np.where(is_hard, 0.3, 0.45))
    np.testing.assert_array_equal(m.tet_materials["density"], np.where(is_hard, 7800.0, 1100.0))
    assert all(a.shape == (m.n_tets,) and a.dtype == np.float64 for a in m.tet_materials.values())
    np.testing.assert_array_equal(m.tet_regions, np.where(is_hard, 1, 0))  # order of *REGION lines


def test_veg_single_material_without_region(tmp_path, tet_box):
    text = _veg_text(tet_box, np.array([0])).split("*MATERIAL steel")[0]
    (tmp_path / "one.veg").write_text(text)
    m = read_mesh(tmp_path / "one.veg")
    np.testing.assert_array_equal(m.tet_materials["young"], np.full(m.n_tets, 1e6))
    assert m.tet_regions is None


def test_veg_without_material(tmp_path, tet_box):
    text = _veg_text(tet_box, np.array([0])).split("*MATERIAL")[0]
    (tmp_path / "bare.veg").write_text(text)
    m = read_mesh(tmp_path / "bare.veg")
    _same_tets(m, tet_box)
    assert m.tet_materials is None


def test_veg_tets_without_material_are_named(tmp_path, tet_box):
    text = _veg_text(tet_box, np.array([2, 5])).replace("allElements, rubber\n", "")
    (tmp_path / "gap.veg").write_text(text)
    with pytest.raises(MeshError, match=r"tets 0, 1, 3, 4, 6 \(and \d+ more\) \(0-based\) have no material"):
        read_mesh(tmp_path / "gap.veg")


def test_veg_unsupported_material(tmp_path, tet_box):
    text = _veg_text(tet_box, np.array([0])).replace("ENU, 7800", "MOONEYRIVLIN, 7800")
    (tmp_path / "mr.veg").write_text(text)
    with pytest.raises(MeshError, match="only 'ENU, density, E, nu'"):
        read_mesh(tmp_path / "mr.veg")


# ---------------------------------------------------------------------------------------------
# npz


def test_npz_with_and_without_regions(tmp_path, tet_box):
    np.savez(tmp_path / "a.npz", nodes=tet_box.nodes, tets=tet_box.tets.astype(np.int32))
    m = read_mesh(tmp_path / "a.npz")
    _check_types(m)
    _same_tets(m, tet_box)
    assert m.tet_regions is None
    np.savez(tmp_path / "b.npz", nodes=tet_box.nodes, tets=tet_box.tets, regions=tet_box.tet_regions)
    np.testing.assert_array_equal(read_mesh(tmp_path / "b.npz").tet_regions, tet_box.tet_regions)


def test_npz_missing_key_and_wrong_columns(tmp_path, tet_box):
    np.savez(tmp_path / "a.npz", points=tet_box.nodes, tets=tet_box.tets)
    with pytest.raises(MeshError, match=r"has arrays points, tets: a \.npz mesh needs 'nodes'"):
        read_mesh(tmp_path / "a.npz")
    np.savez(tmp_path / "b.npz", nodes=tet_box.nodes[:, :2], tets=tet_box.tets)
    with pytest.raises(MeshError, match=r"'nodes' has shape \(\d+, 2\), expected \(n_nodes, 3\)"):
        read_mesh(tmp_path / "b.npz")
    np.savez(tmp_path / "c.npz", nodes=tet_box.nodes, tets=tet_box.tets[:, :3])
    with pytest.raises(MeshError, match=r"'tets' has shape \(72, 3\), expected \(n_tets, 4\)"):
        read_mesh(tmp_path / "c.npz")


def test_npz_with_pickled_objects_is_refused(tmp_path, tet_box):
    np.savez(tmp_path / "p.npz", nodes=np.array([tet_box.nodes], dtype=object), tets=tet_box.tets)
    with pytest.raises(MeshError, match=r"p\.npz' cannot be read as \.npz"):
        read_mesh(tmp_path / "p.npz")


# ---------------------------------------------------------------------------------------------
# surfaces


def _open_surface(s: SurfaceMesh) -> SurfaceMesh:
    """The blob with its first 3 faces cut out (every vertex still used)."""
    return SurfaceMesh(s.vertices, s.faces[3:], source="open")


@pytest.mark.parametrize("ext", ["obj", "ply", "off", "glb"])
@pytest.mark.parametrize("which", ["closed", "open"])
def test_surface_formats_keep_vertex_count_and_order(tmp_path, blob, ext, which):
    s = blob if which == "closed" else _open_surface(blob)
    path = tmp_path / f"s.{ext}"
    trimesh.Trimesh(s.vertices, s.faces, process=False).export(path)
    r = read_mesh(path)
    assert isinstance(r, SurfaceMesh)
    assert r.vertices.dtype == np.float64 and r.faces.dtype == np.int64
    assert r.vertices.shape == s.vertices.shape
    np.testing.assert_allclose(r.vertices, s.vertices, rtol=0, atol=1e-6)  # glb stores float32
    np.testing.assert_array_equal(r.faces, s.faces)


def test_stl_merges_identical_corners(tmp_path, blob):
    """STL stores 3 corners per triangle: identical ones are merged, in order of first appearance."""
    path = tmp_path / "s.stl"
    trimesh.Trimesh(blob.vertices, blob.faces, process=False).export(path)
    r = read_mesh(path)
    assert r.vertices.shape == blob.vertices.shape
    assert r.extra["stl_corners_merged"] == 3 * len(blob.faces) - len(blob.vertices)
    np.testing.assert_allclose(r.vertices[r.faces], blob.vertices[blob.faces], atol=1e-6)
    first_use = np.unique(r.faces.ravel(), return_index=True)[1]
    assert np.all(np.diff(first_use) > 0)  # vertex i first appears before vertex i + 1


def test_obj_quads_are_triangulated_and_unused_vertices_kept(tmp_path):
    text = ("# unit cube with quads, and one stray vertex at the end\n"
            "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\nv 5 5 5\n"
            "f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n")
    (tmp_path / "cube.obj").write_text(text)
    r = read_mesh(tmp_path / "cube.obj")
    assert r.vertices.shape == (9, 3) and r.faces.shape == (12, 3)
    np.testing.assert_array_equal(r.vertices[8], [5, 5, 5])
    assert abs(trimesh.Trimesh(r.vertices, r.faces, process=False).volume - 1.0) < 1e-12


def test_glb_scene_with_two_meshes_is_concatenated(tmp_path, blob):
    a = trimesh.Trimesh(blob.vertices, blob.faces, process=False)
    b = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    b.apply_translation((2.0, 0, 0))
    trimesh.Scene([a, b]).export(tmp_path / "scene.glb")
    r = read_mesh(tmp_path / "scene.glb")
    assert r.vertices.shape == (len(a.vertices) + len(b.vertices), 3)
    assert r.faces.shape == (len(a.faces) + len(b.faces), 3)
    total = trimesh.Trimesh(r.vertices, r.faces, process=False).volume
    assert total == pytest.approx(a.volume + b.volume, rel=1e-5)


# ---------------------------------------------------------------------------------------------
# bad files: one line, the file's name, the problem, what to do


def _one_line(exc: pytest.ExceptionInfo, name: str) -> str:
    msg = str(exc.value)
    assert "\n" not in msg and name in msg
    return msg


def test_missing_file(tmp_path):
    with pytest.raises(MeshError) as exc:
        read_mesh(tmp_path / "nope.msh")
    assert "not found" in _one_line(exc, "nope.msh")


def test_directory_instead_of_file(tmp_path):
    (tmp_path / "dir.obj").mkdir()
    with pytest.raises(MeshError, match="is a directory"):
        read_mesh(tmp_path / "dir.obj")


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root reads any file")
def test_unreadable_file(tmp_path, tet_box):
    path = tmp_path / "locked.vtu"
    write_tet_mesh(path, tet_box)
    path.chmod(0)
    try:
        with pytest.raises(MeshError, match="cannot be opened.*permissions"):
            read_mesh(path)
    finally:
        path.chmod(stat.S_IRUSR | stat.S_IWUSR)


@pytest.mark.parametrize("ext", [e for e in TET_EXTENSIONS + SURFACE_EXTENSIONS if e != ".ele"])
def test_empty_file(tmp_path, ext):
    path = tmp_path / f"empty{ext}"
    path.write_bytes(b"")
    if ext == ".node":
        (tmp_path / "empty.ele").write_bytes(b"")
    with pytest.raises(MeshError) as exc:
        read_mesh(path)
    assert "is empty" in _one_line(exc, "empty")


@pytest.mark.parametrize("ext", [e for e in TET_EXTENSIONS + SURFACE_EXTENSIONS if e != ".ele"])
@pytest.mark.parametrize("content", ["bytes", "text"])
def test_garbage_file(tmp_path, ext, content):
    data = (np.random.default_rng(1).integers(0, 256, 4000, dtype=np.uint8).tobytes() if content == "bytes"
            else b"solid? no.\nthis is not a mesh at all\n1 2\n")
    path = tmp_path / f"junk{ext}"
    path.write_bytes(data)
    if ext == ".node":
        (tmp_path / "junk.ele").write_bytes(data)
    with pytest.raises(MeshError) as exc:
        read_mesh(path)
    _one_line(exc, "junk")


def test_truncated_file(tmp_path, tet_box):
    write_tet_mesh(tmp_path / "full.msh", tet_box)
    text = (tmp_path / "full.msh").read_text()
    (tmp_path / "cut.msh").write_text(text[: len(text) * 2 // 3])
    with pytest.raises(MeshError) as exc:
        read_mesh(tmp_path / "cut.msh")
    _one_line(exc, "cut.msh")


def test_unknown_extension_lists_the_supported_ones(tmp_path):
    (tmp_path / "mesh.xyz").write_text("1 2 3\n")
    with pytest.raises(MeshError) as exc:
        read_mesh(tmp_path / "mesh.xyz")
    msg = _one_line(exc, "mesh.xyz")
    assert "unknown extension '.xyz'" in msg
    assert all(ext in msg for ext in TET_EXTENSIONS + SURFACE_EXTENSIONS)


def test_point_cloud_ply_has_no_triangles(tmp_path):
    trimesh.PointCloud(np.random.default_rng(0).random((20, 3))).export(tmp_path / "cloud.ply")
    with pytest.raises(MeshError, match="holds no triangles"):
        read_mesh(tmp_path / "cloud.ply")


def test_write_unknown_extension(tmp_path, tet_box):
    with pytest.raises(MeshError, match=r"cannot write a tet mesh to .*\.obj"):
        write_tet_mesh(tmp_path / "x.obj", tet_box)
