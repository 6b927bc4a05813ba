"""Interaction logic without a browser: the methods the viser callbacks call, checked on physics.

drag (constraint and spring), release and ring-down, pin, unpin by clicking, poke, reset, pause,
single step, and every GUI parameter.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from modaldef.errors import OptionError
from modaldef.viewer.controller import ViewerController
from modaldef.viewer.picking import SurfacePoint
from modaldef.viewer.sim_adapter import surface_points

DT = 1e-3


def run_for(c: ViewerController, seconds: float) -> None:
    """Advance simulated time by `seconds`, in display-sized ticks (as the simulation thread does)."""
    for _ in range(round(seconds / 0.02)):
        c.advance(0.02)


def tip_vertex(model) -> int:
    return int(np.argmax(model.render_vertices[:, 0] + 1e-3 * model.render_vertices[:, 2]))


@pytest.fixture
def beam(beam_model):
    return ViewerController(beam_model, dt=DT)


def test_constraint_drag_moves_the_point_to_the_pointer(beam, beam_model):
    c = beam
    tip = beam_model.render_vertices[tip_vertex(beam_model)]
    assert c.drag_start(tip)
    delta = np.array([0.0, 0.02, 0.08])
    c.drag_update(tip + delta)
    run_for(c, 0.4)                              # the target glides (20 ms) then holds
    d = c.drags[0]
    got = c.sim.point_position(d.point)
    np.testing.assert_allclose(got, tip + delta, atol=1e-6)
    # The rest of the beam bends the same way, less near the clamp.
    disp = c.frame().render_positions - beam_model.render_vertices
    mid = np.argmin(np.abs(beam_model.render_vertices[:, 0] - 0.5) + np.abs(beam_model.render_vertices[:, 2] - 0.05))
    assert 0 < disp[mid, 2] < 0.08
    assert c.describe()["n_drags"] == 1 and c.sim.n_constraints == 1


def test_release_rings_down(beam, beam_model):
    c = beam
    v = tip_vertex(beam_model)
    tip = beam_model.render_vertices[v]
    c.drag_start(tip)
    c.drag_update(tip + [0, 0, 0.1])
    run_for(c, 0.4)
    c.drag_end()
    assert c.sim.n_constraints == 0
    e0 = c.sim.energy()
    z, energies = [], []
    for _ in range(150):                         # 3 s
        c.advance(0.02)
        z.append(c.frame().render_positions[v, 2] - tip[2])
        energies.append(c.sim.energy())
    z = np.array(z)
    # It swings through rest both ways (rings) while the energy decays (Rayleigh damping).
    assert z.max() > 0.02 and z.min() < -0.02
    assert energies[-1] < 0.3 * e0
    assert np.all(np.diff(energies) <= 1e-9 * e0)


def test_spring_drag_pulls_towards_the_pointer_but_lags(beam, beam_model):
    c = beam
    c.set_drag_mode("spring")
    tip = beam_model.render_vertices[tip_vertex(beam_model)]
    assert c.drag_start(tip)
    target = tip + [0, 0, 0.1]
    c.drag_update(target)
    run_for(c, 0.1)
    p = c.sim.point_position(c.drags[0].point)
    assert 0 < p[2] - tip[2] < 0.1                      # moved up, not (yet) all the way
    run_for(c, 4.0)
    p = c.sim.point_position(c.drags[0].point)
    k = c.spring_factor * c.spring_unit
    # At rest against the spring: the beam's stiffness at the tip balances it, so it stops short.
    assert 0.02 < p[2] - tip[2] < 0.1
    c.drag_end()
    assert c.sim.n_constraints == 0 and k > 0


@pytest.mark.parametrize("factor", [1.0, 10.0, 1000.0])
def test_stiff_springs_stay_stable(blob_model, factor):
    """The spring force is implicit in the step: however stiff, it settles instead of blowing up."""
    c = ViewerController(blob_model, dt=DT)
    c.set_drag_mode("spring")
    c.set_spring_factor(factor)
    v = blob_model.render_vertices
    head = v[np.argmax(v[:, 0])]
    assert c.drag_start(head)
    c.drag_update(head + [0, 0, 0.05])
    run_for(c, 2.0)
    rise = (c.sim.point_position(c.drags[0].point) - head)[2]
    assert 0.0 < rise <= 0.05 + 1e-6
    if factor >= 1000:
        assert rise == pytest.approx(0.05, rel=0.02)   # a very stiff spring is nearly a constraint
    assert np.isfinite(c.sim.energy()) and c.sim.energy() < 1e3


def test_drag_needs_a_point_near_the_surface(beam):
    assert not beam.drag_start([5.0, 5.0, 5.0])
    assert beam.drags == {}


def test_pin_holds_while_a_poke_shakes_the_rest(blob_model):
    c = ViewerController(blob_model, dt=DT)
    v = blob_model.render_vertices
    head = v[np.argmax(v[:, 0])]
    pid = c.pin_at(head)
    pinned = c.pins[pid].position.copy()
    # Poke the tail, downwards.
    tail = v[np.argmin(v[:, 0])]
    ray_o = tail + [0, 0, 1.0]
    assert c.click(ray_o, [0, 0, -1]) == "poke"
    moved = 0.0
    for _ in range(25):
        c.advance(0.02)
        np.testing.assert_allclose(c.sim.point_position(c.pins[pid].point), pinned, atol=1e-7)
        moved = max(moved, np.abs(c.frame().render_positions - v).max())
    assert moved > 1e-3


def test_shift_click_pins_and_clicking_a_pin_removes_it(beam, beam_model):
    c = beam
    tip = beam_model.render_vertices[tip_vertex(beam_model)]
    o, d = tip + [0, 0, 1.0], np.array([0, 0, -1.0])
    assert c.click(o, d, modifier="shift") == "pin"
    assert len(c.pins) == 1 and c.sim.n_constraints == 1
    assert c.click(o, d) == "unpin"                    # the ray passes through the pin marker
    assert c.pins == {} and c.sim.n_constraints == 0
    c.set_click_tool("pin")
    assert c.click(o + [-0.3, 0, 0], d) == "pin"       # the pin tool pins on a plain click
    c.clear_pins()
    assert c.pins == {}
    assert c.click([0.5, 5, 5], [0, 0, 1]) == "miss"


def test_poke_is_an_impulse_along_the_view_ray(beam, beam_model):
    c = beam
    c.set_paused(True)
    d = np.array([0.0, 0.6, -0.8])
    aim = np.array([0.95, 0.05, 0.1])                   # the middle of the top face, near the tip
    hit = c.pick_ray(aim - 2 * d, d)
    assert hit is not None
    sp, _ = hit
    j = c.poke(sp, d)
    np.testing.assert_allclose(j, c.poke_unit * d)
    c.single_step(1)
    pts = surface_points(sp)
    vel = c.sim.sim.point_velocities(pts)[0]
    # The struck point moves along the blow (the mobility matrix R R^T is positive semi-definite) ...
    assert vel @ d > 0
    # ... and the energy given is 1/2 |R^T J|^2 (M-orthonormal modes), less one step of spring-back.
    R = pts.modal_rows(beam_model)
    assert c.sim.energy() == pytest.approx(0.5 * np.sum((R.T @ j) ** 2), rel=2e-2)


def test_reset_pause_and_single_step(beam, beam_model):
    c = beam
    tip = beam_model.render_vertices[tip_vertex(beam_model)]
    c.pin_at(tip)
    c.click(tip + [-0.4, 0, 1], [0, 0, -1])
    run_for(c, 0.2)
    c.reset()
    assert c.pins == {} and c.sim.n_constraints == 0 and c.sim.time == 0.0
    np.testing.assert_allclose(c.frame().render_positions, beam_model.render_vertices, atol=1e-7)
    c.set_paused(True)
    assert c.advance(0.5) == 0 and c.sim.time == 0.0
    c.single_step()
    assert c.sim.steps == c.steps_per_frame == round(1 / (60 * DT))
    c.set_paused(False)
    assert c.advance(0.01) == 10


def test_time_scale_and_fixed_dt_substeps(beam):
    c = beam
    c.set_time_scale(0.5)
    steps = sum(c.advance(0.0123) for _ in range(100))
    # 1.23 s of wall time at half speed, in whole steps of dt; the remainder carries over.
    assert steps == int(100 * 0.0123 * 0.5 / DT + 1e-6)
    assert c.sim.time == pytest.approx(steps * DT)
    # A long stall is not caught up all at once (no spiral of death).
    assert c.advance(10.0) == round(c.max_lag * 0.5 / DT)


def test_parameters_reach_the_simulation(beam, beam_model):
    c = beam
    c.set_stiffness_scale(4.0)
    assert c.sim.sim.stiffness_scale == 4.0
    assert c.mode_frequency_hz(0) == pytest.approx(2 * beam_model.frequencies_hz[0])
    c.set_damping(1e-3, 2.0)
    assert c.sim.sim.damping == (1e-3, 2.0)
    c.set_n_active_modes(3)
    assert c.sim.sim.n_active_modes == 3
    tip = beam_model.render_vertices[tip_vertex(beam_model)]
    c.click(tip + [0, 0, 1], [0, 0, -1])
    run_for(c, 0.1)
    z, _ = c.sim.sim.modal_state()
    assert np.all(z[3:] == 0) and np.any(z[:3] != 0)
    c.reset()                                            # parameters survive a reset
    assert c.sim.sim.stiffness_scale == 4.0 and c.sim.sim.n_active_modes == 3
    for bad in (lambda: c.set_stiffness_scale(0), lambda: c.set_damping(-1, 0), lambda: c.set_n_active_modes(0),
                lambda: c.set_n_active_modes(99), lambda: c.set_time_scale(-1), lambda: c.set_drag_mode("x"),
                lambda: c.set_click_tool("x"), lambda: c.set_poke_strength(-1), lambda: c.set_spring_factor(0),
                lambda: c.set_explore(True, mode=99)):
        with pytest.raises(OptionError):
            bad()


def test_stiffer_rings_faster(beam_model):
    """Stiffness scale 4 doubles the ring-down frequency of a released tip."""

    def ring_period(scale):
        c = ViewerController(beam_model, dt=DT)
        c.set_stiffness_scale(scale)
        c.set_damping(0.0, 0.0)
        c.set_n_active_modes(1)
        v = tip_vertex(beam_model)
        tip = beam_model.render_vertices[v]
        c.drag_start(tip)
        c.drag_update(tip + [0, 0, 0.05])
        run_for(c, 0.2)
        c.drag_end()
        z = []
        for _ in range(1000):                            # 10 s, sampled every 10 steps
            c.sim.step(10)
            z.append(c.sim.render_positions()[v, 2] - tip[2])
        z = np.array(z)
        i = np.flatnonzero((z[:-1] < 0) & (z[1:] >= 0))
        t_up = (i + z[i] / (z[i] - z[i + 1])) * 10 * DT     # upward zero crossings, interpolated
        assert len(t_up) >= 3
        return np.diff(t_up).mean()

    t1, t4 = ring_period(1.0), ring_period(4.0)
    assert t1 == pytest.approx(1 / beam_model.frequencies_hz[0], rel=0.01)
    assert t1 / t4 == pytest.approx(2.0, rel=0.01)


def test_gravity_sags_an_anchored_object(beam, beam_model, free_model):
    c = beam
    c.set_damping(0.05, 5.0)                             # heavy damping: settle quickly
    c.set_gravity(True)
    run_for(c, 3.0)
    disp = c.frame().render_positions - beam_model.render_vertices
    assert disp[tip_vertex(beam_model), 2] < -1e-3
    assert np.abs(disp[:, 2]).max() == pytest.approx(-disp[:, 2].min())   # all of it sags down
    c.set_gravity(False)
    free = ViewerController(free_model, dt=DT)
    assert not free.gravity_available
    with pytest.raises(OptionError, match="anchored"):
        free.set_gravity(True)


def test_mode_explorer_shows_the_mode_at_its_frequency(beam, beam_model):
    c = beam
    c.set_explore(True, mode=1, amplitude=0.1)
    f = c.mode_frequency_hz()
    assert f == pytest.approx(beam_model.frequencies_hz[1])
    c.advance(0.25 / f)                                  # a quarter period: the peak
    disp = c.frame().render_positions - beam_model.render_vertices
    assert np.linalg.norm(disp, axis=1).max() == pytest.approx(0.1 * c.size, rel=1e-3)
    shape = beam_model.render_basis(np.float64)[:, 1].reshape(-1, 3)
    cos = abs(np.sum(disp * shape)) / (np.linalg.norm(disp) * np.linalg.norm(shape))
    assert cos == pytest.approx(1.0, abs=1e-5)
    assert c.sim.time == 0.0                             # the simulation waits meanwhile
    c.advance(0.25 / f)                                  # half a period: back through rest
    np.testing.assert_allclose(c.frame().render_positions, beam_model.render_vertices, atol=1e-4 * c.size)
    # Touching the object leaves the explorer.
    tip = beam_model.render_vertices[tip_vertex(beam_model)]
    c.drag_start(tip)
    assert not c.explore


def test_frame_overlays(beam, beam_model):
    c = beam
    fr = c.frame()
    assert fr.render_positions.dtype == np.float32 and fr.displacement is None and fr.node_positions is None
    c.set_display(tets=True, color_by_displacement=True)
    tip = beam_model.render_vertices[tip_vertex(beam_model)]
    c.drag_start(tip)
    c.drag_update(tip + [0, 0, 0.05])
    run_for(c, 0.2)
    fr = c.frame()
    assert fr.node_positions.shape == (beam_model.n_nodes, 3)
    assert 0.045 < fr.displacement.max() < 0.08           # the tip is held 5 cm up (its corners tilt a bit more)
    assert len(fr.drag_targets) == 1
    serial = fr.serial
    c.advance(0.02)
    assert c.frame().serial > serial


def test_rejects_bad_construction(beam_model):
    with pytest.raises(OptionError):
        ViewerController(beam_model, dt=0)
    with pytest.raises(OptionError):
        ViewerController(beam_model, dt=math.nan)
    sp = SurfacePoint(0, np.array([1.0, 0, 0]))
    assert ViewerController(beam_model).sim.point_position(sp).shape == (3,)
