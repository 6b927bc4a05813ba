"""Model files from other modaldef versions, and models whose arrays were edited to disagree.

Version 2 is written (version 1's arrays plus ``mode_rotations``, the modes' rotation fields for
modal warping).  Version 1 files load: their rotation fields are computed from the stored mesh and
modes (what precompute stores).  Files written before models recorded their up axis (meta "up",
added within version 1) are migrated: read as z-up, with a warning.  Any other version is refused
with a message naming the version found, the versions read, and the fix (re-run precompute on the
source mesh, named from the file's provenance).
"""
from __future__ import annotations

import json
import re
import warnings

import numpy as np
import pytest

import modaldef
from modaldef.errors import ModaldefWarning, ModelFileError
from modaldef.model import FORMAT_VERSION

SOURCE = "beam:1,0.1,0.1:6"


@pytest.fixture(scope="module")
def model():
    return modaldef.precompute(SOURCE, fix_box=[(-1, -1, -1, 1e-9, 1, 1)], modes=4, min_resolution=None)


def _arrays(model, tmp_path):
    p = model.save(tmp_path / "fresh.npz")
    with np.load(p, allow_pickle=False) as d:
        return {k: d[k] for k in d.files}


def _write(tmp_path, arrays, header=None, name="edited.npz", **changes):
    a = dict(arrays)
    a.update(changes)
    if header is not None:
        a["header"] = np.array(json.dumps(header))
    p = tmp_path / name
    np.savez(p, **a)
    return p


def _header(arrays):
    return json.loads(str(arrays["header"]))


def test_fresh_files_record_the_up_axis_and_load_without_warnings(model, tmp_path):
    a = _arrays(model, tmp_path)
    assert _header(a)["format_version"] == FORMAT_VERSION == 2
    assert a["mode_rotations"].shape == a["modes"].shape
    assert _header(a)["meta"]["up"] == "z"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        back = modaldef.load(tmp_path / "fresh.npz")
    np.testing.assert_array_equal(back.up, [0, 0, 1])


def test_a_file_from_before_the_up_axis_is_migrated_with_a_warning(model, tmp_path):
    # what the writer did before the up axis was recorded: the same arrays, meta without "up"
    a = _arrays(model, tmp_path)
    h = _header(a)
    del h["meta"]["up"]
    p = _write(tmp_path, a, h, name="before-up.npz")
    with pytest.warns(ModaldefWarning, match=r"before model files recorded their up axis.*z-up.*save\(path\)"):
        old = modaldef.load(p)
    assert old.meta["up"] == "z"
    np.testing.assert_array_equal(old.up, [0, 0, 1])
    np.testing.assert_array_equal(old.modes, model.modes)          # nothing else changes
    np.testing.assert_array_equal(old.eigenvalues, model.eigenvalues)
    # re-saving records it: the re-saved file loads silently, with the same up axis
    old.save(tmp_path / "resaved.npz")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = modaldef.load(tmp_path / "resaved.npz")
    assert again.meta["up"] == "z"


def test_a_version_1_file_loads_with_its_rotation_fields_computed(model, tmp_path):
    # what version 1 writers wrote: no mode_rotations array, format_version 1
    a = _arrays(model, tmp_path)
    h = _header(a)
    h["format_version"] = 1
    del a["mode_rotations"]
    p = _write(tmp_path, a, h, name="v1.npz")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        old = modaldef.load(p)
    np.testing.assert_allclose(old.mode_rotations, model.mode_rotations, rtol=0, atol=1e-12 * np.abs(model.mode_rotations).max())
    np.testing.assert_array_equal(old.modes, model.modes)
    # re-saved, it is a version 2 file with the same fields
    back = modaldef.load(old.save(tmp_path / "v2.npz"))
    np.testing.assert_array_equal(back.mode_rotations, old.mode_rotations)


def test_version_2_refuses_a_missing_or_damaged_rotation_field(model, tmp_path):
    a = _arrays(model, tmp_path)
    h = _header(a)
    rot = a.pop("mode_rotations")
    with pytest.raises(ModelFileError, match=r"missing array 'mode_rotations'"):
        modaldef.load(_write(tmp_path, a, h, name="norot.npz"))
    for bad, match in ((rot[:-3], r"mode_rotations have shape"), (np.where(rot == rot.flat[5], np.nan, rot), r"NaN")):
        with pytest.raises(ModelFileError, match=match):
            modaldef.load(_write(tmp_path, a, h, name="badrot.npz", mode_rotations=bad))


