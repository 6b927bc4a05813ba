"""CalculiX static solves (C3D4, *STATIC) against modaldef's linear FEM and the Euler elastica.

* Linear (no NLGEOM): ccx's displacement equals modaldef's own K u = f (fixed DOFs eliminated,
  scipy spsolve) to the 7 digits ccx prints (bar: 1e-6 of the largest displacement).
* NLGEOM, tiny load: equals the linear solve to first order.
* NLGEOM, large tip load on a slender cantilever: the tip swings back along the beam and deflects
  less than linear, as the elastica of a tip-loaded cantilever (dead load; Bisshopp & Drucker
  1945) says.  Linear tets are stiff in bending, so the mesh's own linear deflection sets its
  bending stiffness: alpha_eff = P L^2 / EI_eff = 3 v_linear / L, and the elastica at alpha_eff is
  the reference (bar: 1 % of L; seen: <= 0.1 %).

ccx missing fails these tests (install calculix-ccx) unless MODALDEF_SKIP_CALCULIX=1.
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse.linalg as spla
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

import modaldef
from modaldef.errors import OptionError
from modaldef.export import CalculixError, calculix_static, read_displacements, run_ccx, write_static_inp
from modaldef.export.calculix import CCX_FIELD, _ccx_num
from modaldef.fem.assemble import assemble_stiffness, reduce_dofs
from modaldef.fem.fixed import nodes_in_boxes
from modaldef.mesh.shapes import make_shape

from .test_calculix import CLAMP_X0, require_ccx

E, NU = 1e6, 0.3
LENGTH = 1.0
SLENDER = "beam:1,0.05,0.05:60"  # 60 x 3 x 3 cubes, 6 tets each: 976 nodes, 3240 tets
# Load along the cross-section diagonal: the Kuhn tets map onto themselves under y <-> z, so the
# tip stays in the (x, d) plane (a load along y alone also bends the beam a little along z).
DIRECTION = np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0)


def elastica(alpha: float) -> tuple[float, float]:
    """Tip (deflection v/L, axial shortening u/L) of a cantilever under a dead transverse tip load,
    alpha = P L^2 / (E I): theta'' = -alpha cos(theta), theta(0) = 0, theta'(1) = 0, shot on the
    tip angle phi (theta'(0)^2 = 2 alpha sin(phi), the first integral)."""
    def shoot(phi: float):
        rhs = lambda s, y: [y[1], -alpha * np.cos(y[0]), np.cos(y[0]), np.sin(y[0])]  # noqa: E731
        return solve_ivp(rhs, (0.0, 1.0), [0.0, np.sqrt(2 * alpha * np.sin(phi)), 0.0, 0.0],
                         rtol=1e-11, atol=1e-12).y[:, -1]

    phi = brentq(lambda p: shoot(p)[1], 1e-9, np.pi / 2 - 1e-9, xtol=1e-13)
    end = shoot(phi)
    return float(end[3]), float(1.0 - end[2])


def tip_weights(nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nodes of the x = L face and their shares (sum 1) of a uniform traction (trapezoid rule on
    the structured face grid)."""
    tip = np.where(nodes[:, 0] > LENGTH - 1e-9)[0]

    def share(c: np.ndarray) -> np.ndarray:
        grid = np.unique(c)
        half = np.diff(grid) / 2.0
        w = np.zeros(len(grid))
        w[:-1] += half
        w[1:] += half
        return w[np.searchsorted(grid, c)]

    w = share(nodes[tip, 1]) * share(nodes[tip, 2])
    return tip, w / w.sum()


def tip_loads(nodes: np.ndarray, force: float, direction=DIRECTION) -> np.ndarray:
    """(n_tip, 4) load rows: a tip force of magnitude `force` [N] spread over the tip face."""
    tip, w = tip_weights(nodes)
    return np.column_stack([tip, force * w[:, None] * np.asarray(direction)[None]])


def tip_motion(nodes: np.ndarray, u: np.ndarray) -> tuple[float, float]:
    """(deflection along DIRECTION, axial displacement) of the tip face, traction-weighted."""
    tip, w = tip_weights(nodes)
    mean = w @ u[tip]
    return float(mean @ DIRECTION), float(mean[0])


def modaldef_linear(nodes, tets, young, poisson, fixed, loads) -> np.ndarray:
    """modaldef's full linear FEM solve K u = f, fixed DOFs eliminated."""
    K = assemble_stiffness(nodes, tets, young, poisson)
    f = np.zeros(3 * len(nodes))
    np.add.at(f.reshape(-1, 3), loads[:, 0].astype(np.int64), loads[:, 1:])
    free = np.setdiff1d(np.arange(3 * len(nodes)), (3 * np.asarray(fixed)[:, None] + np.arange(3)).ravel())
    u = np.zeros(3 * len(nodes))
    u[free] = spla.spsolve(reduce_dofs(K, free).tocsc(), f[free])
    return u.reshape(-1, 3)


def _max_rel(a: np.ndarray, ref: np.ndarray) -> float:
    return float(np.abs(a - ref).max() / np.abs(ref).max())


@pytest.fixture(scope="module")
def slender():
    """The slender beam (TetMesh), its clamped nodes and ccx's linear tip deflection per newton."""
    require_ccx()
    mesh = make_shape(SLENDER)
    fixed = nodes_in_boxes(mesh.nodes, CLAMP_X0)
    u1 = calculix_static(mesh, tip_loads(mesh.nodes, 1.0), nlgeom=False, young=E, poisson=NU, fixed_nodes=fixed)
    v1, _ = tip_motion(mesh.nodes, u1)
    return mesh, fixed, v1


@pytest.mark.calculix
def test_linear_static_matches_modaldef_fem(tmp_path):
    """The clamped beam model, linear: ccx == modaldef's K u = f to ccx's printed digits."""
    require_ccx()
    model = modaldef.precompute("beam:1,0.1,0.1:12", young=E, poisson=NU, density=1000.0, fix_box=CLAMP_X0,
                                modes=20, min_resolution=None, max_force=None, mass="onepoint")
    nodes = model.rest_positions
    loads = tip_loads(nodes, 0.5, direction=[0.0, 0.6, 0.8])
    u_ccx = calculix_static(model, loads, nlgeom=False, workdir=tmp_path)
    u_ref = modaldef_linear(nodes, model.tets, model.tet_young, model.tet_poisson, model.fixed_nodes, loads)
    err = _max_rel(u_ccx, u_ref)
    print(f"linear beam:1,0.1,0.1:12 ({model.n_nodes} nodes): max |u_ccx - u_modaldef| / max |u| = {err:.2e}")
    assert np.all(u_ccx[model.fixed_nodes] == 0.0)
    assert err < 1e-6, f"ccx and modaldef linear static solves differ by {err:.2e} of the largest displacement"
    # The comparison discriminates: a 1 % different Poisson ratio shows far above the bar.
    u_off = modaldef_linear(nodes, model.tets, model.tet_young, 1.01 * model.tet_poisson, model.fixed_nodes, loads)
    assert _max_rel(u_ccx, u_off) > 1e-4


@pytest.mark.calculix
def test_linear_static_slender_mesh_and_deck(slender, tmp_path):
    """The slender mesh (tuple source, 20-character fields with long load values) agrees too."""
    mesh, fixed, v1 = slender
    loads = tip_loads(mesh.nodes, 1e-3)
    u_ccx = calculix_static((mesh.nodes, mesh.tets), loads, nlgeom=False, young=E, poisson=NU,
                            fixed_nodes=fixed, workdir=tmp_path)
    err = _max_rel(u_ccx, modaldef_linear(mesh.nodes, mesh.tets, E, NU, fixed, loads))
    print(f"linear {SLENDER} ({mesh.n_nodes} nodes): max relative error vs modaldef {err:.2e}; "
          f"tip deflection {v1:.6g} m/N (Euler-Bernoulli {LENGTH ** 3 / (3 * E * 0.05 ** 4 / 12):.6g})")
    assert err < 1e-6
    assert abs(tip_motion(mesh.nodes, u_ccx)[0] - 1e-3 * v1) < 1e-6 * abs(1e-3 * v1)  # linear in the load
    deck = (tmp_path / "static.inp").read_text()
    numbers = [f for line in deck.splitlines() if not line.startswith("*") for f in line.split(",")]
    assert max(len(f.strip()) for f in numbers) <= CCX_FIELD


@pytest.mark.calculix
def test_nlgeom_tiny_load_is_linear(slender):
    mesh, fixed, v1 = slender
    force = 1e-3 * LENGTH / v1  # linear tip deflection 1e-3 L
    u = calculix_static(mesh, tip_loads(mesh.nodes, force), nlgeom=True, young=E, poisson=NU,
                        fixed_nodes=fixed, increment=1.0)
    v, ax = tip_motion(mesh.nodes, u)
    rel = abs(v - force * v1) / abs(force * v1)
    print(f"NLGEOM tiny load: tip deflection {v:.7g} vs linear {force * v1:.7g} (relative {rel:.1e}), "
          f"axial {ax:.2e}")
    assert rel < 1e-3
    assert abs(ax) < 1e-3 * abs(v)  # second order


@pytest.mark.calculix
@pytest.mark.parametrize("v_linear", [0.4, 2.0 / 3.0])
def test_nlgeom_large_tip_load_follows_elastica(slender, v_linear):
    """Linear tip deflection 0.4 L (alpha_eff 1.2) and 2/3 L (alpha_eff 2)."""
    mesh, fixed, v1 = slender
    force = v_linear * LENGTH / v1
    alpha = 3.0 * v_linear  # v_linear = P L^3 / (3 EI_eff)
    u = calculix_static(mesh, tip_loads(mesh.nodes, force), nlgeom=True, young=E, poisson=NU, fixed_nodes=fixed)
    v, ax = tip_motion(mesh.nodes, u)
    v_e, u_e = elastica(alpha)
    print(f"NLGEOM alpha_eff {alpha:.3f} (P = {force:.4g} N): ccx tip v/L {v / LENGTH:.4f}, u/L {ax / LENGTH:.4f}; "
          f"elastica v/L {v_e:.4f}, u/L {-u_e:.4f}; linear v/L {v_linear:.4f}")
    assert ax < 0, "the tip must move back along the beam"
    assert v < v_linear * LENGTH, "the nonlinear deflection must be smaller than the linear one"
    if v_linear == 0.4:
        assert 0.05 * LENGTH < -ax < 0.15 * LENGTH
    assert abs(v / LENGTH - v_e) < 0.01 and abs(-ax / LENGTH - u_e) < 0.01


def test_elastica_reference_matches_bisshopp_drucker():
    for alpha, v, u in ((1.0, 0.302, 0.056), (2.0, 0.493, 0.160)):
        v_e, u_e = elastica(alpha)
        assert abs(v_e - v) < 1e-3 and abs(u_e - u) < 1e-3, (alpha, v_e, u_e)
    v_e, u_e = elastica(1e-3)
    assert abs(v_e - 1e-3 / 3) < 1e-8  # the linear limit: v = alpha / 3


@pytest.mark.calculix
def test_nonconvergence_raises_with_log_tail(tmp_path):
    """A huge load in one increment with no room to cut back: ccx gives up, CalculixError says why."""
    require_ccx()
    mesh = make_shape("beam:1,0.1,0.1:12")
    fixed = nodes_in_boxes(mesh.nodes, CLAMP_X0)
    with pytest.raises(CalculixError, match="increment size smaller than minimum|too many cutbacks"):
        calculix_static(mesh, tip_loads(mesh.nodes, 1000.0), young=E, poisson=NU, fixed_nodes=fixed,
                        increment=1.0, min_increment=1.0, workdir=tmp_path)


def _tiny():
    nodes = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], float)
    tets = np.array([[0, 1, 2, 3], [1, 2, 3, 4]])
    return nodes, tets


