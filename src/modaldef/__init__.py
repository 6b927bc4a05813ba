"""modaldef: interactive deformable objects by modal analysis with constraints.

Precompute a modal model from any mesh, then simulate it at thousands of steps per second.

>>> import modaldef
>>> model = modaldef.precompute("box:1,0.2,0.2:10,2,2", fix_box=[(-1, -1, -1, 0.01, 1, 1)], modes=10)
>>> model.frequencies_hz.shape
(10,)
"""
from __future__ import annotations

__version__ = "0.1.0"

from .errors import MeshError, ModaldefError, ModaldefWarning, ModelFileError, OptionError
from .model import FORMAT_VERSION, ModalModel, load
from .runtime.scene import Scene
from .runtime.points import Points
from .runtime.simulation import Simulation


def precompute(*args, **kwargs) -> ModalModel:
    """Mesh in, modal model out; see :func:`modaldef.pipeline.precompute` for the options."""
    from .pipeline import precompute as _precompute

    return _precompute(*args, **kwargs)


__all__ = ["precompute", "load", "ModalModel", "Scene", "Simulation", "Points", "FORMAT_VERSION", "ModaldefError", "MeshError",
           "OptionError", "ModelFileError", "ModaldefWarning", "__version__"]
