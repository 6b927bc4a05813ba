"""Fixtures for the runtime tests: small anchored models with every mode, from a dense eigh.

ARPACK cannot return all modes, and the all-modes model is what makes the modal simulation
equal the full-mesh simulation; so these models are built here directly."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from threadpoolctl import threadpool_limits

from modaldef.fem.assemble import assemble_mass, assemble_stiffness
from modaldef.mesh.embedding import boundary_faces, node_embedding
from modaldef.mesh.shapes import grid_tets
from modaldef.model import ModalModel
from modaldef.modes.rigid import mass_properties


@pytest.fixture(autouse=True)
def _one_blas_thread():
    """Small dense algebra on one BLAS thread: on a loaded 2-core machine a spinning second thread
    makes a 300 x 300 eigh or SVD take seconds.  Restored after each test."""
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def dense_model(size=(2.0, 1.0, 1.0), cells=(2, 1, 1), n_modes=None, young=1e6, poisson=0.45,
                density=1000.0, damping=(1e-4, 0.5), anchored=True) -> tuple[ModalModel, dict]:
    """A box anchored at x = 0 (free when not `anchored`: its 6 rigid modes dropped) with its
    elastic modes from dense eigh (all of them when n_modes is None).

    Returns the model and the full-mesh matrices {'K', 'M' (3n, 3n) dense, 'free' free DOFs}."""
    nodes, tets = grid_tets(*cells)
    nodes = nodes * np.asarray(size, float)
    n_tets = len(tets)
    E, nu, rho = (np.full(n_tets, v) for v in (young, poisson, density))
    K = assemble_stiffness(nodes, tets, E, nu).toarray()
    M = assemble_mass(nodes, tets, rho, "consistent").toarray()
    fixed = np.where(nodes[:, 0] <= 1e-12)[0] if anchored else np.zeros(0, np.int64)
    is_free = np.ones(3 * len(nodes), bool)
    is_free[(3 * fixed[:, None] + np.arange(3)).ravel()] = False
    free = np.where(is_free)[0]
    lam, V = sla.eigh(K[np.ix_(free, free)], M[np.ix_(free, free)])
    if not anchored:
        assert np.abs(lam[:6]).max() < 1e-6 * lam[6]
        lam, V = lam[6:], V[:, 6:]
    if n_modes is not None:
        lam, V = lam[:n_modes], V[:, :n_modes]
    W = np.zeros((3 * len(nodes), len(lam)))
    W[free] = V
    faces = boundary_faces(tets)
    used = np.unique(faces)
    remap = np.full(len(nodes), -1, np.int64)
    remap[used] = np.arange(len(used))
    rtet, rbary = node_embedding(tets, used)
    mp = mass_properties(nodes, tets, rho)
    model = ModalModel(
        rest_positions=nodes, tets=tets, tet_young=E, tet_poisson=nu, tet_density=rho,
        tet_regions=np.full(n_tets, -1, np.int64), fixed_nodes=fixed.astype(np.int64),
        node_component=np.zeros(len(nodes), np.int64), eigenvalues=lam, modes=W,
        residuals=np.zeros(len(lam)), rigid_modes=np.zeros((3 * len(nodes), 0)), mass=mp["mass"],
        volume=mp["volume"], center_of_mass=mp["center_of_mass"], inertia=mp["inertia"],
        damping=np.asarray(damping, float), render_vertices=nodes[used], render_faces=remap[faces],
        render_tet=rtet, render_bary=rbary)
    return model, {"K": K, "M": M, "free": free}


@pytest.fixture(scope="session")
def box_all_modes():
    """Box 2 x 1 x 1 m, 2 x 1 x 1 cells, anchored at x = 0: 12 nodes, 24 modes (all of them)."""
    return dense_model()


@pytest.fixture(scope="session")
def beam_model():
    """Beam 1 x 0.1 x 0.1 m, 10 x 2 x 2 cells anchored at x = 0, its lowest 20 modes."""
    model, _ = dense_model(size=(1.0, 0.1, 0.1), cells=(10, 2, 2), n_modes=20)
    return model
