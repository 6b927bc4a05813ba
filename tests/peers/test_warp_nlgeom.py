"""Modal warping against CalculiX NLGEOM (geometrically nonlinear statics) on the same cantilever.

The slender beam of tests/peers/test_calculix_static.py (1 x 0.05 x 0.05, 60 x 3 x 3 cubes of 6
tets, clamped at x = 0) carries a dead tip load along the cross-section diagonal, increased until
CalculiX's tip deflects 10, 20, 30 and 40 % of the length.  modaldef (30 modes) runs the same load
to rest (critically damped on the first mode) with the linear map and with warping; the tip
(traction-weighted mean of the tip face) is compared with CalculiX's.  Bars from the issue: warped
within 5 % of the length at every load, linear's error several times larger at 30-40 %; at 0.5 %
deflection warped equals linear to 1e-3 (relative, across the beam); a pure twist keeps the
tip's cross-section area (CalculiX and warped) while linear swells it; dragging the tip centre
to CalculiX's 30 % position meets it to 1e-6 L with the centreline within 5 % L of CalculiX's
and its length within 2 %.

TABLE (printed with -s) is the note's tip-error table.  ccx missing fails these tests (install
calculix-ccx) unless MODALDEF_SKIP_CALCULIX=1.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

import modaldef
from modaldef.export import calculix_static
from modaldef.runtime import Points

from .test_calculix import CLAMP_X0, require_ccx
from .test_calculix_static import DIRECTION, E, LENGTH, NU, SLENDER, elastica, tip_loads, tip_motion, tip_weights

N_MODES = 30
LOADS = (0.1, 0.2, 0.3, 0.4)          # CalculiX's tip deflection / L
CENTRE = (0.025, 0.025)                # the beam's axis (y, z)

pytestmark = pytest.mark.calculix


@pytest.fixture(scope="module")
def setup():
    require_ccx()
    m = modaldef.precompute(SLENDER, young=E, poisson=NU, density=1000.0, fix_box=CLAMP_X0, modes=N_MODES,
                            min_resolution=None, max_force=None)
    u1 = calculix_static(m, tip_loads(m.rest_positions, 1.0), nlgeom=False)
    v1, _ = tip_motion(m.rest_positions, u1)
    return m, v1


def load_for(deflection: float, v1: float) -> float:
    """The tip load [N] under which CalculiX's tip deflects `deflection` L (from the elastica at the
    mesh's own bending stiffness, alpha_eff = 3 v_linear / L; checked against ccx below)."""
    alpha = brentq(lambda a: elastica(a)[0] - deflection, 1e-6, 6.0)
    return alpha * LENGTH / (3.0 * v1)


def _rest(sim: modaldef.Simulation, max_steps: int = 4000, tol: float = 1e-10) -> None:
    """Step until the modal coordinates stop changing (tol relative over 5 steps; a warped drag
    is met to 1e-11 of the size each step, so its rest carries that much jitter)."""
    prev = None
    for _ in range(max_steps // 5):
        sim.step(5)
        z = sim.modal_state()[0]
        if prev is not None and np.abs(z - prev).max() <= tol * np.abs(z).max():
            return
        prev = z
    raise AssertionError("the beam did not come to rest")


def _sim(m, warp: bool) -> modaldef.Simulation:
    sim = modaldef.Simulation(m, dt=0.02, warp=warp)
    sim.damping = (0.0, 2.0 * np.sqrt(m.eigenvalues[0]))      # critical on the first mode
    return sim


def modaldef_static(m, loads_rows: np.ndarray, warp: bool) -> np.ndarray:
    """(n_nodes, 3) displacement at rest under the nodal loads (n, 4) rows (node, fx, fy, fz)."""
    sim = _sim(m, warp)
    sim.hold_force(Points.nodes(loads_rows[:, 0].astype(np.int64)), loads_rows[:, 1:])
    _rest(sim)
    return sim.displacements()


def _axis_points(m, xs) -> Points:
    """Embedded points on the beam's axis at abscissae xs."""
    X = m.rest_positions[m.tets]                                  # (t, 4, 3)
    tets, bary = [], []
    for x in xs:
        p = np.array([x, *CENTRE])
        T = np.transpose(X[:, 1:] - X[:, :1], (0, 2, 1))
        lam = np.linalg.solve(T, (p - X[:, 0])[..., None])[..., 0]
        b = np.column_stack([1 - lam.sum(1), lam])
        t = int(np.argmax(b.min(axis=1)))
        assert b[t].min() > -1e-9
        tets.append(t)
        bary.append(np.clip(b[t], 0, None) / np.clip(b[t], 0, None).sum())
    return Points.embedded(tets, np.array(bary))


def _embedded_displacement(m, pts: Points, u: np.ndarray) -> np.ndarray:
    return np.einsum("ka,kac->kc", pts.bary, u[m.tets[pts.ids]])


TABLE: list[str] = []


def test_warped_tip_follows_calculix_nlgeom_and_linear_does_not(setup):
    m, v1 = setup
    X = m.rest_positions
    errors = []
    for target in LOADS:
        P = load_for(target, v1)
        rows = tip_loads(X, P)
        ccx = tip_motion(X, calculix_static(m, rows, nlgeom=True))
        assert abs(ccx[0] - target) < 0.01                          # the load gives the deflection asked
        lin = tip_motion(X, modaldef_static(m, rows, warp=False))
        war = tip_motion(X, modaldef_static(m, rows, warp=True))
        e_lin, e_war = (float(np.hypot(a[0] - ccx[0], a[1] - ccx[1])) / LENGTH for a in (lin, war))
        errors.append((target, e_lin, e_war))
        TABLE.append(f"| {target:.0%} | {P:.4g} N | ({ccx[0]:.4f}, {ccx[1]:.4f}) | ({lin[0]:.4f}, {lin[1]:.4f}) "
                     f"{e_lin:.2%} | ({war[0]:.4f}, {war[1]:.4f}) {e_war:.2%} |")
    print("\n| deflection | load | CalculiX (v, u)/L | linear (v, u)/L, error | warped (v, u)/L, error |")
    print("\n".join(TABLE))
    for target, e_lin, e_war in errors:
        assert e_war < 0.05, (target, e_war)
    for target, e_lin, e_war in errors[2:]:                         # 30 % and 40 %
        assert e_lin > 3.0 * e_war, (target, e_lin, e_war)


def test_small_loads_warp_equals_linear_to_first_order(setup):
    m, v1 = setup
    X = m.rest_positions
    rows = tip_loads(X, load_for(0.005, v1))
    tip, w = tip_weights(X)
    lin = modaldef_static(m, rows, warp=False)
    war = modaldef_static(m, rows, warp=True)
    # the deflection across the beam (the pull-back along it is second order, not compared)
    across = lambda u: float((w @ u[tip]) @ DIRECTION)              # noqa: E731
    assert abs(across(war) - across(lin)) <= 1e-3 * abs(across(lin))


def _tip_face_area(m, u: np.ndarray) -> float:
    """Area of the tip face (x = L) after displacement u: the sum of its boundary triangles' areas."""
    from modaldef.mesh.embedding import boundary_faces

    faces = boundary_faces(m.tets)
    X = m.rest_positions
    on_tip = np.all(X[faces, 0] > LENGTH - 1e-9, axis=1)
    x = (X + u)[faces[on_tip]]
    return float(0.5 * np.linalg.norm(np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), axis=1).sum())


