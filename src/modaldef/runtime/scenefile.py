"""Scene files (TOML): read, check every key, and say which key on which line is wrong.

See docs/scenes.md for the format.  Everything is checked here, at the boundary; the runtime trusts
what comes out (plain dicts with defaults filled in).
"""
from __future__ import annotations

import math
import re
from pathlib import Path

from ..errors import OptionError
from ..fileio import read_text

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

TOP = {
    "dt": 0.001, "duration": 2.0, "fps": 60.0, "gravity": [0.0, 0.0, -9.81], "contact": "constraint",
    "friction_model": "clamped", "margin": None, "penetration_tolerance": None, "cluster_radius": None,
    "penalty_stiffness": None, "penalty_damping": None, "inertial_loads": False, "max_substeps": 64,
    "solver": "daqp", "title": "", "blas_threads": 1,
}
TABLES = {"ground", "body", "joint", "pin", "drag", "camera", "video", "sound"}
GROUND = {"point": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0], "friction": 0.5}
BODY = {
    "shape": None, "model": None, "mesh": None, "name": None,
    "young": 1e6, "poisson": 0.4, "density": 1000.0, "modes": 20, "damping": None, "mass": "consistent",
    "embed": False, "lattice": None, "max_tets": None, "tet_size": None,
    "position": [0.0, 0.0, 0.0], "orientation": [1.0, 0.0, 0.0, 0.0], "velocity": [0.0, 0.0, 0.0],
    "angular_velocity": [0.0, 0.0, 0.0], "friction": 0.5, "color": None, "fix_box": None, "material": None,
    "warp": False, "hold_frame": False,
}
JOINT = {"bodies": None, "point": None}
PIN = {"body": None, "point": None, "release": None}
DRAG = {"body": None, "point": None, "path": None, "release": None}
CAMERA = {"position": None, "target": None, "fov": 40.0, "up": None}
VIDEO = {"width": 960, "height": 540, "shadows": True}
SOUND = {"enable": False, "rate": 44100, "listener": None, "gain": 1.0}
CONTACT_MODES = ("constraint", "penalty")
FRICTION_MODELS = ("clamped", "coulomb")


class _Where:
    """Finds the line of a key in the raw text (tomllib does not report positions)."""

    def __init__(self, text: str, path: str):
        self.lines = text.splitlines()
        self.path = path

    def __call__(self, table: str | None, index: int | None, key: str | None) -> str:
        start, end = 0, len(self.lines)
        if table is not None:
            pat = re.compile(r"^\s*\[\[\s*" + re.escape(table) + r"\s*\]\]") if index is not None else \
                re.compile(r"^\s*\[\s*" + re.escape(table) + r"\s*\]")
            hits = [i for i, ln in enumerate(self.lines) if pat.match(ln)]
            if index is not None and index < len(hits):
                start = hits[index]
            elif index is None and hits:
                start = hits[0]
            nxt = [i for i, ln in enumerate(self.lines) if i > start and re.match(r"^\s*\[", ln)]
            end = nxt[0] if nxt else len(self.lines)
        else:
            nxt = [i for i, ln in enumerate(self.lines) if re.match(r"^\s*\[", ln)]
            end = nxt[0] if nxt else len(self.lines)
        line = start
        if key is not None:
            pat = re.compile(r"^\s*" + re.escape(key) + r"\s*=")
            for i in range(start, end):
                if pat.match(self.lines[i]):
                    line = i
                    break
        if key is not None and not str(key).isprintable():
            key = repr(str(key))[1:-1]        # a key with a newline or a control character: escaped, one line
        name = key if table is None else (f"{table}[{index}]" if index is not None else table) + \
            (f".{key}" if key else "")
        return f"{self.path}:{line + 1}: '{name}'"


def read_scene(path) -> dict:
    """Parse and check a scene file; returns the checked scene dict (paths made absolute)."""
    path = Path(path)
    if not path.is_file():
        raise OptionError(f"scene file '{path}' does not exist")
    text = read_text(path, f"scene file '{path}'", "save it as UTF-8 (see docs/scenes.md for the format)")
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise OptionError(f"{path}: not valid TOML: {exc}") from None
    return check_scene(raw, base_dir=path.parent, where=_Where(text, str(path)))


def _vec(v, n, where, positive_norm=False):
    if not (isinstance(v, (list, tuple)) and len(v) == n and all(isinstance(x, (int, float)) and
                                                                 not isinstance(x, bool) for x in v)):
        raise OptionError(f"{where} must be a list of {n} numbers, got {v!r}")
    out = [float(x) for x in v]
    if not all(math.isfinite(x) for x in out):
        raise OptionError(f"{where} must be finite, got {v!r}")
    if positive_norm and math.sqrt(sum(x * x for x in out)) == 0:
        raise OptionError(f"{where} must not be zero")
    return out


