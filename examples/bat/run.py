"""bat (the paper's video): a bat with thin wings, its torso held, flapped by constraints on the wing tips.

`python examples/bat/run.py [-o DIR] [--quick] [--view]` runs `modaldef gallery bat` (default -o out).
"""
from __future__ import annotations

import sys


def main(argv=None) -> int:
    from modaldef.cli.main import main as cli

    argv = list(sys.argv[1:] if argv is None else argv)
    if "--view" not in argv and "-o" not in argv and "--output" not in argv:
        argv += ["-o", "out"]
    return cli(["gallery", "bat", *argv])


if __name__ == "__main__":
    sys.exit(main())
