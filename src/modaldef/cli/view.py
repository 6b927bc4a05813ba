"""`modaldef view MODEL | SCENE.toml`: poke, pull and pin a model, or run a scene live, in the browser.

One viewer for both: a model is a one-body scene.  MODEL is a model file from `modaldef
precompute`, or a mesh / built-in shape, which is precomputed on the fly with the precompute
options given here.  SCENE.toml is a scene of free and anchored bodies (docs/scenes.md): its
bodies fall, collide and can be grabbed, thrown, pinned and poked with the mouse.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import ModelFileError, OptionError
from .precompute import add_precompute_options, precompute_kwargs

MODEL_DT = 1e-3  # [s] the model viewer's step when --dt is not given


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("view", help="view a model (drag, pin, poke) or run a scene (grab, throw) in the browser",
                       description="Serve a model or a scene in the browser (viser).  MODEL is a model file, or a "
                                   "mesh or built-in shape that is precomputed first: drag the object, shift-click "
                                   "to pin, click to poke.  SCENE.toml is a free-body scene run live in real time: "
                                   "drag a body to pull it, let go to throw it, click to poke it.")
    p.add_argument("model", metavar="MODEL|SCENE.toml",
                   help="model file (.npz), mesh file, built-in shape spec, or scene file (.toml)")
    add_server_options(p)
    p.add_argument("--warp", action="store_true",
                   help="modal warping for every body from the start (bent and twisted shapes keep their "
                        "length; the panel's 'Modal warping' box switches it live)")
    add_precompute_options(p)
    return p


def add_server_options(p: argparse.ArgumentParser) -> None:
    """Options shared by `view` and `demo`."""
    g = p.add_argument_group("viewer")
    g.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default %(default)s: this machine only; 0.0.0.0 exposes it)")
    g.add_argument("--port", type=int, default=8080, help="port (default %(default)s; the next free one if busy; 0: any)")
    g.add_argument("--dt", type=float, default=None, metavar="S",
                   help=f"simulation time step [s] (default {MODEL_DT:g} for a model, the file's `dt` for a scene)")
    g.add_argument("--frame-rate", type=float, default=60.0, metavar="HZ",
                   help="vertex updates sent to the browser per second (default %(default)g)")
    g.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after this many seconds of wall time (default: run until Ctrl-C)")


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


def _is_scene_file(source: str) -> bool:
    return Path(source).suffix.lower() == ".toml"


def load_or_precompute(source: str, args):
    """The model named by `source`: a model file is loaded, anything else precomputed."""
    from ..model import load

    path = Path(source)
    if _is_scene_file(source):
        raise OptionError(f"'{source}' is a scene file, not a model (run it with `modaldef view {source}`)")
    if _is_model_file(path):
        return load(path)
    if path.suffix.lower() == ".npz" and not path.exists():
        raise ModelFileError(f"model file '{path}' does not exist (create one with `modaldef precompute`)")
    from ..pipeline import precompute

    print(f"precomputing {source} (save it with `modaldef precompute {source} -o MODEL.npz` to skip this next time) ...",
          file=sys.stderr)
    return precompute(source, progress=True, **precompute_kwargs(args))


def _ctrl_c_stops() -> None:
    """Make Ctrl-C (SIGINT) raise KeyboardInterrupt here even when this process was started with
    SIGINT ignored or blocked (both are inherited from the parent across exec: a background job of
    a non-interactive shell, some launchers, a test runner spawning us while another of its threads
    has SIGINT masked): the viewer would otherwise serve on and ignore Ctrl-C."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, [signal.SIGINT])


def _run_viewer(viewer, args) -> int:
    """Start `viewer`, print its URL, run until Ctrl-C (or --duration), stop it cleanly."""
    import time

    if args.duration is not None and not args.duration >= 0:
        raise OptionError(f"--duration must be >= 0 seconds, got {args.duration}")
    _ctrl_c_stops()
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


def serve(model, args, title: str) -> int:
    """Run the viewer on `model` (a one-body scene) until Ctrl-C (or --duration); prints the URL."""
    from ..viewer.controller import ViewerController
    from ..viewer.server import Viewer

    dt = MODEL_DT if args.dt is None else args.dt
    controller = ViewerController.from_model(model, dt=dt, name=title, warp=True if getattr(args, "warp", False) else None)
    viewer = Viewer(controller, host=args.host, port=args.port, fps=args.frame_rate, title=title)
    return _run_viewer(viewer, args)


def _precompute_options_given(args) -> list[str]:
    """The precompute options set to something other than their defaults (they do not apply to scenes)."""
    p = argparse.ArgumentParser(add_help=False)
    add_precompute_options(p)
    defaults = vars(p.parse_args([]))
    return ["--" + k.replace("_", "-") for k, v in defaults.items() if getattr(args, k, v) != v]


def serve_scene(source: str, args) -> int:
    """Run the scene file `source` live in the browser until Ctrl-C (or --duration); prints the URL."""
    from ..runtime.scenefile import read_scene
    from ..viewer.controller import ViewerController
    from ..viewer.server import Viewer

    given = _precompute_options_given(args)
    if given:
        raise OptionError(f"{', '.join(given)} {'does' if len(given) == 1 else 'do'} not apply to a scene file: "
                          f"set them per [[body]] in '{source}' (see docs/scenes.md)")
    spec = read_scene(source)                     # a bad file says what is wrong before anything else
    print(f"building scene {source} ({len(spec['body'])} bodies) ...", file=sys.stderr, flush=True)
    controller = ViewerController.from_toml(source, dt=args.dt, warp=True if getattr(args, "warp", False) else None)
    viewer = Viewer(controller, host=args.host, port=args.port, fps=args.frame_rate)
    return _run_viewer(viewer, args)


def run(args) -> int:
    if _is_scene_file(args.model):
        return serve_scene(args.model, args)
    model = load_or_precompute(args.model, args)
    return serve(model, args, title=Path(args.model).name)
