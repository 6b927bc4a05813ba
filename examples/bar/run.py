"""bar (paper figure 2): a bar in its second transverse mode at growing amplitude (linear distortion).

`python examples/bar/run.py [-o DIR] [--quick] [--view]` runs `modaldef gallery bar` (default -o out).
"""
from __future__ import annotations

import sys


def main(argv=None) -> int:
    from modaldef.cli.main import main as cli

    argv = list(sys.argv[1:] if argv is None else argv)
    if "--view" not in argv and "-o" not in argv and "--output" not in argv:
        argv += ["-o", "out"]
    return cli(["gallery", "bar", *argv])


if __name__ == "__main__":
    sys.exit(main())
