"""The viewer's interaction logic on a model (a one-body scene), without a browser: the methods the
viser callbacks call, checked on physics.

drag (constraint and spring), release and ring-down, pin, unpin by clicking, poke, reset, pause,
single step, every GUI parameter, the display overlays and the mode explorer.  (Scenes of several
bodies: test_scene_controller.py.)
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import modaldef
from modaldef.errors import OptionError
from modaldef.viewer.controller import GRAB_HZ, ViewerController

DT = 1e-3


def run_for(c: ViewerController, seconds: float) -> None:
    """Advance simulated time by `seconds`, in display-sized ticks (as the simulation thread does)."""
    for _ in range(round(seconds / 0.02)):
        c.advance(0.02, budget=math.inf)


def tip_vertex(model) -> int:
    return int(np.argmax(model.render_vertices[:, 0] + 1e-3 * model.render_vertices[:, 2]))


def grab_at(c: ViewerController, position, client: int = 0):
    """Grab the surface point nearest `position` (3,), the pointer on it; returns the Grab."""
    hit, dist = c.nearest(0, position)
    assert dist < 1e-6
    return c.grab(hit, client=client)


def grabbed_point(c: ViewerController, client: int = 0) -> np.ndarray:
    g = c.grabs[client]
    return c.point_position(g.body, g.point)


@pytest.fixture
def beam(beam_model):
    return ViewerController.from_model(beam_model, dt=DT)


def test_a_model_is_a_one_body_scene(beam, beam_model, free_model):
    c = beam
    assert c.n_bodies == 1 and bool(c.scene.anchored[0]) and c.drag_mode == "constraint"
    np.testing.assert_allclose(c.frame().vertices[0], beam_model.render_vertices, atol=1e-6)
    assert not c.describe()["gravity"] and c.gravity_available       # available, off at the start
    free = ViewerController.from_model(free_model, dt=DT)
    assert not bool(free.scene.anchored[0]) and free.drag_mode == "spring" and not free.gravity_available


def test_constraint_drag_moves_the_point_to_the_pointer(beam, beam_model):
    c = beam
    tip = beam_model.render_vertices[tip_vertex(beam_model)]
    grab_at(c, tip)
    delta = np.array([0.0, 0.02, 0.08])
    c.drag_to(tip + delta)
    run_for(c, 0.4)                              # the target glides (20 ms) then holds
    np.testing.assert_allclose(grabbed_point(c), tip + delta, atol=1e-6)
    # The rest of the beam bends the same way, less near the clamp.
    disp = c.frame().vertices[0] - beam_model.render_vertices
    mid = np.argmin(np.abs(beam_model.render_vertices[:, 0] - 0.5) + np.abs(beam_model.render_vertices[:, 2] - 0.05))
    assert 0 < disp[mid, 2] < 0.08
    assert c.describe()["n_drags"] == 1 and c.describe()["n_constraints"] == 1


def test_release_rings_down(beam, beam_model):
    c = beam
    v = tip_vertex(beam_model)
    tip = beam_model.render_vertices[v]
    grab_at(c, tip)
    c.drag_to(tip + [0, 0, 0.1])
    run_for(c, 0.4)
    c.release()
    assert c.describe()["n_constraints"] == 0
    e0 = c.scene.energy()
    z, energies = [], []
    for _ in range(150):                         # 3 s
        c.advance(0.02, budget=math.inf)
        z.append(c.frame().vertices[0][v, 2] - tip[2])
        energies.append(c.scene.energy())
    z = np.array(z)
    # It swings through rest both ways (rings) while the energy decays (Rayleigh damping).
    assert z.max() > 0.02 and z.min() < -0.02
    assert energies[-1] < 0.3 * e0
    assert np.all(np.diff(energies) <= 1e-9 * e0)


def test_spring_drag_pulls_towards_the_pointer_but_lags(beam, beam_model):
    c = beam
    c.set_drag_mode("spring")
    tip = beam_model.render_vertices[tip_vertex(beam_model)]
    grab_at(c, tip)
    c.drag_to(tip + [0, 0, 0.1])
    run_for(c, 0.1)
    p = grabbed_point(c)
    assert 0 < p[2] - tip[2] < 0.1                      # moved up, not (yet) all the way
    run_for(c, 4.0)
    p = grabbed_point(c)
    # At rest against the spring: the beam's stiffness at the tip balances it, so it stops short.
    assert 0.02 < p[2] - tip[2] < 0.1
    # The anchored body's spring is its mass times its first mode's omega^2 at the default setting.
    assert c.spring_omega(0) == pytest.approx(math.sqrt(beam_model.eigenvalues[0]))
    c.release()
    assert c.describe()["n_constraints"] == 0 and not c.scene.held_forces


@pytest.mark.parametrize("hz", [GRAB_HZ, 10.0])
def test_stiff_springs_stay_stable(blob_model, hz):
    """At the grab-stiffness slider's top, the spring still settles instead of blowing up."""
    c = ViewerController.from_model(blob_model, dt=DT)
    c.set_drag_mode("spring")
    c.set_grab_stiffness(hz)
    v = blob_model.render_vertices
    head = v[np.argmax(v[:, 0])]
    grab_at(c, head)
    c.drag_to(head + [0, 0, 0.05])
    energies = []
    for _ in range(20):
        run_for(c, 0.1)
        energies.append(c.scene.energy())
    rise = (grabbed_point(c) - head)[2]
    assert 0.0 < rise <= 0.05 + 1e-6
    assert np.all(np.isfinite(energies)) and max(energies) < 1e3
    assert max(energies[10:]) <= 1.05 * max(energies[:10])   # bounded: nothing grows on the spring


