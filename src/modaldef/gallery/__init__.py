"""The paper's examples, reproduced: one module per example, each with run(quick) -> Run and
view_scene(quick) -> a scene dict; `modaldef gallery NAME -o DIR` writes DIR/NAME.png, .mp4, .json.

Names, in the order of the paper's Table 1 (bar: figure 2, no row there).
"""
from __future__ import annotations

import importlib
from pathlib import Path

from ..errors import OptionError

NAMES = ("brain", "dodo", "bunny", "sphere", "sheet", "bat", "bar")


def example(name: str):
    """The module of gallery example `name` (OptionError listing the known names otherwise)."""
    if name not in NAMES:
        raise OptionError(f"unknown gallery example '{name}'; the examples are: {', '.join(NAMES)}")
    return importlib.import_module(f".{name}", __name__)


def run_example(name: str, out_dir, quick: bool = False) -> dict:
    """Run example `name` and write out_dir/NAME.png, NAME.mp4 and NAME.json; returns the JSON dict."""
    from .common import write_outputs

    mod = example(name)
    run = mod.run(quick)
    size = ((320, 240), (240, 180)) if quick else ((640, 480), (480, 360))
    return write_outputs(name, run, Path(out_dir), quick, picture_size=size[0], video_size=size[1])
