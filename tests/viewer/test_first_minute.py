"""What a new user sees in the first seconds of each shipped example scene, in a real browser.

For every examples/*/scene.toml, opened in headless Chromium as `modaldef view` serves it, and for
`modaldef demo` (Spot the cow and a red ball): the clock waits for the page and starts near zero
once it shows the scene; on the first frames every body is inside the view, and each body's
visible pixels are drawn in its own colour (not washed out, not swallowed by the ground).
Screenshots go to tests/artifacts/viewer/first_<name>.png (first_demo.png for the demo).
Like tests/viewer/test_browser.py (whose helpers this reuses) it fails without Chromium unless
MODALDEF_SKIP_BROWSER=1.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from .test_browser import ARGS, CHROMIUM, dismiss_notice, project, screenshot, sync_api, wait_for

EXAMPLES = sorted((Path(__file__).resolve().parents[2] / "examples").glob("*/scene.toml"))
VIEWPORT = {"width": 900, "height": 560}


@pytest.fixture(scope="module")
def browser():
    pw = sync_api.sync_playwright().start()
    b = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
    try:
        yield b
    finally:
        b.close()
        pw.stop()


def _visible_points(c, cam, b: int, n: int = 24) -> np.ndarray:
    """Up to n vertices of body b that the camera sees (the first surface along the ray is b's,
    at the vertex), pulled a little towards the body's visible centre (off its silhouette edge)."""
    V = c.vertices(b)
    pick = np.linspace(0, len(V) - 1, min(len(V), 400)).astype(int)
    seen = []
    for i in pick:
        hit = c.pick(cam.position, V[i] - cam.position)
        if hit is not None and hit.body == b and np.linalg.norm(hit.position - V[i]) < 1e-3 * c.size:
            seen.append(V[i])
    seen = np.array(seen)
    if len(seen) > n:
        seen = seen[np.linspace(0, len(seen) - 1, n).astype(int)]
    return seen


@pytest.fixture(scope="module")
def demo_cache(tmp_path_factory):
    """The demo's models, built once into a fresh cache folder (about a second)."""
    from modaldef.cli import demo

    cache = tmp_path_factory.mktemp("demo-cache")
    demo.demo_models(cache)
    return cache


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.parent.name for p in EXAMPLES])
def test_first_frames_show_every_body_in_its_colour(browser, path):
    from modaldef.viewer.controller import ViewerController
    from modaldef.viewer.server import Viewer

    c = ViewerController.from_toml(path)
    first_frames(browser, Viewer(c, port=0, fps=30, shadows=False), path.parent.name)


def test_the_demos_first_frames_show_spot_and_the_red_ball(browser, demo_cache):
    """`modaldef demo` as its command serves it: Spot (cream) and the red ball both in view, in
    their colours, the clock near zero."""
    from modaldef.cli import demo
    from modaldef.viewer.server import Viewer

    c = demo.demo_controller(demo_cache)
    assert [b.get("name") for b in c.scene.spec["body"]] == ["Spot", "ball"]
    assert bool(c.scene.anchored[0]) and not bool(c.scene.anchored[1])
    viewer = Viewer(c, port=0, fps=30, shadows=False, title="modaldef demo: Spot the cow", hint=demo.HINT)
    spot, ball = first_frames(browser, viewer, "demo")
    # Spot is shaded (her form shows: bright and dark sides), not washed out to white
    grey = spot.mean(1)
    assert len(grey) >= 10 and np.percentile(grey, 90) - np.percentile(grey, 10) > 30, grey
    assert np.median(grey) < 240, np.median(grey)
    # the ball is plainly red: red well above green and blue
    r, g, b = np.median(ball, axis=0)
    assert r > 150 and r - max(g, b) > 80, (r, g, b)


