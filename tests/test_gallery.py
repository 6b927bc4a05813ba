"""The gallery: every example still produces its picture, video and figures (reduced, --quick),
and each one's physics holds, in numbers."""
from __future__ import annotations

import json

import numpy as np
import pytest

from modaldef.cli.main import main
from modaldef.gallery import NAMES, example
from modaldef.gallery.common import PAPER_TABLE_1


@pytest.fixture(scope="module")
def out_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("gallery")


_RUNS: dict = {}


@pytest.fixture(params=NAMES)
def result(request, out_dir):
    """(name, figures dict) of `modaldef gallery NAME -o DIR --quick`, run once per name."""
    name = request.param
    if name not in _RUNS:
        assert main(["gallery", name, "-o", str(out_dir), "--quick"]) == 0
        _RUNS[name] = json.loads((out_dir / f"{name}.json").read_text())
    return name, _RUNS[name]


def test_outputs_and_figures(result, out_dir):
    name, info = result
    png, mp4 = out_dir / f"{name}.png", out_dir / f"{name}.mp4"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size <= 200_000
    assert mp4.stat().st_size > 2_000
    for key in ("nodes", "tets", "render_vertices", "modes", "steps"):
        assert isinstance(info[key], int) and info[key] > 0, key
    assert info["precompute_s"] > 0 and info["steps_per_second"] > 0 and info["quick"] is True
    assert info["paper"] == PAPER_TABLE_1.get(name)


def test_physics(result):
    name, info = result
    CHECKS[name](info["physics"], info)


def _brain(p, info):
    # an affine displacement of the lattice nodes is the same affine map at the render vertices
    assert p["affine_error_rel"] < 1e-12
    # held forces settle to the modal static response Phi Lambda^-1 Phi^T f (damped, 0.6 critical)
    assert p["force_response_error_rel"] < 1e-3
    assert abs(p["settled_displacement_m"] - p["static_displacement_m"]) < 1e-3 * p["static_displacement_m"]
    assert info["render_vertices"] > 10 * info["nodes"]            # a fine surface in a coarse lattice


def _dodo(p, info):
    lo, hi = p["young_pa"]
    assert len(p["young_pa"]) == 2 and hi / lo == pytest.approx(40)
    # stiff parts bend by about the modulus ratio (1/40) of what the uniform lattice does; the body alike
    assert p["beak_compliance_ratio"] < 0.1 and p["leg_compliance_ratio"] < 0.1
    assert 0.8 < p["body_compliance_ratio"] < 1.25
    # the ball hit the dodo: the dodo was pushed back, the ball slowed; nothing sank into the ground
    assert p["dodo_vx_min"] < -0.1 and abs(p["ball_vx_end"]) < 0.8 * abs(p["ball_vx_before"])
    assert p["min_ground_gap_m"] > -1e-3 * 0.12       # the scene's penetration tolerance: 1e-3 x the 0.12 m ball


def _bunny(p, info):
    # it bounced (from its modes alone: constraint contact has no restitution) but lower than it fell
    assert p["flight_complete"]
    assert 0.02 < p["rebound_ratio"] < 1.0
    # it deforms on impact: its centre sinks below the height at which its feet touched (by cm)
    assert p["squash_m"] > 0.005
    # the contact lasts about half a period of its lowest elastic mode
    assert 0.5 < p["contact_duration_s"] / p["half_period_lowest_s"] < 2.0
    assert p["energy_max_j"] <= p["energy_start_j"] * (1 + 1e-9)


def _sphere(p, info):
    # through the mid-air collision momentum changes by gravity's impulse only, to round-off
    assert p["collided"]
    assert p["momentum_error_max_ns"] < 1e-10 * p["momentum_scale_ns"]
    assert p["energy_max_j"] <= p["energy_start_j"] * (1 + 1e-9) and p["energy_end_j"] < p["energy_start_j"]


def _sheet(p, info):
    # the dragged corners are at their targets after every step, to round-off, over a 0.22 m lift
    assert p["corner_travel_m"] == pytest.approx(0.22, rel=1e-6)
    assert p["constraint_error_max_m"] < 1e-12


def _bat(p, info):
    # the constraints' work is the energy the undamped wings hold, to round-off
    assert p["work_j"] > 1e-3
    assert p["energy_error_max_j"] < 1e-9 * p["work_j"]
    assert p["constraint_error_max_m"] < 1e-12


