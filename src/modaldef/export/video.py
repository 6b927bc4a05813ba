"""Scene results to files: the .npz of arrays, and an .mp4 rendered offscreen.

The renderer is a small painter's-algorithm rasterizer on matplotlib's Agg canvas: perspective
camera that frames the whole run (or the scene's [camera]), smooth (Gouraud) shading from vertex
normals (flat for boxes) with a key and a fill light and a highlight, a checkered ground of round-
sized squares with soft contact shadows (or faint grid lines for scale when there is no ground),
back faces of closed surfaces culled (open ones lit on both sides), optional force arrows and
constraint markers.  Frames go to H.264 through imageio-ffmpeg (which ships its own ffmpeg).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..errors import ModaldefError
from ..fileio import atomic_savez
from ..runtime.scene import frame_rate
from ..viz.camera import frame_box

PALETTE = np.array([[0.85, 0.42, 0.30], [0.30, 0.55, 0.85], [0.45, 0.75, 0.40], [0.90, 0.75, 0.30],
                    [0.65, 0.45, 0.80], [0.35, 0.75, 0.75]])


def save_npz(path, rec: dict) -> Path:
    """Write the arrays atomically as an .npz readable with allow_pickle=False."""
    return atomic_savez(path, {k: np.asarray(v) for k, v in rec.items()}, compressed=True)


def _camera(rec: dict, spec: dict):
    """(eye, target, up, fov) framing every body over the whole run (a one-frame recording: all of it)."""
    n_bodies = len(rec["body_masses"])
    pts = np.concatenate([rec[f"vertices_{b}"].reshape(-1, 3) for b in range(n_bodies)])
    if len(rec["time"]) == 1:
        # a still: all of every body in frame (a percentile box would crop its extremities)
        return frame_box(spec, pts.min(axis=0), pts.max(axis=0), distance=1.2)
    return frame_box(spec, np.percentile(pts, 1, axis=0), np.percentile(pts, 99, axis=0), distance=1.15)


def _project(P, eye, target, up, fov, w, h):
    f = target - eye
    f /= np.linalg.norm(f)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    rel = P - eye
    x, y, z = rel @ s, rel @ u, rel @ f
    k = 0.5 * h / np.tan(np.radians(fov) / 2)
    zz = np.maximum(z, 1e-6)
    return np.stack([w / 2 + k * x / zz, h / 2 + k * y / zz], axis=-1), z


def vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(n_verts, 3) unit normals: the area-weighted mean of the normals of the faces at each vertex."""
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    vn = np.zeros_like(V, dtype=float)
    for k in range(3):
        np.add.at(vn, F[:, k], fn)
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)


def _is_closed(F: np.ndarray) -> bool:
    """True when every edge of F (n_faces, 3) is shared by exactly two faces (back faces hidden)."""
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    return bool(np.all(counts == 2))


# Coarse meshes are split into sub-triangles (colours interpolated from the vertices, positions
# linear, so the silhouette is the mesh's own) until about this many triangles face the camera.
SMOOTH_TRIANGLES = 6000


def _shade_body(V, F, eye, light, view_dir, base, cam):
    """Projected triangles (k, 3, 2), their depths (k,) and RGB colours (k, 3) of one body:
    Lambert key and fill light plus a Blinn highlight, evaluated at the vertices from their
    normals and interpolated over the (sub)triangles: Gouraud shading on a painter's canvas
    (flat, from the face normals, for a surface whose faces meet at sharp edges: a box).
    Closed surfaces cull back faces; open ones (soups, sheets) are lit on both sides."""
    V = np.asarray(V, float)
    F = np.asarray(F)
    vn = vertex_normals(V, F)
    tri = V[F]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    unit = fn / np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)
    faceted = np.median(np.einsum("fj,fkj->fk", unit, vn[F])) < 0.95   # sharp edges (a box): flat
    towards = np.einsum("ij,ij->i", fn, eye - tri.mean(axis=1)) > 0
    if _is_closed(F):
        keep, flip = towards, np.zeros(len(F), bool)
    else:
        keep, flip = np.ones(len(F), bool), ~towards
    F, flip, unit = F[keep], flip[keep], unit[keep]
    if not len(F):                                                  # all of it faces away
        return np.zeros((0, 3, 2)), np.zeros(0), np.zeros((0, 3))
    # split coarse meshes: level L puts (L+1)(L+2)/2 sample points per triangle
    level = int(np.clip(np.ceil(np.sqrt(SMOOTH_TRIANGLES / max(len(F), 1))) - 1, 0, 4))
    bary, sub = _subdivision(level)
    P = np.einsum("sk,fkd->fsd", bary, V[F])                      # (f, s, 3) sample positions
    N = (np.repeat(unit[:, None, :], len(bary), axis=1) if faceted
         else np.einsum("sk,fkd->fsd", bary, vn[F]))
    N = np.where(flip[:, None, None], -N, N)
    N /= np.maximum(np.linalg.norm(N, axis=2, keepdims=True), 1e-300)
    half = light - view_dir
    half /= np.linalg.norm(half)
    lam = np.clip(N @ light, 0, 1)
    fill = np.clip(N @ -light, 0, 1)
    spec_ = np.clip(N @ half, 0, 1) ** 40
    rim = (1 - np.abs(N @ view_dir)) ** 3                           # a little sky light at the silhouette
    c = base * (0.28 + 0.66 * lam[..., None] + 0.10 * fill[..., None] + 0.12 * rim[..., None]) + 0.28 * spec_[..., None]
    xy, z = _project(P.reshape(-1, 3), *cam)
    xy, z = xy.reshape(len(F), -1, 2), z.reshape(len(F), -1)
    c = np.clip(c, 0, 1)
    return (xy[:, sub].reshape(-1, 3, 2), z[:, sub].mean(axis=2).reshape(-1),
            c[:, sub].mean(axis=2).reshape(-1, 3))


