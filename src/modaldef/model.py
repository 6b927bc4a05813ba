"""ModalModel: the frozen result of precompute, and its versioned file format.

The file is a plain ``.npz`` (numpy zip of arrays) read with ``allow_pickle=False``: no code runs
on load.  Scalars and records (options, provenance, culling) are stored as a JSON string.

Versions: the header's ``format_version`` is 2 (version 1 plus ``mode_rotations``, the modes'
rotation fields for modal warping).  Version 1 files still load: their rotation fields are
computed from the stored mesh and modes on load (exactly what precompute stores).  Another version
(none, 0, a newer one, a string) is refused with a :class:`ModelFileError` naming the version found, the version read
and the fix: re-run ``modaldef precompute`` on the source mesh (named when the header's provenance
gives it).  One mechanical migration: version 1 files written before models recorded their up axis
(``meta["up"]``) are read as z-up, which is what the modaldef that wrote them assumed, with a
:class:`ModaldefWarning` saying how to record it.
"""
from __future__ import annotations

import json
import os
import warnings
import zipfile
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from .errors import ModaldefWarning, ModelFileError
from .fileio import atomic_savez

FORMAT_NAME = "modaldef-model"
FORMAT_VERSION = 2
READ_VERSIONS = (1, 2)   # version 1: no mode_rotations (computed on load)

# Array fields, in file order, with their expected rank (None: any).
_ARRAYS = {
    "rest_positions": 2, "tets": 2, "tet_young": 1, "tet_poisson": 1, "tet_density": 1,
    "tet_regions": 1, "fixed_nodes": 1, "node_component": 1, "eigenvalues": 1, "modes": 2,
    "residuals": 1, "rigid_modes": 2, "center_of_mass": 1, "inertia": 2, "damping": 1,
    "render_vertices": 2, "render_faces": 2, "render_tet": 1, "render_bary": 2,
}


