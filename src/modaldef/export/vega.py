"""Vega FEM modal matrices: write a model's modes as Vega's ``.U`` (with the eigenvalues) and read
Vega's modes back into a model.

Vega's matrix file (its matrixIO library) is binary, native byte order (little-endian here): int32
rows m, int32 columns r, then m r float64 in column-major (LAPACK) order.  A modal matrix ``.U``
has m = 3 n_vertices rows, vertex-major (x0, y0, z0, x1, ...) over the model's tet nodes (for a
model precomputed from a ``.veg``, its vertices in order, less any that no tet uses), one column per
mode, mass-normalized (U^T M U = I).  The
eigenvalues (omega^2 [(rad/s)^2], ascending) go to ``OUT.eig`` beside it in the same matrix format
(r x 1); reading also accepts a text file of numbers (one per mode).  modaldef writes the elastic
modes only; reading drops the columns with eigenvalue ~ 0 (Vega's rigid modes of a free body).
"""
from __future__ import annotations

import dataclasses
import os
import struct
from pathlib import Path

import numpy as np

from ..errors import ModelFileError, OptionError
from ..fileio import atomic_write_bytes

ORTHO_TOL = 1e-6     # |U^T M U - I| allowed on read (modaldef's own model check)
RIGID_RTOL = 1e-8    # eigenvalues below this x the largest count as rigid modes


def matrix_bytes(A: np.ndarray) -> bytes:
    """A (m, r) as Vega matrix-file bytes."""
    A = np.asarray(A, dtype=np.float64)
    if A.ndim == 1:
        A = A[:, None]
    m, r = A.shape
    return struct.pack("<ii", m, r) + np.asfortranarray(A).tobytes(order="F")


def read_matrix(path: str | os.PathLike, what: str = "Vega matrix file") -> np.ndarray:
    """(m, r) float64 from a Vega binary matrix file; ModelFileError naming the problem."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ModelFileError(f"cannot read {what} '{path}': {exc.strerror or exc}") from None
    if len(data) < 8:
        raise ModelFileError(f"{what} '{path}' is {len(data)} bytes: too short for Vega's matrix header "
                             "(int32 rows, int32 columns)")
    m, r = struct.unpack_from("<ii", data, 0)
    if m < 0 or r < 0 or len(data) != 8 + 8 * m * r:
        raise ModelFileError(f"{what} '{path}' declares {m} x {r} doubles but holds {len(data) - 8} bytes after "
                             "its header: not a Vega binary matrix file, or truncated")
    A = np.frombuffer(data, dtype="<f8", offset=8).reshape((m, r), order="F").astype(np.float64)
    if not np.all(np.isfinite(A)):
        raise ModelFileError(f"{what} '{path}' holds NaN or infinite values")
    return A


def read_eigenvalues(path: str | os.PathLike) -> np.ndarray:
    """(r,) eigenvalues from a Vega matrix file (r x 1 or 1 x r) or a text file of numbers."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ModelFileError(f"cannot read the eigenvalue file '{path}': {exc.strerror or exc}") from None
    if len(data) >= 8:
        m, r = struct.unpack_from("<ii", data, 0)
        if m >= 0 and r >= 0 and min(m, r) <= 1 and len(data) == 8 + 8 * m * r:
            return read_matrix(path, "eigenvalue file").ravel()
    try:
        lam = np.array([float(t) for t in data.decode("utf-8").split()])
    except (UnicodeDecodeError, ValueError):
        raise ModelFileError(f"eigenvalue file '{path}' is neither a Vega matrix file (r x 1) nor a text file "
                             "of numbers") from None
    if not np.all(np.isfinite(lam)):
        raise ModelFileError(f"eigenvalue file '{path}' holds NaN or infinite values")
    return lam


def eigenvalue_path(modes_path: str | os.PathLike) -> Path:
    """Where the eigenvalues of a .U go: the same name with .eig."""
    return Path(modes_path).with_suffix(".eig")


def write_vega_modes(path, model, n_modes: int | None = None) -> Path:
    """Write the first n_modes (default all) elastic modes as Vega's .U, and their eigenvalues as
    .eig beside it (both atomically); returns the .U path."""
    from .gltf import check_n_modes

    path = Path(path)
    if path.suffix.lower() != ".u":
        raise OptionError(f"a Vega modal matrix file ends in .U, got '{path}'")
    k = check_n_modes(model, n_modes)
    eig = eigenvalue_path(path)
    atomic_write_bytes(eig, matrix_bytes(np.asarray(model.eigenvalues[:k], float)))
    return atomic_write_bytes(path, matrix_bytes(np.asarray(model.modes[:, :k])))