def test_pin_holds_while_a_poke_shakes_the_rest(blob_model):
    c = ViewerController.from_model(blob_model, dt=DT)
    v = blob_model.render_vertices
    head = v[np.argmax(v[:, 0])]
    pid = c.pin_at(head)
    pin = c.pins[pid]
    pinned = c.scene.point_positions(0, pin.points)[0].copy()
    # Poke the tail, downwards.
    tail = v[np.argmin(v[:, 0])]
    assert c.click(tail + [0, 0, 1.0], [0, 0, -1]) == "poke"
    moved = 0.0
    for _ in range(25):
        c.advance(0.02, budget=math.inf)
        np.testing.assert_allclose(c.scene.point_positions(0, pin.points)[0], pinned, atol=1e-7)
        moved = max(moved, np.abs(c.frame().vertices[0] - v).max())
    assert moved > 1e-3


def test_shift_click_pins_and_clicking_a_pin_removes_it(beam, beam_model):
    c = beam
    tip = beam_model.render_vertices[tip_vertex(beam_model)]
    o, d = tip + [0, 0, 1.0], np.array([0, 0, -1.0])
    assert c.click(o, d, modifier="shift") == "pin"
    assert len(c.pins) == 1 and c.describe()["n_constraints"] == 1
    assert c.click(o, d) == "unpin"                    # the ray passes through the pin marker
    assert c.pins == {} and c.describe()["n_constraints"] == 0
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
    hit = c.pick(aim - 2 * d, d)
    assert hit is not None
    j = c.poke(hit, d)
    # An anchored body's poke unit rings it at a few % of its size: mass x size x omega_1 x 0.02.
    unit = 0.02 * beam_model.mass * c.body_sizes[0] * math.sqrt(beam_model.eigenvalues[0])
    np.testing.assert_allclose(j, unit * d)
    c.single_step(1)
    pts = modaldef.Points.surface([hit.face], hit.bary[None])
    vel = c.scene.point_velocities(0, pts)[0]
    # The struck point moves along the blow (the mobility matrix R R^T is positive semi-definite) ...
    assert vel @ d > 0
    # ... and the energy given is 1/2 |R^T J|^2 (M-orthonormal modes), less one step of spring-back.
    R = pts.modal_rows(beam_model)
    assert c.scene.energy() == pytest.approx(0.5 * np.sum((R.T @ j) ** 2), rel=2e-2)


def test_reset_pause_and_single_step(beam, beam_model):
    c = beam
    tip = beam_model.render_vertices[tip_vertex(beam_model)]
    c.pin_at(tip)
    c.click(tip + [-0.4, 0, 1], [0, 0, -1])
    run_for(c, 0.2)
    assert c.reset()
    assert c.pins == {} and c.describe()["n_constraints"] == 0 and c.scene.time == 0.0
    np.testing.assert_allclose(c.frame().vertices[0], beam_model.render_vertices, atol=1e-7)
    c.set_paused(True)
    assert c.advance(0.5) == 0 and c.scene.time == 0.0
    c.single_step()
    assert c.steps == c.steps_per_frame == round(1 / (60 * DT))
    c.set_paused(False)
    assert c.advance(0.01, budget=math.inf) == 10


def test_time_scale_and_fixed_dt_substeps(beam):
    c = beam
    c.set_time_scale(0.5)
    steps = sum(c.advance(0.0123, budget=math.inf) for _ in range(100))
    # 1.23 s of wall time at half speed, in whole steps of dt; the remainder carries over.
    assert steps == int(100 * 0.0123 * 0.5 / DT + 1e-6)
    assert c.scene.time == pytest.approx(steps * DT)
    # A long stall is not caught up all at once (no spiral of death).
    assert c.advance(10.0, budget=math.inf) == round(c.max_lag * 0.5 / DT)


