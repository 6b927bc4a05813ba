"""glTF 2.0 export: a model's render surface with one morph target per elastic mode, and a
simulated scene as one animated file.

Model (``write_model_gltf``): one mesh (POSITION, NORMAL, TEXCOORD_0 where the model has texture
coordinates, triangle indices) whose morph target k
holds the render-vertex displacement of a unit modal coordinate of mode k [m] (float32), i.e. the
rows of ``model.render_basis()``.  ``mesh.extras.targetNames`` names them ``mode_01``...;
``mesh.extras.modaldef`` carries what a player needs to run the exact oscillators (eigenvalues,
Rayleigh damping, mass, free or anchored).  A target whose displacement is zero on enough vertices
(the fixed part of an anchored body) is stored as a sparse accessor when that is smaller.

Scene (``write_scene_gltf``): a node per body (its rigid frame as translation / rotation animation
channels, its modal coordinates as the ``weights`` channel, keyed at the recorded frames), anchored
bodies with weights only, grounds as static quads.  A body's vertices at frame i are
``T_i R_i (base + sum_k w_ik target_k)`` with its node's transform: the ``vertices_<b>`` of the
``.npz`` output to float32 round-off.

modaldef works in Z-up metres; glTF is Y-up.  Every mesh node hangs under one root node whose
rotation (-90 degrees about x) turns Z-up into Y-up, so a node's own transform is in modaldef's
world frame.  Files are written atomically: a failed export leaves an existing output untouched.
"""
from __future__ import annotations

import base64
import json
import os
import struct
from pathlib import Path

import numpy as np

from ..errors import OptionError
from ..fileio import atomic_write_bytes
from ..runtime.scene import frame_rate

FLOAT, UINT, USHORT = 5126, 5125, 5123
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
# -90 degrees about x, (x, y, z, w): (x, y, z)_modaldef -> (x, z, -y)_glTF, so +z (up) becomes +y.
Z_UP_TO_Y_UP = [-float(np.sqrt(0.5)), 0.0, 0.0, float(np.sqrt(0.5))]
SPARSE_CHOICES = ("auto", "always", "never")
GLTF_EXTENSIONS = (".glb", ".gltf")


def _f32_list(a) -> list[float]:
    """float32 values as JSON numbers that read back to the same float32."""
    return [float(v) for v in np.asarray(a, dtype=np.float32).ravel()]


