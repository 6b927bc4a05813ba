"""One world: anchored and free bodies in one scene, with contact, joints and manipulation
constraints on both kinds (paper 3.4)."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse.linalg as spla

import modaldef
from modaldef import OptionError, Points
from modaldef.runtime import Scene

BEAM = {"shape": "beam:0.6,0.06,0.06:20", "fix_box": [[-1, -1, -1, 1e-6, 1, 1]], "young": 5e7,
        "poisson": 0.3, "density": 1000.0, "modes": 20, "damping": [1e-4, 40.0], "position": [0, 0, 0.5]}
BOX = {"shape": "box:0.06,0.06,0.06:2,2,2", "young": 2e7, "poisson": 0.3, "density": 2000.0, "modes": 6,
       "damping": [1e-4, 40.0], "position": [0.45, 0.03, 0.5 + 0.06 + 0.03 + 0.001]}


def _settle(sc: Scene, seconds: float):
    worst = 0.0
    for _ in range(int(round(seconds / sc.dt))):
        info = sc.step()
        worst = max(worst, info.max_penetration)
    return worst


def _tip_z(sc: Scene) -> float:
    """Mean vertical displacement of the beam's free-end nodes [m]."""
    X = sc.bodies.bodies[0].model.rest_positions
    tip = X[:, 0] > X[:, 0].max() - 1e-9
    return float(sc.displacements(0)[tip, 2].mean())


@pytest.mark.slow
def test_box_resting_on_a_clamped_beam_bends_it_as_a_static_fem_solve():
    alone = Scene.from_dict({"dt": 2e-3, "body": [dict(BEAM)]})
    both = Scene.from_dict({"dt": 2e-3, "body": [dict(BEAM), dict(BOX)]})
    assert list(both.anchored) == [True, False]
    _settle(alone, 1.5)
    worst = _settle(both, 1.5)
    assert np.linalg.norm(both.body_velocities[1]) < 1e-3          # the box has come to rest on it
    box_share = _tip_z(both) - _tip_z(alone)
    # the reference: K u = f on the full mesh, the box's weight spread over the top nodes under it
    model = both.bodies.bodies[0].model
    X = model.rest_positions
    lo, hi = np.array([0.42, 0.0]), np.array([0.48, 0.06])
    top = np.nonzero((X[:, 2] > 0.06 - 1e-9) & np.all((X[:, :2] >= lo - 1e-9) & (X[:, :2] <= hi + 1e-9), axis=1))[0]
    edge = np.isclose(X[top, :2], lo) | np.isclose(X[top, :2], hi)
    w = np.prod(np.where(edge, 0.5, 1.0), axis=1)
    f = np.zeros(3 * model.n_nodes)
    f[3 * top + 2] = -both.masses[1] * 9.81 * w / w.sum()
    free = np.setdiff1d(np.arange(3 * model.n_nodes), (3 * model.fixed_nodes[:, None] + np.arange(3)).ravel())
    K = model.stiffness_matrix().tocsc()[free][:, free]
    u = np.zeros(3 * model.n_nodes)
    u[free] = spla.spsolve(K, f[free])
    tip = X[:, 0] > X[:, 0].max() - 1e-9
    ref = float(u.reshape(-1, 3)[tip, 2].mean())
    # (the issue asks for 10 %; measured 0.09 %: the contact forces carry the box's weight alone)
    assert ref < 0 and abs(box_share - ref) <= 0.02 * abs(ref), (box_share, ref)
    assert worst <= both.world.penetration_tolerance                 # nothing sinks in


def _free_box(gravity=(0.0, 0.0, 0.0), modes=10):
    return Scene.from_dict({"dt": 1e-3, "gravity": list(gravity),
                            "body": [{"shape": "box:0.2,0.1,0.1:4,2,2", "young": 1e5, "modes": modes,
                                      "position": [0, 0, 1], "damping": [1e-3, 1.0]}]})


