"""`modaldef gallery [NAME -o DIR [--quick] | NAME --view]`: the paper's examples, reproduced.

With no NAME it lists the examples.  NAME -o DIR runs one and writes DIR/NAME.png (a still),
DIR/NAME.mp4 (the run) and DIR/NAME.json (mesh sizes, modes, precompute seconds, steps per
second and the example's own physics numbers), printing the figures; --quick is a reduced run
(coarser meshes, shorter, smaller pictures) for tests.  NAME --view opens it live in the browser.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from ..errors import OptionError
from .view import add_server_options


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("gallery", help="the paper's examples: list them, run one to pictures, or view one live",
                       description=__doc__.split("\n\n", 1)[1])
    p.add_argument("name", nargs="?", metavar="NAME", help="example name (omit to list them)")
    p.add_argument("-o", "--output", metavar="DIR", help="folder for NAME.png, NAME.mp4 and NAME.json")
    p.add_argument("--quick", action="store_true",
                   help="reduced meshes, duration and picture size (for tests; with --view: the reduced meshes)")
    p.add_argument("--view", action="store_true", help="open the example live in the browser viewer")
    add_server_options(p)
    return p


def run(args) -> int:
    from ..gallery import NAMES, example, run_example

    if args.name is None:
        if args.output or args.view:
            raise OptionError(f"name an example to run or view: {', '.join(NAMES)}")
        for name in NAMES:
            mod = example(name)
            fig = f"figure {mod.FIGURE}" if mod.FIGURE != "video" else "video"
            print(f"{name:8s} ({fig}): {mod.TITLE}")
        return 0
    mod = example(args.name)                                   # an unknown name lists the known ones
    if args.view:
        if args.output:
            raise OptionError("--view and -o do not go together: view the example, or write its files")
        return _view(args.name, mod, args)
    if not args.output:
        raise OptionError(f"give -o DIR (where {args.name}.png, .mp4 and .json go) or --view")
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise OptionError(f"-o '{out}' is a file; give a folder")
    info = run_example(args.name, out, quick=args.quick)
    print(format_info(info))
    print(f"wrote {out / (args.name + '.png')}, {out / (args.name + '.mp4')}, {out / (args.name + '.json')}")
    return 0


def format_info(info: dict) -> str:
    """Two lines: the mesh sizes and timings, then the physics numbers."""
    head = (f"{info['name']}: {info['nodes']} nodes, {info['tets']} tets, {info['render_vertices']} render vertices, "
            f"{info['modes']} modes; precompute {info['precompute_s']:.2f} s; {info['steps_per_second']:,.0f} steps/s")
    phys = ", ".join(f"{k} = {_fmt(v)}" for k, v in info["physics"].items())
    return head + "\n  " + phys


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {_fmt(x)}" for k, x in v.items()) + "}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def _view(name: str, mod, args) -> int:
    """Write the example's scene (models as .npz, a scene TOML) to a temporary folder and serve
    it with the scene viewer, as `modaldef view SCENE.toml` does."""
    from .view import serve_scene

    print(f"building the {name} example ...", file=sys.stderr, flush=True)
    scene = mod.view_scene(args.quick)
    with tempfile.TemporaryDirectory(prefix=f"modaldef-{name}-") as tmp:
        path = write_scene_toml(scene, Path(tmp), name)
        return serve_scene(str(path), args)


def write_scene_toml(scene: dict, folder: Path, name: str) -> Path:
    """Save `scene` (the scene-file layout; bodies' `model` may be ModalModels) as folder/NAME.toml,
    each in-memory model as folder/NAME_bodyB.npz."""
    bodies = []
    for b, body in enumerate(scene["body"]):
        body = dict(body)
        model = body.get("model")
        if model is not None and not isinstance(model, (str, Path)):
            file = f"{name}_body{b}.npz"
            model.save(folder / file)
            body["model"] = file
        bodies.append(body)
    text = to_toml({**scene, "body": bodies})
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path


def to_toml(data: dict) -> str:
    """The little TOML a scene needs: scalars and arrays at the top, then arrays of tables."""
    top, tables = [], []
    for key, value in data.items():
        if isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            for entry in value:
                tables.append(f"\n[[{key}]]")
                tables.extend(f"{k} = {_value(v)}" for k, v in entry.items())
        elif isinstance(value, dict):
            tables.append(f"\n[{key}]")
            tables.extend(f"{k} = {_value(v)}" for k, v in value.items())
        else:
            top.append(f"{key} = {_value(value)}")
    return "\n".join(top + tables) + "\n"


def _value(v) -> str:
    import json

    import numpy as np

    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, str):
        return json.dumps(v)                   # a JSON string is a valid TOML basic string
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise OptionError(f"cannot write {type(v).__name__} to a scene file")
