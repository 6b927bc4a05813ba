"""ViewerController: everything the viewer does, without a browser.

The viser callbacks (see :mod:`modaldef.viewer.server`) only translate events into calls of
this object's methods, so tests drive drag, pin, poke, release and every GUI parameter by
calling them directly.  The controller owns the interaction state (drags, pins, parameters,
the mode explorer) and a :class:`~modaldef.viewer.sim_adapter.SimAdapter`; one lock makes it
safe to call from viser's callback threads, the simulation thread and the frame thread.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import OptionError
from ..model import ModalModel
from .picking import SurfacePoint, nearest_surface_point, ray_point_distance, ray_triangles, vertex_faces
from .sim_adapter import SimAdapter

DRAG_MODES = ("constraint", "spring")
CLICK_TOOLS = ("poke", "pin")
PIN_MODIFIER = "shift"
DRAG_TAU = 0.02  # [s] pointer events come at ~20 Hz: the drag target glides between them
CHUNK = 0.004  # [s] of simulated time between drag-target updates


@dataclass
class Pin:
    """A pinned surface point held at `position` (3,); `handle` is the simulation's constraint."""

    pin_id: int
    point: SurfacePoint
    position: np.ndarray
    handle: int


@dataclass
class Drag:
    """One client's drag: the grabbed point, the pointer offset and the simulation handle."""

    point: SurfacePoint
    offset: np.ndarray  # grabbed point minus the pointer position at the start
    handle: int
    mode: str
    target: np.ndarray  # where the pointer asks the point to be
    applied: np.ndarray  # the target in the simulation: follows `target`, smoothed over DRAG_TAU


@dataclass
class Frame:
    """What one drawn frame needs: positions and whatever overlays are on."""

    render_positions: np.ndarray  # (n_render_vertices, 3) float32
    displacement: np.ndarray | None  # (n_render_vertices,) float32 [m] when colouring is on
    node_positions: np.ndarray | None  # (n_nodes, 3) float32 when the tet mesh is shown
    pins: list[tuple[int, np.ndarray]]  # (pin id, position (3,))
    drag_targets: list[np.ndarray]
    sim_time: float
    serial: int  # increases whenever the drawn state changed


@dataclass
class Stats:
    """Live figures shown in the stats panel."""

    steps_per_s: float = 0.0
    real_time_factor: float = 0.0
    frame_ms: float = 0.0
    frames_per_s: float = 0.0
    energy: float = 0.0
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


