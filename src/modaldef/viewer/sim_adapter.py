"""The one place the viewer talks to the simulation runtime (:class:`modaldef.runtime.Simulation`).

The viewer speaks in surface points (:class:`~modaldef.viewer.picking.SurfacePoint`), world
positions and integer handles; this adapter turns them into runtime calls.  A change in the
runtime's API is a change here only.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model import ModalModel
from ..runtime import Points, Simulation
from .picking import SurfacePoint

GRAVITY = (0.0, 0.0, -9.81)


@dataclass
class _Spring:
    """A spring pulling `points` (one surface point) towards `target` (3,) with stiffness k [N/m];
    rows (3, n_modes) and rest (3,) are the point's modal rows and rest position."""

    points: Points
    rows: np.ndarray
    rest: np.ndarray
    target: np.ndarray
    k: float


def surface_points(point: SurfacePoint) -> Points:
    """The runtime's name for one surface point."""
    b = np.asarray(point.bary, np.float64)
    b = np.clip(b, 0.0, None)
    return Points.surface([point.face], (b / b.sum())[None])


class SimAdapter:
    """The simulation as the viewer sees it.

    model: the ModalModel; dt [s]: the fixed step.  Surface points are on the model's render
    surface; world positions are in the model's frame.  Constraints and springs are named by
    integer handles.
    """

    def __init__(self, model: ModalModel, dt: float):
        self.model = model
        self.sim = Simulation(model, dt)
        self.sim.prepare_render()
        self.dt = self.sim.dt
        self.n_modes = model.n_modes
        self._constraints: dict[int, object] = {}
        self._springs: dict[int, _Spring] = {}
        self._next_id = 1
        self._gravity = False
        self.steps = 0

    # ---- parameters --------------------------------------------------------------------
    @property
    def stiffness_scale(self) -> float:
        return self.sim.stiffness_scale

    @stiffness_scale.setter
    def stiffness_scale(self, s: float) -> None:
        self.sim.stiffness_scale = s

    @property
    def damping(self) -> tuple[float, float]:
        return self.sim.damping

    @damping.setter
    def damping(self, value) -> None:
        self.sim.damping = value

    @property
    def n_active_modes(self) -> int:
        return self.sim.n_active_modes

    @n_active_modes.setter
    def n_active_modes(self, k: int) -> None:
        self.sim.n_active_modes = k

    @property
    def gravity(self) -> bool:
        return self._gravity

    @gravity.setter
    def gravity(self, on: bool) -> None:
        self._gravity = bool(on)
        self.sim.set_gravity(GRAVITY if on else None)

    # ---- state -------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return self.sim.time

    def render_positions(self) -> np.ndarray:
        """(n_render_vertices, 3) float32 current render-surface positions (a new array)."""
        return self.sim.surface_positions().copy()

    def node_positions(self) -> np.ndarray:
        """(n_nodes, 3) float64 current tet-node positions."""
        return self.sim.positions()

    def point_position(self, point: SurfacePoint) -> np.ndarray:
        """(3,) current world position of a surface point."""
        return self.sim.point_positions(surface_points(point))[0]

    def energy(self) -> float:
        """Kinetic + potential energy of the active modes [J]."""
        return self.sim.energy()

    @property
    def n_constraints(self) -> int:
        """Position constraints (drags and pins) and springs in force."""
        return len(self._constraints) + len(self._springs)

    def reset(self) -> None:
        """Back to rest at time 0, with no constraints or springs (parameters are kept)."""
        for c in self._constraints.values():
            c.release()
        self._constraints.clear()
        self._springs.clear()
        self.sim.release_all()
        self.sim.reset()
        self.steps = 0

    # ---- interaction -------------------------------------------------------------------
    def _new_id(self) -> int:
        self._next_id += 1
        return self._next_id - 1

    def add_constraint(self, point: SurfacePoint, target, kind: str = "drag") -> int:
        """Hold a surface point at `target` (3,) (a drag) or where it is (kind 'pin'); returns a handle."""
        p = surface_points(point)
        c = self.sim.pin(p) if kind == "pin" else self.sim.drag(p, np.asarray(target, np.float64)[None])
        cid = self._new_id()
        self._constraints[cid] = c
        return cid

    def add_spring(self, point: SurfacePoint, target, k: float) -> int:
        """Pull a surface point towards `target` (3,) with a spring of stiffness k [N/m]."""
        cid = self._new_id()
        p = surface_points(point)
        self._springs[cid] = _Spring(p, p.modal_rows(self.model), p.rest_positions(self.model)[0],
                                     np.asarray(target, np.float64).copy(), float(k))
        return cid

    def move(self, handle: int, target) -> None:
        """Move a constraint's or a spring's target to `target` (3,)."""
        target = np.asarray(target, np.float64)
        if handle in self._constraints:
            self._constraints[handle].move(target[None])
        elif handle in self._springs:
            self._springs[handle].target = target.copy()
        else:
            raise KeyError(f"no constraint or spring with handle {handle}")

    def release(self, handle: int) -> None:
        """Drop a constraint or a spring (unknown handles are ignored)."""
        c = self._constraints.pop(handle, None)
        if c is not None:
            c.release()
        self._springs.pop(handle, None)

    def apply_impulse(self, point: SurfacePoint, impulse) -> None:
        """Apply an impulse (3,) [N s] at a surface point (at the start of the next step)."""
        self.sim.apply_impulse(surface_points(point), np.asarray(impulse, np.float64)[None])

    # ---- stepping ----------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance n steps of dt; springs are re-evaluated every step (they follow the motion)."""
        n = int(n)
        if not self._springs:
            self.sim.step(n)
        else:
            for _ in range(n):
                self._apply_springs()
                self.sim.step(1)
        self.steps += n

    def _apply_springs(self) -> None:
        """Each spring's force for the next step, implicit in its end-of-step length (stable for any k).

        The point ends the step at pred + B f (pred: where it goes without the spring, from the exact
        one-step map; B = R diag(cg) R^T), and f = k (target - end), so f = (I + k B)^-1 k (target - pred).
        Other held loads (gravity) are left out of pred: the spring sees them one step late.
        """
        cz, cv, cg = self.sim.transition.coefficients("position")
        r = self.sim.n_active_modes
        z, zdot = self.sim.modal_state()
        free = cz * z[:r] + cv * zdot[:r]
        for s in self._springs.values():
            R = s.rows[:, :r]
            pred = s.rest + R @ free
            B = (R * cg) @ R.T
            f = np.linalg.solve(np.eye(3) + s.k * B, s.k * (s.target - pred))
            self.sim.apply_force(s.points, f[None])