class GltfBuilder:
    """Accumulates a glTF document and its one binary buffer (4-byte aligned views)."""

    def __init__(self, generator: str = "modaldef"):
        from .. import __version__

        self.doc: dict = {"asset": {"version": "2.0", "generator": f"{generator} {__version__}"},
                          "scene": 0, "scenes": [{"nodes": []}], "nodes": [], "meshes": [],
                          "accessors": [], "bufferViews": [], "buffers": [], "materials": []}
        self._chunks: list[bytes] = []
        self._size = 0

    # ---- buffer ------------------------------------------------------------------------
    def view(self, data: bytes, target: int | None = None) -> int:
        """Append bytes as a bufferView (aligned to 4 bytes); returns its index."""
        pad = (-self._size) % 4
        if pad:
            self._chunks.append(b"\0" * pad)
            self._size += pad
        bv = {"buffer": 0, "byteOffset": self._size, "byteLength": len(data)}
        if target is not None:
            bv["target"] = target
        self._chunks.append(data)
        self._size += len(data)
        self.doc["bufferViews"].append(bv)
        return len(self.doc["bufferViews"]) - 1

    def accessor(self, array: np.ndarray, kind: str, target: int | None = None, minmax: bool = False) -> int:
        """A dense accessor of array (count, n) or (count,) (float32, uint16 or uint32)."""
        a = np.ascontiguousarray(array)
        ctype = {np.dtype(np.float32): FLOAT, np.dtype(np.uint32): UINT, np.dtype(np.uint16): USHORT}[a.dtype]
        acc = {"bufferView": self.view(a.tobytes(), target), "componentType": ctype,
               "count": int(a.shape[0]), "type": kind}
        if minmax:
            self._minmax(acc, a.reshape(a.shape[0], -1))
        self.doc["accessors"].append(acc)
        return len(self.doc["accessors"]) - 1

    @staticmethod
    def _minmax(acc: dict, a2: np.ndarray) -> None:
        acc["min"] = _f32_list(a2.min(axis=0))
        acc["max"] = _f32_list(a2.max(axis=0))

    def target_accessor(self, delta: np.ndarray, sparse: str = "auto") -> tuple[int, bool]:
        """A morph-target POSITION accessor for displacements delta (n, 3) float32; sparse (only
        the vertices that move, over zeros) when `sparse` is 'always', or 'auto' and that is
        smaller.  Returns (accessor index, stored sparse)."""
        d = np.ascontiguousarray(delta, dtype=np.float32)
        n = d.shape[0]
        moving = np.flatnonzero(np.any(d != 0.0, axis=1))
        small = n <= 65535
        sparse_bytes = len(moving) * ((2 if small else 4) + 12)
        use = sparse == "always" or (sparse == "auto" and sparse_bytes < 12 * n)
        if not use:
            return self.accessor(d, "VEC3", ARRAY_BUFFER, minmax=True), False
        if len(moving) == 0:           # sparse.count must be >= 1: one explicit zero
            moving = np.array([0])
        idx = moving.astype(np.uint16 if small else np.uint32)
        acc = {"componentType": FLOAT, "count": int(n), "type": "VEC3",
               "sparse": {"count": int(len(moving)),
                          "indices": {"bufferView": self.view(idx.tobytes()),
                                      "componentType": USHORT if small else UINT},
                          "values": {"bufferView": self.view(np.ascontiguousarray(d[moving]).tobytes())}}}
        self._minmax(acc, d)           # over every vertex, the zeros included
        self.doc["accessors"].append(acc)
        return len(self.doc["accessors"]) - 1, True

    # ---- objects -----------------------------------------------------------------------
    def material(self, color, name: str) -> int:
        self.doc["materials"].append({"name": name, "pbrMetallicRoughness": {
            "baseColorFactor": [float(c) for c in color] + [1.0], "metallicFactor": 0.0, "roughnessFactor": 0.6}})
        return len(self.doc["materials"]) - 1

    def mesh(self, positions: np.ndarray, faces: np.ndarray, material: int, targets=(), sparse: str = "auto",
             name: str = "", extras: dict | None = None, weights: bool = True,
             face_uv: np.ndarray | None = None) -> tuple[int, int]:
        """A triangle mesh: positions (n, 3), faces (m, 3) int, targets (k, n, 3) displacements;
        weights: store default (zero) weights on the mesh (leave them out where every node that uses
        it has its own); face_uv (m, 3, 2): texture coordinates per face corner (TEXCOORD_0: glTF
        keeps them per vertex, so vertices are split where the corners that share them differ, at
        the texture's seams; extras["modaldef"]["render_vertex"] then gives each glTF vertex's
        render vertex).  Returns (mesh index, number of targets stored sparse)."""
        P = np.asarray(positions, dtype=np.float32)
        F = np.asarray(faces, dtype=np.int64)
        N = vertex_normals(P, F)                     # of the unsplit surface: no creases at the seams
        uv = None
        if face_uv is not None:
            src, uv, F = split_at_seams(F, np.asarray(face_uv, np.float64))
            P, N = P[src], N[src]
            targets = [np.asarray(d)[src] for d in targets] if len(targets) else targets
            if extras is not None and isinstance(extras.get("modaldef"), dict):
                extras["modaldef"]["render_vertex"] = src.tolist()
        attrs = {"POSITION": self.accessor(P, "VEC3", ARRAY_BUFFER, minmax=True),
                 "NORMAL": self.accessor(N, "VEC3", ARRAY_BUFFER)}
        if uv is not None:
            attrs["TEXCOORD_0"] = self.accessor(uv.astype(np.float32), "VEC2", ARRAY_BUFFER)
        # uint16 indices while no index reaches 65535 (the primitive-restart value)
        itype = np.uint16 if len(P) <= 65535 else np.uint32
        prim = {"attributes": attrs, "indices": self.accessor(F.reshape(-1).astype(itype), "SCALAR",
                                                               ELEMENT_ARRAY_BUFFER, minmax=True),
                "material": material, "mode": 4}
        n_sparse = 0
        if len(targets):
            prim["targets"] = []
            for d in targets:
                acc, was_sparse = self.target_accessor(d, sparse)
                prim["targets"].append({"POSITION": acc})
                n_sparse += was_sparse
        mesh = {"name": name, "primitives": [prim]}
        if len(targets) and weights:
            mesh["weights"] = [0.0] * len(targets)
        if extras:
            mesh["extras"] = extras
        self.doc["meshes"].append(mesh)
        return len(self.doc["meshes"]) - 1, n_sparse

    def node(self, **fields) -> int:
        self.doc["nodes"].append({k: v for k, v in fields.items() if v is not None})
        return len(self.doc["nodes"]) - 1

    def root(self, children: list[int], name: str = "modaldef (Z up)") -> int:
        """The scene's one root node: Z-up -> Y-up over `children`."""
        r = self.node(name=name, rotation=Z_UP_TO_Y_UP, children=children)
        self.doc["scenes"][0]["nodes"].append(r)
        return r

    # ---- output ------------------------------------------------------------------------
    def _finish(self) -> dict:
        doc = {k: v for k, v in self.doc.items() if v != []}
        doc["buffers"] = [{"byteLength": self._size}]
        return doc

    def glb(self) -> bytes:
        """The binary container: 12-byte header, JSON chunk (space padded), BIN chunk (zero padded)."""
        doc = self._finish()
        js = json.dumps(doc, separators=(",", ":")).encode()
        js += b" " * ((-len(js)) % 4)
        binary = b"".join(self._chunks)
        binary += b"\0" * ((-len(binary)) % 4)
        total = 12 + 8 + len(js) + 8 + len(binary)
        return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(js), b"JSON") + js
                + struct.pack("<I4s", len(binary), b"BIN\0") + binary)

    def gltf(self) -> bytes:
        """Text glTF with the buffer embedded as a base64 data URI (one self-contained file)."""
        doc = self._finish()
        doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + \
            base64.b64encode(b"".join(self._chunks)).decode()
        return json.dumps(doc, separators=(",", ":")).encode()

    def write(self, path: str | os.PathLike) -> Path:
        """Write .glb or .gltf (by the suffix) atomically."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in GLTF_EXTENSIONS:
            raise OptionError(f"a glTF file must end in .glb or .gltf, got '{path}'")
        return atomic_write_bytes(path, self.glb() if suffix == ".glb" else self.gltf())


def split_at_seams(F: np.ndarray, face_uv: np.ndarray):
    """Per-vertex texture coordinates from per-corner ones: F (m, 3) faces, face_uv (m, 3, 2).
    Returns (src (n',) the original vertex of each new vertex, uv (n', 2), faces (m, 3) into the
    new vertices).  A vertex whose corners all carry the same coordinates stays one vertex (the
    new vertices keep the order of their first corner)."""
    keys = np.concatenate([F.reshape(-1, 1).astype(np.float64), face_uv.reshape(-1, 2)], axis=1)
    uniq, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    src = F.reshape(-1)[first[order]]
    return src, uniq[order, 1:], rank[inverse.reshape(-1)].reshape(F.shape)


def vertex_normals(P: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(n, 3) float32 unit area-weighted vertex normals of triangles F (m, 3) over P (n, 3); +z for
    a vertex on no (or only degenerate) triangles (glTF requires unit normals)."""
    P64 = np.asarray(P, dtype=np.float64)
    fn = np.cross(P64[F[:, 1]] - P64[F[:, 0]], P64[F[:, 2]] - P64[F[:, 0]])
    N = np.zeros_like(P64)
    for c in range(3):
        np.add.at(N, F[:, c], fn)
    length = np.linalg.norm(N, axis=1)
    ok = length > 0
    N[ok] /= length[ok, None]
    N[~ok] = (0.0, 0.0, 1.0)
    return N.astype(np.float32)


