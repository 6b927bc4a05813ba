"""Simulation API: state handling, runtime changes, points, output buffers."""
from __future__ import annotations

import numpy as np
import pytest

import modaldef
from modaldef.errors import OptionError
from modaldef.runtime import Points, transition

from .conftest import dense_model


def _excite(sim, model):
    sim.apply_impulse([model.n_nodes - 1], [0.1, 0.2, -0.3])
    sim.step(5)


def test_snapshot_restore_replays_exactly(beam_model):
    sim = modaldef.Simulation(beam_model, 1 / 60)
    _excite(sim, beam_model)
    snap = sim.snapshot()
    sim.step(13)
    first = sim.displacements()
    t_first = sim.time
    sim.restore(snap)
    assert sim.time == snap.time
    sim.step(13)
    assert np.array_equal(sim.displacements(), first) and sim.time == t_first
    with pytest.raises(ValueError):
        snap.z[0] = 1.0                                   # snapshots are read-only


def test_back_up_and_substep_to_a_time(beam_model):
    # Backing up to a snapshot and stepping a shorter dt lands on the closed-form state at that time.
    sim = modaldef.Simulation(beam_model, 1 / 60)
    _excite(sim, beam_model)
    snap = sim.snapshot()
    sim.dt = 0.3 / 60
    sim.step()
    tr = transition(sim.eigenvalues, sim.gammas, 0.3 / 60)
    z, zd = snap.z, snap.zdot
    expect = tr.col_z * z + tr.col_v * zd
    got = np.stack(sim.modal_state())
    sim.restore(snap)
    assert np.abs(got - expect).max() <= 1e-14 * np.abs(expect).max()


def test_modal_state_roundtrip_reset_and_validation(beam_model):
    sim = modaldef.Simulation(beam_model, 0.01)
    z, zd = np.arange(20.0) * 1e-4, -np.arange(20.0) * 1e-3
    sim.set_modal_state(z, zd)
    gz, gzd = sim.modal_state()
    assert np.array_equal(gz, z) and np.array_equal(gzd, zd)
    gz[0] = 99.0                                          # a copy
    assert sim.modal_state()[0][0] == 0.0
    sim.step(3)
    sim.reset()
    assert sim.time == 0.0 and sim.energy() == 0.0
    with pytest.raises(OptionError, match=r"\(20,\)"):
        sim.set_modal_state(np.zeros(5), np.zeros(20))
    with pytest.raises(OptionError):
        sim.set_modal_state(np.full(20, np.nan), np.zeros(20))
    for bad in (0.0, -1.0, np.inf, "x"):
        with pytest.raises(OptionError):
            modaldef.Simulation(beam_model, bad)
    with pytest.raises(OptionError):
        modaldef.Simulation(beam_model, 0.01, damping=(-1.0, 0.0))
    with pytest.raises(OptionError):
        sim.stiffness_scale = 0.0
    with pytest.raises(OptionError):
        sim.n_active_modes = 21


def test_stiffness_scale_scales_frequencies(beam_model):
    # s = 4 doubles every frequency: the lowest mode returns after its halved period.
    sim = modaldef.Simulation(beam_model, 1e-3, damping=(0.0, 0.0))
    sim.stiffness_scale = 4.0
    assert np.allclose(sim.eigenvalues, 4.0 * beam_model.eigenvalues)
    z = np.zeros(20)
    z[0] = 1e-3
    sim.set_modal_state(z, np.zeros(20))
    period = 2 * np.pi / np.sqrt(4.0 * beam_model.eigenvalues[0])
    sim.dt = period / 100
    sim.step(100)
    assert sim.modal_state()[0][0] == pytest.approx(1e-3, rel=1e-12)
    sim.step(50)
    assert sim.modal_state()[0][0] == pytest.approx(-1e-3, rel=1e-12)


def test_damping_change_takes_effect(beam_model):
    sim = modaldef.Simulation(beam_model, 0.01, damping=(0.0, 0.0))
    _excite(sim, beam_model)
    e = sim.energy()
    sim.step(50)
    assert sim.energy() == pytest.approx(e, rel=1e-12)
    sim.damping = (0.0, 10.0)                             # energy decays like e^(-10 t)
    sim.step(50)
    assert sim.energy() < 0.05 * e
    assert sim.damping == (0.0, 10.0)


def test_active_modes_equal_a_truncated_model():
    full, _ = dense_model(size=(1.0, 0.1, 0.1), cells=(10, 2, 2), n_modes=20)
    small, _ = dense_model(size=(1.0, 0.1, 0.1), cells=(10, 2, 2), n_modes=8)
    a, b = modaldef.Simulation(full, 1 / 60), modaldef.Simulation(small, 1 / 60)
    a.n_active_modes = 8
    for sim, m in ((a, full), (b, small)):
        sim.set_gravity()
        sim.apply_force(Points.vertices([3, 50]), [[0.0, 1.0, 2.0], [1.0, 0.0, -1.0]])
        sim.step(40)
    assert np.abs(a.displacements() - b.displacements()).max() <= 1e-12 * np.abs(b.displacements()).max()
    assert np.abs(a.surface_positions() - b.surface_positions()).max() <= 1e-6
    assert np.all(a.modal_state()[0][8:] == 0)
    a.n_active_modes = 20                                 # the new modes start at rest
    a.step()
    assert a.energies()["elastic"][0] > 0


