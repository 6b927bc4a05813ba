"""Browser viewer: one viewer for models and scenes (a model is a one-body scene).  Poke, pull,
pin, grab and throw free and anchored bodies in real time (viser).

:class:`ViewerController` holds the interaction logic over a live :class:`modaldef.Scene` and
needs no browser; :class:`Viewer` serves it with viser.  ``modaldef view MODEL|SCENE.toml`` and
``modaldef demo`` use these.
"""
from __future__ import annotations

from .controller import ViewerController
from .picking import SurfacePoint

__all__ = ["Viewer", "ViewerController", "SurfacePoint"]


def __getattr__(name):
    # The server imports viser; keep `import modaldef.viewer` light for controller-only use.
    if name == "Viewer":
        from .server import Viewer

        return Viewer
    raise AttributeError(name)
