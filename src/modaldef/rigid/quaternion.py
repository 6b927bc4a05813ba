"""Unit quaternions (w, x, y, z), vectorized over leading axes: products, rotation matrices, axis-angle."""
from __future__ import annotations

import numpy as np


def _product_tensor() -> np.ndarray:
    """T (4, 4, 4) with (p q)_i = T_ijk p_j q_k (one einsum per product: cheap for small batches)."""
    T = np.zeros((4, 4, 4))
    rows = {0: [(0, 0, 1), (1, 1, -1), (2, 2, -1), (3, 3, -1)],
            1: [(0, 1, 1), (1, 0, 1), (2, 3, 1), (3, 2, -1)],
            2: [(0, 2, 1), (1, 3, -1), (2, 0, 1), (3, 1, 1)],
            3: [(0, 3, 1), (1, 2, 1), (2, 1, -1), (3, 0, 1)]}
    for i, terms in rows.items():
        for j, k, s in terms:
            T[i, j, k] = s
    return T


def _matrix_tensor() -> np.ndarray:
    """M (3, 3, 4, 4) with R_ij = M_ijab q_a q_b for a unit quaternion q."""
    M = np.zeros((3, 3, 4, 4))
    for a in range(4):
        e = np.zeros(4)
        e[a] = 1.0
        for b in range(4):
            f = np.zeros(4)
            f[b] = 1.0
            # polarisation of the quadratic form R(q)
            M[:, :, a, b] = 0.5 * (_matrix_ref(e + f) - _matrix_ref(e) - _matrix_ref(f))
    return M


def _matrix_ref(q):
    w, x, y, z = q
    return np.array([[w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z]])


_T = _product_tensor()
_M = _matrix_tensor()


def multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product p q of quaternions (..., 4)."""
    return np.einsum("ijk,...j,...k->...i", _T, p, q)


def normalize(q: np.ndarray) -> np.ndarray:
    """q / |q| for quaternions (..., 4)."""
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) rotating by `angle` (...,) [rad] about unit `axis` (..., 3)."""
    half = 0.5 * np.asarray(angle, float)
    return np.concatenate([np.cos(half)[..., None], np.sin(half)[..., None] * axis], axis=-1)


def from_rotation_vector(rv: np.ndarray) -> np.ndarray:
    """exp of a rotation vector (..., 3) [rad] as quaternions (..., 4) (accurate for tiny angles)."""
    rv = np.asarray(rv, float)
    theta = np.linalg.norm(rv, axis=-1)
    half = 0.5 * theta
    # sin(theta/2)/theta, with its series for small angles
    k = np.where(theta > 1e-8, np.sin(half) / np.where(theta > 1e-8, theta, 1.0), 0.5 - theta * theta / 48.0)
    return np.concatenate([np.cos(half)[..., None], k[..., None] * rv], axis=-1)


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4)."""
    return np.einsum("ijab,...a,...b->...ij", _M, q, q)


def from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (4,) of a rotation matrix (3, 3) (w >= 0)."""
    R = np.asarray(R, float)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = np.zeros(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.asarray(q, float)
    return q if q[0] >= 0 else -q
