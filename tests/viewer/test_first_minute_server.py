"""The first minute on the server's side, headless: the camera follows bodies that leave the view
(and holds still with "Follow the bodies" off), a scene without a ground gets a scale grid just
below its bodies (in its up axis), and the Loop box and the "finished" line of a scene with a
`duration`.

A page is stood in for by a fake client whose camera is viser's own CameraHandle (its setters move
the look-at point and the orientation as they do for a browser; the messages go nowhere), with
the size and the initial view a browser reports: the viewer's frame thread finds it through
`server.get_clients()` as it would find a browser.
"""
from __future__ import annotations

import contextlib
import math
import time
import types

import numpy as np
import pytest
import viser
import viser.transforms as tf

import modaldef
from modaldef.viewer.controller import ViewerController
from modaldef.viewer.server import Viewer, nice_step

from .test_scene_controller import BOX, scene_dict
from .test_scene_server import wait_for

WIDTH, HEIGHT = 900, 560


class FakePage:
    """What the viewer reads of a connected page: its id, its camera, atomic()."""

    def __init__(self, client_id: int, viewer: Viewer):
        self.client_id = client_id
        self._websock_connection = types.SimpleNamespace(queue_message=lambda message: None)
        self.camera = viser.CameraHandle(self)
        st = self.camera._state              # what a browser's first camera message fills in
        eye, target, up, fov = viewer.camera
        st.update_timestamp = time.time()
        st.image_width, st.image_height, st.fov = WIDTH, HEIGHT, math.radians(fov)
        st.position, st.look_at, st.up_direction = (np.asarray(x, float).copy() for x in (eye, target, up))
        self.camera._update_wxyz()

    def atomic(self):
        return contextlib.nullcontext()


def attach(viewer: Viewer, monkeypatch) -> FakePage:
    """Connect a fake page to a running viewer."""
    page = FakePage(7, viewer)
    with viewer._clients_lock:
        viewer._clients[page.client_id] = {"since": time.monotonic(), "ready": False}
    monkeypatch.setattr(viewer.server, "get_clients", lambda: {page.client_id: page})
    return page


def in_view(cam, points) -> bool:
    """Every point inside the camera's picture (OpenCV frame: +z forward; fov is vertical)."""
    R = tf.SO3(np.asarray(cam.wxyz)).as_matrix()
    pc = (np.atleast_2d(points) - cam.position) @ R
    tv = math.tan(0.5 * cam.fov)
    th = tv * cam.image_width / cam.image_height
    return bool((pc[:, 2] > 0).all() and (np.abs(pc[:, 0]) < th * pc[:, 2]).all()
                and (np.abs(pc[:, 1]) < tv * pc[:, 2]).all())


def all_vertices(c: ViewerController) -> np.ndarray:
    return np.concatenate([c.vertices(b) for b in range(c.n_bodies)])


def box_centre(v: np.ndarray) -> np.ndarray:
    return 0.5 * (v.min(0) + v.max(0))


def view_of(cam) -> tuple[np.ndarray, float]:
    """(unit view direction, distance from the camera to its look-at point)."""
    back = np.asarray(cam.look_at) - np.asarray(cam.position)
    return back / np.linalg.norm(back), float(np.linalg.norm(back))


def weightless(*bodies) -> ViewerController:
    """Boxes in empty space, (position, velocity) each; paused (the test steps it)."""
    spec = {"dt": 1e-3, "gravity": [0, 0, 0],
            "body": [{"shape": BOX, "young": 1e5, "modes": 4, "position": list(p), "velocity": list(v)}
                     for p, v in bodies]}
    c = ViewerController(lambda: modaldef.Scene.from_dict(spec))
    c.set_paused(True)
    return c