def _bar(p, info):
    # resonant forcing grows the mode as F0 / (2 w^2) (sin wt - wt cos wt), and only that mode
    assert p["amplitude_error_rel"] < 1e-2 and p["other_modes_max"] < 1e-12
    # a linear mode lengthens the bar quadratically (4x at twice the amplitude), visibly at the end
    L = p["lengthening_rel_at"]
    assert L["0.1"] / L["0.05"] == pytest.approx(4.0, rel=0.02)
    assert L["1"] > 0.1
    # its second bending frequency is near Euler-Bernoulli's 6.27 times the first
    assert p["bending_frequency_ratio"] == pytest.approx(p["euler_bernoulli_ratio"], rel=0.1)
    # the warped bar beside it: the same modal motion, drawn through the warp, lengthens far less
    # (about half: the second mode turns its sections by more than a radian, see gallery/bar.py)
    assert p["warped_same_motion"] == 0.0
    Lw = p["warped_lengthening_rel_at"]
    assert 0 < Lw["1"] < 0.6 * L["1"] and Lw["0.1"] < 0.6 * L["0.1"]
    assert 1.0 < p["length_warped_m"] < p["length_linear_m"] - 0.1


CHECKS = {"brain": _brain, "dodo": _dodo, "bunny": _bunny, "sphere": _sphere, "sheet": _sheet, "bat": _bat,
          "bar": _bar}


def test_every_example_is_checked():
    assert sorted(CHECKS) == sorted(NAMES)


def test_brain_embedding_is_affine_exact():
    """Independently of the example's own number: a fresh quick brain model's embedding map sends
    an affine node field to the same affine field at its render vertices."""
    from modaldef.gallery import brain
    from modaldef.gallery.common import Timer

    (model,) = brain.build(True, Timer())
    A, b = np.array([[0.1, -0.02, 0.03], [0.0, 0.05, 0.01], [0.02, 0.0, -0.04]]), np.array([0.01, -0.02, 0.005])
    u = (model.render_matrix() @ (model.rest_positions @ A.T + b).ravel()).reshape(-1, 3)
    assert np.abs(u - (model.render_vertices @ A.T + b)).max() < 1e-15 * 10


def test_dodo_is_a_polygon_soup():
    import trimesh

    from modaldef.gallery.shapes import dodo

    s = dodo(1)
    tm = trimesh.Trimesh(s.vertices, s.faces, process=False)
    assert not tm.is_watertight and len(tm.split(only_watertight=False)) >= 8
    # one vertex (the tail's hub) is shared by three separate fans: non-manifold
    counts = np.bincount(s.faces.ravel())
    assert counts.max() >= 6


