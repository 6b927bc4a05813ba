"""sphere (the paper's video): two soft balls colliding in the air, then bouncing.

`python examples/sphere/run.py [-o DIR] [--quick] [--view]` runs `modaldef gallery sphere` (default -o out).
"""
from __future__ import annotations

import sys


def main(argv=None) -> int:
    from modaldef.cli.main import main as cli

    argv = list(sys.argv[1:] if argv is None else argv)
    if "--view" not in argv and "-o" not in argv and "--output" not in argv:
        argv += ["-o", "out"]
    return cli(["gallery", "sphere", *argv])


if __name__ == "__main__":
    sys.exit(main())
