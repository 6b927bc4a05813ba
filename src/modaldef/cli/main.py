"""`modaldef` command line: one module per subcommand, each with add_parser() and run()."""
from __future__ import annotations

import argparse
import sys
import warnings

from .. import __version__
from ..errors import ModaldefError

SUBCOMMANDS = ("precompute", "info", "modes", "demo", "view", "simulate", "export", "gallery", "batch")


def _format_warning(message, category, filename, lineno, line=None):
    return f"modaldef: warning: {message}\n"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="modaldef", description="Interactive deformable objects by modal analysis.")
    parser.add_argument("--version", action="version", version=f"modaldef {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    import importlib

    for name in SUBCOMMANDS:
        mod = importlib.import_module(f".{name}", __package__)
        p = mod.add_parser(sub)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code (0 ok, 2 bad input or options)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    warnings.formatwarning = _format_warning
    try:
        return int(args._run(args) or 0)
    except ModaldefError as exc:
        print(f"modaldef: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("modaldef: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