def test_list_and_errors(capsys):
    assert main(["gallery"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in NAMES)
    assert main(["gallery", "dragon", "-o", "x"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("modaldef: error: unknown gallery example 'dragon'") and "brain, dodo" in err
    assert main(["gallery", "sheet"]) == 2
    assert "-o DIR" in capsys.readouterr().err


@pytest.mark.parametrize("name", NAMES)
def test_view_scene_loads(name, tmp_path):
    """What --view serves: the example's scene file (models saved beside it) reads and steps."""
    from modaldef.cli.gallery import write_scene_toml
    from modaldef.runtime.scene import Scene

    path = write_scene_toml(example(name).view_scene(True), tmp_path, name)
    scene = Scene.from_toml(path)
    scene.step(3)
    assert np.all(np.isfinite(scene.body_positions))


def test_readme_table_from_json(tmp_path):
    """The README table is written from the JSON files: their numbers, beside the paper's row;
    a --quick result is refused."""
    from modaldef.errors import ModaldefError
    from modaldef.gallery.table import BEGIN, END, update_readme

    folder = tmp_path / "docs" / "gallery"
    folder.mkdir(parents=True)
    info = {"name": "sheet", "quick": False, "nodes": 196, "tets": 468, "render_vertices": 196, "modes": 20,
            "precompute_s": 0.07, "steps_per_second": 63599.0, "paper": PAPER_TABLE_1["sheet"]}
    (folder / "sheet.json").write_text(json.dumps(info))
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\n{BEGIN}\nold\n{END}\n\nmore\n")
    update_readme(folder, readme)
    text = readme.read_text()
    row = next(line for line in text.splitlines() if line.startswith("| **sheet**"))
    assert "196 / 468 / 196 / 20" in row and "63,599" in row and "195 / 486 / 195 / 20" in row and "14.4 s" in row
    assert "docs/gallery/sheet.png" in row and "old" not in text and text.endswith("more\n")
    (folder / "sheet.json").write_text(json.dumps({**info, "quick": True}))
    with pytest.raises(ModaldefError, match="--quick"):
        update_readme(folder, readme)


def test_example_folder_runs_the_gallery(tmp_path):
    """examples/NAME/run.py is the one command: it writes the same three files."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "examples" / "sheet" / "run.py"
    spec = importlib.util.spec_from_file_location("sheet_run", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["-o", str(tmp_path), "--quick"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sheet.json", "sheet.mp4", "sheet.png"]


def test_renderer_smooth_shading_parts():
    """The renderer's smooth shading: vertex normals of a sphere are its radial directions; the
    sub-triangle split covers each triangle with barycentric weights summing to one; closed
    surfaces are told from open ones (whose back faces are drawn)."""
    from modaldef.export.video import _is_closed, _subdivision, vertex_normals
    from modaldef.gallery.shapes import bat, uv_sphere

    d, f = uv_sphere(30, 40)
    n = vertex_normals(0.3 * d, f)
    assert np.abs(np.einsum("ij,ij->i", n, d)).min() > 0.995 and np.einsum("ij,ij->i", n, d).min() > 0
    for level in range(4):
        bary, sub = _subdivision(level)
        assert len(sub) == (level + 1) ** 2 and np.allclose(bary.sum(axis=1), 1) and bary.min() >= 0
        # the sub-triangles tile the triangle: their areas (in barycentric space) sum to its area
        a = bary[sub][:, :, 1:]
        e1, e2 = a[:, 1] - a[:, 0], a[:, 2] - a[:, 0]
        area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
        assert area.sum() == pytest.approx(0.5)
    assert _is_closed(f) and not _is_closed(bat(1).faces)


def test_dodo_materials_file_is_the_example_s():
    """examples/dodo/materials.toml (the --materials layout) is what the example uses."""
    from pathlib import Path

    from modaldef.fem.materials import read_materials_toml
    from modaldef.gallery import dodo

    path = Path(__file__).resolve().parent.parent / "examples" / "dodo" / "materials.toml"
    assert read_materials_toml(path) == dodo.materials()


def test_spot_ships_with_its_provenance():
    """The bunny example's mesh is packaged with the project (never read from elsewhere), with
    its licence beside it: Spot, closed, public domain."""
    from importlib import resources

    from modaldef.gallery.bunny import HEIGHT, spot_surface

    data = resources.files("modaldef.gallery") / "data"
    assert "public domain" in (data / "SPOT.txt").read_text()
    s = spot_surface()
    counts = np.bincount(np.sort(np.concatenate([s.faces[:, [0, 1]], s.faces[:, [1, 2]], s.faces[:, [2, 0]]]),
                                 axis=1) @ [s.n_vertices, 1])
    assert s.n_vertices == 2930 and set(counts[counts > 0]) == {2}          # watertight: every edge twice
    assert s.vertices[:, 2].min() == pytest.approx(0, abs=1e-12) and s.vertices[:, 2].max() == pytest.approx(HEIGHT)


def test_readme_table_is_the_committed_figures():
    """The README's gallery block is exactly what the generator writes from the committed
    docs/gallery/*.json (so it was generated, not typed, and has not drifted from them); every
    example has its figures and picture committed; every committed picture is at most 200 kB, a
    PNG, and shown by the table (none stale, none missing)."""
    import re
    from pathlib import Path

    from modaldef.gallery.table import BEGIN, END, table

    root = Path(__file__).resolve().parent.parent
    folder = root / "docs" / "gallery"
    text = (root / "README.md").read_text(encoding="utf-8")
    assert text.count(BEGIN) == 1 and text.count(END) == 1
    block = text.split(BEGIN, 1)[1].split(END, 1)[0]
    assert block == "\n" + table(folder, "docs/gallery/") + "\n", \
        "README gallery table is stale: run `python -m modaldef.gallery.table docs/gallery README.md`"
    assert sorted(p.stem for p in folder.glob("*.json")) == sorted(NAMES)
    pngs = sorted(folder.glob("*.png"))
    assert sorted(p.stem for p in pngs) == sorted(NAMES)
    shown = re.findall(r'<img src="docs/gallery/([^"]+)"', block)
    assert sorted(shown) == sorted(p.name for p in pngs) and len(shown) == len(set(shown))
    for p in pngs:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", p.name
        assert p.stat().st_size <= 200_000, f"{p.name}: {p.stat().st_size} bytes"


def test_gallery_view_command_serves_the_example(monkeypatch, capsys):
    """`modaldef gallery dodo --view --quick` (the command, not only its scene) builds the example,
    serves its bodies and a page at the printed URL, and stops after --duration."""
    import urllib.request

    from modaldef.viewer import server

    seen = {}
    start = server.Viewer.start

    def start_and_look(self):
        start(self)
        seen["bodies"] = self.controller.n_bodies
        seen["served_vertices"] = [len(m.vertices) for m in self.meshes]
        seen["scene_vertices"] = [len(self.controller.vertices(b)) for b in range(self.controller.n_bodies)]
        with urllib.request.urlopen(self.url, timeout=10) as page:
            seen["status"], seen["page"] = page.status, page.read()
        seen["url"] = self.url
        return self

    monkeypatch.setattr(server.Viewer, "start", start_and_look)
    assert main(["gallery", "dodo", "--view", "--quick", "--port", "0", "--duration", "0.2"]) == 0
    out, err = capsys.readouterr()
    # the dodo and the ball thrown at it, each at its own quick model's render vertices
    expected = [b["model"].n_render_vertices for b in example("dodo").view_scene(True)["body"]]
    assert seen["bodies"] == 2 and seen["served_vertices"] == seen["scene_vertices"] == expected
    assert seen["status"] == 200 and b"<html" in seen["page"].lower()
    assert f"open {seen['url']}" in out and "stopped" in out
    assert "building the dodo example" in err and "Traceback" not in err
