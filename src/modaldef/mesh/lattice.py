"""Embedding lattice (paper section 4): a coarse tet volume around any surface.

The surface may be a polygon soup, open, non-manifold, in many pieces, or a dense scan: the
lattice only needs to cover it.  Cells touched by the surface are kept, plus every cell the
outside cannot reach by flood fill (the interior of closed parts); each kept cube is cut into
six Kuhn tets, so the lattice conforms.
"""
from __future__ import annotations

import numpy as np

from ..errors import OptionError
from .shapes import grid_tets
from .types import SurfaceMesh, TetMesh


def _surface_samples(vertices: np.ndarray, faces: np.ndarray, h: float) -> np.ndarray:
    """Points on every triangle no further than ~h/3 apart (vertices included)."""
    tri = vertices[faces]                                   # (n_faces, 3, 3)
    edge = np.linalg.norm(tri - tri[:, [1, 2, 0]], axis=2).max(axis=1)
    res = np.maximum(1, np.ceil(edge / (h / 3.0))).astype(int)
    pts = [vertices]
    for r in np.unique(res):
        sel = tri[res == r]
        # barycentric grid with r subdivisions per edge
        i, j = np.meshgrid(np.arange(r + 1), np.arange(r + 1), indexing="ij")
        keep = (i + j) <= r
        a, b = i[keep] / r, j[keep] / r
        w = np.stack([1 - a - b, a, b], axis=1)             # (n_w, 3)
        pts.append(np.einsum("wk,fkd->fwd", w, sel).reshape(-1, 3))
    return np.concatenate(pts)


def lattice_mesh(surface: SurfaceMesh, n_cells: int = 10, fill_interior: bool = True) -> TetMesh:
    """Coarse tet lattice covering `surface`, n_cells cubes along its longest bounding-box side."""
    if int(n_cells) != n_cells or n_cells < 1 or n_cells > 400:
        raise OptionError(f"--lattice must be an integer between 1 and 400, got {n_cells}")
    v = np.asarray(surface.vertices, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    ext = hi - lo
    h = float(ext.max()) / n_cells
    if not h > 0:
        raise OptionError("the surface has zero size (all vertices coincide); nothing to embed")
    dims = np.maximum(1, np.ceil(ext / h - 1e-9).astype(int))
    # Centre the grid on the surface so the margins are even.
    origin = lo - (dims * h - ext) / 2.0
    # Pad by one cell on every side for the flood fill.
    occ = np.zeros(tuple(dims + 2), dtype=bool)
    pts = _surface_samples(v, np.asarray(surface.faces), h)
    cell = np.clip(np.floor((pts - origin) / h).astype(int), 0, dims - 1) + 1
    occ[cell[:, 0], cell[:, 1], cell[:, 2]] = True
    if fill_interior:
        from scipy import ndimage  # here: its import takes ~0.07 s

        # Outside = empty cells connected (6-neighbour) to the padding; the rest is solid.
        labels, _ = ndimage.label(~occ)
        outside = labels == labels[0, 0, 0]
        occ = ~outside
    occ = occ[1:-1, 1:-1, 1:-1]
    nodes, tets = grid_tets(*dims)
    nodes = origin + nodes * (dims * h)
    # grid_tets emits 6 tets per cell in C order of (i, j, k): keep those of occupied cells.
    keep = np.repeat(occ.ravel(), 6)
    tets = tets[keep]
    used = np.unique(tets)
    remap = np.full(len(nodes), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return TetMesh(nodes[used], remap[tets], source=f"lattice({n_cells}) of {surface.source}")