def _num(v, where, lo=None, lo_open=False, allow_none=False, integer=False):
    if v is None and allow_none:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise OptionError(f"{where} must be a number, got {v!r}")
    if integer and not float(v).is_integer():
        raise OptionError(f"{where} must be an integer, got {v!r}")
    v = int(v) if integer else float(v)
    if not math.isfinite(v):
        raise OptionError(f"{where} must be finite, got {v!r}")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise OptionError(f"{where} must be {'>' if lo_open else '>='} {lo}, got {v!r}")
    return v


def _known(d: dict, allowed: dict, where, table, index):
    for k in d:
        if k not in allowed:
            raise OptionError(f"{where(table, index, str(k))} is not a known key (known: {', '.join(allowed)})")


def _tables(raw: dict, name: str, where, many: bool = True) -> list:
    """raw[name] as a list of tables ([[name]] or one [name]); anything else is refused."""
    items = raw.get(name, [] if many else {})
    if isinstance(items, dict):
        items = [items] if many else items
    elif not many:
        raise OptionError(f"{where(None, None, name)} must be a table [{name}] of keys, got {items!r}")
    if many and not (isinstance(items, list) and all(isinstance(x, dict) for x in items)):
        raise OptionError(f"{where(None, None, name)} must be tables [[{name}]] (key = value lines under each), "
                          f"got {items!r}")
    return items