def test_parameters_reach_the_simulation(beam, beam_model):
    c = beam
    c.set_stiffness_scale(4.0)
    assert c.scene.modal_parameters(0)["stiffness_scale"] == 4.0
    assert c.mode_frequency_hz(0) == pytest.approx(2 * beam_model.frequencies_hz[0])
    c.set_damping(1e-3, 2.0)
    assert c.scene.modal_parameters(0)["damping"] == (1e-3, 2.0)
    c.set_damping_scale(0.5)
    assert c.scene.modal_parameters(0)["damping"] == (5e-4, 1.0)
    c.set_n_active_modes(3)
    assert c.scene.modal_parameters(0)["n_active_modes"] == 3
    tip = beam_model.render_vertices[tip_vertex(beam_model)]
    c.click(tip + [0, 0, 1], [0, 0, -1])
    run_for(c, 0.1)
    z, _ = c.scene.modal_state(0)
    assert np.all(z[3:] == 0) and np.any(z[:3] != 0)
    assert c.reset()                                     # parameters survive a reset
    p = c.scene.modal_parameters(0)
    assert (p["stiffness_scale"], p["n_active_modes"], p["damping"]) == (4.0, 3, (5e-4, 1.0))
    for bad in (lambda: c.set_stiffness_scale(0), lambda: c.set_damping(-1, 0), lambda: c.set_n_active_modes(0),
                lambda: c.set_n_active_modes(99), lambda: c.set_time_scale(-1), lambda: c.set_drag_mode("x"),
                lambda: c.set_click_tool("x"), lambda: c.set_poke_strength(-1), lambda: c.set_grab_stiffness(0),
                lambda: c.set_explore(True, mode=99), lambda: c.set_explore(True, body=3)):
        with pytest.raises(OptionError):
            bad()


def test_stiffer_rings_faster(beam_model):
    """Stiffness scale 4 doubles the ring-down frequency of a released tip."""

    def ring_period(scale):
        c = ViewerController.from_model(beam_model, dt=DT)
        c.set_stiffness_scale(scale)
        c.set_damping(0.0, 0.0)
        c.set_n_active_modes(1)
        v = tip_vertex(beam_model)
        tip = beam_model.render_vertices[v]
        grab_at(c, tip)
        c.drag_to(tip + [0, 0, 0.05])
        run_for(c, 0.2)
        c.release()
        z = []
        for _ in range(1000):                            # 10 s, sampled every 10 steps
            c.scene.step(10)
            z.append(c.scene.vertices(0)[v, 2] - tip[2])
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
    disp = c.frame().vertices[0] - beam_model.render_vertices
    assert disp[tip_vertex(beam_model), 2] < -1e-3
    assert np.abs(disp[:, 2]).max() == pytest.approx(-disp[:, 2].min())   # all of it sags down
    c.set_gravity(False)
    free = ViewerController.from_model(free_model, dt=DT)
    assert not free.gravity_available
    with pytest.raises(OptionError, match="anchored"):
        free.set_gravity(True)


def test_mode_explorer_shows_the_mode_at_its_frequency(beam, beam_model):
    c = beam
    c.set_explore(True, mode=1, amplitude=0.1)
    f = c.mode_frequency_hz()
    assert f == pytest.approx(beam_model.frequencies_hz[1])
    c.advance(0.25 / f)                                  # a quarter period: the peak
    disp = c.frame().vertices[0] - beam_model.render_vertices
    assert np.linalg.norm(disp, axis=1).max() == pytest.approx(0.1 * c.body_sizes[0], rel=1e-3)
    shape = beam_model.render_basis(np.float64)[:, 1].reshape(-1, 3)
    cos = abs(np.sum(disp * shape)) / (np.linalg.norm(disp) * np.linalg.norm(shape))
    assert cos == pytest.approx(1.0, abs=1e-5)
    assert c.scene.time == 0.0                           # the simulation waits meanwhile
    c.advance(0.25 / f)                                  # half a period: back through rest
    np.testing.assert_allclose(c.frame().vertices[0], beam_model.render_vertices, atol=1e-4 * c.size)
    # Touching the object leaves the explorer.
    grab_at(c, beam_model.render_vertices[tip_vertex(beam_model)])
    assert not c.explore


def test_frame_overlays(beam, beam_model):
    c = beam
    fr = c.frame()
    assert fr.vertices[0].dtype == np.float32 and fr.displacement is None and fr.node_positions is None
    c.set_display(tets=True, color_by_displacement=True)
    tip = beam_model.render_vertices[tip_vertex(beam_model)]
    grab_at(c, tip)
    c.drag_to(tip + [0, 0, 0.05])
    run_for(c, 0.2)
    fr = c.frame()
    assert fr.node_positions[0].shape == (beam_model.n_nodes, 3)
    assert 0.045 < fr.displacement[0].max() < 0.08        # the tip is held 5 cm up (its corners tilt a bit more)
    assert len(fr.grabs) == 1
    serial = fr.serial
    c.advance(0.02)
    assert c.frame().serial > serial


def test_rejects_bad_construction(beam_model):
    with pytest.raises(OptionError):
        ViewerController.from_model(beam_model, dt=0)
    with pytest.raises(OptionError):
        ViewerController.from_model(beam_model, dt=math.nan)
    with pytest.raises(OptionError):
        ViewerController.from_model(beam_model, drag_mode="rubber")
