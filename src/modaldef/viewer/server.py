"""The browser viewer: a viser server bound to a :class:`ViewerController`.

Three loops run side by side: viser's own server thread (events in, messages out), a
simulation thread that advances the controller in real time at a fixed dt with sub-steps,
and a frame thread that pushes the latest vertex positions to the browser at `fps`.  The
callbacks below only translate viser events into controller calls.

>>> with Viewer(model, port=0) as v:   # doctest: +SKIP
...     print(v.url)
"""
from __future__ import annotations

import math
import time

import numpy as np

from ..model import ModalModel
from .controller import DRAG_MODES, PIN_MODIFIER, ViewerController
from .drawing import colormap, coloured_mesh_glb, tet_edges
from .serving import ViserApp

SURFACE_COLOR = (235, 150, 90)
TET_COLOR = (40, 90, 160)
TARGET_COLOR = (40, 200, 90)


class Viewer(ViserApp):
    """Serve one model in the browser; a handle over the running viewer.

    model: the ModalModel.  host / port: where to listen (127.0.0.1 by default; port 0 picks a
    free one; a busy port moves to the next free one).  dt [s]: simulation step; fps: vertex
    updates sent per second at most; title: page title; shadows / ground: cast shadows, draw a
    ground grid (both cost fill rate: software WebGL draws much faster without them).
    `start()` (or a `with` block) starts it, `stop()` stops it; `controller` is the interaction
    logic the browser callbacks drive.
    """

    def __init__(self, model: ModalModel, *, host: str = "127.0.0.1", port: int = 8080, dt: float = 1e-3,
                 fps: float = 60.0, title: str = "modaldef", shadows: bool = True, ground: bool = True):
        self._init_serving(host, port, fps)
        self.model = model
        self.controller = ViewerController(model, dt=dt)
        self.title = title
        self.shadows, self.ground = bool(shadows), bool(ground)
        self._edges = tet_edges(model.tets)
        self._pin_nodes: dict[int, object] = {}
        self._target_nodes: list = []
        self._shown: dict[str, object] = {}
        self._glb_t = 0.0
        self.frames_sent = 0  # vertex updates (or coloured GLBs) handed to viser
        self._mesh_pos = self._glb_pos = self._tet_pos = None
        self._still_tol = 1e-5 * self.controller.size
        self.fixed_points = None

    def _build(self) -> None:
        self._build_scene()
        self._build_gui()

    # ---- loops -------------------------------------------------------------------------
    def _sim_loop(self) -> None:
        """Real time at a fixed dt: each tick takes as many sub-steps as the wall clock asks."""
        tick = 1.0 / 250.0
        last = time.perf_counter()
        while not self._stop.is_set():
            now = time.perf_counter()
            self.controller.advance(now - last)
            last = now
            rest = tick - (time.perf_counter() - now)
            if rest > 0:
                self._stop.wait(rest)

    # ---- scene -------------------------------------------------------------------------
    def _build_scene(self) -> None:
        s = self.server
        m, c = self.model, self.controller
        s.scene.set_up_direction("+z")
        lo = m.render_vertices.min(0)
        center, size = c.center, c.size
        s.initial_camera.fov = math.radians(45.0)
        s.initial_camera.look_at = tuple(float(v) for v in center)
        s.initial_camera.position = tuple(float(v) for v in center + size * np.array([0.55, -1.45, 0.3]))
        if self.ground:
            s.scene.add_grid("/ground", width=3 * size, height=3 * size, cell_size=size / 20,
                             section_size=size / 4,
                             position=(float(center[0]), float(center[1]), float(lo[2])),
                             shadow_opacity=0.2 if self.shadows else 0.0)
        self.mesh = s.scene.add_mesh_simple("/object/surface", m.render_vertices.astype(np.float32),
                                            m.render_faces.astype(np.uint32), color=SURFACE_COLOR,
                                            side="double", flat_shading=False, cast_shadow=self.shadows,
                                            receive_shadow=self.shadows)
        self._bind_pointer(self.mesh)
        self.coloured = None
        self.tet_lines = s.scene.add_line_segments(
            "/object/tets", m.rest_positions[self._edges].astype(np.float32), colors=TET_COLOR,
            thickness=1.5, thickness_units="screen", visible=False)
        if len(m.fixed_nodes):  # shown with the tet mesh
            self.fixed_points = s.scene.add_point_cloud(
                "/object/fixed", m.rest_positions[m.fixed_nodes].astype(np.float32), colors=(60, 60, 60),
                point_size=0.012 * size, point_shape="circle", precision="float32", visible=False)
        self._shown = {"surface": True, "tets": False, "colour": False, "fixed": False}

    def _bind_pointer(self, node) -> None:
        """Clicks and drags on a drawn surface go to the controller."""
        c = self.controller

        @node.on_click
        def _(event) -> None:
            c.click(event.ray_origin, event.ray_direction, None)

        @node.on_click(modifier=PIN_MODIFIER)
        def _(event) -> None:
            c.click(event.ray_origin, event.ray_direction, PIN_MODIFIER)

        @node.on_drag("left")
        async def _(event) -> None:
            # async: runs in order on viser's loop, so start always precedes its updates.
            if event.phase == "start":
                c.drag_start(event.start_position, event.end_position, client=event.client_id)
            elif event.phase == "update":
                c.drag_update(event.end_position, client=event.client_id)
            else:
                c.drag_end(client=event.client_id)

    def _push(self, frame) -> bool:
        """Send one frame: vertex positions (or the coloured GLB) when they moved, overlays, pins.
        Returns whether vertex data went out."""
        c = self.controller
        sent = self.frames_sent
        colour = c.color_by_displacement and c.show_surface
        pos = frame.render_positions
        if colour:
            now = time.perf_counter()
            # A GLB is heavier than a vertex update: at most 15 a second.
            if self._moved(pos, self._glb_pos) and (now - self._glb_t >= 1.0 / 15.0 or self.coloured is None):
                self._glb_t, self._glb_pos = now, pos
                col = colormap(frame.displacement, max(0.05 * c.size, float(frame.displacement.max())))
                glb = coloured_mesh_glb(pos, self.model.render_faces, col)
                if self.coloured is None:
                    self.coloured = self.server.scene.add_glb("/object/coloured", glb, cast_shadow=self.shadows,
                                                              receive_shadow=self.shadows)
                    self._bind_pointer(self.coloured)
                else:
                    self.coloured.glb_data = glb
                self.frames_sent += 1
        elif self._moved(pos, self._mesh_pos):
            self.mesh.vertices = pos
            self._mesh_pos = pos
            self.frames_sent += 1
        self._set_visible("surface", self.mesh, c.show_surface and not colour)
        if self.coloured is not None:
            self._set_visible("colour", self.coloured, colour)
        if c.show_tets and frame.node_positions is not None and self._moved(frame.node_positions, self._tet_pos):
            self.tet_lines.points = frame.node_positions[self._edges]
            self._tet_pos = frame.node_positions
        self._set_visible("tets", self.tet_lines, c.show_tets)
        if self.fixed_points is not None:
            self._set_visible("fixed", self.fixed_points, c.show_tets)
        self._sync_pins(frame)
        return self.frames_sent > sent

    def _moved(self, pos: np.ndarray, last: np.ndarray | None) -> bool:
        """True when `pos` differs visibly from what was last sent (an object at rest sends nothing)."""
        return last is None or float(np.abs(pos - last).max()) > self._still_tol

    def _set_visible(self, key: str, node, visible: bool) -> None:
        if self._shown.get(key) != visible:
            node.visible = visible
            self._shown[key] = visible

    def _sync_pins(self, frame) -> None:
        """Pin markers (click one to remove it) and drag-target markers."""
        s, c = self.server, self.controller
        self._sync_pin_markers(frame.pins)
        while len(self._target_nodes) > len(frame.drag_targets):
            self._target_nodes.pop().remove()
        for i, tgt in enumerate(frame.drag_targets):
            if i == len(self._target_nodes):
                self._target_nodes.append(s.scene.add_icosphere(
                    f"/drag/{i}", radius=0.6 * c.pin_radius, color=TARGET_COLOR, position=tuple(map(float, tgt))))
            else:
                self._target_nodes[i].position = tuple(float(v) for v in tgt)

    # ---- GUI ---------------------------------------------------------------------------
    def _build_gui(self) -> None:
        g, c, m = self.server.gui, self.controller, self.model
        g.configure_theme(control_width="medium", show_logo=False, show_share_button=False)
        g.main_panel.dock_right()  # beside the canvas, not over the object
        g.add_markdown(f"**{self.title}** · {m.n_render_vertices:,} vertices · {m.n_tets:,} tets · "
                       f"{m.n_modes} modes\n\nDrag the object; **shift-click** pins a point, click a pin to "
                       "remove it; a click pokes.")
        h = self.gui = {}
        with g.add_folder("Simulation"):
            h["pause"] = g.add_checkbox("Paused", False, hint="stop the simulation clock")
            h["step"] = g.add_button("Step one frame", hint=f"{c.steps_per_frame} sub-steps of {c.dt:g} s")
            h["reset"] = g.add_button("Reset", hint="back to rest; removes pins")
            h["time_scale"] = g.add_slider("Time scale", 0.05, 2.0, 0.05, 1.0, hint="slow motion below 1")
        with g.add_folder("Interaction"):
            h["drag_mode"] = g.add_dropdown("Drag", DRAG_MODES, initial_value=c.drag_mode,
                                            hint="constraint: the point follows the pointer; spring: it is pulled")
            h["spring"] = g.add_slider("Spring stiffness", 0.1, 10.0, 0.1, c.spring_factor,
                                       hint=f"x {c.spring_unit:.3g} N/m")
            h["click_tool"] = g.add_dropdown("Click", ("poke", "pin"), initial_value=c.click_tool,
                                             hint="what a plain click does (shift-click always pins)")
            h["poke"] = g.add_slider("Poke strength", 0.0, 5.0, 0.1, c.poke_strength,
                                     hint=f"x {c.poke_unit:.3g} N s along the view ray")
            h["clear_pins"] = g.add_button("Remove all pins")
        with g.add_folder("Material"):
            h["stiffness"] = g.add_slider("Stiffness scale (log10)", -1.5, 1.5, 0.05, 0.0,
                                          hint="scales every modal stiffness by 10^x")
            h["alpha_k"] = g.add_number("Damping alpha_K [s]", float(c.damping[0]), min=0.0, step=1e-5)
            h["alpha_m"] = g.add_number("Damping alpha_M [1/s]", float(c.damping[1]), min=0.0, step=0.1)
            h["modes"] = g.add_slider("Active modes", 1, m.n_modes, 1, m.n_modes)
            h["gravity"] = g.add_checkbox("Gravity", False, disabled=not c.gravity_available,
                                          hint="anchored objects sag under their weight" if c.gravity_available
                                          else "a free body would fall away: not available")
        with g.add_folder("Display"):
            h["surface"] = g.add_checkbox("Render surface", True)
            h["tets"] = g.add_checkbox("Tet mesh", False)
            h["colour"] = g.add_checkbox("Colour by displacement", False)
        with g.add_folder("Mode explorer", expand_by_default=False):
            h["explore"] = g.add_checkbox("Show a mode", False)
            h["mode"] = g.add_slider("Mode", 1, m.n_modes, 1, 1)
            h["amplitude"] = g.add_slider("Amplitude", 0.0, 0.3, 0.005, c.explore_amplitude,
                                          hint="largest displacement / object size")
            h["freq"] = g.add_text("Frequency", self._freq_text(), disabled=True)
        with g.add_folder("Stats"):
            h["stats"] = g.add_markdown(self._stats_text())

        h["pause"].on_update(lambda e: c.set_paused(h["pause"].value))
        h["step"].on_click(lambda e: c.single_step())
        h["reset"].on_click(lambda e: c.reset())
        h["time_scale"].on_update(lambda e: (c.set_time_scale(h["time_scale"].value), self._refresh_freq()))
        h["drag_mode"].on_update(lambda e: c.set_drag_mode(h["drag_mode"].value))
        h["spring"].on_update(lambda e: c.set_spring_factor(h["spring"].value))
        h["click_tool"].on_update(lambda e: c.set_click_tool(h["click_tool"].value))
        h["poke"].on_update(lambda e: c.set_poke_strength(h["poke"].value))
        h["clear_pins"].on_click(lambda e: c.clear_pins())
        h["stiffness"].on_update(lambda e: (c.set_stiffness_scale(10.0 ** h["stiffness"].value), self._refresh_freq()))
        h["alpha_k"].on_update(lambda e: c.set_damping(max(0.0, h["alpha_k"].value), c.damping[1]))
        h["alpha_m"].on_update(lambda e: c.set_damping(c.damping[0], max(0.0, h["alpha_m"].value)))
        h["modes"].on_update(lambda e: c.set_n_active_modes(h["modes"].value))
        h["gravity"].on_update(lambda e: c.set_gravity(h["gravity"].value and c.gravity_available))
        h["surface"].on_update(lambda e: c.set_display(surface=h["surface"].value))
        h["tets"].on_update(lambda e: c.set_display(tets=h["tets"].value))
        h["colour"].on_update(lambda e: c.set_display(color_by_displacement=h["colour"].value))
        h["explore"].on_update(lambda e: (c.set_explore(h["explore"].value), self._refresh_freq()))
        h["mode"].on_update(lambda e: (c.set_explore(c.explore, mode=h["mode"].value - 1), self._refresh_freq()))
        h["amplitude"].on_update(lambda e: c.set_explore(c.explore, amplitude=h["amplitude"].value))

    def _freq_text(self) -> str:
        c = self.controller
        f = c.mode_frequency_hz()
        note = f" (shown at {c.time_scale:g}x)" if c.time_scale != 1 else ""
        return f"{f:.3f} Hz{note}"

    def _refresh_freq(self) -> None:
        self.gui["freq"].value = self._freq_text()

    def _stats_text(self) -> str:
        d = self.controller.describe()
        return (f"steps/s: **{d['steps_per_s']:,.0f}** (dt {d['dt']:g} s, {d['real_time_factor']:.2f}x real time)  \n"
                f"frames/s: **{d['frames_per_s']:.1f}**, frame time {d['frame_ms']:.2f} ms  \n"
                f"modes: {d['n_active_modes']} / {d['n_modes']}  \n"
                f"constraints: {d['n_constraints']} ({d['n_pins']} pins, {d['n_drags']} drags)  \n"
                f"modal energy: {d['energy']:.3g} J · t = {d['sim_time']:.2f} s")

    def _update_stats(self) -> None:
        c, h = self.controller, self.gui
        h["stats"].content = self._stats_text()
        # The explorer turns itself off on interaction: keep its checkbox in step.
        if h["explore"].value != c.explore:
            h["explore"].value = c.explore