@dataclass(frozen=True)
class ModalModel:
    """A precomputed modal model (read-only; runtime state lives elsewhere).

    rest_positions (n_nodes, 3) float64; tets (n_tets, 4) int64; tet_young / tet_poisson /
    tet_density (n_tets,) float64 [Pa, -, kg/m^3]; tet_regions (n_tets,) int64 (-1: none);
    fixed_nodes (n_fixed,) int64; node_component (n_nodes,) int64 connected-component label;
    eigenvalues (n_modes,) ascending elastic eigenvalues [(rad/s)^2]; modes (3*n_nodes, n_modes)
    node-major (x0, y0, z0, x1, ...), zero rows at fixed nodes, M-orthonormal with the full M;
    residuals (n_modes,) relative eigen-residuals; rigid_modes (3*n_nodes, n_rigid) M-orthonormal
    rigid motions (6 per free component, none for anchored bodies); mass [kg], volume [m^3],
    center_of_mass (3,), inertia (3, 3) about the centre of mass [kg m^2]; damping (2,) Rayleigh
    (alpha_K, alpha_M); render_vertices (n_render_vertices, 3), render_faces (n_faces, 3),
    render_tet (n_render_vertices,) and render_bary (n_render_vertices, 4): each render vertex
    is sum_a bary[a] * node(tets[render_tet, a]) (also for the displaced shape).
    meta: mass_rule, culling record, options, provenance, timings.
    render_face_uv (n_faces, 3, 2) or None: texture coordinates per face corner (glTF's
    convention: origin at the image's top left), where the input surface had them.
    mode_rotations (3 n_nodes, n_modes): each mode's rotation field (half the curl of its
    displacement, per node; modal warping, runtime/warp.py); computed from the mesh and the modes
    when not given or when its shape no longer matches the modes.
    """

    rest_positions: np.ndarray
    tets: np.ndarray
    tet_young: np.ndarray
    tet_poisson: np.ndarray
    tet_density: np.ndarray
    tet_regions: np.ndarray
    fixed_nodes: np.ndarray
    node_component: np.ndarray
    eigenvalues: np.ndarray
    modes: np.ndarray
    residuals: np.ndarray
    rigid_modes: np.ndarray
    mass: float
    volume: float
    center_of_mass: np.ndarray
    inertia: np.ndarray
    damping: np.ndarray
    render_vertices: np.ndarray
    render_faces: np.ndarray
    render_tet: np.ndarray
    render_bary: np.ndarray
    mass_rule: str = "consistent"
    meta: dict = field(default_factory=dict)
    render_face_uv: np.ndarray | None = None
    mode_rotations: np.ndarray | None = None

    def __post_init__(self):
        rot = self.mode_rotations
        if rot is None or np.shape(rot) != np.shape(self.modes):
            from .runtime.warp import rotation_field

            object.__setattr__(self, "mode_rotations", rotation_field(self.rest_positions, self.tets, self.modes))
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                v.setflags(write=False)

    # ---- sizes -------------------------------------------------------------------------
    @property
    def n_nodes(self) -> int:
        return int(self.rest_positions.shape[0])

    @property
    def n_tets(self) -> int:
        return int(self.tets.shape[0])

    @property
    def n_modes(self) -> int:
        return int(self.eigenvalues.shape[0])

    @property
    def n_rigid_modes(self) -> int:
        return int(self.rigid_modes.shape[1])

    @property
    def n_render_vertices(self) -> int:
        return int(self.render_vertices.shape[0])

    @property
    def up(self) -> np.ndarray:
        """(3,) unit vector of the model's up axis (precompute's `up`; files without one: +z)."""
        axis = self.meta.get("up", "z") if isinstance(self.meta, dict) else "z"
        return np.eye(3)["xyz".index(axis)] if axis in ("x", "y", "z") else np.array([0.0, 0.0, 1.0])

    @property
    def is_free(self) -> bool:
        """True when no node is fixed (the body has rigid modes)."""
        return len(self.fixed_nodes) == 0

    @property
    def frequencies_hz(self) -> np.ndarray:
        """Undamped natural frequencies of the elastic modes, (n_modes,) ascending [Hz]."""
        return np.sqrt(np.maximum(self.eigenvalues, 0.0)) / (2 * np.pi)

    # ---- matrices ----------------------------------------------------------------------
    def stiffness_matrix(self) -> sp.csr_matrix:
        """Full stiffness K (3n, 3n) CSR, fixed DOFs included (rebuilt from the mesh)."""
        from .fem.assemble import assemble_stiffness

        return assemble_stiffness(self.rest_positions, self.tets, self.tet_young, self.tet_poisson)

    def mass_matrix(self) -> sp.csr_matrix:
        """Full mass M (3n, 3n) CSR with the model's mass rule."""
        from .fem.assemble import assemble_mass

        return assemble_mass(self.rest_positions, self.tets, self.tet_density, self.mass_rule)

    def node_masses(self) -> np.ndarray:
        """(n_nodes,) row sums of M: each node's share of a uniform acceleration's force [kg]
        (any mass rule; rebuilt from the mesh: callers keep it)."""
        e_x = np.tile([1.0, 0.0, 0.0], self.n_nodes)
        return np.asarray(self.mass_matrix() @ e_x)[0::3]

    def render_matrix(self) -> sp.csr_matrix:
        """U (3 n_render_vertices, 3 n_nodes): render-vertex displacements from node displacements."""
        nv = self.n_render_vertices
        nodes = self.tets[self.render_tet]  # (nv, 4)
        rows = (3 * np.arange(nv)[:, None, None] + np.arange(3)[None, None, :]).repeat(4, axis=1)
        cols = 3 * nodes[:, :, None] + np.arange(3)[None, None, :]
        vals = np.broadcast_to(self.render_bary[:, :, None], cols.shape)
        return sp.csr_matrix((vals.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * nv, 3 * self.n_nodes))

    def render_basis(self, dtype=np.float32) -> np.ndarray:
        """U W: (3 n_render_vertices, n_modes) modal basis at the render vertices (dense)."""
        return np.asarray(self.render_matrix() @ self.modes, dtype=dtype)

    def render_rotation_basis(self, dtype=np.float32) -> np.ndarray:
        """U Theta: (3 n_render_vertices, n_modes) rotation vectors of the modes at the render vertices."""
        return np.asarray(self.render_matrix() @ self.mode_rotations, dtype=dtype)

    # ---- summary -----------------------------------------------------------------------
    def summary(self) -> dict:
        """JSON-ready description (what `modaldef info --json` prints)."""
        return {
            "format_version": FORMAT_VERSION,
            "n_nodes": self.n_nodes,
            "n_tets": self.n_tets,
            "n_fixed_nodes": int(len(self.fixed_nodes)),
            "n_modes": self.n_modes,
            "n_rigid_modes": self.n_rigid_modes,
            "eigenvalues": [float(v) for v in self.eigenvalues],
            "frequencies_hz": [float(v) for v in self.frequencies_hz],
            "max_residual": float(self.residuals.max()) if self.n_modes else 0.0,
            "mass": float(self.mass),
            "volume": float(self.volume),
            "center_of_mass": [float(v) for v in self.center_of_mass],
            "inertia": [[float(v) for v in row] for row in self.inertia],
            "mass_rule": self.mass_rule,
            "damping": [float(v) for v in self.damping],
            "n_render_vertices": self.n_render_vertices,
            "n_render_faces": int(len(self.render_faces)),
            "culling": self.meta.get("culling", {}),
            "provenance": self.meta.get("provenance", {}),
            "timings_s": self.meta.get("timings_s", {}),
        }

    # ---- file --------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        """Write the model atomically (temp file + rename: a failed write leaves `path` untouched)."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz") if path.suffix == "" else path
        meta = dict(self.meta)
        meta.setdefault("up", "z")          # the axis it is read with (files without one are z-up)
        header = {"format": FORMAT_NAME, "format_version": FORMAT_VERSION, "mass": float(self.mass),
                  "volume": float(self.volume), "mass_rule": self.mass_rule, "meta": meta}
        arrays = {name: np.ascontiguousarray(getattr(self, name)) for name in _ARRAYS}
        if self.render_face_uv is not None:
            arrays["render_face_uv"] = np.ascontiguousarray(self.render_face_uv, np.float64)
        arrays["mode_rotations"] = np.ascontiguousarray(self.mode_rotations, np.float64)
        return atomic_savez(path, {"header": np.array(json.dumps(header)), **arrays})