def test_write_static_inp_deck(tmp_path):
    nodes, tets = _tiny()
    nodes[4, 0] = -1.2345678901234567e-17  # repr 23 characters: must be shortened for ccx
    loads = np.array([[4, 0.0, 1.1048543456039805e-05, 0.0], [3, 0.0, 0.0, -2.0], [4, 0.5, 0.0, 0.0],
                      [4, 0.0, 1.0, 0.0]])
    text = write_static_inp(tmp_path / "s.inp", nodes, tets, 1e6, 0.3, None, [0, 1, 2], loads).read_text()
    assert "*DENSITY" not in text and "*BOUNDARY\n1, 1, 3\n2, 1, 3\n3, 1, 3\n" in text
    assert "*STEP, NLGEOM, INC=1000\n*STATIC\n0.05, 1.0, 1e-05, 0.05\n" in text
    # One line per nonzero component, 1-based ids, rows on one node summed.
    assert "*CLOAD\n4, 3, -2.0\n5, 1, 0.5\n5, 2, 1.0000110485434561\n*NODE PRINT, NSET=NALL" in text
    assert "\nU\n*END STEP\n" in text
    assert "\n5, -1.2345678901235e-17, 1.0, 1.0\n" in text  # 14 digits fit the 20 characters
    lin = write_static_inp(tmp_path / "l.inp", nodes, tets, 1e6, 0.3, 1000.0, [0, 1, 2], loads, nlgeom=False,
                           increment=0.25, min_increment=0.01, max_increments=7).read_text()
    assert "*STEP, INC=7\n*STATIC\n0.25, 1.0, 0.01, 0.25\n" in lin and "*DENSITY\n1000.0\n" in lin


