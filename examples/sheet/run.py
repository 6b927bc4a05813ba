"""sheet (paper figure 6): a sheet clamped on one edge, its corners dragged by constraints.

`python examples/sheet/run.py [-o DIR] [--quick] [--view]` runs `modaldef gallery sheet` (default -o out).
"""
from __future__ import annotations

import sys


def main(argv=None) -> int:
    from modaldef.cli.main import main as cli

    argv = list(sys.argv[1:] if argv is None else argv)
    if "--view" not in argv and "-o" not in argv and "--output" not in argv:
        argv += ["-o", "out"]
    return cli(["gallery", "sheet", *argv])


if __name__ == "__main__":
    sys.exit(main())
