"""Exports in a real client: headless Chromium (software WebGL) driven by Playwright, as the viewer
tests do.  three.js's GLTFLoader reads the .glb files (morph-target counts and names, vertex
positions after setting weights, a scene's animation at its keyframes); the standalone .html
player's JavaScript oscillators follow the Python Simulation for the same pokes and drag, and a
mouse drag moves the grabbed vertex the drag's way, onto the mouse."""
from __future__ import annotations

import base64
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

import modaldef
from modaldef.export.gltf import write_model_gltf, write_scene_gltf
from modaldef.export.player import write_player
from modaldef.runtime import Points
from modaldef.runtime.oscillators import exact_parts

from .conftest import BUNDLE, assert_valid, js_tools

# A missing browser fails loudly (CI installs it); set MODALDEF_SKIP_BROWSER=1 to skip on purpose.
if os.environ.get("MODALDEF_SKIP_BROWSER") == "1":
    pytest.skip("MODALDEF_SKIP_BROWSER=1", allow_module_level=True)
from playwright import sync_api  # noqa: E402  (pip: the package's test extra)

CHROMIUM = os.environ.get("MODALDEF_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
if not os.path.exists(CHROMIUM):
    raise RuntimeError("the browser tests need Debian's Chromium: apt-get install chromium "
                       "(or set MODALDEF_SKIP_BROWSER=1 to skip them)")
ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
VIEWPORT = {"width": 900, "height": 560}


@pytest.fixture(scope="module")
def browser():
    js_tools()                      # the three.js bundle
    pw = sync_api.sync_playwright().start()
    b = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
    try:
        yield b
    finally:
        b.close()
        pw.stop()


def open_page(browser, url):
    """The page at url, and a list that collects its errors and any request for something other than
    the page itself (the exports are self-contained: no network at run time)."""
    page = browser.new_page(viewport=VIEWPORT)
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("request", lambda r: None if r.url == url or r.url.startswith(("data:", "blob:"))
            else errors.append(f"request for {r.url}"))
    page.goto(url, timeout=30_000)
    return page, errors


def open_player(browser, path):
    """The player page at path, once it is ready (its own error, if any, fails the test at once)."""
    page, errors = open_page(browser, path.as_uri())
    page.wait_for_function("window.modaldefPlayer && (window.modaldefPlayer.ready || window.modaldefPlayer.error)",
                           timeout=60_000)
    assert page.evaluate("window.modaldefPlayer.error") is None
    return page, errors


LOADER_PAGE = """<!DOCTYPE html><html><body><script>{three}</script><script>
const bytes = Uint8Array.from(atob("{glb}"), (c) => c.charCodeAt(0));
window.result = null;
new GLTFLoader().parse(bytes.buffer, "", (gltf) => {{
  const renderer = new THREE.WebGLRenderer();
  renderer.setSize(64, 64);
  const camera = new THREE.PerspectiveCamera();
  const meshes = [];
  gltf.scene.traverse((o) => {{ if (o.isMesh) meshes.push(o); }});
  window.gltf = gltf; window.meshes = meshes;
  // world positions of every vertex of mesh i with its current weights (three's CPU morph path)
  window.worldVertices = (i) => {{
    const m = meshes[i], n = m.geometry.attributes.position.count, out = [], v = new THREE.Vector3();
    gltf.scene.updateMatrixWorld(true);
    for (let j = 0; j < n; j++) {{ m.getVertexPosition(j, v); v.applyMatrix4(m.matrixWorld); out.push(v.x, v.y, v.z); }}
    return out;
  }};
  renderer.render(gltf.scene, camera);   // the morph shaders compile
  window.result = {{ names: meshes.map((m) => m.name),
                     counts: meshes.map((m) => (m.morphTargetInfluences || []).length),
                     attrs: meshes.map((m) => (m.geometry.morphAttributes.position || []).length),
                     dict: meshes.map((m) => m.morphTargetDictionary || null),
                     animations: gltf.animations.length, gl2: renderer.capabilities.isWebGL2 }};
}}, (e) => {{ window.result = {{ error: String(e) }}; }});
</script></body></html>"""


def load_in_three(browser, tmp_path, glb: Path):
    page_path = tmp_path / (glb.stem + "_three.html")
    page_path.write_text(LOADER_PAGE.format(three=BUNDLE.read_text(), glb=base64.b64encode(glb.read_bytes()).decode()))
    page, errors = open_page(browser, page_path.as_uri())
    page.wait_for_function("window.result !== null", timeout=60_000)
    result = page.evaluate("window.result")
    assert "error" not in result, result
    return page, result, errors


YUP = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])   # modaldef Z-up -> glTF Y-up


