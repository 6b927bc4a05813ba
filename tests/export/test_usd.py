"""A scene as a USD point cache: every body's points at every time code equal the .npz vertices
(float32), the stage is Z-up in metres at the scene's frame rate, and OpenUSD's validators
report nothing."""
from __future__ import annotations

import numpy as np
import pytest

from modaldef.cli.main import main
from modaldef.runtime.scene import frame_rate

from .conftest import SCENE

from pxr import Usd, UsdGeom, UsdValidation  # noqa: E402  (usd-core: the package's test extra)


@pytest.mark.parametrize("ext", ["usda", "usdc", "usd"])
def test_point_cache_equals_npz_vertices(scene_outputs, ext):
    d, rec = scene_outputs
    stage = Usd.Stage.Open(str(d / f"out.{ext}"))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    fps = stage.GetTimeCodesPerSecond()
    assert fps == pytest.approx(frame_rate(rec["time"]), rel=1e-12)
    names = [p.GetName() for p in stage.GetPrimAtPath("/World").GetChildren()]
    assert names == ["upper", "lower", "stalk", "ground_0"]
    for b, name in enumerate(names[:3]):
        mesh = UsdGeom.Mesh(stage.GetPrimAtPath(f"/World/{name}"))
        F = np.array(mesh.GetFaceVertexIndicesAttr().Get()).reshape(-1, 3)
        np.testing.assert_array_equal(F, rec[f"faces_{b}"])
        pts = mesh.GetPointsAttr()
        codes = pts.GetTimeSamples()
        np.testing.assert_allclose(np.array(codes) / fps, rec["time"], rtol=1e-12, atol=1e-12)
        for i, code in enumerate(codes):
            np.testing.assert_array_equal(np.array(pts.Get(code)), rec[f"vertices_{b}"][i].astype(np.float32))
            lo, hi = np.array(mesh.GetExtentAttr().Get(code))
            np.testing.assert_array_equal(lo, rec[f"vertices_{b}"][i].astype(np.float32).min(axis=0))
    assert np.abs(rec["vertices_1"][-1] - rec["vertices_1"][0]).max() > 0.01   # it moved


def test_openusd_validators_report_nothing(scene_outputs):
    d, _ = scene_outputs
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    assert len(validators) > 10
    for ext in ("usda", "usdc"):
        stage = Usd.Stage.Open(str(d / f"out.{ext}"))
        errors = UsdValidation.ValidationContext(validators).Validate(stage)
        assert [e.GetMessage() for e in errors] == []


def test_bad_usd_extension(tmp_path, capsys):
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE)
    assert main(["simulate", str(scene), "-o", str(tmp_path / "out.usdz"), "--no-progress"]) == 2
    assert "must end in .npz, .mp4, .glb, .gltf, .usd, .usda, .usdc or .wav" in capsys.readouterr().err
