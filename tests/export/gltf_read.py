"""An independent little glTF reader for the tests: the JSON, and any accessor as a numpy array
(sparse accessors applied over zeros or over their bufferView), straight from the spec."""
from __future__ import annotations

import base64
import json
import struct
from pathlib import Path

import numpy as np

_DTYPES = {5126: np.float32, 5125: np.uint32, 5123: np.uint16, 5121: np.uint8}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


class Gltf:
    def __init__(self, path):
        data = Path(path).read_bytes()
        if data[:4] == b"glTF":
            magic, version, length = struct.unpack_from("<4sII", data, 0)
            assert version == 2 and length == len(data)
            jlen, jtype = struct.unpack_from("<I4s", data, 12)
            assert jtype == b"JSON"
            self.doc = json.loads(data[20:20 + jlen])
            blen, btype = struct.unpack_from("<I4s", data, 20 + jlen)
            assert btype == b"BIN\0"
            self.bin = data[28 + jlen:28 + jlen + blen]
        else:
            self.doc = json.loads(data)
            uri = self.doc["buffers"][0]["uri"]
            self.bin = base64.b64decode(uri.split(",", 1)[1])
        assert len(self.bin) >= self.doc["buffers"][0]["byteLength"]

    def _view(self, index: int, dtype, count: int, width: int, offset: int = 0) -> np.ndarray:
        bv = self.doc["bufferViews"][index]
        start = bv.get("byteOffset", 0) + offset
        a = np.frombuffer(self.bin, dtype=dtype, count=count * width, offset=start)
        return a.reshape(count, width) if width > 1 else a

    def accessor(self, index: int) -> np.ndarray:
        acc = self.doc["accessors"][index]
        dtype, width, n = _DTYPES[acc["componentType"]], _WIDTH[acc["type"]], acc["count"]
        if "bufferView" in acc:
            out = self._view(acc["bufferView"], dtype, n, width, acc.get("byteOffset", 0)).copy()
        else:
            out = np.zeros((n, width) if width > 1 else n, dtype=dtype)
        sp = acc.get("sparse")
        if sp:
            idx = self._view(sp["indices"]["bufferView"], _DTYPES[sp["indices"]["componentType"]], sp["count"], 1,
                             sp["indices"].get("byteOffset", 0))
            out[idx] = self._view(sp["values"]["bufferView"], dtype, sp["count"], width, sp["values"].get("byteOffset", 0))
        return out

    def mesh_arrays(self, mesh: int = 0):
        """(positions (n, 3), faces (m, 3), targets (k, n, 3)) of a mesh's first primitive."""
        prim = self.doc["meshes"][mesh]["primitives"][0]
        P = self.accessor(prim["attributes"]["POSITION"])
        F = self.accessor(prim["indices"]).astype(np.int64).reshape(-1, 3)
        T = np.array([self.accessor(t["POSITION"]) for t in prim.get("targets", [])]).reshape(-1, len(P), 3)
        return P, F, T


def quat_matrix(q_xyzw) -> np.ndarray:
    """Rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = np.asarray(q_xyzw, float) / np.linalg.norm(q_xyzw)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
