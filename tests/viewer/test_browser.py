"""The viewer in a real browser: headless Chromium (software WebGL) driven by Playwright.

The page loads and draws a soft creature (pixel statistics inside its silhouette against the
background), a mouse drag on it moves its vertices the way the mouse went, a GUI control changes
its parameter, and the server shuts down cleanly with the page still open.  Screenshots are kept
in tests/artifacts/viewer/.  Software WebGL draws a few frames per second: waits are polls with
generous limits, and the whole file takes well under 90 s.
"""
from __future__ import annotations

import io
import os
import shutil
import socket
import time
from pathlib import Path

import numpy as np
import pytest

# A missing browser fails loudly (CI installs both); set MODALDEF_SKIP_BROWSER=1 to skip on purpose.
if os.environ.get("MODALDEF_SKIP_BROWSER") == "1":
    pytest.skip("MODALDEF_SKIP_BROWSER=1", allow_module_level=True)
from playwright import sync_api  # noqa: E402  (pip: the package's test extra)

CHROMIUM = os.environ.get("MODALDEF_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
if not os.path.exists(CHROMIUM):
    raise RuntimeError("the browser tests need Debian's Chromium: apt-get install chromium "
                       "(or set MODALDEF_SKIP_BROWSER=1 to skip them)")

ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts" / "viewer"
VIEWPORT = {"width": 900, "height": 560}
ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


def wait_for(cond, timeout, step=0.1):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        value = cond()
        if value:
            return value
        time.sleep(step)
    return None


def project(cam, points):
    """World points (m, 3) -> pixel coordinates (m, 2) and depths (m,), with the client's camera
    (OpenCV convention: R_world_camera = wxyz, +z forward, +y down; fov is vertical)."""
    import viser.transforms as tf

    R = tf.SO3(np.asarray(cam.wxyz)).as_matrix()
    pc = (np.atleast_2d(points) - cam.position) @ R
    f = 0.5 * cam.image_height / np.tan(0.5 * cam.fov)
    uv = f * pc[:, :2] / pc[:, 2:3] + np.array([cam.image_width, cam.image_height]) / 2
    return uv, pc[:, 2]


def dismiss_notice(page, timeout: float = 5.0) -> bool:
    """Close viser's "Software WebGL rendering detected" notice, which appears over the view's
    top-left corner a moment after the page loads (a user with a GPU never sees it): pixels sampled
    there would read the notice instead of the scene, depending on when it appeared."""
    notice = page.locator(".mantine-Notification-closeButton")
    if wait_for(lambda: notice.count() > 0, timeout=timeout):
        notice.first.click()
        return True
    return False


def screenshot(page, name):
    from PIL import Image

    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    png = page.screenshot(path=str(ARTIFACTS / name))
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.float64)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    import modaldef
    from modaldef.viewer.controller import ViewerController
    from modaldef.viewer.server import Viewer

    # a soft creature (10k-vertex surface) embedded in a lattice, anchored at its feet
    model = modaldef.precompute("blob:0.6:5", fix_box=[(-1.0, -1.0, -1.0, 1.0, 1.0, -0.14)], modes=30, young=2e5,
                                poisson=0.4, density=1000.0, embed=True, lattice=10, damping=(2e-4, 0.6))
    viewer = Viewer(ViewerController.from_model(model), port=0, fps=30, shadows=False, environment=False,
                    grid=False).start()
    viewer.model = model
    pw = sync_api.sync_playwright().start()
    browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
    page = browser.new_page(viewport=VIEWPORT)
    page.goto(viewer.url, timeout=30_000)
    client = wait_for(lambda: next(iter(viewer.server.get_clients().values()), None), timeout=30)
    assert client is not None, "the page never connected"
    # The client reports its camera once it has applied the initial view.
    assert wait_for(lambda: np.linalg.norm(client.camera.look_at - viewer.controller.center) < 1e-3, timeout=20)
    try:
        yield viewer, page, client
    finally:
        browser.close()
        pw.stop()
        viewer.stop()


def test_page_draws_the_object(session):
    viewer, page, client = session
    model = viewer.model
    cam = client.camera
    uv, depth = project(cam, model.render_vertices)
    assert (depth > 0).all()
    w, h = cam.image_width, cam.image_height
    assert 0 < uv[:, 0].min() and uv[:, 0].max() < w and 0 < uv[:, 1].min() and uv[:, 1].max() < h
    # Inside the silhouette: pixels at projected vertices, shrunk towards the centre (off the edges).
    c = uv.mean(0)
    inside = np.round(c + 0.7 * (uv[::25] - c)).astype(int)
    inside = inside[~((inside[:, 0] < 360) & (inside[:, 1] < 180))]    # not under the corner toast
    # Background: the canvas away from the object and from the corner toast.
    ys, xs = np.mgrid[0:h:10, 0:w:10]
    grid = np.stack([xs.ravel(), ys.ravel()], 1)
    far = np.min(np.linalg.norm(grid[:, None, :] - uv[None, ::10], axis=2), axis=1) > 60
    toast = (grid[:, 0] < 360) & (grid[:, 1] < 180)
    bg = grid[far & ~toast]

    def orange(img, px):
        p = img[px[:, 1], px[:, 0]]
        return (p[:, 0] - p[:, 2]).mean(), p.std(0).mean()

    drawn = None
    for k in range(12):                                # software WebGL: the first frames take a while
        img = screenshot(page, "page_loaded.png")
        obj, _ = orange(img, inside)
        if obj > 40:
            drawn = img
            break
        time.sleep(1.0)
    assert drawn is not None, "no orange object where the model projects"
    obj, _ = orange(drawn, inside)
    back, _ = orange(drawn, bg)
    assert obj > 40 and back < 15, (obj, back)          # orange creature on a grey-white ground
    assert drawn[inside[:, 1], inside[:, 0]].mean() < drawn[bg[:, 1], bg[:, 0]].mean() - 20
    assert drawn.std() > 20                             # not a blank page


