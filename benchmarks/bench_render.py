"""Offscreen renderers for the gallery's pictures and videos: the project's own (matplotlib's Agg
canvas, modaldef/export/video.py) against headless Chromium + three.js (software WebGL).

Scenes: the gallery's two representative surfaces on a ground plane, deformed a little differently
in every frame (a squash and a sway, so that normals and shading are recomputed as in a video):
Spot (the bunny example's 2,930-vertex, 5,856-face mesh) and the brain (18,882 vertices, 37,760
faces).  Sizes: the gallery's video frames (480 x 360) and stills (640 x 480).

- matplotlib Agg: `render_frame` as `modaldef gallery` calls it (Gouraud shading from vertex
  normals, key and fill light, highlight, checkered ground, contact shadows), to an RGB array.
- three.js (the version the web player bundles, src/modaldef/export/_web/three-bundle.js, made by
  `make js`) in Debian's Chromium, headless, driven by Playwright, WebGL on SwiftShader (this
  machine has no GPU): MeshStandardMaterial with vertex normals, a hemisphere light, a directional
  light casting soft (PCF) shadows from a 1024^2 map, a checkered ground, 4x MSAA.  Timed end to
  end as a video writer would use it (float32 vertices to the page, normals, render, the RGB
  pixels back to a numpy array) and, separately, the page's own render + read-back.  The two
  renderers draw the same frames, alternately, so that other work on the machine weighs on both.

    python benchmarks/bench_render.py                     # the table (about a minute), README section
    python benchmarks/bench_render.py --quick             # Spot at 480 x 360 only, nothing written
    python benchmarks/bench_render.py --out DIR           # also DIR/RENDERER_SCENE.png of both, to compare
    python benchmarks/bench_render.py --three PATH        # another three.js bundle (an IIFE setting THREE)

Prints the table and puts it in benchmarks/README.md between the render markers.
"""
from __future__ import annotations

import argparse
import base64
import os
import platform
import shutil
import sys
import time
from pathlib import Path

import numpy as np
from readme_section import replace_section

