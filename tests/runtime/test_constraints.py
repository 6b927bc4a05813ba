"""Manipulation constraints in exact discrete form: targets met after every step, least squares
with finite forces when they cannot be, readable forces that reproduce the motion."""
from __future__ import annotations

import numpy as np
import pytest

import modaldef
from modaldef.errors import OptionError
from modaldef.runtime import Points


def _rel(err, scale):
    return float(np.abs(err).max() / np.abs(scale).max())


def test_drag_follows_a_moving_target(beam_model):
    model = beam_model
    tip = Points.nodes([model.n_nodes - 1])
    rest = tip.rest_positions(model)
    sim = modaldef.Simulation(model, 1 / 60)
    h = sim.drag(tip, rest)
    worst = 0.0
    for k in range(60):
        a = 2 * np.pi * k / 60
        target = rest + 0.02 * np.array([0.0, np.sin(a), 1 - np.cos(a) + 0.1])
        h.move(target)
        sim.step()
        err = _rel(sim.point_positions(tip) - target, target - rest)
        worst = max(worst, err)
        assert err <= 1e-9, (k, err)
        rep = sim.constraint_report()
        assert rep.feasible and rep.rank == 3 and rep.truncated == 0
        assert h.error <= 1e-9 * 0.02
    assert np.abs(h.force).max() > 0
    print(f"drag: worst relative position error {worst:.1e}")


@pytest.mark.parametrize("dt", [1e-4, 1 / 60, 0.5])
def test_pins_and_drags_together_on_surface_points(beam_model, dt):
    model = beam_model
    sim = modaldef.Simulation(model, dt)
    sim.apply_impulse([model.n_nodes - 1], [0.0, 0.3, 0.5])
    sim.step(3)
    pin_pts = Points.vertices([10, 40])
    drag_pts = Points.surface([30, 31], [[0.2, 0.3, 0.5], [1 / 3, 1 / 3, 1 / 3]])
    pinned_at = sim.point_positions(pin_pts)
    pin = sim.pin(pin_pts)
    start = sim.point_positions(drag_pts)
    drag = sim.drag(drag_pts, start)
    sim.set_gravity()
    for k in range(25):
        target = start + 1e-3 * k * np.array([0.0, 1.0, 2.0])
        drag.move(target)
        sim.step()
        assert _rel(sim.point_positions(pin_pts) - pinned_at, pinned_at - pin_pts.rest_positions(model)) <= 1e-9
        assert _rel(sim.point_positions(drag_pts) - target, target - drag_pts.rest_positions(model)) <= 1e-9
        assert sim.constraint_report().feasible
    assert pin.force.shape == (2, 3) and drag.force.shape == (2, 3)
    # release the pin: the drag still holds, the pinned points move
    pin.release()
    sim.step(5)
    assert _rel(sim.point_positions(drag_pts) - target, target - drag_pts.rest_positions(model)) <= 1e-9
    assert np.abs(sim.point_positions(pin_pts) - pinned_at).max() > 1e-9
    assert sim.constraints == (drag,)