def check_scene(raw: dict, base_dir=".", where=None) -> dict:
    """Check a parsed scene dict; fill defaults; resolve model/mesh paths against base_dir."""
    base_dir = Path(base_dir)
    where = where or _Where("", "<scene>")
    if not isinstance(raw, dict):
        raise OptionError(f"a scene must be a table of keys (a dict), got {type(raw).__name__}")
    for k, v in raw.items():
        if k not in TOP and k not in TABLES:
            raise OptionError(f"{where(None, None, k)} is not a known key (known: "
                              f"{', '.join(list(TOP) + sorted(TABLES))})")
    s = {k: raw.get(k, v) for k, v in TOP.items()}
    W = lambda k: where(None, None, k)  # noqa: E731
    s["dt"] = _num(s["dt"], W("dt"), 0, lo_open=True)
    s["duration"] = _num(s["duration"], W("duration"), 0)
    s["fps"] = _num(s["fps"], W("fps"), 0, lo_open=True)
    s["gravity"] = _vec(s["gravity"], 3, W("gravity"))
    if s["contact"] not in CONTACT_MODES:
        raise OptionError(f"{W('contact')} must be one of {', '.join(CONTACT_MODES)}, got {s['contact']!r}")
    if s["friction_model"] not in FRICTION_MODELS:
        raise OptionError(f"{W('friction_model')} must be one of {', '.join(FRICTION_MODELS)}, "
                          f"got {s['friction_model']!r}")
    for k in ("margin", "penetration_tolerance", "cluster_radius", "penalty_damping"):
        s[k] = _num(s[k], W(k), 0, allow_none=True)
    s["penalty_stiffness"] = _num(s["penalty_stiffness"], W("penalty_stiffness"), 0, lo_open=True,
                                  allow_none=True)
    s["max_substeps"] = int(_num(s["max_substeps"], W("max_substeps"), 1, integer=True))
    s["blas_threads"] = int(_num(s["blas_threads"], W("blas_threads"), 0, integer=True))
    if not isinstance(s["inertial_loads"], bool):
        raise OptionError(f"{W('inertial_loads')} must be true or false")
    if s["solver"] not in ("daqp",):
        raise OptionError(f"{W('solver')} must be 'daqp', got {s['solver']!r}")

    grounds = _tables(raw, "ground", where)
    s["ground"] = []
    for i, g in enumerate(grounds):
        _known(g, GROUND, where, "ground", i)
        gg = {k: g.get(k, v) for k, v in GROUND.items()}
        gg["point"] = _vec(gg["point"], 3, where("ground", i, "point"))
        gg["normal"] = _vec(gg["normal"], 3, where("ground", i, "normal"), positive_norm=True)
        gg["friction"] = _num(gg["friction"], where("ground", i, "friction"), 0)
        s["ground"].append(gg)

    bodies = _tables(raw, "body", where)
    if not bodies:
        raise OptionError(f"{where(None, None, None).split(':')[0]}: the scene has no [[body]]")
    s["body"] = []
    for i, b in enumerate(bodies):
        Wb = lambda k: where("body", i, k)  # noqa: E731
        _known(b, BODY, where, "body", i)
        bb = {k: b.get(k, v) for k, v in BODY.items()}
        if bb["material"] is not None:
            # a preset (modaldef.sound.MATERIALS) fills the elastic constants and the damping the
            # body does not set itself
            from ..sound import material_preset

            if not isinstance(bb["material"], str):
                raise OptionError(f"{Wb('material')} must be a preset name, got {bb['material']!r}")
            try:
                preset = material_preset(bb["material"])
            except OptionError as exc:
                raise OptionError(f"{Wb('material')}: {exc}") from None
            for k, v in preset.items():
                if k not in b:
                    bb[k] = list(v) if k == "damping" else v
        given = [k for k in ("shape", "model", "mesh") if bb[k] is not None]
        if len(given) != 1:
            raise OptionError(f"{where('body', i, None)} needs exactly one of shape, model, mesh "
                              f"(got {', '.join(given) or 'none'})")
        from ..model import ModalModel

        for k in ("model", "mesh"):
            if k == "model" and isinstance(bb[k], ModalModel):
                continue                              # an in-memory model (Scene.from_dict / from_models)
            if bb[k] is not None and not isinstance(bb[k], (str, Path)):
                raise OptionError(f"{Wb(k)} must be a file path{' or a ModalModel' if k == 'model' else ''}, "
                                  f"got {type(bb[k]).__name__}")
            if bb[k] is not None:
                p = Path(bb[k])
                p = p if p.is_absolute() else base_dir / p
                if not p.is_file():
                    raise OptionError(f"{Wb(k)}: file '{bb[k]}' does not exist (looked in '{p}')")
                bb[k] = str(p)
        if bb["shape"] is not None and not isinstance(bb["shape"], str):
            raise OptionError(f"{Wb('shape')} must be a string like 'box:0.2,0.2,0.2:2,2,2'")
        bb["young"] = _num(bb["young"], Wb("young"), 0, lo_open=True)
        bb["poisson"] = _num(bb["poisson"], Wb("poisson"), -1, lo_open=True)
        if not bb["poisson"] < 0.5:
            raise OptionError(f"{Wb('poisson')} must be < 0.5, got {bb['poisson']}")
        bb["density"] = _num(bb["density"], Wb("density"), 0, lo_open=True)
        bb["modes"] = int(_num(bb["modes"], Wb("modes"), 0, integer=True))
        if bb["damping"] is not None:
            bb["damping"] = _vec(bb["damping"], 2, Wb("damping"))
            if min(bb["damping"]) < 0:
                raise OptionError(f"{Wb('damping')} must be >= 0, got {bb['damping']}")
        if not isinstance(bb["embed"], bool):
            raise OptionError(f"{Wb('embed')} must be true or false")
        if not isinstance(bb["warp"], bool):
            raise OptionError(f"{Wb('warp')} must be true or false (modal warping of this body), got {bb['warp']!r}")
        if not isinstance(bb["hold_frame"], bool):
            raise OptionError(f"{Wb('hold_frame')} must be true or false (a free model's frame held where it is "
                              f"placed), got {bb['hold_frame']!r}")
        for k in ("lattice", "max_tets"):
            if bb[k] is not None:
                bb[k] = int(_num(bb[k], Wb(k), 1, integer=True))
        bb["tet_size"] = _num(bb["tet_size"], Wb("tet_size"), 0, lo_open=True, allow_none=True)
        bb["position"] = _vec(bb["position"], 3, Wb("position"))
        bb["orientation"] = _vec(bb["orientation"], 4, Wb("orientation"), positive_norm=True)
        bb["velocity"] = _vec(bb["velocity"], 3, Wb("velocity"))
        bb["angular_velocity"] = _vec(bb["angular_velocity"], 3, Wb("angular_velocity"))
        bb["friction"] = _num(bb["friction"], Wb("friction"), 0)
        if bb["color"] is not None:
            bb["color"] = _vec(bb["color"], 3, Wb("color"))
        if bb["fix_box"] is not None:
            fb = bb["fix_box"]
            if isinstance(fb, list) and fb and not isinstance(fb[0], list):
                fb = [fb]
            if not (isinstance(fb, list) and fb):
                raise OptionError(f"{Wb('fix_box')} must be a list of boxes [x0, y0, z0, x1, y1, z1] "
                                  "(mesh coordinates), got {bb['fix_box']!r}")
            boxes = [_vec(x, 6, Wb("fix_box")) for x in fb]
            for x in boxes:
                if not all(x[c] <= x[c + 3] for c in range(3)):
                    raise OptionError(f"{Wb('fix_box')}: box {x} has a lower corner above its upper one")
            if bb["model"] is not None:
                raise OptionError(f"{Wb('fix_box')} applies to 'shape' and 'mesh' bodies (they are precomputed "
                                  "with it); a 'model' is anchored when it was precomputed with fixed nodes")
            bb["fix_box"] = boxes
        bb["name"] = str(bb["name"]) if bb["name"] is not None else f"body{i}"
        bb["_where"] = where("body", i, None)
        s["body"].append(bb)

    joints = _tables(raw, "joint", where)
    s["joint"] = []
    for i, j in enumerate(joints):
        _known(j, JOINT, where, "joint", i)
        ids = j.get("bodies")
        if not (isinstance(ids, list) and len(ids) in (1, 2) and all(isinstance(x, int) and not isinstance(x, bool)
                                                                       for x in ids)):
            raise OptionError(f"{where('joint', i, 'bodies')} must be [a, b] or [a] (body indices), got {ids!r}")
        for x in ids:
            if not 0 <= x < len(s["body"]):
                raise OptionError(f"{where('joint', i, 'bodies')}: body {x} does not exist "
                                  f"(the scene has {len(s['body'])} bodies, numbered from 0)")
        if len(ids) == 2 and ids[0] == ids[1]:
            raise OptionError(f"{where('joint', i, 'bodies')}: a joint needs two different bodies")
        if j.get("point") is None:
            raise OptionError(f"{where('joint', i, None)} needs a 'point' (world position at the start)")
        s["joint"].append({"bodies": list(ids), "point": _vec(j["point"], 3, where("joint", i, "point")),
                           "_where": where("joint", i, None)})

    for table, keys in (("pin", PIN), ("drag", DRAG)):
        items = _tables(raw, table, where)
        s[table] = []
        for i, c in enumerate(items):
            _known(c, keys, where, table, i)
            Wc = lambda k: where(table, i, k)  # noqa: E731
            b = c.get("body")
            if isinstance(b, bool) or not isinstance(b, int) or not 0 <= b < len(s["body"]):
                raise OptionError(f"{Wc('body')} must be a body index from 0 to {len(s['body']) - 1}, got {b!r}")
            if c.get("point") is None:
                raise OptionError(f"{where(table, i, None)} needs a 'point' (a world point at t = 0; the "
                                  "body's nearest surface point is used)")
            out = {"body": b, "point": _vec(c["point"], 3, Wc("point")),
                   "release": _num(c.get("release"), Wc("release"), 0, allow_none=True),
                   "_where": where(table, i, None)}
            if table == "drag":
                path = c.get("path")
                if not (isinstance(path, list) and path):
                    raise OptionError(f"{Wc('path')} must be a list of [t, x, y, z] keyframes")
                rows = [_vec(k, 4, Wc("path")) for k in path]
                ts = [r[0] for r in rows]
                if any(b_ <= a_ for a_, b_ in zip(ts, ts[1:])):
                    raise OptionError(f"{Wc('path')}: keyframe times must increase, got {ts}")
                out["path"] = rows
            s[table].append(out)

    cam = _tables(raw, "camera", where, many=False)
    _known(cam, CAMERA, where, "camera", None)
    s["camera"] = {k: cam.get(k, v) for k, v in CAMERA.items()}
    for k in ("position", "target", "up"):
        if s["camera"][k] is not None:
            s["camera"][k] = _vec(s["camera"][k], 3, where("camera", None, k))
    s["camera"]["fov"] = _num(s["camera"]["fov"], where("camera", None, "fov"), 1)
    vid = _tables(raw, "video", where, many=False)
    _known(vid, VIDEO, where, "video", None)
    s["video"] = {k: vid.get(k, v) for k, v in VIDEO.items()}
    for k in ("width", "height"):
        s["video"][k] = int(_num(s["video"][k], where("video", None, k), 16, integer=True))
    snd = _tables(raw, "sound", where, many=False)
    _known(snd, SOUND, where, "sound", None)
    s["sound"] = {k: snd.get(k, v) for k, v in SOUND.items()}
    if not isinstance(s["sound"]["enable"], bool):
        raise OptionError(f"{where('sound', None, 'enable')} must be true or false, got {s['sound']['enable']!r}")
    s["sound"]["rate"] = int(_num(s["sound"]["rate"], where("sound", None, "rate"), 8000, integer=True))
    if s["sound"]["rate"] > 192000:
        raise OptionError(f"{where('sound', None, 'rate')} must be at most 192000 Hz, got {s['sound']['rate']}")
    if s["sound"]["listener"] is not None:
        s["sound"]["listener"] = _vec(s["sound"]["listener"], 3, where("sound", None, "listener"))
    s["sound"]["gain"] = _num(s["sound"]["gain"], where("sound", None, "gain"), 0)
    s["_where"] = where
    return s
