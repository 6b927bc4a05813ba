"""The scene viewer in a real browser: headless Chromium (software WebGL) driven by Playwright.

The page draws both bodies of a small scene in their colours where they project, a real mouse
drag on a body pulls it the way the mouse went (off the ground) and letting go drops it, a click
pokes a body, and the server shuts down cleanly with the page still open.  Screenshots go to tests/artifacts/viewer/.
Like tests/viewer/test_browser.py (whose helpers this reuses) it fails without Chromium unless
MODALDEF_SKIP_BROWSER=1.
"""
from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from .test_browser import ARGS, CHROMIUM, VIEWPORT, dismiss_notice, project, screenshot, sync_api, wait_for

SCENE = """title = "browser test: two boxes on the ground"
dt = 0.001
[[ground]]
[[body]]
shape = "box:0.3,0.3,0.3:2,2,2"
young = 1e5
modes = 4
position = [0, 0, 0.1505]
color = [0.95, 0.55, 0.15]
[[body]]
shape = "box:0.2,0.2,0.2:2,2,2"
young = 1e5
modes = 4
position = [0.45, 0.25, 0.1005]
color = [0.15, 0.35, 0.95]
"""


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    from modaldef.viewer.controller import ViewerController
    from modaldef.viewer.server import Viewer

    path = tmp_path_factory.mktemp("scene") / "scene.toml"
    path.write_text(SCENE)
    # No shadows, no environment map: software WebGL would spend seconds on its first frame.
    viewer = Viewer(ViewerController.from_toml(path), port=0, fps=30, shadows=False, environment=False).start()
    pw = sync_api.sync_playwright().start()
    browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
    page = browser.new_page(viewport=VIEWPORT)
    page.goto(viewer.url, timeout=30_000)
    client = wait_for(lambda: next(iter(viewer.server.get_clients().values()), None), timeout=30)
    assert client is not None, "the page never connected"
    look = np.asarray(viewer.server.initial_camera.look_at)
    assert wait_for(lambda: np.linalg.norm(client.camera.look_at - look) < 1e-3, timeout=20)
    dismiss_notice(page)            # software WebGL's notice over the view's corner: sample the scene only
    try:
        yield viewer, page, client
    finally:
        browser.close()
        pw.stop()
        viewer.stop()


def inside(uv, shrink=0.6, step=1):
    """Pixels inside a projected silhouette: the vertices pulled towards their mean."""
    c = uv.mean(0)
    return np.round(c + shrink * (uv[::step] - c)).astype(int)


def _camera_state(cam) -> np.ndarray:
    return np.concatenate([np.asarray(cam.position, float), np.asarray(cam.wxyz, float),
                           [cam.fov, cam.image_width, cam.image_height]])


def test_page_draws_the_bodies(session):
    viewer, page, client = session
    c, cam = viewer.controller, client.camera

    def look():
        """(screenshot, projected vertices of both bodies), or None if the camera the page reported
        changed while the screenshot was taken (the projection would not match the pixels)."""
        before = _camera_state(cam)
        uvs = [project(cam, c.vertices(b))[0] for b in range(2)]
        img = screenshot(page, "scene_loaded.png")
        return (img, uvs) if np.array_equal(before, _camera_state(cam)) else None

    def colours(img, uvs):
        (o_u, o_v), (b_u, b_v) = inside(uvs[0]).T, inside(uvs[1]).T
        o, b = img[o_v, o_u], img[b_v, b_u]
        return (o[:, 0] - o[:, 2]).mean(), (b[:, 2] - b[:, 0]).mean()

    drawn, seen = None, None
    for _ in range(15):                                   # software WebGL: the first frames take a while
        got = look()
        if got is not None:
            for uv in got[1]:                             # both bodies in the picture
                assert 0 < uv[:, 0].min() and uv[:, 0].max() < cam.image_width
                assert 0 < uv[:, 1].min() and uv[:, 1].max() < cam.image_height
            seen = got
            if min(colours(*got)) > 40:
                drawn = got
                break
        time.sleep(1.0)
    assert seen is not None, "the page's camera never held still for a screenshot"
    assert drawn is not None, (colours(*seen), _camera_state(cam))
    img, uvs = drawn
    # Away from both bodies: the ground and the sky, neither orange nor blue.
    h, w = img.shape[:2]
    ys, xs = np.mgrid[20:h - 20:12, 20:w - 20:12]
    grid = np.stack([xs.ravel(), ys.ravel()], 1)
    far = np.min(np.linalg.norm(grid[:, None, :] - np.concatenate(uvs)[None], axis=2), axis=1) > 80
    bg = img[grid[far, 1], grid[far, 0]]
    assert np.abs(bg[:, 0] - bg[:, 2]).mean() < 20