def _subdivision(level: int):
    """Barycentric sample points (s, 3) of a triangle split `level`+1 times along each edge, and
    the sub-triangles (t, 3) indexing them."""
    n = level + 1
    pts, index = [], {}
    for i in range(n + 1):
        for j in range(n + 1 - i):
            index[i, j] = len(pts)
            pts.append((n - i - j, i, j))
    sub = []
    for i in range(n):
        for j in range(n - i):
            sub.append((index[i, j], index[i + 1, j], index[i, j + 1]))
            if i + j < n - 1:
                sub.append((index[i + 1, j], index[i + 1, j + 1], index[i, j + 1]))
    return np.array(pts, float) / n, np.array(sub)


def _overlays(ax, rec: dict, i: int, cam) -> None:
    """Optional annotations drawn over the bodies: rec["arrows"] (F, A, 2, 3) world segments from
    tail to head (forces), rec["markers"] (F, M, 3) world points (constraint points)."""
    if "arrows" in rec and len(rec["arrows"][i]):
        seg = np.asarray(rec["arrows"][i], float)
        xy, z = _project(seg.reshape(-1, 3), *cam)
        xy = xy.reshape(-1, 2, 2)
        for (x0, y0), (x1, y1) in xy:
            ax.annotate("", xy=(x1, y1), xytext=(x0, y0),
                        arrowprops=dict(arrowstyle="-|>,head_length=0.6,head_width=0.3", color=(0.15, 0.35, 0.95),
                                        lw=2.2, shrinkA=0, shrinkB=0))
    if "markers" in rec and len(rec["markers"][i]):
        xy, _ = _project(np.asarray(rec["markers"][i], float).reshape(-1, 3), *cam)
        ax.scatter(xy[:, 0], xy[:, 1], s=36, c=[(0.9, 0.1, 0.1)], edgecolors="white", linewidths=0.8, zorder=5)


def _nice(x: float) -> float:
    """1, 2 or 5 times a power of ten, near x > 0 (a cell size a reader can take in)."""
    e = np.floor(np.log10(x))
    m = x / 10 ** e
    return float((1 if m < 1.5 else 2 if m < 3.5 else 5 if m < 7.5 else 10) * 10 ** e)


def _length(x: float) -> str:
    return f"{x * 1e3:g} mm" if x < 0.01 else f"{x * 1e2:g} cm" if x < 1 else f"{x:g} m"


_GRID_LOW: dict = {}      # the lowest point of the recording being rendered (not stored in it)


