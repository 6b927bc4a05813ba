"""Fuzz every mesh reader: valid small files written by the project's own code (and by meshio /
trimesh), mutated (byte flips, truncation, garbage, nasty numbers), plus from-scratch text.

Every case ends with a MeshError (any ModaldefError) or a valid mesh; a TetMesh that comes back
is also passed through validation, which must likewise refuse it cleanly or accept it.
"""
from __future__ import annotations

import resource

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from modaldef.mesh.io import read_mesh, write_tet_mesh
from modaldef.mesh.surface import validate_surface
from modaldef.mesh.types import SurfaceMesh, TetMesh
from modaldef.mesh.validate import validate_tet_mesh

from ._util import byte_mutation, fuzz_settings, outcome, workdir

N = 250  # cases per format


def _cube() -> TetMesh:
    nodes = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0, 0, 1], [1, 0, 1], [0, 1, 1], [1, 1, 1]],
                     dtype=float) * 0.1
    tets = np.array([[0, 1, 3, 5], [0, 3, 2, 6], [0, 5, 4, 6], [3, 5, 6, 7], [0, 3, 6, 5]])
    from modaldef.mesh.validate import signed_volumes

    neg = signed_volumes(nodes, tets) < 0
    tets[neg] = tets[neg][:, [0, 2, 1, 3]]
    return TetMesh(nodes, tets, tet_regions=np.array([1, 1, 2, 2, 3]))


def _veg_text() -> str:
    m = _cube()
    v = "\n".join(f"{i + 1} {x:.6g} {y:.6g} {z:.6g}" for i, (x, y, z) in enumerate(m.nodes))
    e = "\n".join(f"{i + 1} " + " ".join(str(k + 1) for k in t) for i, t in enumerate(m.tets))
    return (f"# vega\n*VERTICES\n{len(m.nodes)} 3 0 0\n{v}\n*ELEMENTS\nTET\n{len(m.tets)} 4 0\n{e}\n"
            "*MATERIAL soft\nENU, 1000, 1e6, 0.4\n*MATERIAL hard\nENU, 2000, 1e7, 0.3\n"
            "*SET top\n4, 5\n*REGION\nallElements, soft\ntop, hard\n")


def _base_files() -> dict[str, dict[str, bytes]]:
    """name -> {file suffix: bytes}; written once by the project's writers, meshio and trimesh."""
    import meshio
    import trimesh

    d = workdir() / "base"
    d.mkdir(exist_ok=True)
    m = _cube()
    out: dict[str, dict[str, bytes]] = {}
    for ext in (".msh", ".mesh", ".vtu", ".vtk", ".npz"):
        write_tet_mesh(d / f"cube{ext}", m)
        out[ext] = {ext: (d / f"cube{ext}").read_bytes()}
    write_tet_mesh(d / "cube.node", m)
    out[".node+.ele"] = {".node": (d / "cube.node").read_bytes(), ".ele": (d / "cube.ele").read_bytes()}
    mm = meshio.Mesh(m.nodes, [("tetra", m.tets)], cell_data={"gmsh:physical": [m.tet_regions],
                                                              "gmsh:geometrical": [m.tet_regions]})
    for name, kw in (("msh41", dict(file_format="gmsh", binary=False)),
                     ("msh22-binary", dict(file_format="gmsh22", binary=True)),
                     ("msh41-binary", dict(file_format="gmsh", binary=True))):
        meshio.write(d / f"{name}.msh", mm, **kw)
        out[name] = {".msh": (d / f"{name}.msh").read_bytes()}
    meshio.write(d / "ascii.vtu", meshio.Mesh(m.nodes, [("tetra", m.tets)]), binary=False)
    out["vtu-ascii"] = {".vtu": (d / "ascii.vtu").read_bytes()}
    meshio.write(d / "binary.vtk", meshio.Mesh(m.nodes, [("tetra", m.tets)]), binary=True)
    out["vtk-binary"] = {".vtk": (d / "binary.vtk").read_bytes()}
    out[".veg"] = {".veg": _veg_text().encode()}
    box = trimesh.creation.box(extents=(0.1, 0.2, 0.3))
    for ext, kw in ((".obj", {}), (".ply", {"encoding": "ascii"}), (".stl", {}), (".off", {}), (".glb", {})):
        out[ext if not kw else ext + "-ascii"] = {ext: box.export(file_type=ext[1:], **kw)}
    out[".ply-binary"] = {".ply": box.export(file_type="ply")}
    out[".stl-ascii"] = {".stl": box.export(file_type="stl_ascii").encode()}
    out[".gltf"] = {".gltf": box.export(file_type="gltf", embed_buffers=True)["model.gltf"]}
    for k, v in out.items():
        out[k] = {e: (b.encode() if isinstance(b, str) else bytes(b)) for e, b in v.items()}
    return out


