"""Block shift-invert Lanczos against the dense generalized eigensolver on small meshes.

Checks: eigenvalues, eigenspaces (projectors per eigenvalue cluster, so repeated eigenvalues must
come out whole), M-orthonormality, residuals, rigid modes excluded for free bodies, bad inputs,
the SuperLU fallback, a far shift, and the progress callback.
"""
from __future__ import annotations

import sys
from functools import cache

import numpy as np
import pytest
import scipy.linalg as sla

from modaldef.eigen import solve_modes, solve_modes_arpack
from modaldef.eigen.solve import residuals
from modaldef.errors import ModaldefWarning, OptionError
from modaldef.fem.assemble import assemble_mass, assemble_stiffness, reduce_dofs
from modaldef.mesh.shapes import box

E, NU, RHO = 1e6, 0.3, 1000.0


@cache
def _problem(lx, ly, lz, nx, ny, nz, clamped, rule="consistent"):
    """(K, M, R, nodes): clamped at the x = 0 face (R None) or free (R (n, 6) M-orthonormal)."""
    mesh = box(lx, ly, lz, nx, ny, nz)
    K = assemble_stiffness(mesh.nodes, mesh.tets, E, NU)
    M = assemble_mass(mesh.nodes, mesh.tets, RHO, rule)
    if clamped:
        fixed = np.flatnonzero(mesh.nodes[:, 0] == 0.0)
        free = np.setdiff1d(np.arange(K.shape[0]), (3 * fixed[:, None] + np.arange(3)).ravel())
        return reduce_dofs(K, free), reduce_dofs(M, free), None, mesh.nodes
    return K, M, _rigid_basis(mesh.nodes, M), mesh.nodes


def _rigid_basis(nodes, M):
    """Translations and rotations about the centre of mass, M-orthonormalized: (3 n_nodes, 6)."""
    n = len(nodes)
    T = np.zeros((3 * n, 3))
    for i in range(3):
        T[i::3, i] = 1.0
    mass = (T.T @ (M @ T))[0, 0]
    com = (T.T @ (M @ nodes.ravel()))[:3] / mass
    p = nodes - com
    Rot = np.zeros((n, 3, 3))
    for k in range(3):  # rotation about axis k: e_k x p
        Rot[:, :, k] = np.cross(np.eye(3)[k], p)
    R = np.concatenate([T, Rot.reshape(3 * n, 3)], axis=1)
    L = np.linalg.cholesky(R.T @ (M @ R))
    return np.linalg.solve(L, R.T).T


@cache
def _dense(lx, ly, lz, nx, ny, nz, clamped):
    """Dense reference: all eigenpairs, the 6 rigid ones dropped for a free body."""
    K, M, _, _ = _problem(lx, ly, lz, nx, ny, nz, clamped)
    lam, U = sla.eigh(K.toarray(), M.toarray())
    if not clamped:
        assert np.all(np.abs(lam[:6]) < 1e-8 * lam[6]), "a free body has exactly six zero modes"
        assert lam[6] > 1e-3 * lam[7]
        lam, U = lam[6:], U[:, 6:]
    return lam, U


def _clusters(lam, rtol=1e-8):
    """Index ranges [a, b) of eigenvalues equal to within rtol (repeated eigenvalues)."""
    out, a = [], 0
    for i in range(1, len(lam) + 1):
        if i == len(lam) or lam[i] - lam[i - 1] > rtol * abs(lam[i]):
            out.append((a, i))
            a = i
    return out


def _check_against_dense(res, K, M, R, lam_ref, U_ref, n_modes, *, tol=1e-9):
    lam, V = res.eigenvalues, res.vectors
    assert lam.shape == (n_modes,) and V.shape == (K.shape[0], n_modes)
    assert np.all(np.diff(lam) >= 0), "eigenvalues ascending"
    np.testing.assert_allclose(lam, lam_ref[:n_modes], rtol=tol, atol=0)
    # Exactly M-orthonormal, residuals as reported and small.
    assert np.abs(V.T @ (M @ V) - np.eye(n_modes)).max() < 1e-10
    r = residuals(K, M, lam, V)
    assert np.all(r < 1e-9)
    np.testing.assert_allclose(res.residuals, r, rtol=1e-2, atol=1e-13)
    if R is not None:
        assert np.abs(R.T @ (M @ V)).max() < 1e-10, "elastic modes are M-orthogonal to the rigid ones"
    # Same eigenspaces: the M-orthogonal projector onto every cluster of repeated eigenvalues
    # matches (a missing copy of a repeated eigenvalue would fail here); a cluster cut by
    # n_modes must at least lie inside the dense eigenspace.
    for a, b in _clusters(lam_ref):
        if a >= n_modes:
            break
        Ur = U_ref[:, a:b]
        Vc = V[:, a:min(b, n_modes)]
        if b <= n_modes:
            assert np.abs(Ur @ Ur.T - Vc @ Vc.T).max() < 1e-7 * np.abs(Ur @ Ur.T).max()
        else:
            out_of_space = Vc - Ur @ (Ur.T @ (M @ Vc))
            assert np.sqrt(np.einsum("ij,ij->j", out_of_space, M @ out_of_space)).max() < 1e-7


