"""Free-body scenes: TOML files (toml), the running :class:`Scene` (scene), and step(), the one place
the runtime stages are chained (step)."""
from .scene import Scene
from .step import StepInfo, World, step

__all__ = ["Scene", "World", "StepInfo", "step"]
