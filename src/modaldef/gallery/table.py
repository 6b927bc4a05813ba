"""The README's gallery table, generated from the examples' NAME.json files (never typed).

    python -m modaldef.gallery.table docs/gallery README.md

replaces the lines between ``<!-- gallery:begin -->`` and ``<!-- gallery:end -->`` in README.md
with a table: per example a picture, our nodes / tets / render vertices / modes / precompute
seconds / steps per second, and the paper's Table 1 row beside it.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from ..errors import ModaldefError
from . import NAMES, example

BEGIN, END = "<!-- gallery:begin -->", "<!-- gallery:end -->"


def _secs(s: float) -> str:
    return f"{s / 60:.0f} min" if s >= 120 else f"{s:.2g} s" if s < 1 else f"{s:.1f} s"


def table(folder: Path, link_prefix: str) -> str:
    """Markdown rows for every NAME.json in `folder`, in the gallery's order."""
    rows = ["| example | picture | ours: nodes / tets / render verts / modes | precompute | steps/s "
            "| paper (Table 1): nodes / tets / verts / modes | paper precompute |",
            "|---|---|---|---|---|---|---|"]
    found = 0
    for name in NAMES:
        path = folder / f"{name}.json"
        if not path.is_file():
            continue
        found += 1
        info = json.loads(path.read_text())
        if info.get("quick"):
            raise ModaldefError(f"'{path}' is from a --quick run; regenerate it with `make gallery`")
        p = info.get("paper")
        figure = example(name).FIGURE
        fig = f" (fig. {figure})" if figure != "video" else " (video)"
        ours = f"{info['nodes']:,} / {info['tets']:,} / {info['render_vertices']:,} / {info['modes']}"
        paper = (f"{p['nodes']:,} / {p['tets']:,} / {p['render_vertices']:,} / {p['modes']}", _secs(p["precompute_s"])) \
            if p else ("not in Table 1", "")
        rows.append(f"| **{name}**{fig} | <img src=\"{link_prefix}{name}.png\" alt=\"{name}\" width=\"240\"> | {ours} "
                    f"| {_secs(info['precompute_s'])} "
                    f"| {info['steps_per_second']:,.0f} | {paper[0]} | {paper[1]} |")
    if not found:
        raise ModaldefError(f"no gallery figures (NAME.json) in '{folder}'; run `make gallery` first")
    return "\n".join(rows)


def update_readme(folder: Path, readme: Path) -> None:
    """Rewrite the gallery block of `readme` from the JSON files in `folder`."""
    text = readme.read_text()
    if BEGIN not in text or END not in text:
        raise ModaldefError(f"'{readme}' has no {BEGIN} ... {END} block to fill")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    prefix = folder.resolve().relative_to(readme.resolve().parent).as_posix() + "/"
    readme.write_text(f"{head}{BEGIN}\n{table(folder, prefix)}\n{END}{tail}")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("usage: python -m modaldef.gallery.table GALLERY_DIR README.md", file=sys.stderr)
        return 2
    try:
        update_readme(Path(argv[0]), Path(argv[1]))
    except ModaldefError as exc:
        print(f"modaldef: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
