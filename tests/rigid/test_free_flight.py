"""Free flight of hybrid bodies: conservation, rigid energy, gravity, forces driving both parts."""
from __future__ import annotations

import numpy as np
import pytest

import modaldef
from modaldef.rigid import Transitions, advance, kinetic_energy, make_body, make_body_set
from modaldef.rigid import quaternion as quat
from modaldef.rigid.motion import world_points


@pytest.fixture(scope="module")
def brick():
    """An asymmetric free brick (three distinct principal moments), 6 modes."""
    return modaldef.precompute("box:0.3,0.2,0.1:3,2,1", modes=6, young=1e5)


def _set(model, **kw):
    bs = make_body_set([make_body(model, **kw)])
    return bs, Transitions(bs)


def test_quaternion_round_trip():
    rng = np.random.default_rng(0)
    q = quat.normalize(rng.normal(size=(6, 4)))
    R = quat.to_matrix(q)
    assert np.allclose(np.einsum("bij,bkj->bik", R, R), np.eye(3), atol=1e-14)
    assert np.allclose(quat.to_matrix(quat.multiply(q[:3], q[3:])), R[:3] @ R[3:], atol=1e-14)
    for i in range(6):
        assert np.allclose(quat.to_matrix(quat.from_matrix(R[i])), R[i], atol=1e-14)


def test_free_flight_conserves_momenta(brick):
    bs, tr = _set(brick)
    s = bs.state(position=[[0, 0, 1]], velocity=[[1, -2, 3]], angular_velocity=[[3, 5, 7]])
    P0, L0 = bs.mass[0] * s.velocity[0], s.angular_momentum[0].copy()
    # angular momentum about the world origin includes the orbital part x m v
    H0 = L0 + np.cross(s.position[0], P0)
    for _ in range(3000):
        s = advance(bs, tr, s, 1e-3)
    P1 = bs.mass[0] * s.velocity[0]
    H1 = s.angular_momentum[0] + np.cross(s.position[0], P1)
    assert np.linalg.norm(P1 - P0) <= 1e-9 * np.linalg.norm(P0)
    assert np.linalg.norm(H1 - H0) <= 1e-9 * np.linalg.norm(H0)


def test_spinning_body_keeps_rigid_energy(brick):
    bs, tr = _set(brick)
    s = bs.state(angular_velocity=[[3, 5, 7]])          # a general (tumbling) spin
    E0 = kinetic_energy(bs, s)[0]
    E = []
    for _ in range(3000):
        s = advance(bs, tr, s, 1e-3)
        E.append(kinetic_energy(bs, s)[0])
    drift = np.max(np.abs(np.array(E) - E0)) / E0
    assert drift < 1e-6, drift
    # spin about a principal axis: exact
    axis = bs.principal_axes[0][:, 2]
    s = bs.state(angular_velocity=[10 * axis])
    E0 = kinetic_energy(bs, s)[0]
    for _ in range(1000):
        s = advance(bs, tr, s, 1e-3)
    assert abs(kinetic_energy(bs, s)[0] - E0) <= 1e-12 * E0


def test_gravity_parabola_without_deformation(brick):
    bs, tr = _set(brick)
    g = np.array([0.0, 0.0, -9.81])
    # uniform gravity does not load a free body's elastic modes (mass-orthogonal to translation)
    M = brick.mass_matrix()
    load = brick.modes.T @ (M @ np.tile(g, brick.n_nodes))
    assert np.max(np.abs(load)) < 1e-10 * brick.mass * 9.81
    s = bs.state(position=[[0, 0, 2]], velocity=[[1, 0, 4]])
    F = bs.mass[:, None] * g
    for k in range(1, 1001):
        s = advance(bs, tr, s, 1e-3, force=F)
    t = 1.0
    expect = np.array([0, 0, 2]) + np.array([1, 0, 4]) * t + 0.5 * g * t * t
    assert np.allclose(s.position[0], expect, atol=1e-12)
    assert np.all(s.modal == 0.0)


def test_world_force_at_a_point_drives_both_parts(brick):
    bs, tr = _set(brick)
    s = bs.state()
    body = bs.bodies[0]
    v = int(np.argmax(body.render_rest[:, 0]))           # a corner on the +x face
    r = world_points(bs, s, 0, slice(v, v + 1))[0]
    f = np.array([0.0, 0.0, 50.0])
    h = 1e-3
    g = body.render_basis[v].T @ f
    s1 = advance(bs, tr, s, h, force=f[None], torque=np.cross(r, f)[None], modal_force=g)
    assert np.allclose(s1.velocity[0], f * h / bs.mass[0], rtol=1e-12)
    assert np.allclose(s1.angular_momentum[0], np.cross(r, f) * h, rtol=1e-12)
    assert np.max(np.abs(s1.modal[1])) > 0
    # the modal velocity is the zero-order-hold response: H g
    assert np.allclose(s1.modal[1], tr(h).hold[1] * g, rtol=1e-12)


def test_inertial_loads_stretch_a_spinning_body(brick):
    """With centrifugal loads the modes settle at the quasi-static stretch; without, nothing."""
    bs, tr = _set(brick, damping=(1e-3, 50.0), inertial_loads=True)
    axis = bs.principal_axes[0][:, 2]
    s = bs.state(angular_velocity=[20 * axis])
    for _ in range(400):
        s = advance(bs, tr, s, 1e-3, inertial=True)
    body = bs.bodies[0]
    w_l = 20 * axis                                      # body frame = world frame at rest orientation
    S = np.outer(w_l, w_l) - w_l @ w_l * np.eye(3)
    g_rest = -np.einsum("kab,ab->k", body.inertial.centrifugal_rest, S)
    z_static = g_rest / body.eigenvalues
    assert np.linalg.norm(z_static) > 0
    assert np.allclose(s.modal[0], z_static, rtol=0.05, atol=0.05 * np.abs(z_static).max())
    # the stretch is outward: the render vertices move away from the spin axis on average
    p0 = body.render_rest
    p1 = body.local_points(s.modal[0])[:body.n_render]
    radial = lambda p: np.linalg.norm(p - np.outer(p @ axis, axis), axis=1)  # noqa: E731
    assert np.mean(radial(p1) - radial(p0)) > 0