def load(path: str | os.PathLike) -> ModalModel:
    """Load a model file; refuse corrupt, truncated, wrong-version, pickle-bearing or inconsistent files.

    Besides the format checks, the arrays are checked against each other (shapes, index ranges,
    finiteness, ascending non-negative eigenvalues, and an M-orthonormality spot check of a few
    modes with the mass matrix rebuilt from the stored mesh), so an edited or damaged file is
    refused with the reason instead of being simulated into garbage.
    """
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"model file '{path}' does not exist (create one with `modaldef precompute`)")
    try:
        data = np.load(path, allow_pickle=False)
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        raise ModelFileError(f"'{path}' is not a modaldef model file (not a readable .npz: {exc}); "
                             "re-create it with `modaldef precompute`") from None
    if not isinstance(data, np.lib.npyio.NpzFile):  # a bare .npy array
        raise ModelFileError(f"'{path}' is a single numpy array, not a modaldef model (.npz); "
                             "re-create it with `modaldef precompute`")
    with data:
        try:
            if "header" not in data.files:
                raise ModelFileError(f"'{path}' is an .npz file but not a modaldef model (no header); "
                                     "re-create it with `modaldef precompute`")
            h = data["header"]
            if h.dtype.kind != "U" or h.ndim != 0:
                raise ModelFileError(f"'{path}': the header is not a JSON string; the file is corrupt")
            header = json.loads(str(h))
            if not isinstance(header, dict):
                raise ModelFileError(f"'{path}': the header is not a JSON object; the file is corrupt")
            if header.get("format") != FORMAT_NAME:
                raise ModelFileError(f"'{path}' is not a modaldef model (format {header.get('format')!r})")
            _check_version(path, header)
            missing = [k for k in _ARRAYS if k not in data.files]
            if missing:
                raise ModelFileError(f"'{path}' is missing arrays {missing}: the file is truncated or "
                                     "was not written by modaldef; re-create it")
            arrays = {}
            for k, rank in _ARRAYS.items():
                a = data[k]
                if a.dtype == object:
                    raise ModelFileError(f"'{path}': array '{k}' holds Python objects; refusing to load it")
                if rank is not None and a.ndim != rank:
                    raise ModelFileError(f"'{path}': array '{k}' has {a.ndim} dimensions, expected {rank}; "
                                         "the file is corrupt")
                arrays[k] = a
            if "render_face_uv" in data.files:                    # optional: textured inputs only
                uv = data["render_face_uv"]
                if uv.dtype == object:
                    raise ModelFileError(f"'{path}': array 'render_face_uv' holds Python objects; refusing to load it")
                arrays["render_face_uv"] = uv
            if header.get("format_version") >= 2:
                if "mode_rotations" not in data.files:
                    raise ModelFileError(f"'{path}' is missing array 'mode_rotations' (format version 2 has it): "
                                         "the file is truncated or was not written by modaldef; re-create it")
                rot = data["mode_rotations"]
                if rot.dtype == object:
                    raise ModelFileError(f"'{path}': array 'mode_rotations' holds Python objects; refusing to load it")
                arrays["mode_rotations"] = rot
        except ModelFileError:
            raise
        except MemoryError:
            raise ModelFileError(f"'{path}' declares arrays too large to load (corrupt array headers?); "
                                 "re-create it with `modaldef precompute`") from None
        except ValueError as exc:
            # numpy raises ValueError for object (pickled) arrays when allow_pickle=False, and for
            # damaged array headers
            raise ModelFileError(f"'{path}' has unreadable or pickled arrays, which modaldef never writes; "
                                 f"refusing to load it ({_short(exc)})") from None
        except Exception as exc:  # BadZipFile, zlib / CRC errors, truncated members, JSON errors, ...
            raise ModelFileError(f"'{path}' is corrupt or truncated ({type(exc).__name__}: {_short(exc)}); "
                                 "re-create it with `modaldef precompute`") from None
    arrays, scalars = _check_model(path, arrays, header)
    _migrate(path, scalars["meta"])
    return ModalModel(**arrays, **scalars)


