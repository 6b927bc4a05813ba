"""What every gallery example shares: timing, recording, the picture, the video and the figures.

An example module builds its models (timed), runs them (timed per step), and returns a
:class:`Run`; :func:`write_outputs` turns a Run into NAME.png, NAME.mp4 and NAME.json.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# The paper's Table 1 (Hauser, Shen & O'Brien 2003): render vertices, FEM nodes, tets, modes,
# decomposition time [s].  Examples without a row there (bar) have none.
PAPER_TABLE_1 = {
    "brain": dict(figure="1", render_vertices=18847, nodes=304, tets=997, modes=40, precompute_s=68.5),
    "dodo": dict(figure="5", render_vertices=336, nodes=113, tets=295, modes=40, precompute_s=6.2),
    "bunny": dict(figure="8", render_vertices=2633, nodes=37114, tets=15507, modes=32, precompute_s=24 * 60.0),
    "sphere": dict(figure="video", render_vertices=66, nodes=80, tets=282, modes=40, precompute_s=2.9),
    "sheet": dict(figure="video", render_vertices=195, nodes=195, tets=486, modes=20, precompute_s=14.4),
    "bat": dict(figure="video", render_vertices=241, nodes=310, tets=1030, modes=20, precompute_s=68.9),
}


@dataclass
class Run:
    """One example's results.

    models: the bodies' ModalModels (the first is the one the table reports).
    rec: a recording in the layout of Scene.run() (time (F,), body_masses (B,), vertices_b
      (F, n_b, 3), faces_b, ground_points / ground_normals (G, 3)), optionally arrows
      (F, A, 2, 3) and markers (F, M, 3): what the video shows.
    picture: a recording of one frame (same layout) for the still, e.g. with rest copies beside.
    spec: renderer settings for the video (camera, body colours, caption), the scene-file layout;
      picture_spec: the same for the still (default: spec).
    precompute_s: wall time of every precompute the example ran [s].
    n_steps, step_s: steps taken and their wall time [s] (recording and rendering excluded).
    physics: the example's own numbers (JSON-ready floats).
    """

    models: list
    rec: dict
    picture: dict
    spec: dict
    precompute_s: float
    n_steps: int
    step_s: float
    physics: dict
    dt: float
    notes: str = ""
    picture_spec: dict | None = None

    @property
    def steps_per_second(self) -> float:
        return self.n_steps / max(self.step_s, 1e-12)


class Timer:
    """Accumulates wall time over `with timer:` blocks."""

    def __init__(self):
        self.seconds = 0.0

    def __enter__(self):
        self._t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.seconds += time.perf_counter() - self._t0


def precompute_timed(timer: Timer, source, **options):
    """modaldef.precompute(source, **options), its wall time added to `timer`."""
    from ..pipeline import precompute

    with timer:
        return precompute(source, **options)


def rec_from_frames(times, vertices: list, faces: list, masses, grounds=(), **extra) -> dict:
    """A Scene.run()-layout recording from per-body frame lists: vertices[b] (F, n_b, 3)."""
    rec = {"time": np.asarray(times, float), "body_masses": np.asarray(masses, float)}
    for b, (v, f) in enumerate(zip(vertices, faces)):
        rec[f"vertices_{b}"] = np.asarray(v, float)
        rec[f"faces_{b}"] = np.asarray(f, np.int64)
    rec["ground_points"] = np.array([g[0] for g in grounds], float).reshape(-1, 3)
    rec["ground_normals"] = np.array([g[1] for g in grounds], float).reshape(-1, 3)
    rec.update({k: np.asarray(v, float) for k, v in extra.items()})
    return rec


def one_frame(rec: dict, i: int, copies=()) -> dict:
    """Frame i of `rec` as a one-frame recording, plus `copies`: (vertices (n, 3), faces) extra
    bodies (rest shapes beside the deformed one)."""
    n_bodies = len(rec["body_masses"])
    verts = [rec[f"vertices_{b}"][i] for b in range(n_bodies)] + [c[0] for c in copies]
    faces = [rec[f"faces_{b}"] for b in range(n_bodies)] + [c[1] for c in copies]
    extra = {k: rec[k][i:i + 1] for k in ("arrows", "markers") if k in rec}
    grounds = list(zip(rec["ground_points"], rec["ground_normals"]))
    return rec_from_frames([rec["time"][i]], [v[None] for v in verts], faces, np.ones(len(verts)), grounds, **extra)


def record_scene(scene, n_steps: int, every: int, before=None, after=None) -> tuple[dict, float]:
    """Step `scene` n_steps times, a frame every `every` steps; before(scene, k) / after(scene, k)
    run around step k (untimed).  Returns (Scene.run()-layout recording, stepping wall time [s])."""
    frames = [scene.frame()]
    timer = Timer()
    for k in range(n_steps):
        if before is not None:
            before(scene, k)
        with timer:
            scene.step(1)
        if after is not None:
            after(scene, k)
        if (k + 1) % every == 0 or k + 1 == n_steps:
            frames.append(scene.frame())
    return scene.recording(frames), timer.seconds


def summary(name: str, run: Run, quick: bool) -> dict:
    """The figures NAME.json holds (and the README table shows)."""
    m = run.models[0]
    out = {
        "name": name,
        "quick": bool(quick),
        "nodes": int(m.n_nodes), "tets": int(m.n_tets), "render_vertices": int(m.n_render_vertices),
        "modes": int(m.n_modes),
        "bodies": [dict(nodes=int(b.n_nodes), tets=int(b.n_tets), render_vertices=int(b.n_render_vertices),
                        modes=int(b.n_modes), free=bool(b.is_free)) for b in run.models],
        "precompute_s": round(float(run.precompute_s), 4),
        "steps": int(run.n_steps), "dt": float(run.dt),
        "steps_per_second": round(float(run.steps_per_second), 1),
        "physics": {k: _jsonable(v) for k, v in run.physics.items()},
        "paper": PAPER_TABLE_1.get(name),
        "notes": run.notes,
    }
    return out


def _jsonable(v):
    if isinstance(v, (np.floating, float)):
        return float(v)
    if isinstance(v, (np.integer, int)) and not isinstance(v, bool):
        return int(v)
    if isinstance(v, (np.ndarray, list, tuple)):
        return [_jsonable(x) for x in v]
    return v


def save_png(path: Path, img: np.ndarray) -> Path:
    """Write an (h, w, 3) uint8 image as a palette PNG (small enough to commit)."""
    from PIL import Image

    im = Image.fromarray(img).quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    tmp = path.with_name(path.name + ".part")
    im.save(tmp, format="PNG", optimize=True)
    tmp.replace(path)
    return path


def write_outputs(name: str, run: Run, out_dir: Path, quick: bool, picture_size=(640, 480),
                  video_size=(480, 360)) -> dict:
    """NAME.png (the still), NAME.mp4 (the recording) and NAME.json (the figures) in out_dir."""
    from ..export.video import render_frame, write_video

    out_dir.mkdir(parents=True, exist_ok=True)
    pspec = run.picture_spec or run.spec
    img, _ = render_frame(run.picture, 0, pspec, picture_size, camera=_camera_of(run.picture, pspec))
    save_png(out_dir / f"{name}.png", img)
    write_video(out_dir / f"{name}.mp4", run.rec, run.spec, size=video_size)
    info = summary(name, run, quick)
    tmp = out_dir / f"{name}.json.part"
    tmp.write_text(json.dumps(info, indent=2) + "\n")
    tmp.replace(out_dir / f"{name}.json")
    return info


def _camera_of(rec: dict, spec: dict):
    """The renderer's framing of `rec` under `spec`'s [camera]."""
    from ..export.video import _camera

    return _camera(rec, spec)


def node_nearest(model, point) -> int:
    """Id of the model's node nearest `point` (3,)."""
    return int(np.argmin(np.linalg.norm(model.rest_positions - np.asarray(point, float), axis=1)))


def vertex_nearest(model, point) -> int:
    """Id of the model's render vertex nearest `point` (3,)."""
    return int(np.argmin(np.linalg.norm(model.render_vertices - np.asarray(point, float), axis=1)))