def test_the_camera_follows_a_body_out_of_view_and_holds_still_when_switched_off(monkeypatch):
    c = weightless(((0, 0, 0), (2.0, 0.5, 0.0)))
    v = Viewer(c, port=0, fps=30, shadows=False, wait_for_viewer=False).start()
    try:
        page = attach(v, monkeypatch)
        cam = page.camera
        assert wait_for(lambda: v._clients[page.client_id]["ready"])    # it shows the initial view
        assert in_view(cam, c.vertices(0)) and v.camera_moves == 0
        fwd0, dist0 = view_of(cam)
        with c.lock:                                         # (the frame thread looks once it is out)
            c.single_step(600)                               # 1.2 m along x: 6 body sizes
            assert not in_view(cam, c.vertices(0))
        assert wait_for(lambda: v.camera_moves > 0 and in_view(cam, c.vertices(0)))
        # It looks at the body from the same direction and distance (a small body fits as it is).
        fwd, dist = view_of(cam)
        np.testing.assert_allclose(cam.look_at, box_centre(c.vertices(0)), atol=1e-9)
        np.testing.assert_allclose(fwd, fwd0, atol=1e-9)
        assert dist == pytest.approx(dist0, rel=1e-9)
        # Switched off: the body flies out of the picture and the camera stays where it is.
        v.gui["follow"].value = False
        assert not v.follow
        pos, look, moves = cam.position.copy(), cam.look_at.copy(), v.camera_moves
        c.single_step(600)
        v._update_stats()                                    # as the frame thread does twice a second
        assert not in_view(cam, c.vertices(0))
        assert v.camera_moves == moves
        np.testing.assert_array_equal(cam.position, pos)
        np.testing.assert_array_equal(cam.look_at, look)
        # On again: it finds the body.
        v.gui["follow"].value = True
        assert wait_for(lambda: in_view(cam, c.vertices(0)))
        assert v.camera_moves == moves + 1
    finally:
        v.stop()


def test_the_camera_backs_off_to_keep_bodies_flying_apart_in_view(monkeypatch):
    c = weightless(((-0.15, 0, 0), (-1.5, 0, 0)), ((0.15, 0, 0), (1.5, 0, 0)))
    v = Viewer(c, port=0, fps=30, shadows=False, wait_for_viewer=False).start()
    try:
        page = attach(v, monkeypatch)
        cam = page.camera
        assert wait_for(lambda: v._clients[page.client_id]["ready"])
        fwd0, dist0 = view_of(cam)
        with c.lock:
            c.single_step(800)                               # 2.7 m apart (the view spanned ~0.5 m)
            assert not in_view(cam, all_vertices(c))
        assert wait_for(lambda: v.camera_moves > 0 and in_view(cam, all_vertices(c)))
        fwd, dist = view_of(cam)
        np.testing.assert_allclose(fwd, fwd0, atol=1e-9)     # the same direction, further back
        assert dist > 3 * dist0
        np.testing.assert_allclose(cam.look_at, box_centre(all_vertices(c)), atol=1e-9)
    finally:
        v.stop()


def test_the_camera_does_not_move_under_a_grab(monkeypatch):
    c = weightless(((0, 0, 0), (2.0, 0.0, 0.0)))
    v = Viewer(c, port=0, fps=30, shadows=False, wait_for_viewer=False).start()
    try:
        page = attach(v, monkeypatch)
        cam = page.camera
        assert wait_for(lambda: v._clients[page.client_id]["ready"])
        with c.lock:                                         # grabbed before the frame thread sees it out
            c.single_step(600)
            hit = c.pick(c.scene.body_positions[0] + [0, 0, 1], [0, 0, -1])
            c.grab(hit, view_direction=[0, 0, -1])
        pos = cam.position.copy()
        v._update_stats()
        assert not in_view(cam, c.vertices(0)) and v.camera_moves == 0
        np.testing.assert_array_equal(cam.position, pos)
        c.release()
        assert wait_for(lambda: in_view(cam, c.vertices(0)))
    finally:
        v.stop()


def grid_normal(node) -> np.ndarray:
    return tf.SO3(np.asarray(node.wxyz)).as_matrix()[:, 2]