def _reference_grid(ax, rec, eye, target, up, fov, w, h, extent, cell) -> None:
    """A scene without a ground: faint grid lines under the lowest point the bodies reach over the
    run, across `up`, so that size and height read (it is not a ground: nothing rests on it)."""
    from matplotlib.collections import LineCollection

    got = _GRID_LOW.get(id(rec))
    if got is None or got[0] is not rec["time"] or not np.array_equal(got[1], up):
        n_bodies = len(rec["body_masses"])
        low = min(float((rec[f"vertices_{b}"].reshape(-1, 3) @ up).min()) for b in range(n_bodies))
        _GRID_LOW.clear()                                            # one recording at a time
        _GRID_LOW[id(rec)] = got = (rec["time"], np.array(up, float), low)
    low = got[2]
    foot = target + (low - float(target @ up)) * up
    a = np.cross(up, [1.0, 0, 0]) if abs(up[0]) < 0.9 else np.cross(up, [0, 1.0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(up, a)
    n = 12
    k = np.arange(-n, n + 1)
    segs = [(foot + i * cell * a - n * cell * b, foot + i * cell * a + n * cell * b) for i in k]
    segs += [(foot + i * cell * b - n * cell * a, foot + i * cell * b + n * cell * a) for i in k]
    segs = np.array(segs)
    t = np.linspace(0, 1, 9)[None, :, None]                         # split: the near ends must not cross the eye
    pts = segs[:, :1] + t * (segs[:, 1:] - segs[:, :1])
    xy, z = _project(pts.reshape(-1, 3), eye, target, up, fov, w, h)
    xy, z = xy.reshape(len(segs), -1, 2), z.reshape(len(segs), -1)
    lines, alphas = [], []
    for s_xy, s_z, s_w in zip(xy, z, pts):
        for j in range(s_xy.shape[0] - 1):
            if s_z[j] > 1e-3 and s_z[j + 1] > 1e-3:
                lines.append(s_xy[j:j + 2])
                r = np.linalg.norm(0.5 * (s_w[j] + s_w[j + 1]) - foot) / (n * cell)
                alphas.append(max(0.0, 0.5 * (1 - r)))
    if lines:
        colors = np.zeros((len(lines), 4))
        colors[:, :3] = 0.35
        colors[:, 3] = alphas
        ax.add_collection(LineCollection(lines, colors=colors, linewidths=0.8))


def render_frame(rec: dict, i: int, spec: dict, size=(960, 540), camera=None, fig=None):
    """One frame as an (height, width, 3) uint8 image."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.collections import PolyCollection
    from matplotlib.figure import Figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    w, h = size
    eye, target, up, fov = camera or _camera(rec, spec)
    if fig is None:
        fig = Figure(figsize=(w / 100, h / 100), dpi=100)
        FigureCanvasAgg(fig)
    fig.clear()
    ax = fig.add_axes([0, 0, 1, 1])
    ax.set_xlim(0, w)
    ax.set_ylim(0, h)
    ax.axis("off")
    fig.set_facecolor((0.80, 0.86, 0.93))
    light = up * 0.8 + np.cross(up, target - eye) * 0.3 + (eye - target) / np.linalg.norm(eye - target) * 0.4
    light /= np.linalg.norm(light)
    n_bodies = len(rec["body_masses"])
    bodies = [(rec[f"vertices_{b}"][i], rec[f"faces_{b}"]) for b in range(n_bodies)]
    extent = max(np.linalg.norm(eye - target), 1e-3)
    cell = _nice(2.5 * extent / 24)
    grounds = list(zip(rec.get("ground_points", []), rec.get("ground_normals", [])))
    if not grounds:
        _reference_grid(ax, rec, eye, target, up, fov, w, h, extent, cell)
    # ground: a checkerboard around the target's foot on each plane
    for gp, gn in grounds:
        gn = gn / np.linalg.norm(gn)
        foot = target - np.dot(target - gp, gn) * gn
        a = np.cross(gn, [1.0, 0, 0]) if abs(gn[0]) < 0.9 else np.cross(gn, [0, 1.0, 0])
        a /= np.linalg.norm(a)
        b = np.cross(gn, a)
        n_tiles = 24
        ii, jj = np.meshgrid(np.arange(-n_tiles // 2, n_tiles // 2), np.arange(-n_tiles // 2, n_tiles // 2))
        ii, jj = ii.ravel(), jj.ravel()
        corners = np.stack([foot + (ii + di)[:, None] * cell * a + (jj + dj)[:, None] * cell * b
                            for di, dj in ((0, 0), (1, 0), (1, 1), (0, 1))], axis=1)
        xy, z = _project(corners.reshape(-1, 3), eye, target, up, fov, w, h)
        xy, z = xy.reshape(-1, 4, 2), z.reshape(-1, 4)
        keep = np.all(z > 1e-3, axis=1)
        order = np.argsort(-z.mean(axis=1)[keep])
        shade = np.where((ii + jj) % 2 == 0, 0.92, 0.80)[keep][order]
        fade = np.clip(1.2 - np.linalg.norm(corners.mean(axis=1) - foot, axis=1)[keep][order] / (1.25 * extent), 0.25, 1)
        col = (shade * fade + (1 - fade) * 0.86)[:, None] * np.array([1.0, 1.0, 0.97])
        ax.add_collection(PolyCollection(xy[keep][order], facecolors=col, edgecolors="none", antialiased=False))
        if spec is None or spec.get("video", {}).get("shadows", True):
            for V, F in bodies:
                if _is_closed(F):
                    # the faces turned away from the ground cover a closed body's shadow (once,
                    # where it is convex); all of them would darken it twice
                    tri = V[F]
                    F = F[np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]) @ gn > 0]
                d = (V - gp) @ gn
                flat = V - d[:, None] * gn
                sxy, sz = _project(flat[F].reshape(-1, 3), eye, target, up, fov, w, h)
                height = np.clip(d[F].mean(axis=1), 0, None)
                alpha = np.clip(0.45 * (1 - height / (0.5 * extent)), 0.05, 0.45)
                colors = np.zeros((len(F), 4))
                colors[:, 3] = alpha
                ax.add_collection(PolyCollection(sxy.reshape(-1, 3, 2), facecolors=colors, edgecolors="none"))
    # bodies: all triangles, far to near, smooth-shaded from vertex normals
    polys, cols, depth = [], [], []
    view_dir = (target - eye) / np.linalg.norm(target - eye)
    for bi, (V, F) in enumerate(bodies):
        given = (spec or {}).get("body", [])
        base = np.array(given[bi]["color"]) if bi < len(given) and given[bi].get("color") else PALETTE[bi % len(PALETTE)]
        xy, z, c = _shade_body(V, F, eye, light, view_dir, base, (eye, target, up, fov, w, h))
        polys.append(xy)
        cols.append(c)
        depth.append(z)
    if polys:
        P, C, D = np.concatenate(polys), np.concatenate(cols), np.concatenate(depth)
        order = np.argsort(-D)
        ax.add_collection(PolyCollection(P[order], facecolors=C[order], edgecolors=C[order], linewidths=0.3))
    _overlays(ax, rec, i, (eye, target, up, fov, w, h))
    caption = (spec or {}).get("caption")
    ax.text(8, h - 18, caption if caption is not None else f"t = {rec['time'][i]:.2f} s", fontsize=10,
            color=(0.2, 0.2, 0.25))
    ax.text(w - 8, 8, f"{'squares' if grounds else 'grid'}: {_length(cell)}", fontsize=8, ha="right",
            color=(0.35, 0.35, 0.4))
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()
    return img, fig


def write_video(path, rec: dict, spec: dict | None = None, progress: bool = False, size=None,
                audio=None) -> Path:
    """Render every frame of `rec` and write an H.264 .mp4 at the recording's frame rate; audio:
    (samples (n,), rate) muxed in as AAC (the scene's sound, modaldef.sound)."""
    try:
        import imageio_ffmpeg
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise ModaldefError("writing .mp4 needs the 'imageio-ffmpeg' package (pip install imageio-ffmpeg)") from exc
    path = Path(path)
    vid = (spec or {}).get("video", {})
    size = size or (int(vid.get("width", 960)) // 2 * 2, int(vid.get("height", 540)) // 2 * 2)
    t = rec["time"]
    fps = frame_rate(t) or 30.0
    camera = _camera(rec, spec or {})
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(t), desc="render", unit="frame", file=sys.stderr, disable=None)
    writer = imageio_ffmpeg.write_frames(str(path), size, fps=fps, codec="libx264", pix_fmt_out="yuv420p",
                                         macro_block_size=2, quality=7, ffmpeg_log_level="error")
    writer.send(None)
    fig = None
    try:
        for i in range(len(t)):
            img, fig = render_frame(rec, i, spec, size, camera, fig)
            writer.send(np.ascontiguousarray(img))
            if bar is not None:
                bar.update(1)
    finally:
        writer.close()
        if bar is not None:
            bar.close()
    if audio is not None:
        _mux_audio(path, *audio, imageio_ffmpeg.get_ffmpeg_exe())
    return path


def _mux_audio(path: Path, samples, rate: int, ffmpeg: str) -> None:
    """Add the sound track to the .mp4 at `path` (AAC; replaced atomically)."""
    import os
    import subprocess
    import tempfile

    from ..sound import write_wav

    with tempfile.TemporaryDirectory(dir=path.parent, prefix=".modaldef-") as tmp:
        wav = write_wav(Path(tmp) / "sound.wav", np.asarray(samples, float), rate)
        muxed = Path(tmp) / path.name
        res = subprocess.run([ffmpeg, "-y", "-loglevel", "error", "-i", str(path), "-i", str(wav), "-c:v", "copy",
                              "-c:a", "aac", "-b:a", "160k", "-shortest", str(muxed)], capture_output=True, text=True)
        if res.returncode != 0:
            raise ModaldefError(f"adding the sound to '{path}' failed: {res.stderr.strip()[-300:]}")
        os.replace(muxed, path)
