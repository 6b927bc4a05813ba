"""The command line: happy paths, and one clear line + exit code 2 for each bad input."""
from __future__ import annotations

import json

import numpy as np
import pytest

from modaldef.cli.main import main

BEAM = "beam:1,0.1,0.1:8"
CLAMP = ["--fix-box", "-1", "-1", "-1", "1e-9", "1", "1"]


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_precompute_info_modes(tmp_path, capsys):
    model = tmp_path / "beam.npz"
    code, out, err = run(capsys, "precompute", BEAM, "-o", str(model), *CLAMP, "--modes", "6")
    assert code == 0, err
    assert model.exists() and "wrote" in out
    assert "eigen-decomposition" in err                       # per-stage timing lines
    code, out, _ = run(capsys, "info", str(model), "--json")
    info = json.loads(out)
    for key in ("format_version", "n_nodes", "n_tets", "n_fixed_nodes", "n_modes", "n_rigid_modes", "eigenvalues",
                "frequencies_hz", "mass", "volume", "center_of_mass", "inertia", "mass_rule", "n_render_vertices"):
        assert key in info
    assert info["n_modes"] == 6 and info["n_rigid_modes"] == 0 and info["n_fixed_nodes"] == 4
    assert info["frequencies_hz"] == sorted(info["frequencies_hz"])
    np.testing.assert_allclose(info["mass"], 10.0, rtol=1e-12)
    code, out, _ = run(capsys, "modes", str(model), "-o", str(tmp_path / "pics"), "-n", "2")
    assert code == 0
    assert sorted(p.name for p in (tmp_path / "pics").iterdir()) == ["mode_01.png", "mode_02.png", "spectrum.png"]
    assert (tmp_path / "pics" / "mode_01.png").stat().st_size > 5000


BAD = [
    (["--young", "-5"], "Young's modulus must be > 0"),
    (["--young", "0"], "Young's modulus must be > 0"),
    (["--poisson", "0.5"], "Poisson's ratio must be in [0, 0.5)"),
    (["--poisson", "-0.1"], "Poisson's ratio"),
    (["--density", "0"], "density must be > 0"),
    (["--fix-box", "5", "5", "5", "6", "6", "6"], "contains no node"),
    (["--modes", "0"], "--modes must be a positive integer"),
    (["--modes", "100000"], "free DOFs"),
    (["--mass", "onepoint", "--damping", "-1", "0"], "--damping"),
    (["--fps", "0"], "--fps must be > 0"),
]


@pytest.mark.parametrize("extra,message", BAD, ids=[b[1][:24] for b in BAD])
def test_bad_options_give_one_clear_line(tmp_path, capsys, extra, message):
    out_path = tmp_path / "m.npz"
    code, out, err = run(capsys, "precompute", BEAM, "-o", str(out_path), "-q", *(CLAMP if "--fix-box" not in extra else []), *extra)
    assert code == 2
    lines = [ln for ln in err.strip().splitlines() if ln.startswith("modaldef: error")]
    assert len(lines) == 1 and message in lines[0], err
    assert "Traceback" not in err
    assert not out_path.exists()


def test_more_modes_than_free_body_dofs(tmp_path, capsys):
    code, _, err = run(capsys, "precompute", "box:1,1,1:1,1,1", "-o", str(tmp_path / "m.npz"), "-q", "--modes", "30")
    assert code == 2 and "elastic DOFs" in err


@pytest.mark.parametrize("source,anchor,n_all", [(BEAM, CLAMP, 96), ("box:1,1,1:1,1,1", [], 18)],
                         ids=["clamped-beam", "free-box"])