@pytest.mark.parametrize("ground", [False, True], ids=["no-ground", "ground"])
def test_a_scene_without_a_ground_gets_a_scale_grid_just_below_its_bodies(ground):
    spec = scene_dict(gravity=True, ground=ground, position=(0.3, -0.2, 0.5))
    c = ViewerController(lambda: modaldef.Scene.from_dict(spec))
    v = Viewer(c, port=0, fps=30, shadows=False, wait_for_viewer=False).start()
    try:
        if ground:                                           # the ground shows scale: no grid
            assert v.scale_grid is None and len(v.grounds) == 1
            return
        g = v.scale_grid
        assert g is not None and not v.grounds
        np.testing.assert_allclose(grid_normal(g), [0, 0, 1], atol=1e-12)          # against gravity
        V = all_vertices(c)
        np.testing.assert_allclose(np.asarray(g.position), [*box_centre(V)[:2], V[:, 2].min()], atol=1e-6)
        assert (g.width, g.height) == pytest.approx((3 * c.size, 3 * c.size))
        assert g.cell_size == nice_step(c.size / 8) and g.section_size == nice_step(c.size / 2)
        assert g.cell_size == pytest.approx(0.05) and g.section_size == pytest.approx(0.2)    # size 0.35 m
    finally:
        v.stop()
    off = Viewer(ViewerController(lambda: modaldef.Scene.from_dict(spec)), port=0, shadows=False, grid=False).start()
    try:
        assert off.scale_grid is None
    finally:
        off.stop()


def test_the_scale_grid_lies_in_a_y_up_models_up_axis():
    model = modaldef.precompute("box:0.4,0.2,0.2:4,2,2", modes=6, young=2e5, up="y")
    np.testing.assert_array_equal(model.up, [0, 1, 0])
    c = ViewerController.from_model(model)                   # free: weightless, no ground
    v = Viewer(c, port=0, fps=30, shadows=False, wait_for_viewer=False).start()
    try:
        np.testing.assert_allclose(grid_normal(v.scale_grid), [0, 1, 0], atol=1e-12)
        V = c.vertices(0)
        assert float(np.asarray(v.scale_grid.position)[1]) == pytest.approx(V[:, 1].min(), abs=1e-6)
    finally:
        v.stop()


def test_the_loop_box_and_the_finished_line(tmp_path):
    path = tmp_path / "short.toml"
    path.write_text(f'duration = 0.1\ngravity = [0, 0, 0]\n[[body]]\nshape = "{BOX}"\nmodes = 4\n'
                    'velocity = [0.1, 0, 0]\n')
    c = ViewerController.from_toml(path)
    v = Viewer(c, port=0, fps=30, shadows=False, wait_for_viewer=False).start()
    try:
        assert wait_for(lambda: c.finished, timeout=10)
        assert c.sim_time == pytest.approx(0.1, abs=1e-9)
        v._update_stats()
        assert "**finished** at t = 0.10 s" in v.gui["stats"].content and "t = **0.10 s** of 0.1 s" in v.gui["stats"].content
        gen = c.generation
        v.gui["loop"].value = True                           # starts again at once, and at every end
        assert c.loop and wait_for(lambda: c.generation >= gen + 3, timeout=10)
        v.gui["loop"].value = False
        assert wait_for(lambda: c.finished, timeout=10)
        assert c.sim_time == pytest.approx(0.1, abs=1e-9)
    finally:
        v.stop()
    endless = tmp_path / "endless.toml"
    endless.write_text(path.read_text().replace("duration = 0.1\n", ""))
    v = Viewer(ViewerController.from_toml(endless), port=0, shadows=False).start()
    try:
        assert "loop" not in v.gui                           # nothing to loop
    finally:
        v.stop()


def test_the_clock_waits_for_the_first_page(monkeypatch):
    c = weightless(((0, 0, 0), (0.1, 0, 0)))
    c.set_paused(False)
    v = Viewer(c, port=0, fps=30, shadows=False).start()    # wait_for_viewer: the default
    try:
        assert c.waiting
        v._update_stats()
        assert "waiting for a viewer" in v.gui["stats"].content and c.sim_time == 0.0
        attach(v, monkeypatch)
        assert wait_for(lambda: not c.waiting and c.sim_time > 0.05)
    finally:
        v.stop()