@pytest.mark.parametrize("name", ["beam", "box", "forty", "half_clamped"])
def test_three_reads_targets_and_applies_weights(request, browser, tmp_path, name):
    """half_clamped: every target is a sparse accessor; forty: 40 targets."""
    if name == "forty":   # 40 targets: beyond the 8 of vertex-attribute morphing, WebGL2 textures
        model = modaldef.precompute("beam:1,0.1,0.1:12", fix_box=[(-1, -1, -1, 1e-6, 1, 1)], modes=40, young=2e5)
    else:
        model = request.getfixturevalue(name)
    glb = write_model_gltf(tmp_path / f"{name}.glb", model)
    assert_valid(glb)
    assert (name == "half_clamped") == (b'"sparse"' in glb.read_bytes())
    page, result, errors = load_in_three(browser, tmp_path, glb)
    k = model.n_modes
    assert result["gl2"] and result["counts"] == [k] and result["attrs"] == [k]
    assert result["dict"] == [{f"mode_{i + 1:02d}": i for i in range(k)}]
    w = np.random.default_rng(3).normal(size=k) * 0.02
    page.evaluate(f"window.meshes[0].morphTargetInfluences.splice(0, {k}, ...{w.tolist()})")
    got = np.array(page.evaluate("window.worldVertices(0)")).reshape(-1, 3)
    want = (model.render_vertices + (model.render_basis(np.float64) @ w).reshape(-1, 3)) @ YUP.T
    assert np.abs(got - want).max() <= 1e-6 * np.abs(want).max()
    assert np.abs(want - model.render_vertices @ YUP.T).max() > 1e-3   # the weights moved it
    assert errors == []


def test_three_plays_a_scene_at_its_keyframes(browser, tmp_path):
    from modaldef.runtime.scene import Scene

    box = modaldef.precompute("box:0.2,0.2,0.2:2,2,2", modes=6, young=1e5)
    stalk = modaldef.precompute("beam:0.5,0.05,0.05:8", fix_box=[(-1, -1, -1, 1e-6, 1, 1)], modes=5, young=2e5)
    scene = Scene.from_models([box, box, stalk], dt=2e-3, gravity=[0, 0, -9.81], duration=0.2, fps=30,
                              ground=[{"point": [0, 0, -0.5]}],
                              body=[{"position": [0, 0, 1], "angular_velocity": [0, 2, 0]},
                                    {"position": [0.2, 0, 1], "velocity": [0, 0.5, 0]},
                                    {"position": [-0.6, 0, 0]}],
                              joint=[{"bodies": [0], "point": [-0.1, -0.1, 1.1]}, {"bodies": [0, 1], "point": [0.1, 0, 1]}])
    rec = scene.run()
    glb = write_scene_gltf(tmp_path / "scene.glb", scene, rec)
    assert_valid(glb)
    page, result, errors = load_in_three(browser, tmp_path, glb)
    assert result["animations"] == 1 and result["counts"] == [6, 6, 5, 0]
    # played once and held at its end (a looping clip wraps its last keyframe to the first)
    page.evaluate("window.mixer = new THREE.AnimationMixer(window.gltf.scene);"
                  "const a = window.mixer.clipAction(window.gltf.animations[0]);"
                  "a.setLoop(THREE.LoopOnce); a.clampWhenFinished = true; a.play();")
    worst = 0.0
    for i in (0, 3, len(rec["time"]) - 1):
        page.evaluate(f"window.mixer.setTime({float(np.float32(rec['time'][i]))})")
        for b in range(3):
            got = np.array(page.evaluate(f"window.worldVertices({b})")).reshape(-1, 3)
            want = rec[f"vertices_{b}"][i] @ YUP.T
            worst = max(worst, np.abs(got - want).max() / np.abs(want).max())
    assert worst <= 1e-6
    assert np.abs(rec["vertices_1"][-1] - rec["vertices_1"][0]).max() > 0.005
    assert errors == []