def _source_mesh(header: dict) -> str | None:
    """The source mesh (or built-in shape) the header's provenance names, if any."""
    meta = header.get("meta")
    prov = meta.get("provenance") if isinstance(meta, dict) else None
    src = prov.get("input") if isinstance(prov, dict) else None
    return src if isinstance(src, str) and src else None


def _check_version(path: Path, header: dict) -> None:
    """Refuse any format version but FORMAT_VERSION, naming the one found, the one read and the fix."""
    ver = header.get("format_version")
    if type(ver) is int and ver in READ_VERSIONS:
        return
    src = _source_mesh(header)
    redo = (f"re-run `modaldef precompute {src}` (the source mesh this model was made from, per its "
            f"provenance) with the options it was made with" if src is not None else
            "re-run `modaldef precompute` on the source mesh")
    if "format_version" not in header:
        found = "no format_version in its header"
    elif type(ver) is int and ver > FORMAT_VERSION:
        found = f"model format version {ver}, newer than this modaldef's (written by a later modaldef)"
        redo = f"upgrade modaldef, or {redo}"
    elif type(ver) is int:
        found = f"model format version {ver}, older than any modaldef wrote (the first was {READ_VERSIONS[0]})"
    else:
        found = f"model format version {ver!r}, not an integer"
    raise ModelFileError(f"'{path}' has {found}; this modaldef reads model format versions "
                         f"{', '.join(map(str, READ_VERSIONS))}: {redo}")


def _migrate(path: Path, meta: dict) -> None:
    """Mechanical migrations of version 1 files (in place on the loaded meta), each with a warning."""
    if "up" not in meta:
        meta["up"] = "z"
        warnings.warn(f"'{path}' was written before model files recorded their up axis: read as z-up, as "
                      "the modaldef that wrote it assumed (migrated in memory only).  To record it, re-save "
                      "the model (`modaldef.load(path).save(path)`) or re-run `modaldef precompute` "
                      "with `--up`", ModaldefWarning, stacklevel=3)


