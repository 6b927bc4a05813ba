"""Browser viewer throughput: vertex frames delivered to a connected headless browser, and the
simulation's step rate while the object is being dragged.

For render surfaces of about 1k, 10k and 36k vertices (a sphere embedded in a coarse lattice,
clamped at its base), the viewer serves the model to headless Chromium (software WebGL) while a
scripted drag swings a point on it in a circle (pointer updates at 20 Hz, as a browser sends
them).  Frames are counted server-side, as they are serialized onto the client's websocket (viser's
websocket lives in a Web Worker, out of the page's sight); coalesced updates that never left the
server do not count.

    python benchmarks/bench_viewer.py             # the full table (about a minute)
    python benchmarks/bench_viewer.py --quick     # one small case, nothing written

Prints the table and puts it in benchmarks/README.md between the viewer markers.
"""
from __future__ import annotations

import argparse
import os
import platform
import shutil
import sys
import threading
import time
from pathlib import Path

import numpy as np
from readme_section import replace_section

HERE = Path(__file__).resolve().parent
COMMAND = "python benchmarks/bench_viewer.py"
CHROMIUM = os.environ.get("MODALDEF_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
# (label, trimesh uv-sphere counts giving about that many vertices).
SIZES = [("1k", (23, 23)), ("10k", (71, 71)), ("36k", (135, 135))]
GOAL_FPS = 30.0


def sphere_model(counts, modes: int = 20):
    """A unit-ish sphere surface with ~counts[0]*counts[1] vertices, embedded and clamped at its base."""
    import trimesh

    import modaldef
    from modaldef.mesh.types import SurfaceMesh

    s = trimesh.creation.uv_sphere(radius=0.25, count=list(counts))
    surf = SurfaceMesh(np.asarray(s.vertices, float), np.asarray(s.faces, np.int64), source="uv-sphere")
    return modaldef.precompute(surf, embed=True, lattice=8, modes=modes, young=2e5, poisson=0.4,
                               fix_box=[(-1, -1, -1, 1, 1, -0.2)])


class FrameCounter:
    """Counts vertex updates of one scene node as viser serializes them for a websocket client."""

    def __init__(self, node_name: str):
        from viser import _messages

        self.cls = _messages.SceneNodeUpdateMessage
        self.orig = self.cls.as_serializable_dict
        self.count = 0
        counter = self

        def counted(msg, *args, **kwargs):
            if msg.name == node_name and "vertices" in msg.updates:
                counter.count += 1
            return counter.orig(msg, *args, **kwargs)

        self.cls.as_serializable_dict = counted

    def close(self) -> None:
        self.cls.as_serializable_dict = self.orig


def scripted_drag(controller, model, stop: threading.Event, radius: float, hz: float = 20.0) -> None:
    """Grab the top of the object and swing the pointer in a circle until `stop` is set."""
    v = model.render_vertices
    top = v[np.argmax(v[:, 2])]
    hit, dist = controller.nearest(0, top)
    if dist > 1e-6:
        raise RuntimeError("could not grab the object")
    controller.grab(hit)
    t0 = time.perf_counter()
    while not stop.is_set():
        t = time.perf_counter() - t0
        controller.drag_to(top + radius * np.array([np.cos(2 * t), np.sin(2 * t), 0.3 * np.sin(3 * t)]))
        stop.wait(1.0 / hz)
    controller.release()


def measure(label: str, counts, seconds: float, warmup: float) -> dict:
    from playwright.sync_api import sync_playwright

    from modaldef.viewer.controller import ViewerController
    from modaldef.viewer.server import Viewer

    model = sphere_model(counts)
    # the model as a one-body scene, in its default (exact, "constraint") drag mode
    viewer = Viewer(ViewerController.from_model(model), port=0, fps=60, shadows=False, environment=False,
                    grid=False).start()
    counter = FrameCounter("/bodies/0")
    c = viewer.controller
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
            page = browser.new_page(viewport={"width": 800, "height": 500})
            page.goto(viewer.url, timeout=60_000)
            t0 = time.monotonic()
            while not viewer.server.get_clients():
                if time.monotonic() - t0 > 60:
                    raise RuntimeError("the browser never connected")
                time.sleep(0.1)
            stop = threading.Event()
            drag = threading.Thread(target=scripted_drag, args=(c, model, stop, 0.05), daemon=True)
            drag.start()
            time.sleep(warmup)
            n0, s0, f0, t0 = counter.count, c.steps, viewer.frames_sent, time.perf_counter()
            time.sleep(seconds)
            n1, s1, f1, t1 = counter.count, c.steps, viewer.frames_sent, time.perf_counter()
            # Headroom: the same dragged simulation, unthrottled (what the real-time loop could take).
            with c.lock:
                v = model.render_vertices
                top = v[np.argmax(v[:, 2])]
                c.grab(c.nearest(0, top)[0], client=99)
                c.drag_to(top + [0.05, 0, 0], client=99)
                tq = time.perf_counter()
                c._step(3000)
                max_rate = 3000 / (time.perf_counter() - tq)
                c.release(client=99)
            stop.set()
            drag.join(5)
            browser.close()
    finally:
        counter.close()
        viewer.stop()
    span = t1 - t0
    return {"label": label, "n_vertices": model.n_render_vertices, "n_faces": len(model.render_faces),
            "n_modes": model.n_modes, "fps_delivered": (n1 - n0) / span, "fps_handed": (f1 - f0) / span,
            "steps_per_s": (s1 - s0) / span, "real_time": (s1 - s0) * c.dt / span, "max_steps_per_s": max_rate,
            "mb_per_s": (n1 - n0) * model.n_render_vertices * 12 / span / 1e6}


def table(rows: list[dict]) -> str:
    head = ("| render surface | vertices | faces | modes | frames/s delivered to the browser | frames/s "
            "handed to viser | steps/s while dragging (dt 1 ms) | real time | steps/s unthrottled, dragged | "
            "vertex data |\n"
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n")
    body = "".join(
        f"| {r['label']} | {r['n_vertices']:,} | {r['n_faces']:,} | {r['n_modes']} | **{r['fps_delivered']:.1f}** | "
        f"{r['fps_handed']:.1f} | {r['steps_per_s']:,.0f} | {r['real_time']:.2f}x | {r['max_steps_per_s']:,.0f} | "
        f"{r['mb_per_s']:.1f} MB/s |\n"
        for r in rows)
    return head + body


def machine() -> str:
    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"


def write_readme(text: str) -> None:
    replace_section("viewer", text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one small case, short, nothing written")
    ap.add_argument("--seconds", type=float, default=8.0, help="measuring window per case (default %(default)s)")
    args = ap.parse_args(argv)
    if not os.path.exists(CHROMIUM):
        print(f"needs Chromium at {CHROMIUM} (apt-get install chromium)", file=sys.stderr)
        return 2
    sizes = SIZES[:1] if args.quick else SIZES
    seconds = 3.0 if args.quick else args.seconds
    rows = []
    for label, counts in sizes:
        r = measure(label, counts, seconds, warmup=2.0 if args.quick else 4.0)
        print(f"{label}: {r['n_vertices']} vertices, {r['fps_delivered']:.1f} frames/s delivered, "
              f"{r['steps_per_s']:.0f} steps/s", file=sys.stderr)
        rows.append(r)
    text = (
        "## Browser viewer\n\n"
        f"Regenerate with `{COMMAND}`. Headless Chromium with software WebGL (SwiftShader) is connected; "
        "a scripted drag swings a point in a circle (pointer at 20 Hz), the viewer pushes up to 60 frames/s; "
        "frames are counted as viser serializes them onto the browser's websocket. "
        f"Goal: at least {GOAL_FPS:.0f} frames/s for a 10k-vertex surface.\n\n"
        + table(rows)
        + f"\n{machine()}; {seconds:.0f} s windows. The browser, the server and the simulation share the cores: "
        "on a busy machine the figures move by a quarter between runs.\n")
    print(text)
    if not args.quick:
        write_readme(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
