"""dodo (paper figure 5): a polygon-soup dodo with stiff legs and beak, hit by a ball.

`python examples/dodo/run.py [-o DIR] [--quick] [--view]` runs `modaldef gallery dodo` (default -o out).
"""
from __future__ import annotations

import sys


def main(argv=None) -> int:
    from modaldef.cli.main import main as cli

    argv = list(sys.argv[1:] if argv is None else argv)
    if "--view" not in argv and "-o" not in argv and "--output" not in argv:
        argv += ["-o", "out"]
    return cli(["gallery", "dodo", *argv])


if __name__ == "__main__":
    sys.exit(main())