def test_js_exact_parts_match_python(browser, tmp_path, beam):
    """Every branch of the port: under-damped, critical, over-damped, tiny and long steps."""
    page, errors = open_player(browser, write_player(tmp_path / "beam.html", beam))
    lam = np.array([0.0, 1e-6, 1.0, 4.0, 100.0, 1e4, 1e8, 25.0, 25.0, 1e4, 0.5])
    gamma = np.array([0.0, 0.0, 0.0, 4.0, 20.0 + 1e-9, 1e3, 1.0, 10.0, 1e3, 199.9, 3.0])
    worst = 0.0
    for t in (1e-6, 1e-3, 1 / 60, 0.5, 7.0):
        Ec, Es, G = exact_parts(lam, gamma, t)
        js = np.array(page.evaluate(f"{lam.tolist()}.map((l, i) => window.modaldefPlayer.exactParts(l, {gamma.tolist()}[i], {t}))"))
        for a, b in ((Ec, js[:, 0]), (Es, js[:, 1]), (G, js[:, 2])):
            scale = np.maximum(np.abs(a), 1e-300)
            worst = max(worst, float(np.max(np.abs(a - b) / scale)))
    assert worst <= 1e-9, worst
    assert errors == []


def python_trajectory(model, dt, n_steps, pokes, drag):
    """z after every step (n_steps, n_modes) of the Python Simulation with impulses
    {step: (vertex, J)} and a drag (vertex, start, end, target offset)."""
    sim = modaldef.Simulation(model, dt=dt)
    v, s0, s1, offset = drag
    out, handle = [], None
    for s in range(n_steps):
        if s in pokes:
            sim.apply_impulse(Points.vertices([pokes[s][0]]), np.array([pokes[s][1]]))
        if s == s0:
            handle = sim.drag(Points.vertices([v]), model.render_vertices[v:v + 1] + offset)
        if s == s1:
            handle.release()
        sim.step(1)
        out.append(sim.modal_state()[0])
    return np.array(out)


JS_TRAJECTORY = """([nSteps, pokes, drag]) => {
  const p = window.modaldefPlayer, live = p.sim;
  p.clock.paused = true;
  const sim = new p.ModalSim(live.info, live.targets, live.rest, live.dt);
  const [v, s0, s1, offset] = drag, out = [];
  for (let s = 0; s < nSteps; s++) {
    if (pokes[s]) sim.impulse(pokes[s][0], pokes[s][1]);
    if (s === s0) sim.startDrag(v, [0, 1, 2].map((c) => live.rest[3 * v + c] + offset[c]));
    if (s === s1) sim.endDrag();
    sim.step(1);
    out.push(Array.from(sim.osc.z));
  }
  return out;
}"""


