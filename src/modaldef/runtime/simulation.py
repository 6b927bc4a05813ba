"""Simulation: one modal model in motion, with forces and manipulation constraints.

The one-anchored-body case of the world (runtime/scene.py): a Simulation is a Scene of one body,
anchored where the model has fixed nodes and held in place by its frame otherwise (only the
elastic modes move: for a free body this is the deformation in its frame), at the model's own
coordinates, without gravity until set_gravity().  Its steps are the world's step
(runtime/step.py): the loads, then the body's ModalStage (runtime/modal.py) for its constraints
in the exact discrete form of paper 3.4.1, then the exact oscillators; steps with nothing changing
between them run as one tight loop.  What it adds to the scene is the vocabulary of one body (no
body index), node and modal-vector inputs, snapshots, the constraint report and a float32 render
path for drawing.

>>> import modaldef
>>> model = modaldef.precompute("beam:1,0.1,0.1:20", fix_box=[(-1, -1, -1, 1e-6, 1, 1)], modes=20)
>>> sim = modaldef.Simulation(model, dt=1 / 60)
>>> tip = modaldef.runtime.Points.nodes([model.n_nodes - 1])
>>> handle = sim.drag(tip, model.rest_positions[-1:] + [0, 0, 0.05])
>>> sim.step(10)
>>> verts = sim.surface_positions()          # (n_render_vertices, 3) float32, ready to draw
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import OptionError
from .constraints import Constraint, ConstraintReport
from .forces import HeldForce
from .modal import check_damping, check_dt, check_stiffness_scale
from .oscillators import Transition, transition
from .points import as_points
from .warp import warp_render


@dataclass
class ModalState:
    """The modal state now: x (2, n_modes) float64, row 0 modal coordinates z, row 1 velocities z'
    (the world's array: read it again after a step; set it with :meth:`Simulation.set_modal_state`);
    time [s]."""

    x: np.ndarray
    time: float = 0.0


@dataclass(frozen=True)
class Snapshot:
    """A saved modal state: time [s], z and zdot (n_modes,) (read-only copies)."""

    time: float
    z: np.ndarray
    zdot: np.ndarray


class Simulation:
    """A running modal model (paper 3.3, 3.4.1): a Scene of this one body (see the module docstring).

    model: a :class:`ModalModel` (read, never written); dt [s]: the step; damping: Rayleigh
    (alpha_K, alpha_M), default the model's.  Each mode is an exact oscillator (any dt, every
    damping regime); forces are held over a step (zero-order hold); constraints are met exactly
    at the end of each step where feasible (no force bound, unlike a scene's default).  Points are
    :class:`Points` (nodes, render vertices, surface points, embedded points); plain integer lists
    mean node ids.  ``sim.scene`` is the world it runs in.

    warp: modal warping (runtime/warp.py; settable as ``sim.warp``): positions, forces and
    constraints use the warped map x = X + R~(Theta z) W z, which keeps bent and twisted shapes
    from growing; the oscillators are the same.  Off by default (exact linear results).
    """

    def __init__(self, model, dt: float, damping=None, warp: bool = False):
        from .scene import Scene

        if model.n_modes < 1:
            raise OptionError("the model has no elastic modes to simulate")
        if not isinstance(warp, (bool, np.bool_)):
            raise OptionError(f"warp must be True or False, got {warp!r}")
        self.model = model
        damping = check_damping(model.damping if damping is None else damping)
        body = {"damping": list(damping), "warp": bool(warp), "position": [0.0, 0.0, 0.0]}
        if model.is_free:
            body["hold_frame"] = True
        self.scene = Scene.from_models([model], dt=check_dt(dt), gravity=[0.0, 0.0, 0.0], body=[body],
                                       blas_threads=0)
        # float32 render buffers (prepare_render)
        self._render_basis = self._render_rest = self._render_out = None
        self._render_warp_basis = None
        self._z32 = np.zeros(model.n_modes, dtype=np.float32)

    def __repr__(self) -> str:
        return (f"Simulation({self.n_active_modes}/{self.n_modes} modes, dt={self.dt:g} s, t={self.time:g} s, "
                f"{len(self.scene.constraints)} constraints, {len(self.scene.held_forces)} held forces)")

    def _modal(self) -> np.ndarray:
        """(2, n_modes) the world's modal state of the body now."""
        return self.scene.state.modal

    # ==== parameters =========================================================================
    @property
    def n_modes(self) -> int:
        """Modes in the model."""
        return int(self.model.n_modes)

    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return self.scene.time

    @property
    def state(self) -> ModalState:
        """The modal state now (see :class:`ModalState`)."""
        return ModalState(self._modal(), self.scene.time)

    @property
    def dt(self) -> float:
        """Step length [s]; settable (transitions are cached per dt)."""
        return self.scene.dt

    @dt.setter
    def dt(self, value) -> None:
        self.scene.dt = check_dt(value)

    def _params(self) -> dict:
        return self.scene.modal_parameters(0)

    @property
    def damping(self) -> tuple[float, float]:
        """Rayleigh damping (alpha_K, alpha_M): gamma_i = alpha_K s lambda_i + alpha_M; settable."""
        return tuple(self._params()["damping"])

    @damping.setter
    def damping(self, value) -> None:
        self.scene.set_modal_parameters(0, damping=check_damping(value))

    @property
    def stiffness_scale(self) -> float:
        """Global stiffness scale s > 0: eigenvalues s lambda_i (s < 1 softer, > 1 stiffer); settable."""
        return float(self._params()["stiffness_scale"])

    @stiffness_scale.setter
    def stiffness_scale(self, value) -> None:
        self.scene.set_modal_parameters(0, stiffness_scale=check_stiffness_scale(value))

    @property
    def n_active_modes(self) -> int:
        """Modes simulated (the first k, 1 <= k <= n_modes); the others are held at rest. Settable."""
        return int(self._params()["n_active_modes"])

    @n_active_modes.setter
    def n_active_modes(self, value) -> None:
        try:
            k = int(value)
        except (TypeError, ValueError):
            k = 0
        if not (1 <= k <= self.n_modes) or k != value:
            raise OptionError(f"n_active_modes must be an integer from 1 to {self.n_modes}, got {value!r}")
        self.scene.set_modal_parameters(0, n_active_modes=k)

    @property
    def warp(self) -> bool:
        """Modal warping on (True) or off (False, the linear map); settable at run time."""
        return self.scene.warp(0)

    @warp.setter
    def warp(self, value) -> None:
        self.scene.set_warp(0, value)

    @property
    def constraint_rcond(self) -> float:
        """Truncation of the constraint pseudoinverse, relative to its largest singular value."""
        return self.scene.constraint_rcond

    @constraint_rcond.setter
    def constraint_rcond(self, value) -> None:
        self.scene.constraint_rcond = float(value)

    @property
    def eigenvalues(self) -> np.ndarray:
        """(n_active_modes,) eigenvalues in use, s lambda_i [(rad/s)^2]."""
        return self.scene.bodies.eigenvalues[:self.n_active_modes].copy()

    @property
    def gammas(self) -> np.ndarray:
        """(n_active_modes,) damping rates gamma_i = alpha_K s lambda_i + alpha_M [1/s]."""
        return self.scene.bodies.gamma[:self.n_active_modes].copy()

    @property
    def transition(self) -> Transition:
        """The current one-step map of the active modes."""
        return transition(self.eigenvalues, self.gammas, self.dt)

    # ==== state ==============================================================================
    def step(self, n: int = 1) -> None:
        """Advance n steps of dt: the world's step (runtime/step.py), n at a time when nothing
        changes between them (no constraints, no one-step loads, no sound)."""
        if int(n) != n or n < 0:
            raise OptionError(f"step(n) needs an integer n >= 0, got {n!r}")
        self.scene._advance(int(n))

    def reset(self) -> None:
        """Back to rest at time 0; one-step loads are dropped, held loads and constraints stay."""
        import dataclasses

        sc = self.scene
        sc.state = dataclasses.replace(sc.state, time=0.0, modal=np.zeros_like(sc.state.modal))
        sc._once = None
        sc.set_modal_state(0, np.zeros(self.n_modes), np.zeros(self.n_modes))

    def snapshot(self) -> Snapshot:
        """A copy of the modal state (time, z, z'), e.g. to back up to a time of contact."""
        z, zd = self.modal_state()
        z.setflags(write=False)
        zd.setflags(write=False)
        return Snapshot(self.time, z, zd)

    def restore(self, snap: Snapshot) -> None:
        """Return to a snapshot's state (loads and constraints are left as they are now)."""
        import dataclasses

        self.set_modal_state(snap.z, snap.zdot)
        self.scene.state = dataclasses.replace(self.scene.state, time=float(snap.time))

    def modal_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(z, zdot): copies of the modal coordinates and velocities, (n_modes,) each."""
        return self.scene.modal_state(0)

    def set_modal_state(self, z, zdot) -> None:
        """Set the modal coordinates and velocities, (n_modes,) or (n_active_modes,) each; modes
        beyond the active ones are set to rest."""
        n, k = self.n_modes, self.n_active_modes
        vals = []
        for name, v in (("z", z), ("zdot", zdot)):
            a = np.asarray(v, dtype=float)
            if a.shape not in ((n,), (k,)):
                raise OptionError(f"{name} must have shape ({n},) (or ({k},) for the active modes), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise OptionError(f"{name} must be finite")
            full = np.zeros(n)
            full[:k] = a[:k]
            vals.append(full)
        self.scene.set_modal_state(0, *vals)

    # ==== forces =============================================================================
    def apply_force(self, points, forces) -> None:
        """Apply forces (k, 3) [N] (or (3,) on every point) at points, held over the next step only."""
        self.scene.apply_force(0, as_points(points), forces)

    def apply_impulse(self, points, impulses) -> None:
        """Apply impulses (k, 3) [N s] at points at the start of the next step."""
        self.scene.apply_impulse(0, as_points(points), impulses)

    def apply_modal_force(self, g) -> None:
        """Add a modal force g (n_modes,) [N per unit modal mass], held over the next step."""
        self.scene.apply_modal_force(0, g)

    def apply_modal_impulse(self, j) -> None:
        """Add a modal impulse j (n_modes,) (a jump of the modal velocities) at the start of the next step."""
        self.scene.apply_modal_impulse(0, j)

    def hold_force(self, points, forces) -> HeldForce:
        """Hold forces (k, 3) [N] at points on every step until the returned handle is released."""
        return self.scene.hold_force(0, as_points(points), forces)

    def set_gravity(self, acceleration=(0.0, 0.0, -9.81)) -> None:
        """Uniform gravity (3,) [m/s^2] on every step (None removes it).  It deforms an anchored body;
        the elastic modes of a free body are M-orthogonal to it (its rigid motion is elsewhere)."""
        self.scene.set_gravity(acceleration)

    @property
    def gravity(self) -> np.ndarray:
        """(3,) the gravity acceleration in use [m/s^2] (zeros when off)."""
        return self.scene.gravity

    def _point_force(self, points, forces) -> np.ndarray:
        """(n_modes,) modal force of world forces (k, 3) at points now (warped: pulled back, J^T f)."""
        sc = self.scene
        return sc._generalized(0, sc._point_set(0, as_points(points)), np.asarray(forces, float).reshape(-1, 3))[2]

    # ==== constraints ========================================================================
    def _unbounded(self, c: Constraint) -> Constraint:
        c.max_force = np.inf          # met exactly however far (a scene's default bounds it)
        return c

    def pin(self, points, force_points=None) -> Constraint:
        """Hold points where they are now (a position constraint with their current world positions)."""
        return self._unbounded(self.scene.pin(0, as_points(points), force_points))

    def drag(self, points, targets, force_points=None) -> Constraint:
        """Move points to world positions targets (k, 3) [m] (rest position + displacement) at the
        end of each step; move the targets with ``handle.move``."""
        return self._unbounded(self.scene.drag(0, as_points(points), targets, force_points))

    def constrain_velocity(self, points, velocities, force_points=None) -> Constraint:
        """Make the points' velocities (k, 3) [m/s] equal the targets at the end of each step."""
        return self._unbounded(self.scene.constrain_velocity(0, as_points(points), velocities, force_points))

    def constrain_acceleration(self, points, accelerations, force_points=None) -> Constraint:
        """Make the points' accelerations (k, 3) [m/s^2] equal the targets at the end of each step
        (with that step's held forces)."""
        return self._unbounded(self.scene.constrain_acceleration(0, as_points(points), accelerations, force_points))

    @property
    def constraints(self) -> tuple[Constraint, ...]:
        """The active constraints."""
        return self.scene.constraints

    def release_all(self) -> None:
        """Release every constraint."""
        self.scene.release_all()

    def constraint_report(self) -> ConstraintReport | None:
        """How the last step met its constraints (None before a constrained step)."""
        return self.scene.constraint_report(0)

    @property
    def _stage(self):
        """The body's ModalStage (runtime/modal.py), or None before a constrained step."""
        got = self.scene._stages.get(0)
        return None if got is None else got[1]

    # ==== sound ==============================================================================
    def enable_sound(self, listener=None, rate: int = 44100, gain: float = 1.0):
        """Synthesize the sound of the modes from now on (modaldef.sound), heard at `listener` (3,)
        [m] (default 1 m above the centre of mass, along the model's up), at `rate` [Hz]; returns
        the ModalSound.  audio() gives the samples so far.  (Steps then run one at a time.)"""
        m = self.model
        lst = (np.asarray(m.center_of_mass, float) + m.up if listener is None
               else np.asarray(listener, float).reshape(3))
        return self.scene.enable_sound(lst, rate, gain)

    def audio(self) -> np.ndarray:
        """(n_samples,) the sound pressure at the listener since enable_sound() [Pa]."""
        if self.scene.sound is None:
            raise OptionError("this simulation makes no sound: call sim.enable_sound() before stepping")
        return self.scene.audio()

    # ==== output =============================================================================
    def displacements(self) -> np.ndarray:
        """(n_nodes, 3) node displacements W z [m] (warped: R~(Theta z) W z) (a new array)."""
        return self.scene.displacements(0)

    def velocities(self) -> np.ndarray:
        """(n_nodes, 3) node velocities W z' [m/s] (warped: the warp's tangent map on z') (a new array)."""
        return self.scene.velocities(0)

    def positions(self) -> np.ndarray:
        """(n_nodes, 3) world node positions, rest + displacement [m]."""
        return self.scene.positions(0)

    def point_positions(self, points) -> np.ndarray:
        """(k, 3) world positions of points (rest + displacement) [m]."""
        return self.scene.point_positions(0, as_points(points))

    def point_velocities(self, points) -> np.ndarray:
        """(k, 3) velocities of points [m/s]."""
        return self.scene.point_velocities(0, as_points(points))

    def prepare_render(self) -> None:
        """Build the dense float32 render basis U W (once; the first surface_positions() calls it),
        and with warping on U Theta beside it: (n_modes, 2, 3 n_render_vertices)."""
        if self._render_basis is None:
            self._render_basis = np.ascontiguousarray(self.model.render_basis(np.float32).T)
            self._render_rest = np.ascontiguousarray(self.model.render_vertices, dtype=np.float32).reshape(-1)
            self._render_out = np.empty((self.model.n_render_vertices, 3), dtype=np.float32)
        if self.warp and self._render_warp_basis is None:
            m = self.model
            nv, n = m.n_render_vertices, m.n_modes
            # component-major (u_x | u_y | u_z | theta_x | theta_y | theta_z), each nv long, so the
            # per-vertex warp runs over contiguous arrays
            soa = [np.asarray(b, np.float32).reshape(nv, 3, n).transpose(1, 0, 2).reshape(3 * nv, n)
                   for b in (m.render_basis(np.float32), m.render_rotation_basis(np.float32))]
            self._render_warp_basis = np.ascontiguousarray(np.concatenate(soa).T)     # (n_modes, 6 nv)
            self._render_warp_out = np.empty((6, nv), dtype=np.float32)
            self._render_warp_work = np.empty((6, nv), dtype=np.float32)

    def surface_positions(self, out: np.ndarray | None = None) -> np.ndarray:
        """(n_render_vertices, 3) float32 world positions of the render vertices, ready to draw.

        One matrix-vector product with the float32 basis (active modes only) into a preallocated
        buffer: the returned array is overwritten by the next call unless `out` is given
        ((n_render_vertices, 3) float32, C-contiguous)."""
        self.prepare_render()
        buf = self._render_out if out is None else out
        flat = buf.reshape(-1)
        k = self.n_active_modes
        np.copyto(self._z32[:k], self._modal()[0, :k], casting="same_kind")
        if self.warp:                      # u and theta in one product, then R~(theta) u per vertex
            ut = self._render_warp_out
            np.dot(self._z32[:k], self._render_warp_basis[:k], out=ut.reshape(-1))
            np.copyto(flat, self._render_rest)
            warp_render(ut, buf, self._render_warp_work)
            return buf
        np.dot(self._z32[:k], self._render_basis[:k], out=flat)
        np.add(flat, self._render_rest, out=flat)
        return buf

    def modal_energy(self) -> np.ndarray:
        """(n_active_modes,) energy per mode 0.5 (z'^2 + s lambda z^2) [J]."""
        k = self.n_active_modes
        x = self._modal()[:, :k]
        return 0.5 * (x[1] ** 2 + self.scene.bodies.eigenvalues[:k] * x[0] ** 2)

    def energies(self) -> dict:
        """The same layout as Scene.energies(), for this one body (arrays of shape (1,)) [J]:
        "kinetic" of the frame (0: anchored), "elastic" of the modes (strain and deformation
        kinetic energy; with M-orthonormal modes the physical energy), "potential" of gravity's
        work on the deformation (0 without gravity; the scene's own also counts its frame's height)."""
        e = self.scene.energies()
        frame = -self.scene.masses * (self.scene.state.position @ self.scene.gravity)
        return {"kinetic": np.zeros(1), "elastic": e["elastic"], "potential": e["potential"] - frame}

    def energy(self) -> float:
        """Total mechanical energy [J]: the sum of energies() (the modes' kinetic and strain
        energy, less gravity's work on the deformation when gravity is on), as Scene.energy()."""
        return float(sum(float(v.sum()) for v in self.energies().values()))
