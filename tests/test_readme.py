"""The README's one-world example runs as written, and does what its comments say."""
from __future__ import annotations

from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parent.parent / "README.md"


def _block(start: str) -> str:
    text = README.read_text(encoding="utf-8")
    i = text.index(start)
    i = text.rindex("```python", 0, i) + len("```python")
    return text[i:text.index("```", i)]


def test_the_one_world_example_runs():
    ns: dict = {}
    exec(compile(_block("board = modaldef.precompute("), "README.md", "exec"), ns)   # noqa: S102 - our own README
    scene, pull = ns["scene"], ns["pull"]
    assert list(scene.anchored) == [True, False]
    assert not pull.active and len(scene.constraints) == 1 and len(scene.held_forces) == 1
    # the drag had held the board's tip at its target: its handle reported the force that did it
    assert np.all(np.isfinite(pull.force)) and np.linalg.norm(pull.force) > 0
    assert scene.time > 0.5