def check_n_modes(model, n_modes) -> int:
    """The number of modes to export: all by default, else 1..model.n_modes."""
    if n_modes is None:
        return model.n_modes
    if isinstance(n_modes, bool) or not isinstance(n_modes, (int, np.integer)) or not 1 <= n_modes <= model.n_modes:
        raise OptionError(f"--modes must be an integer from 1 to {model.n_modes} (the model's elastic modes), "
                          f"got {n_modes!r}")
    return int(n_modes)


def model_targets(model, n_modes: int) -> np.ndarray:
    """(n_modes, n_render_vertices, 3) float32: displacement of every render vertex per unit
    modal coordinate of each of the first n_modes modes (the columns of render_basis)."""
    U = model.render_matrix()
    W = np.asarray(model.modes[:, :n_modes])
    return np.ascontiguousarray((U @ W).T.reshape(n_modes, -1, 3), dtype=np.float32)


def modal_extras(model, n_modes: int, damping=None) -> dict:
    """What a player needs to run the exact oscillators of the first n_modes modes."""
    from ..runtime.oscillators import rayleigh_gamma

    lam = np.asarray(model.eigenvalues[:n_modes], float)
    damp = [float(v) for v in (model.damping if damping is None else damping)]
    return {"eigenvalues": [float(v) for v in lam], "damping": damp,
            "gamma": [float(v) for v in rayleigh_gamma(lam, damp)],
            "frequencies_hz": [float(v) for v in model.frequencies_hz[:n_modes]],
            "mass": float(model.mass), "center_of_mass": [float(v) for v in model.center_of_mass],
            "free": bool(model.is_free), "anchored": not model.is_free,
            "n_modes_in_model": int(model.n_modes), "units": "m", "up_axis": "Z",
            "equation": "z'' + gamma z' + eigenvalue z = g; weights are the modal coordinates z; an "
                        "impulse J [N s] at vertex v changes z' by (target_k[v] . J)"}


