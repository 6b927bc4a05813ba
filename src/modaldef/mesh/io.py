"""Read tet meshes and triangle surfaces from files; write tet meshes.

Tet meshes (-> :class:`TetMesh`): Gmsh ``.msh`` (2.2 ASCII/binary, 4.1), Medit ``.mesh``, ``.vtk``,
``.vtu`` (through meshio), TetGen ``.node`` + ``.ele``, Vega ``.veg`` and ``.npz`` (own readers).
Surfaces (-> :class:`SurfaceMesh`): ``.obj .ply .stl .off .gltf .glb`` through trimesh, with the
vertex count and order kept exactly as in the file (STL stores every triangle's corners apart:
its bit-identical corners are merged, in order of first appearance).

Region tags: Gmsh physical tags, Medit refs, or a VTK cell array named region / regions /
CellEntityIds -> ``tet_regions`` (all-zero Gmsh/Medit tags, the writers' default, mean none).
Quadratic tets (tetra10) keep their 4 corners; validation then drops the unused mid-edge nodes.
Vega ``.veg``: ``*VERTICES``, ``*ELEMENTS`` / ``TET``, ``*MATERIAL`` with ``ENU, density, E, nu``,
``*SET`` and ``*REGION`` (``allElements`` included) -> ``tet_materials`` per tet, and
``tet_regions`` = index of the ``*REGION`` line; ``*INCLUDE`` is followed, other sections skipped.

Every problem with a file raises :class:`MeshError` with one line naming the file, the problem
and what to do; no meshio / trimesh / numpy traceback escapes.
"""
from __future__ import annotations

import contextlib
import logging
import os
import warnings
from pathlib import Path

import numpy as np

from ..errors import MeshError, _ids
from .types import SurfaceMesh, TetMesh

TET_EXTENSIONS = (".msh", ".mesh", ".vtk", ".vtu", ".node", ".ele", ".veg", ".npz")
SURFACE_EXTENSIONS = (".obj", ".ply", ".stl", ".off", ".gltf", ".glb")
WRITE_EXTENSIONS = (".msh", ".mesh", ".vtu", ".vtk", ".npz", ".node")

# meshio cell-data names that carry a region tag, in order of preference (compared lower-case)
_REGION_KEYS = ("gmsh:physical", "medit:ref", "region", "regions", "cellentityids")
# writers fill these with 0 when the mesh has no regions: all-zero means "no regions"
_DEFAULT_ZERO_KEYS = ("gmsh:physical", "medit:ref")


def _supported() -> str:
    return ("tet meshes " + " ".join(TET_EXTENSIONS) + "; surfaces " + " ".join(SURFACE_EXTENSIONS))


def _reason(exc: BaseException) -> str:
    """One short line out of a library exception."""
    text = str(exc).strip().splitlines()
    line = text[0].strip() if text else ""
    line = line if line else type(exc).__name__
    return line if len(line) <= 160 else line[:157] + "..."


@contextlib.contextmanager
def _quiet(logger: str):
    """Silence a library's warnings and log lines for the duration (we report problems ourselves)."""
    log = logging.getLogger(logger)
    level = log.level
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        log.setLevel(logging.ERROR)
        try:
            yield
        finally:
            log.setLevel(level)


@contextlib.contextmanager
def _memory_cap(path: Path):
    """Cap the address space while a library reader runs, so that a header claiming 10^12 nodes
    fails with MemoryError at once instead of allocating (or overcommitting) terabytes.

    The cap is the current address space plus a budget scaled by the file size (a real mesh needs
    well under 200 bytes of memory per byte of file, compressed VTU included); no-op where the
    platform has no setrlimit.
    """
    try:
        import resource
    except ImportError:  # pragma: no cover - Windows
        yield
        return
    try:
        with open("/proc/self/statm") as fh:
            current = int(fh.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):  # pragma: no cover - not Linux
        yield
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    budget = current + max(2 << 30, 200 * path.stat().st_size)
    if (soft != resource.RLIM_INFINITY and soft <= budget) or (hard != resource.RLIM_INFINITY and hard < budget):
        yield
        return
    try:
        resource.setrlimit(resource.RLIMIT_AS, (budget, hard))
    except (ValueError, OSError):  # pragma: no cover
        yield
        return
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def _check_file(path: Path) -> None:
    """Raise MeshError when `path` is missing, not a file, unreadable or empty."""
    if not path.exists():
        raise MeshError(f"mesh file '{path}' not found: check the path and the file name")
    if path.is_dir():
        raise MeshError(f"mesh file '{path}' is a directory, not a file: give the mesh file itself")
    try:
        with open(path, "rb") as fh:
            head = fh.read(1)
    except OSError as exc:
        raise MeshError(f"mesh file '{path}' cannot be opened ({_reason(exc)}): check its permissions") from None
    if not head:
        raise MeshError(f"mesh file '{path}' is empty (0 bytes): export the mesh again")


