"""Fuzz modaldef.load: a real model file, byte-mutated, and with its arrays and header edited
(wrong shapes and dtypes, NaN / inf, out-of-range indices, missing keys, broken JSON, modes that
are not M-orthonormal, negative or unsorted eigenvalues).  Every case ends with a ModelFileError
(any ModaldefError) or a model whose arrays are consistent."""
from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import modaldef
from modaldef.errors import ModelFileError

from ._util import byte_mutation, fuzz_settings, outcome, workdir

MODEL = modaldef.precompute("box:0.1,0.1,0.1:1,1,1", modes=3, min_resolution=None)
_PATH = MODEL.save(workdir() / "base-model.npz")
BYTES = _PATH.read_bytes()
with np.load(_PATH, allow_pickle=False) as _d:
    ARRAYS = {k: _d[k] for k in _d.files}
HEADER = json.loads(str(ARRAYS["header"]))


def _check_result(m):
    """A model that loads is self-consistent: the runtime can use it as is."""
    assert m.modes.shape == (3 * m.n_nodes, m.n_modes)
    assert np.all(np.isfinite(m.modes)) and np.all(np.isfinite(m.rest_positions))
    assert m.tets.min() >= 0 and m.tets.max() < m.n_nodes
    assert np.all(np.diff(m.eigenvalues) >= 0)
    m.summary()
    assert np.all(np.isfinite(m.render_basis()))
    return m


def _load(path):
    return _check_result(modaldef.load(path))


def test_base_model_loads():
    assert _load(_PATH).n_modes == 3


@fuzz_settings(400)
@given(byte_mutation(BYTES))
def test_byte_mutations(b):
    p = workdir() / "model-bytes.npz"
    p.write_bytes(b)
    outcome(_load, p)


def _edit(draw, arr: np.ndarray) -> np.ndarray:
    op = draw(st.sampled_from(["nan", "inf", "shape", "transpose", "empty", "str", "complex", "bool", "float16",
                               "int8", "negate", "huge", "scale", "shuffle", "scalar", "extra_dim", "neg_index",
                               "big_index", "uint64", "one"]))
    a = np.array(arr)
    if op in ("nan", "inf") and a.size:
        a = a.astype(np.float64)
        a.flat[draw(st.integers(0, a.size - 1))] = np.nan if op == "nan" else -np.inf
    elif op == "shape" and a.size:
        a = a.reshape(-1)[: max(0, a.size - draw(st.integers(1, 3)))]
    elif op == "transpose":
        a = a.T.copy()
    elif op == "empty":
        a = np.zeros((0,) + a.shape[1:], a.dtype)
    elif op == "str":
        a = a.astype(str)
    elif op == "complex":
        a = a.astype(complex) * 1j
    elif op == "bool":
        a = a.astype(bool)
    elif op == "float16":
        a = a.astype(np.float16)
    elif op == "int8":
        a = a.astype(np.int8)
    elif op == "negate":
        a = -a
    elif op == "huge":
        a = a * 1e300
    elif op == "scale":
        a = a * draw(st.sampled_from([0.0, 0.5, 1.001, 2.0, -1.0]))
    elif op == "shuffle" and a.size > 1:
        a = a[::-1].copy()
    elif op == "scalar":
        a = np.array(draw(st.sampled_from([0, 1.5, -1, np.nan])))
    elif op == "extra_dim":
        a = a[..., None]
    elif op == "neg_index" and a.size:
        a = a.copy()
        a.flat[0] = -1
    elif op == "big_index" and a.size:
        a = a.copy()
        a.flat[-1] = 10**6
    elif op == "uint64":
        a = a.astype(np.uint64) if a.dtype.kind in "iu" else a
    elif op == "one":
        a = np.ones_like(a)
    return a