BAR = (2.0, 1.0, 1.0, 6, 3, 3)     # 288 free DOFs clamped, 336 free
CUBE = (1.0, 1.0, 1.0, 4, 4, 4)    # free: pairs of repeated eigenvalues


@pytest.mark.parametrize("clamped", [True, False], ids=["clamped", "free"])
@pytest.mark.parametrize("block_size,max_basis", [(4, None), (8, None), (3, 30)], ids=["b4", "b8", "restarts"])
def test_matches_dense(clamped, block_size, max_basis):
    K, M, R, _ = _problem(*BAR, clamped)
    lam_ref, U_ref = _dense(*BAR, clamped)
    res = solve_modes(K, M, 12, rigid_basis=R, block_size=block_size, max_basis=max_basis)
    assert res.info["converged"] and res.info["basis_size"] < K.shape[0] // 2, "a real Krylov run, not the full space"
    if max_basis is not None:
        assert res.info["n_restarts"] > 0
    _check_against_dense(res, K, M, R, lam_ref, U_ref, 12)


def test_free_body_excludes_exactly_the_rigid_modes():
    K, M, R, _ = _problem(*BAR, False)
    lam_ref, _ = _dense(*BAR, False)
    res = solve_modes(K, M, 10, rigid_basis=R)
    # The first returned mode is the first elastic one: no rigid mode slipped in, none skipped.
    assert res.eigenvalues[0] == pytest.approx(lam_ref[0], rel=1e-10)
    KV = K @ res.vectors
    assert np.linalg.norm(KV, axis=0).min() > 1e-3 * np.linalg.norm(K @ R, axis=0).max() + 1e-8
    assert np.abs(R.T @ (M @ res.vectors)).max() < 1e-10
    # Any M-orthonormal basis of the rigid space will do (only its span matters).
    mix = np.random.default_rng(3).standard_normal((6, 6)) + 3 * np.eye(6)
    res2 = solve_modes(K, M, 10, rigid_basis=R @ mix)
    np.testing.assert_allclose(res2.eigenvalues, res.eigenvalues, rtol=1e-10)


def test_cube_repeated_eigenvalues():
    # The free cube's mesh (Kuhn cubes, symmetric about the main diagonal) has pairs of equal
    # eigenvalues; a clamped face leaves only a mirror symmetry, hence the free body here.
    K, M, R, _ = _problem(*CUBE, False)
    lam_ref, U_ref = _dense(*CUBE, False)
    clusters = _clusters(lam_ref)
    sizes = [b - a for a, b in clusters]
    assert max(sizes[:10]) >= 2, "the cube fixture has repeated eigenvalues"
    # n_modes ending exactly at the end of a repeated cluster, and one cutting through it.
    end = next(b for a, b in clusters if b - a >= 2 and b >= 8)
    for n_modes in (end, end - 1):
        res = solve_modes(K, M, n_modes, rigid_basis=R)
        _check_against_dense(res, K, M, R, lam_ref, U_ref, n_modes)
        got = [b - a for a, b in _clusters(res.eigenvalues, rtol=1e-8)]
        assert got[:-1] == sizes[:len(got) - 1], "multiplicities match the dense solve"
        assert res.info["cluster_split"] == (n_modes == end - 1)


