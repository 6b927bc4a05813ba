"""`modaldef view` and `modaldef demo`: inputs, the printed URL, the cache, and Ctrl-C."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from modaldef.cli import demo as demo_cli
from modaldef.cli.main import main
from modaldef.errors import ModaldefWarning


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_view_a_model_file_prints_the_url(tmp_path, capsys, beam_model):
    path = beam_model.save(tmp_path / "beam.npz")
    code, out, err = run(capsys, "view", str(path), "--port", "0", "--duration", "0.3")
    assert code == 0, err
    assert "http://localhost:" in out and "stopped" in out
    assert "precomputing" not in err


def test_view_precomputes_a_shape_on_the_fly(capsys):
    code, out, err = run(capsys, "view", "beam:1,0.1,0.1:6", "--fix-box", "-1", "-1", "-1", "1e-9", "1", "1",
                         "--modes", "4", "--port", "0", "--duration", "0.1")
    assert code == 0, err
    assert "precomputing beam:1,0.1,0.1:6" in err and "eigen-decomposition" in err
    assert "http://localhost:" in out


def test_view_refuses_missing_models(tmp_path, capsys):
    code, _, err = run(capsys, "view", str(tmp_path / "nope.npz"))
    assert code == 2 and "does not exist" in err
    code, _, err = run(capsys, "view", "beam:1,0.1,0.1:6", "--fix-box", "-1", "-1", "-1", "1e-9", "1", "1",
                       "--modes", "4", "--port", "0", "--duration", "0", "--dt", "0")
    assert code == 2 and "--dt" in err


def test_view_on_an_exposed_host_warns(tmp_path, capsys, beam_model):
    path = beam_model.save(tmp_path / "beam.npz")
    with pytest.warns(ModaldefWarning, match="anyone who can reach this machine"):
        code, out, err = run(capsys, "view", str(path), "--host", "0.0.0.0", "--port", "0", "--duration", "0")
    assert code == 0


def test_demo_builds_fast_then_uses_the_cache(tmp_path, capsys):
    t0 = time.perf_counter()
    code, out, err = run(capsys, "demo", "--cache", str(tmp_path), "--precompute-only")
    built = time.perf_counter() - t0
    assert code == 0, err
    paths = [tmp_path / os.path.basename(line) for line in out.split()]
    assert len(paths) == 2 and all(p.exists() for p in paths) and "precomputing the demo's Spot" in err
    assert built < 10.0                                    # "within seconds" (about 1 s here)
    code, out, err = run(capsys, "demo", "--cache", str(tmp_path), "--precompute-only")
    assert code == 0 and err.count("using cached") == 2
    spot, ball = demo_cli.demo_models(tmp_path)
    assert spot.n_render_vertices > 2_000 and len(spot.fixed_nodes) > 0 and ball.is_free
    assert 1.0 < spot.frequencies_hz[0] < 10.0             # soft: drags, pokes and the ball visibly move her
    # Spot stands on the ground: her clamped hooves at z = 0, nothing below it
    sc = demo_cli.demo_scene(spot, ball)
    assert bool(sc.anchored[0]) and not bool(sc.anchored[1])
    assert abs(sc.vertices(0)[:, 2].min()) < 1e-9 and sc.vertices(1)[:, 2].min() > 0
    sc.step(round(0.5 / sc.dt))                             # the ball rests beside her; she settles
    assert abs(sc.body_velocities[1]).max() < 0.05 and sc.min_ground_gap() > -1e-3
    # A damaged cache is rebuilt, not fatal.
    paths[0].write_bytes(b"not a model")
    code, out, err = run(capsys, "demo", "--cache", str(tmp_path), "--precompute-only")
    assert code == 0 and "rebuilding" in err
    np.testing.assert_array_equal(demo_cli.demo_models(tmp_path)[0].render_faces, spot.render_faces)


def _sigint_ignored_and_blocked():
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_BLOCK, [signal.SIGINT])


# A viewer started with SIGINT ignored or blocked (both survive exec: a background job of a
# non-interactive shell, or a parent with SIGINT masked) must still stop on Ctrl-C; it served on.
@pytest.mark.parametrize("inherited", [None, _sigint_ignored_and_blocked], ids=["default", "ignored+blocked"])
def test_ctrl_c_stops_cleanly(tmp_path, beam_model, inherited):
    path = beam_model.save(tmp_path / "beam.npz")
    proc = subprocess.Popen([sys.executable, "-m", "modaldef.cli.main", "view", str(path), "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=inherited)
    try:
        line = proc.stdout.readline()
        assert "http://localhost:" in line
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "stopped" in out and "Traceback" not in err