def read_vega_modes(model, modes_path, eigenvalues_path=None, frequencies_path=None):
    """A copy of `model` with its elastic modes and eigenvalues read from Vega files.

    The modes must belong to this model's mesh (3 n_nodes rows, the .veg vertex order), be
    mass-normalized with its mass matrix (Vega's consistent mass: precompute with
    ``mass='consistent'``), and vanish at its fixed nodes.  Columns are sorted by eigenvalue;
    rigid modes (eigenvalue ~ 0) are dropped; residuals are recomputed with the model's K and M.
    frequencies_path instead of eigenvalues_path: the natural frequencies f [Hz] (eigenvalues
    (2 pi f)^2), in either file layout."""
    from ..eigen.solve import residuals

    if eigenvalues_path is not None and frequencies_path is not None:
        raise OptionError("give the eigenvalues or the frequencies of the Vega modes, not both")
    U = read_matrix(modes_path, "Vega modal matrix")
    if frequencies_path is not None:
        eig_path = Path(frequencies_path)
        freq = read_eigenvalues(eig_path)
        if freq.size and freq.min() < 0:
            raise ModelFileError(f"'{eig_path}' has a negative frequency {float(freq.min()):.6g} Hz")
        lam = (2.0 * np.pi * freq) ** 2
    else:
        eig_path = eigenvalue_path(modes_path) if eigenvalues_path is None else Path(eigenvalues_path)
        lam = read_eigenvalues(eig_path)
    n = model.n_nodes
    if U.shape[0] != 3 * n:
        raise ModelFileError(f"Vega modal matrix '{modes_path}' has {U.shape[0]} rows; this model's mesh has {n} "
                             f"nodes, so it needs 3 x {n} = {3 * n} (the modes are of another mesh?)")
    if lam.shape != (U.shape[1],):
        raise ModelFileError(f"'{eig_path}' holds {lam.size} eigenvalues for the {U.shape[1]} modes of "
                             f"'{modes_path}'")
    top = float(np.abs(lam).max()) if lam.size else 0.0
    if lam.size and lam.min() < -RIGID_RTOL * max(top, 1.0):
        raise ModelFileError(f"'{eig_path}' has a negative eigenvalue {float(lam.min()):.6g} (they are omega^2 >= 0)")
    keep = lam > RIGID_RTOL * top
    order = np.flatnonzero(keep)[np.argsort(lam[keep], kind="stable")]
    if not len(order):
        raise ModelFileError(f"'{modes_path}' has no elastic mode (every eigenvalue is ~0)")
    W, lam = np.ascontiguousarray(U[:, order]), lam[order]
    fixed = (3 * np.asarray(model.fixed_nodes)[:, None] + np.arange(3)).ravel()
    scale = float(np.abs(W).max())
    if fixed.size and np.abs(W[fixed]).max() > 1e-9 * scale:
        raise ModelFileError(f"the modes of '{modes_path}' move this model's fixed nodes (the model and the "
                             "Vega run fix different nodes)")
    M, K = model.mass_matrix(), model.stiffness_matrix()
    err = float(np.abs(W.T @ (M @ W) - np.eye(W.shape[1])).max())
    if not err <= ORTHO_TOL:
        raise ModelFileError(f"the modes of '{modes_path}' are not mass-normalized with this model's mass matrix "
                             f"(|U^T M U - I| = {err:.3g}); Vega uses the consistent mass matrix: precompute "
                             "the model with mass='consistent' from the same .veg")
    free = np.setdiff1d(np.arange(3 * n), fixed)
    res = residuals(K[free][:, free], M[free][:, free], lam, W[free])
    return dataclasses.replace(model, eigenvalues=lam, modes=W, residuals=np.asarray(res, float), mode_rotations=None,
                               meta={**model.meta, "modes_from": {"format": "vega", "modes": str(modes_path),
                                                                  "eigenvalues": str(eig_path),
                                                                  "dropped_rigid": int((~keep).sum())}})
