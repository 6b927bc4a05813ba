"""Pictures of mode shapes and the spectrum (matplotlib, offscreen).

mode_figure() and spectrum_figure() build the figures (the caller closes them);
write_mode_pictures() saves them as PNG files.  In a mode's figure the rest shape is a faint grey
ghost (the collection with gid "rest") and the deformed shape (gid "deformed") is drawn over it,
coloured by displacement, with its largest displacement `scale` times the object's size; the
model's up axis (ModalModel.up) is the picture's vertical.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _axes_equal(ax, pts):
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c, r = (lo + hi) / 2, (hi - lo).max() / 2 or 1.0
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))


def mode_displacement(model, i: int, scale: float = 0.15) -> np.ndarray:
    """Render-vertex displacement (n_render_vertices, 3) of mode i, largest = scale * object size."""
    U = model.render_matrix()
    d = (U @ model.modes[:, i]).reshape(-1, 3)
    size = np.ptp(model.render_vertices, axis=0).max()
    amp = np.linalg.norm(d, axis=1).max()
    return d * (scale * size / amp if amp > 0 else 0.0)


def mode_figure(model, i: int, scale: float = 0.15):
    """The matplotlib figure of mode i (0-based): the rest shape as a ghost, the deformed shape over
    it coloured by displacement, seen from above and in front in the model's up axis."""
    plt = _pyplot()
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    faces = model.render_faces
    rest = model.render_vertices
    up = np.asarray(model.up, float)
    vertical = "xyz"[int(np.argmax(np.abs(up)))]
    # a light from above and in front, in the model's own up
    light = 0.8 * up + np.cross(up, [1.0, 0, 0] if abs(up[0]) < 0.9 else [0, 1.0, 0]) * 0.5
    light /= np.linalg.norm(light)
    size = float(np.ptp(rest, axis=0).max()) or 1.0
    d = mode_displacement(model, i, scale)
    p = rest + d
    tri = p[faces]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-30)
    mag = np.linalg.norm(d, axis=1)[faces].mean(axis=1)
    base = plt.cm.viridis(mag / (mag.max() or 1.0))[:, :3]
    shade = 0.45 + 0.55 * np.abs(nrm @ light)
    fig = plt.figure(figsize=(5, 5), dpi=110)
    ax = fig.add_subplot(projection="3d")
    # the rest shape as a faint ghost, the deformed shape over it coloured by displacement
    ax.add_collection3d(Poly3DCollection(rest[faces], facecolors=(0.6, 0.6, 0.6, 0.12), edgecolors="none",
                                         gid="rest"))
    ax.add_collection3d(Poly3DCollection(tri, facecolors=base * shade[:, None], edgecolors="none", gid="deformed"))
    _axes_equal(ax, np.concatenate([rest, p]))
    ax.view_init(elev=20, azim=-60, vertical_axis=vertical)
    ax.set_axis_off()
    sm = plt.cm.ScalarMappable(cmap="viridis", norm=plt.Normalize(0, float(np.linalg.norm(d, axis=1).max())))
    fig.colorbar(sm, ax=ax, shrink=0.6, pad=0.02, label="displacement [m]")
    ax.set_title(f"mode {i + 1}: {model.frequencies_hz[i]:.4g} Hz\n"
                 f"(largest displacement {scale:g} x size = {scale * size:.3g} m; grey: rest)", fontsize=9)
    return fig


def spectrum_figure(model):
    """The matplotlib figure of the spectrum: each kept mode's frequency, labelled (a dozen labels
    at most), and the culled ones as red crosses."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.2), dpi=110)
    f = model.frequencies_hz
    ax.stem(np.arange(1, len(f) + 1), f, basefmt=" ", label="kept")
    step = max(1, int(np.ceil(len(f) / 12)))               # label the frequencies, a dozen at most
    for k in range(0, len(f), step):
        ax.annotate(f"{f[k]:.3g}", (k + 1, f[k]), textcoords="offset points", xytext=(0, 4), ha="center",
                    fontsize=7)
    culled = model.meta.get("culling", {}).get("culled", [])
    if culled:
        ax.plot([c["index"] + 1 for c in culled], [c["frequency_hz"] for c in culled], "rx", label="culled")
    ax.set_xlabel("mode")
    ax.set_ylabel("frequency [Hz]")
    ax.set_title(f"spectrum: {model.n_modes} elastic modes")
    ax.legend(loc="upper left")
    fig.tight_layout()
    return fig


def write_mode_pictures(model, out_dir: str | Path, n: int = 6, scale: float = 0.15) -> list[Path]:
    """mode_XX.png for the first n elastic modes and spectrum.png; returns the paths written."""
    plt = _pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for i in range(min(n, model.n_modes)):
        fig = mode_figure(model, i, scale)
        path = out / f"mode_{i + 1:02d}.png"
        fig.savefig(path, bbox_inches="tight")
        plt.close(fig)
        written.append(path)
    fig = spectrum_figure(model)
    path = out / "spectrum.png"
    fig.savefig(path)
    plt.close(fig)
    written.append(path)
    return written
