"""ViewerController: a scene (free and anchored bodies; a model is a one-body scene) run live, and
everything the viewer does, without a browser.

The viser glue (:mod:`modaldef.viewer.server`) only turns events into calls of this object's
methods, so tests drive grab, drag, throw, poke, pin, pause, step, reset, the real-time clock, the
display switches and the mode explorer by calling them directly.  One lock makes it safe to call from viser's callback threads, the
simulation thread and the frame thread; the simulation takes it one short chunk of steps at a
time, so a frame or a click never waits long.

Grab: the picked surface point (a face and barycentric weights of the body's render surface: the
same material point however the body moves and deforms) is pulled towards the pointer's point on
a plane facing the camera through the grab point by a spring-damper force held on the body
(Scene.hold_force), updated before every step.  Its stiffness is the body's mass times omega^2:
omega = 2 pi grab_hz for a free body, so light and heavy bodies follow alike, and the body's first
mode omega_1 x grab_hz / GRAB_HZ for an anchored one, so that at the default the spring is about as
stiff as the object seen from one point; it is capped at the body's weight times MAX_ACCEL / g.  A release removes the force: the body keeps the velocity it has (a throw).
In the "constraint" drag mode the grabbed point is instead dragged exactly (Scene.drag: after
each step it is at the gliding target, to round-off) on free and anchored bodies alike.
Shift-click (or the pin click tool) pins the clicked surface point where it is (Scene.pin).
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import OptionError
from ..rigid import quaternion as quat
from ..runtime.points import Points
from .picking import SurfacePoint, nearest_surface_point, ray_point_distance, ray_triangles, vertex_faces

def _states_duration(path) -> bool:
    """Whether the scene file sets `duration` itself (the default is for offline runs: live, a
    scene without one runs until stopped)."""
    import tomllib

    from ..fileio import read_text

    try:
        return "duration" in tomllib.loads(read_text(path, "scene file", ""))
    except Exception:  # noqa: BLE001 - read_scene has already said what is wrong with a bad file
        return False


DRAG_MODES = ("constraint", "spring")
CLICK_TOOLS = ("poke", "pin")
PIN_MODIFIER = "shift"

GRAB_HZ = 3.0          # [Hz] natural frequency of a grabbed body on the grab spring
GRAB_ZETA = 0.7        # damping ratio of the grab spring (on the point's velocity relative to the target's)
GRAB_SPIN = 0.25       # angular damping while grabbed, x (2 pi grab_hz) [1/s]: a dangling body stops spinning
MAX_ACCEL = 50.0       # [m/s^2] the grab force is capped at mass x this
POKE_SPEED = 0.5       # [m/s] a poke of strength 1 on a free body is an impulse of mass x this
POKE_RING = 0.02       # ... on an anchored one, mass x size x omega_1 x this: it rings at a few % of its size
DRAG_TAU = 0.02        # [s] pointer events come at ~20 Hz: the spring's target glides between them
CHUNK_WALL = 0.008     # [s] the simulation holds the lock at most about this long at a time
YIELD = 2e-4           # [s] pause between chunks, so that other threads get the lock


@dataclass
class Stats:
    """Live figures shown in the stats panel (rates over windows of half a second)."""

    steps_per_s: float = 0.0
    real_time_factor: float = 0.0
    frame_ms: float = 0.0
    frames_per_s: float = 0.0
    _win_t: float = field(default_factory=time.perf_counter)
    _win_steps: int = 0
    _win_sim: float = 0.0
    _win_frames: int = 0

    def add_steps(self, n: int, dt: float) -> None:
        self._win_steps += n
        self._win_sim += n * dt

    def add_frame(self, seconds: float) -> None:
        """A frame went out; it took `seconds` to build and queue."""
        self._win_frames += 1
        self.frame_ms = 0.9 * self.frame_ms + 0.1 * 1e3 * seconds if self.frame_ms else 1e3 * seconds

    def roll(self) -> bool:
        """After half a second, turn the window's counts into rates and start a new one (True)."""
        now = time.perf_counter()
        span = now - self._win_t
        if span < 0.5:
            return False
        self.steps_per_s = self._win_steps / span
        self.real_time_factor = self._win_sim / span
        self.frames_per_s = self._win_frames / span
        self.restart(now)
        return True

    def restart(self, now: float | None = None) -> None:
        """A new window (after a change of pace: pause, time scale, reset)."""
        self._win_t = time.perf_counter() if now is None else now
        self._win_steps, self._win_sim, self._win_frames = 0, 0.0, 0


@dataclass
class Hit:
    """A picked point: body, render face, barycentric weights (3,), world position (3,), ray parameter."""

    body: int
    face: int
    bary: np.ndarray
    position: np.ndarray
    t: float = 0.0


@dataclass
class Grab:
    """One client's grab of a body.

    body, point (face + barycentric weights on the body's render surface), local (3,): the grabbed
    point in the body frame at the grab (relative to the centre of mass); plane: (point, unit normal)
    the pointer moves on; offset: grabbed point minus the pointer at the start; target: where the
    pointer asks the point to be; applied / applied_vel: the target the spring pulls to, gliding
    towards `target` over DRAG_TAU, and its velocity; force: the last force held [N]."""

    body: int
    point: SurfacePoint
    local: np.ndarray
    plane_point: np.ndarray
    plane_normal: np.ndarray
    offset: np.ndarray
    target: np.ndarray
    applied: np.ndarray
    applied_vel: np.ndarray = field(default_factory=lambda: np.zeros(3))
    force: np.ndarray = field(default_factory=lambda: np.zeros(3))
    handle: object = None        # the scene's HeldForce of the spring (made at the first step)
    constraint: object = None    # the scene's drag Constraint in the "constraint" drag mode


