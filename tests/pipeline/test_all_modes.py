"""`precompute` with every mode of a small mesh (paper: with all modes, modal analysis is the
linear system exactly): the full set comes back, agrees with a dense solve of the assembled
(K, M), is M-orthonormal, survives culling and the model file, and the modal simulation's static
deflection is the direct solve of K d = f; one mode more is refused, naming the maximum."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse.linalg as spla

import modaldef
from modaldef.fem.assemble import assemble_mass, assemble_stiffness, reduce_dofs
from modaldef.mesh.shapes import box, make_shape

BEAM = "beam:1,0.1,0.1:4"                       # 5 x 2 x 2 nodes
CLAMP = [(-1.0, -1.0, -1.0, 1e-6, 1.0, 1.0)]    # the x = 0 face: 4 nodes
FREE_BOX = "box:1,0.5,0.4:3,2,2"                # 4 x 3 x 3 nodes


def _two_boxes():
    """Two disjoint free boxes as one mesh: 12 rigid modes (6 per component)."""
    a, b = box(1, 0.5, 0.5, 2, 1, 1), box(0.6, 0.6, 0.3, 1, 1, 1)
    return (np.vstack([a.nodes, b.nodes + [2.0, 0, 0]]), np.vstack([a.tets, b.tets + a.n_nodes]))


def _free_dofs(model):
    is_free = np.ones(3 * model.n_nodes, bool)
    is_free[(3 * model.fixed_nodes[:, None] + np.arange(3)).ravel()] = False
    return np.flatnonzero(is_free)


def _matrices(model):
    """K, M assembled again from the model's own mesh and materials (sparse, all DOFs)."""
    K = assemble_stiffness(model.rest_positions, model.tets, model.tet_young, model.tet_poisson)
    M = assemble_mass(model.rest_positions, model.tets, model.tet_density, model.mass_rule)
    return K, M


def _n_all(source, clamped: bool, n_components: int = 1) -> int:
    nodes = make_shape(source).nodes if isinstance(source, str) else source[0]
    n_dofs = 3 * len(nodes)
    if clamped:
        return n_dofs - 3 * int((nodes[:, 0] <= 1e-6).sum())
    return n_dofs - 6 * n_components


CASES = [("clamped-beam", BEAM, dict(fix_box=CLAMP), 0),
         ("free-box", FREE_BOX, dict(), 6),
         ("two-free-boxes", _two_boxes(), dict(), 12)]