_HEADER_EDITS = [
    lambda h: "not json {", lambda h: json.dumps([1, 2]), lambda h: json.dumps("str"), lambda h: json.dumps(None),
    lambda h: json.dumps({**h, "mass": "heavy"}), lambda h: json.dumps({**h, "mass": None}),
    lambda h: json.dumps({**h, "mass": -1.0}), lambda h: json.dumps({**h, "volume": 1e400}),
    lambda h: json.dumps({k: v for k, v in h.items() if k != "mass"}),
    lambda h: json.dumps({k: v for k, v in h.items() if k != "mass_rule"}),
    lambda h: json.dumps({**h, "mass_rule": "magic"}), lambda h: json.dumps({**h, "mass_rule": 3}),
    lambda h: json.dumps({**h, "meta": [1]}), lambda h: json.dumps({**h, "meta": "x"}),
    lambda h: json.dumps({**h, "format_version": 3}), lambda h: json.dumps({**h, "format_version": "1"}),
    lambda h: json.dumps({**h, "format": None}), lambda h: json.dumps({**h, "mass_rule": "lumped"}),
    lambda h: json.dumps({**h, "mass": float("nan")}),
]


@fuzz_settings(600)
@given(st.data())
def test_edited_arrays(data):
    arrays = dict(ARRAYS)
    names = sorted(k for k in ARRAYS if k != "header")
    for k in data.draw(st.lists(st.sampled_from(names), min_size=0, max_size=3)):
        arrays[k] = _edit(data.draw, arrays[k])
    for k in data.draw(st.lists(st.sampled_from(names + ["header"]), max_size=1)):
        del arrays[k]
    if "header" in arrays and data.draw(st.booleans()):
        h = data.draw(st.sampled_from(_HEADER_EDITS))(HEADER)
        arrays["header"] = data.draw(st.sampled_from([np.array(h), np.array([h, h]), np.array(h.encode()),
                                                      np.array(len(h))]))
    if data.draw(st.booleans()):
        arrays["extra"] = np.zeros(2)
    p = workdir() / "model-edit.npz"
    np.savez(p, **arrays)
    outcome(_load, p)


# ---- the inconsistencies that must be refused, each with its reason ---------------------------

def _write(tmp_path, **changes):
    arrays = dict(ARRAYS)
    arrays.update(changes)
    p = tmp_path / "m.npz"
    np.savez(p, **arrays)
    return p


@pytest.mark.parametrize("changes, reason", [
    (lambda a: {"modes": a["modes"][:-3]}, "modes have shape"),
    (lambda a: {"modes": a["modes"][:, :2]}, "modes have shape"),
    (lambda a: {"rest_positions": a["rest_positions"][:, :2]}, "rest_positions"),
    (lambda a: {"tet_young": a["tet_young"][:-1]}, "tet_young"),
    (lambda a: {"render_bary": a["render_bary"][:, :3]}, "render_bary"),
    (lambda a: {"modes": np.where(np.arange(a["modes"].size).reshape(a["modes"].shape) == 5, np.nan, a["modes"])},
     "NaN or infinite"),
    (lambda a: {"rest_positions": a["rest_positions"] * np.inf}, "NaN or infinite"),
    (lambda a: {"modes": a["modes"] * 1.01}, "not mass-orthonormal"),
    (lambda a: {"modes": a["modes"] + 1e-3 * a["modes"][:, ::-1]}, "not mass-orthonormal"),
    (lambda a: {"rest_positions": a["rest_positions"] * 2.0}, "not mass-orthonormal"),
    (lambda a: {"tet_density": a["tet_density"] * 3.0}, "not mass-orthonormal"),
    (lambda a: {"eigenvalues": -a["eigenvalues"]}, "negative"),
    (lambda a: {"eigenvalues": a["eigenvalues"][::-1].copy(), "modes": a["modes"][:, ::-1].copy()}, "not ascending"),
    (lambda a: {"tets": np.where(a["tets"] == 0, a["rest_positions"].shape[0], a["tets"])}, "outside"),
    (lambda a: {"render_tet": a["render_tet"] - 1}, "outside"),
    (lambda a: {"tets": a["tets"].astype(float)}, "expected integers"),
    (lambda a: {"modes": a["modes"].astype(str)}, "expected floating-point"),
    (lambda a: {"damping": np.array([-1.0, 0.0])}, "negative"),
])
def test_inconsistent_model_refused(tmp_path, changes, reason):
    with pytest.raises(ModelFileError, match=reason):
        modaldef.load(_write(tmp_path, **changes(ARRAYS)))


def test_header_not_an_object_refused(tmp_path):
    for h in ("[1, 2]", '"model"', json.dumps({**HEADER, "mass": "heavy"}), json.dumps({**HEADER, "meta": [1]})):
        with pytest.raises(ModelFileError):
            modaldef.load(_write(tmp_path, header=np.array(h)))
