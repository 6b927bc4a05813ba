"""bunny (paper figure 8): Spot (a public-domain cow, for the Stanford bunny) bouncing off the ground.

`python examples/bunny/run.py [-o DIR] [--quick] [--view]` runs `modaldef gallery bunny` (default -o out).
"""
from __future__ import annotations

import sys


def main(argv=None) -> int:
    from modaldef.cli.main import main as cli

    argv = list(sys.argv[1:] if argv is None else argv)
    if "--view" not in argv and "-o" not in argv and "--output" not in argv:
        argv += ["-o", "out"]
    return cli(["gallery", "bunny", *argv])


if __name__ == "__main__":
    sys.exit(main())
