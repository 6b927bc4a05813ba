"""Ground contact: no penetration (also for one-step crossings), rest, no energy gain, rebound from
the modes, friction (mu g deceleration, sticking below atan mu), penalty vs constraint agreement."""
from __future__ import annotations

import numpy as np
import pytest

from modaldef.runtime import Scene

from .helpers import box, scene

TOL = 2e-4        # penetration tolerance stated by these scenes [m] (1e-3 of the 0.2 m box)


def _run(sc, n, every=1, fn=None):
    out = []
    for k in range(n):
        sc.step()
        if fn is not None and k % every == 0:
            out.append(fn(sc))
    return out


@pytest.mark.slow
def test_drop_no_penetration_comes_to_rest_no_energy_gain():
    # frictionless (frictional rest: test_rest.py)
    sc = Scene.from_dict(scene([box([0, 0, 0.4], orientation=[0.96, 0.2, 0.1, 0.0])], friction=0.0,
                               penetration_tolerance=TOL, dt=4e-3))
    gaps = _run(sc, 750, fn=lambda s: s.min_ground_gap())            # 3 s: fall, bounce, settle
    assert min(gaps) >= -TOL, min(gaps)
    E = []
    for k in range(2500):                                              # 10 s at rest
        sc.step()
        e = sc.energies()
        E.append(e["kinetic"].sum() + e["elastic"].sum() + e["potential"].sum())
        gaps.append(sc.min_ground_gap())
    E = np.array(E)
    assert min(gaps) >= -TOL
    assert np.max(E - E[0]) <= 1e-6 * abs(sc.masses[0] * 9.81 * 0.1)
    assert np.linalg.norm(sc.body_velocities[0]) < 1e-3
    assert sc.contact_count >= 3


def test_fast_body_does_not_tunnel_through_the_ground():
    # 40 m/s from 3 cm: it would cross the ground (and its own height) in one 10 ms step
    sc = Scene.from_dict(scene([box([0, 0, 0.13], velocity=[0, 0, -40.0])], friction=0.0,
                               penetration_tolerance=TOL, dt=1e-2))
    gaps = _run(sc, 30, fn=lambda s: s.min_ground_gap())
    assert min(gaps) >= -TOL, min(gaps)
    assert sc.body_positions[0, 2] > 0.09


def _bounce_height(young, damping):
    # a flat landing excites the symmetric (compressional) modes, which the lowest 6 modes of a cube
    # (bending, shear) do not hold: with 6 the rebound would hang on how round-off breaks the symmetry
    sc = Scene.from_dict(scene([box([0, 0, 0.35], young=young, damping=damping, modes=20)], friction=0.0,
                               penetration_tolerance=TOL))
    z = np.array(_run(sc, 700, fn=lambda s: s.body_positions[0, 2]))
    hit = int(np.argmin(z[:400]))
    return float(z[hit:].max() - 0.1)


def test_soft_lightly_damped_rebounds_higher_than_stiff_heavily_damped():
    soft = _bounce_height(2e4, [1e-5, 0.0])
    stiff = _bounce_height(2e6, [5e-3, 100.0])
    assert soft > 0.02, soft
    assert soft > 3 * max(stiff, 1e-6), (soft, stiff)


@pytest.mark.parametrize("model", ["clamped", "coulomb"])
def test_sliding_box_decelerates_at_mu_g(model):
    mu = 0.3
    sc = Scene.from_dict(scene([box([0, 0, 0.1001], velocity=[2.0, 0, 0], young=1e6)], friction=mu,
                               friction_model=model, penetration_tolerance=TOL))
    v = np.array(_run(sc, 400, fn=lambda s: s.body_velocities[0, 0]))
    t = 1e-3 * np.arange(1, 401)
    sel = (t > 0.1) & (t < 0.4)                     # sliding throughout (stops near 0.68 s)
    a = -np.polyfit(t[sel], v[sel], 1)[0]
    assert abs(a - mu * 9.81) <= 0.02 * mu * 9.81, a


@pytest.mark.parametrize("model", ["clamped", pytest.param("coulomb", marks=pytest.mark.slow)])
def test_box_sticks_on_a_slope_below_atan_mu(model):
    mu = 0.5
    theta = 0.8 * np.arctan(mu)
    n = [-np.sin(theta), 0.0, np.cos(theta)]
    # a box resting on the slope: rotate it by theta about y, centre 0.1 along the normal
    q = [np.cos(theta / 2), 0, -np.sin(theta / 2), 0]
    c = 0.1001 * np.array(n)
    sc = Scene.from_dict(scene([box(list(c), orientation=q, young=1e6)],
                               ground=[dict(point=[0, 0, 0], normal=n, friction=mu)],
                               friction_model=model, penetration_tolerance=TOL))
    p0 = sc.body_positions[0].copy()
    _run(sc, 400)
    slip = np.linalg.norm(sc.body_positions[0] - p0)
    assert slip < 2e-3, slip
    # and above atan mu it slides
    theta2 = 1.3 * np.arctan(mu)
    n2 = [-np.sin(theta2), 0.0, np.cos(theta2)]
    q2 = [np.cos(theta2 / 2), 0, -np.sin(theta2 / 2), 0]
    sc2 = Scene.from_dict(scene([box(list(0.1001 * np.array(n2)), orientation=q2, young=1e6)],
                                ground=[dict(point=[0, 0, 0], normal=n2, friction=mu)],
                                friction_model=model, penetration_tolerance=TOL))
    p0 = sc2.body_positions[0].copy()
    _run(sc2, 200)
    assert np.linalg.norm(sc2.body_positions[0] - p0) > 0.01


@pytest.mark.slow
def test_penalty_and_constraint_agree_on_rest_height():
    heights = {}
    for mode in ("constraint", "penalty"):
        sc = Scene.from_dict(scene([box([0, 0, 0.1005], young=1e6)], contact=mode, friction=0.5,
                                   penalty_stiffness=2e5))
        _run(sc, 1500)
        heights[mode] = sc.body_positions[0, 2]
        assert np.linalg.norm(sc.body_velocities[0]) < 1e-2
    # penalty sinks by about m g / (k n_points): 78.5 / (2e5 * 9) = 4e-5 m
    assert abs(heights["constraint"] - heights["penalty"]) < 1e-4, heights
