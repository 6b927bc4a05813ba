"""Export speed and file sizes: a 36k-vertex surface with 40 modes as glTF (dense, sparse where
smaller, always sparse), as the web player and as Vega's .U; and a 10 s two-body scene as .glb,
.usdc and .npz.

Models: bench_runtime.py's clamped plate (`box:1,0.25,0.01:266,66,2` clamped at x = 0, 36,442
render vertices, 40 modes; cached in the temporary directory like bench_runtime does), and a
36,450-vertex sphere embedded in an 8-cell lattice with its base clamped (bench_viewer.py's), and
the same sphere clamped on its lower half, where half the surface stands still (sparse targets).  Scene: examples/02_collide (two free boxes colliding) run for 10 s.

    python benchmarks/bench_export.py             # the tables (a few minutes the first time)
    python benchmarks/bench_export.py --quick     # small models, nothing written

Prints the tables and puts them in benchmarks/README.md between the export markers.
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from readme_section import replace_section

HERE = Path(__file__).resolve().parent
COMMAND = "python benchmarks/bench_export.py"


def half_clamped_sphere(counts, modes: int):
    """bench_viewer's sphere clamped on its lower half: half its surface stands still."""
    import trimesh

    import modaldef
    from modaldef.mesh.types import SurfaceMesh

    s = trimesh.creation.uv_sphere(radius=0.25, count=list(counts))
    surf = SurfaceMesh(np.asarray(s.vertices, float), np.asarray(s.faces, np.int64), source="uv-sphere")
    return modaldef.precompute(surf, embed=True, lattice=8, modes=modes, young=2e5, poisson=0.4,
                               fix_box=[(-1, -1, -1, 1, 1, 0.0)])


