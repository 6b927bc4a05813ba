"""Fuzz the scene TOML reader (read_scene / check_scene), the materials TOML reader (read + apply,
as precompute does) and the --fix-nodes id-file reader: valid files byte-mutated, valid dicts with
absurd values and types swapped in, and files generated from scratch.  Every case ends with an
OptionError / MeshError (any ModaldefError) or a checked result."""
from __future__ import annotations

import datetime
import json
import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

import modaldef
from modaldef.fem.fixed import read_node_ids
from modaldef.fem.materials import read_materials_toml, tet_materials
from modaldef.runtime.scenefile import check_scene, read_scene

from ._util import byte_mutation, fuzz_settings, outcome, workdir

# ---- a tiny TOML writer (inline tables and arrays: enough for any generated value) --------------


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (datetime.datetime, datetime.date, datetime.time)):
        return v.isoformat()
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def toml_text(d: dict) -> str:
    """Top-level scalars first, then [table] / [[array of tables]] blocks (as people write them)."""
    out, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append(f"[{json.dumps(k)}]\n" + "".join(f"{json.dumps(str(a))} = {toml_value(b)}\n"
                                                           for a, b in v.items()))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                tables.append(f"[[{json.dumps(k)}]]\n" + "".join(f"{json.dumps(str(a))} = {toml_value(b)}\n"
                                                                 for a, b in x.items()))
        else:
            out.append(f"{json.dumps(k)} = {toml_value(v)}\n")
    return "".join(out) + "\n".join(tables)


SCALARS = st.one_of(
    st.integers(-2**63, 2**63 - 1), st.sampled_from([0, 1, -1, 2, 10**18, 2**63 - 1]),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, -0.0, 1e308, -1e308, 5e-324, 0.5, 0.4999999]),
    st.booleans(), st.text(max_size=12), st.sampled_from(["", "box", "box:0.1,0.1,0.1:1,1,1", "sphere:abc",
                                                          "constraint", "nope.npz", "../../etc", "\x00"]),
    st.datetimes(min_value=datetime.datetime(1, 1, 1), max_value=datetime.datetime(9999, 1, 1)),
    st.dates(), st.times())
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=5),
                                                        st.dictionaries(st.text(max_size=6), inner, max_size=3)),
                      max_leaves=12)


@st.composite
def mutated_dict(draw, base: dict):
    """base with 1-4 edits: a value replaced (absurd value or type), a key deleted, a key added."""
    d = json.loads(json.dumps(base))  # deep copy

    def containers(x, acc):
        if isinstance(x, dict):
            acc.append(x)
            for v in x.values():
                containers(v, acc)
        elif isinstance(x, list):
            acc.append(x)
            for v in x:
                containers(v, acc)
        return acc

    for _ in range(draw(st.integers(1, 4))):
        c = draw(st.sampled_from(containers(d, [])))
        op = draw(st.sampled_from(["replace", "replace", "replace", "delete", "add"]))
        keys = list(c) if isinstance(c, dict) else list(range(len(c)))
        if op == "add" or not keys:
            if isinstance(c, dict):
                c[draw(st.sampled_from(list(c) + ["x", "body", "ground", "region", "default", "tag"]))] = draw(VALUES)
            else:
                c.append(draw(VALUES))
        elif op == "delete":
            del c[draw(st.sampled_from(keys))]
        else:
            c[draw(st.sampled_from(keys))] = draw(VALUES)
    return d


# ---- scenes ---------------------------------------------------------------------------------

SCENE_DIR = workdir() / "scene"
SCENE_DIR.mkdir(exist_ok=True)
modaldef.precompute("box:0.1,0.1,0.1:1,1,1", modes=3, min_resolution=None).save(SCENE_DIR / "m.npz")
SCENE = {
    "dt": 0.001, "duration": 0.5, "fps": 30.0, "gravity": [0.0, 0.0, -9.81], "contact": "constraint",
    "ground": [{"point": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0], "friction": 0.5}],
    "body": [{"shape": "box:0.1,0.1,0.1:1,1,1", "position": [0.0, 0.0, 0.2], "modes": 3, "young": 1e6,
              "damping": [0.0, 0.1], "fix_box": [-1.0, -1.0, -1.0, 1.0, 1.0, 0.0]},
             {"model": "m.npz", "position": [0.3, 0.0, 0.2], "orientation": [1.0, 0.0, 0.0, 0.0], "color": [1, 0, 0]}],
    "joint": [{"bodies": [0, 1], "point": [0.15, 0.0, 0.2]}],
    "pin": [{"body": 0, "point": [0.0, 0.0, 0.2], "release": 0.2}],
    "drag": [{"body": 1, "point": [0.3, 0.0, 0.2], "path": [[0.0, 0.3, 0.0, 0.2], [0.5, 0.4, 0.0, 0.3]]}],
    "camera": {"position": [1.0, 1.0, 1.0], "target": [0.0, 0.0, 0.0], "fov": 40.0},
    "video": {"width": 320, "height": 240, "shadows": False},
}
SCENE_TEXT = toml_text(SCENE).encode()


