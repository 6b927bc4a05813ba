"""Geometry for drawing: tet edges, vertex normals, a colour map and a small GLB writer.

Arrays in, arrays (or bytes) out.  The GLB carries per-vertex colours, which viser's plain
mesh cannot, so "colour by displacement" draws a GLB instead of the plain mesh.
"""
from __future__ import annotations

import json
import struct

import numpy as np

# A perceptually ordered blue -> cyan -> yellow -> red ramp (8 stops), sampled linearly.
_RAMP = np.array([[49, 54, 149], [69, 117, 180], [116, 173, 209], [171, 217, 233],
                  [254, 224, 144], [253, 174, 97], [244, 109, 67], [215, 48, 39]], np.float32)


def tet_edges(tets: np.ndarray) -> np.ndarray:
    """(n_edges, 2) int64 unique edges of a tet mesh (tets (n_tets, 4))."""
    pairs = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])
    e = np.asarray(tets, np.int64)[:, pairs].reshape(-1, 2)
    e.sort(axis=1)
    return np.unique(e, axis=0)


def colormap(values: np.ndarray, vmax: float) -> np.ndarray:
    """(n, 3) uint8 colours of `values` (n,) on [0, vmax] (clipped)."""
    x = np.clip(np.asarray(values, np.float32) / max(float(vmax), 1e-30), 0.0, 1.0) * (len(_RAMP) - 1)
    i = np.minimum(x.astype(np.int64), len(_RAMP) - 2)
    f = (x - i)[:, None]
    return ((1 - f) * _RAMP[i] + f * _RAMP[i + 1]).astype(np.uint8)


def vertex_normals(vert_pos: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(n_verts, 3) float32 area-weighted unit vertex normals."""
    v = np.asarray(vert_pos, np.float32)
    tri = v[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n = np.zeros_like(v)
    for a in range(3):
        np.add.at(n, faces[:, a], fn)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(norm > 0, norm, 1.0)


def coloured_mesh_glb(vert_pos: np.ndarray, faces: np.ndarray, colors: np.ndarray) -> bytes:
    """A binary glTF (GLB) of one triangle mesh with per-vertex colours.

    vert_pos (n_verts, 3) float; faces (n_faces, 3) int; colors (n_verts, 3) uint8.
    """
    pos = np.ascontiguousarray(vert_pos, np.float32)
    nrm = vertex_normals(pos, faces)
    col = np.ascontiguousarray(np.concatenate([colors, np.full((len(pos), 1), 255, np.uint8)], 1), np.uint8)
    idx = np.ascontiguousarray(faces, np.uint32).ravel()
    blobs = [pos.tobytes(), nrm.tobytes(), col.tobytes(), idx.tobytes()]
    views, offset = [], 0
    for b, target in zip(blobs, [34962, 34962, 34962, 34963]):
        views.append({"buffer": 0, "byteOffset": offset, "byteLength": len(b), "target": target})
        offset += len(b) + (-len(b)) % 4
    n = len(pos)
    gltf = {
        "asset": {"version": "2.0", "generator": "modaldef"},
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1, "COLOR_0": 2},
                                    "indices": 3, "material": 0}]}],
        "materials": [{"pbrMetallicRoughness": {"baseColorFactor": [1, 1, 1, 1], "metallicFactor": 0.0,
                                                "roughnessFactor": 0.7}, "doubleSided": True}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": n, "type": "VEC3",
             "min": pos.min(0).tolist(), "max": pos.max(0).tolist()},
            {"bufferView": 1, "componentType": 5126, "count": n, "type": "VEC3"},
            {"bufferView": 2, "componentType": 5121, "normalized": True, "count": n, "type": "VEC4"},
            {"bufferView": 3, "componentType": 5125, "count": len(idx), "type": "SCALAR"},
        ],
        "bufferViews": views,
        "buffers": [{"byteLength": offset}],
    }
    js = json.dumps(gltf, separators=(",", ":")).encode()
    js += b" " * ((-len(js)) % 4)
    binary = b"".join(b + b"\0" * ((-len(b)) % 4) for b in blobs)
    total = 12 + 8 + len(js) + 8 + len(binary)
    return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(js), b"JSON") + js
            + struct.pack("<I4s", len(binary), b"BIN\0") + binary)