def test_all_modes_accepted_one_more_refused(tmp_path, capsys, source, anchor, n_all):
    # Clamped beam: 36 nodes, 4 fixed -> 96 free DOFs; free cube: 24 DOFs less 6 rigid-body motions.
    import modaldef

    model = tmp_path / "all.npz"
    code, _, err = run(capsys, "precompute", source, "-o", str(model), "-q", *anchor, "--modes", str(n_all),
                       "--min-resolution", "0")
    assert code == 0, err
    m = modaldef.load(model)
    assert m.n_modes == n_all and m.meta["culling"]["culled"] == []
    np.testing.assert_allclose(m.modes.T @ (m.mass_matrix() @ m.modes), np.eye(n_all), atol=1e-10)
    bad = tmp_path / "more.npz"
    code, out, err = run(capsys, "precompute", source, "-o", str(bad), "-q", *anchor, "--modes", str(n_all + 1),
                         "--min-resolution", "0")
    assert code == 2 and "Traceback" not in err
    lines = [ln for ln in err.strip().splitlines() if ln.startswith("modaldef: error: ")]
    assert len(lines) == 1 and f"asked for {n_all + 1} modes" in lines[0], err
    assert f"ask for at most {n_all} modes" in lines[0], err
    assert not bad.exists()


def test_free_component_in_anchored_body(tmp_path, capsys):
    from modaldef.mesh.shapes import box

    a, b = box(1, 1, 1, 1, 1, 1), box(1, 1, 1, 1, 1, 1)
    nodes = np.vstack([a.nodes, b.nodes + [3.0, 0, 0]])
    tets = np.vstack([a.tets, b.tets + a.n_nodes])
    path = tmp_path / "two.npz"
    np.savez(path, nodes=nodes, tets=tets)
    code, _, err = run(capsys, "precompute", str(path), "-o", str(tmp_path / "m.npz"), "-q", "--modes", "3", *CLAMP)
    assert code == 2 and "no fixed node" in err and "--fix-box" in err


def test_fix_nodes_file(tmp_path, capsys):
    ids = tmp_path / "ids.txt"
    ids.write_text("# clamp\n0 1 2\n3, 4\n")
    code, _, err = run(capsys, "precompute", BEAM, "-o", str(tmp_path / "m.npz"), "-q", "--fix-nodes", str(ids), "--modes", "3")
    assert code == 0, err
    ids.write_text("0 99999\n")
    code, _, err = run(capsys, "precompute", BEAM, "-o", str(tmp_path / "m2.npz"), "-q", "--fix-nodes", str(ids))
    assert code == 2 and "out of range" in err and "99999" in err


def test_failed_run_keeps_existing_output(tmp_path, capsys):
    out_path = tmp_path / "m.npz"
    assert run(capsys, "precompute", BEAM, "-o", str(out_path), "-q", *CLAMP, "--modes", "3")[0] == 0
    before = out_path.read_bytes()
    code, _, _ = run(capsys, "precompute", BEAM, "-o", str(out_path), "-q", *CLAMP, "--young", "-1")
    assert code == 2 and out_path.read_bytes() == before


def test_bad_model_file_for_info(tmp_path, capsys):
    p = tmp_path / "x.npz"
    p.write_text("nope")
    code, _, err = run(capsys, "info", str(p))
    assert code == 2 and "not a modaldef model" in err


def test_materials_file_errors(tmp_path, capsys):
    mat = tmp_path / "mat.toml"
    mat.write_text("[[region]]\nbox = [5, 5, 5, 6, 6, 6]\nyoung = 1e7\n")
    code, _, err = run(capsys, "precompute", BEAM, "-o", str(tmp_path / "m.npz"), "-q", *CLAMP, "--materials", str(mat))
    assert code == 2 and "matches no tets" in err
    mat.write_text("[[region]]\nbox = [0, -1, -1, 0.5, 1, 1]\npoisson = 0.7\n")
    code, _, err = run(capsys, "precompute", BEAM, "-o", str(tmp_path / "m.npz"), "-q", *CLAMP, "--materials", str(mat))
    assert code == 2 and "Poisson" in err and "region 0" in err
    mat.write_text("this is = = not toml")
    code, _, err = run(capsys, "precompute", BEAM, "-o", str(tmp_path / "m.npz"), "-q", *CLAMP, "--materials", str(mat))
    assert code == 2 and "not valid TOML" in err