@pytest.fixture(scope="module", params=CASES, ids=[c[0] for c in CASES])
def all_modes(request):
    name, src, opts, n_rigid = request.param
    n_all = _n_all(src, bool(opts), n_rigid // 6 or 1)
    model = modaldef.precompute(src, modes=n_all, min_resolution=0, **opts)
    return model, n_all, n_rigid


def test_every_mode_comes_back_and_matches_the_dense_solve(all_modes):
    model, n_all, n_rigid = all_modes
    assert model.n_modes == n_all and model.n_rigid_modes == n_rigid
    assert model.meta["culling"] == {"computed": n_all, "kept": n_all, "culled": []}
    assert model.meta["provenance"]["eigen"]["method"] == "dense"
    K, M = _matrices(model)
    free = _free_dofs(model)
    Kf, Mf = reduce_dofs(K, free).toarray(), reduce_dofs(M, free).toarray()
    lam_ref = sla.eigh(Kf, Mf, eigvals_only=True)
    assert len(lam_ref) == n_all + n_rigid
    # A free body's rigid modes are the zero eigenvalues of the whole (K, M); the rest are elastic.
    assert np.abs(lam_ref[:n_rigid]).max(initial=0) < 1e-8 * lam_ref[n_rigid]
    rel = np.abs(model.eigenvalues / lam_ref[n_rigid:] - 1)
    assert rel.max() < 1e-8, rel.max()
    print(f"{n_all} modes: eigenvalues vs dense eigh(K_ff, M_ff), max relative difference {rel.max():.1e}")
    W = model.modes
    Md = M.toarray()
    assert np.abs(W.T @ Md @ W - np.eye(n_all)).max() < 1e-10
    assert np.all(W[np.setdiff1d(np.arange(3 * model.n_nodes), free)] == 0.0), "fixed DOFs do not move"
    if n_rigid:
        R = model.rigid_modes
        assert np.abs(R.T @ Md @ W).max() < 1e-10, "no rigid motion in the elastic modes"
        assert np.abs(R.T @ Md @ R - np.eye(n_rigid)).max() < 1e-10
    # Every pair is an eigenpair of the full problem: K w = lambda M w on the free DOFs.
    r = np.linalg.norm(Kf @ W[free] - Mf @ W[free] * model.eigenvalues, axis=0)
    assert np.all(r <= 1e-9 * np.linalg.norm(Kf @ W[free], axis=0))


def test_one_mode_more_is_refused_naming_the_maximum(all_modes):
    model, n_all, n_rigid = all_modes
    src = {0: BEAM, 6: FREE_BOX, 12: _two_boxes()}[n_rigid]
    opts = dict(fix_box=CLAMP) if not n_rigid else {}
    with pytest.raises(modaldef.OptionError, match=f"asked for {n_all + 1} modes .*: ask for at most {n_all} modes"):
        modaldef.precompute(src, modes=n_all + 1, min_resolution=0, **opts)


def test_full_set_through_the_model_file(all_modes, tmp_path):
    model, n_all, _ = all_modes
    path = tmp_path / "all.npz"
    model.save(path)
    back = modaldef.load(path)
    assert back.n_modes == n_all
    np.testing.assert_array_equal(back.modes, model.modes)
    np.testing.assert_array_equal(back.eigenvalues, model.eigenvalues)
    np.testing.assert_array_equal(back.rigid_modes, model.rigid_modes)


def test_default_culling_of_the_full_set_is_reported():
    """Culling stays on by default: with the default min_resolution (1e-4 m) and a 100 N largest
    force, the stiff modes of the full set that no such force moves that far are culled as
    unobservable; each is recorded, and exactly the modes above the threshold are kept."""
    n_all = _n_all(BEAM, True)
    model = modaldef.precompute(BEAM, fix_box=CLAMP, modes=n_all, max_force=100.0)
    cul = model.meta["culling"]
    assert cul["computed"] == n_all and cul["kept"] == model.n_modes
    assert cul["kept"] + len(cul["culled"]) == n_all and len(cul["culled"]) > 0
    assert {c["reason"] for c in cul["culled"]} == {"unobservable"}
    full = modaldef.precompute(BEAM, fix_box=CLAMP, modes=n_all, min_resolution=0)
    reach = (full.modes.reshape(-1, 3, n_all) ** 2).sum(axis=1).max(axis=0) / full.eigenvalues * 100.0
    kept = np.flatnonzero(reach >= 1e-4)
    assert sorted(c["index"] for c in cul["culled"]) == np.flatnonzero(reach < 1e-4).tolist()
    np.testing.assert_allclose(model.eigenvalues, full.eigenvalues[kept], rtol=1e-10)


def test_all_modes_static_deflection_is_the_linear_system():
    """A force held on the free end of the clamped beam: at steady state the modal simulation with
    every mode is the direct solve K_ff d = f (W Lambda^-1 W^T = K_ff^-1 for the complete set); a
    truncated set is not."""
    n_all = _n_all(BEAM, True)
    model = modaldef.precompute(BEAM, fix_box=CLAMP, modes=n_all, min_resolution=0)
    K, _ = _matrices(model)
    free = _free_dofs(model)
    tip = np.flatnonzero(model.rest_positions[:, 0] > 1.0 - 1e-9)
    load = np.array([0.0, 0.002, -0.01])                        # [N] per tip node
    f = np.zeros((model.n_nodes, 3))
    f[tip] = load
    d_ref = np.zeros(3 * model.n_nodes)
    d_ref[free] = spla.spsolve(reduce_dofs(K, free).tocsc(), f.ravel()[free])

    def steady(n_active):
        # Exact oscillators: a long step is fine. Slowest decay e^(-gamma_1 t / 2), gamma_1 ~ 0.5 /s.
        sim = modaldef.Simulation(model, dt=100.0)
        sim.n_active_modes = n_active
        sim.hold_force(tip.tolist(), np.tile(load, (len(tip), 1)))
        sim.step(4)
        d = sim.displacements().ravel()
        sim.step(1)
        assert np.abs(sim.displacements().ravel() - d).max() <= 1e-14 * np.abs(d).max(), "at steady state"
        return np.linalg.norm(d - d_ref) / np.linalg.norm(d_ref)

    err_all = steady(n_all)
    assert err_all < 1e-6, err_all
    err_few = steady(6)
    assert err_few > 1e3 * err_all and err_few > 1e-4, (err_few, err_all)
    print(f"static deflection vs K d = f: all {n_all} modes {err_all:.1e}, lowest 6 modes {err_few:.1e}")