def test_bad_n_modes():
    K, M, R, _ = _problem(1.0, 1.0, 1.0, 1, 1, 1, False)   # 8 nodes: 24 DOFs, 18 elastic
    assert solve_modes(K, M, 18, rigid_basis=R).eigenvalues.shape == (18,), "all elastic modes may be asked for"
    with pytest.raises(OptionError, match=r"asked for 19 modes but the free body has only 18 elastic DOFs "
                                          r"\(24 DOFs less 6 rigid-body motions\): ask for at most 18 modes"):
        solve_modes(K, M, 19, rigid_basis=R)
    with pytest.raises(OptionError, match="asked for 50 modes but the mesh has only 24 free DOFs: ask for at most 24"):
        solve_modes(K, M, 50)
    for bad in (0, -3):
        with pytest.raises(OptionError, match="at least 1"):
            solve_modes(K, M, bad, rigid_basis=R)
    with pytest.raises(OptionError, match="integer"):
        solve_modes(K, M, 2.5, rigid_basis=R)
    with pytest.raises(OptionError, match="rigid_basis"):
        solve_modes(K, M, 3, rigid_basis=R[:-3])
    with pytest.raises(OptionError, match="unknown eigensolver method 'qr'"):
        solve_modes(K, M, 3, rigid_basis=R, method="qr")
    # The ARPACK reference cannot return every pair; it says so.
    with pytest.raises(OptionError, match="at most 17 of the 18 modes"):
        solve_modes_arpack(K, M, 18, rigid_basis=R)


@pytest.mark.parametrize("n_modes", [17, 18], ids=["all-but-one", "all"])
def test_almost_all_modes_of_a_tiny_mesh(n_modes):
    # The Lanczos run forced on a request for (almost) every mode: the Krylov basis fills the
    # whole space (partial last block), and Rayleigh-Ritz on it is exact.
    K, M, R, _ = _problem(1.0, 1.0, 1.0, 1, 1, 1, False)
    lam_ref, U_ref = _dense(1.0, 1.0, 1.0, 1, 1, 1, False)
    res = solve_modes(K, M, n_modes, rigid_basis=R, block_size=5, method="lanczos")
    assert res.info["method"] == "lanczos"
    _check_against_dense(res, K, M, R, lam_ref, U_ref, n_modes)


@pytest.mark.parametrize("clamped", [True, False], ids=["clamped", "free"])
def test_all_modes_dense_path(clamped):
    """Every elastic mode (288 clamped, 336 - 6 free): the dense path, against the dense solve of
    the whole (K, M) (for the free body: its eigenvalues past the six zero ones), eigenspace by
    eigenspace; the modes are M-orthonormal, M-orthogonal to the rigid ones, and complete."""
    K, M, R, _ = _problem(*BAR, clamped)
    lam_ref, U_ref = _dense(*BAR, clamped)
    n_all = K.shape[0] - (0 if R is None else 6)
    assert len(lam_ref) == n_all
    res = solve_modes(K, M, n_all, rigid_basis=R)
    assert res.info["method"] == "dense" and res.info["converged"] and not res.info["cluster_split"]
    _check_against_dense(res, K, M, R, lam_ref, U_ref, n_all, tol=1e-10)
    W = res.vectors
    # Complete: with the rigid modes, W W^T M is the identity (any displacement is a sum of modes).
    B = W if R is None else np.hstack([R, W])
    assert np.abs(B @ (B.T @ M.toarray()) - np.eye(K.shape[0])).max() < 1e-9
    # Diagonalizes K: W^T K W = diag(lambda).
    Kw = W.T @ (K @ W)
    assert np.abs(Kw - np.diag(res.eigenvalues)).max() < 1e-10 * res.eigenvalues.max()


def test_dense_and_lanczos_agree_and_auto_picks_by_share():
    from modaldef.eigen import solve as solve_mod

    K, M, R, _ = _problem(*BAR, False)                       # 330 elastic modes
    lam_ref, U_ref = _dense(*BAR, False)
    small = solve_modes(K, M, 12, rigid_basis=R)
    assert small.info["method"] == "lanczos"
    k = int(np.ceil(solve_mod.DENSE_FRACTION * 330))
    assert solve_modes(K, M, k - 1, rigid_basis=R).info["method"] == "lanczos"
    big = solve_modes(K, M, k, rigid_basis=R)
    assert big.info["method"] == "dense"
    lz = solve_modes(K, M, k, rigid_basis=R, method="lanczos")
    for res in (big, lz):
        _check_against_dense(res, K, M, R, lam_ref, U_ref, k)
    np.testing.assert_allclose(big.eigenvalues, lz.eigenvalues, rtol=1e-10)
    forced = solve_modes(K, M, 12, rigid_basis=R, method="dense")
    assert forced.info["method"] == "dense"
    np.testing.assert_allclose(forced.eigenvalues, small.eigenvalues, rtol=1e-10)