def test_ccx_numbers_fit_twenty_characters():
    rng = np.random.default_rng(1)
    xs = np.concatenate([rng.standard_normal(200) * 10.0 ** rng.integers(-300, 300, 200),
                         [1.1048543456039805e-05, -2.7755575615628914e-17, 1 / 3, 1e6, -0.0041666666666666666]])
    for x in xs:
        s = _ccx_num(x)
        assert len(s) <= CCX_FIELD and abs(float(s) - x) <= 5e-13 * abs(x), (x, s)
    assert _ccx_num(0.1) == "0.1" and _ccx_num(1e6) == "1000000.0"


@pytest.mark.parametrize("loads, match", [
    (np.zeros((3, 3)), r"shape \(n_loaded, 4\)"),
    (np.array([4, 0.0, 1.0, 0.0]), r"shape \(n_loaded, 4\)"),
    (np.zeros((0, 4)), "empty"),
    (np.array([[5, 0.0, 1.0, 0.0]]), r"node ids 5 are out of range \(mesh has 5 nodes"),
    (np.array([[-1, 0.0, 1.0, 0.0]]), "node ids -1 are out of range"),
    (np.array([[4.5, 0.0, 1.0, 0.0]]), "must be integers"),
    (np.array([[4, 0.0, np.nan, 0.0]]), "not finite in rows 0"),
    (np.array([[3, 0.0, 1.0, 0.0], [4, np.inf, 0.0, 0.0]]), "not finite in rows 1"),
    (np.array([[4, 0.0, 0.0, 0.0]]), "all zero"),
    ([["a", 1, 2, 3]], "must be numbers"),
])
def test_bad_loads_raise(tmp_path, loads, match):
    nodes, tets = _tiny()
    with pytest.raises(OptionError, match=match):
        write_static_inp(tmp_path / "s.inp", nodes, tets, 1e6, 0.3, None, [0, 1, 2], loads)
    with pytest.raises(OptionError, match=match):
        calculix_static((nodes, tets), loads, young=1e6, poisson=0.3, fixed_nodes=[0, 1, 2], workdir=tmp_path,
                        executable="true")  # checked before ccx would run


