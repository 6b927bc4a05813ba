"""`modaldef modes MODEL -o DIR`: pictures of the first modes and a spectrum plot."""
from __future__ import annotations

import argparse


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("modes", help="write pictures of the first modes and a spectrum plot")
    p.add_argument("model", help="model file (.npz)")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="folder for the PNG files")
    p.add_argument("-n", "--count", type=int, default=6, help="how many modes to draw (default %(default)s)")
    p.add_argument("--scale", type=float, default=0.15, help="largest displacement as a fraction of the object size")
    return p


def run(args) -> int:
    from ..errors import OptionError
    from ..model import load
    from ..viz.modes import write_mode_pictures

    if args.count < 1:
        raise OptionError(f"--count must be >= 1, got {args.count}")
    model = load(args.model)
    for path in write_mode_pictures(model, args.output, n=args.count, scale=args.scale):
        print(f"wrote {path}")
    return 0
