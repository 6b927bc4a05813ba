"""Replace one marked section of benchmarks/README.md, leaving the other benchmarks' sections alone."""
from __future__ import annotations

from pathlib import Path

README = Path(__file__).resolve().parent / "README.md"
INTRO = ("# Benchmarks\n\n"
         "Reproducible speed and memory measurements of modaldef; each section says how to regenerate it. "
         "The numbers come from a small machine (2 cores, shared with other work and noisy): read the "
         "ratios (against CalculiX, against the paper) rather than the absolute seconds.\n")


def replace_section(name: str, body: str, readme: Path = README) -> None:
    """Put `body` between `<!-- name:begin -->` and `<!-- name:end -->` (appended if missing)."""
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    section = f"{begin}\n{body.rstrip()}\n{end}"
    text = readme.read_text() if readme.exists() else INTRO
    if begin in text and end in text and text.index(begin) < text.index(end):
        head, rest = text.split(begin, 1)
        text = head + section + rest.split(end, 1)[1]
    else:
        text = text.rstrip("\n") + f"\n\n{section}\n"
    readme.write_text(text)
