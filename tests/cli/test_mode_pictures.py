"""`modaldef modes` pictures, checked on the figures they are saved from (modaldef.viz.modes):
the deformed shape is drawn at the stated amplitude over a grey ghost of the rest shape, the title
and the spectrum's labels are the model's frequencies, and the picture's vertical is the model's
up axis (a Y-up model stands upright)."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from mpl_toolkits.mplot3d import proj3d  # noqa: E402

import modaldef  # noqa: E402
from modaldef.viz.modes import mode_displacement, mode_figure, spectrum_figure, write_mode_pictures  # noqa: E402

# A clamped beam 1 m long along x, coarse (54 render vertices).
BEAM = "beam:1,0.1,0.2:8"
CLAMP = [(-1.0, -1.0, -1.0, 1e-9, 1.0, 1.0)]


@pytest.fixture(scope="module")
def beam():
    return modaldef.precompute(BEAM, fix_box=CLAMP, modes=4)


@pytest.fixture
def figures():
    made = []
    yield made
    for fig in made:
        plt.close(fig)


def on_screen(ax, points) -> np.ndarray:
    """Display coordinates [px] (m, 2) of world points (m, 3) in a drawn 3-D axes (y up)."""
    x, y, _ = proj3d.proj_transform(points[:, 0], points[:, 1], points[:, 2], ax.get_proj())
    return ax.transData.transform(np.c_[x, y])


def collections(ax) -> dict:
    return {c.get_gid(): c for c in ax.collections}


def test_the_mode_is_drawn_at_a_visible_amplitude_over_the_rest_shape(beam, figures):
    rest, faces = beam.render_vertices, beam.render_faces
    d = mode_displacement(beam, 0, scale=0.15)
    # the largest displacement is 0.15 x the beam's size (its length, 1 m), at the free tip
    assert np.linalg.norm(d, axis=1).max() == pytest.approx(0.15, rel=1e-12)
    tip = np.argmax(np.linalg.norm(d, axis=1))
    assert rest[tip, 0] == pytest.approx(1.0)
    fig = mode_figure(beam, 0, scale=0.15)
    figures.append(fig)
    fig.canvas.draw()
    ax = fig.axes[0]
    drawn = collections(ax)
    assert set(drawn) == {"rest", "deformed"}
    # the rest shape: every face, a faint grey ghost; the deformed shape: every face, opaque
    ghost, shape = drawn["rest"], drawn["deformed"]
    assert len(ghost.get_paths()) == len(shape.get_paths()) == len(faces)
    np.testing.assert_allclose(ghost.get_facecolor(), [[0.6, 0.6, 0.6, 0.12]] * len(faces))
    np.testing.assert_array_equal(shape.get_facecolor()[:, 3], 1.0)
    # each is drawn where its vertices project (the deformed one at rest + d)
    for coll, P in ((ghost, rest), (shape, rest + d)):
        V = np.concatenate([p.vertices for p in coll.get_paths()])
        x, y, _ = proj3d.proj_transform(P[:, 0], P[:, 1], P[:, 2], ax.M)
        np.testing.assert_allclose([V.min(0), V.max(0)], [[x.min(), y.min()], [x.max(), y.max()]], atol=1e-12)
    # on screen the tip moves by about a tenth of the beam's drawn extent (~18 px of ~210)
    R, D = on_screen(ax, rest), on_screen(ax, rest + d)
    extent = float(np.linalg.norm(R.max(0) - R.min(0)))
    moved = float(np.linalg.norm(D - R, axis=1).max())
    assert extent > 150 and moved > 0.06 * extent, (moved, extent)
    # the title says which mode, its frequency, and the amplitude drawn
    title = ax.get_title()
    assert title.startswith(f"mode 1: {beam.frequencies_hz[0]:.4g} Hz") and "0.15 x size = 0.15 m" in title


def test_the_spectrum_is_labelled_with_the_models_frequencies(beam, figures):
    fig = spectrum_figure(beam)
    figures.append(fig)
    ax = fig.axes[0]
    f = beam.frequencies_hz
    assert 1.0 < f[0] < 2.0                                  # the default soft material: 1.46 Hz
    assert [t.get_text() for t in ax.texts] == [f"{x:.3g}" for x in f]
    np.testing.assert_allclose([t.xy for t in ax.texts], np.c_[np.arange(1, 5), f])
    np.testing.assert_allclose(ax.containers[0].markerline.get_ydata(), f)
    assert ax.get_ylabel() == "frequency [Hz]" and ax.get_title() == "spectrum: 4 elastic modes"


def test_a_long_spectrum_gets_a_dozen_labels_at_most(figures):
    m = modaldef.precompute(BEAM, fix_box=CLAMP, modes=30)
    fig = spectrum_figure(m)
    figures.append(fig)
    ax = fig.axes[0]
    # every third mode labelled (30 / 12 rounded up), each with its own frequency
    assert [t.get_text() for t in ax.texts] == [f"{m.frequencies_hz[k]:.3g}" for k in range(0, 30, 3)]
    np.testing.assert_allclose([t.xy[0] for t in ax.texts], np.arange(1, 31, 3))


@pytest.mark.parametrize("up", ["y", "z"])
def test_the_pictures_vertical_is_the_models_up_axis(up, figures):
    """A post 0.6 m long along y: read as Y-up (a scan, a glTF file) it stands upright on the
    picture; read as Z-up its z axis is the vertical and the post lies across."""
    m = modaldef.precompute("box:0.2,0.6,0.2:2,6,2", modes=4, up=up)
    np.testing.assert_array_equal(m.up, np.eye(3)["xyz".index(up)])
    fig = mode_figure(m, 0)
    figures.append(fig)
    fig.canvas.draw()
    ax = fig.axes[0]
    c = m.render_vertices.mean(0)
    S = on_screen(ax, np.array([c, *(c + 0.3 * np.eye(3))]))
    step = S[1:] - S[0]                                      # the x, y and z axes on the screen
    angle = np.degrees(np.arctan2(np.abs(step[:, 0]), step[:, 1]))   # from screen up
    k = "xyz".index(up)
    assert angle[k] < 1.0 and step[k, 1] > 50                # the up axis points up the picture
    assert all(angle[j] > 45 for j in range(3) if j != k)    # and no other axis does
    if up == "y":
        top, foot = on_screen(ax, np.array([[0, 0.3, 0], [0, -0.3, 0]]) + c)
        assert top[1] - foot[1] > 100                        # the post stands: its top well above its foot


def test_write_mode_pictures_saves_the_figures(beam, tmp_path):
    paths = write_mode_pictures(beam, tmp_path, n=2)
    assert [p.name for p in paths] == ["mode_01.png", "mode_02.png", "spectrum.png"]
    from PIL import Image

    img = np.asarray(Image.open(paths[0]).convert("RGB")).astype(float)
    # coloured (viridis) pixels of the deformed shape and grey ones of the ghost are both there
    chroma = img.max(2) - img.min(2)
    assert (chroma > 60).sum() > 2000
    assert plt.get_fignums() == []                           # every figure closed
