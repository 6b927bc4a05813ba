"""`modaldef demo`: precompute a built-in object (cached) and show it.

Until the browser viewer lands, the demo prints the model summary and writes mode pictures.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

DEMO_SHAPE = "beam:1,0.1,0.1:24"
DEMO_OPTIONS = dict(fix_box=[(-1.0, -1.0, -1.0, 1e-6, 1.0, 1.0)], modes=20, young=1e6, poisson=0.45,
                    density=1000.0)


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("demo", help="precompute a built-in object and show its modes")
    p.add_argument("-o", "--output", default="demo-out", metavar="DIR", help="folder for the model and pictures")
    p.add_argument("--rebuild", action="store_true", help="ignore the cached model")
    return p


def run(args) -> int:
    from ..model import load
    from ..pipeline import precompute
    from ..viz.modes import write_mode_pictures
    from .info import print_summary

    out = Path(args.output)
    path = out / "demo_beam.npz"
    model = None
    if path.exists() and not args.rebuild:
        try:
            model = load(path)
            print(f"using cached {path}")
        except Exception:
            model = None
    if model is None:
        print(f"precomputing a cantilever beam ({DEMO_SHAPE}, clamped at x = 0) ...", file=sys.stderr)
        model = precompute(DEMO_SHAPE, output=path, progress=True, **DEMO_OPTIONS)
    print_summary(model)
    for p in write_mode_pictures(model, out / "modes", n=6):
        print(f"wrote {p}")
    return 0
