"""Closed forms for single tets and an independent slow reference for assembly."""
from __future__ import annotations

import numpy as np
import pytest

from modaldef.fem.assemble import assemble_mass, assemble_stiffness
from modaldef.fem.element import MASS_RULES, lame, shape_gradients, tet_volumes
from modaldef.mesh.shapes import box
from tests.conftest import rigid_motions


def reference_ke(X: np.ndarray, E: float, nu: float) -> np.ndarray:
    """Textbook Ke = V B^T D B with Voigt strain (xx, yy, zz, 2yz, 2xz, 2xy), written out slowly."""
    M = np.hstack([np.ones((4, 1)), X])            # rows [1, x, y, z]
    V = np.linalg.det(M) / 6.0
    C = np.linalg.inv(M)                            # N_a = C[0,a] + C[1:,a] . x
    grads = C[1:, :].T                              # (4, 3)
    B = np.zeros((6, 12))
    for a in range(4):
        gx, gy, gz = grads[a]
        B[:, 3 * a:3 * a + 3] = [[gx, 0, 0], [0, gy, 0], [0, 0, gz], [0, gz, gy], [gz, 0, gx], [gy, gx, 0]]
    lam, mu = lame(np.array(E), np.array(nu))
    D = np.zeros((6, 6))
    D[:3, :3] = lam
    D[np.arange(3), np.arange(3)] += 2 * mu
    D[3:, 3:] = np.eye(3) * mu
    return V * B.T @ D @ B


def test_single_tet_volume(single_tet, skewed_tet):
    assert tet_volumes(single_tet.nodes, single_tet.tets)[0] == pytest.approx(1 / 6, rel=1e-15)
    X = skewed_tet.nodes
    expected = np.linalg.det(np.hstack([np.ones((4, 1)), X])) / 6
    assert tet_volumes(skewed_tet.nodes, skewed_tet.tets)[0] == pytest.approx(expected, rel=1e-13)


@pytest.mark.parametrize("rule", MASS_RULES)
def test_single_tet_mass_is_rho_v(skewed_tet, rule):
    rho = 870.0
    M = assemble_mass(skewed_tet.nodes, skewed_tet.tets, rho, rule).toarray()
    V = tet_volumes(skewed_tet.nodes, skewed_tet.tets)[0]
    t = np.tile(np.eye(3), (4, 1))                  # unit translations (12, 3)
    np.testing.assert_allclose(t.T @ M @ t, rho * V * np.eye(3), rtol=1e-13, atol=1e-14)
    assert np.allclose(M, M.T)
    assert np.linalg.eigvalsh(M).min() >= -1e-14 * rho * V


def test_consistent_mass_integrates_shape_function_products(skewed_tet):
    # int N_a N_b dV = V (1 + delta_ab) / 20, checked with a 4-point degree-2 quadrature rule.
    X = skewed_tet.nodes
    V = tet_volumes(X, skewed_tet.tets)[0]
    a, b = 0.5854101966249685, 0.1381966011250105
    bary = np.array([[a, b, b, b], [b, a, b, b], [b, b, a, b], [b, b, b, a]])
    exact = V / 4 * bary.T @ bary
    M = assemble_mass(X, skewed_tet.tets, 1.0, "consistent").toarray()
    np.testing.assert_allclose(M[0::3, 0::3], exact, rtol=1e-12)


def test_single_tet_stiffness_matches_textbook_and_kills_rigid_motion(skewed_tet):
    E, nu = 2.1e5, 0.33
    K = assemble_stiffness(skewed_tet.nodes, skewed_tet.tets, E, nu).toarray()
    np.testing.assert_allclose(K, reference_ke(skewed_tet.nodes, E, nu), rtol=1e-11, atol=1e-9 * abs(K).max())
    np.testing.assert_allclose(K, K.T, atol=1e-12 * abs(K).max())
    R = rigid_motions(skewed_tet.nodes)
    assert abs(K @ R).max() < 1e-12 * abs(K).max()
    w = np.linalg.eigvalsh(K)
    assert w.min() > -1e-10 * w.max()
    assert (w < 1e-10 * w.max()).sum() == 6          # exactly the rigid motions


def test_shape_gradients_partition_of_unity(skewed_tet):
    vol, G = shape_gradients(skewed_tet.nodes, skewed_tet.tets)
    np.testing.assert_allclose(G.sum(axis=1), 0, atol=1e-13)
    # grad of x (the linear field) = sum_a x_a grad N_a = I
    np.testing.assert_allclose(np.einsum("ai,aj->ij", skewed_tet.nodes, G[0]), np.eye(3), atol=1e-13)