def test_a_dragged_free_body_meets_its_target_and_gains_exactly_the_constraint_impulse():
    sc = _free_box()
    p = sc.surface_point(0, [0.1, 0.05, 1.05])
    x0 = sc.point_positions(0, p)[0]
    h = sc.drag(0, p, x0)
    m = float(sc.masses[0])
    impulse = np.zeros(3)
    for i in range(300):
        t = (i + 1) * sc.dt
        # (a target that starts smoothly: one that jumped in velocity would be approached within
        # the constraint's max_force, not met at once)
        target = x0 + [0.2 * (1 - np.cos(2 * np.pi * t)), 0.1 * t * t, 0.05 * t ** 3]
        h.move(target)
        sc.step()
        impulse += h.force[0] * sc.dt
        assert np.linalg.norm(sc.point_positions(0, p)[0] - target) <= 1e-12
        assert h.error <= 1e-12
        np.testing.assert_allclose(m * sc.body_velocities[0], impulse, rtol=0, atol=1e-12 * np.linalg.norm(impulse) + 1e-15)
    assert np.linalg.norm(impulse) > 0.05                  # it was pulled hard
    h.release()
    assert sc.constraints == ()
    P = m * sc.body_velocities[0]
    L = sc.body_angular_momenta[0]
    sc.step(200)
    np.testing.assert_allclose(m * sc.body_velocities[0], P, rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(sc.body_angular_momenta[0], L, rtol=1e-9, atol=1e-14)


@pytest.mark.slow
def test_a_pinned_free_body_swings_below_its_pin_without_gaining_energy():
    sc = _free_box(gravity=(0, 0, -9.81), modes=0)
    p = sc.surface_point(0, [0.1, 0.05, 1.05])
    pin = sc.pin(0, p)
    x_pin = sc.point_positions(0, p)[0]
    e0 = sc.energy()
    d = np.linalg.norm(sc.body_positions[0] - x_pin)
    com = []
    for _ in range(3000):
        sc.step()
        assert np.linalg.norm(sc.point_positions(0, p)[0] - x_pin) <= 1e-12
        com.append(sc.body_positions[0])
    com = np.array(com)
    # a rigid body on a ball joint: energy kept (RATTLE-like settling of the joint velocities),
    # its centre of mass on the sphere about the pin, below it on average
    assert abs(sc.energy() - e0) <= 1e-6 * abs(e0)
    np.testing.assert_allclose(np.linalg.norm(com - x_pin, axis=1), d, rtol=1e-9)
    assert com[:, 2].mean() < x_pin[2] - 0.5 * d
    assert pin.force.shape == (1, 3) and pin.force[0, 2] > 0        # it holds the body up


def test_a_pinned_anchored_body_and_the_simulation_agree():
    """Pinning a point of an anchored body in a scene is the Simulation's position constraint."""
    model = modaldef.precompute("beam:0.6,0.06,0.06:12", fix_box=[(-1, -1, -1, 1e-6, 1, 1)], modes=12,
                                young=1e6, poisson=0.3, density=1000.0, damping=(1e-3, 20.0))
    tip = Points.nodes([int(np.argmax(model.rest_positions[:, 0]))])
    sc = Scene.from_models(model, dt=1e-3, gravity=[0, 0, -9.81])
    sim = modaldef.Simulation(model, dt=1e-3)
    sim.set_gravity((0, 0, -9.81))
    target = model.rest_positions[tip.ids] + [0, 0.01, 0.02]
    a = sc.drag(0, tip, target)
    b = sim.drag(tip, target)
    sc.step(1500)
    sim.step(1500)
    np.testing.assert_allclose(sc.point_positions(0, tip), target, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sim.point_positions(tip), target, rtol=0, atol=1e-12)
    # at rest both hold the same static shape with the same force (the scene also settles the
    # point's velocity each step, the Simulation meets the position only: they differ on the way)
    u = sim.displacements()
    np.testing.assert_allclose(sc.displacements(0), u, rtol=0, atol=1e-6 * np.abs(u).max())
    np.testing.assert_allclose(a.force, b.force, rtol=1e-5, atol=1e-6 * np.abs(b.force).max())


def test_a_dragged_anchored_body_with_nothing_to_touch_steps_as_the_simulation():
    """With no ground and nothing to collide with, a scene of anchored bodies meets its position
    constraints by the exact modal solve of paper 3.4.1: step by step the Simulation's, to round-off."""
    model = modaldef.precompute("beam:0.6,0.06,0.06:12", fix_box=[(-1, -1, -1, 1e-6, 1, 1)], modes=12,
                                young=1e6, poisson=0.3, density=1000.0, damping=(1e-3, 2.0))
    pts = Points.nodes([int(np.argmax(model.rest_positions[:, 0])), int(model.n_nodes // 2)])
    sc = Scene.from_models(model, dt=1e-3, gravity=[0, 0, -9.81])
    sim = modaldef.Simulation(model, dt=1e-3)
    sim.set_gravity((0, 0, -9.81))
    rest = model.rest_positions[pts.ids]
    a = sc.drag(0, pts, rest)
    a.max_force = np.inf                          # no approach limit: the target is met every step
    b = sim.drag(pts, rest)
    for k in range(1, 301):
        target = rest + 0.03 * np.sin(2 * np.pi * 2.0 * k * 1e-3) * np.array([0.0, 0.3, 1.0])
        a.move(target)
        b.move(target)
        sc.step()
        sim.step()
        np.testing.assert_allclose(sc.point_positions(0, pts), target, rtol=0, atol=1e-12)
    z_sc, v_sc = sc.modal_state(0)
    z_sim, v_sim = sim.modal_state()
    np.testing.assert_allclose(z_sc, z_sim, rtol=0, atol=1e-10 * np.abs(z_sim).max())
    np.testing.assert_allclose(v_sc, v_sim, rtol=0, atol=1e-10 * np.abs(v_sim).max())
    np.testing.assert_allclose(a.force, b.force, rtol=0, atol=1e-8 * np.abs(b.force).max())


def test_scene_file_pins_drags_and_anchors(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text("""
dt = 0.002
gravity = [0, 0, -9.81]
[[body]]
shape = "beam:0.6,0.06,0.06:12"
fix_box = [[-1, -1, -1, 1e-6, 1, 1]]
young = 1e6
modes = 10
position = [0, 0, 0.5]
[[body]]
shape = "box:0.1,0.1,0.1:2,2,2"
position = [0.3, 0.5, 0.5]
modes = 4
[[pin]]
body = 1
point = [0.35, 0.55, 0.55]
[[drag]]
body = 0
point = [0.6, 0.03, 0.56]
path = [[0.0, 0.6, 0.03, 0.56], [0.2, 0.6, 0.03, 0.66]]
release = 0.3
""")
    sc = Scene.from_toml(path)
    assert list(sc.anchored) == [True, False]
    pin, drag = sc.constraints
    x_pin = sc.point_positions(1, pin.points)[0]
    sc.step(100)                                      # t = 0.2: the drag's path ends here
    np.testing.assert_allclose(sc.point_positions(0, drag.points)[0], [0.6, 0.03, 0.66], atol=1e-3)
    assert np.linalg.norm(sc.point_positions(1, pin.points)[0] - x_pin) <= 1e-12
    sc.step(60)                                       # released at 0.3 s
    assert not drag.active and pin.active
    rec = sc.run(duration=0.02)
    assert rec["body_anchored"].tolist() == [True, False]
    np.testing.assert_array_equal(rec["body_positions"][:, 0], np.broadcast_to(rec["body_positions"][0, 0], (len(rec["time"]), 3)))


def test_anchored_bodies_refuse_velocities_and_bad_keys_are_named(tmp_path):
    with pytest.raises(OptionError, match="anchored.*velocity"):
        Scene.from_dict({"body": [dict(BEAM, velocity=[1, 0, 0])]})
    with pytest.raises(OptionError, match="fix_box"):
        Scene.from_dict({"body": [dict(BEAM, fix_box=[[0, 0, 0, 1, 1]])]})
    with pytest.raises(OptionError, match="pin\\[0\\].body"):
        Scene.from_dict({"body": [dict(BEAM)], "pin": [{"body": 3, "point": [0, 0, 0]}]})
    with pytest.raises(OptionError, match="keyframe times must increase"):
        Scene.from_dict({"body": [dict(BEAM)], "drag": [{"body": 0, "point": [0, 0, 0],
                                                          "path": [[0.1, 0, 0, 0], [0.0, 0, 0, 1]]}]})


def test_an_anchored_body_under_gravity_moves_as_the_simulation():
    model = modaldef.precompute("beam:0.6,0.06,0.06:12", fix_box=[(-1, -1, -1, 1e-6, 1, 1)], modes=12,
                                young=1e6, poisson=0.3, density=1000.0, damping=(1e-3, 2.0))
    sc = Scene.from_models(model, dt=1e-3, gravity=[0, 0, -9.81], body=[{"position": [1.0, 2.0, 3.0]}])
    sim = modaldef.Simulation(model, dt=1e-3)
    sim.set_gravity((0, 0, -9.81))
    for _ in range(5):
        sc.step(40)
        sim.step(40)
        np.testing.assert_allclose(sc.modal_state(0)[0], sim.modal_state()[0], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(sc.positions(0), sim.positions() + [1.0, 2.0, 3.0], rtol=0, atol=1e-12)
    e_scene, e_sim = sc.energies(), sim.energies()
    assert e_scene["elastic"][0] == pytest.approx(e_sim["elastic"][0], rel=1e-12)
    # gravity's potential: the same work on the deformation (the scene adds the placed rest shape's)
    rest = -sc.masses[0] * (sc.body_positions[0] @ sc.gravity)
    assert e_scene["potential"][0] - rest == pytest.approx(e_sim["potential"][0], rel=1e-9)


def test_two_anchored_beams_press_on_each_other_without_passing_through():
    beam = dict(BEAM, shape="beam:0.6,0.06,0.06:12", young=2e6, modes=12)
    lower = dict(beam, position=[0, 0, 0.5])
    # the upper beam is clamped at the other end (turned half round z) 5 mm above the lower one
    upper = dict(beam, position=[0.6, 0.06, 0.5 + 0.06 + 0.005], orientation=[0, 0, 0, 1])
    sc = Scene.from_dict({"dt": 2e-3, "gravity": [0, 0, 0], "body": [lower, upper]})
    assert list(sc.anchored) == [True, True]
    mid = sc.surface_point(1, [0.3, 0.03, 0.565 + 0.06])       # the middle of the upper beam, on top
    x0 = sc.point_positions(1, mid)[0]
    h = sc.drag(1, mid, x0)
    worst = 0.0
    for i in range(150):
        h.move(x0 + [0, 0, -0.012 * min(1.0, (i + 1) / 100)])
        worst = max(worst, sc.step().max_penetration)
    assert sc.contact_count > 0 and h.error <= 1e-9
    assert worst <= sc.world.penetration_tolerance, worst
    # the lower beam is pushed down under the upper one, by what the gap leaves of the drag
    X = sc.bodies.bodies[0].model.rest_positions
    near = np.abs(X[:, 0] - 0.3) < 0.05
    sag = -sc.displacements(0)[near, 2].min()
    assert 0.004 < sag < 0.009, sag


def test_a_drag_into_the_ground_is_capped_and_the_contact_holds():
    """An infeasible target (below the ground) gives a pull of max_force while the contact holds,
    not an unbounded force; once the target is reachable again the drag is exact again."""
    sc = Scene.from_dict({"dt": 1e-3, "ground": [{"point": [0, 0, 0]}],
                          "body": [{"shape": "box:0.2,0.2,0.2:2,2,2", "young": 1e5, "modes": 6,
                                    "position": [0, 0, 0.1005]}]})
    p = sc.surface_point(0, [0.05, 0.05, 0.0])
    x0 = sc.point_positions(0, p)[0]
    h = sc.drag(0, p, x0)
    h.max_force = 20.0 * 9.81 * float(sc.masses[0])
    for i in range(100):
        h.move(x0 + [0, 0, -0.02 * min(1.0, (i + 1) / 50)])
        info = sc.step()
        assert info.max_penetration <= sc.world.penetration_tolerance
        assert np.all(np.abs(h.force) <= h.max_force * (1 + 1e-9))
    assert np.all(np.isfinite(sc.body_positions)) and abs(sc.body_positions[0, 2] - 0.1) < 0.02
    assert h.error > 0.01                                        # it could not get there
    h.max_force = np.inf
    h.move(x0 + [0, 0, 0.05])                                    # a reachable target: exact again
    sc.step(1)
    assert h.error <= 1e-11                                      # (a 7 cm jump in one step)


def test_velocity_and_acceleration_constraints_on_a_free_body():
    sc = _free_box(gravity=(0, 0, -9.81))
    p = sc.surface_point(0, [0.1, 0.05, 1.05])
    h = sc.constrain_velocity(0, p, [0.5, 0.0, 0.2])
    m = float(sc.masses[0])
    impulse = np.zeros(3)
    for _ in range(100):
        sc.step()
        impulse += h.force[0] * sc.dt
        np.testing.assert_allclose(sc.point_velocities(0, p)[0], [0.5, 0.0, 0.2], rtol=0, atol=1e-14)
    # momentum: gravity's impulse plus the constraint's, exactly
    np.testing.assert_allclose(m * sc.body_velocities[0], impulse + m * np.array([0, 0, -9.81]) * sc.time,
                               rtol=0, atol=1e-12)
    h.release()
    a = sc.constrain_acceleration(0, p, [1.0, 0.0, 0.0])
    for _ in range(100):
        sc.step()
        assert a.error <= 1e-10                      # the point's acceleration at the end of each step
    assert np.all(np.isfinite(sc.body_positions))


def test_an_acceleration_constraint_on_an_anchored_body_is_the_simulations():
    model = modaldef.precompute("beam:0.6,0.06,0.06:12", fix_box=[(-1, -1, -1, 1e-6, 1, 1)], modes=12,
                                young=1e6, poisson=0.3, density=1000.0, damping=(1e-3, 2.0))
    tip = Points.nodes([int(np.argmax(model.rest_positions[:, 0]))])
    sc = Scene.from_models(model, dt=1e-3, gravity=[0, 0, 0])
    sim = modaldef.Simulation(model, dt=1e-3)
    a = sc.constrain_acceleration(0, tip, [0.0, 0.0, 0.5])
    b = sim.constrain_acceleration(tip, [0.0, 0.0, 0.5])
    for _ in range(4):
        sc.step(25)
        sim.step(25)
        z = sim.modal_state()
        np.testing.assert_allclose(sc.modal_state(0)[0], z[0], rtol=0, atol=1e-9 * np.abs(z[0]).max())
        np.testing.assert_allclose(sc.modal_state(0)[1], z[1], rtol=0, atol=1e-9 * np.abs(z[1]).max())
    np.testing.assert_allclose(a.force, b.force, rtol=1e-6, atol=1e-9 * np.abs(b.force).max())


def test_modal_parameters_in_a_scene_are_the_simulations():
    model = modaldef.precompute("beam:0.6,0.06,0.06:12", fix_box=[(-1, -1, -1, 1e-6, 1, 1)], modes=12,
                                young=1e6, poisson=0.3, density=1000.0, damping=(1e-3, 2.0))
    sc = Scene.from_models(model, dt=1e-3, gravity=[0, 0, -9.81])
    sim = modaldef.Simulation(model, dt=1e-3)
    sim.set_gravity((0, 0, -9.81))
    sc.step(50)
    sim.step(50)
    sc.set_modal_parameters(0, damping=(2e-3, 5.0), stiffness_scale=4.0, n_active_modes=5)
    sim.damping, sim.stiffness_scale, sim.n_active_modes = (2e-3, 5.0), 4.0, 5
    assert sc.modal_parameters(0) == {"damping": (2e-3, 5.0), "stiffness_scale": 4.0, "n_active_modes": 5,
                                      "n_modes": 12}
    for _ in range(4):
        sc.step(30)
        sim.step(30)
        z = sim.modal_state()
        np.testing.assert_allclose(sc.modal_state(0)[0], z[0], rtol=0, atol=1e-12 * np.abs(z[0]).max())
        np.testing.assert_allclose(sc.modal_state(0)[1], z[1], rtol=0, atol=1e-12 * np.abs(z[1]).max())
    assert np.all(sc.modal_state(0)[0][5:] == 0)
    with pytest.raises(OptionError, match="n_active_modes"):
        sc.set_modal_parameters(0, n_active_modes=13)
    with pytest.raises(OptionError, match="stiffness_scale"):
        sc.set_modal_parameters(0, stiffness_scale=0)


def test_a_free_body_without_active_modes_lands_as_a_rigid_body():
    sc = Scene.from_dict({"dt": 1e-3, "ground": [{"point": [0, 0, 0]}],
                          "body": [{"shape": "box:0.2,0.2,0.2:2,2,2", "young": 1e5, "modes": 6,
                                    "position": [0, 0, 0.3]}]})
    sc.set_modal_parameters(0, n_active_modes=0)
    sc.step(400)
    assert sc.contact_count > 0 and np.all(sc.modal_state(0)[0] == 0) and np.all(sc.modal_state(0)[1] == 0)
    assert abs(sc.body_positions[0, 2] - 0.1) < 1e-3
