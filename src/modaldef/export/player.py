"""The standalone web player: one self-contained .html that plays a model's modes in any browser.

The page holds the model as a base64 .glb (:func:`modaldef.export.gltf.model_gltf`), three.js
(bundled from the npm package by ``tools/js/setup.sh`` at build time: nothing is fetched at run
time) and ``_web/player.js``, which runs the modes as the same exact 2x2 oscillators as
:mod:`modaldef.runtime.oscillators` and lets the mouse poke (an impulse at the clicked vertex) and
drag (a position constraint on the grabbed vertex, met exactly each step) the body.
"""
from __future__ import annotations

import base64
import html
from pathlib import Path

from ..errors import ModaldefError, OptionError
from ..fileio import atomic_write_bytes
from .gltf import model_gltf

WEB = Path(__file__).with_name("_web")
BUNDLE = WEB / "three-bundle.js"

_PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{title}</title>
<style>
html, body {{ margin: 0; height: 100%; overflow: hidden; font: 13px system-ui, sans-serif; }}
canvas {{ display: block; touch-action: none; }}
#info {{ position: fixed; left: 10px; top: 8px; color: #223; background: rgba(255,255,255,.6);
        padding: 3px 7px; border-radius: 4px; pointer-events: none; }}
</style>
</head>
<body>
<div id="info">{title}</div>
<!-- three.js (MIT licence, https://threejs.org), bundled from its npm package -->
<script>{three}</script>
<script>window.MODALDEF_GLB = "{glb}";</script>
<script>{player}</script>
</body>
</html>
"""


def _inline(js: str) -> str:
    """JS text safe inside <script>: no '</script' can close the element early."""
    return js.replace("</script", "<\\/script")


def player_html(model, n_modes: int | None = None, title: str = "modaldef player", sparse: str = "auto") -> str:
    """The page's text (see the module docstring)."""
    if model.n_modes == 0:
        raise OptionError("the model has no elastic modes: the player has nothing to play")
    if not BUNDLE.is_file():
        raise ModaldefError(f"the web player needs three.js bundled at build time ({BUNDLE.name} is missing): "
                            "run `make js` (or `sh tools/js/setup.sh`: Node.js and npm) in the source tree")
    glb = base64.b64encode(model_gltf(model, n_modes, sparse).glb()).decode()
    return _PAGE.format(title=html.escape(title), three=_inline(BUNDLE.read_text(encoding="utf-8")), glb=glb,
                        player=_inline((WEB / "player.js").read_text(encoding="utf-8")))


def write_player(path, model, n_modes: int | None = None, title: str | None = None, sparse: str = "auto") -> Path:
    """Write the standalone player page atomically; returns the path."""
    path = Path(path)
    text = player_html(model, n_modes, title or f"modaldef player: {path.stem}", sparse)
    return atomic_write_bytes(path, text.encode("utf-8"))


__all__ = ["player_html", "write_player"]
