"""The up axis a model carries: detected from the input format, set with --up, kept in the file,
and used for the viewer's gravity and camera."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

import modaldef
from modaldef.cli.main import main
from modaldef.errors import OptionError
from modaldef.pipeline import detect_up


def test_detection_follows_the_format(tmp_path):
    assert detect_up(tmp_path / "a.glb") == "y" and detect_up(tmp_path / "a.GLTF") == "y"
    for name in ("a.obj", "a.ply", "a.stl", "a.off", "a.msh"):
        assert detect_up(tmp_path / name) == "z"
    assert detect_up("box:1,1,1:2,2,2") == "z"


def test_up_is_kept_in_the_file_and_overrides_detection(tmp_path):
    box = trimesh.creation.box(extents=[0.2, 0.4, 0.2])
    glb, obj = tmp_path / "b.glb", tmp_path / "b.obj"
    box.export(glb)
    box.export(obj)
    m = modaldef.precompute(str(glb), embed=True, lattice=4, modes=4, output=tmp_path / "b.npz")
    np.testing.assert_array_equal(modaldef.load(tmp_path / "b.npz").up, [0, 1, 0])
    assert modaldef.precompute(str(obj), embed=True, lattice=4, modes=4).meta["up"] == "z"
    assert modaldef.precompute(str(obj), embed=True, lattice=4, modes=4, up="x").meta["up"] == "x"
    with pytest.raises(OptionError, match="up must be one of x, y, z"):
        modaldef.precompute(str(obj), embed=True, lattice=4, modes=4, up="w")
    np.testing.assert_array_equal(m.up, [0, 1, 0])


def test_cli_up_option(tmp_path, capsys):
    out = tmp_path / "m.npz"
    assert main(["precompute", "box:0.2,0.2,0.6:2,2,3", "-o", str(out), "--modes", "4", "--up", "y", "--quiet"]) == 0
    assert modaldef.load(out).meta["up"] == "y"
    with pytest.raises(SystemExit):
        main(["precompute", "box:0.2,0.2,0.6:2,2,3", "-o", str(out), "--up", "q"])
    assert "invalid choice" in capsys.readouterr().err


def test_files_without_an_up_axis_are_z_up(tmp_path):
    m = modaldef.precompute("box:0.2,0.2,0.2:2,2,2", modes=4)
    meta = dict(m.meta)
    meta.pop("up")
    import dataclasses

    old = dataclasses.replace(m, meta=meta)
    np.testing.assert_array_equal(old.up, [0, 0, 1])
