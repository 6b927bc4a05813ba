"""Modal warping (runtime/warp.py): the map, its derivatives, the rotation fields, and Simulation(warp=True).

References used here are independent of the code under test: the mean rotation is integrated from
scipy's matrix exponential (Gauss-Legendre in s), derivatives are central differences, the
rotation field of a rigid rotation is that rotation, and a pure twist must move points on arcs.
The comparison with CalculiX NLGEOM (large deflection) is in tests/peers/test_warp_nlgeom.py.
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

import modaldef
from modaldef.errors import OptionError
from modaldef.runtime import Points
from modaldef.runtime.warp import (rotation_field, warp, warp_jacobians, warp_pullback, warp_render, warp_tangent,
                                   warped_targets)

RNG = np.random.default_rng(7)
SHAPES = ["beam:1,0.1,0.1:8", "box:1,0.6,0.4:3,2,2", "sphere:0.5:3"]


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def mean_rotation(theta):
    """int_0^1 exp(s [theta]x) ds by 20-point Gauss-Legendre (exact to round-off for |theta| <~ 4)."""
    s, w = np.polynomial.legendre.leggauss(20)
    s, w = 0.5 * (s + 1), 0.5 * w
    return sum(wi * sla.expm(si * _skew(theta)) for si, wi in zip(s, w))


@pytest.mark.parametrize("scale", [0.0, 1e-9, 1e-3, 0.049, 0.051, 0.3, 1.0, 2.5])
def test_warp_is_the_mean_rotation_of_the_path(scale):
    theta = RNG.normal(size=(6, 3))
    theta *= scale / np.linalg.norm(theta, axis=1, keepdims=True)
    u = RNG.normal(size=(6, 3))
    want = np.stack([mean_rotation(t) @ ui for t, ui in zip(theta, u)])
    np.testing.assert_allclose(warp(u, theta), want, rtol=0, atol=2e-15 * 6)


def test_float32_render_warp_matches_the_float64_map():
    n = 5000
    theta = (RNG.normal(size=(n, 3)) * RNG.uniform(0, 1.2, size=(n, 1))).astype(np.float32)
    theta[:100] *= 1e-4
    theta[100:110] *= 3.0                                       # beyond the polynomials: exact
    u = RNG.normal(size=(n, 3)).astype(np.float32)
    out = np.ones((n, 3), np.float32)
    ut = np.ascontiguousarray(np.concatenate([u.T, theta.T]))
    warp_render(ut, out, np.empty((6, n), np.float32))
    want = 1.0 + warp(u.astype(float), theta.astype(float))
    err = np.abs(out - want).max(axis=1) / np.linalg.norm(u, axis=1)
    assert err.max() < 1e-6


@pytest.mark.parametrize("scale", [0.0, 1e-5, 9e-3, 0.011, 0.3, 1.0, 2.5])   # both sides of the series switches
def test_compiled_kernels_are_the_numpy_maps(scale):
    # runtime/_warp_kernels.py (numba) against the numpy reference, map by map, to round-off
    from modaldef.runtime import warp as W

    if W.kernels() is None:
        pytest.skip("numba is not installed: only the numpy maps run")
    k = 40
    u, du, f = (RNG.normal(size=(k, 3)) for _ in range(3))
    theta, dtheta = (RNG.normal(size=(k, 3)) * scale for _ in range(2))
    pairs = [(W.warp(u, theta), W._warp_numpy(u, theta)),
             (W.warp_tangent(u, theta, du, dtheta), W._warp_tangent_numpy(u, theta, du, dtheta))]
    pairs += list(zip(W.warp_pullback(u, theta, f), W._warp_pullback_numpy(u, theta, f)))
    pairs += list(zip(W.warp_jacobians(u, theta), W._warp_jacobians_numpy(u, theta)))
    for got, want in pairs:
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, rtol=0, atol=4e-16 * max(1.0, float(np.abs(want).max())))
    # leading axes are kept
    assert W.warp(u.reshape(4, 10, 3), theta.reshape(4, 10, 3)).shape == (4, 10, 3)
    n = 3000
    ut = np.ascontiguousarray(np.concatenate([u.T.repeat(75, 1), theta.T.repeat(75, 1)]).astype(np.float32))
    outs = [np.ones((n, 3), np.float32) for _ in range(2)]
    W.warp_render(ut, outs[0], np.empty((6, n), np.float32))
    W._warp_render_numpy(ut, outs[1], np.empty((6, n), np.float32))
    np.testing.assert_allclose(outs[0], outs[1], rtol=0, atol=2e-6 * max(1.0, float(np.abs(outs[1]).max())))


def test_a_warped_drag_is_the_same_with_either_kernels(beam, monkeypatch):
    from modaldef.runtime import warp as W

    if W.kernels() is None:
        pytest.skip("numba is not installed: only the numpy maps run")
    runs = []
    for kind in ("numba", "numpy"):
        monkeypatch.setattr(modaldef._compiled, "KERNELS", kind)
        sim = modaldef.Simulation(beam, dt=1e-3, warp=True)
        tip = Points.nodes([_tip(beam)])
        h = sim.drag(tip, sim.point_positions(tip))
        for k in range(40):                     # up by 0.3 L and sideways: turned by ~0.5 rad
            h.move(beam.rest_positions[tip.ids] + [0.0, 0.005 * k, 0.3 * np.sin(0.04 * k)])
            sim.step()
        assert not sim._stage.warp_info["linear"] and sim.constraint_report().feasible   # met warped
        runs.append((sim.modal_state()[0], sim.surface_positions().copy()))
    np.testing.assert_allclose(runs[0][0], runs[1][0], rtol=0, atol=1e-12 * np.abs(runs[1][0]).max())
    np.testing.assert_allclose(runs[0][1], runs[1][1], rtol=0, atol=1e-6)


def test_a_twist_moves_points_on_arcs():
    # u = theta x r about the x axis (the twist of a cross-section): warped, |r| is kept exactly
    angle = np.linspace(-2.0, 2.0, 9)
    theta = np.stack([angle, 0 * angle, 0 * angle], axis=1)
    r = np.column_stack([np.zeros(9), RNG.normal(size=(9, 2))])
    x = r + warp(np.cross(theta, r), theta)
    np.testing.assert_allclose(np.linalg.norm(x, axis=1), np.linalg.norm(r, axis=1), rtol=1e-14)
    lin = r + np.cross(theta, r)
    assert np.all(np.linalg.norm(lin, axis=1) >= np.linalg.norm(r, axis=1))    # linear swells


@pytest.mark.parametrize("scale", [1e-5, 0.03, 0.7, 2.0])
def test_derivatives_match_central_differences(scale):
    k = 7
    u, du, dth, f = (RNG.normal(size=(k, 3)) for _ in range(4))
    theta = RNG.normal(size=(k, 3))
    theta *= scale / np.linalg.norm(theta, axis=1, keepdims=True)
    h = 1e-6
    fd = (warp(u + h * du, theta + h * dth) - warp(u - h * du, theta - h * dth)) / (2 * h)
    x, Rt, D = warp_jacobians(u, theta)
    np.testing.assert_allclose(x, warp(u, theta), atol=1e-15)
    lin = np.einsum("kij,kj->ki", Rt, du) + np.einsum("kij,kj->ki", D, dth)
    np.testing.assert_allclose(lin, fd, atol=1e-8)
    np.testing.assert_allclose(warp_tangent(u, theta, du, dth), lin, atol=1e-13)
    # virtual work: the pulled-back force does the work f . dx on (du, dtheta)
    f_u, f_t = warp_pullback(u, theta, f)
    np.testing.assert_allclose(np.sum(f_u * du + f_t * dth, axis=1), np.sum(f * lin, axis=1), atol=1e-13)


@pytest.mark.parametrize("shape", SHAPES)
def test_rotation_field_of_rigid_motions_is_the_rotation(shape):
    m = modaldef.mesh.shapes.make_shape(shape)
    omega = RNG.normal(size=(3, 2))
    disp = np.stack([np.cross(w, m.nodes).reshape(-1) for w in omega.T], axis=1)
    disp[:, 1] += np.tile(RNG.normal(size=3), len(m.nodes))       # a translation adds no rotation
    rot = rotation_field(m.nodes, m.tets, disp).reshape(-1, 3, 2)
    np.testing.assert_allclose(rot, np.broadcast_to(omega, rot.shape), atol=1e-13)


@pytest.mark.parametrize("shape", SHAPES)
def test_models_carry_the_rotation_fields_of_their_modes(shape):
    fix = [(-1, -1, -1, 1e-9, 2, 2)] if shape.startswith("beam") else None
    m = modaldef.precompute(shape, fix_box=fix, modes=6, min_resolution=None)
    assert m.mode_rotations.shape == m.modes.shape
    np.testing.assert_array_equal(m.mode_rotations, rotation_field(m.rest_positions, m.tets, m.modes))
    # the rotation field is half the curl: for a smooth mode, twice its mean is the mean curl,
    # i.e. the circulation density; check it on the mean of |rotation| vs |grad u| instead:
    assert np.abs(m.mode_rotations).max() <= 1.01 * np.sqrt(2) * _max_gradient(m)


def _max_gradient(m):
    x = m.rest_positions[m.tets]
    Dinv = np.linalg.inv(np.transpose(x[:, 1:] - x[:, :1], (0, 2, 1)))
    g = np.concatenate([-Dinv.sum(1, keepdims=True), Dinv], axis=1)       # (t, 4, 3)
    W = m.modes.reshape(m.n_nodes, 3, -1)[m.tets]                           # (t, 4, 3, r)
    grad = np.einsum("tac,tadr->tdcr", g, W)
    return float(np.sqrt((grad ** 2).sum(axis=(1, 2))).max())


# ---- Simulation(warp=True) -----------------------------------------------------------------
@pytest.fixture(scope="module")
def beam():
    return modaldef.precompute("beam:1,0.1,0.1:16", fix_box=[(-1, -1, -1, 1e-9, 2, 2)], modes=16,
                               min_resolution=None, young=1e6, density=1000.0)


def _tip(model):
    return int(np.argmin(np.linalg.norm(model.rest_positions - [1.0, 0.05, 0.05], axis=1)))


def test_warp_off_is_the_linear_simulation_bit_for_bit(beam):
    runs = []
    for w in (False, None):
        sim = modaldef.Simulation(beam, dt=1 / 120) if w is None else modaldef.Simulation(beam, dt=1 / 120, warp=w)
        sim.set_gravity()
        sim.hold_force([_tip(beam)], [0, 0.3, 0])
        sim.step(40)
        runs.append((sim.positions(), sim.surface_positions().copy()))
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)


def test_small_deflections_are_linear_to_first_order(beam):
    out = {}
    for w in (False, True):
        sim = modaldef.Simulation(beam, dt=1 / 120, warp=w)
        sim.apply_impulse([_tip(beam)], [0, 0, 1e-5])
        sim.step(7)
        out[w] = sim.displacements()
    scale = np.abs(out[False]).max()
    assert 0 < np.abs(out[True] - out[False]).max() < 1e-4 * scale


def test_outputs_agree_with_each_other_when_warped(beam):
    sim = modaldef.Simulation(beam, dt=1 / 120, warp=True)
    sim.apply_impulse([_tip(beam)], [0, 0, 2.0])
    sim.step(9)
    pos = sim.positions()
    np.testing.assert_allclose(sim.point_positions(Points.nodes(np.arange(beam.n_nodes))), pos, atol=1e-14)
    np.testing.assert_allclose(pos - beam.rest_positions, sim.displacements(), atol=1e-14)
    verts = sim.surface_positions()
    want = sim.point_positions(Points.vertices(np.arange(beam.n_render_vertices)))
    assert np.abs(verts - want).max() < 1e-5
    # velocities: the time derivative of the warped positions
    z, zd = sim.modal_state()
    h = 1e-7
    sim.set_modal_state(z + h * zd, zd)
    ahead = sim.positions()
    sim.set_modal_state(z - h * zd, zd)
    behind = sim.positions()
    sim.set_modal_state(z, zd)
    np.testing.assert_allclose(sim.velocities(), (ahead - behind) / (2 * h), atol=1e-6 * np.abs(sim.velocities()).max())
    assert sim.warp is True
    with pytest.raises(OptionError, match="warp must be True or False"):
        sim.warp = "yes"


@pytest.mark.parametrize("n_points", [1, 3])
def test_a_dragged_point_ends_at_its_target_in_the_warped_shape(beam, n_points):
    # the targets are where another warped simulation (swinging after a kick) has these points,
    # so a warped state meets them at every step
    X = beam.rest_positions
    ids = [int(np.argmin(np.linalg.norm(X - [x, 0.05, 0.05], axis=1))) for x in np.linspace(1.0, 0.7, n_points)]
    pts = Points.nodes(ids)
    leader = modaldef.Simulation(beam, dt=1 / 240, warp=True)
    leader.apply_impulse([_tip(beam)], [0, 2.0, -4.0])
    sim = modaldef.Simulation(beam, dt=1 / 240, warp=True)
    c = sim.drag(pts, X[ids])
    biggest = 0.0
    for i in range(90):
        leader.step()
        c.move(leader.point_positions(pts))
        sim.step()
        np.testing.assert_allclose(sim.point_positions(pts), c.target, rtol=0, atol=2e-10)
        biggest = max(biggest, float(np.abs(c.target - X[ids]).max()))
    assert biggest > 0.25                               # a large swing: a third of the length
    assert c.error < 2e-10
    rep = sim.constraint_report()
    assert rep.feasible and rep.residual < 2e-10
    # the linear map would draw the point elsewhere: warping changed the answer
    sim.warp = False
    assert np.abs(sim.point_positions(pts) - c.target).max() > 1e-3


def test_a_jump_of_the_target_is_met_or_reported(beam):
    # an S-shaped demand (the outer half of the beam shifted sideways) that moves every step:
    # either met, or reported unmet; finite and bounded, never a blow-up.  (Such demands, far
    # from any natural shape, can still pull the warped solve into strongly bent shapes: up to
    # twice the length at some nodes here, against 0.4 linear.  Single-point drags do not.)
    X = beam.rest_positions
    ids = [int(np.argmin(np.linalg.norm(X - [x, 0.05, 0.05], axis=1))) for x in np.linspace(1.0, 0.5, 3)]
    sim = modaldef.Simulation(beam, dt=1 / 240, warp=True)
    c = sim.drag(Points.nodes(ids), X[ids] + [0.0, 0.1, -0.3])
    for i in range(40):
        c.move(X[ids] + [-0.002 * i, 0.1, -0.3 - 0.002 * i])
        sim.step()
        rep = sim.constraint_report()
        assert rep.feasible == (c.error < 1e-8 * 1.0)
        assert np.all(np.isfinite(sim.positions())) and np.abs(sim.displacements()).max() < 5.0


def test_pin_and_velocity_constraints_hold_in_the_warped_shape(beam):
    tip = _tip(beam)
    sim = modaldef.Simulation(beam, dt=1 / 240, warp=True)
    sim.apply_impulse([tip], [0, 0, 3.0])
    sim.step(20)
    held = sim.point_positions([tip])
    pin = sim.pin([tip])
    sim.step(30)
    np.testing.assert_allclose(sim.point_positions([tip]), held, atol=1e-12)
    pin.release()
    v = sim.constrain_velocity([tip], [0.0, 0.2, -0.4])
    for _ in range(10):
        sim.step()
        np.testing.assert_allclose(sim.point_velocities([tip]), [[0.0, 0.2, -0.4]], atol=5e-8)
    v.release()


def test_a_set_that_cannot_be_met_ends_at_a_compromise_not_a_blow_up(beam):
    # every node of the tip face moved by the same large offset: with rotation coupled in, no
    # modal state meets it; the solve must stay bounded and close to the linear compromise
    X = beam.rest_positions
    face = np.where(X[:, 0] > 1 - 1e-9)[0]
    out = {}
    for w in (False, True):
        sim = modaldef.Simulation(beam, dt=1 / 240, warp=w)
        c = sim.drag(Points.nodes(face), X[face] + [0, 0.1, -0.3])
        sim.step(50)
        out[w] = c.error
        assert np.all(np.isfinite(sim.positions()))
    assert out[True] < 0.05 and not sim.constraint_report().feasible


def test_warped_targets_solves_a_small_problem_and_reports_a_compromise():
    # values(y) = y + 0.3 y^2 (componentwise): roots by Newton; and an unmeetable target
    values = lambda y: y + 0.3 * y ** 2              # noqa: E731
    jacobian = lambda y: np.diag(1 + 0.6 * y)        # noqa: E731
    y, r, it = warped_targets(values, jacobian, np.zeros(2), np.array([0.5, -0.2]), 1.0)
    np.testing.assert_allclose(y + 0.3 * y ** 2, [0.5, -0.2], atol=1e-12)
    assert 1 <= it <= 8
    y, r, it = warped_targets(values, jacobian, np.zeros(1), np.array([-2.0]), 1.0)   # min of y + 0.3 y^2 is -0.833
    assert abs(y[0] + 1 / 0.6) < 0.1 and abs(r[0] - (-1 / 1.2 + 2.0)) < 0.01 and it < 12


def test_warped_forces_follow_the_body_and_do_the_drawn_work(beam):
    # a dead load in world z on a beam bent up by 60 degrees at the tip pushes less across it than
    # straight: the modal force is J^T f, checked by the virtual work on a small state change
    tip = Points.nodes([_tip(beam)])
    sim = modaldef.Simulation(beam, dt=1 / 240, warp=True)
    c = sim.drag(tip, beam.rest_positions[[_tip(beam)]] + [-0.2, 0, 0.5])
    sim.step(3)
    c.release()
    z, zd = sim.modal_state()
    f = np.array([[0.0, 0.0, -1.0]])
    g = sim._point_force(tip, f)
    dz = RNG.normal(size=z.shape) * 1e-7
    sim.set_modal_state(z + dz, zd)
    x1 = sim.point_positions(tip)
    sim.set_modal_state(z - dz, zd)
    x0 = sim.point_positions(tip)
    assert abs(g @ (2 * dz) - float(np.sum(f * (x1 - x0)))) < 1e-6 * abs(g @ (2 * dz))


def test_gravity_energy_is_balanced_when_warped(beam):
    # undamped, gravity only: modal energy + gravity's potential on the warped shape stays put
    # (forces are held over each step, so the balance is first order in dt: halving dt halves it)
    drift = []
    for dt in (1 / 400, 1 / 800):
        sim = modaldef.Simulation(beam, dt=dt, damping=(0.0, 0.0), warp=True)
        sim.set_gravity([0, 0, -40.0])
        e0 = sim.energy()
        es = []
        for _ in range(int(0.5 / dt)):
            sim.step()
            es.append(sim.energy())
        scale = max(abs(min(es)), sim.modal_energy().sum())
        drift.append((max(es) - min(es)) / scale)
        assert e0 == 0.0
    assert drift[0] < 0.05 and drift[1] < 0.7 * drift[0]


def test_a_target_out_of_reach_stays_bounded(beam):
    # the tip led round a circle that would stretch the beam by up to 13 %: the warped shapes
    # cannot follow all of it; the body must stay bounded (it once blew up to 1e34 J) and never
    # jump when the drag goes on linearly
    tip = Points.nodes([_tip(beam)])
    runs = {}
    for w in (False, True):
        sim = modaldef.Simulation(beam, dt=1 / 60, warp=w)
        start = sim.point_positions(tip)
        c = sim.drag(tip, start)
        energy, jump = [], 0.0
        for k, ph in enumerate(np.linspace(0, 2 * np.pi, 240)):
            before = sim.point_positions(tip)
            c.move(start + 0.3 * np.array([0.0, np.sin(ph), 1 - np.cos(ph)]))
            sim.step()
            jump = max(jump, float(np.linalg.norm(sim.point_positions(tip) - before)))
            energy.append(float(sim.modal_energy().sum()))
        runs[w] = (max(energy), jump)
    assert runs[True][0] < 10 * runs[False][0]
    assert runs[True][1] < 3 * 0.3 * 2 * np.pi / 240                # no step much longer than the target's