def test_bad_static_options_raise(tmp_path):
    nodes, tets = _tiny()
    ok = np.array([[4, 0.0, 1.0, 0.0]])
    cases = [(dict(fixed_nodes=[]), "needs fixed nodes"),
             (dict(increment=0.0), r"increment must be in \(0, 1\]"),
             (dict(increment=1.5), r"increment must be in \(0, 1\]"),
             (dict(min_increment=0.1), "min_increment must be in"),
             (dict(max_increments=0), "max_increments must be a positive integer"),
             (dict(max_increments=10), "cannot reach the full load")]
    for kw, match in cases:
        args = dict(fixed_nodes=[0, 1, 2]) | kw
        with pytest.raises(OptionError, match=match):
            write_static_inp(tmp_path / "s.inp", nodes, tets, 1e6, 0.3, None, args.pop("fixed_nodes"), ok, **args)
    with pytest.raises(OptionError, match="needs young= and poisson="):
        calculix_static((nodes, tets), ok, fixed_nodes=[0, 1, 2], executable="true")
    with pytest.raises(OptionError, match="ModalModel, a TetMesh or"):
        calculix_static(nodes, ok, young=1e6, poisson=0.3, fixed_nodes=[0, 1, 2], executable="true")
    with pytest.raises(CalculixError, match="calculix-ccx"):
        calculix_static((nodes, tets), ok, young=1e6, poisson=0.3, fixed_nodes=[0, 1, 2],
                        executable="ccx-not-installed-here")


