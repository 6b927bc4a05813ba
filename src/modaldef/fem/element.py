"""Per-tet quantities of linear (4-node) tetrahedra, vectorized over all tets.

Shapes: X (n_tets, 4, 3) corner positions; G (n_tets, 4, 3) shape-function gradients;
Ke (n_tets, 12, 12) element stiffness with DOF order (node a, axis i) -> 3a + i.
"""
from __future__ import annotations

import numpy as np

MASS_RULES = ("consistent", "lumped", "onepoint")


def tet_volumes(nodes: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Signed volumes (n_tets,) float64; positive for right-handed corner order."""
    X = nodes[tets]
    D = X[:, 1:, :] - X[:, :1, :]  # (n_tets, 3, 3) rows = edges from corner 0
    return np.einsum("ti,ti->t", D[:, 0], np.cross(D[:, 1], D[:, 2])) / 6.0


def shape_gradients(nodes: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Volumes (n_tets,) and gradients G (n_tets, 4, 3) of the linear shape functions.

    With Dm (n_tets, 3, 3) holding edges x_a - x_0 as columns, grad N_a (a = 1..3) are the rows
    of Dm^-1 and grad N_0 = -(sum of the others).  Computed via cofactors (no per-tet solve).
    """
    X = nodes[tets]
    e1, e2, e3 = (X[:, 1] - X[:, 0]), (X[:, 2] - X[:, 0]), (X[:, 3] - X[:, 0])
    c23, c31, c12 = np.cross(e2, e3), np.cross(e3, e1), np.cross(e1, e2)
    det = np.einsum("ti,ti->t", e1, c23)
    inv = 1.0 / det
    G = np.empty((len(tets), 4, 3))
    G[:, 1] = c23 * inv[:, None]
    G[:, 2] = c31 * inv[:, None]
    G[:, 3] = c12 * inv[:, None]
    G[:, 0] = -(G[:, 1] + G[:, 2] + G[:, 3])
    return det / 6.0, G


def lame(young: np.ndarray, poisson: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lame parameters (lambda, mu) from Young's modulus and Poisson's ratio (per tet)."""
    lam = young * poisson / ((1.0 + poisson) * (1.0 - 2.0 * poisson))
    mu = young / (2.0 * (1.0 + poisson))
    return lam, mu


def element_stiffness(vol: np.ndarray, G: np.ndarray, young: np.ndarray, poisson: np.ndarray) -> np.ndarray:
    """Element stiffness Ke = V B^T C B as (n_tets, 4, 4, 3, 3) blocks [a, b, i, j].

    Isotropic: Ke[a,b,i,j] = V (lam G_ai G_bj + mu G_aj G_bi + mu (G_a . G_b) delta_ij).
    """
    lam, mu = lame(np.asarray(young, float), np.asarray(poisson, float))
    lG = G * (lam * vol)[:, None, None]
    mG = G * (mu * vol)[:, None, None]
    # Broadcast products into one preallocated array: faster than einsum here.
    Ke = np.empty((len(vol), 4, 4, 3, 3))
    np.multiply(lG[:, :, None, :, None], G[:, None, :, None, :], out=Ke)   # lam V G_ai G_bj
    Ke += G[:, :, None, None, :] * mG[:, None, :, :, None]                 # mu V G_aj G_bi
    d = np.einsum("tak,tbk->tab", mG, G)                                   # mu V G_a . G_b
    idx = np.arange(3)
    Ke[:, :, :, idx, idx] += d[..., None]
    return Ke


def element_mass_weights(rule: str) -> np.ndarray:
    """(4, 4) node-pair weights w_ab so that Me[a,b] = rho V w_ab I3.

    consistent: (1 + delta_ab) / 20;  lumped: delta_ab / 4;  onepoint: 1/16 for every pair
    (centroid rule, CalculiX C3D4's).  Every rule sums to 1, so each tet's mass is rho V.
    """
    if rule == "consistent":
        return (np.ones((4, 4)) + np.eye(4)) / 20.0
    if rule == "lumped":
        return np.eye(4) / 4.0
    if rule == "onepoint":
        return np.full((4, 4), 1.0 / 16.0)
    raise ValueError(f"mass rule must be one of {MASS_RULES}, got {rule!r}")
