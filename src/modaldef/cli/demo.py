"""`modaldef demo`: Spot the cow, anchored at her hooves on the ground, and a ball to throw at her.

Spot (Keenan Crane's public-domain cow, shipped in modaldef.gallery) is embedded in a coarse tet
lattice (paper section 4) and clamped at her hooves; the ball is a free body resting beside her.
Both are precomputed in well under a second and cached in the user cache folder; the viewer then
serves the scene like `modaldef view`: drag Spot (she follows the pointer exactly), shift-click
to pin a point, click to poke, grab the ball and let go to throw it.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
from pathlib import Path

from .view import _run_viewer, add_server_options

SPOT_HEIGHT = 0.6      # [m] her standing height
# Soft (E = 400 kPa: her first mode near 3 Hz) so that pokes, drags and the ball visibly move her.
SPOT_OPTIONS = dict(modes=30, young=4e5, poisson=0.4, density=1000.0, embed=True, lattice=10,
                    damping=(2e-3, 0.8))
SPOT_CLAMP = 0.1       # clamp the lattice nodes below this fraction of her height (her hooves: they never touch)
# The step: 1/240 s keeps a resting ball's contact solve faster than real time on two cores (at
# 1 ms the scene runs at about half real time there); the modes are exact at any step.
DEMO_DT = 1.0 / 240.0
BALL = "sphere:0.09:6"
BALL_OPTIONS = dict(modes=12, young=3e5, poisson=0.4, density=400.0, damping=(1e-3, 0.5))
SPOT_COLOR = [0.93, 0.91, 0.86]
BALL_COLOR = [0.90, 0.22, 0.15]
HINT = ("**Drag** Spot to pull her (she follows the pointer exactly); **shift-click** pins a point "
        "(click the pin to remove it); a **click** pokes. **Grab the red ball** and let go to throw "
        "it at her.")


def default_cache_dir() -> Path:
    """$XDG_CACHE_HOME/modaldef, else ~/.cache/modaldef."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "modaldef"


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("demo", help="Spot the cow, anchored on the ground, and a ball to throw at her, in the browser",
                       description="Precompute Spot the cow anchored at her hooves and a ball (cached) and serve "
                                   "them in the browser: drag Spot, shift-click to pin, click to poke, grab the "
                                   "ball and throw it at her.")
    p.add_argument("--cache", metavar="DIR", default=None,
                   help=f"folder for the cached models (default {default_cache_dir()})")
    p.add_argument("--rebuild", action="store_true", help="ignore the cached models")
    p.add_argument("--precompute-only", action="store_true", help="build (or find) the cached models and exit")
    add_server_options(p)
    return p


def cache_paths(cache_dir: Path) -> tuple[Path, Path]:
    """Cache files named after the modaldef version and the demo options (a change rebuilds them)."""
    from .. import __version__

    out = []
    for name, opts in (("spot", {**SPOT_OPTIONS, "height": SPOT_HEIGHT, "clamp": SPOT_CLAMP}),
                       ("ball", {"shape": BALL, **BALL_OPTIONS})):
        key = json.dumps({"v": __version__, "opts": opts}, sort_keys=True, default=str)
        out.append(Path(cache_dir) / f"demo-{name}-{hashlib.sha256(key.encode()).hexdigest()[:12]}.npz")
    return tuple(out)


def _cached(path: Path, rebuild: bool, what: str, make):
    from ..errors import ModelFileError
    from ..model import load

    if path.exists() and not rebuild:
        try:
            model = load(path)
            print(f"using cached {path}", file=sys.stderr)
            return model
        except ModelFileError as exc:
            print(f"cached {what} unusable ({exc}); rebuilding", file=sys.stderr)
    print(f"precomputing the demo's {what} ...", file=sys.stderr)
    return make(path)


def demo_models(cache_dir: Path | None = None, rebuild: bool = False):
    """(Spot, ball): the demo's ModalModels, from the cache when they are there and readable."""
    from ..gallery.bunny import spot_surface
    from ..pipeline import precompute

    spot_path, ball_path = cache_paths(Path(cache_dir) if cache_dir else default_cache_dir())

    def make_spot(path):
        surf = spot_surface()
        surf = type(surf)(surf.vertices * (SPOT_HEIGHT / surf.vertices[:, 2].max()), surf.faces, source=surf.source,
                          extra=surf.extra)
        return precompute(surf, output=path, progress=True,
                          fix_box=[(-10.0, -10.0, -10.0, 10.0, 10.0, SPOT_CLAMP * SPOT_HEIGHT)], **SPOT_OPTIONS)

    spot = _cached(spot_path, rebuild, "Spot the cow (embedded in a lattice, hooves clamped)", make_spot)
    ball = _cached(ball_path, rebuild, "ball", lambda path: precompute(BALL, output=path, progress=True,
                                                                        **BALL_OPTIONS))
    return spot, ball


def demo_scene(spot, ball, dt: float = DEMO_DT):
    """The demo as a Scene: Spot standing on the ground at the origin, the ball resting in front of her."""
    import numpy as np

    from ..runtime.scene import Scene

    r = 0.5 * float(np.ptp(ball.render_vertices[:, 2]))
    ball_at = [-0.55 * SPOT_HEIGHT, 0.45 * SPOT_HEIGHT, r + 1e-3]       # in front of her, to the side
    return Scene.from_models([spot, ball], dt=dt, gravity=[0, 0, -9.81],
                             ground=[{"point": [0, 0, 0], "friction": 0.6}],
                             camera={"target": [-0.15 * SPOT_HEIGHT, 0.1 * SPOT_HEIGHT, 0.45 * SPOT_HEIGHT]},
                             body=[{"name": "Spot", "color": SPOT_COLOR},
                                   {"name": "ball", "color": BALL_COLOR, "position": ball_at}])


def demo_controller(cache_dir: Path | None = None, rebuild: bool = False, dt: float | None = None):
    """The demo's ViewerController (models cached)."""
    from ..viewer.controller import ViewerController

    spot, ball = demo_models(cache_dir, rebuild)
    step = DEMO_DT if dt is None else float(dt)
    return ViewerController(lambda: demo_scene(spot, ball, step), source="demo", drag_mode="constraint")


def run(args) -> int:
    if args.precompute_only:
        demo_models(args.cache, args.rebuild)
        for p in cache_paths(Path(args.cache) if args.cache else default_cache_dir()):
            print(p)
        return 0
    from ..viewer.server import Viewer

    controller = demo_controller(args.cache, args.rebuild, args.dt)
    viewer = Viewer(controller, host=args.host, port=args.port, fps=args.frame_rate,
                    title="modaldef demo: Spot the cow", hint=HINT)
    return _run_viewer(viewer, args)
