"""`modaldef demo`: a soft creature, anchored at its feet, to poke, pull and pin in the browser.

The built-in blob (10k-vertex surface) is embedded in a coarse tet lattice (paper section 4)
and precomputed in well under a second, then cached in the user cache folder; the viewer then
serves it like `modaldef view`.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
from pathlib import Path

from .view import add_server_options, serve

DEMO_SHAPE = "blob:0.6:5"
# Soft (E = 200 kPa, first mode ~5 Hz) so that pokes and spring drags visibly bend it; the feet
# (the lattice nodes below z = -0.14 m) are clamped to the ground.
DEMO_OPTIONS = dict(fix_box=[(-1.0, -1.0, -1.0, 1.0, 1.0, -0.14)], modes=30, young=2e5, poisson=0.4,
                    density=1000.0, embed=True, lattice=10, damping=(2e-4, 0.6))


def default_cache_dir() -> Path:
    """$XDG_CACHE_HOME/modaldef, else ~/.cache/modaldef."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "modaldef"


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("demo", help="precompute a built-in soft creature (cached) and view it in the browser",
                       description="Precompute a built-in soft creature anchored at its feet (cached) and serve "
                                   "it in the browser: drag it, shift-click to pin, click to poke.")
    p.add_argument("--cache", metavar="DIR", default=None,
                   help=f"folder for the cached model (default {default_cache_dir()})")
    p.add_argument("--rebuild", action="store_true", help="ignore the cached model")
    p.add_argument("--precompute-only", action="store_true", help="build (or find) the cached model and exit")
    add_server_options(p)
    return p


def cache_path(cache_dir: Path) -> Path:
    """Cache file named after the modaldef version and the demo options (a change rebuilds it)."""
    from .. import __version__

    key = json.dumps({"v": __version__, "shape": DEMO_SHAPE, "opts": DEMO_OPTIONS}, sort_keys=True, default=str)
    return Path(cache_dir) / f"demo-blob-{hashlib.sha256(key.encode()).hexdigest()[:12]}.npz"


def demo_model(cache_dir: Path | None = None, rebuild: bool = False):
    """The demo ModalModel, from the cache when it is there and readable."""
    from ..errors import ModelFileError
    from ..model import load
    from ..pipeline import precompute

    path = cache_path(Path(cache_dir) if cache_dir else default_cache_dir())
    if path.exists() and not rebuild:
        try:
            model = load(path)
            print(f"using cached {path}", file=sys.stderr)
            return model
        except ModelFileError as exc:
            print(f"cached model unusable ({exc}); rebuilding", file=sys.stderr)
    print(f"precomputing the demo creature ({DEMO_SHAPE}, embedded in a lattice, feet clamped) ...", file=sys.stderr)
    return precompute(DEMO_SHAPE, output=path, progress=True, **DEMO_OPTIONS)


def run(args) -> int:
    model = demo_model(args.cache, args.rebuild)
    if args.precompute_only:
        print(cache_path(Path(args.cache) if args.cache else default_cache_dir()))
        return 0
    return serve(model, args, title="modaldef demo: a soft creature")
