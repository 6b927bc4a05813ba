"""A camera that frames a box of points, with a scene's [camera] keys taking precedence."""
from __future__ import annotations

import math

import numpy as np


def frame_box(spec: dict | None, lo: np.ndarray, hi: np.ndarray, distance: float) -> tuple:
    """(eye (3,), target (3,), up (3,) unit, fov [deg]) looking at the box [lo, hi] (3,) from the
    front-left, above, `distance` times the range that just fits it; `spec`'s [camera] `up`,
    `target`, `fov`, `position` win where given (up defaults to against gravity)."""
    spec = spec or {}
    cam = spec.get("camera", {}) or {}
    g = np.asarray(spec.get("gravity", [0, 0, -9.81]), float)
    up = np.asarray(cam.get("up") or (-g if np.linalg.norm(g) > 0 else [0, 0, 1.0]), float)
    up = up / np.linalg.norm(up) if np.linalg.norm(up) > 0 else np.array([0.0, 0.0, 1.0])
    target = np.asarray(cam["target"], float) if cam.get("target") else 0.5 * (lo + hi)
    fov = float(cam.get("fov") or 40.0)
    if cam.get("position"):
        return np.asarray(cam["position"], float), target, up, fov
    radius = 0.5 * float(np.linalg.norm(hi - lo)) + 1e-3
    side = np.cross(up, [1.0, 0, 0]) if abs(up[0]) < 0.9 else np.cross(up, [0, 1.0, 0])
    side /= np.linalg.norm(side)
    fwd = np.cross(side, up)
    view = -0.75 * fwd + 0.45 * side + 0.45 * up
    view /= np.linalg.norm(view)
    return target + view * radius / math.tan(math.radians(fov) / 2) * distance, target, up, fov
