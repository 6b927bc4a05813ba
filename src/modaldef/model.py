"""ModalModel: the frozen result of precompute, and its versioned file format.

The file is a plain ``.npz`` (numpy zip of arrays) read with ``allow_pickle=False``: no code runs
on load.  Scalars and records (options, provenance, culling) are stored as a JSON string.
"""
from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from .errors import ModelFileError
from .fileio import atomic_savez

FORMAT_NAME = "modaldef-model"
FORMAT_VERSION = 1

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

    def __post_init__(self):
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
        header = {"format": FORMAT_NAME, "format_version": FORMAT_VERSION, "mass": float(self.mass),
                  "volume": float(self.volume), "mass_rule": self.mass_rule, "meta": self.meta}
        arrays = {name: np.ascontiguousarray(getattr(self, name)) for name in _ARRAYS}
        return atomic_savez(path, {"header": np.array(json.dumps(header)), **arrays})


def load(path: str | os.PathLike) -> ModalModel:
    """Load a model file; refuse corrupt, truncated, wrong-version or pickle-bearing files."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"model file '{path}' does not exist (create one with `modaldef precompute`)")
    try:
        data = np.load(path, allow_pickle=False)
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        raise ModelFileError(f"'{path}' is not a modaldef model file (not a readable .npz: {exc}); "
                             "re-create it with `modaldef precompute`") from None
    with data:
        try:
            if "header" not in data.files:
                raise ModelFileError(f"'{path}' is an .npz file but not a modaldef model (no header); "
                                     "re-create it with `modaldef precompute`")
            header = json.loads(str(data["header"]))
            if header.get("format") != FORMAT_NAME:
                raise ModelFileError(f"'{path}' is not a modaldef model (format {header.get('format')!r})")
            ver = header.get("format_version")
            if ver != FORMAT_VERSION:
                raise ModelFileError(f"'{path}' has model format version {ver}, this modaldef reads version "
                                     f"{FORMAT_VERSION}; re-run `modaldef precompute` on the source mesh")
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
        except ModelFileError:
            raise
        except ValueError as exc:
            # numpy raises ValueError for object (pickled) arrays when allow_pickle=False.
            raise ModelFileError(f"'{path}' contains pickled data, which modaldef never writes; refusing to "
                                 f"load it ({exc})") from None
        except (zipfile.BadZipFile, OSError, EOFError, json.JSONDecodeError, KeyError) as exc:
            raise ModelFileError(f"'{path}' is corrupt or truncated ({type(exc).__name__}: {exc}); "
                                 "re-create it with `modaldef precompute`") from None
    n = arrays["rest_positions"].shape[0]
    if arrays["modes"].shape[0] != 3 * n or arrays["modes"].shape[1] != arrays["eigenvalues"].shape[0]:
        raise ModelFileError(f"'{path}': modes have shape {arrays['modes'].shape}, expected "
                             f"(3*{n}, {arrays['eigenvalues'].shape[0]}); the file is corrupt")
    return ModalModel(**arrays, mass=float(header["mass"]), volume=float(header["volume"]),
                      mass_rule=str(header["mass_rule"]), meta=dict(header.get("meta", {})))
