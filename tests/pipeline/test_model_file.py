"""Model files: round trip, and refusal of corrupt, truncated, wrong-version or pickled files."""
from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

import modaldef
from modaldef.errors import ModelFileError


@pytest.fixture(scope="module")
def model():
    return modaldef.precompute("beam:1,0.1,0.1:8", fix_box=[(-1, -1, -1, 1e-9, 1, 1)], modes=5,
                               damping=(2e-4, 0.3), min_resolution=None)


def test_round_trip(model, tmp_path):
    p = model.save(tmp_path / "m.npz")
    back = modaldef.load(p)
    for name in ("rest_positions", "tets", "eigenvalues", "modes", "fixed_nodes", "render_vertices",
                 "render_faces", "render_tet", "render_bary", "rigid_modes", "inertia", "damping"):
        np.testing.assert_array_equal(getattr(back, name), getattr(model, name))
    assert back.mass == model.mass and back.mass_rule == model.mass_rule
    assert back.meta["provenance"]["input_sha256"] == model.meta["provenance"]["input_sha256"]
    assert back.meta["options"]["damping"] == [2e-4, 0.3]
    assert not back.modes.flags.writeable                   # frozen: runtime never writes the model


def test_not_a_file(tmp_path):
    with pytest.raises(ModelFileError, match="does not exist"):
        modaldef.load(tmp_path / "missing.npz")


def test_garbage_and_truncated(model, tmp_path):
    g = tmp_path / "garbage.npz"
    g.write_bytes(b"this is not a zip file at all")
    with pytest.raises(ModelFileError, match="not a modaldef model"):
        modaldef.load(g)
    good = model.save(tmp_path / "good.npz").read_bytes()
    t = tmp_path / "trunc.npz"
    t.write_bytes(good[: len(good) // 2])
    with pytest.raises(ModelFileError):
        modaldef.load(t)


def _rewrite(src, dst, edit):
    with np.load(src, allow_pickle=False) as d:
        arrays = {k: d[k] for k in d.files}
    edit(arrays)
    np.savez(dst, **arrays)


def test_wrong_version_and_missing_arrays(model, tmp_path):
    p = model.save(tmp_path / "m.npz")

    def bump(a):
        h = json.loads(str(a["header"]))
        h["format_version"] = 999
        a["header"] = np.array(json.dumps(h))

    _rewrite(p, tmp_path / "v.npz", bump)
    with pytest.raises(ModelFileError, match="version 999"):
        modaldef.load(tmp_path / "v.npz")
    _rewrite(p, tmp_path / "miss.npz", lambda a: a.pop("modes"))
    with pytest.raises(ModelFileError, match="missing arrays"):
        modaldef.load(tmp_path / "miss.npz")


def test_pickle_bearing_file_is_refused(model, tmp_path):
    p = model.save(tmp_path / "m.npz")

    def poison(a):
        a["tets"] = np.array([{"evil": 1}], dtype=object)

    with np.load(p, allow_pickle=False) as d:
        arrays = {k: d[k] for k in d.files}
    poison(arrays)
    np.savez(tmp_path / "pickled.npz", **arrays)       # numpy pickles object arrays
    with zipfile.ZipFile(tmp_path / "pickled.npz") as z:
        assert "tets.npy" in z.namelist()
    with pytest.raises(ModelFileError, match="pickle|objects"):
        modaldef.load(tmp_path / "pickled.npz")


def test_failed_save_keeps_the_old_file(model, tmp_path, monkeypatch):
    p = model.save(tmp_path / "m.npz")
    before = p.read_bytes()

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", boom)
    with pytest.raises(OSError):
        model.save(p)
    assert p.read_bytes() == before
    assert [f.name for f in tmp_path.iterdir()] == ["m.npz"]      # no temp file left behind
