"""The scene viewer's viser server, headless: one mesh per body and one oriented plane per ground,
a camera that frames the bodies, surfaces that follow the simulation, grab markers, GUI widgets
that drive the controller, a reset that rebuilds a changed file, and a clean stop."""
from __future__ import annotations

import math
import socket
import time
import urllib.request

import numpy as np
import pytest
import viser.transforms as tf

from modaldef.viewer.controller import ViewerController
from modaldef.viewer.server import Viewer, rotation_to

BOX = "box:0.2,0.2,0.2:2,2,2"
TWO = f"""title = "two boxes"
gravity = [0, 0, -9.81]
[[ground]]
normal = [0, 0.3, 1]
[[body]]
shape = "{BOX}"
modes = 4
position = [0, 0, 0.4]
color = [0.1, 0.2, 0.9]
[[body]]
shape = "{BOX}"
modes = 4
position = [0.5, 0, 0.6]
"""


def wait_for(cond, timeout=5.0, step=0.02):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if cond():
            return True
        time.sleep(step)
    return False


@pytest.fixture
def scene_file(tmp_path):
    path = tmp_path / "two.toml"
    path.write_text(TWO)
    return path


@pytest.fixture
def viewer(scene_file):
    v = Viewer(ViewerController.from_toml(scene_file), port=0, fps=60, shadows=False, wait_for_viewer=False).start()
    yield v
    v.stop()


def test_serves_bodies_grounds_and_a_framing_camera(viewer):
    assert viewer.url.startswith("http://localhost:") and viewer.server.get_host() == "127.0.0.1"
    with urllib.request.urlopen(viewer.url, timeout=5) as r:
        assert r.status == 200 and b"<html" in r.read(2000).lower()
    c = viewer.controller
    assert viewer.title == "two boxes"
    assert len(viewer.meshes) == 2
    for b, mesh in enumerate(viewer.meshes):
        np.testing.assert_array_equal(mesh.faces, c.scene.faces(b))
    assert tuple(viewer.meshes[0].color) == (26, 51, 230)               # the body's `color`
    # The ground plane is turned onto its normal and sits under the bodies, on the plane.
    (grid,) = viewer.grounds
    n = np.array([0, 0.3, 1]) / np.linalg.norm([0, 0.3, 1])
    np.testing.assert_allclose(tf.SO3(np.asarray(grid.wxyz)).as_matrix()[:, 2], n, atol=1e-12)
    assert abs(np.asarray(grid.position) @ n) < 1e-12 and grid.width > 10 * c.size
    # Every vertex of every body is in the initial view, with its shadow-side footprint.
    cam = viewer.server.initial_camera
    eye, look = np.asarray(cam.position), np.asarray(cam.look_at)
    fwd = (look - eye) / np.linalg.norm(look - eye)
    pts = np.concatenate([c.vertices(b) for b in range(2)])
    ang = np.degrees(np.arccos((pts - eye) @ fwd / np.linalg.norm(pts - eye, axis=1)))
    assert ang.max() < 0.5 * math.degrees(cam.fov) * 0.9 and ang.max() > 0.2 * math.degrees(cam.fov)


def test_surfaces_follow_the_simulation(viewer):
    c = viewer.controller
    start = [np.asarray(m.vertices).copy() for m in viewer.meshes]
    assert wait_for(lambda: c.sim_time > 0.2)
    assert wait_for(lambda: all(np.asarray(m.vertices)[:, 2].mean() < s[:, 2].mean() - 0.05
                                for m, s in zip(viewer.meshes, start)))          # both fall
    c.set_paused(True)
    time.sleep(0.2)
    for b, m in enumerate(viewer.meshes):                                        # what was sent is the state
        np.testing.assert_allclose(np.asarray(m.vertices), c.vertices(b), atol=1e-4)
    assert viewer.frames_sent > 0 and wait_for(lambda: "steps/s" in viewer.gui["stats"].content)


def test_grab_markers_follow_a_grab(viewer):
    c = viewer.controller
    c.set_paused(True)
    x = c.scene.body_positions[0]
    hit = c.pick(x + [0.02, 0.01, 1.0], [0, 0, -1])
    c.grab(hit, view_direction=[0, 1, 0])
    c.drag_to(hit.position + [0, 0, 0.3])
    c.single_step(5)
    assert wait_for(lambda: len(viewer._grab_nodes) == 1 and viewer._grab_lines is not None
                    and viewer._grab_lines.visible)
    np.testing.assert_allclose(viewer._grab_nodes[0].position, c.frame().grabs[0][0], atol=1e-5)
    c.release()
    c.single_step(1)
    assert wait_for(lambda: not viewer._grab_nodes and not viewer._grab_lines.visible)


def test_gui_widgets_drive_the_controller(viewer, scene_file):
    c, g = viewer.controller, viewer.gui
    g["pause"].value = True
    assert c.paused
    t = c.sim_time
    g["step"].value = True                                   # a button press, as a click sends it
    assert c.sim_time == pytest.approx(t + c.steps_per_frame * c.dt)
    g["time_scale"].value = 0.25
    g["grab_hz"].value = 5.0
    g["poke"].value = 2.0
    assert (c.time_scale, c.grab_hz, c.poke_strength) == (0.25, 5.0, 2.0)
    g["gravity"].value = False
    np.testing.assert_array_equal(c.scene.gravity, 0.0)
    g["gravity"].value = True
    np.testing.assert_allclose(c.scene.gravity, [0, 0, -9.81])
    # Reset reads the file again: a third body appears in the browser too.
    scene_file.write_text(TWO + f'[[body]]\nshape = "{BOX}"\nmodes = 4\nposition = [-0.5, 0, 0.6]\n')
    g["reset"].value = True
    assert c.sim_time == 0.0 and c.n_bodies == 3
    assert wait_for(lambda: len(viewer.meshes) == 3)
    scene_file.write_text("broken = [")
    g["reset"].value = True
    assert c.n_bodies == 3 and "reset failed" in viewer.gui["stats"].content


def test_stops_cleanly(scene_file):
    v = Viewer(ViewerController.from_toml(scene_file), port=0).start()
    port = v.server.get_port()
    threads = list(v._threads)
    v.stop()
    v.stop()                                                 # idempotent
    assert all(not t.is_alive() for t in threads)
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", port), timeout=1).close()


def test_rotation_to():
    for n in ([0, 0, 1], [0, 0, -1], [1, 0, 0], [0.3, -0.2, 0.9]):
        R = tf.SO3(rotation_to(n)).as_matrix()
        np.testing.assert_allclose(R[:, 2], np.array(n) / np.linalg.norm(n), atol=1e-12)


def test_exposed_host_warns(scene_file):
    import warnings

    from modaldef.errors import ModaldefWarning

    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        v = Viewer(ViewerController.from_toml(scene_file), host="0.0.0.0", port=0).start()
        v.stop()
    assert any(issubclass(x.category, ModaldefWarning) and "anyone" in str(x.message) for x in w)