@pytest.mark.calculix
def test_run_ccx_expect(tmp_path):
    """run_ccx keeps insisting on eigenvalues by default; expect='displacements' fits a static deck."""
    require_ccx()
    nodes, tets = _tiny()
    deck = write_static_inp(tmp_path / "s.inp", nodes, tets, 1e6, 0.3, None, [0, 1, 2], [[4, 0.0, 0.0, 1.0]],
                            nlgeom=False)
    with pytest.raises(CalculixError, match="no eigenvalue table"):
        run_ccx(deck)
    run = run_ccx(deck, expect="displacements")
    u = read_displacements(run.dat_path, len(nodes))
    assert u.shape == (5, 3) and np.all(u[:3] == 0) and u[4, 2] > 0
    with pytest.raises(OptionError, match="expect must be one of"):
        run_ccx(deck, expect="stresses")


def test_read_displacements_checks_the_table(tmp_path):
    dat = tmp_path / "job.dat"
    table = "\n displacements (vx,vy,vz) for set NALL and time  {t}\n\n" \
            "         1  0.000000E+00  0.000000E+00  0.000000E+00\n" \
            "         2  1.234567E-03 -2.000000E-04  3.000000E+00\n\n"
    dat.write_text(table.format(t="0.5000000E+00") + table.format(t="0.1000000E+01"))
    np.testing.assert_array_equal(read_displacements(dat, 2), [[0, 0, 0], [1.234567e-3, -2e-4, 3.0]])
    with pytest.raises(CalculixError, match="expected ids 1..3"):
        read_displacements(dat, 3)
    dat.write_text(table.format(t="0.5000000E+00"))
    with pytest.raises(CalculixError, match="at time 0.5, not 1"):
        read_displacements(dat, 2)
    assert read_displacements(dat, 2, at_time=None).shape == (2, 3)
    dat.write_text("nothing\n")
    with pytest.raises(CalculixError, match="has no 'displacements"):
        read_displacements(dat, 2)