def test_dense_path_reports_a_cut_cluster():
    K, M, R, _ = _problem(*CUBE, False)
    lam_ref, U_ref = _dense(*CUBE, False)
    end = next(b for a, b in _clusters(lam_ref) if b - a >= 2 and b >= 8)
    for n_modes in (end, end - 1):
        res = solve_modes(K, M, n_modes, rigid_basis=R, method="dense")
        _check_against_dense(res, K, M, R, lam_ref, U_ref, n_modes)
        assert res.info["cluster_split"] == (n_modes == end - 1)


def test_all_modes_of_a_mesh_too_large_for_the_dense_solve_are_refused(monkeypatch):
    from modaldef.eigen import solve as solve_mod

    K, M, R, _ = _problem(*BAR, True)                        # 288 DOFs
    monkeypatch.setattr(solve_mod, "DENSE_MAX_DOFS", 200)
    with pytest.raises(OptionError, match=r"all 288 modes .* at most 200 DOFs"):
        solve_modes(K, M, 288)
    assert solve_modes(K, M, 100).info["method"] == "lanczos", "above the cap a large share stays on Lanczos"


def test_superlu_fallback_when_cholmod_is_missing(monkeypatch):
    K, M, R, _ = _problem(*BAR, False)
    lam_ref, U_ref = _dense(*BAR, False)
    monkeypatch.setitem(sys.modules, "sksparse.cholmod", None)   # import now raises ImportError
    with pytest.warns(ModaldefWarning, match="SuperLU"):
        res = solve_modes(K, M, 8, rigid_basis=R)
    assert res.info["backend"] == "superlu"
    _check_against_dense(res, K, M, R, lam_ref, U_ref, 8)


@pytest.mark.parametrize("backend", ["cholmod", "superlu"])
def test_sigma_above_the_lowest_eigenvalue_is_refused(backend):
    K, M, _, _ = _problem(*BAR, True)
    lam_ref, _ = _dense(*BAR, True)
    with pytest.raises(OptionError, match="not positive definite"):
        solve_modes(K, M, 4, sigma=1.5 * lam_ref[0], backend=backend)


def test_far_sigma_is_moved_and_answers_stay_right():
    # A slender cantilever: the first bending eigenvalue is ~1e-7 of the diagonal ratio, so the
    # first guess of sigma is ~800x below it (crowded spectrum, digits lost in sigma + 1/theta).
    dims = (4.0, 0.1, 0.1, 40, 1, 1)
    K, M, _, _ = _problem(*dims, True)
    lam_ref, _ = _dense(*dims, True)
    res = solve_modes(K, M, 8, block_size=4)
    assert res.info["n_factorizations"] >= 2 and res.info["converged"]
    assert -res.info["sigma"] < 1.0 * lam_ref[0]
    np.testing.assert_allclose(res.eigenvalues, lam_ref[:8], rtol=1e-8)
    # A user's sigma absurdly far away: moved, with a warning, and still right.
    with pytest.warns(ModaldefWarning, match="far below"):
        res2 = solve_modes(K, M, 8, block_size=4, sigma=-1e4 * lam_ref[20])
    np.testing.assert_allclose(res2.eigenvalues, lam_ref[:8], rtol=1e-8)
    assert np.all(res2.residuals <= np.maximum(1e-10, 10 * res2.info["residual_floors"]))


def test_automatic_sigma_too_close_to_zero_is_moved(monkeypatch):
    # A free body's K is singular: an automatic shift that round-off cannot tell from 0 must be
    # moved away from it, not reported as the user's mistake.
    import modaldef.eigen.solve as solve_mod

    K, M, R, _ = _problem(*BAR, False)
    lam_ref, U_ref = _dense(*BAR, False)
    monkeypatch.setattr(solve_mod, "estimate_shift", lambda K, M: -1e-16 * lam_ref[0])
    res = solve_modes(K, M, 8, rigid_basis=R)
    assert res.info["sigma"] <= -1e-15 * lam_ref[0], "moved at least 10x away from 0"
    _check_against_dense(res, K, M, R, lam_ref, U_ref, 8)