COMMAND = "python benchmarks/bench_render.py"
CHROMIUM = os.environ.get("MODALDEF_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
SIZES = ((480, 360), (640, 480))
BACKGROUND = (0.80, 0.86, 0.93)          # the Agg renderer's sky


def scenes(quick: bool):
    """[(label, vertices (n, 3), faces (m, 3), colour, spec)]: the gallery's surfaces, feet on z = 0."""
    from modaldef.gallery import shapes
    from modaldef.gallery.bunny import spot_surface

    spot = spot_surface()
    out = [("Spot (bunny)", spot.vertices, spot.faces, [0.92, 0.90, 0.86],
            {"camera": {"position": [0.25, -1.3, 0.5], "target": [0.0, 0.0, 0.2]}})]
    if not quick:
        b = shapes.brain()
        v = b.vertices - [0, 0, b.vertices[:, 2].min()]
        c = 0.5 * (v.min(axis=0) + v.max(axis=0))
        out.append(("brain", v, b.faces, [0.88, 0.62, 0.62],
                    {"camera": {"position": list(c + [-0.32, -0.36, 0.2]), "target": list(c)}}))
    return out


def frames(V: np.ndarray, n: int) -> np.ndarray:
    """(n, nv, 3) deformed copies of V: squashed by up to 8 % and swayed by up to 5 % of the height."""
    h = float(np.ptp(V[:, 2]))
    out = np.repeat(V[None].astype(float), n, axis=0)
    for k in range(n):
        s = np.sin(2 * np.pi * k / n)
        out[k, :, 2] *= 1 - 0.08 * s
        out[k, :, 0] += 0.05 * s * V[:, 2] ** 2 / h
    return out


def median_ms(ts) -> float:
    return 1e3 * float(np.median(ts))


# ---- matplotlib Agg --------------------------------------------------------------------------------
class Agg:
    """The gallery's renderer on a recording of `seq` (n, nv, 3): frame(i) -> (h, w, 3) uint8."""

    def __init__(self, seq, F, colour, spec, size):
        from modaldef.export.video import _camera
        from modaldef.gallery.common import rec_from_frames

        self.rec = rec_from_frames(np.arange(len(seq)) / 30, [seq], [F], [1.0], [((0, 0, 0), (0, 0, 1))])
        self.spec = {**spec, "body": [{"color": colour}], "caption": ""}
        self.camera = _camera(self.rec, self.spec)
        self.size, self.fig = size, None

    def frame(self, i: int) -> np.ndarray:
        from modaldef.export.video import render_frame

        img, self.fig = render_frame(self.rec, i, self.spec, self.size, self.camera, self.fig)
        return img


# ---- three.js in headless Chromium -------------------------------------------------------------------
PAGE = """<!DOCTYPE html><html><head><style>html,body{margin:0;background:#000}</style></head><body>
<script>%THREE%</script>
<script>
let renderer, scene, camera, mesh, gl, W, H, pixels;
window.setup = (o) => {
  W = o.width; H = o.height;
  renderer = new THREE.WebGLRenderer({antialias: true, preserveDrawingBuffer: true});
  renderer.setPixelRatio(1);
  renderer.setSize(W, H);
  renderer.shadowMap.enabled = true;
  renderer.shadowMap.type = THREE.PCFSoftShadowMap;
  document.body.appendChild(renderer.domElement);
  gl = renderer.getContext();
  pixels = new Uint8Array(W * H * 4);
  scene = new THREE.Scene();
  scene.background = new THREE.Color().setRGB(...o.background, THREE.SRGBColorSpace);
  camera = new THREE.PerspectiveCamera(o.fov, W / H, 0.01, 100);
  camera.up.set(...o.up);
  camera.position.set(...o.eye);
  camera.lookAt(...o.target);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x8a8a90, 1.2));
  const key = new THREE.DirectionalLight(0xffffff, 2.2);
  key.position.set(...o.light);
  key.target.position.set(...o.target);
  key.castShadow = true;
  key.shadow.mapSize.set(1024, 1024);
  key.shadow.radius = 3;
  const r = o.extent;
  Object.assign(key.shadow.camera, {left: -r, right: r, top: r, bottom: -r, near: 0.01, far: 20 * r});
  scene.add(key, key.target);
  // a checkered ground: a 2 x 2 texel texture repeated, nearest filtering
  const tex = new THREE.DataTexture(new Uint8Array([235, 235, 228, 255, 204, 204, 198, 255,
                                                    204, 204, 198, 255, 235, 235, 228, 255]), 2, 2);
  tex.magFilter = THREE.NearestFilter; tex.wrapS = tex.wrapT = THREE.RepeatWrapping;
  tex.repeat.set(12, 12); tex.colorSpace = THREE.SRGBColorSpace; tex.needsUpdate = true;
  const ground = new THREE.Mesh(new THREE.PlaneGeometry(o.ground, o.ground),
                                new THREE.MeshStandardMaterial({map: tex, roughness: 0.9}));
  ground.position.set(o.target[0], o.target[1], 0);
  ground.receiveShadow = true;
  scene.add(ground);
  const geom = new THREE.BufferGeometry();
  geom.setAttribute("position", new THREE.BufferAttribute(new Float32Array(o.nv * 3), 3));
  geom.setIndex(new THREE.BufferAttribute(new Uint32Array(o.faces), 1));
  const colour = new THREE.Color().setRGB(...o.colour, THREE.SRGBColorSpace);
  mesh = new THREE.Mesh(geom, new THREE.MeshStandardMaterial({color: colour, roughness: 0.55, metalness: 0.0}));
  mesh.castShadow = mesh.receiveShadow = true;
  scene.add(mesh);
};
function b64ToBytes(s) { const b = atob(s), u = new Uint8Array(b.length);
  for (let i = 0; i < b.length; i++) u[i] = b.charCodeAt(i); return u; }
function bytesToB64(u) { let s = ""; for (let i = 0; i < u.length; i += 0x8000)
  s += String.fromCharCode.apply(null, u.subarray(i, i + 0x8000)); return btoa(s); }
function draw(positions) {
  const attr = mesh.geometry.attributes.position;
  attr.array.set(positions); attr.needsUpdate = true;
  mesh.geometry.computeVertexNormals();
  mesh.geometry.computeBoundingSphere();
  renderer.render(scene, camera);
  gl.readPixels(0, 0, W, H, gl.RGBA, gl.UNSIGNED_BYTE, pixels);   // waits for the frame
}
// one frame as a video writer would use it: vertices in, RGBA pixels (bottom row first) out
window.frame = (b64) => { draw(new Float32Array(b64ToBytes(b64).buffer)); return bytesToB64(pixels); };
// the page alone, timed by itself: frame k's vertices already in the page (sent once, untimed)
let stored = [];
window.store = (b64) => { stored.push(new Float32Array(b64ToBytes(b64).buffer)); };
window.inPage = (k) => { const t0 = performance.now(); draw(stored[k]); return performance.now() - t0; };
</script></body></html>"""


def slug(label: str) -> str:
    return label.split()[0].lower()


def three_page(three: Path, folder: Path) -> Path:
    path = folder / "bench_render.html"
    path.write_text(PAGE.replace("%THREE%", three.read_text(encoding="utf-8").replace("</script", "<\\/script")))
    return path


class Three:
    """The same frames in three.js: frame(i) end to end (vertices in, pixels out), in_page(i) the
    page's own render + read-back of frame i; start_s: page load, set-up and the first frame."""

    def __init__(self, browser, page_path, seq, F, colour, size, camera):
        eye, target, up, fov = (np.asarray(x, float) if i < 3 else x for i, x in enumerate(camera))
        self.w, self.h = size
        t0 = time.perf_counter()
        self.page = page = browser.new_page(viewport={"width": self.w, "height": self.h})
        self.errors = []
        page.on("pageerror", lambda e: self.errors.append(str(e)))
        page.goto(page_path.as_uri(), timeout=60_000)
        extent = float(np.ptp(seq[0], axis=0).max())
        light = target + 2 * extent * (0.8 * up + 0.3 * np.cross(up, target - eye) / np.linalg.norm(target - eye)
                                       + 0.4 * (eye - target) / np.linalg.norm(eye - target))
        page.evaluate("o => setup(o)", {
            "width": self.w, "height": self.h, "background": BACKGROUND, "fov": fov, "eye": eye.tolist(),
            "target": target.tolist(), "up": up.tolist(), "light": light.tolist(), "extent": extent,
            "ground": 12 * extent, "nv": len(seq[0]), "faces": np.asarray(F, np.int64).ravel().tolist(),
            "colour": colour})
        self.enc = [base64.b64encode(f.astype(np.float32).tobytes()).decode() for f in seq]
        self.frame(0)                                               # the first frame compiles the shaders
        self.start_s = time.perf_counter() - t0
        for e in self.enc:
            page.evaluate("b => store(b)", e)
        self.revision = page.evaluate("THREE.REVISION")

    def frame(self, i: int) -> np.ndarray:
        out = self.page.evaluate("b => frame(b)", self.enc[i])
        rgba = np.frombuffer(base64.b64decode(out), np.uint8).reshape(self.h, self.w, 4)
        return np.ascontiguousarray(rgba[::-1, :, :3])              # read back bottom row first

    def in_page(self, i: int) -> float:
        return float(self.page.evaluate("k => inPage(k)", i)) / 1e3

    def close(self) -> None:
        if self.errors:
            raise RuntimeError(f"three.js page failed: {self.errors[0]}")
        self.page.close()


def case(browser, page_path, label, V, F, colour, spec, size, n, out_dir) -> dict:
    """Both renderers on the same n frames, timed alternately frame by frame (so that the other
    work on the machine weighs on both alike); medians, and the median of the per-frame ratios."""
    seq = frames(V, n)
    agg = Agg(seq, F, colour, spec, size)
    agg.frame(0)                                                    # imports, fonts
    three = Three(browser, page_path, seq, F, colour, size, agg.camera)
    ta, tt, tp = [], [], []
    for i in range(n):
        t0 = time.perf_counter()
        img_a = agg.frame(i)
        t1 = time.perf_counter()
        img_t = three.frame(i)
        t2 = time.perf_counter()
        ta.append(t1 - t0)
        tt.append(t2 - t1)
        tp.append(three.in_page(i))
    three.close()
    if out_dir is not None:
        from modaldef.gallery.common import save_png

        save_png(out_dir / f"agg_{slug(label)}_{size[0]}x{size[1]}.png", img_a)
        save_png(out_dir / f"three_{slug(label)}_{size[0]}x{size[1]}.png", img_t)
    return dict(scene=label, vertices=len(V), faces=len(F), size=size, agg_ms=median_ms(ta), ms=median_ms(tt),
                in_page_ms=median_ms(tp), ratio=float(np.median(np.array(ta) / np.array(tt))),
                start_s=three.start_s, revision=three.revision)


def machine() -> str:
    import matplotlib

    return (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
            f"{platform.python_version()}, matplotlib {matplotlib.__version__}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="Spot at the video size only, few frames, nothing written")
    ap.add_argument("--frames", type=int, default=16, help="timed frames per case (default %(default)s)")
    ap.add_argument("--out", metavar="DIR", help="write the last frame of each case as DIR/RENDERER_SCENE_WxH.png")
    ap.add_argument("--three", metavar="PATH", help="the three.js bundle (default: the web player's, from `make js`)")
    args = ap.parse_args(argv)
    from modaldef.export.player import BUNDLE

    three = Path(args.three) if args.three else BUNDLE
    if not three.is_file():
        print(f"needs the three.js bundle at {three} (`make js`, or --three PATH)", file=sys.stderr)
        return 2
    if not os.path.exists(CHROMIUM):
        print(f"needs Chromium at {CHROMIUM} (apt-get install chromium)", file=sys.stderr)
        return 2
    from playwright import sync_api

    out_dir = Path(args.out) if args.out else None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    n = 4 if args.quick else args.frames
    sizes = SIZES[:1] if args.quick else SIZES
    import tempfile

    rows = []
    load = os.getloadavg()[0]
    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench-render-") as tmp, sync_api.sync_playwright() as pw:
        t0 = time.perf_counter()
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        launch_s = time.perf_counter() - t0
        page_path = three_page(three, Path(tmp))
        try:
            for label, V, F, colour, spec in scenes(args.quick):
                for size in sizes:
                    row = case(browser, page_path, label, V, F, colour, spec, size, n, out_dir)
                    print(f"{label} {size[0]}x{size[1]}: Agg {row['agg_ms']:.0f} ms, three.js {row['ms']:.0f} ms "
                          f"(page {row['in_page_ms']:.0f} ms, start {row['start_s']:.1f} s)", file=sys.stderr)
                    rows.append(row)
        finally:
            browser.close()
    total = time.perf_counter() - t_all
    text = section(rows, n, launch_s, rows[0]["revision"], total, load)
    print(text)
    if not args.quick:
        replace_section("render", text)
    return 0


def section(rows, n, launch_s, version, total, load) -> str:
    head = ("| scene | vertices / faces | frame size | matplotlib Agg (ours) | three.js + Chromium, end to end "
            "| three.js, in the page only | Agg / three.js end to end | three.js page set-up + first frame |\n"
            "|---|---:|---:|---:|---:|---:|---:|---:|\n")
    body = "".join(
        f"| {r['scene']} | {r['vertices']:,} / {r['faces']:,} | {r['size'][0]} x {r['size'][1]} | {r['agg_ms']:.0f} ms "
        f"| {r['ms']:.0f} ms | {r['in_page_ms']:.0f} ms | {r['ratio']:.1f}x | {r['start_s']:.1f} s |\n"
        for r in rows)
    return (
        "## Offscreen renderer (`bench_render.py`)\n\n"
        f"Regenerate with `{COMMAND}` (under a minute; `--out DIR` also writes each renderer's last frame). "
        "Milliseconds per frame, medians of "
        f"{n} frames timed alternately (an Agg frame, then the same frame in three.js, so that other work on the "
        "machine weighs on both alike; the ratio is the median of the per-frame ratios), each frame a new deformation of the surface on a ground plane (normals and shading "
        "recomputed): the project's matplotlib Agg renderer (`export/video.py`, as `modaldef gallery` calls it) "
        f"against three.js r{version} in headless Chromium on software WebGL (SwiftShader; no GPU here), with "
        "PBR material, a hemisphere light, a key light casting soft shadow-mapped shadows, a checkered ground "
        "and 4x MSAA. End to end: float32 vertices sent to the page, normals, render, RGB pixels read back "
        "into numpy (what a video writer needs); in the page only: the same frame's render and read-back timed by "
        "the page (its vertices sent beforehand).\n\n"
        + head + body
        + f"\n{machine()}; load average {load:.1f} at the start; Chromium launch {launch_s:.1f} s (once); the "
        f"whole run {total:.0f} s. The cores are shared with other work: between runs on this machine the Agg "
        "figures moved by about a tenth, the three.js ones by up to 2x (SwiftShader uses every core it can get).\n")


if __name__ == "__main__":
    sys.exit(main())