def read_mesh(path: str | os.PathLike) -> TetMesh | SurfaceMesh:
    """Read a mesh file; the extension (any case) picks the reader.

    Returns a :class:`TetMesh` (nodes (n_nodes, 3) float64, tets (n_tets, 4) int64 0-based,
    tet_regions (n_tets,) int64 or None, tet_materials for .veg) for volume formats, or a
    :class:`SurfaceMesh` (vertices (n_verts, 3) float64, faces (n_faces, 3) int64) for surface
    formats and for volume files that hold triangles but no tets.  The mesh is not validated
    here: pass a TetMesh through :func:`modaldef.mesh.validate.validate_tet_mesh`.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in TET_EXTENSIONS and ext not in SURFACE_EXTENSIONS:
        raise MeshError(f"mesh file '{path}' has an unknown extension '{path.suffix}': "
                        f"use one of {_supported()}")
    if ext in (".node", ".ele"):
        return _read_tetgen(path)
    _check_file(path)
    if ext == ".veg":
        return _read_veg(path)
    if ext == ".npz":
        return _read_npz(path)
    if ext in SURFACE_EXTENSIONS:
        return _read_surface(path)
    return _read_meshio(path)


# ---------------------------------------------------------------------------------------------
# meshio formats


def _read_meshio(path: Path) -> TetMesh | SurfaceMesh:
    import meshio

    # the format's own reader: meshio.read() tries several formats, prints, and calls sys.exit
    fmt, reader = {".msh": ("Gmsh", meshio.gmsh.read), ".mesh": ("Medit", meshio.medit.read),
                   ".vtk": ("VTK", meshio.vtk.read), ".vtu": ("VTU", meshio.vtu.read)}[path.suffix.lower()]
    try:
        with _quiet("meshio"), _memory_cap(path):
            m = reader(str(path))
    except MemoryError:
        raise MeshError(f"mesh file '{path}' declares more nodes or cells than it can hold (or is too large to "
                        "read into memory): the file is corrupt or truncated; export it again") from None
    except (Exception, SystemExit) as exc:  # ReadError, ValueError, IndexError, XML errors, ...
        raise MeshError(f"mesh file '{path}' cannot be read as {fmt} ({_reason(exc)}): "
                        "check that it is a valid, complete file") from None

    points = np.asarray(m.points)
    types = [block.type for block in m.cells]
    tet_blocks = [i for i, t in enumerate(types) if t in ("tetra", "tetra10")]
    tri_blocks = [i for i, t in enumerate(types) if t in ("triangle", "triangle6")]
    if not tet_blocks and not tri_blocks:
        found = ", ".join(sorted(set(types))) or "no cells"
        raise MeshError(f"mesh file '{path}' has no tetrahedra and no triangles (found {found}): "
                        "export a 3D tetrahedral mesh or a triangle surface")
    if points.ndim != 2 or points.shape[0] == 0:
        raise MeshError(f"mesh file '{path}' has no points: export the mesh again")
    # a planar mesh (2 coordinates, or z == 0 everywhere and no tets) is a 2D mesh, not a surface
    if points.shape[1] == 2 or (points.shape[1] == 3 and not tet_blocks and not np.any(points[:, 2])):
        raise MeshError(f"mesh file '{path}' is a 2D mesh ({points.shape[1]} coordinates, no tets): "
                        "modaldef needs a 3D solid; mesh the volume in 3D")
    if points.shape[1] != 3:
        raise MeshError(f"mesh file '{path}' has points with {points.shape[1]} coordinates: expected 3 (x, y, z)")
    points = np.ascontiguousarray(points, dtype=np.float64)
    for i in tet_blocks + tri_blocks:
        data, need = np.asarray(m.cells[i].data), (4 if i in tet_blocks else 3)
        if data.ndim != 2 or data.shape[1] < need or not np.issubdtype(data.dtype, np.integer):
            raise MeshError(f"mesh file '{path}' has {types[i]} cells of shape {data.shape} ({data.dtype}): "
                            f"expected {need} integer node indices per cell; the file is corrupt, export it again")

    if not tet_blocks:
        faces = np.concatenate([np.asarray(m.cells[i].data)[:, :3] for i in tri_blocks]).astype(np.int64)
        return SurfaceMesh(points, faces, source=str(path), extra={"format": fmt.lower()})

    tets = np.concatenate([np.asarray(m.cells[i].data)[:, :4] for i in tet_blocks]).astype(np.int64)
    regions = None
    by_lower = {k.lower(): k for k in m.cell_data}
    for key in _REGION_KEYS:
        if key in by_lower:
            arrays = m.cell_data[by_lower[key]]
            try:
                tags = np.concatenate([np.asarray(arrays[i]).reshape(-1) for i in tet_blocks])
            except (IndexError, ValueError):
                continue
            if tags.shape[0] != tets.shape[0] or not np.issubdtype(tags.dtype, np.number):
                continue
            if key in _DEFAULT_ZERO_KEYS and not np.any(tags):
                break
            regions = tags.astype(np.int64)
            break
    return TetMesh(points, tets, tet_regions=regions, source=str(path))


# ---------------------------------------------------------------------------------------------
# npz


def _read_npz(path: Path) -> TetMesh:
    with open(path, "rb") as fh:
        if fh.read(2) != b"PK":  # not a zip: numpy would fall back to unpickling
            raise MeshError(f"mesh file '{path}' is not a .npz archive: save it with "
                            "numpy.savez(path, nodes=..., tets=...)")
    try:
        with np.load(path, allow_pickle=False) as data:
            keys = list(data.keys())
            if "nodes" not in keys or "tets" not in keys:
                raise MeshError(f"mesh file '{path}' has arrays {', '.join(keys) or '(none)'}: "
                                "a .npz mesh needs 'nodes' (n, 3) and 'tets' (m, 4), optionally 'regions' (m,)")
            nodes = np.asarray(data["nodes"])
            tets = np.asarray(data["tets"])
            regions = np.asarray(data["regions"]) if "regions" in keys else None
    except MeshError:
        raise
    except Exception as exc:  # BadZipFile, pickled object arrays, truncated members, ...
        raise MeshError(f"mesh file '{path}' cannot be read as .npz ({_reason(exc)}): "
                        "save it with numpy.savez(path, nodes=..., tets=...)") from None
    if nodes.ndim != 2 or nodes.shape[1] != 3:
        raise MeshError(f"mesh file '{path}': 'nodes' has shape {nodes.shape}, expected (n_nodes, 3)")
    if tets.ndim != 2 or tets.shape[1] != 4:
        raise MeshError(f"mesh file '{path}': 'tets' has shape {tets.shape}, expected (n_tets, 4)")
    if not np.issubdtype(nodes.dtype, np.number) or not np.issubdtype(tets.dtype, np.integer):
        raise MeshError(f"mesh file '{path}': 'nodes' must be numbers ({nodes.dtype}) and 'tets' integers "
                        f"({tets.dtype})")
    if regions is not None:
        if regions.shape != (tets.shape[0],) or not np.issubdtype(regions.dtype, np.integer):
            raise MeshError(f"mesh file '{path}': 'regions' has shape {regions.shape} and type {regions.dtype}, "
                            f"expected ({tets.shape[0]},) integers, one per tet")
        regions = regions.astype(np.int64)
    return TetMesh(np.ascontiguousarray(nodes, dtype=np.float64), tets.astype(np.int64),
                   tet_regions=regions, source=str(path))


# ---------------------------------------------------------------------------------------------
# TetGen .node / .ele


def _data_lines(path: Path) -> list[tuple[int, list[str]]]:
    """(line number, tokens) of the non-blank lines, '#' comments stripped, commas as spaces."""
    try:
        text = path.read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError:
        raise MeshError(f"mesh file '{path}' is not a text file: expected an ASCII TetGen/Vega file") from None
    except OSError as exc:
        raise MeshError(f"mesh file '{path}' cannot be opened ({_reason(exc)}): check its permissions") from None
    out = []
    for num, line in enumerate(text.splitlines(), start=1):
        tokens = line.split("#", 1)[0].replace(",", " ").split()
        if tokens:
            out.append((num, tokens))
    return out


def _header_ints(path: Path, lines, what: str, n_min: int) -> list[int]:
    if not lines:
        raise MeshError(f"mesh file '{path}' has no data (only comments or blank lines): export it again")
    num, tokens = lines[0]
    try:
        vals = [int(t) for t in tokens]
    except ValueError:
        vals = []
    if len(vals) < n_min:
        raise MeshError(f"mesh file '{path}' line {num}: expected the header '{what}', got '{' '.join(tokens)}'")
    return vals


def _table(path: Path, rows, n_cols: int, what: str) -> np.ndarray:
    """Stack `rows` of tokens into a float64 array, checking every row has n_cols columns."""
    lens = np.fromiter((len(t) for _, t in rows), dtype=np.int64, count=len(rows))
    bad = np.flatnonzero(lens != n_cols)
    if bad.size:
        num, tokens = rows[int(bad[0])]
        raise MeshError(f"mesh file '{path}' line {num}: a {what} row has {len(tokens)} columns, expected {n_cols}: "
                        "check the header counts")
    try:
        return np.array([t for _, t in rows], dtype=np.float64)
    except ValueError:
        for num, tokens in rows:
            try:
                [float(t) for t in tokens]
            except ValueError:
                raise MeshError(f"mesh file '{path}' line {num}: cannot read '{' '.join(tokens)}' as numbers") from None
        raise


def _read_tetgen(path: Path) -> TetMesh:
    node_path, ele_path = path.with_suffix(".node"), path.with_suffix(".ele")
    for p in (node_path, ele_path):
        if not p.exists() and p != path:
            raise MeshError(f"TetGen mesh '{path}' needs its companion file '{p.name}' next to it: "
                            "put the .node and .ele files in the same folder")
        _check_file(p)

    # .node: <n_points> <dim> <n_attributes> <n_boundary_markers>, then <id> x y z [attrs] [marker]
    lines = _data_lines(node_path)
    head = _header_ints(node_path, lines, "<n_points> <dim> <n_attributes> <boundary_marker>", 2)
    n_pts, dim = head[0], head[1]
    n_attr = head[2] if len(head) > 2 else 0
    n_mark = head[3] if len(head) > 3 else 0
    if dim != 3:
        raise MeshError(f"mesh file '{node_path}' has {dim}D points: modaldef needs a 3D tet mesh")
    body = lines[1:1 + n_pts]
    if len(body) < n_pts or n_pts <= 0:
        raise MeshError(f"mesh file '{node_path}' declares {n_pts} points but has {len(body)}: "
                        "the file is truncated or its header is wrong")
    table = _table(node_path, body, 1 + 3 + n_attr + (1 if n_mark else 0), "point")
    node_ids = table[:, 0].astype(np.int64)
    nodes = np.ascontiguousarray(table[:, 1:4])

    # .ele: <n_tets> <nodes_per_tet (4|10)> <n_region_attributes>, then <id> n0 n1 n2 n3 [...] [region]
    lines = _data_lines(ele_path)
    head = _header_ints(ele_path, lines, "<n_tets> <nodes_per_tet> <region_attribute>", 2)
    n_tets, per_tet = head[0], head[1]
    n_reg = head[2] if len(head) > 2 else 0
    if per_tet not in (4, 10):
        raise MeshError(f"mesh file '{ele_path}' has {per_tet} nodes per tet: expected 4 (or 10)")
    body = lines[1:1 + n_tets]
    if len(body) < n_tets or n_tets <= 0:
        raise MeshError(f"mesh file '{ele_path}' declares {n_tets} tets but has {len(body)}: "
                        "the file is truncated or its header is wrong")
    table = _table(ele_path, body, 1 + per_tet + n_reg, "tet")
    refs = table[:, 1:5].astype(np.int64)
    regions = table[:, 1 + per_tet].astype(np.int64) if n_reg else None

    # numbering follows the .node file's ids (0- or 1-based, or any ids at all)
    base = int(node_ids[0])
    if np.array_equal(node_ids, base + np.arange(n_pts)):
        tets = refs - base
    else:
        order = np.argsort(node_ids, kind="stable")
        pos = np.clip(np.searchsorted(node_ids[order], refs), 0, n_pts - 1)
        found = node_ids[order][pos] == refs
        if not found.all():
            bad = np.flatnonzero(~found.all(axis=1))
            raise MeshError(f"mesh file '{ele_path}': tets {_ids(bad)} use node ids missing from '{node_path.name}'")
        tets = order[pos]
    return TetMesh(nodes, tets.astype(np.int64), tet_regions=regions, source=str(path))


# ---------------------------------------------------------------------------------------------
# Vega .veg


def _veg_lines(path: Path, depth: int = 0) -> list[tuple[str, int, list[str]]]:
    """(file, line number, tokens) of a .veg file with its *INCLUDE files inlined."""
    out = []
    for num, tokens in _data_lines(path):
        if tokens[0].upper() == "*INCLUDE":
            if len(tokens) < 2 or depth > 8:
                raise MeshError(f"mesh file '{path}' line {num}: bad *INCLUDE (no file name, or nested too deep)")
            inc = path.parent / tokens[1]
            _check_file(inc)
            out.extend(_veg_lines(inc, depth + 1))
        else:
            out.append((str(path), num, tokens))
    return out


def _read_veg(path: Path) -> TetMesh:
    lines = _veg_lines(path)
    i = 0
    nodes = tets = None
    materials: dict[str, tuple[float, float, float]] = {}  # name -> (density, E, nu)
    sets: dict[str, list[int]] = {}
    region_lines: list[tuple[int, str, str]] = []  # (line, set, material)

    def err(k: int, msg: str) -> MeshError:
        f, num, _ = lines[min(k, len(lines) - 1)]
        return MeshError(f"mesh file '{f}' line {num}: {msg}")

    def section_end(k: int) -> int:
        while k < len(lines) and not lines[k][2][0].startswith("*"):
            k += 1
        return k

    while i < len(lines):
        _, _, tokens = lines[i]
        key = tokens[0].upper()
        if not key.startswith("*"):
            raise err(i, f"expected a *SECTION keyword, got '{' '.join(tokens)}'")
        if key == "*VERTICES":
            head = lines[i + 1][2] if i + 1 < len(lines) else []
            try:
                n = int(head[0])
                dim = int(head[1]) if len(head) > 1 else 3
            except (ValueError, IndexError):
                raise err(i + 1, "expected '<n_vertices> 3 0 0' after *VERTICES") from None
            if dim != 3:
                raise err(i + 1, f"vertices have {dim} coordinates: expected 3")
            rows = [(num, t) for _, num, t in lines[i + 2:i + 2 + n]]
            end = section_end(i + 2)
            if end - (i + 2) != n or n <= 0:
                raise err(i, f"*VERTICES declares {n} vertices but has {end - (i + 2)}")
            nodes = np.ascontiguousarray(_table(path, rows, 4, "vertex")[:, 1:4])
            i = end
        elif key == "*ELEMENTS":
            kind = lines[i + 1][2][0].upper() if i + 1 < len(lines) else ""
            if kind != "TET":
                raise err(i + 1, f"element type '{kind}' is not supported: only TET elements can be read")
            head = lines[i + 2][2] if i + 2 < len(lines) else []
            try:
                m = int(head[0])
                per = int(head[1]) if len(head) > 1 else 4
            except (ValueError, IndexError):
                raise err(i + 2, "expected '<n_elements> 4 0' after TET") from None
            if per != 4:
                raise err(i + 2, f"TET elements with {per} nodes: expected 4")
            rows = [(num, t) for _, num, t in lines[i + 3:i + 3 + m]]
            end = section_end(i + 3)
            if end - (i + 3) != m or m <= 0:
                raise err(i, f"*ELEMENTS declares {m} tets but has {end - (i + 3)}")
            tets = _table(path, rows, 5, "element")[:, 1:5].astype(np.int64) - 1
            i = end
        elif key == "*MATERIAL":
            if len(tokens) < 2:
                raise err(i, "*MATERIAL needs a name")
            name = tokens[1]
            row = lines[i + 1][2] if i + 1 < len(lines) else []
            if not row or row[0].upper() != "ENU":
                kind = row[0] if row else "(nothing)"
                raise err(i + 1, f"material '{name}' is {kind}: only 'ENU, density, E, nu' materials are supported")
            try:
                density, young, nu = (float(v) for v in row[1:4])
            except ValueError:  # a word, or fewer than 3 numbers
                raise err(i + 1, f"cannot read material '{name}': expected 'ENU, density, E, nu'") from None
            materials[name] = (density, young, nu)
            i = section_end(i + 1)
        elif key == "*REGION":
            end = section_end(i + 1)
            for k in range(i + 1, end):
                t = lines[k][2]
                if len(t) < 2:
                    raise err(k, "a *REGION line needs 'setName, materialName'")
                region_lines.append((k, t[0], t[1]))
            i = end
        elif key == "*SET":
            if len(tokens) < 2:
                raise err(i, "*SET needs a name")
            end = section_end(i + 1)
            try:
                sets[tokens[1]] = [int(v) for k in range(i + 1, end) for v in lines[k][2]]
            except ValueError:
                raise err(i, f"set '{tokens[1]}' must list 1-based element numbers") from None
            i = end
        else:  # *SOLVER, *CONSTRAINTS, *CUBIC ...: not ours
            i = section_end(i + 1)

    if nodes is None or tets is None:
        missing = "*VERTICES" if nodes is None else "*ELEMENTS with TET"
        raise MeshError(f"mesh file '{path}' has no {missing} section: it is not a Vega tet mesh")
    n_tets = tets.shape[0]
    if not materials:
        return TetMesh(nodes, tets, source=str(path))

    # each *REGION line gives one element set a material; region tag = order of the *REGION line
    names = list(materials)
    tet_mat = np.full(n_tets, -1, np.int64)
    regions = np.full(n_tets, -1, np.int64)
    if not region_lines and len(materials) == 1:
        tet_mat[:] = 0
    for r, (k, set_name, mat_name) in enumerate(region_lines):
        if mat_name not in materials:
            raise err(k, f"region uses material '{mat_name}' which has no *MATERIAL (known: {', '.join(names)})")
        if set_name == "allElements":
            ids = np.arange(n_tets)
        elif set_name in sets:
            ids = np.asarray(sets[set_name], dtype=np.int64) - 1
        else:
            raise err(k, f"region uses set '{set_name}' which has no *SET")
        if ids.size and (ids.min() < 0 or ids.max() >= n_tets):
            raise err(k, f"set '{set_name}' lists elements outside 1..{n_tets}")
        tet_mat[ids] = names.index(mat_name)
        regions[ids] = r
    unassigned = np.flatnonzero(tet_mat < 0)
    if unassigned.size:
        raise MeshError(f"mesh file '{path}': tets {_ids(unassigned)} (0-based) have no material: "
                        "add them to a *SET named in *REGION")
    table = np.array([materials[n] for n in names], dtype=np.float64)  # (n_materials, 3)
    tet_materials = {"density": table[tet_mat, 0], "young": table[tet_mat, 1], "poisson": table[tet_mat, 2]}
    return TetMesh(nodes, tets, tet_regions=regions if region_lines else None,
                   tet_materials=tet_materials, source=str(path))


# ---------------------------------------------------------------------------------------------
# surfaces (trimesh)


def _read_surface(path: Path) -> SurfaceMesh:
    import trimesh

    ext = path.suffix.lower()
    kwargs = {"process": False}
    if ext == ".obj":
        kwargs.update(maintain_order=True, skip_materials=True)
    try:
        with _quiet("trimesh"), _memory_cap(path):
            scene = trimesh.load_scene(str(path), file_type=ext[1:], **kwargs)
            parts = [g for g in scene.dump() if isinstance(g, trimesh.Trimesh)]
    except MemoryError:
        raise MeshError(f"mesh file '{path}' declares more vertices or faces than it can hold (or is too large "
                        "to read into memory): the file is corrupt or truncated; export it again") from None
    except Exception as exc:
        raise MeshError(f"mesh file '{path}' cannot be read as {ext[1:].upper()} ({_reason(exc)}): "
                        "check that it is a valid, complete file") from None
    parts = [g for g in parts if len(g.faces) > 0]
    if not parts:
        raise MeshError(f"mesh file '{path}' holds no triangles (it is empty, a point cloud, or not a valid "
                        f"{ext[1:].upper()} file): export a triangle mesh")

    # concatenate the scene's meshes in order, vertices and faces exactly as stored
    verts, faces, offset = [], [], 0
    for g in parts:
        v, f = np.asarray(g.vertices), np.asarray(g.faces)
        if v.ndim != 2 or v.shape[1] != 3 or not np.issubdtype(v.dtype, np.number):
            raise MeshError(f"mesh file '{path}' has vertices with {v.shape[1] if v.ndim == 2 else '?'} coordinates: "
                            "expected 3 (x, y, z) per vertex; export it again")
        if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
            raise MeshError(f"mesh file '{path}' has faces that are not triangles of vertex indices: "
                            "triangulate the surface and export it again")
        v = np.asarray(v, dtype=np.float64)
        verts.append(v)
        faces.append(np.asarray(g.faces, dtype=np.int64) + offset)
        offset += v.shape[0]
    vertices = np.ascontiguousarray(np.concatenate(verts))
    faces = np.ascontiguousarray(np.concatenate(faces))
    extra = {"format": ext[1:]}
    uv = _obj_face_uvs(path, faces) if ext == ".obj" else _gltf_face_uvs(parts)
    if uv is not None:
        extra["face_uv"] = uv
    if ext == ".stl":
        vertices, faces, n_in = _merge_identical(vertices, faces)
        extra["stl_corners_merged"] = n_in - vertices.shape[0]
    return SurfaceMesh(vertices, faces, source=str(path), extra=extra)


def _obj_face_uvs(path: Path, faces: np.ndarray) -> np.ndarray | None:
    """(n_faces, 3, 2) texture coordinates per face corner of an OBJ file (`vt` and `f v/vt`),
    converted to glTF's convention (v from the image's top: 1 - v), or None when the file has
    none or its faces do not match `faces` (the triangles trimesh read, in order)."""
    vt, corners, pos = [], [], []
    try:
        with open(path, "rb") as fh:
            for raw in fh:
                if raw.startswith(b"vt "):
                    vt.append([float(x) for x in raw.split()[1:3]])
                elif raw.startswith(b"v "):
                    pos.append(None)
                elif raw.startswith(b"f "):
                    toks = [t.split(b"/") for t in raw.split()[1:]]
                    if any(len(t) < 2 or not t[1] for t in toks):
                        return None                            # a face without texture coordinates
                    v = [int(t[0]) for t in toks]
                    t_ = [int(t[1]) for t in toks]
                    for k in range(1, len(v) - 1):             # polygons as fans, as trimesh splits them
                        corners.append(((v[0], t_[0]), (v[k], t_[k]), (v[k + 1], t_[k + 1])))
    except (OSError, ValueError, IndexError):
        return None
    if not vt or len(corners) != len(faces):
        return None
    c = np.array(corners, np.int64)                            # (n_faces, 3, 2): (v, vt), 1-based or negative
    nv, nt = len(pos), len(vt)
    vi = np.where(c[..., 0] > 0, c[..., 0] - 1, nv + c[..., 0])
    ti = np.where(c[..., 1] > 0, c[..., 1] - 1, nt + c[..., 1])
    if not np.array_equal(vi, faces) or ti.min() < 0 or ti.max() >= nt:
        return None
    uv = np.asarray(vt, np.float64)[ti]
    uv[..., 1] = 1.0 - uv[..., 1]
    return uv


def _gltf_face_uvs(parts) -> np.ndarray | None:
    """(n_faces, 3, 2) texture coordinates per face corner of glTF/GLB meshes (trimesh's per-vertex
    `visual.uv`, which trimesh stores with v from the bottom: flipped back to glTF's), or None."""
    out = []
    for g in parts:
        uv = getattr(getattr(g, "visual", None), "uv", None)
        if uv is None or len(uv) != len(g.vertices):
            return None
        uv = np.asarray(uv, np.float64).copy()
        uv[:, 1] = 1.0 - uv[:, 1]
        out.append(uv[np.asarray(g.faces)])
    return np.ascontiguousarray(np.concatenate(out)) if out else None


def _merge_identical(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Merge bit-identical vertices, keeping the order of first appearance."""
    uniq, first, inverse = np.unique(vertices, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")  # unique rows by first appearance
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return uniq[order], rank[inverse.reshape(-1)][faces], vertices.shape[0]


# ---------------------------------------------------------------------------------------------
# writing


def write_tet_mesh(path: str | os.PathLike, mesh: TetMesh) -> None:
    """Write a tet mesh to .msh (Gmsh 2.2 ASCII), .mesh, .vtu, .vtk, .npz or .node (+ .ele).

    Regions go to ``gmsh:physical`` / ``medit:ref`` / a ``region`` cell array / ``regions`` /
    the .ele region attribute.  Materials are not written (only .veg carries them).
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in WRITE_EXTENSIONS:
        raise MeshError(f"cannot write a tet mesh to '{path}': use one of {' '.join(WRITE_EXTENSIONS)}")
    nodes = np.ascontiguousarray(mesh.nodes, dtype=np.float64)
    tets = np.ascontiguousarray(mesh.tets, dtype=np.int64)
    regions = None if mesh.tet_regions is None else np.asarray(mesh.tet_regions, dtype=np.int64)
    try:
        if ext == ".npz":
            arrays = {"nodes": nodes, "tets": tets}
            if regions is not None:
                arrays["regions"] = regions
            np.savez(path, **arrays)
        elif ext == ".node":
            _write_tetgen(path, nodes, tets, regions)
        else:
            _write_meshio(path, ext, nodes, tets, regions)
    except OSError as exc:
        raise MeshError(f"cannot write '{path}' ({_reason(exc)}): check the folder exists and is writable") from None


def _write_tetgen(path: Path, nodes, tets, regions) -> None:
    with open(path, "w", encoding="ascii") as fh:
        fh.write(f"# node file written by modaldef\n{len(nodes)} 3 0 0\n")
        np.savetxt(fh, np.column_stack([np.arange(len(nodes)), nodes]), fmt=["%d", "%.17g", "%.17g", "%.17g"])
    cols = [np.arange(len(tets)), tets] + ([regions] if regions is not None else [])
    with open(path.with_suffix(".ele"), "w", encoding="ascii") as fh:
        fh.write(f"# ele file written by modaldef\n{len(tets)} 4 {1 if regions is not None else 0}\n")
        np.savetxt(fh, np.column_stack(cols), fmt="%d")


def _write_meshio(path: Path, ext: str, nodes, tets, regions) -> None:
    import meshio

    tags = regions if regions is not None else np.zeros(len(tets), np.int64)
    if ext == ".msh":  # Gmsh 2.2: meshio's 4.1 writer drops physical tags
        cell_data = {"gmsh:physical": [tags], "gmsh:geometrical": [np.ones(len(tets), np.int64)]}
        kwargs = {"file_format": "gmsh22", "binary": False}
    elif ext == ".mesh":
        cell_data = {"medit:ref": [tags]}
        kwargs = {"file_format": "medit"}
    else:
        cell_data = {"region": [regions]} if regions is not None else {}
        kwargs = {"file_format": "vtu" if ext == ".vtu" else "vtk"}
    m = meshio.Mesh(nodes, [("tetra", tets)], cell_data=cell_data)
    with _quiet("meshio"):
        meshio.write(path, m, **kwargs)


__all__ = ["read_mesh", "write_tet_mesh", "TET_EXTENSIONS", "SURFACE_EXTENSIONS", "WRITE_EXTENSIONS"]