@dataclass
class Frame:
    """What one drawn frame needs."""

    vertices: list[np.ndarray]               # per body (n_render_b, 3) float32 world positions
    grabs: list[tuple[np.ndarray, np.ndarray]]  # (grabbed point, target) per grab
    sim_time: float
    serial: int                              # increases whenever the drawn state changed
    generation: int                          # increases on every reset (a new scene)
    pins: list = field(default_factory=list)  # (pin id, world position (3,)) per pin
    displacement: list | None = None         # per body (n_render_b,) float32 elastic displacement [m]
    node_positions: list | None = None       # per body (n_nodes_b, 3) float32, when tets are shown


class ViewerController:
    """Interaction logic over a live :class:`modaldef.Scene`.

    build: a callable returning a fresh Scene (it is called again by reset()); source: the scene
    file's or model's name, for messages; max_lag [s]: the most wall time caught up in one advance()
    (beyond it the simulation runs slower than real time instead of piling up lag); gravity_on:
    start with the scene's gravity on (else weightless until switched on); drag_mode: the initial
    drag mode (default "constraint" when every body is anchored, else "spring"); duration [s]: the
    scene's length (None: it runs until stopped; from_toml: the file's `duration` where it sets
    one): there the clock holds ("finished") or, with
    `loop` on, the scene starts again.  While `waiting` (the viewer sets it until a browser
    connects, and again when the last one leaves) the clock does not run either.
    Build one with :meth:`from_toml` (a scene file) or :meth:`from_model` (one model).
    """

    def __init__(self, build, source: str = "scene", max_lag: float = 0.05, gravity_on: bool = True,
                 drag_mode: str | None = None, duration: float | None = None, warp: bool | None = None,
                 sound: bool = False):
        if not callable(build):
            raise TypeError("build must be a callable returning a Scene")
        self._build = build
        self.source = source
        self.max_lag = float(max_lag)
        self.lock = threading.RLock()
        self.paused = False
        self.waiting = False                   # no one is watching: the clock waits (see connected())
        if duration is not None and not (duration > 0 and math.isfinite(duration)):
            raise OptionError(f"duration must be a positive number of seconds, got {duration}")
        self.duration = None if duration is None else float(duration)
        self.loop = False
        self.finished = False                  # the clock reached `duration` and holds
        self.time_scale = 1.0
        self.grab_hz = GRAB_HZ
        self.poke_strength = 1.0
        self.grabs: dict[int, Grab] = {}
        self.stiffness_scale = 1.0
        self.damping_scale = 1.0
        self.n_active_modes: int | None = None    # None: every mode of every body
        self._damping: tuple | None = None        # set_damping(): every body's Rayleigh pair (None: its own)
        if warp is not None and not isinstance(warp, bool):
            raise OptionError(f"warp must be True, False or None, got {warp!r}")
        self.warp: bool | None = warp             # set_warp(): every body warped or not (None: its own key)
        self.click_tool = "poke"
        self.show_surface = True
        self.show_tets = False
        self.color_by_displacement = False
        self.explore = False                   # the mode explorer: one body's mode drawn instead
        self.explore_body = 0
        self.explore_mode = 0
        self.explore_amplitude = 0.05          # largest displacement / the body's size
        self._explore_t = 0.0
        self.pins: dict[int, object] = {}      # pin id -> the scene's Constraint
        self._next_pin = 0
        self._kicks: list[tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self._serial = 0
        self.generation = -1
        self.stats = Stats()
        self.events: list[str] = []
        self.last_error: str | None = None
        self.gravity_on = bool(gravity_on)
        self.sound_on = bool(sound)            # synthesize the modes' sound (live viewer: set_sound)
        self.volume = 0.5
        self._install(build())
        if drag_mode is None:
            drag_mode = "constraint" if bool(np.all(self.scene.anchored)) else "spring"
        if drag_mode not in DRAG_MODES:
            raise OptionError(f"drag mode must be one of {', '.join(DRAG_MODES)}, got {drag_mode!r}")
        self.drag_mode = drag_mode

    @classmethod
    def from_toml(cls, path, dt: float | None = None, **kw) -> "ViewerController":
        """A controller over the scene file `path`; `dt` [s] overrides the file's step.  reset()
        reads the file again (edits show up)."""
        from ..runtime.scene import Scene
        from ..runtime.scenefile import read_scene

        if dt is not None and not (dt > 0 and math.isfinite(dt)):
            raise OptionError(f"--dt must be a positive number of seconds, got {dt}")
        path = Path(path)

        def build():
            spec = read_scene(path)
            if dt is not None:
                spec["dt"] = float(dt)
            return Scene(spec)

        spec = read_scene(path)                  # a bad file says what is wrong before anything else
        kw.setdefault("duration", spec["duration"] if _states_duration(path) else None)
        return cls(build, source=path.name, **kw)

    @classmethod
    def from_model(cls, model, dt: float = 1e-3, name: str = "model", **kw) -> "ViewerController":
        """A controller over one model, as a one-body scene at its mesh placement: anchored when the
        model has fixed nodes (gravity along -model.up available, off at the start), else a free
        body in weightless space (no gravity: it would fall away).  The camera's up is model.up."""
        from ..runtime.scene import Scene

        if not (dt > 0 and math.isfinite(dt)):
            raise OptionError(f"--dt must be a positive number of seconds, got {dt}")
        if model.n_modes < 1:
            raise OptionError("the model has no elastic modes to simulate")
        up = [float(v) for v in model.up]                   # the model's up axis: camera and gravity
        gravity = [0.0, 0.0, 0.0] if model.is_free else [-9.81 * v for v in up]

        def build():
            return Scene.from_models([model], dt=float(dt), gravity=gravity, camera={"up": up})

        kw.setdefault("gravity_on", False)
        return cls(build, source=name, **kw)

    def _install(self, scene) -> None:
        """Make `scene` the running scene (a new start)."""
        self.scene = scene
        self.dt = float(scene.world.dt)
        self._gravity = scene.gravity
        self._faces = [np.asarray(scene.faces(b), np.int64) for b in range(scene.n_bodies)]
        self._vert_faces = [vertex_faces(f, len(scene.vertices(b))) for b, f in enumerate(self._faces)]
        self.masses = scene.masses
        self.initial_positions = scene.body_positions
        v = np.concatenate([scene.vertices(b) for b in range(scene.n_bodies)])
        lo, hi = v.min(0), v.max(0)
        self.center = 0.5 * (lo + hi)
        self.size = float(np.linalg.norm(hi - lo)) or 1.0
        self.grabs.clear()
        self.pins.clear()
        self._kicks.clear()
        self.pin_radius = 0.012 * self.size
        self._damping0 = [scene.modal_parameters(b)["damping"] if self._damping is None else self._damping
                          for b in range(scene.n_bodies)]
        self.n_modes = [scene.modal_parameters(b)["n_modes"] for b in range(scene.n_bodies)]
        self.body_sizes = [float(b.size) for b in scene.bodies.bodies]
        # the first mode of each body at stiffness scale 1 (anchored bodies' poke and spring units)
        self._omega1 = [math.sqrt(max(float(b.eigenvalues[0]), 1e-12)) if b.n_modes else 0.0
                        for b in scene.bodies.bodies]
        self._apply_params(scene)
        self._attach_sound(scene)
        if not self.gravity_on:
            scene.set_gravity(np.zeros(3))
        self.explore = False
        self.explore_body = min(self.explore_body, scene.n_bodies - 1)
        self._debt = 0.0
        self._restart_stats()
        self.generation += 1
        self._changed()

    def _apply_params(self, scene) -> None:
        """Push the material parameters (stiffness and damping scales, active modes, modal
        warping) into `scene`."""
        if self.warp is not None and any(scene.warp(b) != self.warp for b in range(scene.n_bodies)):
            scene.set_warp(None, self.warp)
        for b in range(scene.n_bodies):
            if not self.n_modes[b]:
                continue
            ak, am = self._damping0[b]
            k = self.n_modes[b] if self.n_active_modes is None else min(self.n_active_modes, self.n_modes[b])
            p = scene.modal_parameters(b)
            want = dict(stiffness_scale=self.stiffness_scale, damping=(ak * self.damping_scale, am * self.damping_scale),
                        n_active_modes=k)
            if any(p[key] != v for key, v in want.items()):
                scene.set_modal_parameters(b, **want)

    # ---- helpers -----------------------------------------------------------------------
    def _changed(self) -> None:
        self._serial += 1

    def _log(self, msg: str) -> None:
        self.events = (self.events + [msg])[-8:]

    @property
    def n_bodies(self) -> int:
        return self.scene.n_bodies

    @property
    def sim_time(self) -> float:
        return self.scene.time

    @property
    def steps(self) -> int:
        return self.scene.n_steps

    @property
    def gravity_available(self) -> bool:
        """Gravity can be switched off and on when the scene has some."""
        return bool(np.any(self._gravity != 0))

    def vertices(self, b: int) -> np.ndarray:
        """(n_render_b, 3) float64 world positions of body b's deformed surface now."""
        return self.scene.vertices(b)

    def point_position(self, body: int, point: SurfacePoint) -> np.ndarray:
        """(3,) world position of a surface point of `body` now."""
        return point.position(self.scene.vertices(body), self._faces[body])

    def point_velocity(self, body: int, position) -> np.ndarray:
        """(3,) world velocity of the body's rigid frame at world `position` (3,)."""
        s = self.scene
        w = s.body_angular_velocities[body]
        return s.state.velocity[body] + np.cross(w, np.asarray(position, float) - s.state.position[body])

    # ---- picking -----------------------------------------------------------------------
    def pick(self, origin, direction) -> Hit | None:
        """The first surface point of any body along a ray, or None."""
        with self.lock:
            best = None
            for b in range(self.n_bodies):
                V = self.scene.vertices(b)
                hit = ray_triangles(origin, direction, V, self._faces[b])
                if hit is not None and (best is None or hit[1] < best.t):
                    face, t, bary = hit
                    sp = SurfacePoint(face, bary)
                    best = Hit(b, face, bary, sp.position(V, self._faces[b]), t)
            return best

    def nearest(self, body: int, point) -> tuple[Hit, float]:
        """The surface point of `body` nearest to world `point` (3,), and its distance."""
        with self.lock:
            V = self.scene.vertices(body)
            sp, dist = nearest_surface_point(point, V, self._faces[body], self._vert_faces[body])
            return Hit(body, sp.face, sp.bary, sp.position(V, self._faces[body])), dist

    # ---- grab, drag, throw -------------------------------------------------------------
    def grab(self, hit: Hit, pointer=None, view_direction=None, client: int = 0) -> Grab:
        """Grab the picked point `hit`; the pointer is at `pointer` (3,) (default the point itself)
        and the camera looks along `view_direction` (3,) (default: from above, against gravity or -z).
        The pointer then moves on the plane through the point that faces the camera."""
        with self.lock:
            self.release(client)
            self._stop_explore()
            s = self.scene
            b = int(hit.body)
            pos = np.asarray(hit.position, float)
            R = quat.to_matrix(s.state.orientation[b])
            local = R.T @ (pos - s.state.position[b])
            n = np.asarray(view_direction if view_direction is not None else [0.0, 0.0, -1.0], float)
            n = -n / max(np.linalg.norm(n), 1e-300)
            pointer = pos if pointer is None else np.asarray(pointer, float)
            g = Grab(b, SurfacePoint(int(hit.face), np.asarray(hit.bary, float)), local, pos.copy(), n,
                     pos - pointer, pos.copy(), pos.copy())
            self.grabs[client] = g
            self._log(f"grab body {b} at {np.round(pos, 3).tolist()}")
            self._changed()
            return g

    def grab_ray(self, origin, direction, client: int = 0) -> Grab | None:
        """Grab the first point along a ray (the view ray: the plane faces it); None on a miss."""
        with self.lock:
            hit = self.pick(origin, direction)
            if hit is None:
                return None
            return self.grab(hit, view_direction=direction, client=client)

    def drag_to(self, pointer, client: int = 0) -> None:
        """Move the pointer to world `pointer` (3,) (on the grab plane): the spring's target follows."""
        with self.lock:
            g = self.grabs.get(client)
            if g is None:
                return
            g.target = np.asarray(pointer, float) + g.offset
            self._changed()

    def drag_ray(self, origin, direction, client: int = 0) -> bool:
        """Move the pointer to where a ray meets the grab plane; False when it runs parallel to it."""
        with self.lock:
            g = self.grabs.get(client)
            if g is None:
                return False
            o, d = np.asarray(origin, float), np.asarray(direction, float)
            den = float(d @ g.plane_normal)
            if abs(den) < 1e-9 * max(np.linalg.norm(d), 1e-300):
                return False
            t = float((g.plane_point - o) @ g.plane_normal) / den
            if t <= 0:
                return False
            self.drag_to(o + t * d - g.offset, client)   # the ray meets the plane at the grab point itself
            return True

    def release(self, client: int = 0) -> bool:
        """Let go: the spring force goes, the body keeps the velocity it has (a throw)."""
        with self.lock:
            g = self.grabs.pop(client, None)
            if g is None:
                return False
            if g.handle is not None:
                g.handle.release()
            if g.constraint is not None:
                g.constraint.release()
            v = self.scene.body_velocities[g.body]
            self._log(f"release body {g.body} at {np.linalg.norm(v):.2f} m/s")
            self._changed()
            return True

    def grab_force(self, client: int = 0) -> np.ndarray | None:
        """The grab force last held [N] (3,), or None when `client` holds nothing."""
        g = self.grabs.get(client)
        return None if g is None else g.force.copy()

    def _update_grabs(self, h: float) -> None:
        """Glide each target over h [s] and hold the spring-damper force at the grabbed point."""
        s = self.scene
        a = 1.0 - math.exp(-h / DRAG_TAU)
        gnorm = max(float(np.linalg.norm(self._gravity)), 9.81)
        for client, g in self.grabs.items():
            m = float(self.masses[g.body])
            step = a * (g.target - g.applied)
            g.applied = g.applied + step
            g.applied_vel = step / h
            if self.drag_mode == "constraint":
                # exact: the point ends each step at the gliding target
                if g.constraint is None:
                    g.constraint = s.drag(g.body, Points.surface([g.point.face], g.point.bary[None]), g.applied)
                    # a free body's is capped as the spring is: a pointer far away (or inside another
                    # body) pulls at MAX_ACCEL times the mass instead of yanking the body there in one
                    # step.  An anchored body keeps the scene's default (MAX_FORCE_G g x its mass): its
                    # own stiffness, not its mass, sets the force a drag takes, often far more.
                    if not s.anchored[g.body]:
                        g.constraint.max_force = MAX_ACCEL * m * gnorm / 9.81
                else:
                    g.constraint.move(g.applied)
                g.force = g.constraint.force[0]
                continue
            omega = self.spring_omega(g.body)
            if s.anchored[g.body]:
                # implicit in the step (stable for any stiffness): the point's modal response to it
                f = self._anchored_spring(g, m * omega ** 2)
                cap = MAX_ACCEL * m * gnorm / 9.81
                fn = float(np.linalg.norm(f))
                if fn > cap:
                    f *= cap / fn
                g.force = f
                if g.handle is None:
                    g.handle = s.hold_force(g.body, Points.surface([g.point.face], g.point.bary[None]), f)
                else:
                    g.handle.set(f)
                continue
            V = s.vertices(g.body)
            ids = self._faces[g.body][g.point.face]
            p = g.point.bary @ V[ids]
            w = s.body_angular_velocities[g.body]
            vp = s.state.velocity[g.body] + np.cross(w, p - s.state.position[g.body])
            f = m * omega ** 2 * (g.applied - p) + 2.0 * GRAB_ZETA * m * omega * (g.applied_vel - vp)
            cap = MAX_ACCEL * m * gnorm / 9.81
            fn = float(np.linalg.norm(f))
            if fn > cap:
                f *= cap / fn
            R = quat.to_matrix(s.state.orientation[g.body])
            inertia = R @ s.bodies.bodies[g.body].inertia @ R.T
            torque = -GRAB_SPIN * omega * (inertia @ w)
            g.force = f
            if g.handle is None:
                g.handle = s.hold_force(g.body, Points.surface([g.point.face], g.point.bary[None]), f,
                                        torque=torque)
            else:
                g.handle.set(f, torque=torque)

    def _anchored_spring(self, g: Grab, k: float) -> np.ndarray:
        """The force (3,) [N] of a spring of stiffness k [N/m] from the grabbed point of an anchored
        body to its target, evaluated at the end of the next step: the point ends the step at
        pred + C f (pred: where its modes take it without the spring, by the exact one-step map;
        C = R B_p diag(G) B_p^T R^T its compliance), so f = k (target - pred - C f).  Other held
        loads are left out of pred: the spring sees them one step late."""
        s, b = self.scene, g.body
        body = s.bodies.bodies[b]
        tr = s.world.transitions(s.dt)
        ms = s.bodies.modes_of(b)
        z, v = s.state.modal[0, ms], s.state.modal[1, ms]
        free = tr.col_z[0, ms] * z + tr.col_v[0, ms] * v
        ids = self._faces[b][g.point.face]
        X = g.point.bary @ body.point_rest[ids]
        Bp = np.einsum("j,jkl->kl", g.point.bary, body.point_basis[ids])      # (3, n_modes_b)
        R = quat.to_matrix(s.state.orientation[b])
        if body.warp:              # the warped point at the free end, its Jacobian there in place of B_p
            from ..rigid.body import deformed_points

            Th = np.einsum("j,jkl->kl", g.point.bary, body.point_rot[ids])
            p_, J = deformed_points(X[None], Bp[None], Th[None], free)
            pred = R @ p_[0] + s.state.position[b]
            Bp = J[0]
        else:
            pred = R @ (X + Bp @ free) + s.state.position[b]
        Bw = R @ Bp
        C = (Bw * tr.hold[0, ms]) @ Bw.T
        return np.linalg.solve(np.eye(3) + k * C, k * (g.applied - pred))

    # ---- poke --------------------------------------------------------------------------
    def poke(self, hit: Hit, direction, strength: float | None = None) -> np.ndarray:
        """An impulse [N s] at the picked point along `direction` (3,) (the view ray), delivered over
        the next step: mass x POKE_SPEED x strength.  Returns it."""
        with self.lock:
            d = np.asarray(direction, float)
            d = d / max(np.linalg.norm(d), 1e-300)
            k = self.poke_strength if strength is None else float(strength)
            j = k * self.poke_unit(hit.body) * d
            self._stop_explore()
            self._kicks.append((int(hit.body), j, np.asarray(hit.position, float), int(hit.face),
                                np.asarray(hit.bary, float)))
            self._log(f"poke body {hit.body}: {np.linalg.norm(j):.3g} N s")
            self._changed()
            return j

    def poke_unit(self, body: int) -> float:
        """The impulse of a poke of strength 1 on `body` [N s]: mass x POKE_SPEED for a free body;
        POKE_RING x mass x size x omega_1 for an anchored one (it rings at a few % of its size)."""
        m = float(self.masses[body])
        if self.scene.anchored[body]:
            return POKE_RING * m * self.body_sizes[body] * self._omega1[body] * math.sqrt(self.stiffness_scale)
        return POKE_SPEED * m

    def spring_omega(self, body: int) -> float:
        """The grab spring's angular frequency on `body` [rad/s] (its stiffness is mass x this^2)."""
        if self.scene.anchored[body] and self._omega1[body] > 0:
            return self._omega1[body] * math.sqrt(self.stiffness_scale) * self.grab_hz / GRAB_HZ
        return 2.0 * math.pi * self.grab_hz

    def click(self, origin, direction, modifier: str | None = None) -> str:
        """A click along a ray: remove the pin whose marker it passes through ('unpin'), else poke
        the body it hits ('poke'), or pin the hit point with the pin modifier (shift) or the pin
        click tool ('pin'), or nothing ('miss')."""
        with self.lock:
            pid = self.pin_on_ray(origin, direction)
            if pid is not None:
                self.remove_pin(pid)
                return "unpin"
            hit = self.pick(origin, direction)
            if hit is None:
                return "miss"
            if modifier == PIN_MODIFIER or self.click_tool == "pin":
                self.add_pin(hit)
                return "pin"
            self.poke(hit, direction)
            return "poke"

    # ---- pins --------------------------------------------------------------------------
    def pin_on_ray(self, origin, direction) -> int | None:
        """Id of the nearest pin whose marker the ray passes through, or None."""
        if not self.pins:
            return None
        ids = list(self.pins)
        pts = np.array([self.scene.point_positions(c.body, c.points)[0] for c in self.pins.values()])
        dist, t = ray_point_distance(origin, direction, pts)
        ok = (dist <= 1.5 * self.pin_radius) & (t > 0)
        if not ok.any():
            return None
        return ids[int(np.flatnonzero(ok)[np.argmin(t[ok])])]

    def pin_at(self, position, body: int | None = None) -> int:
        """Pin the surface point nearest world `position` (3,) (of `body`, default the nearest body)."""
        with self.lock:
            bodies = range(self.n_bodies) if body is None else [int(body)]
            hit = min((self.nearest(b, position) for b in bodies), key=lambda hd: hd[1])[0]
            return self.add_pin(hit)

    def add_pin(self, hit: Hit) -> int:
        """Pin the picked surface point where it is now (a position constraint); returns its id."""
        with self.lock:
            self._stop_explore()
            c = self.scene.pin(int(hit.body), Points.surface([int(hit.face)], np.asarray(hit.bary, float)[None]))
            pid = self._next_pin
            self._next_pin += 1
            self.pins[pid] = c
            self._log(f"pin body {hit.body} at {np.round(self.scene.point_positions(hit.body, c.points)[0], 3).tolist()}")
            self._changed()
            return pid

    def remove_pin(self, pid: int) -> bool:
        """Release pin `pid`; False when there is none."""
        with self.lock:
            c = self.pins.pop(pid, None)
            if c is None:
                return False
            c.release()
            self._changed()
            return True

    def clear_pins(self) -> None:
        """Remove every pin."""
        with self.lock:
            for pid in list(self.pins):
                self.remove_pin(pid)

    def set_drag_mode(self, mode: str) -> None:
        """'spring' (a mass-scaled spring-damper pulls the point) or 'constraint' (it is dragged
        exactly); a grab in progress switches at the next step."""
        if mode not in DRAG_MODES:
            raise OptionError(f"drag mode must be one of {', '.join(DRAG_MODES)}, got {mode!r}")
        with self.lock:
            self.drag_mode = mode
            for g in self.grabs.values():
                if mode == "spring" and g.constraint is not None:
                    g.constraint.release()
                    g.constraint = None
                if mode == "constraint" and g.handle is not None:
                    g.handle.release()
                    g.handle = None

    def set_click_tool(self, tool: str) -> None:
        """What a plain click does: 'poke' or 'pin' (shift-click always pins)."""
        if tool not in CLICK_TOOLS:
            raise OptionError(f"click tool must be one of {', '.join(CLICK_TOOLS)}, got {tool!r}")
        with self.lock:
            self.click_tool = tool

    # ---- stepping ----------------------------------------------------------------------
    def _step(self, n: int) -> None:
        """n steps of dt; grab forces are updated before each step, a poke is held over one step."""
        if n <= 0:
            return
        s = self.scene
        kicks, self._kicks = self._kicks, []
        dt = self.dt

        def before(scene, k):
            if k == 0:
                for b, j, p, face, w in kicks:        # a poke: its impulse as a force over one step
                    scene.apply_force(b, Points.surface([face], w[None]), j / dt)
            if self.grabs:
                self._update_grabs(dt)

        if kicks or self.grabs:
            s.step_with(n, before)
        else:
            s.step(n)
        self._changed()

    def _stop_explore(self) -> None:
        """Interaction ends the mode explorer: the simulation is drawn again."""
        if self.explore:
            self.explore = False
            self._changed()

    def single_step(self, n: int | None = None) -> None:
        """Advance n steps (default one 1/60 s frame of simulated time), even when paused."""
        with self.lock:
            self._step(self.steps_per_frame if n is None else int(n))

    @property
    def steps_per_frame(self) -> int:
        """Steps in one 1/60 s display frame of simulated time."""
        return max(1, round(1.0 / (60.0 * self.dt)))

    def advance(self, wall_dt: float, budget: float | None = None) -> int:
        """Advance by `wall_dt` seconds of wall time times the time scale, in whole steps of dt (the
        remainder carries over).  At most max_lag of wall time is caught up per call, and stepping
        stops once it has taken `budget` seconds of wall time (default max_lag): a scene that cannot
        keep up runs slower than real time (the stats say how much) instead of piling up lag.
        Returns the steps taken."""
        t0 = time.perf_counter()
        budget = self.max_lag if budget is None else float(budget)
        with self.lock:
            if self.explore:
                self._explore_t += max(float(wall_dt), 0.0) * self.time_scale
                self._changed()
            if self.paused or self.explore or self.waiting or self.finished:
                self._debt = 0.0
                due = 0
            else:
                self._debt += min(max(float(wall_dt), 0.0), self.max_lag) * self.time_scale
                due = int(self._debt / self.dt + 1e-9)
                if self.duration is not None:          # not past the end
                    due = min(due, max(0, int(math.ceil((self.duration - self.scene.time) / self.dt - 1e-9))))
            gen = self.generation
            chunk = max(1, min(due, self._chunk_steps()))
        taken = 0
        while taken < due:
            with self.lock:
                if self.paused or self.explore or self.generation != gen:
                    break
                m = min(chunk, due - taken)
                t1 = time.perf_counter()
                self._step(m)
                self._debt -= m * self.dt
                self._step_cost = (time.perf_counter() - t1) / m
                taken += m
            if time.perf_counter() - t0 > budget:
                break
            if taken < due:
                # Locks are not fair: without a pause the next chunk would take the lock again at
                # once, and a frame, a click or the stats could wait for the whole advance().
                time.sleep(YIELD)
        with self.lock:
            if taken < due and self.generation == gen:
                self._debt = self._debt % self.dt        # behind: drop the whole steps left, do not pile up
            self.stats.add_steps(taken, self.dt)
            self.stats.roll()
            if (self.duration is not None and self.generation == gen and not self.finished
                    and self.scene.time >= self.duration - 0.5 * self.dt):
                self._at_end()
        return taken

    def _at_end(self) -> None:
        """The clock reached `duration`: start again (loop) or hold ("finished")."""
        if self.loop:
            if self.reset():
                self._log("loop: started again")
                return
        self.finished = True
        self._debt = 0.0
        self._log(f"finished at t = {self.scene.time:.2f} s: Reset, or switch Loop on")
        self._changed()

    def set_loop(self, on: bool) -> None:
        """At `duration`, start the scene again (on) or hold it (off); switching it on when the
        scene has finished starts it again at once."""
        with self.lock:
            self.loop = bool(on)
            if self.loop and self.finished:
                self.reset()

    def connected(self, n_clients: int) -> None:
        """A browser connected; `n_clients` are connected now.  The first one after none starts the
        clock (the scene from its start: one that ran or finished unwatched starts again)."""
        with self.lock:
            if n_clients >= 1 and self.waiting:
                if self.scene.time > 0 or self.finished:
                    self.reset()
                self.waiting = False
                self._debt = 0.0
                self._restart_stats()

    def disconnected(self, n_clients: int) -> None:
        """A browser left; `n_clients` are still connected.  With none left the clock waits."""
        with self.lock:
            if n_clients <= 0:
                self.waiting = True
                self._debt = 0.0

    _step_cost = 0.0

    def _chunk_steps(self) -> int:
        """Steps per lock hold: about CHUNK_WALL of wall time at the measured cost of a step."""
        if self._step_cost <= 0:
            return 4
        return max(1, int(CHUNK_WALL / self._step_cost))

    def _restart_stats(self) -> None:
        """Start a new stats window (after a change of pace: pause, time scale, reset)."""
        self.stats.restart()

    def note_frame(self, seconds: float) -> None:
        """Record that a frame went out and took `seconds` to build and send."""
        self.stats.add_frame(seconds)

    # ---- sound ---------------------------------------------------------------------------
    def _attach_sound(self, scene) -> None:
        from .audio import LIVE_RATE

        if self.sound_on and scene.sound is None:
            scene.enable_sound(rate=LIVE_RATE)
        elif not self.sound_on:
            scene.sound = None

    def set_sound(self, on: bool) -> None:
        """Synthesize the bodies' sound from now on (on), or stop (off: nothing is computed)."""
        with self.lock:
            self.sound_on = bool(on)
            self._attach_sound(self.scene)

    def set_volume(self, volume: float) -> None:
        """The live sound's volume, 0 (silent) .. 1 (the loudest sound so far at 90 % of full scale)."""
        if not (0.0 <= volume <= 1.0):
            raise OptionError(f"volume must be in 0..1, got {volume}")
        with self.lock:
            self.volume = float(volume)

    def take_audio(self) -> tuple[int, np.ndarray]:
        """(rate [Hz], samples (n,) [Pa]): the sound made since the last call, handed over (the
        scene keeps none of it); no samples when sound is off."""
        with self.lock:
            snd = self.scene.sound
            if snd is None:
                from .audio import LIVE_RATE

                return LIVE_RATE, np.zeros(0)
            return snd.rate, snd.drain()

    # ---- transport and parameters ------------------------------------------------------
    def set_paused(self, paused: bool) -> None:
        """Pause or resume the simulation clock (grabs stay; they act again on resume)."""
        with self.lock:
            self.paused = bool(paused)
            self._debt = 0.0
            self._restart_stats()

    def reset(self) -> bool:
        """Rebuild the scene from its source (a scene file is read again).  On an error (say the
        file was edited and is now wrong) the running scene is kept, `last_error` says why, and
        False is returned.  Parameters (pause, time scale, gravity switch, grab stiffness, material
        scales, active modes, display) stay."""
        try:
            scene = self._build()
        except Exception as exc:  # noqa: BLE001 - report any failure to build, keep running
            with self.lock:
                self.last_error = f"reset failed, kept the running scene: {exc}"
                self._log(self.last_error)
            return False
        with self.lock:
            self._install(scene)
            self.finished = False
            self.last_error = None
            self._log("reset")
            return True

    def set_time_scale(self, s: float) -> None:
        """Simulated seconds per wall second (slow motion below 1)."""
        if not (s > 0 and math.isfinite(s)):
            raise OptionError(f"time scale must be > 0, got {s}")
        with self.lock:
            self.time_scale = float(s)
            self._restart_stats()

    def set_gravity(self, on: bool) -> None:
        """Switch the scene's gravity off (weightless) or back on."""
        if on and not self.gravity_available:
            raise OptionError("this scene has no gravity to switch on (a free model is shown weightless: it "
                              "would fall away; give it fixed nodes to make it anchored, or a scene with a ground)")
        with self.lock:
            self.gravity_on = bool(on)
            self.scene.set_gravity(self._gravity if on else np.zeros(3))

    def set_grab_stiffness(self, hz: float) -> None:
        """Natural frequency [Hz] of a grabbed body on the grab spring (> 0)."""
        if not (hz > 0 and math.isfinite(hz)):
            raise OptionError(f"grab stiffness must be > 0 Hz, got {hz}")
        with self.lock:
            self.grab_hz = float(hz)

    def set_poke_strength(self, s: float) -> None:
        """Poke impulse in units of mass x POKE_SPEED (>= 0)."""
        if not (s >= 0 and math.isfinite(s)):
            raise OptionError(f"poke strength must be >= 0, got {s}")
        with self.lock:
            self.poke_strength = float(s)

    def set_stiffness_scale(self, s: float) -> None:
        """Scale every body's modal stiffness (frequencies by sqrt(s)); s > 0.  Kept over resets."""
        if not (s > 0 and math.isfinite(s)):
            raise OptionError(f"stiffness scale must be > 0, got {s}")
        with self.lock:
            self.stiffness_scale = float(s)
            self._apply_params(self.scene)
            self._changed()

    def set_damping_scale(self, s: float) -> None:
        """Scale every body's Rayleigh damping (both coefficients, from the scene's own) by s >= 0."""
        if not (s >= 0 and math.isfinite(s)):
            raise OptionError(f"damping scale must be >= 0, got {s}")
        with self.lock:
            self.damping_scale = float(s)
            self._apply_params(self.scene)
            self._changed()

    @property
    def damping(self) -> tuple[float, float]:
        """Body 0's Rayleigh damping (alpha_K, alpha_M) before the damping scale."""
        return tuple(self._damping0[0])

    def set_damping(self, alpha_k: float, alpha_m: float) -> None:
        """Every body's Rayleigh damping C = alpha_k K + alpha_m M (both >= 0; the damping scale
        multiplies it).  Kept over resets."""
        if not (alpha_k >= 0 and alpha_m >= 0 and math.isfinite(alpha_k) and math.isfinite(alpha_m)):
            raise OptionError(f"Rayleigh damping must be finite and >= 0, got {alpha_k}, {alpha_m}")
        with self.lock:
            self._damping = (float(alpha_k), float(alpha_m))
            self._damping0 = [self._damping] * self.n_bodies
            self._apply_params(self.scene)
            self._changed()

    def set_n_active_modes(self, k: int | None) -> None:
        """Simulate only the k lowest modes of every body (those with fewer keep all theirs; the
        others are held at rest); None: all.  1 <= k <= the most modes of any body.  Kept over resets."""
        top = max(self.n_modes) if self.n_modes else 0
        if k is not None:
            try:
                kk = int(k)
            except (TypeError, ValueError):
                kk = 0
            if not (1 <= kk <= top) or kk != k:
                raise OptionError(f"active modes must be an integer in 1..{top}, got {k!r}")
            k = kk
        with self.lock:
            self.n_active_modes = k
            self._apply_params(self.scene)
            self._changed()

    @property
    def warping(self) -> bool:
        """Whether every body deforms by modal warping now (the panel's checkbox)."""
        return all(self.scene.warp(b) for b in range(self.n_bodies))

    def set_warp(self, on: bool) -> None:
        """Switch modal warping of every body on or off (runtime/warp.py: bent and twisted shapes
        keep their lengths); the modal state is kept, so the drawn shape changes at once.  Kept
        over resets."""
        if not isinstance(on, (bool, np.bool_)):
            raise OptionError(f"warp must be true or false, got {on!r}")
        with self.lock:
            self.warp = bool(on)
            self._apply_params(self.scene)
            self._changed()

    # ---- display and mode explorer -----------------------------------------------------
    def set_display(self, *, surface: bool | None = None, tets: bool | None = None,
                    color_by_displacement: bool | None = None) -> None:
        """Show or hide the render surfaces / the tet meshes; colour the surfaces by displacement."""
        with self.lock:
            if surface is not None:
                self.show_surface = bool(surface)
            if tets is not None:
                self.show_tets = bool(tets)
            if color_by_displacement is not None:
                self.color_by_displacement = bool(color_by_displacement)
            self._changed()

    def set_explore(self, on: bool, mode: int | None = None, amplitude: float | None = None,
                    body: int | None = None) -> None:
        """Show mode `mode` (0-based) of `body` oscillating at its frequency instead of the
        simulation (which waits meanwhile).  amplitude: its largest render-vertex displacement as
        a fraction of the body's size."""
        with self.lock:
            if body is not None:
                b = int(body)
                if not 0 <= b < self.n_bodies:
                    raise OptionError(f"body must be in 0..{self.n_bodies - 1}, got {body}")
                self.explore_body = b
                self.explore_mode = min(self.explore_mode, max(self.n_modes[b] - 1, 0))
            n = self.n_modes[self.explore_body]
            if on and n < 1:
                raise OptionError(f"body {self.explore_body} has no elastic modes to show")
            if mode is not None:
                mode = int(mode)
                if not 0 <= mode < n:
                    raise OptionError(f"mode must be in 1..{n}, got {mode + 1}")
                self.explore_mode = mode
            if amplitude is not None:
                if not (amplitude >= 0 and math.isfinite(amplitude)):
                    raise OptionError(f"amplitude must be >= 0, got {amplitude}")
                self.explore_amplitude = float(amplitude)
            if on and not self.explore:
                self._explore_t = 0.0
            self.explore = bool(on)
            self._changed()

    def mode_frequency_hz(self, mode: int | None = None, body: int | None = None) -> float:
        """Undamped frequency of a mode of a body at the current stiffness scale [Hz]."""
        b = self.explore_body if body is None else int(body)
        m = self.explore_mode if mode is None else int(mode)
        lam = float(self.scene.bodies.bodies[b].eigenvalues[m])
        return math.sqrt(max(lam, 0.0)) / (2.0 * math.pi)

    def _mode_vertices(self) -> np.ndarray:
        """(n_render, 3) float32 world surface of the explored body showing its mode now."""
        s, b = self.scene, self.explore_body
        body = s.bodies.bodies[b]
        shape = body.render_basis[:, :, self.explore_mode]
        peak = float(np.linalg.norm(shape, axis=1).max()) or 1.0
        a = self.explore_amplitude * self.body_sizes[b] / peak
        w = a * math.sin(2.0 * math.pi * self.mode_frequency_hz() * self._explore_t)
        R = quat.to_matrix(s.state.orientation[b])
        u = w * shape
        if body.warp:                     # the mode drawn through the warp, as the simulation draws it
            from ..runtime.warp import warp

            u = warp(u, w * body.point_rot[:body.n_render, :, self.explore_mode])
        return ((body.render_rest + u) @ R.T + s.state.position[b]).astype(np.float32)

    # ---- drawing and stats -------------------------------------------------------------
    def frame(self) -> Frame:
        """Snapshot of what to draw now."""
        with self.lock:
            s = self.scene
            verts = [s.vertices(b).astype(np.float32) for b in range(self.n_bodies)]
            if self.explore:
                verts[self.explore_body] = self._mode_vertices()
            grabs = [(g.point.position(verts[g.body].astype(np.float64), self._faces[g.body]), g.applied.copy())
                     for g in self.grabs.values()]
            pins = [(pid, s.point_positions(c.body, c.points)[0]) for pid, c in self.pins.items()]
            disp = nodes = None
            if self.color_by_displacement:
                disp = []
                for b, body in enumerate(s.bodies.bodies):
                    R = quat.to_matrix(s.state.orientation[b])
                    rigid = body.render_rest @ R.T + s.state.position[b]
                    disp.append(np.linalg.norm(verts[b] - rigid, axis=1).astype(np.float32))
            if self.show_tets:
                nodes = [s.positions(b).astype(np.float32) for b in range(self.n_bodies)]
            return Frame(verts, grabs, s.time, self._serial, self.generation, pins, disp, nodes)

    def describe(self) -> dict:
        """Parameters and live figures, JSON-ready (the stats panel and tests read it)."""
        with self.lock:
            s, st = self.scene, self.stats
            e = s.energies()
            kin, ela, pot = (float(np.sum(e[k])) for k in ("kinetic", "elastic", "potential"))
            return {
                "source": self.source, "n_bodies": self.n_bodies, "sim_time": s.time, "steps": s.n_steps,
                "dt": self.dt, "paused": self.paused, "time_scale": self.time_scale,
                "waiting": self.waiting, "finished": self.finished, "duration": self.duration, "loop": self.loop,
                "gravity": self.gravity_on and self.gravity_available,
                "grab_hz": self.grab_hz, "poke_strength": self.poke_strength, "n_grabs": len(self.grabs),
                "drag_mode": self.drag_mode, "click_tool": self.click_tool, "n_pins": len(self.pins),
                "stiffness_scale": self.stiffness_scale, "damping_scale": self.damping_scale,
                "warp": self.warping, "n_warped": sum(s.warp(b) for b in range(self.n_bodies)),
                "n_active_modes": (max(self.n_modes) if self.n_active_modes is None else self.n_active_modes),
                "n_modes": max(self.n_modes), "n_constraints": len(s.constraints), "n_drags": len(self.grabs),
                "explore": self.explore, "explore_body": self.explore_body, "explore_mode": self.explore_mode,
                "n_anchored": int(np.sum(s.anchored)),
                "contacts": int(s.contact_count), "steps_per_s": st.steps_per_s,
                "real_time_factor": st.real_time_factor, "frames_per_s": st.frames_per_s, "frame_ms": st.frame_ms,
                "kinetic": kin, "elastic": ela, "potential": pot, "energy": kin + ela + pot,
                "sound": self.sound_on, "volume": self.volume,
                "error": self.last_error,
            }
