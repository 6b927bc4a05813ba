"""`modaldef view SCENE.toml`: bad scene files end with one clear line and status 2; a good one is
served (URL printed) and stops after --duration or on Ctrl-C."""
from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest

from modaldef.cli.main import main

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
BOX = "box:0.2,0.2,0.2:2,2,2"


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("text, says", [
    (f'[[body]]\nshape = "{BOX}"\nyoungs = 1e5\n', ":3: 'body[0].youngs' is not a known key"),
    ('dt = -1\n[[body]]\nshape = "box:0.2,0.2,0.2:1,1,1"\n', "'dt'"),
    ('dt = 0.001\n[[body\n', "not valid TOML"),
    ('[[body]]\nmodel = "missing.npz"\n', "missing.npz"),
])
def test_a_bad_scene_file_is_one_line_and_status_2(tmp_path, capsys, text, says):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    code, out, err = run(capsys, "view", str(path), "--port", "0", "--duration", "0")
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("modaldef: error: ") and says in lines[0], err
    assert "Traceback" not in err and "http://" not in out


def test_scene_problems_found_when_building_and_bad_options(tmp_path, capsys):
    path = tmp_path / "low.toml"
    path.write_text(f'[[ground]]\n[[body]]\nshape = "{BOX}"\nmodes = 4\nposition = [0, 0, 0]\n')
    code, _, err = run(capsys, "view", str(path), "--port", "0", "--duration", "0")
    errors = [x for x in err.splitlines() if x.startswith("modaldef: error:")]
    assert code == 2 and len(errors) == 1 and "below ground" in errors[0], err
    code, _, err = run(capsys, "view", str(tmp_path / "nope.toml"))
    assert code == 2 and "does not exist" in err
    scene = str(EXAMPLES / "01_drop" / "scene.toml")
    code, _, err = run(capsys, "view", scene, "--young", "2e5", "--duration", "0")
    assert code == 2 and "--young does not apply to a scene file" in err
    code, _, err = run(capsys, "view", scene, "--dt", "0", "--duration", "0")
    assert code == 2 and "--dt must be a positive" in err


def test_view_a_scene_starts_and_stops(capsys):
    code, out, err = run(capsys, "view", str(EXAMPLES / "01_drop" / "scene.toml"), "--duration", "1", "--port", "0")
    assert code == 0, err
    assert "modaldef viewer: open http://localhost:" in out and "stopped" in out
    assert "building scene" in err and "Traceback" not in err


def test_ctrl_c_stops_a_scene_cleanly():
    proc = subprocess.Popen([sys.executable, "-m", "modaldef.cli.main", "view",
                             str(EXAMPLES / "02_collide" / "scene.toml"), "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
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
