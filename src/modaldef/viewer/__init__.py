"""Browser viewer: poke, pull and pin a modal model, or grab and throw a scene's bodies, in real time (viser).

:class:`ViewerController` (one model) and :class:`SceneController` (a free-body scene) hold the
interaction logic and need no browser; :class:`Viewer` and :class:`SceneViewer` serve them with
viser.  ``modaldef view MODEL|SCENE.toml`` and ``modaldef demo`` use these.
"""
from __future__ import annotations

from .controller import ViewerController
from .picking import SurfacePoint
from .scene_controller import SceneController

__all__ = ["Viewer", "SceneViewer", "ViewerController", "SceneController", "SurfacePoint"]


def __getattr__(name):
    # The servers import viser; keep `import modaldef.viewer` light for controller-only use.
    if name == "Viewer":
        from .server import Viewer

        return Viewer
    if name == "SceneViewer":
        from .scene_server import SceneViewer

        return SceneViewer
    raise AttributeError(name)