def test_mouse_drag_pulls_a_body_the_way_the_mouse_goes(session):
    viewer, page, client = session
    c, cam = viewer.controller, client.camera
    x0 = c.scene.body_positions[0]
    top = x0 + [0.0, 0.0, 0.15]                           # the middle of the big box's top face
    hit = c.pick(cam.position, top - cam.position)
    assert hit is not None and hit.body == 0 and np.linalg.norm(hit.position - top) < 1e-3
    (u, v), = project(cam, top)[0]
    (cu, cv), = project(cam, x0)[0]
    drag = np.array([70.0, -110.0])                       # pixels: up and to the right
    page.mouse.move(u, v)
    page.mouse.down()
    for k in range(1, 11):
        page.mouse.move(u + drag[0] * k / 10, v + drag[1] * k / 10)
        time.sleep(0.08)
    assert wait_for(lambda: c.grabs, timeout=10), "the drag never started on the server"
    g = next(iter(c.grabs.values()))
    assert g.body == 0 and np.linalg.norm(g.local - [0, 0, 0.15]) < 0.03   # the point under the mouse

    def moved():
        (u2, v2), = project(cam, c.scene.body_positions[0])[0]
        d = np.array([u2 - cu, v2 - cv])
        return d @ drag / (drag @ drag) > 0.6 and abs(d[0] * drag[1] - d[1] * drag[0]) / (drag @ drag) < 0.25

    assert wait_for(moved, timeout=10), (project(cam, c.scene.body_positions[0])[0], (cu, cv))
    assert c.scene.body_positions[0, 2] - x0[2] > 0.05 and c.vertices(0)[:, 2].min() > 0.02   # off the ground
    screenshot(page, "scene_mid_drag.png")
    page.mouse.up()
    assert wait_for(lambda: not c.grabs, timeout=10), "the drag never ended on the server"
    # Let go: it falls back onto the ground.
    assert wait_for(lambda: c.vertices(0)[:, 2].min() < 2e-3, timeout=15)
    assert c.scene.held_forces == ()
    assert not any(e.startswith("poke") for e in c.events)   # a drag is not a click


def test_a_click_pokes_a_body(session):
    viewer, page, client = session
    c, cam = viewer.controller, client.camera
    x0 = c.scene.body_positions[1]
    (u, v), = project(cam, x0 + [0.0, 0.0, 0.1])[0]      # the small box's top face
    page.mouse.click(u, v)
    assert wait_for(lambda: any(e.startswith("poke body 1") for e in c.events), timeout=10), (c.events, viewer.camera_moves, c.describe())
    # Knocked along the view ray: it slides away from the camera, over the ground.
    ray = (x0 - cam.position) / np.linalg.norm(x0 - cam.position)
    assert wait_for(lambda: (c.scene.body_positions[1] - x0)[:2] @ ray[:2] > 0.005, timeout=10)


def test_server_shuts_down_cleanly(session):
    viewer, _, _ = session
    port = viewer.server.get_port()
    threads = list(viewer._threads)
    t0 = time.monotonic()
    viewer.stop()                                         # with the page still connected
    assert time.monotonic() - t0 < 10
    assert all(not t.is_alive() for t in threads)
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", port), timeout=1).close()