BASE = _base_files()
TEXT = {".msh", "msh41", ".mesh", ".vtk", ".vtu", "vtu-ascii", ".node+.ele", ".veg", ".obj", ".ply-ascii",
        ".stl-ascii", ".off", ".gltf"}


def _read_and_validate(path):
    m = read_mesh(path)
    if isinstance(m, TetMesh):
        assert m.nodes.dtype == np.float64 and m.nodes.ndim == 2 and m.nodes.shape[1] == 3
        assert m.tets.dtype == np.int64 and m.tets.ndim == 2 and m.tets.shape[1] == 4
        validate_tet_mesh(m)
    else:
        assert isinstance(m, SurfaceMesh)
        assert m.vertices.dtype == np.float64 and m.vertices.shape[1:] == (3,)
        assert m.faces.dtype == np.int64 and m.faces.shape[1:] == (3,)
        validate_surface(m)
    return m


def test_base_files_read():
    """The unmutated base files are valid: the fuzzing starts from real, readable files."""
    for name, files in BASE.items():
        d = workdir() / "ok" / name
        d.mkdir(parents=True, exist_ok=True)
        for ext, b in files.items():
            (d / f"m{ext}").write_bytes(b)
        assert _read_and_validate(d / f"m{next(iter(files))}") is not None, name


@pytest.mark.parametrize("name", sorted(BASE))
def test_mutated(name):
    files = BASE[name]
    text = name in TEXT
    d = workdir() / "mut" / name
    d.mkdir(parents=True, exist_ok=True)
    exts = list(files)

    @fuzz_settings(N)
    @given(st.data())
    def run(data):
        # mutate one file of the set (both .node and .ele sometimes)
        cases.append(1)
        which = data.draw(st.sets(st.sampled_from(exts), min_size=1))
        for ext, b in files.items():
            (d / f"m{ext}").write_bytes(data.draw(byte_mutation(b, text=text)) if ext in which else b)
        outcome(_read_and_validate, d / f"m{exts[0]}")

    cases: list[int] = []
    run()
    print(f"[fuzz] {len(cases)} cases")


_LINE = st.lists(st.sampled_from(["1", "0", "-1", "3", "4", "10", "nan", "inf", "1e300", "999999999999",
                                  "0.5", "*VERTICES", "*ELEMENTS", "TET", "*MATERIAL", "ENU", "*SET", "*REGION",
                                  "*INCLUDE", "allElements", "v", "f", "vt", "OFF", "ply", "solid", "facet",
                                  "$MeshFormat", "$Nodes", "$Elements", "2.2", "4.1", "Vertices", "Tetrahedra",
                                  "POINTS", "CELLS", "CELL_TYPES", "#", ",", "a"]), max_size=8).map(" ".join)
_TEXT_FILE = st.lists(_LINE, max_size=30).map(lambda ls: "\n".join(ls).encode())


