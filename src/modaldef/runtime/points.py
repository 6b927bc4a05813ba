"""Points where forces act or constraints hold: mesh nodes, render vertices, or surface points.

A :class:`Points` names k material points of a model in one of four ways; each maps to a sparse
(3k, 3 n_nodes) averaging matrix S (rows node-major like the modes), so the points' displacements
are S d = S W z and a force f (k, 3) at them acts on the modes as g = (S W)^T f.

- ``Points.nodes(ids)``: tet-mesh nodes;
- ``Points.vertices(ids)``: render vertices (through the model's barycentric embedding);
- ``Points.surface(triangles, bary)``: points on render triangles, barycentric (k, 3) in the
  triangle's vertices (what a ray pick returns);
- ``Points.embedded(tets, bary)``: any material point, barycentric (k, 4) in a tet.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import OptionError, _ids

KINDS = ("nodes", "vertices", "surface", "embedded")


@dataclass(frozen=True, eq=False)
class Points:
    """k material points: kind in ('nodes', 'vertices', 'surface', 'embedded'), ids (k,) int64
    (nodes, render vertices, render triangles or tets), bary (k, 3) for 'surface', (k, 4) for
    'embedded', None otherwise.  Build with the class methods."""

    kind: str
    ids: np.ndarray
    bary: np.ndarray | None = None

    def __post_init__(self):
        self.ids.setflags(write=False)
        if self.bary is not None:
            self.bary.setflags(write=False)

    # ---- constructors --------------------------------------------------------------------
    @classmethod
    def nodes(cls, ids) -> "Points":
        """Tet-mesh nodes `ids` (k,)."""
        return cls("nodes", _as_ids(ids, "node ids"))

    @classmethod
    def vertices(cls, ids) -> "Points":
        """Render vertices `ids` (k,) (they follow the nodes through the model's embedding)."""
        return cls("vertices", _as_ids(ids, "render vertex ids"))

    @classmethod
    def surface(cls, triangles, bary) -> "Points":
        """Points on render triangles `triangles` (k,) at barycentric coordinates `bary` (k, 3)."""
        tri = _as_ids(triangles, "triangle ids")
        return cls("surface", tri, _as_bary(bary, len(tri), 3, "surface"))

    @classmethod
    def embedded(cls, tets, bary) -> "Points":
        """Material points inside tets `tets` (k,) at barycentric coordinates `bary` (k, 4)."""
        tt = _as_ids(tets, "tet ids")
        return cls("embedded", tt, _as_bary(bary, len(tt), 4, "embedded"))

    # ---- use -----------------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.ids.shape[0])

    @property
    def key(self) -> tuple:
        """A hashable description (same points, same key): used to cache per-points matrices."""
        b = b"" if self.bary is None else self.bary.tobytes()
        return (self.kind, self.ids.tobytes(), b)

    def node_weights(self, model) -> tuple[np.ndarray, np.ndarray]:
        """(nodes (k, m) int64, weights (k, m) float64): point i is sum_j weights[i, j] node[nodes[i, j]]."""
        self.check(model)
        if self.kind == "nodes":
            return self.ids[:, None], np.ones((len(self), 1))
        if self.kind == "embedded":
            return model.tets[self.ids], np.asarray(self.bary, float)
        verts = self.ids[:, None] if self.kind == "vertices" else model.render_faces[self.ids]  # (k, nv)
        nodes = model.tets[model.render_tet[verts]]                                           # (k, nv, 4)
        w = model.render_bary[verts]                                                          # (k, nv, 4)
        if self.kind == "surface":
            w = w * self.bary[:, :, None]
        k = len(self)
        return nodes.reshape(k, -1), w.reshape(k, -1)

    def matrix(self, model) -> sp.csr_matrix:
        """S (3k, 3 n_nodes) CSR: the points' displacements from node displacements (node-major)."""
        nodes, w = self.node_weights(model)
        k, m = nodes.shape
        rows = np.broadcast_to(3 * np.arange(k)[:, None, None] + np.arange(3), (k, m, 3))
        cols = 3 * nodes[:, :, None] + np.arange(3)
        vals = np.broadcast_to(w[:, :, None], (k, m, 3))
        return sp.csr_matrix((vals.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * k, 3 * model.n_nodes))

    def modal_rows(self, model) -> np.ndarray:
        """S W (3k, n_modes) float64: the points' displacements per unit modal coordinate."""
        return np.asarray(self.matrix(model) @ model.modes)

    def rest_positions(self, model) -> np.ndarray:
        """(k, 3) rest positions of the points."""
        nodes, w = self.node_weights(model)
        return np.einsum("km,kmc->kc", w, model.rest_positions[nodes])

    def check(self, model) -> None:
        """Raise OptionError naming the ids that are out of range for this model."""
        limit = {"nodes": model.n_nodes, "vertices": model.n_render_vertices,
                 "surface": len(model.render_faces), "embedded": model.n_tets}[self.kind]
        bad = np.where((self.ids < 0) | (self.ids >= limit))[0]
        if bad.size:
            what, many = {"nodes": ("node", "nodes"), "vertices": ("render vertex", "render vertices"),
                          "surface": ("render triangle", "render triangles"), "embedded": ("tet", "tets")}[self.kind]
            raise OptionError(f"{what} ids {_ids(self.ids[bad])} are out of range: the model has {limit} "
                              f"{many} (ids are 0-based)")


def as_points(points) -> Points:
    """A Points as is; a sequence of ints as node ids (``Points.nodes``)."""
    if isinstance(points, Points):
        return points
    return Points.nodes(points)


def _as_ids(ids, what: str) -> np.ndarray:
    a = np.asarray(ids)
    if a.ndim == 0:
        a = a.reshape(1)
    if a.ndim != 1:
        raise OptionError(f"{what} must be a 1-d list of integers, got an array of shape {a.shape}")
    if a.size and not np.issubdtype(a.dtype, np.integer):
        if not np.all(np.equal(np.mod(a, 1), 0)):
            raise OptionError(f"{what} must be integers, got {a.dtype} values")
    return np.array(a, dtype=np.int64, order="C")        # a copy: it is frozen, the caller's is not


def _as_bary(bary, k: int, m: int, kind: str) -> np.ndarray:
    b = np.asarray(bary, dtype=float)
    if b.ndim == 1 and k == 1 and b.shape[0] == m:
        b = b[None]
    if b.shape != (k, m):
        raise OptionError(f"'{kind}' points need barycentric coordinates of shape ({k}, {m}), got {b.shape}")
    if not np.all(np.isfinite(b)):
        raise OptionError(f"'{kind}' barycentric coordinates must be finite")
    off = np.abs(b.sum(axis=1) - 1.0) > 1e-6
    if off.any():
        raise OptionError(f"'{kind}' barycentric coordinates must sum to 1; rows {_ids(np.where(off)[0])} "
                          f"sum to {b.sum(axis=1)[off][:3]}")
    return np.array(b, order="C")
