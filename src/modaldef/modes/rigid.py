"""Rigid-body parameters and rigid modes (exact for linear tets)."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..fem.element import tet_volumes


def mass_properties(nodes: np.ndarray, tets: np.ndarray, density: np.ndarray) -> dict:
    """Mass, volume, centre of mass (3,) and inertia (3, 3) about the centre of mass.

    Exact for piecewise-constant density on linear tets: the second moment of a tet is
    V/20 (sum_a x_a x_a^T + s s^T) with s = sum_a x_a.
    """
    vol = tet_volumes(nodes, tets)
    rho = np.broadcast_to(np.asarray(density, float), vol.shape)
    m_t = rho * vol
    mass = float(m_t.sum())
    X = nodes[tets]                                  # (n_tets, 4, 3)
    com = (m_t[:, None] * X.mean(axis=1)).sum(axis=0) / mass
    Xc = X - com
    s = Xc.sum(axis=1)
    C = (m_t[:, None, None] / 20.0 * (np.einsum("tai,taj->tij", Xc, Xc) + np.einsum("ti,tj->tij", s, s))).sum(axis=0)
    inertia = np.trace(C) * np.eye(3) - C
    return {"mass": mass, "volume": float(vol.sum()), "center_of_mass": com, "inertia": inertia}


def rigid_basis(nodes: np.ndarray, M: sp.spmatrix, components: np.ndarray) -> np.ndarray:
    """(3 n_nodes, 6 n_components) M-orthonormal rigid modes: 3 translations, 3 rotations each."""
    cols = []
    for c in np.unique(components):
        sel = components == c
        p = nodes - nodes[sel].mean(axis=0)
        B = np.zeros((len(nodes), 3, 6))
        for i in range(3):
            B[sel, i, i] = 1.0
        # rotation about axis k: e_k x p
        B[sel, :, 3] = np.stack([np.zeros(sel.sum()), -p[sel, 2], p[sel, 1]], axis=1)
        B[sel, :, 4] = np.stack([p[sel, 2], np.zeros(sel.sum()), -p[sel, 0]], axis=1)
        B[sel, :, 5] = np.stack([-p[sel, 1], p[sel, 0], np.zeros(sel.sum())], axis=1)
        cols.append(B.reshape(3 * len(nodes), 6))
    R = np.concatenate(cols, axis=1)
    G = R.T @ (M @ R)
    L = np.linalg.cholesky((G + G.T) / 2)
    return np.linalg.solve(L, R.T).T
