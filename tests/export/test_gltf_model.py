"""A model as glTF: morph targets equal the model's render-basis columns to float32 round-off,
sparse storage decodes to the same numbers, and the Khronos validator finds nothing to report."""
from __future__ import annotations

import numpy as np
import pytest

from modaldef.cli.main import main
from modaldef.errors import OptionError
from modaldef.export.gltf import Z_UP_TO_Y_UP, model_gltf, write_model_gltf

from .conftest import assert_valid
from .gltf_read import Gltf, quat_matrix

F32 = 2.0 ** -24  # float32 unit round-off


def check_model_file(path, model, n_modes):
    """The file's mesh equals the model's render surface and its first n_modes render-basis columns."""
    g = Gltf(path)
    P, F, T = g.mesh_arrays()
    np.testing.assert_array_equal(P, model.render_vertices.astype(np.float32))
    np.testing.assert_array_equal(F, model.render_faces)
    B = model.render_basis(np.float64)[:, :n_modes]          # (3 nv, k)
    assert T.shape == (n_modes, model.n_render_vertices, 3)
    got = T.reshape(n_modes, -1).T.astype(np.float64)
    assert np.all(np.abs(got - B) <= F32 * np.abs(B) + 1e-300)  # round-to-nearest float32: <= half an ulp
    mesh = g.doc["meshes"][0]
    assert mesh["extras"]["targetNames"] == [f"mode_{k + 1:02d}" for k in range(n_modes)]
    ex = mesh["extras"]["modaldef"]
    np.testing.assert_array_equal(ex["eigenvalues"], model.eigenvalues[:n_modes])
    np.testing.assert_array_equal(ex["damping"], model.damping)
    np.testing.assert_allclose(ex["gamma"], model.damping[0] * model.eigenvalues[:n_modes] + model.damping[1],
                               rtol=1e-15)
    assert ex["mass"] == model.mass and ex["free"] == model.is_free and ex["anchored"] == (not model.is_free)
    assert mesh["weights"] == [0.0] * n_modes
    return g


@pytest.mark.parametrize("name", ["beam", "box"])
@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
def test_targets_are_the_render_basis(request, tmp_path, name, suffix):
    model = request.getfixturevalue(name)
    path = write_model_gltf(tmp_path / f"{name}{suffix}", model)
    g = check_model_file(path, model, model.n_modes)
    # the one root turns Z-up into Y-up exactly: (x, y, z) -> (x, z, -y)
    root = g.doc["nodes"][g.doc["scenes"][0]["nodes"][0]]
    assert root["rotation"] == Z_UP_TO_Y_UP
    np.testing.assert_allclose(quat_matrix(root["rotation"]), [[1, 0, 0], [0, 0, 1], [0, -1, 0]], atol=1e-15)
    assert_valid(path)


def test_normals_are_unit_and_outward(tmp_path, box):
    path = write_model_gltf(tmp_path / "box.glb", box)
    assert_valid(path)
    g = Gltf(path)
    N = g.accessor(g.doc["meshes"][0]["primitives"][0]["attributes"]["NORMAL"]).astype(float)
    np.testing.assert_allclose(np.linalg.norm(N, axis=1), 1.0, atol=1e-6)
    out = box.render_vertices - box.render_vertices.mean(axis=0)  # a box is convex: every normal points out
    assert np.all(np.einsum("ij,ij->i", N, out) > 0)


def test_modes_picks_the_lowest(tmp_path, beam):
    path = write_model_gltf(tmp_path / "beam8.glb", beam, n_modes=8)
    check_model_file(path, beam, 8)
    assert_valid(path)


