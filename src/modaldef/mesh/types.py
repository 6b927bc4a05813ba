"""Plain mesh containers passed between pipeline stages (immutable by convention)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class TetMesh:
    """A tetrahedral mesh.

    nodes: (n_nodes, 3) float64.  tets: (n_tets, 4) int64, 0-based, positively oriented
    after validation.  tet_regions: (n_tets,) int64 region tags from the file, or None.
    tet_materials: optional per-tet material columns from the file (e.g. Vega .veg):
    dict with 'young', 'poisson', 'density' each (n_tets,) float64.
    """

    nodes: np.ndarray
    tets: np.ndarray
    tet_regions: np.ndarray | None = None
    tet_materials: dict | None = None
    source: str = ""

    @property
    def n_nodes(self) -> int:
        return int(self.nodes.shape[0])

    @property
    def n_tets(self) -> int:
        return int(self.tets.shape[0])


@dataclass(frozen=True)
class SurfaceMesh:
    """A triangle surface, possibly open, non-manifold or a polygon soup.

    vertices: (n_verts, 3) float64.  faces: (n_faces, 3) int64, 0-based.
    """

    vertices: np.ndarray
    faces: np.ndarray
    source: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])
