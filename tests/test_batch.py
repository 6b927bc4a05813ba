"""`modaldef batch`: a manifest of meshes precomputed on Dask, isolated and resumable, the same
models as `precompute`, on a local cluster and on a real scheduler + worker started here."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

import modaldef
from modaldef.batch import read_manifest
from modaldef.cli.main import main
from modaldef.errors import OptionError

MANIFEST = """
[defaults]
modes = 6
young = 2e5
embed = true
lattice = 4

[[job]]
input = "meshes/post.obj"
fix_box = [[-1, -1, -1, 1, 1, 0.01]]

[[job]]
input = "box:0.2,0.1,0.1:4,2,2"
output = "lib/box.npz"
modes = 8
embed = false

[[job]]
input = "meshes/missing.obj"
"""


@pytest.fixture
def library(tmp_path):
    (tmp_path / "meshes").mkdir()
    post = trimesh.creation.box(extents=[0.1, 0.1, 0.4])
    post.apply_translation([0, 0, 0.2])
    post.export(tmp_path / "meshes" / "post.obj")
    (tmp_path / "lib.toml").write_text(MANIFEST)
    return tmp_path


def _report(out):
    return json.loads((out / "report.json").read_text())["jobs"]


def test_batch_matches_precompute_isolates_a_bad_job_and_resumes(library, capsys):
    out = library / "out"
    code = main(["batch", str(library / "lib.toml"), "-o", str(out), "--workers", "2", "-q"])
    assert code == 1                                          # one job failed
    jobs = _report(out)
    assert [j["status"] for j in jobs] == ["ok", "ok", "error"]
    assert "missing.obj" in jobs[2]["error"] and "not found" in jobs[2]["error"]     # the precompute's own message
    assert jobs[0]["output"].endswith("post.npz") and jobs[1]["output"].endswith("lib/box.npz")
    # the same models as `precompute` with the same options (eigenvalues to 1e-12)
    a = modaldef.load(out / "post.npz")
    ref = modaldef.precompute(str(library / "meshes" / "post.obj"), modes=6, young=2e5, embed=True, lattice=4,
                              fix_box=[(-1, -1, -1, 1, 1, 0.01)])
    np.testing.assert_allclose(a.eigenvalues, ref.eigenvalues, rtol=1e-12)
    b = modaldef.load(out / "lib" / "box.npz")
    ref = modaldef.precompute("box:0.2,0.1,0.1:4,2,2", modes=8, young=2e5)
    np.testing.assert_allclose(b.eigenvalues, ref.eigenvalues, rtol=1e-12)
    assert b.n_modes == 8 and len(b.fixed_nodes) == 0
    # a rerun skips what is up to date, tries the bad job again
    t_built = (out / "post.npz").stat().st_mtime_ns
    code = main(["batch", str(library / "lib.toml"), "-o", str(out), "-q"])
    assert code == 1 and [j["status"] for j in _report(out)] == ["skipped", "skipped", "error"]
    assert (out / "post.npz").stat().st_mtime_ns == t_built
    # a changed input (or option) is done again
    trimesh.creation.box(extents=[0.1, 0.1, 0.5]).export(library / "meshes" / "post.obj")
    main(["batch", str(library / "lib.toml"), "-o", str(out), "-q"])
    assert [j["status"] for j in _report(out)][:2] == ["ok", "skipped"]
    assert "1 ok, 1 skipped, 1 failed" in capsys.readouterr().out


def test_bad_manifests_are_named(tmp_path):
    p = tmp_path / "m.toml"
    for text, match in [("[[job]]\ninput = 'a.obj'\nyoungs = 3\n", "unknown options \\['youngs'\\]"),
                        ("[defaults]\nmodez = 3\n[[job]]\ninput = 'a.obj'\n", "unknown options \\['modez'\\]"),
                        ("[defaults]\nmodes = 3\n", "no \\[\\[job\\]\\]"),
                        ("[[job]]\noutput = 'x.npz'\n", "has no input"),
                        ("[[job]]\ninput = 'a.obj'\n[[job]]\ninput = 'b/a.obj'\n", "also job 1's"),
                        ("[[job]]\ninput = 'a.obj'\noutput = '../x.npz'\n", "inside the output folder"),
                        ("[[job]\n", "not valid TOML")]:
        p.write_text(text)
        with pytest.raises(OptionError, match=match):
            read_manifest(p)


def test_batch_on_a_running_scheduler_and_worker(library):
    """A real `dask scheduler` and `dask worker`, started here on 127.0.0.1."""
    dask = shutil.which("dask", path=str(Path(sys.executable).parent)) or shutil.which("dask")
    assert dask, "the dask command line (pip: dask[distributed]) is needed"
    sched_file = library / "scheduler.json"
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sched_file)], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    try:
        t0 = time.monotonic()
        while not sched_file.exists() and time.monotonic() - t0 < 60:
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        procs.append(subprocess.Popen([dask, "worker", "--scheduler-file", str(sched_file), "--nworkers", "1",
                                       "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        (library / "one.toml").write_text("[[job]]\ninput = 'box:0.2,0.1,0.1:4,2,2'\nmodes = 5\n")
        out = library / "remote"
        assert main(["batch", str(library / "one.toml"), "-o", str(out), "--scheduler", address, "-q"]) == 0
        (job,) = _report(out)
        assert job["status"] == "ok" and job["seconds"] > 0
        ref = modaldef.precompute("box:0.2,0.1,0.1:4,2,2", modes=5)
        np.testing.assert_allclose(modaldef.load(out / "job1.npz").eigenvalues, ref.eigenvalues, rtol=1e-12)
    finally:
        for p in reversed(procs):
            p.terminate()
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
