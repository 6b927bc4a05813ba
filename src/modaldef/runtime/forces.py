"""Forces on the modes: point forces and impulses, held loads, uniform gravity.

A force f (k, 3) [N] at points with modal rows S W (3k, n_modes) acts on the modes as
g = (S W)^T f (n_modes,) [N per unit modal mass]; an impulse J [N s] changes the modal
velocities by (S W)^T J.  Forces are held constant over a step (zero-order hold, integrated
exactly by the oscillators); impulses act at the start of the step.
"""
from __future__ import annotations

import numpy as np

from ..errors import OptionError
from .points import Points


def point_vectors(values, k: int, what: str = "forces") -> np.ndarray:
    """Validate per-point 3-vectors: (k, 3) (or (3,) for one point, or broadcast from (3,)) -> (k, 3)."""
    a = np.asarray(values, dtype=float)
    if a.shape == (3,):
        a = np.broadcast_to(a, (k, 3))
    if a.shape != (k, 3):
        raise OptionError(f"{what} must have shape ({k}, 3) for {k} points (or (3,) for all), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise OptionError(f"{what} must be finite")
    return a


def modal_force(rows: np.ndarray, forces: np.ndarray) -> np.ndarray:
    """g = rows^T f: rows (3k, n_modes) modal rows of the points, forces (k, 3) -> (n_modes,)."""
    return rows.T @ forces.reshape(-1)


def gravity_basis(model) -> np.ndarray:
    """(n_modes, 3): column c is W^T M t_c, the modal force of a unit acceleration field along axis c.

    Zero for the elastic modes of a free body (M-orthogonal to translation); an anchored body sags."""
    M = model.mass_matrix()
    n = model.n_nodes
    T = np.zeros((3 * n, 3))
    for c in range(3):
        T[c::3, c] = 1.0
    return model.modes.T @ (M @ T)


class HeldForce:
    """A force held on points until released (a load, a spring to a device...).

    points: where it acts; forces (k, 3) [N], changed with :meth:`set`; :meth:`release` removes it.
    """

    torque = None       # a world torque held with it (scene bodies only) [N m]
    body = 0            # the body it acts on (in a Scene)

    def __init__(self, sim, points: Points, forces: np.ndarray):
        self._sim = sim
        self.points = points
        self.forces = np.array(forces, dtype=float)
        self.active = True

    def set(self, forces, torque=None) -> None:
        """Change the held force, (k, 3) [N] (or (3,) on every point), and in a Scene the held
        world torque (3,) [N m] (None: keep it)."""
        self.forces = np.array(point_vectors(forces, len(self.forces)), dtype=float)
        if torque is not None:
            if not hasattr(self._sim, "bodies"):
                raise OptionError("a held torque acts on a free body's frame: use it in a Scene")
            t = np.asarray(torque, dtype=float)
            if t.shape != (3,) or not np.all(np.isfinite(t)):
                raise OptionError(f"torque must be a finite 3-vector [N m], got {torque!r}")
            self.torque = t
        self._sim._loads_changed()

    def release(self) -> None:
        """Stop applying the force (idempotent)."""
        if self.active:
            self.active = False
            self._sim._release_load(self)

    def __repr__(self) -> str:
        state = "active" if self.active else "released"
        return f"HeldForce({len(self.points)} {self.points.kind}, {state})"