def _scene_ok(s):
    assert isinstance(s, dict) and s["body"]
    for b in s["body"]:
        assert all(math.isfinite(x) for x in b["position"] + b["velocity"])
        assert b["modes"] >= 0 and b["young"] > 0 and 0 < b["density"]
    return s


def test_base_scene_reads():
    p = SCENE_DIR / "s.toml"
    p.write_bytes(SCENE_TEXT)
    assert len(_scene_ok(read_scene(p))["body"]) == 2


@fuzz_settings(500)
@given(byte_mutation(SCENE_TEXT, text=True))
def test_scene_bytes(b):
    p = SCENE_DIR / "bytes.toml"
    p.write_bytes(b)
    outcome(lambda: _scene_ok(read_scene(p)))


@fuzz_settings(800)
@given(mutated_dict(SCENE))
def test_scene_values(d):
    p = SCENE_DIR / "values.toml"
    p.write_text(toml_text(d), encoding="utf-8")
    outcome(lambda: _scene_ok(read_scene(p)))
    outcome(lambda: _scene_ok(check_scene(d, base_dir=SCENE_DIR)))  # the same dict without TOML (from_dict)


@fuzz_settings(200)
@given(st.dictionaries(st.sampled_from(list(SCENE) + ["title", "solver", "margin", "max_substeps"]), VALUES,
                       max_size=6))
def test_scene_from_scratch(d):
    outcome(lambda: _scene_ok(check_scene(d, base_dir=SCENE_DIR)))


# ---- materials ------------------------------------------------------------------------------

_NODES = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], dtype=float)
_TETS = np.array([[0, 1, 2, 3], [1, 2, 3, 4]])
_REGIONS = np.array([1, 2])
MATERIALS = {"default": {"young": 1e6, "poisson": 0.45, "density": 1000.0},
             "region": [{"tag": 2, "young": 5e7}, {"box": [0.0, 0.0, 0.0, 0.3, 0.3, 0.3], "young": 2e6,
                                                   "density": 1200.0, "name": "core"}]}
MAT_DIR = workdir() / "materials"
MAT_DIR.mkdir(exist_ok=True)


def _apply_materials(path):
    spec = read_materials_toml(path)
    m = tet_materials(_NODES, _TETS, young=1e6, poisson=0.4, density=1000.0, regions=_REGIONS, spec=spec)
    for a in (m.young, m.poisson, m.density):
        assert a.shape == (2,) and np.all(np.isfinite(a))
    assert np.all(m.young > 0) and np.all((m.poisson >= 0) & (m.poisson < 0.5)) and np.all(m.density > 0)
    return m


def test_base_materials():
    p = MAT_DIR / "base.toml"
    p.write_text(toml_text(MATERIALS))
    assert _apply_materials(p).young[1] == 5e7


@fuzz_settings(300)
@given(byte_mutation(toml_text(MATERIALS).encode(), text=True))
def test_materials_bytes(b):
    p = MAT_DIR / "bytes.toml"
    p.write_bytes(b)
    outcome(_apply_materials, p)


@fuzz_settings(500)
@given(mutated_dict(MATERIALS))
def test_materials_values(d):
    p = MAT_DIR / "values.toml"
    p.write_text(toml_text(d), encoding="utf-8")
    outcome(_apply_materials, p)


# ---- --fix-nodes files ----------------------------------------------------------------------

_ID_TOKEN = st.one_of(st.integers(-5, 10), st.integers(-2**70, 2**70), st.sampled_from(
    ["1.5", "nan", "inf", "1e3", "0x1", "#", ",", "\n", "# 1 2", "", "abc", "٣", "1_000", "+2", "-0"]))


@fuzz_settings(400)
@given(st.one_of(st.lists(_ID_TOKEN, max_size=20).map(lambda ts: " ".join(map(str, ts)).encode()),
                 byte_mutation(b"# fixed nodes\n0 1, 2\n3\n", text=True)))
def test_fix_nodes_file(b):
    p = workdir() / "fix.txt"
    p.write_bytes(b)
    ids = outcome(read_node_ids, p, 5)
    if ids is not None:
        assert ids.dtype == np.int64 and ids.size and ids.min() >= 0 and ids.max() < 5