def test_assembly_matches_slow_loop():
    m = box(1.0, 0.7, 0.5, 2, 2, 1)
    rng = np.random.default_rng(0)
    E = rng.uniform(1e5, 1e6, m.n_tets)
    nu = rng.uniform(0.1, 0.45, m.n_tets)
    rho = rng.uniform(500, 1500, m.n_tets)
    n = 3 * m.n_nodes
    K_ref = np.zeros((n, n))
    for t, tet in enumerate(m.tets):
        dofs = (3 * tet[:, None] + np.arange(3)).ravel()
        K_ref[np.ix_(dofs, dofs)] += reference_ke(m.nodes[tet], E[t], nu[t])
    K = assemble_stiffness(m.nodes, m.tets, E, nu).toarray()
    np.testing.assert_allclose(K, K_ref, rtol=1e-10, atol=1e-10 * abs(K_ref).max())
    M = assemble_mass(m.nodes, m.tets, rho, "consistent").toarray()
    vol = tet_volumes(m.nodes, m.tets)
    assert M.sum() / 3 == pytest.approx((rho * vol).sum(), rel=1e-13)
    ML = assemble_mass(m.nodes, m.tets, rho, "lumped").toarray()
    np.testing.assert_allclose(ML.sum(axis=1), M.sum(axis=1), rtol=1e-12)   # same row sums
    assert np.count_nonzero(ML - np.diag(np.diag(ML))) == 0


def test_patch_test_constant_strain_is_exact():
    """An affine displacement on a distorted mesh: zero force at interior nodes and the exact energy."""
    m = box(1.0, 1.0, 1.0, 3, 3, 3)
    rng = np.random.default_rng(1)
    nodes = m.nodes.copy()
    interior = np.all((nodes > 1e-9) & (nodes < 1 - 1e-9), axis=1)
    nodes[interior] += rng.uniform(-0.08, 0.08, (interior.sum(), 3))
    assert tet_volumes(nodes, m.tets).min() > 0
    E, nu = 1e6, 0.3
    K = assemble_stiffness(nodes, m.tets, E, nu)
    A = rng.normal(size=(3, 3)) * 1e-3
    u = (nodes @ A.T + np.array([0.01, -0.02, 0.005])).ravel()
    f = (K @ u).reshape(-1, 3)
    assert abs(f[interior]).max() < 1e-9 * abs(f).max()
    eps = (A + A.T) / 2
    lam, mu = lame(np.array(E), np.array(nu))
    energy_density = 0.5 * (lam * np.trace(eps) ** 2 + 2 * mu * np.sum(eps * eps))
    assert 0.5 * u @ (K @ u) == pytest.approx(energy_density * 1.0, rel=1e-11)


def test_pair_pattern_matches_unique_reference():
    # A mapped ball with its nodes numbered at random (rows in no particular order), against the
    # plain np.unique construction.
    from modaldef.fem.assemble import pair_pattern
    from modaldef.mesh.shapes import ball
    from modaldef.mesh.types import TetMesh

    b = ball(0.5, 3)
    perm = np.random.default_rng(1).permutation(b.n_nodes)
    inv = np.argsort(perm)
    m = TetMesh(b.nodes[perm], inv[b.tets])
    pat = pair_pattern(m.tets, m.n_nodes)
    rows = np.repeat(m.tets, 4, axis=1).ravel()
    cols = np.tile(m.tets, (1, 4)).ravel()
    uniq, slot = np.unique(rows.astype(np.int64) * m.n_nodes + cols, return_inverse=True)
    np.testing.assert_array_equal(pat.slot, slot.ravel())
    np.testing.assert_array_equal(pat.indices, uniq % m.n_nodes)
    np.testing.assert_array_equal(np.diff(pat.indptr), np.bincount(uniq // m.n_nodes, minlength=m.n_nodes))
    # and K assembled through it equals the dense slow loop on this mesh too
    n = 3 * m.n_nodes
    K_ref = np.zeros((n, n))
    for tet in m.tets:
        dofs = (3 * tet[:, None] + np.arange(3)).ravel()
        K_ref[np.ix_(dofs, dofs)] += reference_ke(m.nodes[tet], 1e6, 0.3)
    K = assemble_stiffness(m.nodes, m.tets, 1e6, 0.3, pat).toarray()
    np.testing.assert_allclose(K, K_ref, rtol=1e-10, atol=1e-10 * abs(K_ref).max())


def test_stiffness_chunks_on_two_threads_give_the_same_matrix(monkeypatch):
    """The element chunks shared with a worker thread give K bit for bit (each chunk is computed alike)."""
    from modaldef.fem import assemble

    m = box(1.0, 1.0, 1.0, 12, 12, 12)  # 10,368 tets: two chunks of 8192
    young = np.linspace(1e6, 2e6, m.n_tets)
    out = {}
    for threads in (1, 2):
        monkeypatch.setattr(assemble, "THREADS", threads)
        out[threads] = assemble_stiffness(m.nodes, m.tets, young, 0.3)
    assert (out[1] != out[2]).nnz == 0 and out[1].nnz == out[2].nnz