def visible_head_point(viewer, cam):
    """A render vertex on the creature's head that faces the camera and that it sees."""
    from modaldef.viewer.drawing import vertex_normals

    m, c = viewer.model, viewer.controller
    v = m.render_vertices
    to_cam = cam.position - v
    to_cam /= np.linalg.norm(to_cam, axis=1, keepdims=True)
    facing = np.einsum("ij,ij->i", vertex_normals(v, m.render_faces), to_cam)
    head = v[:, 0] > 0.5 * v[:, 0].max()
    for i in np.argsort(-(facing * head)):
        hit = c.pick(cam.position, v[i] - cam.position)
        if hit is not None and np.linalg.norm(hit.position - v[i]) < 1e-3:
            return v[i]
    raise AssertionError("no visible point on the head")


def test_mouse_drag_pulls_the_object_along(session):
    viewer, page, client = session
    c, cam = viewer.controller, client.camera
    grab = visible_head_point(viewer, cam)
    (u, v), = project(cam, grab)[0]
    rest = viewer.model.render_vertices
    page.mouse.move(u, v)
    page.mouse.down()
    rise = 90.0                                        # pixels, straight up the screen
    for k in range(1, 11):
        page.mouse.move(u, v - rise * k / 10)
        time.sleep(0.08)
    assert wait_for(lambda: c.grabs, timeout=10), "the drag never started on the server"
    d = next(iter(c.grabs.values()))
    assert d.body == 0 and c.drag_mode == "constraint"
    # Held: the grabbed point rises up the screen to where the pointer is.
    import viser.transforms as tf

    screen_up = -tf.SO3(np.asarray(cam.wxyz)).as_matrix()[:, 1]      # camera +y is down the screen
    def risen():
        p = c.point_position(0, d.point)
        (u2, v2), = project(cam, p)[0]
        return (v - v2 > 0.6 * rise and abs(u2 - u) < 0.25 * rise) or None

    # (the exact drag's approach is acceleration-capped: it takes a fraction of a second)
    assert wait_for(risen, timeout=10), project(cam, c.point_position(0, d.point))[0] - [u, v]
    assert (c.point_position(0, d.point) - grab) @ screen_up > 0.05
    disp = np.asarray(viewer.meshes[0].vertices) - rest   # what was sent to the browser
    near = np.linalg.norm(rest - grab, axis=1) < 0.05
    assert (disp[near] @ screen_up).mean() > 0.04        # the head went up the screen with it
    tail = rest[:, 0] < 0                                 # the far half, anchored by the feet, moves less
    assert np.linalg.norm(disp[tail], axis=1).mean() < 0.5 * np.linalg.norm(disp[near], axis=1).mean()
    time.sleep(0.5)
    screenshot(page, "demo_mid_drag.png")
    page.mouse.up()
    assert wait_for(lambda: not c.grabs, timeout=10), "the drag never ended on the server"
    # Released: it rings down.
    e0 = c.scene.energy()
    assert wait_for(lambda: c.scene.energy() < 0.5 * e0, timeout=10)


def test_gui_control_changes_its_parameter(session):
    viewer, page, _ = session
    c = viewer.controller
    assert not c.paused
    page.get_by_label("Paused").check()
    assert wait_for(lambda: c.paused, timeout=10)
    t = c.scene.time
    time.sleep(0.3)
    assert c.scene.time == t                           # the clock stopped
    page.get_by_role("button", name="Step one frame").click()
    assert wait_for(lambda: c.scene.time > t, timeout=10)
    assert c.scene.time == pytest.approx(t + c.steps_per_frame * c.dt)
    page.get_by_label("Paused").uncheck()
    assert wait_for(lambda: not c.paused, timeout=10)
    screenshot(page, "gui.png")


def test_server_shuts_down_cleanly(session):
    viewer, page, _ = session
    port = viewer.server.get_port()
    threads = list(viewer._threads)
    t0 = time.monotonic()
    viewer.stop()                                      # with the page still connected
    assert time.monotonic() - t0 < 10
    assert all(not t.is_alive() for t in threads)
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", port), timeout=1).close()