def test_a_model_made_without_meta_saves_its_up_axis(model, tmp_path):
    import dataclasses

    bare = dataclasses.replace(model, meta={})
    p = bare.save(tmp_path / "bare.npz")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert modaldef.load(p).meta["up"] == "z"


@pytest.mark.parametrize("version, found, fix", [
    (0, r"format version 0, older than any modaldef wrote", r"re-run `modaldef precompute"),
    (-3, r"format version -3, older", r"re-run `modaldef precompute"),
    (3, r"format version 3, newer than this modaldef's", r"upgrade modaldef, or re-run `modaldef precompute"),
    ("1", r"format version '1', not an integer", r"re-run `modaldef precompute"),
    (1.0, r"format version 1.0, not an integer", r"re-run `modaldef precompute"),
    (None, r"format version None, not an integer", r"re-run `modaldef precompute"),
    ("missing", r"no format_version in its header", r"re-run `modaldef precompute"),
])
def test_other_versions_are_refused_naming_found_read_and_the_fix(model, tmp_path, version, found, fix):
    a = _arrays(model, tmp_path)
    h = _header(a)
    if version == "missing":
        del h["format_version"]
    else:
        h["format_version"] = version
    p = _write(tmp_path, a, h)
    with pytest.raises(ModelFileError) as info:
        modaldef.load(p)
    msg = str(info.value)
    assert str(p) in msg
    assert re.search(found, msg), msg
    assert "reads model format versions 1, 2" in msg
    assert re.search(fix, msg), msg
    # the source mesh from the provenance, so the fix can be copied
    assert f"`modaldef precompute {SOURCE}`" in msg and "provenance" in msg


def test_the_fix_without_a_provenance_names_no_source(model, tmp_path):
    a = _arrays(model, tmp_path)
    h = _header(a)
    h["format_version"] = 7
    del h["meta"]["provenance"]
    with pytest.raises(ModelFileError, match=r"version 7, newer.*reads model format versions 1, 2: upgrade modaldef, "
                                             r"or re-run `modaldef precompute` on the source mesh$"):
        modaldef.load(_write(tmp_path, a, h))


# ---- arrays edited to disagree: refused with the reason (shapes, NaN and M-orthonormality are in
# tests/fuzz/test_model_file.py; these are the checks it lacks) --------------------------------

def test_modes_that_move_a_fixed_node_are_refused(model, tmp_path):
    a = _arrays(model, tmp_path)
    W = a["modes"].copy()
    node = int(a["fixed_nodes"][2])
    W[3 * node + 1, 0] = 1e-3 * np.abs(W).max()
    with pytest.raises(ModelFileError, match=rf"the modes move fixed node {node} .*re-create it"):
        modaldef.load(_write(tmp_path, a, modes=W))


def test_render_weights_that_do_not_sum_to_one_are_refused(model, tmp_path):
    a = _arrays(model, tmp_path)
    B = a["render_bary"].copy()
    B[5] *= 1.01
    with pytest.raises(ModelFileError, match=r"render vertex 5's barycentric weights sum to 1\.01, not 1"):
        modaldef.load(_write(tmp_path, a, render_bary=B))


@pytest.mark.parametrize("up", ["w", "", 3, ["z"]])
def test_an_unknown_up_axis_is_refused(model, tmp_path, up):
    a = _arrays(model, tmp_path)
    h = _header(a)
    h["meta"]["up"] = up
    with pytest.raises(ModelFileError, match=r"the up axis .* is not one of x, y, z"):
        modaldef.load(_write(tmp_path, a, h))


def test_modes_scaled_off_orthonormal_are_refused_with_the_error(model, tmp_path):
    a = _arrays(model, tmp_path)
    with pytest.raises(ModelFileError, match=r"modes \[0, 3\] are not mass-orthonormal \(\|W\^T M W - I\| = 0\.0201"):
        modaldef.load(_write(tmp_path, a, modes=a["modes"] * 1.01))       # 1.01^2 - 1 = 0.0201
