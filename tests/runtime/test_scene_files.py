"""Scene files: errors name the key and line; the CLI writes the documented arrays (and a video)."""
from __future__ import annotations

import numpy as np
import pytest

from modaldef.cli.main import main
from modaldef.errors import ModaldefError, OptionError
from modaldef.runtime import Scene
from modaldef.runtime.scene import frame_rate

GOOD = """
dt = 0.001
duration = 0.05
fps = 100
gravity = [0, 0, -9.81]
contact = "constraint"
[[ground]]
point = [0, 0, 0]
normal = [0, 0, 1]
friction = 0.5
[[body]]
shape = "box:0.2,0.2,0.2:2,2,2"
young = 1e5
modes = 4
position = [0, 0, 0.2]
"""


def _write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("text,needle", [
    (GOOD.replace("young = 1e5", "youngs = 1e5"), "s.toml:13: 'body[0].youngs' is not a known key"),
    (GOOD.replace("dt = 0.001", "dt = 0"), "s.toml:2: 'dt' must be > 0"),
    (GOOD.replace("dt = 0.001", "dt = -1"), "'dt' must be > 0"),
    (GOOD.replace('shape = "box:0.2,0.2,0.2:2,2,2"', 'model = "missing.npz"'), "'body[0].model': file 'missing.npz' does not exist"),
    (GOOD.replace("position = [0, 0, 0.2]", "position = [0, 0, 0.05]"), "below ground"),
    (GOOD + GOOD[GOOD.index("[[body]]"):].replace("0.2]", "0.25]"), "start inside each other"),
    (GOOD.replace("contact = \"constraint\"", "contact = \"magic\""), "'contact' must be one of"),
    (GOOD + "\n[[joint]]\nbodies = [3]\npoint = [0, 0, 0]\n", "'joint[0].bodies': body 3 does not exist"),
    (GOOD.replace("gravity = [0, 0, -9.81]", "gravity = [0, 0]"), "'gravity' must be a list of 3 numbers"),
    (GOOD.replace("dt = 0.001", "dt = 0.001\nblas_threads = -1"), "'blas_threads' must be"),
])
def test_bad_scenes_name_the_key(tmp_path, text, needle):
    with pytest.raises(OptionError) as exc:
        Scene.from_toml(_write(tmp_path, text))
    assert needle in str(exc.value), str(exc.value)


def test_cli_reports_errors_with_exit_2(tmp_path, capsys):
    p = _write(tmp_path, GOOD.replace("dt = 0.001", "dt = 0"))
    assert main(["simulate", str(p), "-o", str(tmp_path / "o.npz"), "--no-progress"]) == 2
    assert "'dt' must be > 0" in capsys.readouterr().err


def test_cli_writes_the_documented_arrays(tmp_path):
    p = _write(tmp_path, GOOD)
    out = tmp_path / "run.npz"
    assert main(["simulate", str(p), "-o", str(out), "--no-progress"]) == 0
    with np.load(out, allow_pickle=False) as d:
        F = len(d["time"])
        assert F == 6
        assert d["body_masses"].shape == (1,) and np.isclose(d["body_masses"][0], 8.0)
        assert d["body_inertias"].shape == (1, 3, 3)
        for key, shape in [("body_positions", (F, 1, 3)), ("body_orientations", (F, 1, 4)),
                           ("body_velocities", (F, 1, 3)), ("body_angular_velocities", (F, 1, 3)),
                           ("vertices_0", (F, 26, 3)), ("modal_coordinates_0", (F, 4)), ("contact_counts", (F,))]:
            assert d[key].shape == shape, key
        # free fall for 0.05 s from 0.2 m: z = 0.2 - g t^2 / 2
        assert np.isclose(d["body_positions"][-1, 0, 2], 0.2 - 0.5 * 9.81 * 0.05 ** 2, atol=1e-9)