def test_progress_and_info():
    K, M, R, _ = _problem(*BAR, False)
    calls = []
    res = solve_modes(K, M, 6, rigid_basis=R, progress=lambda f, msg: calls.append((f, msg)))
    fr = [f for f, _ in calls]
    assert len(calls) >= 3 and fr[-1] == 1.0
    assert all(0.0 <= f <= 1.0 for f in fr) and all(np.diff(fr) >= 0)
    assert all(isinstance(m, str) and m for _, m in calls)
    info = res.info
    for key in ("factor_s", "solve_s", "n_backsolves", "n_blocks", "iterations", "backend", "sigma", "block_size"):
        assert key in info
    assert info["backend"] == "cholmod" and info["sigma"] < 0
    assert info["n_backsolves"] >= info["n_blocks"] * info["block_size"]


def test_arpack_reference_agrees():
    K, M, R, _ = _problem(*BAR, False)
    a = solve_modes_arpack(K, M, 6, rigid_basis=R)
    b = solve_modes(K, M, 6, rigid_basis=R)
    np.testing.assert_allclose(a.eigenvalues, b.eigenvalues, rtol=1e-9)


def test_lumped_mass():
    K, M, _, _ = _problem(*BAR, True, "lumped")
    lam_ref = sla.eigh(K.toarray(), M.toarray(), eigvals_only=True)
    res = solve_modes(K, M, 10)
    np.testing.assert_allclose(res.eigenvalues, lam_ref[:10], rtol=1e-9)
    assert np.abs(res.vectors.T @ (M @ res.vectors) - np.eye(10)).max() < 1e-10


def test_orderings_agree_and_unknown_ordering_is_refused():
    from modaldef.eigen.solve import factorize

    K, M, _, _ = _problem(*BAR, True)
    A = K + 10.0 * M
    B = np.random.default_rng(0).standard_normal((K.shape[0], 3))
    X = {o: factorize(A, "cholmod", ordering=o)[0](B) for o in ("nesdis", "amd", "default")}
    for o, x in X.items():
        assert np.abs(A @ x - B).max() <= 1e-10 * np.abs(B).max(), o
        np.testing.assert_allclose(x, X["default"], rtol=1e-9, atol=1e-12 * np.abs(x).max())
    with pytest.raises(OptionError, match="unknown ordering 'fastest'"):
        factorize(A, ordering="fastest")


@pytest.mark.parametrize("case", ["clamped", "free", "restarts", "odd"])
def test_two_threads_give_the_one_thread_results(monkeypatch, case):
    """The row-split products on a worker thread (forced on for small meshes) change only round-off."""
    from modaldef.eigen import lanczos

    monkeypatch.setattr(lanczos, "SPLIT_MIN_ROWS", 0)
    dims, n_modes = (BAR, 12) if case != "odd" else ((1.0, 0.5, 0.5, 4, 2, 2), 8)  # odd: 135 DOFs
    clamped = case == "clamped"
    K, M, R, _ = _problem(*dims, clamped)
    lam_ref, U_ref = _dense(*dims, clamped)
    kw = dict(rigid_basis=R, block_size=3 if case == "restarts" else None, max_basis=30 if case == "restarts" else None)
    out = {}
    for threads in (1, 2):
        monkeypatch.setattr(lanczos, "THREADS", threads)
        out[threads] = solve_modes(K, M, n_modes, **kw)
        _check_against_dense(out[threads], K, M, R, lam_ref, U_ref, n_modes)
    a, b = out[1], out[2]
    assert a.info["n_blocks"] == b.info["n_blocks"] and a.info["n_restarts"] == b.info["n_restarts"]
    if case == "restarts":
        assert b.info["n_restarts"] > 0
    np.testing.assert_allclose(b.eigenvalues, a.eigenvalues, rtol=1e-12)
    # Same vectors up to sign (the eigenvalues here are simple or come in clusters checked above).
    simple = [i for i in range(n_modes) if all(abs(lam_ref[i] - lam_ref[j]) > 1e-6 * lam_ref[i]
                                              for j in range(n_modes + 1) if j != i)]
    d = np.einsum("ij,ij->j", a.vectors[:, simple], M @ b.vectors[:, simple])
    np.testing.assert_allclose(np.abs(d), 1.0, atol=1e-9)


def test_row_halves_share_the_matrix_data():
    from modaldef.eigen.lanczos import _row_halves

    K, M, _, _ = _problem(*BAR, True)
    for h in (1, K.shape[0] // 2, K.shape[0] - 1):
        top, bot = _row_halves(K, h)
        assert np.shares_memory(top.data, K.data) and np.shares_memory(bot.data, K.data)
        x = np.random.default_rng(0).standard_normal((K.shape[0], 3))
        np.testing.assert_array_equal(np.vstack([top @ x, bot @ x]), K @ x)