def first_frames(browser, viewer, name: str) -> list[np.ndarray]:
    """Open the viewer (not started yet) in a new page and check its first frames: the clock waits
    for the page and starts near zero, every body is inside the view and drawn in its colour.
    The screenshot goes to first_<name>.png; returns the RGB pixels (m_b, 3) sampled on each body
    (seen from the camera, off its silhouette) in it."""
    from modaldef.viewer.server import body_color

    c = viewer.controller
    viewer.start()
    page = browser.new_page(viewport=VIEWPORT)
    try:
        assert c.waiting and c.scene.time == 0.0           # nobody watching yet: the clock waits
        page.goto(viewer.url, timeout=30_000)
        assert wait_for(lambda: not c.waiting, timeout=30, step=0.05), "the page never showed the scene"
        c.set_paused(True)                                  # hold the first second still to look at it
        t_start = c.scene.time
        assert t_start < 0.6, t_start                       # it starts when the page shows it
        client = next(iter(viewer.server.get_clients().values()))
        cam = client.camera
        dismiss_notice(page, timeout=3)        # software WebGL's notice sits over the view's corner
        w, h = cam.image_width, cam.image_height

        def outside():
            """The bodies not all inside the view (the camera follows bodies that leave it)."""
            out = []
            for b in range(c.n_bodies):
                uv, depth = project(cam, c.vertices(b))
                if not ((depth > 0).all() and (uv[:, 0] > 0).all() and (uv[:, 0] < w).all()
                        and (uv[:, 1] > 0).all() and (uv[:, 1] < h).all()):
                    out.append(b)
            return out

        assert wait_for(lambda: not outside(), timeout=5), f"bodies {outside()} are not all inside the view"
        with c.lock:
            pts = [_visible_points(c, cam, b) for b in range(c.n_bodies)]
        # the bodies' colours where they are seen (software WebGL needs a few frames)
        want = [np.array(body_color(c.scene.spec["body"][b], b), float) for b in range(c.n_bodies)]

        seen = []                                            # per body: the pixels sampled in the last look

        def coloured():
            img = screenshot(page, f"first_{name}.png")
            ok = []
            seen.clear()
            for b, P in enumerate(pts):
                if not len(P):
                    ok.append(True)                          # hidden behind another body
                    seen.append(np.zeros((0, 3)))
                    continue
                uv, _ = project(cam, P)
                centre = uv.mean(0)
                px = np.round(centre + 0.85 * (uv - centre)).astype(int)
                px = px[(px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)]
                seen.append(img[px[:, 1], px[:, 0]])
                got = np.median(seen[-1], axis=0)
                # hue: the colour's direction away from grey; shading scales it, the ground has none
                a, g = got - got.mean(), want[b] - want[b].mean()
                ok.append(bool(a @ g > 0.8 * np.linalg.norm(a) * np.linalg.norm(g) and np.linalg.norm(a) > 0.3 *
                               np.linalg.norm(g)))
            return all(ok) or None

        assert wait_for(coloured, timeout=20, step=0.5), f"a body is not drawn in its colour ({name})"
        return seen
    finally:
        page.close()
        viewer.stop()


def test_a_y_up_mesh_shows_upright(browser, tmp_path):
    """A glTF file is Y-up by specification: a tall post along +y, clamped at its foot, is drawn
    standing (its top above its foot on the screen), and its gravity pulls along -y."""
    import trimesh

    import modaldef
    from modaldef.viewer.controller import ViewerController
    from modaldef.viewer.server import Viewer

    post = trimesh.creation.box(extents=[0.1, 0.6, 0.1])
    post.apply_translation([0, 0.3, 0])
    path = tmp_path / "post.glb"
    post.export(path)
    model = modaldef.precompute(str(path), embed=True, lattice=6, modes=6, fix_box=[(-1, -1, -1, 1, 0.02, 1)])
    assert model.meta["up"] == "y"
    np.testing.assert_array_equal(model.up, [0, 1, 0])
    c = ViewerController.from_model(model)
    np.testing.assert_allclose(c._gravity, [0, -9.81, 0])
    viewer = Viewer(c, port=0, fps=30, shadows=False).start()
    page = browser.new_page(viewport=VIEWPORT)
    try:
        page.goto(viewer.url, timeout=30_000)
        assert wait_for(lambda: not c.waiting, timeout=30, step=0.05), "the page never showed the model"
        cam = next(iter(viewer.server.get_clients().values())).camera
        np.testing.assert_allclose(cam.up_direction, [0, 1, 0], atol=1e-6)
        (ut, vt), (uf, vf) = project(cam, np.array([[0, 0.6, 0], [0, 0.0, 0]]))[0]
        assert vf - vt > 100, (vt, vf)                       # the top is well above the foot on screen
        assert abs(ut - uf) < 0.3 * (vf - vt)                 # and it stands nearly vertical
        screenshot(page, "first_y_up_post.png")
    finally:
        page.close()
        viewer.stop()


def test_a_page_after_every_page_left_starts_the_scene_over(browser):
    """The last page closes: the clock waits (the state stays); the next page that opens sees the
    scene from its start, not where it was left."""
    from modaldef.viewer.controller import ViewerController
    from modaldef.viewer.server import Viewer

    c = ViewerController.from_toml(EXAMPLES[0])
    viewer = Viewer(c, port=0, fps=30, shadows=False).start()
    try:
        page = browser.new_page(viewport=VIEWPORT)
        page.goto(viewer.url, timeout=30_000)
        assert wait_for(lambda: not c.waiting, timeout=30, step=0.05), "the page never showed the scene"
        assert wait_for(lambda: c.sim_time > 0.3, timeout=20)
        page.close()
        assert wait_for(lambda: c.waiting, timeout=10, step=0.05), "the server never saw the page leave"
        t_left, gen = c.sim_time, c.generation
        assert t_left > 0.3
        page = browser.new_page(viewport=VIEWPORT)
        page.goto(viewer.url, timeout=30_000)
        assert wait_for(lambda: not c.waiting, timeout=30, step=0.05), "the new page never showed the scene"
        c.set_paused(True)
        assert c.generation == gen + 1 and c.sim_time < 0.6, (c.sim_time, t_left)   # from the start
        page.close()
    finally:
        viewer.stop()
