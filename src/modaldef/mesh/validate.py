"""Check a tet mesh at the boundary of the pipeline, repair what is safe, name what is not.

Safe repairs (each with a :class:`ModaldefWarning`): a mesh whose tets are *all* inverted is
re-oriented; nodes no tet uses are dropped.  Everything else (bad shapes, NaN coordinates,
indices out of range, repeated corners, duplicate or zero-volume tets, a mix of inverted and
positive tets) raises :class:`MeshError` naming the first offending nodes or tets.
All checks are vectorized: 200k tets take a few tens of milliseconds.
"""
from __future__ import annotations

import warnings

import numpy as np

from ..errors import MeshError, ModaldefWarning, _ids
from .types import TetMesh

# a tet is degenerate when |V| < ZERO_VOLUME_REL * bbox_diag**3
ZERO_VOLUME_REL = 1e-12


def signed_volumes(nodes: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """(n_tets,) float64 signed volumes det[x1-x0, x2-x0, x3-x0] / 6 (positive = right-handed)."""
    x0 = nodes[tets[:, 0]]
    a, b, c = nodes[tets[:, 1]] - x0, nodes[tets[:, 2]] - x0, nodes[tets[:, 3]] - x0
    return np.einsum("ij,ij->i", np.cross(a, b), c) / 6.0


def _s(n: int, one: str, many: str) -> str:
    return one if n == 1 else many


def validate_tet_mesh(mesh: TetMesh, *, reorient: bool = True) -> tuple[TetMesh, np.ndarray]:
    """Validate a tet mesh; return (clean mesh, node_map).

    The clean mesh has nodes (n_used, 3) float64, tets (n_tets, 4) int64 with positive volumes,
    and tet_regions / tet_materials aligned with its tets (tets are never dropped or reordered).
    node_map: (n_input_nodes,) int64, old node index -> new index, -1 for a dropped node.
    reorient: if every tet is inverted, swap two corners of each (with a warning); if False,
    an all-inverted mesh is an error like a mixed one.
    """
    where = f"mesh '{mesh.source}': " if mesh.source else "mesh: "
    nodes = np.asarray(mesh.nodes)
    tets = np.asarray(mesh.tets)

    # shapes and types
    if nodes.size == 0 or tets.size == 0:
        raise MeshError(f"{where}it is empty ({nodes.shape[0] if nodes.ndim else 0} nodes, "
                        f"{tets.shape[0] if tets.ndim else 0} tets): give a mesh with at least one tet")
    if nodes.ndim != 2 or nodes.shape[1] != 3:
        raise MeshError(f"{where}nodes have shape {nodes.shape}, expected (n_nodes, 3)")
    if tets.ndim != 2 or tets.shape[1] != 4:
        raise MeshError(f"{where}tets have shape {tets.shape}, expected (n_tets, 4) "
                        "(linear tets: 4 corner node indices per row)")
    if not np.issubdtype(nodes.dtype, np.number) or np.iscomplexobj(nodes):
        raise MeshError(f"{where}nodes have type {nodes.dtype}, expected real numbers")
    if not np.issubdtype(tets.dtype, np.integer):
        if not np.issubdtype(tets.dtype, np.floating) or not np.all(np.isfinite(tets)) \
                or not np.all(tets == np.round(tets)):
            raise MeshError(f"{where}tets have type {tets.dtype} with non-integer entries: expected node indices")
    nodes = np.ascontiguousarray(nodes, dtype=np.float64)
    tets = np.ascontiguousarray(tets, dtype=np.int64)
    n_nodes, n_tets = nodes.shape[0], tets.shape[0]

    bad = np.flatnonzero(~np.isfinite(nodes).all(axis=1))
    if bad.size:
        raise MeshError(f"{where}{_s(bad.size, 'node', 'nodes')} {_ids(bad)} "
                        f"{_s(bad.size, 'has', 'have')} NaN or infinite coordinates: fix or remove them")
    bad = np.flatnonzero(((tets < 0) | (tets >= n_nodes)).any(axis=1))
    if bad.size:
        raise MeshError(f"{where}{_s(bad.size, 'tet', 'tets')} {_ids(bad)} "
                        f"{_s(bad.size, 'uses', 'use')} node indices outside 0..{n_nodes - 1} "
                        "(negative, or 1-based numbering?): indices must be 0-based")
    srt = np.sort(tets, axis=1)
    bad = np.flatnonzero((srt[:, 1:] == srt[:, :-1]).any(axis=1))
    if bad.size:
        raise MeshError(f"{where}{_s(bad.size, 'tet', 'tets')} {_ids(bad)} "
                        f"{_s(bad.size, 'repeats', 'repeat')} a node (collapsed tet): remove "
                        f"{_s(bad.size, 'it', 'them')} or re-mesh")
    _, first, inverse = np.unique(srt, axis=0, return_index=True, return_inverse=True)
    if first.size < n_tets:
        dup = np.flatnonzero(first[inverse.reshape(-1)] != np.arange(n_tets))
        raise MeshError(f"{where}{_s(dup.size, 'tet', 'tets')} {_ids(dup)} "
                        f"{_s(dup.size, 'duplicates', 'duplicate')} an earlier tet (same 4 nodes): remove duplicates")

    # volumes, relative to the scale of the used nodes
    used = np.zeros(n_nodes, dtype=bool)
    used[tets.ravel()] = True
    diag = float(np.linalg.norm(np.ptp(nodes[used], axis=0)))
    vol = signed_volumes(nodes, tets)
    bad = np.flatnonzero(np.abs(vol) < ZERO_VOLUME_REL * diag ** 3)
    if bad.size:
        raise MeshError(f"{where}{_s(bad.size, 'tet', 'tets')} {_ids(bad)} "
                        f"{_s(bad.size, 'has', 'have')} zero volume (flat or collapsed): remove "
                        f"{_s(bad.size, 'it', 'them')} or re-mesh")
    neg = vol < 0
    n_neg = int(neg.sum())
    if n_neg == n_tets and reorient:
        warnings.warn(f"{where}all {n_tets} tets were inverted (negative volume); re-oriented them "
                      "by swapping two corners", ModaldefWarning, stacklevel=2)
        tets = tets[:, [0, 2, 1, 3]]
    elif n_neg:
        ids = np.flatnonzero(neg)
        raise MeshError(f"{where}{_s(n_neg, 'tet', 'tets')} {_ids(ids)} {_s(n_neg, 'is', 'are')} inverted "
                        f"(negative volume) while {n_tets - n_neg} {_s(n_tets - n_neg, 'is', 'are')} not: "
                        "fix the mesh orientation")

    # drop nodes no tet uses
    node_map = np.arange(n_nodes, dtype=np.int64)
    if not used.all():
        n_drop = int(n_nodes - used.sum())
        node_map = np.where(used, np.cumsum(used) - 1, -1).astype(np.int64)
        warnings.warn(f"{where}dropped {n_drop} {_s(n_drop, 'node', 'nodes')} that no tet uses",
                      ModaldefWarning, stacklevel=2)
        nodes = nodes[used]
        tets = node_map[tets]

    regions = _per_tet(mesh.tet_regions, n_tets, where, "tet_regions")
    if regions is not None:
        if not np.issubdtype(regions.dtype, np.integer) and not np.all(regions == np.round(regions)):
            raise MeshError(f"{where}tet_regions must be integer tags, got {regions.dtype}")
        regions = regions.astype(np.int64)
    materials = None
    if mesh.tet_materials is not None:
        materials = {}
        for key, arr in mesh.tet_materials.items():
            arr = _per_tet(arr, n_tets, where, f"tet_materials['{key}']").astype(np.float64)
            if not np.isfinite(arr).all():
                bad = np.flatnonzero(~np.isfinite(arr))
                raise MeshError(f"{where}tet_materials['{key}'] is NaN or infinite at tets {_ids(bad)}")
            materials[key] = arr
    clean = TetMesh(np.ascontiguousarray(nodes), np.ascontiguousarray(tets), tet_regions=regions,
                    tet_materials=materials, source=mesh.source)
    return clean, node_map


def _per_tet(arr, n_tets: int, where: str, name: str):
    if arr is None:
        return None
    arr = np.asarray(arr)
    if arr.shape != (n_tets,) or not np.issubdtype(arr.dtype, np.number):
        raise MeshError(f"{where}{name} has shape {arr.shape} and type {arr.dtype}, expected ({n_tets},) numbers, "
                        "one per tet")
    return arr


__all__ = ["validate_tet_mesh", "signed_volumes", "ZERO_VOLUME_REL"]