def test_reported_forces_reproduce_the_motion(beam_model):
    # The constraint force, applied as an ordinary force from the same state, gives the same step.
    model = beam_model
    psi, phi = Points.nodes([model.n_nodes - 1]), Points.nodes([model.n_nodes // 2])
    a = modaldef.Simulation(model, 1 / 30)
    a.apply_impulse([60], [0.1, 0.0, 0.2])
    a.step(2)
    snap = a.snapshot()
    target = psi.rest_positions(model) + [0.0, 0.01, 0.03]
    h = a.drag(psi, target, force_points=phi)           # forces act elsewhere than the dragged point
    a.step()
    assert _rel(a.point_positions(psi) - target, target - psi.rest_positions(model)) <= 1e-9
    b = modaldef.Simulation(model, 1 / 30)
    b.restore(snap)
    b.apply_force(phi, h.force)
    b.step()
    za, zb = np.concatenate(a.modal_state()), np.concatenate(b.modal_state())
    assert np.abs(za - zb).max() <= 1e-12 * np.abs(za).max()


def test_velocity_and_acceleration_constraints(box_all_modes):
    # Checked against the full mesh: a = M^-1 (f - C v - K d) with the constraint force in f.
    model, full = box_all_modes
    K, M, free = full["K"], full["M"], full["free"]
    ak, am = model.damping
    C = ak * K + am * M
    sim = modaldef.Simulation(model, 1e-2)
    sim.apply_impulse([7], [0.2, -0.1, 0.3])
    sim.step(2)
    vel_pt, acc_pt = Points.nodes([11]), Points.nodes([9])
    v_target = np.array([[0.05, 0.0, -0.02]])
    a_target = np.array([[0.0, 0.3, 0.1]])
    hv = sim.constrain_velocity(vel_pt, v_target)
    ha = sim.constrain_acceleration(acc_pt, a_target)
    for _ in range(5):
        sim.step()
        assert _rel(sim.point_velocities(vel_pt) - v_target, v_target) <= 1e-9
        f = np.zeros(3 * model.n_nodes)
        f[3 * 11:3 * 11 + 3] += hv.force[0]
        f[3 * 9:3 * 9 + 3] += ha.force[0]
        d, v = sim.displacements().ravel(), sim.velocities().ravel()
        acc = np.zeros_like(d)
        acc[free] = np.linalg.solve(M[np.ix_(free, free)], (f - C @ v - K @ d)[free])
        assert _rel(acc[3 * 9:3 * 9 + 3] - a_target[0], a_target) <= 1e-8
        assert sim.constraint_report().feasible


def test_more_constraints_than_modes_is_least_squares_and_flagged(beam_model):
    model = beam_model                                    # 20 modes
    sim = modaldef.Simulation(model, 1 / 60)
    pts = Points.nodes(np.arange(30, 60))                 # 90 constrained DOFs
    rng = np.random.default_rng(2)
    targets = pts.rest_positions(model) + rng.standard_normal((30, 3)) * 1e-2
    h = sim.drag(pts, targets)
    sim.step(3)
    rep = sim.constraint_report()
    assert not rep.feasible and rep.rank <= 20 and rep.n_rows == 90
    z, zd = sim.modal_state()
    assert np.all(np.isfinite(z)) and np.all(np.isfinite(zd)) and np.all(np.isfinite(h.force))
    # least squares: no modal state reachable in one step does better at the targets
    d_star = (targets - pts.rest_positions(model)).ravel()
    rows = pts.modal_rows(model)
    best_z = np.linalg.lstsq(rows, d_star, rcond=None)[0]
    got = np.linalg.norm(rows @ z - d_star)
    assert got <= np.linalg.norm(rows @ best_z - d_star) * (1 + 1e-8)


def test_two_pins_pulling_apart_meet_halfway(beam_model):
    model = beam_model
    node = Points.nodes([model.n_nodes - 1])
    rest = node.rest_positions(model)
    sim = modaldef.Simulation(model, 1 / 60)
    a = sim.drag(node, rest + [0.0, 0.0, 0.02])
    b = sim.drag(node, rest + [0.0, 0.0, -0.01])
    for _ in range(4):
        sim.step()
        rep = sim.constraint_report()
        assert not rep.feasible and rep.truncated >= 3
        assert np.all(np.isfinite(a.force)) and np.all(np.isfinite(b.force))
        # minimum-norm least squares: the point sits at the midpoint, the forces split evenly
        assert np.abs(sim.point_positions(node) - (rest + [0.0, 0.0, 0.005])).max() <= 1e-9 * 0.02
        assert np.allclose(a.force, b.force, rtol=1e-9, atol=1e-12 * np.abs(a.force).max())
    assert a.error == pytest.approx(0.015, rel=1e-6)


def test_pinning_a_fixed_node_elsewhere_is_infeasible_but_finite(beam_model):
    model = beam_model
    fixed = Points.nodes(model.fixed_nodes[:1])
    sim = modaldef.Simulation(model, 1 / 60)
    h = sim.drag(fixed, fixed.rest_positions(model) + 0.01)
    sim.step(2)
    rep = sim.constraint_report()
    assert not rep.feasible and rep.rank == 0
    assert np.all(h.force == 0) and np.all(sim.modal_state()[0] == 0)


def test_constraints_survive_runtime_changes(beam_model):
    model = beam_model
    tip = Points.nodes([model.n_nodes - 1])
    sim = modaldef.Simulation(model, 1 / 60)
    target = tip.rest_positions(model) + [0.0, 0.01, 0.02]
    h = sim.drag(tip, target)
    for change in (lambda: setattr(sim, "dt", 1 / 240), lambda: setattr(sim, "damping", (1e-3, 2.0)),
                   lambda: setattr(sim, "stiffness_scale", 0.25), lambda: setattr(sim, "n_active_modes", 8)):
        change()
        sim.step(2)
        assert _rel(sim.point_positions(tip) - target, target - tip.rest_positions(model)) <= 1e-9
    h.release()
    with pytest.raises(OptionError):
        h.move(target)
    sim.step()
    assert sim.constraint_report() is None