@pytest.mark.parametrize("name", ["beam", "box"])
def test_player_oscillators_follow_python(request, browser, tmp_path, name):
    model = request.getfixturevalue(name)
    page, errors = open_player(browser, write_player(tmp_path / f"{name}.html", model))
    dt = page.evaluate("window.modaldefPlayer.sim.dt")
    nv = model.n_render_vertices
    tip = int(np.argmax(model.render_vertices[:, 0]))
    pokes = {0: (tip, [0.0, 0.002, 0.004]), 137: (nv // 2, [0.003, -0.001, 0.0]), 601: (tip, [0.0, 0.0, -0.005])}
    drag = (tip, 250, 420, [0.0, 0.01, 0.02])
    n_steps = 1000
    js = np.array(page.evaluate(JS_TRAJECTORY, [n_steps, {str(k): v for k, v in pokes.items()}, list(drag)]))
    py = python_trajectory(model, dt, n_steps, pokes, drag)
    assert js.shape == py.shape == (n_steps, model.n_modes)
    scale = np.abs(py).max()
    assert scale > 1e-4
    assert np.abs(js - py).max() <= 1e-5 * scale, np.abs(js - py).max() / scale
    # the drag held the vertex on its target (the JS constraint is the Python one)
    held = js[419] @ model.render_basis(np.float64)[3 * tip:3 * tip + 3].T
    np.testing.assert_allclose(held, drag[3], atol=1e-6 * np.abs(drag[3]).max() + 1e-9)
    assert errors == []


def test_mouse_drag_moves_the_vertex_the_drag_way(browser, tmp_path, beam):
    page, errors = open_player(browser, write_player(tmp_path / "beam.html", beam))
    V = beam.render_vertices
    # the free end's top front edge (the camera looks from -y, above): grab just inside its face
    tip = int(np.flatnonzero((V[:, 0] > V[:, 0].max() - 1e-9) & (V[:, 1] < V[:, 1].min() + 1e-9)
                             & (V[:, 2] > V[:, 2].max() - 1e-9))[0])
    v_screen = np.array(page.evaluate(f"window.modaldefPlayer.vertexScreen({tip})"))
    mid = np.array(page.evaluate("""(() => { const p = window.modaldefPlayer, r = p.renderer.domElement.getBoundingClientRect();
        const v = new THREE.Vector3(0.5, 0.0, -0.05).applyMatrix4(p.mesh.matrixWorld).project(p.camera);
        return [r.left + (v.x + 1) / 2 * r.width, r.top + (1 - v.y) / 2 * r.height]; })()"""))
    start = v_screen + 0.05 * (mid - v_screen)
    w0 = np.array(page.evaluate(f"window.modaldefPlayer.vertexWorld({tip})"))
    axes = page.evaluate("window.modaldefPlayer.cameraAxes()")
    page.mouse.move(*start)
    page.mouse.down()
    for i in range(1, 11):
        page.mouse.move(start[0] + 6 * i, start[1], steps=2)
        page.wait_for_timeout(40)
    page.wait_for_timeout(600)
    assert page.evaluate("window.modaldefPlayer.sim.drag && window.modaldefPlayer.sim.drag.vertex") == tip
    w1 = np.array(page.evaluate(f"window.modaldefPlayer.vertexWorld({tip})"))
    s1 = np.array(page.evaluate(f"window.modaldefPlayer.vertexScreen({tip})"))
    page.mouse.up()
    move = w1 - w0
    right, up = np.array(axes["right"]), np.array(axes["up"])
    assert move @ right > 0.02                       # 60 px to the right moved it right, several cm
    assert abs(move @ up) < 0.25 * (move @ right)
    # the grabbed vertex sits under the mouse (the drag is a constraint met each step), within 2 px
    # of where the grab started plus the mouse's 60 px
    assert np.linalg.norm(s1 - (v_screen + [60, 0])) <= 2.0 + np.linalg.norm(start - v_screen)
    page.wait_for_timeout(300)
    assert page.evaluate("window.modaldefPlayer.sim.drag") is None     # released with the button
    assert errors == []


def test_click_pokes_into_the_surface(browser, tmp_path, beam):
    """A click (press and release in place) is an impulse at the clicked vertex along the view
    direction, sized to give that vertex a velocity of one body size per second into the surface."""
    page, errors = open_player(browser, write_player(tmp_path / "beam.html", beam))
    page.evaluate("window.modaldefPlayer.clock.paused = true")     # the impulse waits for the next step
    V = beam.render_vertices
    tip = int(np.flatnonzero((V[:, 0] > V[:, 0].max() - 1e-9) & (V[:, 1] < V[:, 1].min() + 1e-9)
                             & (V[:, 2] > V[:, 2].max() - 1e-9))[0])
    v_screen = np.array(page.evaluate(f"window.modaldefPlayer.vertexScreen({tip})"))
    page.mouse.click(*(v_screen + [-4, 3]))
    got = page.evaluate("""(() => { const p = window.modaldefPlayer, s = p.sim;
        const d = p.camera.getWorldDirection(new THREE.Vector3())
                   .transformDirection(new THREE.Matrix4().copy(p.mesh.matrixWorld).invert());
        return { once: s.once, j: Array.from(s.jOnce), d: d.toArray() }; })()""")
    assert got["once"]
    B = beam.render_basis(np.float64)                       # (3 nv, k)
    j, d = np.array(got["j"]), np.array(got["d"])
    # which vertex took it: the one whose modal rows give j = rows^T J for some world impulse J
    fits = [np.linalg.lstsq(B[3 * v:3 * v + 3].T, j, rcond=None) for v in range(beam.n_render_vertices)]
    resid = [np.linalg.norm(B[3 * v:3 * v + 3].T @ f[0] - j) for v, f in enumerate(fits)]
    hit = int(np.argmin(resid))
    J = fits[hit][0]
    assert resid[hit] <= 1e-6 * np.linalg.norm(j)
    np.testing.assert_allclose(J / np.linalg.norm(J), d, atol=1e-6)      # along the view direction
    size = np.linalg.norm(V.max(axis=0) - V.min(axis=0))                 # 2 x the player's radius
    np.testing.assert_allclose((B[3 * hit:3 * hit + 3] @ j) @ d, size, rtol=1e-5)  # 1 size/s into it
    assert np.linalg.norm(V[hit] - V[tip]) < 0.1 * size                  # at the clicked place
    assert page.evaluate("window.modaldefPlayer.sim.drag") is None
    assert errors == []


SILHOUETTE = """([weights, w, h, box]) => {
  // draw mesh 0 in flat white on black, orthographic, looking down glTF's -z; return the mask rows
  const m = window.meshes[0];
  m.morphTargetInfluences.splice(0, weights.length, ...weights);
  const scene = new THREE.Scene();
  const mesh = new THREE.Mesh(m.geometry, new THREE.MeshBasicMaterial({ color: 0xffffff, side: THREE.DoubleSide }));
  mesh.morphTargetInfluences = m.morphTargetInfluences.slice();
  window.gltf.scene.updateMatrixWorld(true);
  mesh.matrixAutoUpdate = false;
  mesh.matrix.copy(m.matrixWorld);
  scene.add(mesh);
  const cam = new THREE.OrthographicCamera(box[0], box[1], box[3], box[2], 0.1, 10);
  cam.position.set(0, 0, 5);
  const renderer = new THREE.WebGLRenderer();
  const target = new THREE.WebGLRenderTarget(w, h);
  renderer.setRenderTarget(target);
  renderer.render(scene, cam);
  const px = new Uint8Array(4 * w * h);
  renderer.readRenderTargetPixels(target, 0, 0, w, h, px);
  const rows = [];
  for (let y = 0; y < h; y++) { let r = ""; for (let x = 0; x < w; x++) r += px[4 * (y * w + x)] > 127 ? "1" : "0"; rows.push(r); }
  return rows;   // rows[0] is the bottom row
}"""


def test_three_draws_the_morphed_surface(browser, tmp_path, beam):
    """The GPU path: with a weight on the mode that lifts the beam's free end most, the drawn
    silhouette's top edge follows the morphed surface column by column (within 2 pixels)."""
    glb = write_model_gltf(tmp_path / "beam.glb", beam)
    assert_valid(glb)
    page, result, errors = load_in_three(browser, tmp_path, glb)
    V, B = beam.render_vertices, beam.render_basis(np.float64)
    tip = int(np.argmax(V[:, 0] + V[:, 2]))
    k = int(np.argmax(np.abs(B[3 * tip + 2])))            # the mode that lifts the tip most
    w = np.zeros(beam.n_modes)
    w[k] = 0.25 / B[3 * tip + 2, k]                         # the tip goes 0.25 m up
    box, (W, H) = (-0.1, 1.1, -0.5, 0.7), (240, 240)        # glTF x and y range in view, pixels
    rows = page.evaluate(SILHOUETTE, [w.tolist(), W, H, list(box)])
    mask = np.array([[c == "1" for c in r] for r in rows])   # (H, W), row 0 at the bottom
    P = (V + (B @ w).reshape(-1, 3)) @ YUP.T                 # morphed vertices, glTF frame
    edges = P[beam.render_faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)][:, :, :2]   # (3 m, 2 ends, xy)
    px = (box[1] - box[0]) / W
    checked = 0
    for col in range(4, W - 4, 8):
        x = box[0] + (col + 0.5) * px
        a, b = edges[:, 0], edges[:, 1]
        cross = (np.minimum(a[:, 0], b[:, 0]) <= x) & (x <= np.maximum(a[:, 0], b[:, 0])) & (a[:, 0] != b[:, 0])
        if not cross.any():
            assert not mask[:, col].any()                    # nothing there, nothing drawn
            continue
        t = (x - a[cross, 0]) / (b[cross, 0] - a[cross, 0])
        top = float(np.max(a[cross, 1] + t * (b[cross, 1] - a[cross, 1])))   # the union's top edge at x
        drawn = np.flatnonzero(mask[:, col])
        top_drawn = box[2] + (drawn.max() + 1) * px
        assert abs(top_drawn - top) <= 2 * px, (x, top_drawn, top)
        checked += 1
    assert checked >= 20
    assert P[:, 1].max() > 0.3                               # the lifted shape, not the rest shape, was checked
    assert errors == []