def test_surface_positions_float32_buffer(beam_model):
    sim = modaldef.Simulation(beam_model, 1 / 60)
    _excite(sim, beam_model)
    out = sim.surface_positions()
    assert out.dtype == np.float32 and out.shape == (beam_model.n_render_vertices, 3)
    U = beam_model.render_matrix()
    ref = beam_model.render_vertices + (U @ (beam_model.modes @ sim.modal_state()[0])).reshape(-1, 3)
    assert np.abs(out - ref).max() <= 1e-6 * np.abs(ref).max()
    again = sim.surface_positions()
    assert again is out                                   # the preallocated buffer
    mine = np.empty_like(out)
    assert sim.surface_positions(out=mine) is mine and np.array_equal(mine, out)
    # render vertices are points too
    verts = Points.vertices(np.arange(beam_model.n_render_vertices))
    assert np.abs(sim.point_positions(verts) - ref).max() <= 1e-14


def test_impulse_is_a_velocity_jump(beam_model):
    pts = Points.surface([4], [[0.5, 0.25, 0.25]])
    J = np.array([[0.0, 0.1, -0.2]])
    a = modaldef.Simulation(beam_model, 1 / 60)
    a.apply_impulse(pts, J)
    a.step()
    b = modaldef.Simulation(beam_model, 1 / 60)
    b.set_modal_state(np.zeros(20), pts.modal_rows(beam_model).T @ J.ravel())
    b.step()
    assert np.allclose(a.modal_state()[0], b.modal_state()[0], rtol=1e-14, atol=0)
    # right after the kick the point moves along the impulse (J^T S W W^T S^T J > 0)
    c = modaldef.Simulation(beam_model, 1e-9)
    c.apply_impulse(pts, J)
    c.step()
    assert (c.point_velocities(pts) @ J.ravel())[0] > 0


def test_held_force_release(beam_model):
    sim = modaldef.Simulation(beam_model, 1 / 60)
    h = sim.hold_force([beam_model.n_nodes - 1], [0.0, 0.0, -1.0])
    sim.step(10)
    assert sim.energy() > 0
    h.release()
    sim.reset()
    sim.step(10)
    assert sim.energy() == 0.0


def test_points_map_to_the_embedding(beam_model):
    m = beam_model
    tri = 12
    bary = np.array([[0.1, 0.6, 0.3]])
    p = Points.surface([tri], bary)
    verts = m.render_vertices[m.render_faces[tri]]
    assert np.allclose(p.rest_positions(m), bary @ verts, atol=1e-15)
    S = p.matrix(m)
    assert S.shape == (3, 3 * m.n_nodes) and np.allclose(S.sum(axis=1), 1.0)
    e = Points.embedded([5], [[0.25, 0.25, 0.25, 0.25]])
    assert np.allclose(e.rest_positions(m), m.rest_positions[m.tets[5]].mean(axis=0))
    with pytest.raises(OptionError, match="out of range"):
        Points.nodes([m.n_nodes]).check(m)
    with pytest.raises(OptionError, match="sum to 1"):
        Points.surface([0], [[0.5, 0.5, 0.5]])
    with pytest.raises(OptionError, match=r"\(2, 3\)"):
        Points.surface([0, 1], [[1.0, 0.0, 0.0]])
    sim = modaldef.Simulation(m, 0.01)
    with pytest.raises(OptionError, match="out of range"):
        sim.pin(Points.vertices([m.n_render_vertices + 3]))
    with pytest.raises(OptionError, match=r"\(1, 3\)"):
        sim.apply_force([0], np.ones((2, 3)))


def test_per_mode_and_dense_steppers_agree(beam_model, monkeypatch):
    # Models with many modes step mode by mode; small ones with one dense product: same physics.
    import modaldef.runtime.modal as modal

    def run():
        sim = modaldef.Simulation(beam_model, 1 / 60)
        sim.set_gravity()
        sim.n_active_modes = 15
        h = sim.drag(Points.nodes([beam_model.n_nodes - 1]), beam_model.rest_positions[-1:] + 0.01)
        sim.apply_impulse([50], [0.0, 0.2, 0.0])
        sim.step(7)
        h.release()
        sim.step(30)
        return np.concatenate(sim.modal_state())

    dense = run()
    monkeypatch.setattr(modal, "DENSE_MAX_MODES", 0)
    per_mode = run()
    assert np.abs(dense - per_mode).max() <= 1e-12 * np.abs(dense).max()