def test_a_twist_keeps_the_cross_section_like_calculix(setup):
    m, v1 = setup
    X = m.rest_positions
    tip, w = tip_weights(X)
    r = X[tip] - [LENGTH, *CENTRE]
    tangential = np.cross([1.0, 0.0, 0.0], r)                       # a couple about the axis
    # torque T = sum_i w_i |r_i|^2 s: scale for a tip twist of ~0.6 rad in the linear solve
    lin_unit = modaldef_static(m, np.column_stack([tip, tangential]), warp=False)
    angle1 = float(np.mean(np.cross(r, lin_unit[tip])[:, 0] / np.sum(r * r, axis=1).clip(1e-12)))
    rows = np.column_stack([tip, tangential * (0.6 / angle1)])
    area0 = _tip_face_area(m, np.zeros_like(X))
    change = {}
    for name, u in (("calculix", calculix_static(m, rows, nlgeom=True)),
                    ("linear", modaldef_static(m, rows, warp=False)),
                    ("warped", modaldef_static(m, rows, warp=True))):
        change[name] = _tip_face_area(m, u) / area0 - 1.0
    print(f"\ntip cross-section area change at ~0.6 rad twist: {change}")
    assert change["linear"] > 0.25                                  # linear swells (1 + 0.6^2 ~ 1.36)
    assert abs(change["calculix"]) < 0.03
    assert abs(change["warped"]) < 0.03
    assert abs(change["warped"]) < 0.1 * change["linear"]


def test_dragging_the_tip_to_calculix_keeps_the_centreline_and_its_length(setup):
    m, v1 = setup
    X = m.rest_positions
    P = load_for(0.3, v1)
    u_ccx = calculix_static(m, tip_loads(X, P), nlgeom=True)
    xs = np.linspace(0.0, LENGTH, 31)
    axis = _axis_points(m, xs)
    centre_ccx = axis.rest_positions(m) + _embedded_displacement(m, axis, u_ccx)
    tip = _axis_points(m, [LENGTH])
    target = centre_ccx[-1:]
    out = {}
    rest = tip.rest_positions(m)
    for warp in (False, True):
        sim = _sim(m, warp)
        c = sim.drag(tip, rest)
        for s in np.linspace(0.0, 1.0, 51)[1:]:            # dragged there over a second, then held
            c.move(rest + s * (target - rest))
            sim.step()
            assert c.error < 1e-9 * LENGTH                  # met at every step on the way
        _rest(sim)
        line = sim.point_positions(axis)
        miss = float(np.abs(sim.point_positions(tip) - target).max())
        gap = float(np.linalg.norm(line - centre_ccx, axis=1).max()) / LENGTH
        length = float(np.linalg.norm(np.diff(line, axis=0), axis=1).sum()) / LENGTH
        out[warp] = (miss, gap, length)
        assert c.error < 1e-6 * LENGTH
    print(f"\ndrag to CalculiX's 30 % tip: linear (miss, centreline gap/L, length/L) = {out[False]}, "
          f"warped = {out[True]}")
    miss, gap, length = out[True]
    assert miss < 1e-6 * LENGTH
    assert gap < 0.05
    assert abs(length - 1.0) < 0.02
    # (seen: warped gap 1.65 % L, length 0.9976 L; linear gap 1.77 % L, length 0.9994 L: with
    # the tip held where CalculiX has it, both shapes are close to CalculiX's; the warped one's
    # gap is the warped load case's own 1.4 % tip error at 30 %, test above)