def target_names(n: int) -> list[str]:
    width = max(2, len(str(n)))
    return [f"mode_{k + 1:0{width}d}" for k in range(n)]


def model_gltf(model, n_modes: int | None = None, sparse: str = "auto", color=(0.85, 0.42, 0.30)) -> GltfBuilder:
    """A glTF document of the model's render surface with a morph target per mode (first n_modes)."""
    if sparse not in SPARSE_CHOICES:
        raise OptionError(f"sparse must be one of {', '.join(SPARSE_CHOICES)}, got {sparse!r}")
    k = check_n_modes(model, n_modes)
    g = GltfBuilder()
    names = target_names(k)
    extras = {"targetNames": names, "modaldef": modal_extras(model, k)}
    mesh, n_sparse = g.mesh(model.render_vertices, model.render_faces, g.material(color, "body"),
                            model_targets(model, k) if k else (), sparse, name="modal body", extras=extras,
                            face_uv=model.render_face_uv)
    extras["modaldef"]["sparse_targets"] = n_sparse
    g.root([g.node(name="body", mesh=mesh)])
    return g


def write_model_gltf(path, model, n_modes: int | None = None, sparse: str = "auto") -> Path:
    """Write the model as .glb / .gltf (see the module docstring); returns the path."""
    return model_gltf(model, n_modes, sparse).write(path)


# ---- scenes ---------------------------------------------------------------------------------
PALETTE = [(0.85, 0.42, 0.30), (0.30, 0.55, 0.85), (0.45, 0.75, 0.40), (0.90, 0.75, 0.30),
           (0.65, 0.45, 0.80), (0.35, 0.75, 0.75)]


def _xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    """(n, 4) quaternions (w, x, y, z) -> (x, y, z, w), unit, sign-continuous (q and -q are the same
    rotation; interpolating between neighbours of opposite sign would take the long way)."""
    q = np.asarray(q_wxyz, float)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    for i in range(1, len(q)):
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    return q[:, [1, 2, 3, 0]]


