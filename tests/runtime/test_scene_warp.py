"""Modal warping of scene bodies (``warp = true``, Scene.set_warp): the same oscillators as
Simulation(warp=True), the warped surface in collision, constraint rows through the warp's Jacobian.

References: Simulation(model, dt, warp=True) (its own tests check it against the warp's math and
CalculiX); the warp's pull-back (runtime.warp.warp_pullback) for forces; the linear scene itself
for warp = false (bit for bit)."""
from __future__ import annotations

import numpy as np
import pytest

import modaldef
from modaldef.errors import OptionError
from modaldef.runtime import Points
from modaldef.runtime.scene import Scene
from modaldef.runtime.warp import warp_pullback


@pytest.fixture(scope="module")
def beam():
    return modaldef.precompute("beam:1,0.1,0.1:16", fix_box=[(-1, -1, -1, 1e-9, 2, 2)], modes=16,
                               min_resolution=None, young=1e6, density=1000.0)


@pytest.fixture(scope="module")
def stubby():
    """A coarser, damped cantilever for the contact runs."""
    return modaldef.precompute("beam:1,0.1,0.1:8", fix_box=[(-1, -1, -1, 1e-9, 2, 2)], modes=8,
                               min_resolution=None, young=1e6, density=1000.0, damping=(0.0, 20.0))


def _node(model, at):
    return int(np.argmin(np.linalg.norm(model.rest_positions - np.asarray(at, float), axis=1)))


