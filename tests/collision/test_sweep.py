"""The swept test's constants and motion bounds (modaldef.collision.sweep).

The sample spacing of the swept test rests on a bound of how far any render vertex can move over a
sub-step, so the bound is checked against the motion itself: the closed-form state at hundreds of
instants of a sub-step with spinning, vibrating bodies under held forces, torques and modal loads,
including modes that swing through several periods inside the sub-step (where the distance between
the two ends says nothing about the path)."""
from __future__ import annotations

import numpy as np
import pytest

from modaldef.collision.detect import geometry
from modaldef.collision.sweep import thickness, travel_bounds
from modaldef.rigid import quaternion as quat
from modaldef.rigid.motion import advance
from modaldef.runtime import Scene

from ..contact.helpers import box, scene


def test_thickness_of_plates_and_boxes_in_any_orientation():
    rng = np.random.default_rng(0)
    corners = np.array([[x, y, z] for x in (0, 0.3) for y in (0, 0.2) for z in (0, 0.02)], float)
    for _ in range(5):
        R = quat.to_matrix(quat.normalize(rng.normal(size=4)))
        assert thickness(corners @ R.T + rng.normal(size=3)) == pytest.approx(0.02, rel=1e-9)
    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    assert thickness(cube) == pytest.approx(1.0, rel=1e-9)


def _paths(sc, state, h, total, n=400):
    """Per body the longest path of a render vertex about its centre of mass, and the longest path
    of one centre of mass relative to another, over h (polylines through n + 1 instants)."""
    bodies, cm = sc.bodies, sc.collision
    rel, com = [], []
    for k in range(n + 1):
        st = advance(bodies, sc.world.transitions, state, h * k / n, *total) if k else state
        g = geometry(bodies, cm, st)
        rel.append([g.verts[b] - st.position[b] for b in range(bodies.n_bodies)])
        com.append(st.position.copy())
    turn = [max(np.linalg.norm(np.diff(np.array([r[b] for r in rel]), axis=0), axis=2).sum(axis=0))
            for b in range(bodies.n_bodies)]
    com = np.array(com)
    spread = np.linalg.norm(np.diff(com[:, 0] - com[:, 1], axis=0), axis=1).sum()
    return spread, np.array(turn)


@pytest.mark.parametrize("young", [1e5, 1e9])
def test_travel_bounds_hold_for_spinning_vibrating_bodies_under_held_loads(young):
    rng = np.random.default_rng(1)
    bodies = [box([0, 0, 0], shape="box:0.3,0.3,0.02:3,3,1", young=young),
              box([0.5, 0, 0], shape="box:0.04,0.04,0.04:2,2,2", young=young)]
    sc = Scene.from_dict(scene(bodies, ground=False, gravity=[0, 0, -9.81]))
    B, n_modes = sc.bodies.n_bodies, sc.state.modal.shape[1]
    lam = sc.bodies.eigenvalues
    state = sc.state.copy()
    state.velocity = rng.normal(size=(B, 3)) * 20.0
    i_min = sc.bodies.principal_moments.min(axis=1)[:, None]
    state.angular_momentum = rng.normal(size=(B, 3)) * 300.0 * i_min
    state.modal[0] = rng.normal(size=n_modes) * 1e-3 / np.sqrt(lam) * 30.0
    # rates up to 0.3 per mode, less for the overdamped ones (stiff modes at 1 GPa), whose rates
    # die out within a fraction of their period
    gamma = sc.bodies.gamma
    state.modal[1] = rng.normal(size=n_modes) * 0.3 * np.minimum(1.0, np.sqrt(lam) / gamma)
    total = (rng.normal(size=(B, 3)) * 50.0 * sc.bodies.mass[:, None],
             rng.normal(size=(B, 3)) * 5e3 * i_min,
             rng.normal(size=n_modes) * 1e-4 * lam)        # held modal deflections of 0.1 mm
    h = 2e-3
    if young == 1e9:
        assert np.sqrt(lam.max()) * h > 20 * np.pi       # the stiffest modes swing >10 times a step
    true_spread, true_turn = _paths(sc, state, h, total)
    quick = travel_bounds(sc.collision.sweep, state, h, *total)[1:]
    tight = travel_bounds(sc.collision.sweep, state, h, *total, tight=True)[1:]
    for spread, turn in (quick, tight):
        assert true_spread <= spread and np.all(true_turn <= turn)
    # the tight form is no looser, and a bound, not a blanket: within a small factor of the paths
    assert tight[0] <= quick[0] and np.all(np.array(tight[1]) <= np.array(quick[1]))
    assert tight[0] <= 2.0 * true_spread and np.all(np.array(tight[1]) <= 4.0 * true_turn)


def test_few_body_loop_and_array_forms_agree():
    # travel_bounds loops over a few bodies and uses array operations for many: the same bounds,
    # with bodies without modes between and after the others
    rng = np.random.default_rng(2)
    bodies = [box([0.5 * i, 0, 0], shape="box:0.1,0.1,0.05:2,2,1", modes=m) for i, m in enumerate([6, 0, 4, 0])]
    sc = Scene.from_dict(scene(bodies, ground=False))
    B, n_modes = sc.bodies.n_bodies, sc.state.modal.shape[1]
    state = sc.state.copy()
    state.velocity = rng.normal(size=(B, 3))
    state.angular_momentum = rng.normal(size=(B, 3)) * sc.bodies.principal_moments.min(axis=1)[:, None]
    state.modal[:] = rng.normal(size=(2, n_modes)) * 1e-3
    loads = (rng.normal(size=(B, 3)), rng.normal(size=(B, 3)) * 1e-3, rng.normal(size=n_modes))
    for tight in (False, True):
        a = travel_bounds(sc.collision.sweep, state, 1e-3, *loads, tight=tight, few=True)
        b = travel_bounds(sc.collision.sweep, state, 1e-3, *loads, tight=tight, few=False)
        assert a[0] == pytest.approx(b[0], rel=1e-12) and a[1] == pytest.approx(b[1], rel=1e-12)
        np.testing.assert_allclose(a[2], b[2], rtol=1e-12)
        assert a[2][1] > 0 and a[2][3] > 0                # spinning, if without modes