def scene_gltf(scene, rec: dict, sparse: str = "auto") -> GltfBuilder:
    """A glTF document of a recorded scene: `scene` a Scene (its bodies' models), `rec` the arrays
    of ``scene.run()`` (time (F,), body_positions (F, B, 3), body_orientations (F, B, 4),
    modal_coordinates_<b> (F, k_b))."""
    g = GltfBuilder()
    times = np.asarray(rec["time"], dtype=np.float32)
    if len(times) > 1 and not np.all(np.diff(times) > 0):
        raise OptionError("the recorded frame times are not increasing in float32 (fps too high for the duration?)")
    spec = getattr(scene, "spec", None) or {}
    bodies = scene.bodies.bodies
    meshes: dict = {}
    children, samplers, channels = [], [], []
    t_acc = None
    body_extras = []
    for b, body in enumerate(bodies):
        k = body.n_modes
        bspec = spec["body"][b] if spec.get("body") else {}
        damping = bspec.get("damping") or body.model.damping      # the scene's override, else the model's
        key = (id(body.model), k, tuple(body.com), tuple(float(v) for v in damping))
        if key not in meshes:
            color = bspec.get("color") or PALETTE[b % len(PALETTE)]
            targets = np.ascontiguousarray(np.moveaxis(body.render_basis, 2, 0), dtype=np.float32) if k else ()
            extras = {"targetNames": target_names(k), "modaldef": modal_extras(body.model, k, damping=damping)}
            extras["modaldef"]["gamma"] = [float(v) for v in body.gamma]   # what the scene ran
            meshes[key], _ = g.mesh(body.render_rest, body.faces, g.material(color, body.name or f"body {b}"),
                                    targets, sparse, name=body.name or f"body {b}", extras=extras,
                                    weights=False,   # each body's node has its own
                                    face_uv=getattr(body.model, "render_face_uv", None))
        pos = np.asarray(rec["body_positions"][:, b], float)
        quat = _xyzw(rec["body_orientations"][:, b])
        z = np.asarray(rec[f"modal_coordinates_{b}"], float).reshape(len(times), k)
        node = g.node(name=body.name or f"body_{b}", mesh=meshes[key], translation=_f32_list(pos[0]),
                      rotation=_f32_list(quat[0]), weights=_f32_list(z[0]) if k else None)
        children.append(node)
        anim_frame = not body.anchored
        if (anim_frame or k) and t_acc is None:
            t_acc = g.accessor(times, "SCALAR", minmax=True)
        if anim_frame:
            for path, values, kind in (("translation", pos, "VEC3"), ("rotation", quat, "VEC4")):
                samplers.append({"input": t_acc, "output": g.accessor(values.astype(np.float32), kind),
                                 "interpolation": "LINEAR"})
                channels.append({"sampler": len(samplers) - 1, "target": {"node": node, "path": path}})
        if k:
            samplers.append({"input": t_acc, "output": g.accessor(z.astype(np.float32).reshape(-1), "SCALAR"),
                             "interpolation": "LINEAR"})
            channels.append({"sampler": len(samplers) - 1, "target": {"node": node, "path": "weights"}})
        body_extras.append({"name": body.name, "node": node, "anchored": bool(body.anchored), "n_modes": k,
                            "mass": float(body.mass)})
    children += _grounds(g, rec)
    root = g.root(children)
    g.doc["nodes"][root]["extras"] = {"modaldef": {"frames": int(len(times)), "bodies": body_extras,
                                                   "fps": frame_rate(rec["time"]),
                                                   "dt": float(scene.dt), "units": "m", "up_axis": "Z"}}
    if channels:
        g.doc["animations"] = [{"name": "simulation", "samplers": samplers, "channels": channels}]
    return g


def _grounds(g: GltfBuilder, rec: dict) -> list[int]:
    """A static square per ground plane, centred under the bodies' motion, 4x their extent."""
    points = np.asarray(rec.get("ground_points", np.zeros((0, 3))), float).reshape(-1, 3)
    normals = np.asarray(rec.get("ground_normals", np.zeros((0, 3))), float).reshape(-1, 3)
    if not len(points):
        return []
    n_bodies = len(rec["body_masses"])
    V = np.concatenate([np.asarray(rec[f"vertices_{b}"]).reshape(-1, 3) for b in range(n_bodies)])
    lo, hi = V.min(axis=0), V.max(axis=0)
    centre, half = 0.5 * (lo + hi), 2.0 * max(float(np.linalg.norm(hi - lo)), 1e-3)
    mat = g.material((0.82, 0.82, 0.78), "ground")
    nodes = []
    for i, (p, nrm) in enumerate(zip(points, normals)):
        nrm = nrm / np.linalg.norm(nrm)
        a = np.cross(nrm, [1.0, 0, 0]) if abs(nrm[0]) < 0.9 else np.cross(nrm, [0, 1.0, 0])
        a /= np.linalg.norm(a)
        b = np.cross(nrm, a)                      # (a, b, nrm) right-handed: CCW seen from +nrm
        foot = centre - np.dot(centre - p, nrm) * nrm
        quad = np.array([foot + half * (sa * a + sb * b) for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
        mesh, _ = g.mesh(quad, np.array([[0, 1, 2], [0, 2, 3]]), mat, name=f"ground {i}")
        nodes.append(g.node(name=f"ground_{i}", mesh=mesh))
    return nodes


def check_scene_gltf(scene) -> None:
    """Refuse a scene with modal warping (its morph targets would draw the linear map, not what was
    simulated): glTF morph targets are linear in the weights."""
    warped = [b for b in range(scene.n_bodies) if scene.warp(b)]
    if warped:
        from ..errors import OptionError

        raise OptionError(f"body {warped[0]} has modal warping (warp = true): glTF morph targets are linear in the "
                          "modal coordinates and cannot show it; write .npz, .mp4 or .usd instead")


def write_scene_gltf(path, scene, rec: dict, sparse: str = "auto") -> Path:
    """Write a recorded scene as .glb / .gltf; returns the path.  Scenes with warped bodies are
    refused (:func:`check_scene_gltf`)."""
    check_scene_gltf(scene)
    return scene_gltf(scene, rec, sparse).write(path)
