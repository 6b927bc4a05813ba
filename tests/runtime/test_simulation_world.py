"""Simulation is a scene of one body: its steps are the world's step function, its constraints
the body's ModalStage, and what it adds to a scene (node and modal-vector inputs, force points,
the constraint report) works in any scene of anchored bodies that nothing can touch."""
from __future__ import annotations

import numpy as np
import pytest

import modaldef
from modaldef import OptionError, Points
from modaldef.runtime import Scene
from modaldef.runtime.step import step as world_step
from modaldef.runtime.modal import ModalStage


@pytest.fixture(scope="module")
def beam():
    return modaldef.precompute("beam:0.6,0.06,0.06:12", fix_box=[(-1, -1, -1, 1e-6, 1, 1)], modes=12,
                               young=1e6, poisson=0.3, density=1000.0, damping=(1e-3, 2.0))


@pytest.fixture(scope="module")
def free_box():
    return modaldef.precompute("box:0.3,0.2,0.2:3,2,2", modes=8, young=2e5)


def _tip(model):
    return int(np.argmax(model.rest_positions[:, 0]))


def test_a_simulation_steps_by_the_world_step_function(beam, monkeypatch):
    sim = modaldef.Simulation(beam, dt=1e-3)
    assert isinstance(sim.scene, Scene) and sim.scene.n_bodies == 1 and bool(sim.scene.anchored[0])
    calls = []
    real = world_step

    def counting(*args, **kw):
        calls.append(kw.get("stages", args[6] if len(args) > 6 else None))
        return real(*args, **kw)

    monkeypatch.setattr("modaldef.runtime.scene.step", counting)
    tip = Points.nodes([_tip(beam)])
    h = sim.drag(tip, beam.rest_positions[[_tip(beam)]] + [0.0, 0.0, 0.01])
    sim.step(3)
    assert len(calls) == 3 and all(s and isinstance(s[0][1], ModalStage) for s in calls)
    assert sim._stage is calls[0][0][1]                       # the body's stage met the constraint
    np.testing.assert_allclose(sim.point_positions(tip), h.target, rtol=0, atol=1e-13)
    h.release()
    calls.clear()
    sim.step(5)                                               # nothing to meet: the world's modal steps
    assert calls and all(not s for s in calls)


def test_a_free_model_is_held_by_its_frame_and_only_its_modes_move(free_box):
    sim = modaldef.Simulation(free_box, dt=1e-3)
    assert bool(sim.scene.anchored[0]) and sim.scene.spec["body"][0]["hold_frame"]
    corner = Points.nodes([0])
    sim.apply_impulse(corner, [[0.0, 0.0, 0.05]])
    sim.step(50)
    np.testing.assert_array_equal(sim.scene.body_positions[0], np.asarray(free_box.center_of_mass))
    # the rest positions move by the elastic modes only: they carry no net momentum (M-orthogonal
    # to translation), so the mass-weighted mean velocity of the nodes is zero
    m = free_box.node_masses()
    assert np.abs(m @ sim.velocities()).max() <= 1e-12 * np.abs(m[:, None] * sim.velocities()).sum()
    assert np.abs(sim.displacements()).max() > 1e-6
    # a scene file says the same with hold_frame = true
    sc = Scene.from_models([free_box], dt=1e-3, gravity=[0, 0, 0], body=[{"hold_frame": True}])
    sc.apply_impulse(0, corner, [[0.0, 0.0, 0.05]])
    sc.step(50)
    np.testing.assert_allclose(sc.modal_state(0)[0], sim.modal_state()[0], rtol=0, atol=1e-15)
    with pytest.raises(OptionError, match="hold_frame"):
        Scene.from_models([free_box], body=[{"hold_frame": "yes"}])