def timed(fn, repeats: int) -> float:
    """Median wall seconds of `repeats` calls."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return float(np.median(out))


def model_rows(label: str, model, folder: Path, repeats: int) -> list[tuple]:
    from modaldef.export.gltf import write_model_gltf
    from modaldef.export.player import write_player
    from modaldef.export.vega import write_vega_modes

    rows = []
    cases = [("glb, dense targets", "m.glb", lambda p: write_model_gltf(p, model, sparse="never")),
             ("glb, sparse where smaller (default)", "a.glb", lambda p: write_model_gltf(p, model)),
             ("glb, every target sparse", "s.glb", lambda p: write_model_gltf(p, model, sparse="always")),
             ("glb, 8 modes (default storage)", "8.glb", lambda p: write_model_gltf(p, model, n_modes=8)),
             ("gltf (base64 buffer)", "a.gltf", lambda p: write_model_gltf(p, model)),
             ("html player", "p.html", lambda p: write_player(p, model)),
             ("Vega .U + .eig", "v.U", lambda p: write_vega_modes(p, model))]
    for name, fname, fn in cases:
        path = folder / fname
        t = timed(lambda: fn(path), repeats)
        size = path.stat().st_size + ((folder / "v.eig").stat().st_size if fname == "v.U" else 0)
        rows.append((label, name, t, size))
    return rows


def player_in_browser(path: Path, seconds: float = 6.0) -> dict:
    """Load the player page in headless Chromium (software WebGL), keep a drag going on the body's
    highest vertex, and count frames: {load_s, fps, steps_per_s}."""
    import shutil

    from playwright import sync_api

    chromium = os.environ.get("MODALDEF_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
    pw = sync_api.sync_playwright().start()
    browser = pw.chromium.launch(executable_path=chromium, headless=True,
                                 args=["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"])
    try:
        page = browser.new_page(viewport={"width": 900, "height": 560})
        t0 = time.perf_counter()
        page.goto(path.as_uri(), timeout=120_000)
        page.wait_for_function("window.modaldefPlayer && window.modaldefPlayer.ready", timeout=120_000,
                               polling=50)
        load = time.perf_counter() - t0
        # a drag held in code (the mouse path is the tests'), swinging the target in a circle
        page.evaluate("""(() => { const p = window.modaldefPlayer, s = p.sim, r = s.rest;
            let top = 0; for (let v = 0; v < r.length / 3; v++) if (r[3 * v + 2] > r[3 * top + 2]) top = v;
            const p0 = s.vertexPosition(top); s.startDrag(top, p0);
            const t0 = performance.now();
            setInterval(() => { const a = (performance.now() - t0) / 500;
              s.moveDrag([p0[0] + 0.01 * Math.cos(a), p0[1] + 0.01 * Math.sin(a), p0[2]]); }, 50); })()""")
        page.wait_for_timeout(1000)
        f0, z0 = page.evaluate("[window.modaldefPlayer.frames, performance.now()]")
        page.wait_for_timeout(1000 * seconds)
        f1, z1 = page.evaluate("[window.modaldefPlayer.frames, performance.now()]")
        dt = page.evaluate("window.modaldefPlayer.sim.dt")
        fps = (f1 - f0) / ((z1 - z0) / 1000)
        return {"load_s": load, "fps": fps, "dt": dt}
    finally:
        browser.close()
        pw.stop()


def sparse_counts(path: Path) -> tuple[int, int]:
    """(sparse targets, all targets) in a .glb."""
    sys.path.insert(0, str(HERE.parent))
    from tests.export.gltf_read import Gltf

    g = Gltf(path)
    targets = g.doc["meshes"][0]["primitives"][0]["targets"]
    return sum("sparse" in g.doc["accessors"][t["POSITION"]] for t in targets), len(targets)


def scene_rows(duration: float, folder: Path) -> tuple[list[tuple], dict]:
    from modaldef.export.gltf import write_scene_gltf
    from modaldef.export.usd import write_scene_usd
    from modaldef.export.video import save_npz
    from modaldef.runtime.scene import Scene

    scene = Scene.from_toml(HERE.parent / "examples" / "02_collide" / "scene.toml")
    t0 = time.perf_counter()
    rec = scene.run(duration=duration)
    sim = time.perf_counter() - t0
    rows = []
    for name, fname, fn in (("glb (frames as animation channels)", "s.glb", lambda p: write_scene_gltf(p, scene, rec)),
                            ("usdc (point cache)", "s.usdc", lambda p: write_scene_usd(p, scene, rec)),
                            ("usda (point cache, text)", "s.usda", lambda p: write_scene_usd(p, scene, rec)),
                            ("npz (compressed arrays)", "s.npz", lambda p: save_npz(p, rec))):
        path = folder / fname
        t = timed(lambda: fn(path), 3)
        rows.append((name, t, path.stat().st_size))
    info = {"frames": len(rec["time"]), "bodies": scene.n_bodies, "steps": scene.n_steps, "simulate_s": sim,
            "vertices": [int(rec[f"vertices_{b}"].shape[1]) for b in range(scene.n_bodies)],
            "modes": [int(rec[f"modal_coordinates_{b}"].shape[1]) for b in range(scene.n_bodies)]}
    return rows, info


def tables(model_info, mrows, srows, sinfo, sparse_note) -> str:
    out = ["| model | output | time | file size |", "|---|---|---:|---:|"]
    for label, name, t, size in mrows:
        out.append(f"| {label} | {name} | {t * 1000:.0f} ms | {size / 2**20:.2f} MiB |")
    out.append("")
    out.append(f"Scene `examples/02_collide` for {sinfo['steps'] * 0.001:g} s: {sinfo['bodies']} bodies "
               f"({', '.join(map(str, sinfo['vertices']))} render vertices, {', '.join(map(str, sinfo['modes']))} modes), "
               f"{sinfo['frames']} frames at 60 fps; simulating it took {sinfo['simulate_s']:.1f} s.\n")
    out.append("| scene output | time | file size |")
    out.append("|---|---:|---:|")
    for name, t, size in srows:
        out.append(f"| {name} | {t * 1000:.0f} ms | {size / 2**10:.0f} KiB |")
    head = "; ".join(model_info)
    why = ("A sparse target costs 14 bytes per moving vertex (a uint16 index and 3 floats; 16 with uint32 "
           "indices) against 12 per vertex dense, so the default stores a target sparse only where about a "
           "seventh or more of the surface stands still.")
    return (f"Models: {head}.  {sparse_note}  {why}\n\n" + "\n".join(out) + "\n\n"
            f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}; "
            "medians of 3 runs (the scene: of 3 writes of one run).\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small models, a 1 s scene, nothing written")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(HERE))
    import modaldef

    if args.quick:
        plate = modaldef.precompute("box:1,0.25,0.01:40,10,2", fix_box=[(-1.0, -1.0, -1.0, 1e-6, 2.0, 2.0)], modes=40)
        from bench_viewer import sphere_model

        sphere = sphere_model((23, 23), modes=20)
        duration = 1.0
    else:
        from bench_runtime import get_model
        from bench_viewer import sphere_model

        plate, _ = get_model("box:1,0.25,0.01:266,66,2", 40, cache=True)
        sphere = sphere_model((135, 135), modes=40)
        duration = 10.0
    half = half_clamped_sphere((23, 23) if args.quick else (135, 135), 20 if args.quick else 40)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        mrows, notes = [], []
        for label, model in ((f"plate, {plate.n_render_vertices:,} vertices", plate),
                             (f"sphere, {sphere.n_render_vertices:,} vertices", sphere),
                             (f"half-clamped sphere, {half.n_render_vertices:,} vertices", half)):
            mrows += model_rows(label, model, folder, 3)
            s, n = sparse_counts(folder / "a.glb")
            still = int(np.count_nonzero(~np.any(model.render_basis(np.float32) != 0, axis=1).reshape(-1, 3).all(axis=1)))
            notes.append(f"{label.split(',')[0]}: {still:,} of {model.n_render_vertices:,} vertices never move, "
                         f"{s} of {n} targets stored sparse by default")
        srows, sinfo = scene_rows(duration, folder)
        from modaldef.export.player import write_player

        prow = []
        for label, model in ((f"plate, {plate.n_render_vertices:,} vertices, {plate.n_modes} modes", plate),):
            write_player(folder / "bench.html", model)
            prow.append((label, (folder / "bench.html").stat().st_size, player_in_browser(folder / "bench.html")))
    info = [f"plate `box:1,0.25,0.01:266,66,2` clamped at x = 0 ({plate.n_render_vertices:,} render vertices, "
            f"{plate.n_modes} modes)" if not args.quick else "quick run",
            f"sphere embedded in an 8-cell lattice, base clamped ({sphere.n_render_vertices:,} vertices, "
            f"{sphere.n_modes} modes)", "the same sphere clamped on its lower half (z < 0)"]
    text = tables(info, mrows, srows, sinfo, "; ".join(notes) + ".")
    text += ("\nThe web player in headless Chromium (software WebGL, SwiftShader, on the same cores), a drag held "
             "on the body's top vertex:\n\n| model | page | load until ready | frames/s while dragged |\n"
             "|---|---:|---:|---:|\n")
    for label, size, r in prow:
        text += f"| {label} | {size / 2**20:.1f} MiB | {r['load_s']:.1f} s | {r['fps']:.1f} |\n"
    print(text)
    if not args.quick:
        replace_section("export", f"## Export (`bench_export.py`)\n\nRegenerate with `{COMMAND}`. {text}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