class ViewerController:
    """Interaction logic over one model.

    model: a ModalModel; dt [s]: fixed simulation step; max_lag [s]: the most wall time the
    simulation catches up in one go (beyond it, it falls behind real time instead of stalling).
    """

    def __init__(self, model: ModalModel, dt: float = 1e-3, max_lag: float = 0.05):
        if not (dt > 0 and math.isfinite(dt)):
            raise OptionError(f"--dt must be a positive number of seconds, got {dt}")
        if model.n_modes < 1:
            raise OptionError("the model has no elastic modes to simulate")
        self.model = model
        self.sim = SimAdapter(model, dt)
        self.dt = float(dt)
        self.max_lag = float(max_lag)
        self.lock = threading.RLock()
        self._faces = np.asarray(model.render_faces, np.int64)
        self._vert_faces = vertex_faces(self._faces, model.n_render_vertices)
        self._rest32 = np.asarray(model.render_vertices, np.float32)
        lo, hi = model.render_vertices.min(0), model.render_vertices.max(0)
        self.size = float(np.linalg.norm(hi - lo)) or 1.0
        self.center = 0.5 * (lo + hi)
        self.pin_radius = 0.012 * self.size
        omega1 = math.sqrt(max(float(model.eigenvalues[0]), 1e-12))
        mass = float(model.mass) if model.mass > 0 else 1.0
        # Reference magnitudes: a poke of strength 1 rings the object at a few % of its size,
        # a spring of factor 1 is about as stiff as the first mode seen from one point.
        self.poke_unit = 0.02 * mass * self.size * omega1  # [N s]
        self.spring_unit = mass * omega1 ** 2  # [N/m]
        self._basis_render = None  # lazily built for the mode explorer
        # Parameters (what the GUI shows).
        self.paused = False
        self.time_scale = 1.0
        self.drag_mode = "constraint"
        self.click_tool = "poke"
        self.poke_strength = 1.0
        self.spring_factor = 1.0
        self.show_surface = True
        self.show_tets = False
        self.color_by_displacement = False
        self.explore = False
        self.explore_mode = 0
        self.explore_amplitude = 0.05
        self._stiffness_scale = 1.0
        self._damping = (float(model.damping[0]), float(model.damping[1]))
        self._n_active_modes = model.n_modes
        self._gravity = False
        # Interaction state.
        self.pins: dict[int, Pin] = {}
        self.drags: dict[int, Drag] = {}
        self._next_pin = 1
        self._debt = 0.0
        self._explore_t = 0.0
        self._serial = 0
        self.stats = Stats()
        self.events: list[str] = []  # last few interaction messages, newest last

    # ---- helpers -----------------------------------------------------------------------
    def _changed(self) -> None:
        self._serial += 1

    def _log(self, msg: str) -> None:
        self.events = (self.events + [msg])[-8:]

    def _stop_explore(self) -> None:
        if self.explore:
            self.explore = False
            self._changed()

    def current_render_positions(self) -> np.ndarray:
        """(n_render_vertices, 3) float64 simulated positions (the picking surface)."""
        return np.asarray(self.sim.render_positions(), np.float64)

    def pick_ray(self, origin, direction) -> tuple[SurfacePoint, np.ndarray] | None:
        """The surface point a ray hits first and its position, or None."""
        pos = self.current_render_positions()
        hit = ray_triangles(origin, direction, pos, self._faces)
        if hit is None:
            return None
        face, _, bary = hit
        sp = SurfacePoint(face, bary)
        return sp, sp.position(pos, self._faces)

    def pick_point(self, p) -> tuple[SurfacePoint, np.ndarray, float]:
        """The surface point nearest `p` (3,), its position and distance."""
        pos = self.current_render_positions()
        sp, dist = nearest_surface_point(p, pos, self._faces, self._vert_faces)
        return sp, sp.position(pos, self._faces), dist

    # ---- drag --------------------------------------------------------------------------
    def drag_start(self, hit_position, pointer_position=None, client: int = 0) -> bool:
        """Grab the surface point nearest `hit_position` (3,); the pointer is at `pointer_position`.

        In 'constraint' mode the point then follows the pointer exactly; in 'spring' mode a spring
        pulls it.  Returns False when nothing is near enough to grab.
        """
        with self.lock:
            self._stop_explore()
            self.drag_end(client)
            sp, pos, dist = self.pick_point(hit_position)
            if dist > 0.1 * self.size:
                return False
            pointer = np.asarray(pointer_position if pointer_position is not None else hit_position, np.float64)
            offset = pos - pointer
            if self.drag_mode == "spring":
                handle = self.sim.add_spring(sp, pos, self.spring_factor * self.spring_unit)
            else:
                handle = self.sim.add_constraint(sp, pos, "drag")
            self.drags[client] = Drag(sp, offset, handle, self.drag_mode, pos.copy(), pos.copy())
            self._log(f"drag ({self.drag_mode}) at {np.round(pos, 3).tolist()}")
            self._changed()
            return True

    def drag_update(self, pointer_position, client: int = 0) -> None:
        """Move the grabbed point's target with the pointer (3,)."""
        with self.lock:
            d = self.drags.get(client)
            if d is None:
                return
            d.target = np.asarray(pointer_position, np.float64) + d.offset
            self._changed()

    def drag_end(self, client: int = 0) -> None:
        """Release the grabbed point: the object rings down from where it was held."""
        with self.lock:
            d = self.drags.pop(client, None)
            if d is not None:
                self.sim.release(d.handle)
                self._changed()

    # ---- click: pin, unpin, poke -------------------------------------------------------
    def click(self, ray_origin, ray_direction, modifier: str | None = None) -> str:
        """A click along a ray: remove the pin it hits, else pin (modifier or pin tool) or poke.

        Returns what happened: 'unpin', 'pin', 'poke' or 'miss'.
        """
        with self.lock:
            pid = self.pin_on_ray(ray_origin, ray_direction)
            if pid is not None:
                self.remove_pin(pid)
                return "unpin"
            hit = self.pick_ray(ray_origin, ray_direction)
            if hit is None:
                return "miss"
            sp, _ = hit
            if modifier == PIN_MODIFIER or self.click_tool == "pin":
                self.pin(sp)
                return "pin"
            self.poke(sp, ray_direction)
            return "poke"

    def pin_on_ray(self, ray_origin, ray_direction) -> int | None:
        """Id of the nearest pin within its marker radius of the ray, or None."""
        if not self.pins:
            return None
        ids = list(self.pins)
        pts = np.array([self.pins[i].position for i in ids])
        dist, t = ray_point_distance(ray_origin, ray_direction, pts)
        ok = (dist <= 1.5 * self.pin_radius) & (t > 0)
        if not ok.any():
            return None
        j = np.flatnonzero(ok)[np.argmin(t[ok])]
        return ids[j]

    def pin(self, point: SurfacePoint) -> int:
        """Pin a surface point where it is now; returns the pin id."""
        with self.lock:
            self._stop_explore()
            pos = point.position(self.current_render_positions(), self._faces)
            handle = self.sim.add_constraint(point, pos, "pin")
            pid = self._next_pin
            self._next_pin += 1
            self.pins[pid] = Pin(pid, point, pos, handle)
            self._log(f"pin {pid} at {np.round(pos, 3).tolist()}")
            self._changed()
            return pid

    def pin_at(self, position) -> int:
        """Pin the surface point nearest `position` (3,)."""
        with self.lock:
            sp, _, _ = self.pick_point(position)
            return self.pin(sp)

    def remove_pin(self, pin_id: int) -> bool:
        """Remove a pin; False if there is no such pin."""
        with self.lock:
            p = self.pins.pop(pin_id, None)
            if p is None:
                return False
            self.sim.release(p.handle)
            self._log(f"unpin {pin_id}")
            self._changed()
            return True

    def clear_pins(self) -> None:
        """Remove every pin."""
        with self.lock:
            for pid in list(self.pins):
                self.remove_pin(pid)

    def poke(self, point: SurfacePoint, direction, strength: float | None = None) -> np.ndarray:
        """Apply an impulse at a surface point along `direction` (3,) (the view ray); returns it [N s]."""
        with self.lock:
            self._stop_explore()
            d = np.asarray(direction, np.float64)
            d = d / max(np.linalg.norm(d), 1e-300)
            j = (self.poke_strength if strength is None else strength) * self.poke_unit * d
            self.sim.apply_impulse(point, j)
            self._log(f"poke {np.linalg.norm(j):.3g} N s")
            self._changed()
            return j

    # ---- transport ---------------------------------------------------------------------
    def reset(self) -> None:
        """Back to rest: no drags, no pins, zero motion (parameters are kept)."""
        with self.lock:
            self.drags.clear()
            self.pins.clear()
            self.sim.reset()
            self._apply_params()
            self._debt = 0.0
            self._log("reset")
            self._changed()

    def set_paused(self, paused: bool) -> None:
        """Pause or resume the simulation clock."""
        with self.lock:
            self.paused = bool(paused)
            self._debt = 0.0

    @property
    def steps_per_frame(self) -> int:
        """Sub-steps in one 1/60 s display frame of simulated time."""
        return max(1, round(1.0 / (60.0 * self.dt)))

    def single_step(self, n: int | None = None) -> None:
        """Advance n steps (default: one 1/60 s frame of simulated time), even when paused."""
        with self.lock:
            self._step(self.steps_per_frame if n is None else int(n))
            self._changed()

    def _step(self, n: int) -> None:
        """n sub-steps; drag targets glide towards the pointer between chunks of CHUNK seconds."""
        if not self.drags:
            self.sim.step(n)
            return
        chunk = max(1, round(CHUNK / self.dt))
        a = 1.0 - math.exp(-chunk * self.dt / DRAG_TAU)
        while n > 0:
            m = min(chunk, n)
            for d in self.drags.values():
                d.applied = d.applied + a * (d.target - d.applied)
                self.sim.move(d.handle, d.applied)
            self.sim.step(m)
            n -= m

    def advance(self, wall_dt: float) -> int:
        """Advance the simulation by `wall_dt` seconds of wall time times the time scale.

        Fixed-dt sub-steps; the remainder carries over to the next call.  Returns steps taken.
        """
        with self.lock:
            st = self.stats
            if self.explore:
                self._explore_t += wall_dt * self.time_scale
                self._changed()
            n = 0
            if not self.paused and not self.explore:
                lag = min(wall_dt, self.max_lag) * self.time_scale
                self._debt += lag
                n = int(self._debt / self.dt + 1e-9)
                if n > 0:
                    self._step(n)
                    self._debt -= n * self.dt
                    self._changed()
            st.add_steps(n, self.dt)
        if st.roll():
            st.energy = self.sim.energy()
        return n

    def note_frame(self, seconds: float) -> None:
        """Record that a frame went out and took `seconds` to build and queue."""
        self.stats.add_frame(seconds)

    # ---- parameters --------------------------------------------------------------------
    def _apply_params(self) -> None:
        """Push the parameters that live in the simulation (after a reset)."""
        self.sim.stiffness_scale = self._stiffness_scale
        self.sim.damping = self._damping
        self.sim.n_active_modes = self._n_active_modes
        self.sim.gravity = self._gravity

    @property
    def stiffness_scale(self) -> float:
        return self._stiffness_scale

    def set_stiffness_scale(self, s: float) -> None:
        """Scale every modal stiffness (frequencies scale by sqrt(s)); s > 0."""
        if not (s > 0 and math.isfinite(s)):
            raise OptionError(f"stiffness scale must be > 0, got {s}")
        with self.lock:
            self._stiffness_scale = float(s)
            self.sim.stiffness_scale = self._stiffness_scale

    @property
    def damping(self) -> tuple[float, float]:
        return self._damping

    def set_damping(self, alpha_k: float, alpha_m: float) -> None:
        """Rayleigh damping C = alpha_k K + alpha_m M (both >= 0)."""
        if not (alpha_k >= 0 and alpha_m >= 0 and math.isfinite(alpha_k) and math.isfinite(alpha_m)):
            raise OptionError(f"Rayleigh damping must be finite and >= 0, got {alpha_k}, {alpha_m}")
        with self.lock:
            self._damping = (float(alpha_k), float(alpha_m))
            self.sim.damping = self._damping

    @property
    def n_active_modes(self) -> int:
        return self._n_active_modes

    def set_n_active_modes(self, k: int) -> None:
        """Simulate only the k lowest modes (1 <= k <= n_modes)."""
        k = int(k)
        if not 1 <= k <= self.model.n_modes:
            raise OptionError(f"active modes must be in 1..{self.model.n_modes}, got {k}")
        with self.lock:
            self._n_active_modes = k
            self.sim.n_active_modes = k
            self._changed()

    def set_time_scale(self, s: float) -> None:
        """Simulated seconds per wall-clock second (slow motion < 1)."""
        if not (s > 0 and math.isfinite(s)):
            raise OptionError(f"time scale must be > 0, got {s}")
        with self.lock:
            self.time_scale = float(s)

    @property
    def gravity(self) -> bool:
        return self._gravity

    @property
    def gravity_available(self) -> bool:
        """Gravity only sags anchored objects; a free body would fall away."""
        return not self.model.is_free

    def set_gravity(self, on: bool) -> None:
        """Gravity on or off (anchored objects only)."""
        with self.lock:
            if on and not self.gravity_available:
                raise OptionError("gravity needs an anchored object (this model has no fixed nodes)")
            self._gravity = bool(on)
            self.sim.gravity = self._gravity

    def set_drag_mode(self, mode: str) -> None:
        """'constraint' (the point follows the pointer) or 'spring' (a spring pulls it)."""
        if mode not in DRAG_MODES:
            raise OptionError(f"drag mode must be one of {', '.join(DRAG_MODES)}, got {mode!r}")
        with self.lock:
            self.drag_mode = mode

    def set_click_tool(self, tool: str) -> None:
        """What a plain click does: 'poke' or 'pin' (shift-click always pins)."""
        if tool not in CLICK_TOOLS:
            raise OptionError(f"click tool must be one of {', '.join(CLICK_TOOLS)}, got {tool!r}")
        with self.lock:
            self.click_tool = tool

    def set_poke_strength(self, s: float) -> None:
        """Poke impulse in units of `poke_unit` (>= 0)."""
        if not (s >= 0 and math.isfinite(s)):
            raise OptionError(f"poke strength must be >= 0, got {s}")
        self.poke_strength = float(s)

    def set_spring_factor(self, f: float) -> None:
        """Drag-spring stiffness in units of `spring_unit` (> 0); applies to the next drag."""
        if not (f > 0 and math.isfinite(f)):
            raise OptionError(f"spring factor must be > 0, got {f}")
        self.spring_factor = float(f)

    def set_display(self, *, surface: bool | None = None, tets: bool | None = None,
                    color_by_displacement: bool | None = None) -> None:
        """Show or hide the render surface / the tet mesh; colour the surface by displacement."""
        with self.lock:
            if surface is not None:
                self.show_surface = bool(surface)
            if tets is not None:
                self.show_tets = bool(tets)
            if color_by_displacement is not None:
                self.color_by_displacement = bool(color_by_displacement)
            self._changed()

    # ---- mode explorer -----------------------------------------------------------------
    def set_explore(self, on: bool, mode: int | None = None, amplitude: float | None = None) -> None:
        """Show mode `mode` (0-based) oscillating at its frequency instead of the simulation.

        amplitude: largest render-vertex displacement as a fraction of the object's size.
        """
        with self.lock:
            if mode is not None:
                mode = int(mode)
                if not 0 <= mode < self.model.n_modes:
                    raise OptionError(f"mode must be in 1..{self.model.n_modes}, got {mode + 1}")
                self.explore_mode = mode
            if amplitude is not None:
                if not (amplitude >= 0 and math.isfinite(amplitude)):
                    raise OptionError(f"amplitude must be >= 0, got {amplitude}")
                self.explore_amplitude = float(amplitude)
            if on and not self.explore:
                self._explore_t = 0.0
            self.explore = bool(on)
            self._changed()

    def mode_frequency_hz(self, mode: int | None = None) -> float:
        """Frequency of a mode at the current stiffness scale [Hz]."""
        m = self.explore_mode if mode is None else int(mode)
        return float(self.model.frequencies_hz[m]) * math.sqrt(self.stiffness_scale)

    def _mode_positions(self) -> np.ndarray:
        if self._basis_render is None:
            self._basis_render = self.model.render_basis(np.float32).reshape(-1, 3, self.model.n_modes)
        shape = self._basis_render[:, :, self.explore_mode]
        peak = float(np.linalg.norm(shape, axis=1).max()) or 1.0
        a = self.explore_amplitude * self.size / peak
        s = math.sin(2 * math.pi * self.mode_frequency_hz() * self._explore_t)
        return self._rest32 + np.float32(a * s) * shape

    # ---- drawing -----------------------------------------------------------------------
    def frame(self) -> Frame:
        """Snapshot of what to draw now."""
        with self.lock:
            pos = self._mode_positions() if self.explore else self.sim.render_positions()
            disp = np.linalg.norm(pos - self._rest32, axis=1) if self.color_by_displacement else None
            nodes = None
            if self.show_tets:
                nodes = np.asarray(self.sim.node_positions(), np.float32)
            pins = [(p.pin_id, p.position.copy()) for p in self.pins.values()]
            targets = [d.target.copy() for d in self.drags.values()]
            return Frame(pos, disp, nodes, pins, targets, self.sim.time, self._serial)

    def describe(self) -> dict:
        """The parameters and live figures, JSON-ready (the stats panel and tests read it)."""
        with self.lock:
            st = self.stats
            return {
                "sim_time": self.sim.time, "steps": self.sim.steps, "dt": self.dt, "paused": self.paused,
                "time_scale": self.time_scale, "stiffness_scale": self.stiffness_scale,
                "damping": list(self.damping), "n_active_modes": self.n_active_modes, "n_modes": self.model.n_modes,
                "gravity": self.gravity, "drag_mode": self.drag_mode, "click_tool": self.click_tool,
                "n_pins": len(self.pins), "n_drags": len(self.drags), "n_constraints": self.sim.n_constraints,
                "steps_per_s": st.steps_per_s, "real_time_factor": st.real_time_factor,
                "frame_ms": st.frame_ms, "frames_per_s": st.frames_per_s, "energy": st.energy,
                "explore": self.explore, "explore_mode": self.explore_mode,
            }