def test_modal_inputs_force_points_and_the_report_work_in_a_placed_scene_body(beam):
    """The beam placed turned a quarter about z and moved: the scene's modal inputs, a velocity
    constraint forced at other points, a drag and the report are the Simulation's in the body's
    own frame (targets turned in, forces turned out)."""
    from modaldef.rigid import quaternion as quat

    q = [np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]
    R, p = quat.to_matrix(np.array(q)), np.array([1.0, 2.0, 0.5])
    sc = Scene.from_models([beam], dt=1e-3, gravity=[0, 0, 0], body=[{"position": list(p), "orientation": q}])
    sim = modaldef.Simulation(beam, dt=1e-3)
    tip, mid = Points.nodes([_tip(beam)]), Points.nodes([beam.n_nodes // 2, beam.n_nodes // 3])
    rng = np.random.default_rng(4)
    g = rng.normal(size=beam.n_modes)
    z0, v0 = rng.normal(size=beam.n_modes) * 1e-4, rng.normal(size=beam.n_modes) * 1e-3
    sc.set_modal_state(0, z0, v0)
    sim.set_modal_state(z0, v0)
    sc.apply_modal_force(0, g)
    sim.apply_modal_force(g)
    sc.apply_modal_impulse(0, 0.1 * g)
    sim.apply_modal_impulse(0.1 * g)
    v_local = np.array([[0.0, 0.01, 0.05]])
    a = sc.constrain_velocity(0, tip, v_local @ R.T, force_points=mid)
    b = sim.constrain_velocity(tip, v_local, force_points=mid)
    a.max_force = np.inf
    for _ in range(20):
        sc.step()
        sim.step()
    np.testing.assert_allclose(sc.modal_state(0)[0], sim.modal_state()[0], rtol=0,
                               atol=1e-12 * np.abs(sim.modal_state()[0]).max())
    np.testing.assert_allclose(sc.point_velocities(0, tip), v_local @ R.T, rtol=0, atol=1e-9 * 0.05)
    np.testing.assert_allclose(sim.point_velocities(tip), v_local, rtol=0, atol=1e-9 * 0.05)
    assert a.force.shape == (2, 3) and np.abs(a.force).max() > 0       # at the force points
    np.testing.assert_allclose(a.force, b.force @ R.T, rtol=0, atol=1e-9 * np.abs(b.force).max())
    rep = sc.constraint_report(0)
    assert rep is not None and rep.feasible and rep.n_rows == 3 and rep.n_force_dofs == 6
    assert rep == sim.constraint_report()
    a.release()
    b.release()
    home = beam.rest_positions[[_tip(beam)]] + [0.0, 0.0, 0.004]
    c = sc.drag(0, tip, home @ R.T + p)               # a model point X is placed at p + R X
    c.max_force = np.inf
    d = sim.drag(tip, home)
    for _ in range(10):
        sc.step()
        sim.step()
    np.testing.assert_allclose(sc.point_positions(0, tip), c.target, rtol=0, atol=1e-13)
    np.testing.assert_allclose(c.force, d.force @ R.T, rtol=0, atol=1e-9 * np.abs(d.force).max())
    # force points need a world where the stages solve: with a ground they are refused
    grounded = Scene.from_models([beam], dt=1e-3, ground=[{"point": [0, 0, -1.0]}])
    with pytest.raises(OptionError, match="force_points"):
        grounded.pin(0, tip, force_points=mid)


def test_each_new_constraint_set_gets_its_own_stage(beam):
    """Drags made and released one after another on different points (Python reuses the freed
    handles' memory, so their ids repeat): every step meets the drag that is there now."""
    import gc

    sc = Scene.from_models([beam], dt=1e-3, gravity=[0, 0, 0])
    X = beam.rest_positions
    nodes = np.argsort(-X[:, 0])[:12]                      # points near the free end
    for i, node in enumerate(nodes):
        pts = Points.nodes([int(node)])
        target = X[[node]] + [0.0, 0.0, 0.002 * (1 + i % 3)]
        c = sc.drag(0, pts, target)
        c.max_force = np.inf
        sc.step()
        np.testing.assert_allclose(sc.point_positions(0, pts), target, rtol=0, atol=1e-12)
        c.release()
        del c
        gc.collect()
        sc.step()