def test_a_warped_scene_body_is_the_warped_simulation(beam):
    # the same oscillators, the same held tip force (pulled back through the warp at the start of
    # every step in both) and the same gravity (pulled back over the nodes' masses)
    tip = _node(beam, [1.0, 0.05, 0.05])
    out = {}
    for w in (False, True):
        sim = modaldef.Simulation(beam, dt=1 / 120, warp=w)
        sim.set_gravity((0.0, 0.0, -9.81))
        sim.hold_force([tip], [0.0, 0.3, 0.0])
        sc = Scene.from_models([beam], dt=1 / 120, gravity=[0.0, 0.0, -9.81], body=[{"warp": w}])
        sc.hold_force(0, [tip], [0.0, 0.3, 0.0])
        for _ in range(60):
            sim.step()
            sc.step()
        pos = sim.positions()
        scale = np.abs(pos - beam.rest_positions).max()
        assert scale > 0.5                                 # a large deflection: half the length
        np.testing.assert_allclose(sc.positions(0), pos, rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(sc.displacements(0), sim.displacements(), rtol=0, atol=1e-10 * scale)
        v = sim.velocities()
        np.testing.assert_allclose(sc.velocities(0), v, rtol=0, atol=1e-10 * np.abs(v).max())
        np.testing.assert_allclose(sc.point_positions(0, [tip]), sim.point_positions([tip]), rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(sc.point_velocities(0, [tip]), sim.point_velocities([tip]), rtol=0,
                                   atol=1e-10 * np.abs(v).max())
        assert np.abs(sc.surface_positions(0) - sim.surface_positions()).max() < 1e-6 * scale   # float32 surfaces
        assert sc.warp(0) is w
        out[w] = pos
    assert np.abs(out[True] - out[False]).max() > 0.05            # warping changed the answer


def _contact_scene(model, **body):
    return Scene.from_models([model], dt=1 / 120, gravity=[0.0, 0.0, -9.81], ground=[{"point": [0.0, 0.0, -0.3]}],
                             **({"body": [body]} if body else {}))


def _record(sc, n):
    sc.step(n)
    return [sc.positions(0), sc.surface_positions(0), sc.modal_state(0)[0], sc.modal_state(0)[1],
            sc.point_positions(0, Points.nodes([3, 7]))]


def test_warp_false_is_the_linear_scene_bit_for_bit(stubby):
    # the default, an explicit warp = false, and a body switched to warping and back before it
    # moved: the same numbers to the last bit, through contact with the ground and a drag
    runs = []
    for how in ("default", "false", "toggled"):
        sc = _contact_scene(stubby, **({"warp": False} if how == "false" else {}))
        if how == "toggled":
            sc.set_warp(0, True)
            sc.set_warp(None, False)
        tip = _node(stubby, [1.0, 0.05, 0.05])
        c = sc.drag(0, [tip], stubby.rest_positions[[tip]])
        c.move(stubby.rest_positions[[tip]] + [0.0, 0.05, -0.1])
        runs.append(_record(sc, 40))
        assert sc.contact_count > 0 or sc.min_ground_gap() > 0
    for other in runs[1:]:
        for a, b in zip(runs[0], other):
            np.testing.assert_array_equal(a, b)


def test_a_warped_beam_rests_on_the_ground_with_its_warped_surface(stubby):
    # a soft cantilever sags onto a ground below it: the warped body touches down where its warped
    # surface meets the ground (its tip drawn back towards the clamp), not where the linear map of
    # the same modal coordinates would put it (1-2 mm below the ground), and it comes to rest
    from modaldef.collision.detect import point_a_world

    touch = {}
    for w in (False, True):
        sc = Scene.from_models([stubby], dt=1 / 120, gravity=[0.0, 0.0, -100.0], ground=[{"point": [0.0, 0.0, -0.3]}],
                               body=[{"warp": w}])
        sc.step(300)
        tol = sc.world.penetration_tolerance
        assert sc.contact_count > 0
        assert -tol < sc.min_ground_gap() < sc.world.margin
        z, zd = sc.modal_state(0)
        assert np.abs(zd).max() < 1e-3                           # at rest on the ground
        sim = modaldef.Simulation(stubby, dt=1 / 120, warp=w)
        sim.set_modal_state(z, 0 * z)
        assert np.abs(sim.surface_positions() - sc.surface_positions(0)).max() < 1e-6
        sim.warp = not w                                         # the other map of the same z
        other = sim.surface_positions()[:, 2].min() + 0.3
        assert (other > 1e-3) if not w else (other < -1e-3)
        touch[w] = point_a_world(sc.info.contacts, sc._geometry())[:, 0].mean()
    assert touch[False] - touch[True] > 0.01                      # the warped tip is drawn back


@pytest.mark.parametrize("ground", [False, True])
def test_a_dragged_tip_of_a_warped_cantilever_meets_its_target(beam, ground):
    # the targets are where a warped simulation swinging after a kick has the tip, so a warped
    # state meets them at every step.  Anchored bodies without contact: the body's ModalStage
    # (Simulation's solve: Newton on the linear targets, to 1e-10 of the body's size); with a
    # ground (far below): the general step (force stage with Newton corrections on the warped rows)
    X = beam.rest_positions
    tip = _node(beam, [1.0, 0.05, 0.05])
    pts = Points.nodes([tip])
    leader = modaldef.Simulation(beam, dt=1 / 240, warp=True)
    leader.apply_impulse([tip], [0.0, 0.5, -1.0])
    extra = {"ground": [{"point": [0.0, 0.0, -5.0]}]} if ground else {}
    sc = Scene.from_models([beam], dt=1 / 240, gravity=[0.0, 0.0, 0.0], body=[{"warp": True}], **extra)
    c = sc.drag(0, pts, X[[tip]])
    miss, swing = 0.0, 0.0
    for i in range(90):
        leader.step()
        c.move(leader.point_positions(pts))
        sc.step()
        if i >= 20:                    # after the approach (a bounded-force start: runtime.targets)
            miss = max(miss, float(np.abs(sc.point_positions(0, pts) - c.target).max()))
        swing = max(swing, float(np.abs(c.target - X[[tip]]).max()))
    assert swing > 0.07
    # the general step meets them to round-off; without a ground the body's ModalStage does, as
    # Simulation's warped drag, to its tolerance of 1e-10 of the body's size
    assert miss < (2e-11 if ground else 1.5e-10)
    assert sc.info.modal is (not ground)
    # the linear map of the same modal coordinates would draw the tip elsewhere
    sc.set_warp(0, False)
    assert np.abs(sc.point_positions(0, pts) - c.target).max() > 1e-4


def test_forces_on_a_free_warped_body_are_pulled_back_through_the_warp():
    # a free body's elastic modes live in its frame: a world force f at a point acts on them as
    # J^T (R^T f), J the warp's Jacobian at the current z (W^T f_u + Theta^T f_theta)
    box = modaldef.precompute("box:0.4,0.2,0.2:4,2,2", modes=8, young=2e5)
    sc = Scene.from_models([box], dt=1e-3, gravity=[0.0, 0.0, 0.0], body=[{"warp": True, "orientation": [0.9, 0.1, 0.3, 0.2]}])
    rng = np.random.default_rng(3)
    sc.state.modal[0] = 0.3 * rng.normal(size=sc.state.modal.shape[1])
    node = 5
    f = np.array([[0.3, -1.0, 2.0]])
    ps = sc._point_set(0, [node])
    _, _, g = sc._generalized(0, ps, f)
    from modaldef.rigid import quaternion as quat

    R = quat.to_matrix(sc.state.orientation[0])
    z = sc.state.modal[0]
    W = box.modes.reshape(-1, 3, box.n_modes)[node]
    Th = box.mode_rotations.reshape(-1, 3, box.n_modes)[node]
    f_u, f_th = warp_pullback((W @ z)[None], (Th @ z)[None], f @ R)
    np.testing.assert_allclose(g, W.T @ f_u[0] + Th.T @ f_th[0], rtol=1e-12, atol=1e-14)
    lin = Scene.from_models([box], dt=1e-3, gravity=[0.0, 0.0, 0.0], body=[{"orientation": [0.9, 0.1, 0.3, 0.2]}])
    lin.state.modal[0] = z
    assert np.abs(lin._generalized(0, lin._point_set(0, [node]), f)[2] - g).max() > 1e-3


def test_the_warp_key_must_be_a_boolean(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('[[body]]\nshape = "box:0.2,0.2,0.2:1,1,1"\nmodes = 2\nwarp = "yes"\n')
    with pytest.raises(OptionError, match=r"s\.toml:4: 'body\[0\]\.warp' must be true or false.*'yes'"):
        Scene.from_toml(path)
    sc = Scene.from_models([modaldef.precompute("box:0.2,0.2,0.2:1,1,1", modes=2)])
    with pytest.raises(OptionError, match="warp must be True or False"):
        sc.set_warp(0, "yes")
    with pytest.raises(OptionError, match="not in the scene"):
        sc.set_warp(3, True)


def test_simulate_warp_turns_warping_on_for_every_body(tmp_path):
    from modaldef.cli.main import main

    path = tmp_path / "s.toml"
    path.write_text('duration = 0.3\nfps = 10\ngravity = [0, 0, -60]\n[[body]]\nshape = "beam:1,0.1,0.1:6"\nmodes = 4\n'
                    'young = 1e5\nfix_box = [-1, -1, -1, 1e-6, 1, 1]\n')
    out = {}
    for flag in ([], ["--warp"]):
        o = tmp_path / f"out{len(flag)}.npz"
        assert main(["simulate", str(path), "-o", str(o), "--no-progress", *flag]) == 0
        out[bool(flag)] = np.load(o)["vertices_0"][-1]
    # the same sagging cantilever: warped, its tip is drawn back towards the clamp
    assert out[True][:, 0].max() < out[False][:, 0].max() - 1e-3


def test_gltf_refuses_warped_bodies(tmp_path):
    # glTF morph targets are linear in the modal coordinates: a warped body cannot be exported so
    from modaldef.cli.main import main

    path = tmp_path / "s.toml"
    path.write_text('duration = 0.01\n[[body]]\nshape = "box:0.2,0.2,0.2:1,1,1"\nmodes = 2\nwarp = true\n')
    assert main(["simulate", str(path), "-o", str(tmp_path / "o.glb"), "--no-progress"]) != 0
    assert not (tmp_path / "o.glb").exists()