def test_sparse_targets_decode_to_the_same_numbers_and_are_smaller(tmp_path, half_clamped):
    beam = half_clamped
    paths = {s: write_model_gltf(tmp_path / f"beam_{s}.glb", beam, sparse=s) for s in ("auto", "always", "never")}
    arrays = {s: Gltf(p).mesh_arrays()[2] for s, p in paths.items()}
    np.testing.assert_array_equal(arrays["auto"], arrays["never"])
    np.testing.assert_array_equal(arrays["always"], arrays["never"])
    docs = {s: Gltf(p).doc for s, p in paths.items()}
    n_sparse = {s: sum("sparse" in docs[s]["accessors"][t["POSITION"]] for t in docs[s]["meshes"][0]["primitives"][0]["targets"])
                for s in paths}
    assert n_sparse == {"auto": beam.n_modes, "always": beam.n_modes, "never": 0}
    # the clamped end's vertices are the zeros left out: 16 bytes per moving vertex instead of 12 per vertex
    moving = int(np.count_nonzero(np.any(arrays["never"] != 0, axis=(0, 2))))
    assert moving < beam.n_render_vertices
    size = {s: p.stat().st_size for s, p in paths.items()}
    assert size["auto"] < size["never"]
    # each sparse target saves 12 bytes per still vertex, pays 2 (uint16 index) per moving one, and
    # its bufferViews and JSON cost a little
    saved = beam.n_modes * (12 * (beam.n_render_vertices - moving) - 2 * moving)
    assert saved - 120 * beam.n_modes <= size["never"] - size["auto"] <= saved
    assert_valid(*paths.values())


def test_large_anchored_model_uses_32_bit_indices(tmp_path, big_anchored):
    path = write_model_gltf(tmp_path / "big.glb", big_anchored)
    g = check_model_file(path, big_anchored, big_anchored.n_modes)
    prim = g.doc["meshes"][0]["primitives"][0]
    assert g.doc["accessors"][prim["indices"]]["componentType"] == 5125
    assert_valid(path)


def test_bad_options(tmp_path, beam):
    with pytest.raises(OptionError, match="--modes must be an integer from 1 to 12"):
        write_model_gltf(tmp_path / "x.glb", beam, n_modes=13)
    with pytest.raises(OptionError, match="--modes must be an integer from 1 to 12"):
        write_model_gltf(tmp_path / "x.glb", beam, n_modes=0)
    with pytest.raises(OptionError, match="sparse must be one of"):
        write_model_gltf(tmp_path / "x.glb", beam, sparse="maybe")
    assert not (tmp_path / "x.glb").exists()


def test_cli_export(tmp_path, beam, capsys):
    model = beam.save(tmp_path / "beam.npz")
    out = tmp_path / "beam.glb"
    assert main(["export", str(model), "-o", str(out), "--modes", "5"]) == 0
    check_model_file(out, beam, 5)
    assert_valid(out)
    before = out.read_bytes()
    for argv, msg in [(["-o", str(tmp_path / "beam.obj")], "must end in .glb, .gltf, .html, .U or .npz"),
                      (["-o", str(out), "--modes", "99"], "--modes must be an integer from 1 to 12"),
                      (["-o", str(out), "--modes", "0"], "--modes must be an integer from 1 to 12")]:
        capsys.readouterr()
        assert main(["export", str(model), *argv]) == 2
        err = capsys.readouterr().err
        assert err.startswith("modaldef: error: ") and msg in err and "Traceback" not in err
    assert out.read_bytes() == before   # a failed run leaves the old output as it was
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    assert main(["export", str(bad), "-o", str(tmp_path / "bad.glb")]) == 2
    assert "is not a modaldef model file" in capsys.readouterr().err
    assert not (tmp_path / "bad.glb").exists()


def test_cli_player_page_is_self_contained(tmp_path, beam):
    """The .html holds the model's .glb (the same bytes as the .glb export) and three.js inline, and
    loads nothing: no external script, stylesheet or URL to fetch."""
    import base64
    import re

    from .conftest import js_tools

    js_tools()
    model = beam.save(tmp_path / "beam.npz")
    out = tmp_path / "beam.html"
    assert main(["export", str(model), "-o", str(out), "--modes", "6"]) == 0
    text = out.read_text(encoding="utf-8")
    glb = base64.b64decode(re.search(r'MODALDEF_GLB = "([A-Za-z0-9+/=]+)"', text).group(1))
    assert glb == model_gltf(beam, 6).glb()
    (tmp_path / "embedded.glb").write_bytes(glb)
    assert_valid(tmp_path / "embedded.glb")
    assert not re.search(r"<(script|link|img)[^>]+(src|href)=", text)
    assert "SPDX-License-Identifier: MIT" in text and "Three.js Authors" in text   # three.js's notice kept