@pytest.mark.parametrize("dt,fps", [(1e-3, 60.0), (1e-3, 24.0), (1 / 240, 30.0), (0.01, 60.0)])
def test_frames_keep_the_requested_rate(tmp_path, dt, fps):
    # frame j sits at the step nearest to j / fps (every step when dt > 1 / fps): over 1 s the
    # recording has fps + 1 frames (60 fps at dt 1 ms is not every 17 steps, 58.8 fps), and every
    # file that states a rate states the one asked for
    text = GOOD.replace("dt = 0.001", f"dt = {dt!r}").replace("duration = 0.05", "duration = 1.0")
    sc = Scene.from_toml(_write(tmp_path, text))
    t = sc.run(fps=fps)["time"]
    rate = min(fps, 1.0 / dt)
    assert len(t) == int(round(rate)) + 1 and t[-1] == pytest.approx(1.0)
    if fps * dt < 1:
        j = np.arange(len(t))
        assert np.max(np.abs(t - j / fps)) <= 0.5 * dt + 1e-12
    assert frame_rate(t) == pytest.approx(rate, rel=1e-9)


def test_python_api_matches_the_file(tmp_path):
    sc = Scene.from_toml(_write(tmp_path, GOOD))
    sc.step(50)
    assert np.isclose(sc.time, 0.05)
    assert sc.vertices(0).shape == (26, 3) and sc.modal_coordinates(0).shape == (4,)


def test_video_is_written(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    p = _write(tmp_path, GOOD.replace("duration = 0.05", "duration = 0.1").replace("fps = 100", "fps = 30"))
    out = tmp_path / "run.mp4"
    assert main(["simulate", str(p), "-o", str(out), "--no-progress"]) == 0
    assert out.stat().st_size > 1000
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(out))
    meta = reader.__next__()
    frames = [np.frombuffer(f, np.uint8) for f in reader]
    assert meta["size"] == (960, 540) and len(frames) >= 3
    img = frames[0].reshape(540, 960, 3)
    assert img.std() > 10          # not a blank frame: ground, body, shading


def test_unknown_output_suffix(tmp_path):
    with pytest.raises(ModaldefError):
        from modaldef.cli.simulate import run

        class A:
            scene, output, duration, fps, no_progress = str(_write(tmp_path, GOOD)), "x.gif", None, None, True
        run(A)


def test_blas_threads_leave_the_result_alone(tmp_path):
    # one BLAS thread (the default) or numpy's own pools: the same steps
    a = Scene.from_toml(_write(tmp_path, GOOD))
    b = Scene.from_toml(_write(tmp_path, GOOD.replace("dt = 0.001", "dt = 0.001\nblas_threads = 0"), "b.toml"))
    a.step(30)
    b.step(30)
    assert np.allclose(a.body_positions, b.body_positions, rtol=0, atol=1e-12)


def test_a_frame_without_a_ground_shows_scale():
    """No ground: faint grid lines under the bodies (the frame is not a flat background), and a
    box is drawn flat (its faces in distinct shades), not smoothed into a blob."""
    from modaldef.export.video import render_frame
    from modaldef.runtime import Scene

    sc = Scene.from_dict({"gravity": [0, 0, 0], "body": [{"shape": "box:0.2,0.2,0.2:2,2,2", "modes": 4,
                                                          "color": [0.9, 0.2, 0.1]}]})
    rec = sc.run(duration=0.02, fps=100)
    img, _ = render_frame(rec, 0, sc.spec, size=(480, 270))
    bg = np.array([0.80, 0.86, 0.93]) * 255
    lower = img[200:260, 20:460].reshape(-1, 3).astype(float)
    lines = np.linalg.norm(lower - bg, axis=1) > 12
    assert 0.01 < lines.mean() < 0.6                      # grid lines, not a blank (or a filled) band
    red = img[(img[:, :, 0] > img[:, :, 2] + 40)]
    shades = np.unique((red[:, 0] // 8).astype(int))
    assert len(red) > 200 and len(shades) >= 3            # the box's visible faces in distinct shades