@pytest.mark.parametrize("ext", [".node", ".veg", ".obj", ".off", ".ply", ".stl", ".msh", ".mesh", ".vtk"])
def test_from_scratch(ext):
    d = workdir() / "scratch" / ext[1:]
    d.mkdir(parents=True, exist_ok=True)

    @fuzz_settings(N // 2)
    @given(_TEXT_FILE, _TEXT_FILE)
    def run(a, b):
        cases.append(1)
        (d / f"m{ext}").write_bytes(a)
        if ext == ".node":
            (d / "m.ele").write_bytes(b)
        outcome(_read_and_validate, d / f"m{ext}")

    cases: list[int] = []
    run()
    print(f"[fuzz] {len(cases)} cases")


_NPZ_ARRAY = st.one_of(
    st.just(np.zeros((0, 3))), st.just(np.full((4, 3), np.nan)), st.just(np.array([[0, 1, 2, 99]])),
    st.just(np.array([[0, -1, 2, 3]])), st.just(np.zeros((2, 2, 2))), st.just(np.array("text")),
    st.just(np.array([1 + 2j, 3j])), st.just(np.zeros((4, 3), dtype=bool)), st.just(np.array([["a", "b", "c"]])),
    st.just(np.zeros((4, 3), dtype=np.float16)), st.just(np.array([[2**62, 0, 1, 2]], dtype=np.uint64)),
    st.just(np.eye(4, 3)), st.just(np.array([[0, 1, 2, 3]], dtype=np.int8)), st.just(np.zeros(5)),
    st.just(np.array([[0.5, 1, 2, 3]])), st.just(np.full((4, 3), np.inf)))


def test_npz_arrays():
    """A mesh .npz with every combination of odd arrays under nodes / tets / regions."""
    d = workdir() / "npz"
    d.mkdir(parents=True, exist_ok=True)
    good = _cube()

    @fuzz_settings(N)
    @given(st.dictionaries(st.sampled_from(["nodes", "tets", "regions", "other"]),
                           st.one_of(_NPZ_ARRAY, st.sampled_from(["good"])), max_size=4))
    def run(arrays):
        cases.append(1)
        real = {"nodes": good.nodes, "tets": good.tets, "regions": good.tet_regions, "other": np.zeros(1)}
        arrays = {k: (real[k] if isinstance(v, str) else v) for k, v in arrays.items()}
        np.savez(d / "m.npz", **arrays)
        outcome(_read_and_validate, d / "m.npz")

    cases: list[int] = []
    run()
    print(f"[fuzz] {len(cases)} cases")


HUGE = 10**12


def _huge_headers(d):
    """Files whose headers claim 10^12 nodes / tets over a few bytes of data."""
    yield "m.node", f"{HUGE} 3 0 0\n0 0 0 0\n", "m.ele", "1 4 0\n0 0 0 0 0\n"
    yield "n.node", "4 3 0 0\n0 0 0 0\n1 1 0 0\n2 0 1 0\n3 0 0 1\n", "n.ele", f"{HUGE} 4 0\n0 0 1 2 3\n"
    yield "a.veg", f"*VERTICES\n{HUGE} 3 0 0\n1 0 0 0\n*ELEMENTS\nTET\n1 4 0\n1 1 1 1 1\n", None, None
    yield "b.veg", f"*VERTICES\n1 3 0 0\n1 0 0 0\n*ELEMENTS\nTET\n{HUGE} 4 0\n1 1 1 1 1\n", None, None
    yield "a.msh", f"$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n{HUGE}\n1 0 0 0\n$EndNodes\n", None, None
    yield "b.msh", (f"$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n1\n1 0 0 0\n$EndNodes\n$Elements\n{HUGE}\n"
                    "1 4 2 0 1 1 1 1 1\n$EndElements\n"), None, None
    yield "c.msh", (f"$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\n1 {HUGE} 1 {HUGE}\n3 1 0 {HUGE}\n1\n0 0 0\n"
                    "$EndNodes\n"), None, None
    yield "a.mesh", f"MeshVersionFormatted 2\nDimension 3\nVertices\n{HUGE}\n0 0 0 0\nEnd\n", None, None
    yield "b.mesh", (f"MeshVersionFormatted 2\nDimension 3\nVertices\n1\n0 0 0 0\nTetrahedra\n{HUGE}\n"
                     "1 1 1 1 0\nEnd\n"), None, None
    yield "a.vtk", f"# vtk DataFile Version 4.2\nx\nASCII\nDATASET UNSTRUCTURED_GRID\nPOINTS {HUGE} double\n0 0 0\n", \
        None, None
    yield "b.vtk", (f"# vtk DataFile Version 4.2\nx\nBINARY\nDATASET UNSTRUCTURED_GRID\nPOINTS {HUGE} double\n"
                    "\0\0\0\0\0\0\0\0"), None, None
    yield "c.vtk", ("# vtk DataFile Version 4.2\nx\nASCII\nDATASET UNSTRUCTURED_GRID\nPOINTS 1 double\n0 0 0\n"
                    f"CELLS {HUGE} {HUGE}\n4 0 0 0 0\n"), None, None
    yield "a.vtu", ('<VTKFile type="UnstructuredGrid"><UnstructuredGrid>'
                    f'<Piece NumberOfPoints="{HUGE}" NumberOfCells="{HUGE}"><Points>'
                    '<DataArray type="Float64" NumberOfComponents="3" format="ascii">0 0 0</DataArray>'
                    '</Points></Piece></UnstructuredGrid></VTKFile>'), None, None
    yield "a.off", f"OFF\n{HUGE} {HUGE} 0\n0 0 0\n", None, None
    yield "a.ply", (f"ply\nformat binary_little_endian 1.0\nelement vertex {HUGE}\nproperty float x\n"
                    "property float y\nproperty float z\nend_header\n\0\0\0\0"), None, None
    yield "a.stl", "\0" * 80 + "\xff\xff\xff\xff" + "\0" * 50, None, None


def test_huge_header_counts_do_not_allocate():
    """A header claiming 10^12 (or 10^9) nodes or tets is refused without allocating them."""
    d = workdir() / "huge"
    d.mkdir(parents=True, exist_ok=True)
    global HUGE
    for huge in (10**12, 10**9, 3 * 10**8):
        HUGE = huge
        for name, text, name2, text2 in _huge_headers(d):
            (d / name).write_bytes(text.encode("latin-1"))
            if name2:
                (d / name2).write_bytes(text2.encode())
            before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kB, the peak so far
            assert outcome(_read_and_validate, d / name) is None, name
            grew = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
            assert grew < 256_000, f"{name} ({huge}): peak memory grew by {grew / 1e3:.0f} MB"
