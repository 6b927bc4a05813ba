"""A simulated scene as one animated glTF: each body's node transform x (base + sum of weights x
targets), sampled at the recorded frames, gives the .npz output's vertices to float32 round-off."""
from __future__ import annotations

import numpy as np
import pytest

from modaldef.cli.main import main

from .conftest import SCENE, assert_valid
from .gltf_read import Gltf, quat_matrix

def sampler_output(g, anim, node, path):
    for ch in anim["channels"]:
        if ch["target"] == {"node": node, "path": path}:
            s = anim["samplers"][ch["sampler"]]
            assert s["interpolation"] == "LINEAR"
            return g.accessor(s["input"]), g.accessor(s["output"])
    return None


@pytest.mark.parametrize("ext", ["glb", "gltf"])
def test_reconstruction_equals_npz_vertices(scene_outputs, ext):
    d, rec = scene_outputs
    g = Gltf(d / f"out.{ext}")
    anim = g.doc["animations"][0]
    root = g.doc["nodes"][g.doc["scenes"][0]["nodes"][0]]
    names = [g.doc["nodes"][c].get("name") for c in root["children"]]
    assert names == ["upper", "lower", "stalk", "ground_0"]
    n_frames = len(rec["time"])
    assert n_frames == 10
    worst = 0.0
    for b in range(3):
        node_id = root["children"][b]
        node = g.doc["nodes"][node_id]
        mesh = g.doc["meshes"][node["mesh"]]
        P, F, T = g.mesh_arrays(node["mesh"])
        np.testing.assert_array_equal(F, rec[f"faces_{b}"])
        k = rec[f"modal_coordinates_{b}"].shape[1]
        assert T.shape[0] == k == len(mesh["extras"]["targetNames"])
        t_in, W = sampler_output(g, anim, node_id, "weights")
        np.testing.assert_array_equal(t_in, rec["time"].astype(np.float32))
        W = W.reshape(n_frames, k)
        np.testing.assert_array_equal(W, rec[f"modal_coordinates_{b}"].astype(np.float32))
        tr = sampler_output(g, anim, node_id, "translation")
        rot = sampler_output(g, anim, node_id, "rotation")
        if rec["body_anchored"][b]:
            assert tr is None and rot is None      # an anchored body animates its weights only
            Ts = np.repeat([node["translation"]], n_frames, axis=0)
            Qs = np.repeat([node["rotation"]], n_frames, axis=0)
        else:
            Ts, Qs = tr[1], rot[1]
            np.testing.assert_allclose(np.linalg.norm(Qs, axis=1), 1.0, atol=1e-6)
        for i in range(n_frames):
            local = P.astype(float) + np.tensordot(W[i].astype(float), T.astype(float), axes=1)
            V = local @ quat_matrix(Qs[i]).T + Ts[i]
            err = np.abs(V - rec[f"vertices_{b}"][i]).max() / np.abs(rec[f"vertices_{b}"][i]).max()
            worst = max(worst, err)
    # float32 positions, quaternions, weights and targets: a few float32 ulps of the coordinates
    assert worst <= 8 * 2.0 ** -24, worst
    # the bodies moved: the check above compares motion, not a still picture
    assert np.abs(rec["vertices_1"][-1] - rec["vertices_1"][0]).max() > 0.01
    assert np.abs(rec["modal_coordinates_2"]).max() > 0


def test_shared_mesh_ground_and_validator(scene_outputs):
    d, rec = scene_outputs
    g = Gltf(d / "out.glb")
    nodes = g.doc["nodes"]
    by_name = {n.get("name"): n for n in nodes}
    assert by_name["upper"]["mesh"] == by_name["lower"]["mesh"] != by_name["stalk"]["mesh"]
    P, F, _ = g.mesh_arrays(by_name["ground_0"]["mesh"])
    n = np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]])
    np.testing.assert_allclose(n / np.linalg.norm(n, axis=1, keepdims=True), [[0, 0, 1]] * 2, atol=1e-6)
    assert np.all(P[:, 2] == 0)
    assert_valid(d / "out.glb", d / "out.gltf")


def test_bad_extension_leaves_nothing(tmp_path, capsys):
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE)
    assert main(["simulate", str(scene), "-o", str(tmp_path / "out.fbx"), "--no-progress"]) == 2
    assert "must end in .npz, .mp4, .glb, .gltf, .usd, .usda, .usdc or .wav" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == [scene]


RIGID = """
dt = 0.002
duration = 0.2
fps = 30
gravity = [0, 0, -9.81]

[[ground]]
point = [0, 0, 0]

[[body]]
shape = "box:0.2,0.2,0.2:2,2,2"
modes = 0
position = [0, 0, 0.3]
angular_velocity = [1, 2, 0]

[[body]]
shape = "box:0.2,0.2,0.2:2,2,2"
modes = 3
position = [0.5, 0, 0.3]
"""


def test_rigid_body_has_no_targets_and_no_weights(tmp_path):
    """A body with modes = 0 is a rigid mesh (no targets, frame channels only); its model shared
    with a body with 3 modes still gives two meshes (the targets differ)."""
    scene = tmp_path / "rigid.toml"
    scene.write_text(RIGID)
    for ext in ("npz", "glb"):
        assert main(["simulate", str(scene), "-o", str(tmp_path / f"out.{ext}"), "--no-progress"]) == 0
    with np.load(tmp_path / "out.npz", allow_pickle=False) as f:
        rec = {k: f[k] for k in f.files}
    g = Gltf(tmp_path / "out.glb")
    anim = g.doc["animations"][0]
    root = g.doc["nodes"][g.doc["scenes"][0]["nodes"][0]]
    rigid, soft = (g.doc["nodes"][c] for c in root["children"][:2])
    assert rigid["mesh"] != soft["mesh"] and "weights" not in rigid and len(soft["weights"]) == 3
    assert "targets" not in g.doc["meshes"][rigid["mesh"]]["primitives"][0]
    assert sampler_output(g, anim, root["children"][0], "weights") is None
    P, _, _ = g.mesh_arrays(rigid["mesh"])
    _, T = sampler_output(g, anim, root["children"][0], "translation")
    _, Q = sampler_output(g, anim, root["children"][0], "rotation")
    for i in range(len(rec["time"])):
        V = P.astype(float) @ quat_matrix(Q[i]).T + T[i]
        assert np.abs(V - rec["vertices_0"][i]).max() <= 8 * 2.0 ** -24 * np.abs(rec["vertices_0"][i]).max()
    assert np.abs(rec["vertices_0"][-1] - rec["vertices_0"][0]).max() > 0.01
    assert_valid(tmp_path / "out.glb")
