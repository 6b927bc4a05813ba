"""Modal models of every fixture: orthonormality, residuals, rigid modes, convergence, scaling laws."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

import modaldef
from modaldef.fem.assemble import assemble_mass, assemble_stiffness
from modaldef.fem.element import tet_volumes
from modaldef.mesh.shapes import box, make_shape

CLAMP_X0 = [(-1.0, -1.0, -1.0, 1e-9, 1.0, 1.0)]

# (name, source, precompute options): anchored and free, every built-in shape, every mass rule.
FIXTURES = [
    ("box-clamped", "box:1,0.5,0.4:6,3,3", dict(fix_box=CLAMP_X0)),
    ("box-free", "box:1,0.5,0.4:6,3,3", dict()),
    ("beam-lumped", "beam:1,0.1,0.1:16", dict(fix_box=CLAMP_X0, mass="lumped")),
    ("sheet-onepoint", "sheet:1,1,0.02:8,8", dict(fix_box=CLAMP_X0, mass="onepoint")),
    ("sphere-free", "sphere:0.5:6", dict()),
    ("blob-embedded-free", "blob:0.6:3", dict(embed=True, lattice=8)),
    ("blob-embedded-anchored", "blob:0.6:3", dict(embed=True, lattice=8, fix_box=[(-1, -1, -1, 1, 1, -0.06)])),
]


@pytest.fixture(scope="module", params=FIXTURES, ids=[f[0] for f in FIXTURES])
def fixture_model(request):
    name, src, opts = request.param
    return modaldef.precompute(src, modes=12, min_resolution=None, **opts)


def test_modes_are_m_orthonormal_with_small_residuals(fixture_model):
    m = fixture_model
    K, M = m.stiffness_matrix(), m.mass_matrix()
    W = m.modes
    np.testing.assert_allclose(W.T @ (M @ W), np.eye(m.n_modes), atol=1e-10)
    np.testing.assert_allclose(W.T @ (K @ W), np.diag(m.eigenvalues), atol=1e-9 * m.eigenvalues.max())
    # Residual on the free DOFs (fixed DOFs carry the support reactions).
    free = np.ones(3 * m.n_nodes, bool)
    free[(3 * m.fixed_nodes[:, None] + np.arange(3)).ravel()] = False
    KW, MW = (K @ W)[free], (M @ W)[free]
    r = np.linalg.norm(KW - MW * m.eigenvalues, axis=0) / (
        np.linalg.norm(KW, axis=0) + m.eigenvalues * np.linalg.norm(MW, axis=0))
    assert r.max() < 1e-8
    np.testing.assert_allclose(m.residuals, r, atol=1e-9)        # the stored residuals are the real ones
    assert np.all(np.diff(m.eigenvalues) >= -1e-12 * m.eigenvalues.max())
    assert m.eigenvalues.min() > 0
    if len(m.fixed_nodes):
        rows = (3 * m.fixed_nodes[:, None] + np.arange(3)).ravel()
        assert np.all(m.modes[rows] == 0.0)


def test_rigid_modes_of_free_bodies(fixture_model):
    m = fixture_model
    if not m.is_free:
        assert m.n_rigid_modes == 0
        return
    K, M = m.stiffness_matrix(), m.mass_matrix()
    R = m.rigid_modes
    assert R.shape[1] == 6 * len(np.unique(m.node_component))
    np.testing.assert_allclose(R.T @ (M @ R), np.eye(R.shape[1]), atol=1e-10)
    assert abs(K @ R).max() < 1e-9 * abs(K).max() * abs(R).max()
    np.testing.assert_allclose(R.T @ (M @ m.modes), 0, atol=1e-9)   # elastic modes carry no rigid motion


def test_mass_properties(fixture_model):
    m = fixture_model
    M = m.mass_matrix()
    t = np.tile(np.eye(3), (m.n_nodes, 1))
    np.testing.assert_allclose(t.T @ (M @ t), m.mass * np.eye(3), rtol=1e-12)
    vol = tet_volumes(m.rest_positions, m.tets)
    assert m.volume == pytest.approx(vol.sum(), rel=1e-13)
    assert m.mass == pytest.approx((m.tet_density * vol).sum(), rel=1e-13)
    com = (M @ np.tile(np.eye(3), (m.n_nodes, 1))).T @ m.rest_positions.ravel() / m.mass   # M-weighted mean
    np.testing.assert_allclose(com, m.center_of_mass, atol=1e-12 * np.ptp(m.rest_positions))


def test_free_body_has_exactly_six_zero_eigenvalues_dense():
    mesh = box(1.0, 0.6, 0.4, 3, 2, 2)
    K = assemble_stiffness(mesh.nodes, mesh.tets, 1e6, 0.3).toarray()
    M = assemble_mass(mesh.nodes, mesh.tets, 1000.0).toarray()
    w = sla.eigh(K, M, eigvals_only=True)
    assert (np.abs(w) < 1e-8 * w.max()).sum() == 6
    m = modaldef.precompute(mesh, young=1e6, poisson=0.3, modes=10, min_resolution=None)
    np.testing.assert_allclose(m.eigenvalues, w[6:16], rtol=1e-9)
    assert m.n_rigid_modes == 6


def test_box_inertia_closed_form():
    m = modaldef.precompute("box:1,0.5,0.25:4,2,2", modes=2, density=800.0, min_resolution=None)
    a, b, c = 1.0, 0.5, 0.25
    mass = 800.0 * a * b * c
    assert m.mass == pytest.approx(mass, rel=1e-13)
    np.testing.assert_allclose(m.center_of_mass, [0.5, 0.25, 0.125], atol=1e-14)
    np.testing.assert_allclose(m.inertia, mass / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b]),
                               rtol=1e-12, atol=1e-14 * mass)


def test_material_scaling_laws():
    base = modaldef.precompute("box:1,0.3,0.3:5,2,2", fix_box=CLAMP_X0, modes=6, min_resolution=None)
    stiff = modaldef.precompute("box:1,0.3,0.3:5,2,2", fix_box=CLAMP_X0, modes=6, young=2e6, min_resolution=None)
    heavy = modaldef.precompute("box:1,0.3,0.3:5,2,2", fix_box=CLAMP_X0, modes=6, density=4000.0, min_resolution=None)
    np.testing.assert_allclose(stiff.eigenvalues, 2 * base.eigenvalues, rtol=1e-10)
    np.testing.assert_allclose(heavy.eigenvalues, base.eigenvalues / 4, rtol=1e-10)


def test_material_regions_stiffen_the_selected_tets():
    src = "box:1,0.2,0.2:10,2,2"
    soft = modaldef.precompute(src, fix_box=CLAMP_X0, modes=4, min_resolution=None)
    spec = {"region": [{"box": [0.5, -1, -1, 2, 1, 1], "young": 1e8}]}
    mixed = modaldef.precompute(src, fix_box=CLAMP_X0, modes=4, materials=spec, min_resolution=None)
    sel = mixed.rest_positions[mixed.tets].mean(axis=1)[:, 0] >= 0.5
    assert np.all(mixed.tet_young[sel] == 1e8) and np.all(mixed.tet_young[~sel] == 1e6)
    assert np.all(mixed.eigenvalues > soft.eigenvalues)
    # an outer half 100x stiffer cannot raise frequencies by more than 10x
    assert np.all(mixed.frequencies_hz < 10 * soft.frequencies_hz)


def test_repeated_eigenvalues_of_a_symmetric_cube_form_full_eigenspaces():
    m = modaldef.precompute("box:1,1,1:3,3,3", modes=12, poisson=0.3, min_resolution=None)
    K = assemble_stiffness(m.rest_positions, m.tets, 1e6, 0.3).toarray()
    M = assemble_mass(m.rest_positions, m.tets, 1000.0).toarray()
    w = sla.eigh(K, M, eigvals_only=True)[6:18]
    np.testing.assert_allclose(m.eigenvalues, w, rtol=1e-9)


def test_cantilever_converges_to_euler_bernoulli():
    E, rho, L, h = 1e6, 1000.0, 1.0, 0.1
    f_eb = 1.8751040687**2 / (2 * np.pi) * np.sqrt(E * h**4 / 12 / (rho * h * h)) / L**2
    errs = []
    for n in (10, 20, 40, 80):
        m = modaldef.precompute(f"beam:{L},{h},{h}:{n}", fix_box=CLAMP_X0, modes=1, young=E, poisson=0.0,
                                density=rho, min_resolution=None)
        errs.append(m.frequencies_hz[0] / f_eb - 1)
    errs = np.array(errs)
    assert np.all(errs > 0)                           # linear tets are too stiff: convergence from above
    assert np.all(np.diff(errs) < 0)
    order = np.log2(errs[:-1] / errs[1:])
    assert order[-1] > 1.5                            # ~second order in h
    assert errs[-1] < 0.02


def test_embedding_reproduces_affine_fields_exactly():
    rng = np.random.default_rng(3)
    A, b = rng.normal(size=(3, 3)) * 0.01, rng.normal(size=3) * 0.01
    for src, opts in [("blob:0.6:3", dict(embed=True, lattice=6)), ("sphere:0.5:5", dict()),
                      ("box:1,1,1:2,2,2", dict(embed=True, lattice=5))]:
        m = modaldef.precompute(src, modes=3, min_resolution=None, **opts)
        d = (m.rest_positions @ A.T + b).ravel()
        u = (m.render_matrix() @ d).reshape(-1, 3)
        np.testing.assert_allclose(u, m.render_vertices @ A.T + b, atol=1e-13)
        # and the rest shape itself is reproduced
        x = (m.render_matrix() @ m.rest_positions.ravel()).reshape(-1, 3)
        np.testing.assert_allclose(x, m.render_vertices, atol=1e-12)


def test_embedding_keeps_the_users_surface():
    surf = make_shape("blob:0.6:3")
    m = modaldef.precompute(surf, embed=True, lattice=6, modes=3, min_resolution=None)
    np.testing.assert_array_equal(m.render_vertices, surf.vertices)
    np.testing.assert_array_equal(m.render_faces, surf.faces)
    assert np.all(m.render_bary.min(axis=1) > -1e-9)       # every vertex inside its lattice tet


def test_culling_records_reasons():
    src = "beam:1,0.1,0.1:10"
    m = modaldef.precompute(src, fix_box=CLAMP_X0, modes=10, fps=10.0, min_resolution=None)
    cul = m.meta["culling"]
    assert all(c["reason"] == "aliasing" for c in cul["culled"])
    assert all(f <= 5.0 for f in m.frequencies_hz) and len(cul["culled"]) == 10 - m.n_modes > 0
    full = modaldef.precompute(src, fix_box=CLAMP_X0, modes=10, min_resolution=None)
    amp2 = (full.modes.reshape(-1, 3, 10) ** 2).sum(axis=1).max(axis=0)
    reach = amp2 / full.eigenvalues                      # metres per newton, per mode
    res = float(np.sqrt(reach.max() * reach.min()))      # keeps some, culls some
    m2 = modaldef.precompute(src, fix_box=CLAMP_X0, modes=10, max_force=1.0, min_resolution=res)
    reasons = {c["reason"] for c in m2.meta["culling"]["culled"]}
    assert reasons == {"unobservable"} and 0 < m2.n_modes < 10
    np.testing.assert_allclose(np.sort(np.concatenate([m2.eigenvalues, [c["eigenvalue"] for c in m2.meta["culling"]["culled"]]])),
                               full.eigenvalues, rtol=1e-10)
    np.testing.assert_allclose(m2.eigenvalues, full.eigenvalues[reach >= res], rtol=1e-10)
    with pytest.raises(modaldef.OptionError, match="all 10 modes were culled"):
        modaldef.precompute(src, fix_box=CLAMP_X0, modes=10, max_force=1e-9, min_resolution=1.0)
