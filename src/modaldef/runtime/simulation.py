"""Simulation: a modal model in motion, with forces and manipulation constraints.

The model is read-only; everything that changes lives here: the modal state (coordinates z and
velocities z' of every mode, and the time), the loads, the constraints, and the parameters a user
changes while it runs (step dt, Rayleigh damping, stiffness scale, number of active modes).
:meth:`Simulation.step` is the one place the runtime stages are chained:

    gather forces -> constraint forces -> oscillators -> bookkeeping

>>> import modaldef
>>> model = modaldef.precompute("beam:1,0.1,0.1:20", fix_box=[(-1, -1, -1, 1e-6, 1, 1)], modes=20)
>>> sim = modaldef.Simulation(model, dt=1 / 60)
>>> tip = modaldef.runtime.Points.nodes([model.n_nodes - 1])
>>> handle = sim.drag(tip, model.rest_positions[-1:] + [0, 0, 0.05])
>>> sim.step(10)
>>> verts = sim.surface_positions()          # (n_render_vertices, 3) float32, ready to draw
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from ..errors import OptionError
from .constraints import Constraint, ConstraintReport
from .forces import HeldForce, gravity_basis, modal_force, point_vectors
from .modal import ModalStage
from .oscillators import Transition, rayleigh_gamma
from .points import Points, as_points
from .warp import warp, warp_pullback, warp_render, warp_tangent, warped_gravity

_ROWS_CACHE = 256         # modal rows kept per simulation (LRU)

@dataclass
class ModalState:
    """The mutable state: x (2, n_modes) float64, row 0 modal coordinates z, row 1 velocities z'
    (updated in place by the simulation; set it with :meth:`Simulation.set_modal_state`); time [s]."""

    x: np.ndarray
    time: float = 0.0


@dataclass(frozen=True)
class Snapshot:
    """A saved modal state: time [s], z and zdot (n_modes,) (read-only copies)."""

    time: float
    z: np.ndarray
    zdot: np.ndarray


def _check_dt(dt) -> float:
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise OptionError(f"dt must be a number of seconds, got {dt!r}") from None
    if not (np.isfinite(dt) and dt > 0):
        raise OptionError(f"dt must be a finite positive number of seconds, got {dt}")
    return dt


def _check_stiffness_scale(value) -> float:
    try:
        s = float(value)
    except (TypeError, ValueError):
        s = np.nan
    if not (np.isfinite(s) and s > 0):
        raise OptionError(f"stiffness_scale must be a finite number > 0, got {value!r}")
    return s


def _check_damping(damping) -> tuple[float, float]:
    try:
        ak, am = (float(v) for v in np.asarray(damping, dtype=float).reshape(-1))
    except (TypeError, ValueError):
        raise OptionError(f"damping must be a Rayleigh pair (alpha_K, alpha_M), got {damping!r}") from None
    if not (np.isfinite(ak) and np.isfinite(am) and ak >= 0 and am >= 0):
        raise OptionError(f"damping (alpha_K, alpha_M) must be finite and >= 0, got ({ak}, {am})")
    return ak, am


class Simulation:
    """A running modal model (paper 3.3, 3.4.1).

    model: a :class:`ModalModel` (read, never written); dt [s]: the step; damping: Rayleigh
    (alpha_K, alpha_M), default the model's.  Each mode is an exact oscillator (any dt, every
    damping regime); forces are held over a step (zero-order hold); constraints are met exactly
    at the end of each step where feasible.  Points are :class:`Points` (nodes, render vertices,
    surface points, embedded points); plain integer lists mean node ids.  For a free body this is
    the deformation in the body frame (its rigid motion is the rigid-body simulator's).

    warp: modal warping (runtime/warp.py; settable as ``sim.warp``): positions, forces and
    constraints use the warped map x = X + R~(Theta z) W z, which keeps bent and twisted shapes
    from growing; the oscillators are the same.  Off by default (exact linear results).
    """

    def __init__(self, model, dt: float, damping=None, warp: bool = False):
        self.model = model
        n = model.n_modes
        if n < 1:
            raise OptionError("the model has no elastic modes to simulate")
        self._lam0 = np.asarray(model.eigenvalues, dtype=float)
        self._dt = _check_dt(dt)
        self._damping = _check_damping(model.damping if damping is None else damping)
        self._scale = 1.0
        self._k = n
        self.state = ModalState(np.zeros((2, n)))
        size = float(np.linalg.norm(np.ptp(model.rest_positions, axis=0))) or 1.0
        self._stage = ModalStage(n, size)        # transitions and constraints (runtime/modal.py)
        # Loads: held (gravity + held forces, constant between changes) and one-step ones.
        self._g_held = np.zeros(n)
        self._held_nonzero = False
        self._held: list[HeldForce] = []
        self._gravity: np.ndarray | None = None
        self._gravity_basis: np.ndarray | None = None
        self._g_once = np.zeros(n)
        self._j_once = np.zeros(n)
        self._once = False
        # Caches.
        self._rows_cache: OrderedDict = OrderedDict()
        # Per-step buffers, and lazily built output buffers.
        self._g = np.zeros(n)
        self._render_basis: np.ndarray | None = None
        self._render_rest: np.ndarray | None = None
        self._render_out: np.ndarray | None = None
        self._z32 = np.zeros(n, dtype=np.float32)
        self._sound = None                   # enable_sound(): the modes' audio (modaldef.sound)
        # Modal warping: off, or on with the rotation rows of points and the nodes' masses.
        self._warp = False
        self._rot_cache: OrderedDict = OrderedDict()
        self._node_mass: np.ndarray | None = None
        self._warp_loads = False                  # held loads that must be re-rotated every step
        self._configure()
        self.warp = warp

    def __repr__(self) -> str:
        return (f"Simulation({self._k}/{self.n_modes} modes, dt={self._dt:g} s, t={self.state.time:g} s, "
                f"{len(self._stage.constraints)} constraints, {len(self._held)} held forces)")

    @property
    def constraint_rcond(self) -> float:
        """Truncation of the constraint pseudoinverse, relative to its largest singular value."""
        return self._stage.rcond

    @constraint_rcond.setter
    def constraint_rcond(self, value) -> None:
        self._stage.rcond = float(value)

    # ==== parameters =========================================================================
    @property
    def n_modes(self) -> int:
        """Modes in the model."""
        return int(self._lam0.shape[0])

    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return self.state.time

    @property
    def dt(self) -> float:
        """Step length [s]; settable (transitions are cached per dt)."""
        return self._dt

    @dt.setter
    def dt(self, value) -> None:
        self._dt = _check_dt(value)
        self._configure()

    @property
    def damping(self) -> tuple[float, float]:
        """Rayleigh damping (alpha_K, alpha_M): gamma_i = alpha_K s lambda_i + alpha_M; settable."""
        return self._damping

    @damping.setter
    def damping(self, value) -> None:
        self._damping = _check_damping(value)
        self._configure()

    @property
    def stiffness_scale(self) -> float:
        """Global stiffness scale s > 0: eigenvalues s lambda_i (s < 1 softer, > 1 stiffer); settable."""
        return self._scale

    @stiffness_scale.setter
    def stiffness_scale(self, value) -> None:
        self._scale = _check_stiffness_scale(value)
        self._configure()

    @property
    def n_active_modes(self) -> int:
        """Modes simulated (the first k, 1 <= k <= n_modes); the others are held at rest. Settable."""
        return self._k

    @n_active_modes.setter
    def n_active_modes(self, value) -> None:
        try:
            k = int(value)
        except (TypeError, ValueError):
            k = 0
        if not (1 <= k <= self.n_modes) or k != value:
            raise OptionError(f"n_active_modes must be an integer from 1 to {self.n_modes}, got {value!r}")
        self._k = k
        self.state.x[:, k:] = 0.0
        self._configure()

    @property
    def warp(self) -> bool:
        """Modal warping on (True) or off (False, the linear map); settable at run time."""
        return self._warp

    @warp.setter
    def warp(self, value) -> None:
        if not isinstance(value, (bool, np.bool_)):
            raise OptionError(f"warp must be True or False, got {value!r}")
        self._warp = bool(value)
        self._stage.warp = self._warp
        self._stage.changed()
        self._loads_changed()

    @property
    def eigenvalues(self) -> np.ndarray:
        """(n_active_modes,) eigenvalues in use, s lambda_i [(rad/s)^2]."""
        return self._tr.lam

    @property
    def gammas(self) -> np.ndarray:
        """(n_active_modes,) damping rates in use [1/s]."""
        return self._tr.gamma

    @property
    def transition(self) -> Transition:
        """The current one-step map of the active modes."""
        return self._tr

    def _configure(self) -> None:
        """Pick the transition for the current parameters (the stage keeps them) and the views on
        the active modes."""
        k, n = self._k, self.n_modes
        lam = self._scale * self._lam0
        self._tr = self._stage.configure(lam, rayleigh_gamma(lam, self._damping), self._dt, k)
        self._xk = self.state.x[:, :k]
        self._work = np.empty((2, 2, k))
        self._drive = np.zeros((2, n))
        self._drive_k = self._drive[:, :k]
        self._xf = self.state.x.reshape(-1)       # a view: the state is C-contiguous
        self._work_f = np.empty(2 * n)
        self._gk_held = self._g_held[:k]
        self._drive_fresh, self._drive_of = False, None
        if self._sound is not None:                   # retune the sound to the modes in use
            self._sound.set_modes(self._tr.lam, self._tr.gamma, self._sound_gains[:k], self._sound_gain)

    # ==== state ==============================================================================
    def step(self, n: int = 1) -> None:
        """Advance n steps of dt.  Per step: gather forces -> constraint forces -> oscillators ->
        bookkeeping.  Steps with nothing changing between them (no constraints, no one-step loads)
        run as one tight loop."""
        if int(n) != n or n < 0:
            raise OptionError(f"step(n) needs an integer n >= 0, got {n!r}")
        n = int(n)
        done = 0
        while done < n:
            sound = self._sound
            reps = 1 if (self._once or self._stage.constraints or sound is not None or self._warp_loads) else n - done
            if sound is not None:
                x0, t0 = self._xk.copy(), self.state.time
            g = self._gather_forces()
            g = self._stage.forces(self._xk, g)          # constraint forces (exact discrete form)
            self._oscillate(g, reps)
            self._bookkeep(reps)
            if sound is not None:
                sound.feed(self._tr, x0, self._xk, t0, self.state.time)
            done += reps

    def reset(self) -> None:
        """Back to rest at time 0; one-step loads are dropped, held loads and constraints stay."""
        self.state.x[:] = 0.0
        self.state.time = 0.0
        self._clear_once()
        self._stage.solved = False

    def snapshot(self) -> Snapshot:
        """A copy of the modal state (time, z, z'), e.g. to back up to a time of contact."""
        z, zd = self.state.x[0].copy(), self.state.x[1].copy()
        z.setflags(write=False)
        zd.setflags(write=False)
        return Snapshot(self.state.time, z, zd)

    def restore(self, snap: Snapshot) -> None:
        """Return to a snapshot's state (loads and constraints are left as they are now)."""
        self.set_modal_state(snap.z, snap.zdot)
        self.state.time = float(snap.time)

    def modal_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(z, zdot): copies of the modal coordinates and velocities, (n_modes,) each."""
        return self.state.x[0].copy(), self.state.x[1].copy()

    def set_modal_state(self, z, zdot) -> None:
        """Set the modal coordinates and velocities, (n_modes,) or (n_active_modes,) each; modes
        beyond the active ones are set to rest."""
        vals = []
        for name, v in (("z", z), ("zdot", zdot)):
            a = np.asarray(v, dtype=float)
            if a.shape not in ((self.n_modes,), (self._k,)):
                raise OptionError(f"{name} must have shape ({self.n_modes},) (or ({self._k},) for the active "
                                  f"modes), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise OptionError(f"{name} must be finite")
            vals.append(a[:self._k])
        self.state.x[:] = 0.0
        self.state.x[0, :self._k] = vals[0]
        self.state.x[1, :self._k] = vals[1]
        self._stage.solved = False

    # ==== forces =============================================================================
    def _rows(self, points: Points) -> np.ndarray:
        """Modal rows S W (3k, n_modes) of points, cached."""
        key = points.key
        rows = self._rows_cache.get(key)
        if rows is None:
            rows = points.modal_rows(self.model)
            rows.setflags(write=False)
            self._rows_cache[key] = rows
            if len(self._rows_cache) > _ROWS_CACHE:
                self._rows_cache.popitem(last=False)
        else:
            self._rows_cache.move_to_end(key)
        return rows

    def _rot_rows(self, points: Points) -> np.ndarray:
        """Rotation rows S Theta (3k, n_modes) of points (their rotation vectors per unit z), cached."""
        key = points.key
        rows = self._rot_cache.get(key)
        if rows is None:
            rows = np.asarray(points.matrix(self.model) @ self.model.mode_rotations)
            rows.setflags(write=False)
            self._rot_cache[key] = rows
            if len(self._rot_cache) > _ROWS_CACHE:
                self._rot_cache.popitem(last=False)
        else:
            self._rot_cache.move_to_end(key)
        return rows

    def _point_force(self, p: Points, f: np.ndarray) -> np.ndarray:
        """Modal force (n_modes,) of world forces f (k, 3) at points p (warped: pulled back, J^T f)."""
        if self._warp:
            rows, rot, z = self._rows(p), self._rot_rows(p), self.state.x[0]
            f_u, f_theta = warp_pullback((rows @ z).reshape(-1, 3), (rot @ z).reshape(-1, 3), f)
            return rows.T @ f_u.reshape(-1) + rot.T @ f_theta.reshape(-1)
        return modal_force(self._rows(p), f)

    def apply_force(self, points, forces) -> None:
        """Apply forces (k, 3) [N] (or (3,) on every point) at points, held over the next step only."""
        p = as_points(points)
        self._g_once += self._point_force(p, point_vectors(forces, len(p)))
        self._once = True

    def apply_impulse(self, points, impulses) -> None:
        """Apply impulses (k, 3) [N s] at points at the start of the next step."""
        p = as_points(points)
        self._j_once += self._point_force(p, point_vectors(impulses, len(p), "impulses"))
        self._once = True

    def apply_modal_force(self, g) -> None:
        """Add a modal force g (n_modes,) [N per unit modal mass], held over the next step."""
        self._g_once += self._modal_vector(g, "g")
        self._once = True

    def apply_modal_impulse(self, j) -> None:
        """Add a modal impulse j (n_modes,) (a jump of the modal velocities) at the start of the next step."""
        self._j_once += self._modal_vector(j, "j")
        self._once = True

    def hold_force(self, points, forces) -> HeldForce:
        """Hold forces (k, 3) [N] at points on every step until the returned handle is released."""
        p = as_points(points)
        h = HeldForce(self, p, point_vectors(forces, len(p)))
        self._rows(p)
        self._held.append(h)
        self._loads_changed()
        return h

    def set_gravity(self, acceleration=(0.0, 0.0, -9.81)) -> None:
        """Uniform gravity (3,) [m/s^2] on every step (None removes it).  It deforms an anchored body;
        the elastic modes of a free body are M-orthogonal to it (its rigid motion is elsewhere)."""
        if acceleration is None:
            self._gravity = None
        else:
            a = np.asarray(acceleration, dtype=float)
            if a.shape != (3,) or not np.all(np.isfinite(a)):
                raise OptionError(f"gravity must be a finite 3-vector [m/s^2], got {acceleration!r}")
            if self._gravity_basis is None:
                self._gravity_basis = gravity_basis(self.model)
            self._gravity = a
        self._loads_changed()

    def _modal_vector(self, v, name: str) -> np.ndarray:
        a = np.asarray(v, dtype=float)
        if a.shape != (self.n_modes,) or not np.all(np.isfinite(a)):
            raise OptionError(f"{name} must be a finite ({self.n_modes},) modal vector, got shape {a.shape}")
        return a

    def _loads_changed(self) -> None:
        # Warped, a held load turns with the body: it is re-rotated every step (_gather_forces).
        self._warp_loads = self._warp and (self._gravity is not None or bool(self._held))
        g = self._held_force()
        self._g_held = g
        self._gk_held = g[:self._k]
        self._held_nonzero = bool(np.any(g != 0.0))
        self._drive_fresh = False

    def _held_force(self) -> np.ndarray:
        """(n_modes,) modal force of gravity and the held forces in the current state."""
        g = np.zeros(self.n_modes)
        if self._gravity is not None:
            if self._warp:
                m = self.model
                g += warped_gravity(m.modes, m.mode_rotations, self._node_masses(), self.state.x[0], self._gravity)
            else:
                g += self._gravity_basis @ self._gravity
        for h in self._held:
            g += self._point_force(h.points, h.forces)
        return g

    def _node_masses(self) -> np.ndarray:
        """(n_nodes,) row sums of M: each node's share of a uniform acceleration's force (any mass rule)."""
        if self._node_mass is None:
            self._node_mass = self.model.node_masses()
        return self._node_mass

    def _release_load(self, handle: HeldForce) -> None:
        self._held = [h for h in self._held if h is not handle]
        self._loads_changed()

    def _clear_once(self) -> None:
        if self._once:
            self._g_once[:] = 0.0
            self._j_once[:] = 0.0
            self._once = False

    # ==== constraints ========================================================================
    def pin(self, points, force_points=None) -> Constraint:
        """Hold points where they are now (a position constraint with their current world positions)."""
        p = as_points(points)
        return self._add_constraint("position", p, force_points, self.point_positions(p))

    def drag(self, points, targets, force_points=None) -> Constraint:
        """Move points to world positions targets (k, 3) [m] (rest position + displacement) at the
        end of each step; move the targets with ``handle.move``."""
        p = as_points(points)
        return self._add_constraint("position", p, force_points, point_vectors(targets, len(p), "targets"))

    def constrain_velocity(self, points, velocities, force_points=None) -> Constraint:
        """Make the points' velocities (k, 3) [m/s] equal the targets at the end of each step."""
        p = as_points(points)
        return self._add_constraint("velocity", p, force_points, point_vectors(velocities, len(p), "velocities"))

    def constrain_acceleration(self, points, accelerations, force_points=None) -> Constraint:
        """Make the points' accelerations (k, 3) [m/s^2] equal the targets at the end of each step
        (with that step's held forces)."""
        p = as_points(points)
        return self._add_constraint("acceleration", p, force_points,
                                    point_vectors(accelerations, len(p), "accelerations"))

    @property
    def constraints(self) -> tuple[Constraint, ...]:
        """The active constraints."""
        return tuple(self._stage.constraints)

    def release_all(self) -> None:
        """Release every constraint."""
        for c in list(self._stage.constraints):
            c.release()

    def _add_constraint(self, kind, points: Points, force_points, target) -> Constraint:
        phi = points if force_points is None else as_points(force_points)
        points.check(self.model)
        phi.check(self.model)
        c = Constraint(self, kind, points, phi, target)
        rest = points.rest_positions(self.model).reshape(-1) if kind == "position" else None
        self._stage.add(c, self._rows(points), self._rows(phi), self._rot_rows(points), self._rot_rows(phi), rest)
        return c

    def _move_constraint(self, c: Constraint, target) -> None:
        if not c.active:
            raise OptionError("this constraint was released; create a new one")
        c._target = np.array(point_vectors(target, len(c.points), "targets"), dtype=float)
        self._stage.retarget(c)

    def _release_constraint(self, c: Constraint) -> None:
        c.active = False
        self._stage.remove(c)

    def constraint_report(self) -> ConstraintReport | None:
        """How the last step met its constraints (None before a constrained step)."""
        return self._stage.report()

    def _constraint_force(self, c: Constraint) -> np.ndarray:
        """(k_phi, 3) force the constraint applied over the last step."""
        return self._stage.force(c)

    def _constraint_error(self, c: Constraint) -> float:
        """Largest deviation of the constraint's values from its targets after the last step."""
        return self._stage.error(c)

    # ==== the step stages ====================================================================
    def _gather_forces(self) -> np.ndarray | None:
        """Modal force of this step (k,), or None when there is none; impulses kick the velocities."""
        k = self._k
        if self._warp_loads:
            self._g_held[:] = self._held_force()
            self._drive_fresh = False
        if self._once:
            self._xk[1] += self._j_once[:k]
            np.add(self._g_held[:k], self._g_once[:k], out=self._g[:k])
            return self._g[:k]
        return self._gk_held if self._held_nonzero else None

    def _oscillate(self, g: np.ndarray | None, reps: int) -> None:
        """Advance the active modes reps steps with g held (exact transition)."""
        # The drive (hold gain * force) is reused while the force is the unchanged held load (or none).
        steady = g is None or g is self._gk_held
        if not (steady and self._drive_fresh and self._drive_of is g):
            if g is None:
                self._drive_k[:] = 0.0
            else:
                np.multiply(self._tr.hold, g, out=self._drive_k)
            self._drive_of, self._drive_fresh = g, steady
        self._stage.oscillate(self._xf, self._xk, self._drive, g is not None, reps, self._work_f, self._work)

    def _bookkeep(self, reps: int) -> None:
        self.state.time += reps * self._dt
        self._clear_once()

    # ==== sound ==============================================================================
    def enable_sound(self, listener=None, rate: int = 44100, gain: float = 1.0):
        """Synthesize the sound of the modes from now on (modaldef.sound), heard at `listener` (3,)
        [m] (default 1 m above the centre of mass, along the model's up), at `rate` [Hz]; returns
        the ModalSound.  audio() gives the samples so far.  (Steps then run one at a time.)"""
        from ..sound import ModalSound, radiation_gains

        m = self.model
        lst = (np.asarray(m.center_of_mass, float) + m.up if listener is None
               else np.asarray(listener, float).reshape(3))
        basis = m.render_basis(np.float64).reshape(m.n_render_vertices, 3, m.n_modes)
        size = float(np.linalg.norm(np.ptp(m.render_vertices, axis=0)))
        self._sound_gains = radiation_gains(m.render_vertices, m.render_faces, basis, size,
                                            np.linalg.norm(lst - m.center_of_mass))
        self._sound_gain = float(gain)
        k = self._k
        self._sound = ModalSound(self._tr.lam, self._tr.gamma, self._sound_gains[:k], rate, t0=self.state.time,
                                 gain=gain)
        self._sound.listener = lst
        return self._sound

    def audio(self) -> np.ndarray:
        """(n_samples,) the sound pressure at the listener since enable_sound() [Pa]."""
        if self._sound is None:
            raise OptionError("this simulation makes no sound: call sim.enable_sound() before stepping")
        return self._sound.audio()

    # ==== output =============================================================================
    def displacements(self) -> np.ndarray:
        """(n_nodes, 3) node displacements W z [m] (warped: R~(Theta z) W z) (a new array)."""
        u = (self.model.modes @ self.state.x[0]).reshape(-1, 3)
        if self._warp:
            return warp(u, (self.model.mode_rotations @ self.state.x[0]).reshape(-1, 3))
        return u

    def velocities(self) -> np.ndarray:
        """(n_nodes, 3) node velocities W z' [m/s] (warped: the warp's tangent map on z') (a new array)."""
        m, z, zd = self.model, self.state.x[0], self.state.x[1]
        v = (m.modes @ zd).reshape(-1, 3)
        if self._warp:
            return warp_tangent((m.modes @ z).reshape(-1, 3), (m.mode_rotations @ z).reshape(-1, 3), v,
                                (m.mode_rotations @ zd).reshape(-1, 3))
        return v

    def positions(self) -> np.ndarray:
        """(n_nodes, 3) world node positions, rest + displacement [m]."""
        return self.model.rest_positions + self.displacements()

    def point_positions(self, points) -> np.ndarray:
        """(k, 3) world positions of points (rest + displacement) [m]."""
        p = as_points(points)
        u = (self._rows(p) @ self.state.x[0]).reshape(-1, 3)
        if self._warp:
            u = warp(u, (self._rot_rows(p) @ self.state.x[0]).reshape(-1, 3))
        return p.rest_positions(self.model) + u

    def point_velocities(self, points) -> np.ndarray:
        """(k, 3) velocities of points [m/s]."""
        p = as_points(points)
        z, zd = self.state.x[0], self.state.x[1]
        v = (self._rows(p) @ zd).reshape(-1, 3)
        if self._warp:
            rot = self._rot_rows(p)
            return warp_tangent((self._rows(p) @ z).reshape(-1, 3), (rot @ z).reshape(-1, 3), v,
                                (rot @ zd).reshape(-1, 3))
        return v

    def prepare_render(self) -> None:
        """Build the dense float32 render basis U W (once; the first surface_positions() calls it),
        and with warping on U Theta beside it: (n_modes, 2, 3 n_render_vertices)."""
        if self._render_basis is None:
            self._render_basis = np.ascontiguousarray(self.model.render_basis(np.float32).T)
            self._render_rest = np.ascontiguousarray(self.model.render_vertices, dtype=np.float32).reshape(-1)
            self._render_out = np.empty((self.model.n_render_vertices, 3), dtype=np.float32)
        if self._warp and getattr(self, "_render_warp_basis", None) is None:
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
        k = self._k
        np.copyto(self._z32[:k], self.state.x[0, :k], casting="same_kind")
        if self._warp:                     # u and theta in one product, then R~(theta) u per vertex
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
        x = self._xk
        return 0.5 * (x[1] ** 2 + self._tr.lam * x[0] ** 2)

    def energies(self) -> dict:
        """The same layout as Scene.energies(), for this one body (arrays of shape (1,)) [J]:
        "kinetic" of the frame (0: anchored), "elastic" of the modes (strain and deformation
        kinetic energy; with M-orthonormal modes the physical energy), "potential" of gravity's
        work on the deformation (0 without gravity)."""
        return {"kinetic": np.zeros(1), "elastic": np.array([float(self.modal_energy().sum())]),
                "potential": np.array([self._gravity_energy()])}

    def _gravity_energy(self) -> float:
        """-(work of gravity on the deformation) [J]: -sum_i m_i g . d_i (d warped when warping)."""
        if self._gravity is None:
            return 0.0
        if self._warp:
            return -float(self._node_masses() @ (self.displacements() @ self._gravity))
        return -float((self._gravity_basis[:self._k] @ self._gravity) @ self.state.x[0, :self._k])

    def energy(self) -> float:
        """Total mechanical energy [J]: the sum of energies() (the modes' kinetic and strain
        energy, less gravity's work on the deformation when gravity is on), as Scene.energy()."""
        return float(self.modal_energy().sum()) + self._gravity_energy()

    @property
    def gravity(self) -> np.ndarray:
        """(3,) the gravity acceleration in use [m/s^2] (zeros when off)."""
        return np.zeros(3) if self._gravity is None else self._gravity.copy()
