"""Export tests: small models (precomputed once per session), the Khronos glTF validator under Node.

The JavaScript tools come from tools/js (pinned by its package-lock.json), installed into build/js
by tools/js/setup.sh, which the first test that needs them runs.  A missing Node fails these tests
loudly: CI must install it (Debian: nodejs, npm).
"""
from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import modaldef

ROOT = Path(__file__).resolve().parents[2]
VALIDATOR = ROOT / "build" / "js" / "node_modules" / "gltf-validator"
BUNDLE = ROOT / "src" / "modaldef" / "export" / "_web" / "three-bundle.js"

BEAM_CLAMP = [(-1.0, -1.0, -1.0, 1e-6, 1.0, 1.0)]


def js_tools() -> str:
    """Path of node, after making sure tools/js/setup.sh has installed the validator and the bundle."""
    node = shutil.which("node")
    if node is None:
        raise RuntimeError("the export tests need Node.js >= 18 and npm for the Khronos glTF validator "
                           "(Debian: apt-get install nodejs npm)")
    lock = ROOT / "tools" / "js" / "package-lock.json"
    installed = ROOT / "build" / "js" / "package-lock.json"
    if not (VALIDATOR.exists() and BUNDLE.exists() and installed.exists()
            and installed.read_bytes() == lock.read_bytes()):
        subprocess.run(["sh", str(ROOT / "tools" / "js" / "setup.sh")], check=True, timeout=600)
    return node


REPORTS = ROOT / "tests" / "artifacts" / "export" / "validator-reports.jsonl"


@pytest.fixture(scope="session", autouse=True)
def _fresh_reports():
    """Every validator report of this session goes to REPORTS (one JSON line per file)."""
    REPORTS.parent.mkdir(parents=True, exist_ok=True)
    REPORTS.write_text("")


def validate(*paths) -> list[dict]:
    """Khronos glTF-Validator reports (one dict per file: errors, warnings, infos, hints, messages)."""
    node = js_tools()
    res = subprocess.run([node, str(ROOT / "tools" / "js" / "validate.js"), *map(str, paths)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    reports = [json.loads(line) for line in res.stdout.splitlines() if line.strip()]
    assert len(reports) == len(paths)
    with REPORTS.open("a") as fh:
        for rep in reports:
            fh.write(json.dumps({k: rep[k] for k in ("errors", "warnings", "infos", "hints", "messages")}
                                | {"file": Path(rep["file"]).name}) + "\n")
    return reports


def assert_valid(*paths) -> None:
    """Nothing at all from the validator on any of the files: no errors, warnings, infos or hints."""
    for rep in validate(*paths):
        assert (rep["errors"], rep["warnings"], rep["infos"], rep["hints"]) == (0, 0, 0, 0), \
            (rep["file"], rep["messages"])


@pytest.fixture(scope="session")
def beam():
    """Clamped beam (anchored), 12 modes; its clamped end does not move (sparse targets)."""
    return modaldef.precompute("beam:1,0.1,0.1:12", fix_box=BEAM_CLAMP, modes=12, young=2e5, poisson=0.4)


@pytest.fixture(scope="session")
def box():
    """A free box, 8 modes."""
    return modaldef.precompute("box:0.4,0.2,0.2:4,2,2", modes=8, young=2e5)


@pytest.fixture(scope="session")
def big_anchored():
    """163,842 render vertices (uint32 indices, sparse indices), feet clamped, 4 modes."""
    return modaldef.precompute("blob:0.6:7", fix_box=[(-1.0, -1.0, -1.0, 1.0, 1.0, -0.14)], modes=4,
                               young=2e5, poisson=0.4, embed=True, lattice=4)


@pytest.fixture(scope="session")
def half_clamped():
    """A beam clamped along its first half: half its render vertices never move (sparse wins)."""
    return modaldef.precompute("beam:1,0.1,0.1:12", fix_box=[(-1.0, -1.0, -1.0, 0.5 + 1e-6, 1.0, 1.0)], modes=6,
                               young=2e5, poisson=0.4)


# Two free boxes (one model: one shared mesh) on ball joints, a clamped anchored stalk, a ground.
SCENE = """
dt = 0.002
duration = 0.3
fps = 30
gravity = [0, 0, -9.81]

[[ground]]
point = [0, 0, 0]

[[body]]
name = "upper"
shape = "box:0.2,0.2,0.2:2,2,2"
young = 1e5
modes = 6
position = [0, 0, 1]
angular_velocity = [0, 2, 0]

[[body]]
name = "lower"
shape = "box:0.2,0.2,0.2:2,2,2"
young = 1e5
modes = 6
position = [0.2, 0, 1]
velocity = [0, 0.5, 0]

[[body]]
name = "stalk"
shape = "beam:0.5,0.05,0.05:8"
fix_box = [[-1, -1, -1, 1e-6, 1, 1]]
young = 2e5
poisson = 0.4
density = 600
modes = 5
orientation = [0.7071067811865476, 0, -0.7071067811865476, 0]
position = [-0.6, 0, 0]

[[joint]]
bodies = [0]
point = [-0.1, -0.1, 1.1]

[[joint]]
bodies = [0, 1]
point = [0.1, 0, 1]
"""


@pytest.fixture(scope="session")
def scene_outputs(tmp_path_factory):
    """The scene simulated once to every output format: (folder, the .npz arrays)."""
    from modaldef.cli.main import main

    d = tmp_path_factory.mktemp("scene")
    scene = d / "scene.toml"
    scene.write_text(SCENE)
    for ext in ("npz", "glb", "usda"):       # through the command line
        assert main(["simulate", str(scene), "-o", str(d / f"out.{ext}"), "--no-progress"]) == 0
    from modaldef.export.gltf import write_scene_gltf
    from modaldef.export.usd import write_scene_usd
    from modaldef.runtime.scene import Scene

    sc = Scene.from_toml(scene)                # and the writers, from one more (deterministic) run
    rec = sc.run()
    write_scene_gltf(d / "out.gltf", sc, rec)
    write_scene_usd(d / "out.usdc", sc, rec)
    write_scene_usd(d / "out.usd", sc, rec)
    with np.load(d / "out.npz", allow_pickle=False) as f:
        rec = {k: f[k] for k in f.files}
    return d, rec
