"""Check triangle surfaces: usable at all (validate_surface), and closed enough to fill with tets.

A surface can be tetrahedralized as a solid when every edge has exactly two faces that cross it
in opposite directions (closed, manifold, consistently wound).  Several disconnected components
are fine as long as each is closed.  Anything else (open scans, polygon soups, non-manifold CAD
exports) is embedded in a lattice instead (``--embed``).
"""
from __future__ import annotations

import numpy as np

from ..errors import MeshError, _ids
from .types import SurfaceMesh


def _name(surface: SurfaceMesh) -> str:
    return f"surface '{surface.source}'" if surface.source else "surface"


def validate_surface(surface: SurfaceMesh) -> SurfaceMesh:
    """Check shapes, finiteness and face indices; return a SurfaceMesh with float64 / int64 arrays.

    Degenerate (zero-area) faces are allowed; their count is stored in
    ``extra['n_degenerate_faces']``.
    """
    name = _name(surface)
    verts = np.asarray(surface.vertices)
    faces = np.asarray(surface.faces)
    if verts.size == 0 or faces.size == 0:
        raise MeshError(f"{name} is empty ({verts.shape[0] if verts.ndim else 0} vertices, "
                        f"{faces.shape[0] if faces.ndim else 0} faces): give a mesh with triangles")
    if verts.ndim != 2 or verts.shape[1] != 3:
        raise MeshError(f"{name}: vertices have shape {verts.shape}, expected (n_verts, 3)")
    if faces.ndim != 2 or faces.shape[1] != 3:
        cols = faces.shape[1] if faces.ndim == 2 else "?"
        raise MeshError(f"{name}: faces have shape {faces.shape} ({cols} corners each), expected (n_faces, 3) "
                        "triangles: triangulate the surface first")
    if not np.issubdtype(verts.dtype, np.number) or np.iscomplexobj(verts):
        raise MeshError(f"{name}: vertices have type {verts.dtype}, expected real numbers")
    if not np.issubdtype(faces.dtype, np.integer):
        if not np.issubdtype(faces.dtype, np.floating) or not np.all(np.isfinite(faces)) \
                or not np.all(faces == np.round(faces)):
            raise MeshError(f"{name}: faces have type {faces.dtype} with non-integer entries: expected vertex indices")
    verts = np.ascontiguousarray(verts, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)

    bad = np.flatnonzero(~np.isfinite(verts).all(axis=1))
    if bad.size:
        raise MeshError(f"{name}: vertices {_ids(bad)} have NaN or infinite coordinates: fix or remove them")
    bad = np.flatnonzero(((faces < 0) | (faces >= verts.shape[0])).any(axis=1))
    if bad.size:
        raise MeshError(f"{name}: faces {_ids(bad)} use vertex indices outside 0..{verts.shape[0] - 1}: "
                        "indices must be 0-based")
    area2 = np.linalg.norm(np.cross(verts[faces[:, 1]] - verts[faces[:, 0]],
                                    verts[faces[:, 2]] - verts[faces[:, 0]]), axis=1)
    diag = float(np.linalg.norm(np.ptp(verts, axis=0)))
    n_degenerate = int(np.count_nonzero(area2 <= 1e-14 * diag * diag))
    extra = dict(surface.extra)
    extra["n_degenerate_faces"] = n_degenerate
    return SurfaceMesh(verts, faces, source=surface.source, extra=extra)


def edge_counts(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Undirected edges of the non-collapsed faces.

    Returns (edges (n_edges, 2) int64 sorted pairs, count (n_edges,) faces per edge,
    same_dir (n_edges,) number of faces beyond one that traverse the edge the same way).
    Faces that repeat a vertex have no area and are left out.
    """
    faces = np.asarray(faces, dtype=np.int64)
    ok = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    f = faces[ok]
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])  # (3 n_faces, 2)
    forward = directed[:, 0] < directed[:, 1]
    und = np.sort(directed, axis=1)
    edges, inverse, count = np.unique(und, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    n_fwd = np.bincount(inverse, weights=forward, minlength=len(edges)).astype(np.int64)
    # consistently wound: as many faces cross an edge one way as the other way
    imbalance = np.abs(2 * n_fwd - count)
    return edges, count, imbalance


def surface_problems(surface: SurfaceMesh) -> list[str]:
    """Why the surface cannot be tetrahedralized as a solid; empty when it can.

    Each entry reads after 'the surface is ...', e.g. 'open (34 boundary edges)',
    'non-manifold (2 edges shared by more than two faces)', 'inconsistently wound (12 edges)'.
    """
    faces = np.asarray(surface.faces, dtype=np.int64)
    edges, count, imbalance = edge_counts(faces)
    problems = []
    if edges.shape[0] == 0:
        return ["made only of collapsed faces (no edges)"]
    n_open = int(np.count_nonzero(count == 1))
    n_nonman = int(np.count_nonzero(count > 2))
    n_wound = int(np.count_nonzero((count == 2) & (imbalance != 0)))
    if n_open:
        where = ""
        n_comp, comp_of_vertex = _components(faces, int(np.asarray(surface.vertices).shape[0]))
        if n_comp > 1:
            open_comps = np.unique(comp_of_vertex[edges[count == 1, 0]]).size
            where = f" in {'all' if open_comps == n_comp else f'{open_comps} of'} {n_comp} components"
        problems.append(f"open ({n_open} boundary {_plural(n_open, 'edge')}{where})")
    if n_nonman:
        problems.append(f"non-manifold ({n_nonman} {_plural(n_nonman, 'edge')} shared by more than two faces)")
    if n_wound:
        problems.append(f"inconsistently wound ({n_wound} {_plural(n_wound, 'edge')} where neighbouring faces "
                        "disagree on orientation)")
    return problems


def _plural(n: int, word: str) -> str:
    return word if n == 1 else word + "s"


def _components(faces: np.ndarray, n_verts: int) -> tuple[int, np.ndarray]:
    """Connected components of the vertices used by faces: (count, (n_verts,) label; -1 unused)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    rows = np.concatenate([faces[:, 0], faces[:, 1]])
    cols = np.concatenate([faces[:, 1], faces[:, 2]])
    graph = coo_matrix((np.ones(rows.size, np.int8), (rows, cols)), shape=(n_verts, n_verts))
    _, labels = connected_components(graph, directed=False)
    used = np.zeros(n_verts, dtype=bool)
    used[faces.ravel()] = True
    labels = np.where(used, labels, -1)
    uniq, labels_c = np.unique(labels[used], return_inverse=True)
    out = np.full(n_verts, -1, np.int64)
    out[used] = labels_c.reshape(-1)
    return int(uniq.size), out


def require_closed_manifold(surface: SurfaceMesh) -> None:
    """Raise MeshError unless the surface is closed, manifold and consistently wound."""
    problems = surface_problems(surface)
    if problems:
        raise MeshError(f"{_name(surface)} is {' and '.join(problems)}: it cannot be tetrahedralized as a solid; "
                        "use --embed to put it in a lattice instead")


__all__ = ["validate_surface", "surface_problems", "require_closed_manifold", "edge_counts"]
