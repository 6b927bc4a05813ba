"""`modaldef view MODEL`: poke, pull and pin a model in the browser.

MODEL is a model file from `modaldef precompute`, or a mesh / built-in shape, which is
precomputed on the fly with the precompute options given here.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import ModelFileError, OptionError
from .precompute import add_precompute_options, precompute_kwargs


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("view", help="view a model in the browser: drag, pin and poke it in real time",
                       description="Serve a model in the browser (viser): drag the object, shift-click to pin, "
                                   "click to poke.  MODEL is a model file, or a mesh or built-in shape that "
                                   "is precomputed first.")
    p.add_argument("model", metavar="MODEL", help="model file (.npz), mesh file or built-in shape spec")
    add_server_options(p)
    add_precompute_options(p)
    return p


def add_server_options(p: argparse.ArgumentParser) -> None:
    """Options shared by `view` and `demo`."""
    g = p.add_argument_group("viewer")
    g.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default %(default)s: this machine only; 0.0.0.0 exposes it)")
    g.add_argument("--port", type=int, default=8080, help="port (default %(default)s; the next free one if busy; 0: any)")
    g.add_argument("--dt", type=float, default=1e-3, metavar="S", help="simulation time step [s] (default %(default)g)")
    g.add_argument("--frame-rate", type=float, default=60.0, metavar="HZ",
                   help="vertex updates sent to the browser per second (default %(default)g)")
    g.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after this many seconds (default: run until Ctrl-C)")


def _is_model_file(path: Path) -> bool:
    """True for an .npz written by `modaldef precompute` (an .npz tet mesh has no header)."""
    if path.suffix.lower() != ".npz" or not path.is_file():
        return False
    import zipfile

    try:
        with zipfile.ZipFile(path) as z:
            return "header.npy" in z.namelist()
    except zipfile.BadZipFile:
        return True  # let load() say what is wrong with it


def load_or_precompute(source: str, args):
    """The model named by `source`: a model file is loaded, anything else precomputed."""
    from ..model import load

    path = Path(source)
    if path.suffix.lower() == ".toml":
        raise OptionError(f"'{source}' looks like a scene file; scenes are not supported by `modaldef view` yet "
                          "(give a model file, a mesh or a built-in shape)")
    if _is_model_file(path):
        return load(path)
    if path.suffix.lower() == ".npz" and not path.exists():
        raise ModelFileError(f"model file '{path}' does not exist (create one with `modaldef precompute`)")
    from ..pipeline import precompute

    print(f"precomputing {source} (save it with `modaldef precompute {source} -o MODEL.npz` to skip this next time) ...",
          file=sys.stderr)
    return precompute(source, progress=True, **precompute_kwargs(args))


def serve(model, args, title: str) -> int:
    """Run the viewer on `model` until Ctrl-C (or --duration); prints the URL."""
    import time

    from ..viewer.server import Viewer

    viewer = Viewer(model, host=args.host, port=args.port, dt=args.dt, fps=args.frame_rate, title=title)
    viewer.start()
    try:
        print(f"modaldef viewer: open {viewer.url} in a browser (Ctrl-C stops)", flush=True)
        if args.duration is None:
            viewer.serve_forever()
        else:
            deadline = time.monotonic() + max(0.0, args.duration)
            while time.monotonic() < deadline:
                time.sleep(min(0.25, max(0.0, deadline - time.monotonic())))
    except KeyboardInterrupt:
        pass
    finally:
        viewer.stop()
    print("modaldef viewer: stopped", flush=True)
    return 0


def run(args) -> int:
    model = load_or_precompute(args.model, args)
    return serve(model, args, title=Path(args.model).name)
