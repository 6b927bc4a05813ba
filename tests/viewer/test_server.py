"""The viser server on a model (a one-body scene), headless: page served, GUI widgets drive the
controller, frames and overlays reach the scene, markers follow pins, and it stops cleanly
(threads gone, port closed).  (Scenes of several bodies: test_scene_server.py.)"""
from __future__ import annotations

import socket
import time
import urllib.request
import warnings

import numpy as np
import pytest

from modaldef.errors import ModaldefWarning
from modaldef.viewer.controller import ViewerController
from modaldef.viewer.server import Viewer


def model_viewer(model, **kw):
    return Viewer(ViewerController.from_model(model), **kw)


def wait_for(cond, timeout=5.0, step=0.02):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if cond():
            return True
        time.sleep(step)
    return False


@pytest.fixture
def viewer(blob_model):
    v = model_viewer(blob_model, port=0, fps=60, shadows=False, environment=False, wait_for_viewer=False).start()
    yield v
    v.stop()


def test_serves_the_page_on_localhost(viewer):
    assert viewer.url.startswith("http://localhost:")
    assert viewer.server.get_host() == "127.0.0.1"
    with urllib.request.urlopen(viewer.url, timeout=5) as r:
        assert r.status == 200 and b"<html" in r.read(2000).lower()


def test_gui_widgets_drive_the_controller(viewer, blob_model):
    c, g = viewer.controller, viewer.gui
    g["stiffness"].value = 4.0
    assert c.stiffness_scale == pytest.approx(4.0)
    assert g["freq"].value.startswith(f"{blob_model.frequencies_hz[0] * 2:.3f} Hz")
    g["alpha_k"].value = 2e-3
    g["alpha_m"].value = 1.5
    assert c.scene.modal_parameters(0)["damping"] == (2e-3, 1.5)
    g["modes"].value = 4
    assert c.scene.modal_parameters(0)["n_active_modes"] == 4
    g["time_scale"].value = 0.25
    assert c.time_scale == 0.25
    assert not g["gravity"].value
    g["gravity"].value = True
    assert c.describe()["gravity"] and c.scene.gravity[2] == -9.81
    g["drag_mode"].value = "spring"
    g["click_tool"].value = "pin"
    g["poke"].value = 2.5
    g["grab_hz"].value = 6.0
    assert (c.drag_mode, c.click_tool, c.poke_strength, c.grab_hz) == ("spring", "pin", 2.5, 6.0)
    g["pause"].value = True
    assert c.paused
    t = c.scene.time
    g["step"].value = True                                 # a button press, as a click sends it
    assert c.scene.time == pytest.approx(t + c.steps_per_frame * c.dt)
    g["tets"].value = True
    g["surface"].value = False
    assert c.show_tets and not c.show_surface
    g["mode"].value = 3
    g["amplitude"].value = 0.1
    g["explore"].value = True
    assert c.explore and c.explore_mode == 2 and c.explore_amplitude == 0.1
    g["reset"].value = True
    assert c.scene.time == 0.0


def test_frames_reach_the_scene(viewer, blob_model):
    c = viewer.controller
    rest = blob_model.render_vertices
    assert wait_for(lambda: viewer.frames_sent > 0)
    head = rest[np.argmax(rest[:, 0])]
    c.grab(c.nearest(0, head)[0])
    c.drag_to(head + [0, 0, 0.05])
    mesh = viewer.meshes[0]
    assert wait_for(lambda: np.abs(mesh.vertices - rest)[:, 2].max() > 0.04)
    assert len(viewer._grab_nodes) == 1                    # the grab marker
    c.release()
    # Tet mesh overlay follows the nodes; colour mode swaps in a coloured GLB.
    c.set_display(tets=True, color_by_displacement=True)
    assert wait_for(lambda: viewer.coloured[0] is not None and viewer.tet_lines[0].visible and not mesh.visible)
    assert viewer.coloured[0].glb_data[:4] == b"glTF"
    assert viewer.fixed_points[0] is not None and viewer.fixed_points[0].visible
    tets = np.asarray(viewer.tet_lines[0].points)
    assert np.abs(tets - blob_model.rest_positions[viewer._edges[0]]).max() > 1e-3   # deformed, not the rest
    c.set_display(color_by_displacement=False)
    assert wait_for(lambda: mesh.visible and not viewer.coloured[0].visible)
    # Stats panel text.
    assert wait_for(lambda: "steps/s" in viewer.gui["stats"].content and c.stats.steps_per_s > 0, timeout=3)


def test_pin_markers_follow_the_pins(viewer, blob_model):
    c = viewer.controller
    rest = blob_model.render_vertices
    pid = c.pin_at(rest[np.argmax(rest[:, 0])])
    assert wait_for(lambda: pid in viewer._pin_nodes)
    pin = c.pins[pid]
    np.testing.assert_allclose(viewer._pin_nodes[pid].position, c.scene.point_positions(0, pin.points)[0], atol=1e-6)
    c.remove_pin(pid)
    assert wait_for(lambda: pid not in viewer._pin_nodes)


def test_stops_cleanly(blob_model):
    v = model_viewer(blob_model, port=0).start()
    port = v.server.get_port()
    threads = list(v._threads)
    v.stop()
    v.stop()                                               # idempotent
    assert all(not t.is_alive() for t in threads)
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", port), timeout=1).close()


def test_exposed_host_warns(blob_model):
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        v = model_viewer(blob_model, host="0.0.0.0", port=0).start()
        v.stop()
    assert any(issubclass(x.category, ModaldefWarning) and "anyone" in str(x.message) for x in w)