def _short(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= 160 else text[:157] + "..."


_FLOATS = ("rest_positions", "tet_young", "tet_poisson", "tet_density", "eigenvalues", "modes", "residuals",
           "rigid_modes", "center_of_mass", "inertia", "damping", "render_vertices", "render_bary")
_INTS = ("tets", "tet_regions", "fixed_nodes", "node_component", "render_faces", "render_tet")
ORTHO_TOL = 1e-6  # |W^T M W - I| allowed on the spot-checked modes (precompute reaches ~1e-12)


def _check_model(path: Path, a: dict, header: dict) -> tuple[dict, dict]:
    """Shapes, dtypes, ranges and finiteness of the loaded arrays; cheap (O(size)) except the
    M-orthonormality spot check on 2 modes (O(n_tets))."""
    from .fem.element import MASS_RULES

    def bad(msg: str) -> ModelFileError:
        return ModelFileError(f"'{path}': {msg}; the file is corrupt or was edited: re-create it with "
                              "`modaldef precompute`")

    for k in _FLOATS:
        if a[k].dtype.kind not in "fiu":
            raise bad(f"array '{k}' has type {a[k].dtype}, expected floating-point numbers")
        a[k] = np.asarray(a[k], dtype=np.float64)
        if not np.all(np.isfinite(a[k])):
            raise bad(f"array '{k}' holds NaN or infinite values")
    for k in _INTS:
        if a[k].dtype.kind not in "iu":
            raise bad(f"array '{k}' has type {a[k].dtype}, expected integers")
        if a[k].dtype.kind == "u" and a[k].size and a[k].max() > np.iinfo(np.int64).max:
            raise bad(f"array '{k}' holds indices beyond the int64 range")
        a[k] = np.asarray(a[k], dtype=np.int64)

    n, m = a["rest_positions"].shape[0], a["tets"].shape[0]
    k = a["eigenvalues"].shape[0]
    nv = a["render_vertices"].shape[0]
    shapes = {"rest_positions": (n, 3), "tets": (m, 4), "tet_young": (m,), "tet_poisson": (m,),
              "tet_density": (m,), "tet_regions": (m,), "node_component": (n,), "residuals": (k,),
              "center_of_mass": (3,), "inertia": (3, 3), "damping": (2,), "render_vertices": (nv, 3),
              "render_tet": (nv,), "render_bary": (nv, 4)}
    if a["modes"].shape != (3 * n, k):
        raise bad(f"modes have shape {a['modes'].shape}, expected (3*{n}, {k}) (3 per node, one column per "
                  "eigenvalue)")
    if a["rigid_modes"].shape[0] != 3 * n:
        raise bad(f"rigid_modes have shape {a['rigid_modes'].shape}, expected (3*{n}, n_rigid)")
    if a["render_faces"].shape[1:] != (3,):
        raise bad(f"render_faces have shape {a['render_faces'].shape}, expected (n_faces, 3)")
    if "render_face_uv" in a:
        uv = a["render_face_uv"]
        if uv.shape != (len(a["render_faces"]), 3, 2) or uv.dtype.kind not in "fiu":
            raise bad(f"render_face_uv has shape {uv.shape} ({uv.dtype}), expected ({len(a['render_faces'])}, 3, 2) "
                      "numbers")
        a["render_face_uv"] = np.asarray(uv, np.float64)
        if not np.all(np.isfinite(a["render_face_uv"])):
            raise bad("render_face_uv has NaN or infinite texture coordinates")
    if "mode_rotations" in a:
        rot = a["mode_rotations"]
        if rot.shape != (3 * n, k) or rot.dtype.kind not in "fiu":
            raise bad(f"mode_rotations have shape {rot.shape} ({rot.dtype}), expected (3*{n}, {k}) numbers")
        a["mode_rotations"] = np.asarray(rot, np.float64)
        if not np.all(np.isfinite(a["mode_rotations"])):
            raise bad("mode_rotations hold NaN or infinite values")
    for name, shape in shapes.items():
        if a[name].shape != shape:
            raise bad(f"array '{name}' has shape {a[name].shape}, expected {shape}")
    if n == 0 or m == 0:
        raise bad(f"the model has {n} nodes and {m} tets")
    for name, arr, hi, what in (("tets", a["tets"], n, "nodes"), ("fixed_nodes", a["fixed_nodes"], n, "nodes"),
                                ("render_faces", a["render_faces"], nv, "render vertices"),
                                ("render_tet", a["render_tet"], m, "tets")):
        if arr.size and (arr.min() < 0 or arr.max() >= hi):
            raise bad(f"'{name}' holds indices outside 0..{hi - 1} (the model has {hi} {what})")
    if (a["tet_density"] <= 0).any() or (a["tet_young"] <= 0).any():
        raise bad("some tets have a density or Young's modulus <= 0")
    ev = a["eigenvalues"]
    if k and ev[0] < -1e-9 * max(1.0, float(np.abs(ev).max())):
        raise bad(f"eigenvalue {float(ev[0]):.6g} is negative (elastic eigenvalues are (rad/s)^2 >= 0)")
    if k > 1 and np.any(np.diff(ev) < 0):
        i = int(np.flatnonzero(np.diff(ev) < 0)[0])
        raise bad(f"eigenvalues are not ascending (eigenvalue {i + 1} = {float(ev[i + 1]):.6g} < eigenvalue {i} = "
                  f"{float(ev[i]):.6g})")
    if (a["damping"] < 0).any():
        raise bad(f"damping {list(a['damping'])} is negative")

    try:
        scalars = {"mass": float(header["mass"]), "volume": float(header["volume"]),
                   "mass_rule": header["mass_rule"], "meta": header.get("meta", {})}
    except (KeyError, TypeError, ValueError) as exc:
        raise bad(f"the header lacks a numeric mass or volume, or a mass rule ({type(exc).__name__}: {_short(exc)})")
    if not (np.isfinite(scalars["mass"]) and scalars["mass"] > 0 and np.isfinite(scalars["volume"])
            and scalars["volume"] > 0):
        raise bad(f"mass {scalars['mass']} and volume {scalars['volume']} must be finite and > 0")
    if scalars["mass_rule"] not in MASS_RULES:
        raise bad(f"mass rule {scalars['mass_rule']!r} is not one of {', '.join(MASS_RULES)}")
    if not isinstance(scalars["meta"], dict):
        raise bad("the header's meta is not a JSON object")
    if scalars["meta"].get("up", "z") not in ("x", "y", "z"):
        raise bad(f"the up axis {scalars['meta']['up']!r} is not one of x, y, z")
    fixed = a["fixed_nodes"]
    if k and fixed.size:
        rows = (3 * fixed[:, None] + np.arange(3)).ravel()
        moved = np.abs(a["modes"][rows]).max()
        if moved > 1e-9 * max(float(np.abs(a["modes"]).max()), 1e-300):
            i = int(fixed[np.argmax(np.abs(a["modes"][rows]).reshape(len(fixed), -1).max(axis=1))])
            raise bad(f"the modes move fixed node {i} (|W| = {moved:.3g} there; fixed nodes' rows are zero)")
    if nv:
        off = np.abs(a["render_bary"].sum(axis=1) - 1.0)
        if off.max() > 1e-6:
            i = int(np.argmax(off))
            raise bad(f"render vertex {i}'s barycentric weights sum to {float(a['render_bary'][i].sum()):.6g}, "
                      "not 1")

    # M-orthonormality spot check on the first and last modes: W^T M W = I, with M rebuilt from the
    # stored mesh without assembling it (see _ortho_error)
    if k:
        with np.errstate(all="ignore"):  # absurd values overflow to inf / NaN, which the test below refuses
            err, cols = _ortho_error(a, n, k, scalars["mass_rule"])
        if not err <= ORTHO_TOL:
            raise bad(f"modes {cols} are not mass-orthonormal (|W^T M W - I| = {err:.3g}, allowed {ORTHO_TOL:g})")
    return a, scalars


def _ortho_error(a: dict, n: int, k: int, mass_rule: str) -> tuple[float, list[int]]:
    """max |W^T M W - I| over the first and last modes (M rebuilt from the mesh, not assembled).

    Every mass rule's element weights are w = alpha I + beta 1 1^T, so
    u^T M v = alpha sum_i m_i u_i.v_i + beta sum_e rho_e V_e S_e(u).S_e(v), with m_i the sum of rho V
    over the tets at node i and S_e(u) the sum of u over the tet's corners.
    """
    from .fem.element import element_mass_weights

    cols = sorted({0, k - 1})
    c = len(cols)
    tT = np.ascontiguousarray(a["tets"].T, dtype=np.int32 if n < 2**31 else np.int64)  # (4, m): fast gathers
    XT = np.ascontiguousarray(a["rest_positions"].T)                       # (3, n)
    x0 = np.take(XT, tT[0], axis=1)
    (ax, ay, az), (bx, by, bz), (cx, cy, cz) = (np.take(XT, tT[i], axis=1) - x0 for i in (1, 2, 3))
    vol = np.abs(ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx))
    rv = a["tet_density"] * vol / 6.0
    w = element_mass_weights(mass_rule)
    alpha, beta = float(w[0, 0] - w[0, 1]), float(w[0, 1])
    WT = np.ascontiguousarray(a["modes"][:, cols].reshape(n, 3 * c).T)  # (3c, n): dof d, mode p, node
    G = np.zeros((c, c))
    if alpha:
        mi = np.bincount(tT.ravel(), weights=np.tile(rv, 4), minlength=n)
        Wr = WT.reshape(3, c, n)
        G += alpha * np.einsum("dpn,dqn->pq", Wr * mi, Wr)
    if beta:
        S = sum(np.take(WT, tT[i], axis=1) for i in range(4)).reshape(3, c, -1)
        G += beta * np.einsum("dpt,dqt->pq", S * rv, S)
    return float(np.abs(G - np.eye(c)).max()), cols
