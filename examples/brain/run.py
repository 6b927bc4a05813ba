"""brain (paper figure 1): a folded brain (18k vertices) in a 300-node lattice, pushed by forces.

`python examples/brain/run.py [-o DIR] [--quick] [--view]` runs `modaldef gallery brain` (default -o out).
"""
from __future__ import annotations

import sys


def main(argv=None) -> int:
    from modaldef.cli.main import main as cli

    argv = list(sys.argv[1:] if argv is None else argv)
    if "--view" not in argv and "-o" not in argv and "--output" not in argv:
        argv += ["-o", "out"]
    return cli(["gallery", "brain", *argv])


if __name__ == "__main__":
    sys.exit(main())
