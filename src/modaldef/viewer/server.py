"""The browser viewer: a scene (free and anchored bodies; a model is a one-body scene) run live
in the browser (viser), bound to a :class:`~modaldef.viewer.controller.ViewerController`.

Three loops: viser's own server thread (events in, messages out), a simulation thread that
advances the controller in real time, and a frame thread that pushes each body's deformed surface
(and the overlays that are on: tet meshes, displacement colours, pins, grabs) to the browser at
`fps`.  The callbacks below only translate viser events into controller calls.

>>> with Viewer(ViewerController.from_toml("scene.toml"), port=0) as v:   # doctest: +SKIP
...     print(v.url)
"""
from __future__ import annotations

import math
import time
import warnings

import numpy as np

from ..errors import ModaldefWarning
from ..viz.camera import frame_box
from .audio import PAGE_JS
from .controller import CLICK_TOOLS, DRAG_MODES, PIN_MODIFIER, YIELD, ViewerController
from .drawing import colormap, coloured_mesh_glb, tet_edges
from .serving import ViserApp

AUDIO_BACKLOG = 25          # audio chunks (about 1 s) that may wait for one page before it gets no more

PALETTE = [(235, 150, 90), (90, 150, 235), (120, 200, 110), (230, 200, 80), (200, 110, 200), (90, 200, 200)]
GROUND_COLOR = (205, 208, 212)
GRAB_COLOR = (40, 200, 90)
TET_COLOR = (40, 90, 160)
READY_AFTER = 10.0     # [s] a client whose camera never reports the initial view counts as shown after this
FIXED_COLOR = (60, 60, 60)


def body_color(spec_body: dict, b: int) -> tuple[int, int, int]:
    """The body's `color` (0..1 floats) as 0..255 ints, else a palette colour."""
    c = spec_body.get("color")
    if c is not None:
        return tuple(int(round(255 * min(max(float(x), 0.0), 1.0))) for x in c)
    return PALETTE[b % len(PALETTE)]


def rotation_to(normal) -> np.ndarray:
    """(4,) unit quaternion w, x, y, z turning +z onto `normal` (3,)."""
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ n)
    if c < -1 + 1e-12:
        return np.array([0.0, 1.0, 0.0, 0.0])               # half a turn about x
    axis = np.cross(z, n)
    q = np.array([1.0 + c, *axis])
    return q / np.linalg.norm(q)


def _faceted(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Whether a surface is better drawn flat: its faces meet at sharp edges (a box), rather than
    approximating a smooth surface (a sphere, a scan), where smooth shading hides the facets."""
    from .drawing import vertex_normals

    v = np.asarray(vertices, np.float32)
    tri = v[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-30)
    vn = vertex_normals(v, faces)
    cos = np.einsum("fj,fkj->fk", fn, vn[faces])             # face normal . its corners' normals
    return bool(np.median(cos) < 0.95)


def nice_step(x: float) -> float:
    """1, 2 or 5 times a power of ten, near x > 0."""
    e = math.floor(math.log10(x))
    m = x / 10 ** e
    return (1 if m < 1.5 else 2 if m < 3.5 else 5 if m < 7.5 else 10) * 10 ** e


def frame_camera(scene, spec: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(eye, target, up, fov [deg]) that frame every body at the start, with its footprint on the
    grounds below it; the scene's [camera] keys win where given."""
    pts = np.concatenate([scene.vertices(b) for b in range(scene.n_bodies)])
    lo, hi = pts.min(0), pts.max(0)
    size = float(np.linalg.norm(hi - lo)) or 1.0
    shown = [pts]
    for gr in scene.collision.grounds:                       # where the bodies will land
        d = (pts - gr.point) @ gr.normal
        if 0 <= d.min() < 3 * size:
            shown.append(pts - d[:, None] * gr.normal[None, :])
    pts = np.concatenate(shown)
    return frame_box(spec, pts.min(0), pts.max(0), distance=1.5)


class Viewer(ViserApp):
    """Serve a live scene (or model) in the browser; a handle over the running viewer.

    controller: the ViewerController (its scene is stepped by this viewer's simulation thread;
    ``ViewerController.from_model(model)`` for one model).  host / port: where to listen
    (127.0.0.1 by default; port 0 picks a free one; a busy port moves to the next free one).  fps:
    surface updates sent per second at most; title: page title (default the scene's title or the
    source's name); shadows: cast shadows; environment: image-based lighting (viser's environment
    map).  Software WebGL (no GPU) draws much faster without either: its first frame with the
    environment map takes seconds (and its reflections wash body colours out: off by default).  grid: a faint grid just below the bodies when the scene has no ground (scale and
    up).  wait_for_viewer: the clock waits until a browser connects (and again when the last one
    leaves; the next starts the scene again); follow: the camera follows the bodies when they
    leave the view (a GUI toggle); hint: the what-to-do line under the title (markdown).  `start()`
    (or a `with` block) starts it, `stop()` stops it.
    """

    def __init__(self, controller: ViewerController, *, host: str = "127.0.0.1", port: int = 8080,
                 fps: float = 60.0, title: str | None = None, shadows: bool = True, environment: bool = False,
                 grid: bool = True, wait_for_viewer: bool = True, follow: bool = True, hint: str | None = None,
                 sound: bool = True):
        self._init_serving(host, port, fps)
        if not isinstance(controller, ViewerController):
            raise TypeError("Viewer needs a ViewerController (ViewerController.from_model(model) for a model)")
        self.controller = controller
        spec_title = controller.scene.spec.get("title") or ""
        self.title = title or spec_title or controller.source
        self.shadows, self.environment, self.grid = bool(shadows), bool(environment), bool(grid)
        self.meshes: list = []
        self.grounds: list = []
        self._grab_nodes: list = []
        self._grab_lines = None
        self._pin_nodes: dict = {}
        self._sent: list[np.ndarray | None] = []
        self._layout = None
        self._generation = -1
        self.frames_sent = 0
        self.coloured: list = []          # per body: the displacement-coloured GLB node (made on demand)
        self.tet_lines: list = []         # per body: the tet-edge line segments
        self.fixed_points: list = []      # per body: its fixed nodes (or None), shown with the tets
        self.scale_grid = None            # a grid under the bodies when the scene has no ground
        self._shown: dict = {}
        self._glb_t = 0.0
        self._tet_sent: list = []
        self.wait_for_viewer, self.follow = bool(wait_for_viewer), bool(follow)
        self.hint = hint
        import threading

        self._clients: dict = {}          # client id -> {"since": connect time, "ready": shows the scene}
        self._clients_lock = threading.Lock()
        self.camera_moves = 0             # times the camera was moved to keep the bodies in view
        # live sound (viewer/audio.py): synthesized here, streamed to each page, played by WebAudio
        self.sound = bool(sound)
        self.audio_chunks_sent = 0
        if self.sound:
            controller.set_sound(True)

    thread_prefix = "modaldef"

    def _build(self) -> None:
        self._setup_view()
        with self.controller.lock:
            self._build_scene()
        self._build_gui()
        if self.wait_for_viewer:
            self.controller.waiting = True                  # the first browser that shows it starts the clock

        @self.server.on_client_connect
        def _(client) -> None:
            with self._clients_lock:
                self._clients[client.client_id] = {"since": time.monotonic(), "ready": False}
            if self.sound:
                self._send_js(client, PAGE_JS)                  # the page's player (viewer/audio.py)

        @self.server.on_client_disconnect
        def _(client) -> None:
            with self._clients_lock:
                gone = self._clients.pop(client.client_id, None)
                n = sum(1 for v in self._clients.values() if v["ready"])
            if gone is not None and gone["ready"] and self.wait_for_viewer:
                self.controller.disconnected(n)

    def _ready_clients(self) -> list:
        """The clients whose page shows the scene: their camera reports the initial view (a page
        takes a few seconds to get there in software WebGL), or they connected READY_AFTER ago.
        The first one starts the clock (wait_for_viewer)."""
        look = np.asarray(self.server.initial_camera.look_at, float)
        now, ready, started = time.monotonic(), [], 0
        clients = self.server.get_clients()
        with self._clients_lock:
            for cid, client in clients.items():
                st = self._clients.get(cid)
                if st is None:
                    continue
                if not st["ready"]:
                    cam = client.camera
                    shown = bool(cam.image_width) and np.linalg.norm(np.asarray(cam.look_at) - look) < 1e-6 * (
                        1.0 + np.linalg.norm(look))
                    if shown or now - st["since"] > READY_AFTER:
                        st["ready"] = True
                        started += 1
                if st["ready"]:
                    ready.append(client)
        if started and self.wait_for_viewer:
            self.controller.connected(len(ready))
        return ready

    # ---- sound -------------------------------------------------------------------------
    @staticmethod
    def _send_js(client, source: str) -> None:
        """Run `source` in one page (viser's RunJavascriptMessage, sent to that page only: the
        server keeps no copy of per-page messages)."""
        from viser import _messages as messages            # viser 1.1.1 (pinned)

        client._websock_connection.queue_message(messages.RunJavascriptMessage(source=source))

    def _audio_loop(self) -> None:
        """Every CHUNK_SECONDS: the sound synthesized since the last chunk, levelled and sent to
        the pages that show the scene (none while sound is off or nobody watches)."""
        from .audio import CHUNK_SECONDS, Leveler, chunk_call

        level, seq = Leveler(), 0
        while not self._stop.wait(CHUNK_SECONDS):
            try:
                rate, x = self.controller.take_audio()
                if not len(x) or not self.controller.sound_on:
                    continue
                clients = self._ready_clients()
                if not clients:
                    continue
                js = chunk_call(seq, rate, level(x, self.controller.volume))
                seq += 1
                for client in clients:
                    # a page that does not read its messages (gone without closing, or stalled)
                    # gets no more audio once a second of it waits: nothing piles up for it
                    if len(client._websock_connection.get_message_buffer().message_from_id) <= AUDIO_BACKLOG:
                        self._send_js(client, js)
                self.audio_chunks_sent += 1
            except Exception as exc:  # a failing chunk must not end the sound for good
                if self._stop.is_set() or self.server is None:
                    return
                warnings.warn(f"live sound failed: {type(exc).__name__}: {exc}", ModaldefWarning)
                self._stop.wait(0.5)

    # ---- loops -------------------------------------------------------------------------
    def _sim_loop(self) -> None:
        """Real time: each tick advances by the wall time since the last one (see advance())."""
        tick = 1.0 / 250.0
        last = time.perf_counter()
        while not self._stop.is_set():
            now = time.perf_counter()
            try:
                self.controller.advance(now - last)
            except Exception as exc:  # a failing step must not kill the loop silently
                warnings.warn(f"simulation step failed: {type(exc).__name__}: {exc}; paused", ModaldefWarning)
                self.controller.set_paused(True)
                self.controller.last_error = f"step failed ({type(exc).__name__}: {exc}); paused, reset to go on"
            last = now
            rest = tick - (time.perf_counter() - now)
            self._stop.wait(max(rest, YIELD))               # behind or not, let the other threads in

    # ---- scene -------------------------------------------------------------------------
    def _setup_view(self) -> None:
        s, c = self.server, self.controller
        eye, target, up, fov = frame_camera(c.scene, c.scene.spec)
        s.scene.set_up_direction(tuple(float(v) for v in up))
        if not self.shadows:
            s.scene.configure_default_lights(True, cast_shadow=False)
        if not self.environment:                             # a cheap fill light instead
            s.scene.configure_environment_map(None)
            s.scene.add_light_hemisphere("/fill", sky_color=(255, 255, 255), ground_color=(110, 110, 120),
                                         intensity=1.2, position=tuple(float(v) for v in 10 * up))
        s.initial_camera.fov = math.radians(fov)
        s.initial_camera.look_at = tuple(float(v) for v in target)
        s.initial_camera.position = tuple(float(v) for v in eye)
        self.camera = (eye, target, up, fov)

    def _signature(self):
        sc = self.controller.scene
        return (tuple(sc.faces(b).shape for b in range(sc.n_bodies)),
                tuple(body_color(sc.spec["body"][b], b) for b in range(sc.n_bodies)),
                tuple((tuple(g.point), tuple(g.normal)) for g in sc.collision.grounds))

    def _build_scene(self) -> None:
        """Body surfaces and ground planes of the controller's scene (called under its lock)."""
        s, c = self.server, self.controller
        sc = c.scene
        for node in self.meshes + self.grounds + self.coloured + self.tet_lines + self.fixed_points:
            if node is not None:
                node.remove()
        if self.scale_grid is not None:
            self.scale_grid.remove()
            self.scale_grid = None
        self.meshes, self.grounds, self.coloured, self.tet_lines, self.fixed_points = [], [], [], [], []
        self._shown = {}
        size = c.size
        cell = nice_step(max(size, 1e-3) / 4)
        width = max(40 * size, 40 * cell)
        if not sc.collision.grounds and self.grid:
            # no ground to stand on: a faint grid just below the bodies shows scale and up
            up = np.asarray(self.camera[2], float)
            v = np.concatenate([sc.vertices(b) for b in range(sc.n_bodies)])
            low = c.center + (float((v @ up).min()) - float(c.center @ up)) * up
            self.scale_grid = s.scene.add_grid(
                "/scale_grid", width=3 * size, height=3 * size, cell_size=nice_step(size / 8),
                section_size=nice_step(size / 2), plane_opacity=0.0,
                shadow_opacity=0.2 if self.shadows else 0.0,
                wxyz=tuple(float(x) for x in rotation_to(up)), position=tuple(float(x) for x in low))
        for i, g in enumerate(sc.collision.grounds):
            centre = c.center - float((c.center - g.point) @ g.normal) * g.normal   # under the bodies
            self.grounds.append(s.scene.add_grid(
                f"/ground/{i}", width=width, height=width, cell_size=cell, section_size=5 * cell,
                plane_color=GROUND_COLOR, plane_opacity=0.6, shadow_opacity=0.25 if self.shadows else 0.0,
                wxyz=tuple(float(v) for v in rotation_to(g.normal)), position=tuple(float(v) for v in centre)))
        self._sent = []
        for b in range(sc.n_bodies):
            faces = np.asarray(sc.faces(b), np.uint32)
            mesh = s.scene.add_mesh_simple(
                f"/bodies/{b}", sc.vertices(b).astype(np.float32), faces,
                color=body_color(sc.spec["body"][b], b), flat_shading=_faceted(sc.vertices(b), faces), side="double",
                cast_shadow=self.shadows, receive_shadow=self.shadows)
            self._bind_pointer(mesh, b)
            self.meshes.append(mesh)
            self._sent.append(None)
            self.coloured.append(None)
            body = sc.bodies.bodies[b]
            edges = tet_edges(body.model.tets)
            nodes = sc.positions(b).astype(np.float32)
            self.tet_lines.append(s.scene.add_line_segments(
                f"/tets/{b}", nodes[edges], colors=TET_COLOR, thickness=1.5, thickness_units="screen",
                visible=False))
            fixed = np.asarray(body.model.fixed_nodes, np.int64)
            self.fixed_points.append(None if not len(fixed) else s.scene.add_point_cloud(
                f"/fixed/{b}", nodes[fixed], colors=FIXED_COLOR, point_size=0.012 * size,
                point_shape="circle", precision="float32", visible=False))
        self._edges = [tet_edges(b.model.tets) for b in sc.bodies.bodies]
        self._tet_sent = [None] * sc.n_bodies
        self._layout = self._signature()
        self._generation = c.generation

    def _bind_pointer(self, node, body: int) -> None:
        """A drag on a body grabs it; a click pokes it."""
        c = self.controller

        @node.on_click
        def _(event) -> None:
            c.click(event.ray_origin, event.ray_direction)

        @node.on_click(modifier=PIN_MODIFIER)
        def _(event) -> None:
            c.click(event.ray_origin, event.ray_direction, PIN_MODIFIER)

        @node.on_drag("left")
        async def _(event) -> None:
            # async: runs in order on viser's loop, so a start always precedes its updates.
            if event.phase == "start":
                self._grab(event, body)
            elif event.phase == "update":
                c.drag_to(event.end_position, client=event.client_id)
            else:
                c.release(client=event.client_id)

    def _grab(self, event, body: int) -> None:
        """Pick along the ray from the camera through the grabbed point (every body's current
        surface), else the point of `body` nearest to it; grab it on viser's drag plane."""
        import viser.transforms as tf

        c = self.controller
        p = np.asarray(event.start_position, float)
        cam = event.client.camera
        origin = np.asarray(cam.position, float)
        view = tf.SO3(np.asarray(cam.wxyz)).as_matrix()[:, 2]       # the camera's forward axis
        with c.lock:
            hit = c.pick(origin, p - origin)
            if hit is None or np.linalg.norm(hit.position - p) > 0.05 * c.size:
                hit, dist = c.nearest(body, p)
                if dist > 0.1 * c.size:
                    return
            c.grab(hit, pointer=event.end_position, view_direction=view, client=event.client_id)

    def _push(self, frame) -> bool:
        """Send one frame: the surfaces that moved, and the grab markers.  Returns whether surface
        data went out."""
        c = self.controller
        if frame.generation != self._generation:            # reset: a new scene, maybe another layout
            with c.lock:
                if self._signature() != self._layout:
                    self._build_scene()
                self._generation = c.generation
            self._sent = [None] * len(self.meshes)
        sent = self.frames_sent
        tol = 1e-5 * c.size
        colour = frame.displacement is not None and c.show_surface
        now = time.perf_counter()
        glb_due = now - self._glb_t >= 1.0 / 15.0        # a GLB is heavier than a vertex update
        for b, pos in enumerate(frame.vertices[:len(self.meshes)]):
            last = self._sent[b]
            moved = last is None or float(np.abs(pos - last).max()) > tol
            if colour:
                if moved and (glb_due or self.coloured[b] is None):
                    d = frame.displacement[b]
                    col = colormap(d, max(0.05 * self.controller.body_sizes[b], float(d.max(initial=0.0))))
                    glb = coloured_mesh_glb(pos, self.controller.scene.faces(b), col)
                    if self.coloured[b] is None:
                        self.coloured[b] = self.server.scene.add_glb(
                            f"/coloured/{b}", glb, cast_shadow=self.shadows, receive_shadow=self.shadows)
                        self._bind_pointer(self.coloured[b], b)
                    else:
                        self.coloured[b].glb_data = glb
                    self._sent[b] = pos
                    self._glb_t = now
                    self.frames_sent += 1
            elif moved:
                self.meshes[b].vertices = pos
                self._sent[b] = pos
                self.frames_sent += 1
            self._set_visible(("surface", b), self.meshes[b], c.show_surface and not colour)
            if self.coloured[b] is not None:
                self._set_visible(("colour", b), self.coloured[b], colour)
            if c.show_tets and frame.node_positions is not None:
                nodes = frame.node_positions[b]
                lastn = self._tet_sent[b]
                if lastn is None or float(np.abs(nodes - lastn).max()) > tol:
                    self.tet_lines[b].points = nodes[self._edges[b]]
                    self._tet_sent[b] = nodes
            self._set_visible(("tets", b), self.tet_lines[b], c.show_tets)
            if self.fixed_points[b] is not None:
                self._set_visible(("fixed", b), self.fixed_points[b], c.show_tets)
        if colour != self._shown.get("colour_on"):
            self._shown["colour_on"] = colour
            self._sent = [None] * len(self.meshes)        # the other drawing must catch up at once
        self._sync_grabs(frame)
        self._sync_pin_markers(frame.pins)
        return self.frames_sent > sent

    def _set_visible(self, key, node, visible: bool) -> None:
        if self._shown.get(key) != visible:
            node.visible = visible
            self._shown[key] = visible

    def _sync_grabs(self, frame) -> None:
        """A marker on each grabbed point, a line to where the spring pulls it."""
        s, c = self.server, self.controller
        r = 0.015 * c.size
        while len(self._grab_nodes) > len(frame.grabs):
            self._grab_nodes.pop().remove()
        for i, (p, _) in enumerate(frame.grabs):
            if i == len(self._grab_nodes):
                self._grab_nodes.append(s.scene.add_icosphere(f"/grab/{i}", radius=r, color=GRAB_COLOR,
                                                              position=tuple(map(float, p))))
            else:
                self._grab_nodes[i].position = tuple(float(v) for v in p)
        if frame.grabs:
            seg = np.array([[p, t] for p, t in frame.grabs], np.float32)
            if self._grab_lines is None:
                self._grab_lines = s.scene.add_line_segments("/grab/lines", seg, colors=GRAB_COLOR, thickness=2.0,
                                                             thickness_units="screen")
            else:
                self._grab_lines.points = seg
                if not self._grab_lines.visible:
                    self._grab_lines.visible = True
        elif self._grab_lines is not None and self._grab_lines.visible:
            self._grab_lines.visible = False

    # ---- GUI ---------------------------------------------------------------------------
    def _build_gui(self) -> None:
        g, c = self.server.gui, self.controller
        sc = c.scene
        g.configure_theme(control_width="medium", show_logo=False, show_share_button=False)
        g.main_panel.dock_right()                            # beside the canvas, not over the objects
        if sc.n_bodies == 1:
            m = sc.bodies.bodies[0].model
            what = (f"{m.n_render_vertices:,} vertices · {m.n_tets:,} tets · {m.n_modes} modes · "
                    f"{'anchored' if sc.anchored[0] else 'free'}")
        else:
            ng = len(sc.collision.grounds)
            what = f"{sc.n_bodies} bodies · {ng} ground{'' if ng == 1 else 's'}"
        hint = self.hint or ("**Drag** a body to pull it (let go to throw a free one); a **click** pokes it; "
                             "**shift-click** pins a point (click a pin to remove it).")
        g.add_markdown(f"**{self.title}** · {what} · dt {c.dt:.3g} s\n\n{hint}")
        n_top = max(c.n_modes) if c.n_modes else 0
        h = self.gui = {}
        with g.add_folder("Simulation"):
            h["pause"] = g.add_checkbox("Paused", False, hint="stop the simulation clock")
            h["step"] = g.add_button("Step one frame", hint=f"{c.steps_per_frame} steps of {c.dt:g} s")
            h["reset"] = g.add_button("Reset", hint="rebuild the scene from its file (edits show up)")
            h["time_scale"] = g.add_slider("Time scale", 0.05, 2.0, 0.05, 1.0, hint="slow motion below 1")
            if c.duration is not None:
                h["loop"] = g.add_checkbox("Loop", c.loop, hint=f"start again at the scene's end (t = {c.duration:g} s) "
                                                                "instead of holding there")
            h["follow"] = g.add_checkbox("Follow the bodies", self.follow,
                                         hint="move the camera when the bodies leave the view")
            h["gravity"] = g.add_checkbox("Gravity", c.gravity_on and c.gravity_available, disabled=not c.gravity_available,
                                          hint="switch the scene's gravity off and on" if c.gravity_available
                                          else "the scene has no gravity")
        with g.add_folder("Interaction"):
            h["grab_hz"] = g.add_slider("Grab stiffness [Hz]", 0.5, 10.0, 0.5, c.grab_hz,
                                        hint="spring drag: how fast a grabbed free body follows the pointer "
                                             "(mass-scaled spring); an anchored body's spring is x/3 of its first "
                                             "mode's stiffness")
            h["poke"] = g.add_slider("Poke strength", 0.0, 4.0, 0.1, c.poke_strength,
                                     hint=f"x {c.poke_unit(0):.3g} N s on body 0, along the view ray")
            h["drag_mode"] = g.add_dropdown("Drag", DRAG_MODES, initial_value=c.drag_mode,
                                            hint="spring: a mass-scaled spring pulls the point; constraint: "
                                                 "the point follows the pointer exactly")
            h["click_tool"] = g.add_dropdown("Click", CLICK_TOOLS, initial_value=c.click_tool,
                                             hint="what a plain click does (shift-click always pins)")
            h["clear_pins"] = g.add_button("Remove all pins")
        with g.add_folder("Material"):
            h["stiffness"] = g.add_slider("Stiffness scale", 0.1, 10.0, 0.1, c.stiffness_scale,
                                          hint="every body's modal stiffness x this (frequencies x its root)")
            if sc.n_bodies == 1:
                h["alpha_k"] = g.add_number("Damping alpha_K [s]", float(c.damping[0]), min=0.0, step=1e-5)
                h["alpha_m"] = g.add_number("Damping alpha_M [1/s]", float(c.damping[1]), min=0.0, step=0.1)
            else:
                h["damping"] = g.add_slider("Damping scale", 0.0, 10.0, 0.1, c.damping_scale,
                                            hint="every body's Rayleigh damping x this")
            if n_top:
                h["modes"] = g.add_slider("Active modes", 1, n_top, 1, n_top,
                                          hint="simulate the lowest k modes of every body; the others rest")
                h["warp"] = g.add_checkbox("Modal warping", c.warping,
                                           hint="every body: the modes turn with the body's local rotation, so "
                                                "bent and twisted shapes keep their length (off: linear modes)")
        if self.sound:
            with g.add_folder("Sound"):
                h["sound"] = g.add_checkbox("Sound", c.sound_on,
                                            hint="the modes' ring, synthesized live; it starts at your first click "
                                                 "(browsers play sound only after one)")
                h["volume"] = g.add_slider("Volume", 0.0, 1.0, 0.05, c.volume,
                                           hint="1: the loudest sound so far at 90 % of full scale")
        with g.add_folder("Display"):
            h["surface"] = g.add_checkbox("Render surface", True)
            h["tets"] = g.add_checkbox("Tet mesh", False, hint="the simulation mesh (and fixed nodes)")
            h["colour"] = g.add_checkbox("Colour by displacement", False, hint="the elastic part, blue 0 to red")
        if n_top:
            with g.add_folder("Mode explorer", expand_by_default=False):
                if sc.n_bodies > 1:
                    h["explore_body"] = g.add_dropdown(
                        "Body", tuple(str(b) for b in range(sc.n_bodies) if c.n_modes[b]),
                        initial_value=str(next(b for b in range(sc.n_bodies) if c.n_modes[b])))
                h["explore"] = g.add_checkbox("Show a mode", False, hint="the simulation waits meanwhile")
                h["mode"] = g.add_slider("Mode", 1, n_top, 1, 1)
                h["amplitude"] = g.add_slider("Amplitude", 0.0, 0.3, 0.005, c.explore_amplitude,
                                              hint="largest displacement / body size")
                h["freq"] = g.add_text("Frequency", self._freq_text(), disabled=True)
        with g.add_folder("Stats"):
            h["stats"] = g.add_markdown(self._stats_text())

        h["pause"].on_update(lambda e: c.set_paused(h["pause"].value))
        h["step"].on_click(lambda e: c.single_step())
        h["reset"].on_click(lambda e: (c.reset(), self._update_stats()))
        h["time_scale"].on_update(lambda e: c.set_time_scale(h["time_scale"].value))
        if "loop" in h:
            h["loop"].on_update(lambda e: c.set_loop(h["loop"].value))
        h["follow"].on_update(lambda e: setattr(self, "follow", bool(h["follow"].value)))
        h["gravity"].on_update(lambda e: c.set_gravity(h["gravity"].value and c.gravity_available))
        h["grab_hz"].on_update(lambda e: c.set_grab_stiffness(h["grab_hz"].value))
        h["poke"].on_update(lambda e: c.set_poke_strength(h["poke"].value))
        h["drag_mode"].on_update(lambda e: c.set_drag_mode(h["drag_mode"].value))
        h["click_tool"].on_update(lambda e: c.set_click_tool(h["click_tool"].value))
        h["clear_pins"].on_click(lambda e: c.clear_pins())
        h["stiffness"].on_update(lambda e: (c.set_stiffness_scale(h["stiffness"].value), self._refresh_freq()))
        if "damping" in h:
            h["damping"].on_update(lambda e: c.set_damping_scale(h["damping"].value))
        else:
            h["alpha_k"].on_update(lambda e: c.set_damping(max(0.0, h["alpha_k"].value), c.damping[1]))
            h["alpha_m"].on_update(lambda e: c.set_damping(c.damping[0], max(0.0, h["alpha_m"].value)))
        if "sound" in h:
            h["sound"].on_update(lambda e: c.set_sound(bool(h["sound"].value)))
            h["volume"].on_update(lambda e: c.set_volume(min(1.0, max(0.0, float(h["volume"].value)))))
        h["surface"].on_update(lambda e: c.set_display(surface=h["surface"].value))
        h["tets"].on_update(lambda e: c.set_display(tets=h["tets"].value))
        h["colour"].on_update(lambda e: c.set_display(color_by_displacement=h["colour"].value))
        if n_top:
            h["modes"].on_update(lambda e: c.set_n_active_modes(int(h["modes"].value)))
            h["warp"].on_update(lambda e: c.set_warp(bool(h["warp"].value)))
            h["explore"].on_update(lambda e: (c.set_explore(h["explore"].value), self._refresh_freq()))
            h["mode"].on_update(lambda e: (self._explore_mode(), self._refresh_freq()))
            h["amplitude"].on_update(lambda e: c.set_explore(c.explore, amplitude=h["amplitude"].value))
            if "explore_body" in h:
                h["explore_body"].on_update(lambda e: (c.set_explore(c.explore, body=int(h["explore_body"].value)),
                                                       self._explore_mode(), self._refresh_freq()))

    def _explore_mode(self) -> None:
        """The mode slider's value, clipped to the explored body's modes."""
        c = self.controller
        n = c.n_modes[c.explore_body]
        c.set_explore(c.explore, mode=min(int(self.gui["mode"].value), n) - 1)

    def _freq_text(self) -> str:
        c = self.controller
        note = f" (shown at {c.time_scale:g}x)" if c.time_scale != 1 else ""
        return f"{c.mode_frequency_hz():.3f} Hz{note}"

    def _refresh_freq(self) -> None:
        if "freq" in self.gui:
            self.gui["freq"].value = self._freq_text()

    def _stats_text(self) -> str:
        d = self.controller.describe()
        rt = d["real_time_factor"]
        pace = f"**{rt:.2f}x** real time"
        if d["paused"]:
            pace += " (paused)"
        elif d["steps"] and rt < 0.9 * d["time_scale"]:
            pace += f" (asked {d['time_scale']:g}x: the steps are slower than real time)"
        elif d["time_scale"] != 1:
            pace += f" (slow motion {d['time_scale']:g}x)" if d["time_scale"] < 1 else f" ({d['time_scale']:g}x)"
        frames = (f"frames/s: **{d['frames_per_s']:.1f}**, frame time {d['frame_ms']:.2f} ms" if d["frames_per_s"]
                  else "frames/s: 0 (nothing moved)")
        clock = f"t = **{d['sim_time']:.2f} s**"
        if d["duration"] is not None:
            clock += f" of {d['duration']:g} s"
        lines = [f"{clock} · {d['steps']:,} steps of {d['dt']:g} s",
                 f"steps/s: **{d['steps_per_s']:,.0f}** · {pace}", frames,
                 f"contacts: **{d['contacts']}** · grabs: {d['n_grabs']} · pins: {d['n_pins']} · "
                 f"modes: {d['n_active_modes']} / {d['n_modes']}",
                 (f"energy [J]: kinetic {d['kinetic']:.3g} · elastic {d['elastic']:.3g} · potential "
                  f"{d['potential']:.3g} · total **{d['energy']:.4g}**")]
        if d["waiting"]:
            lines.insert(0, "**waiting for a viewer**: the clock starts when a browser connects")
        elif d["finished"]:
            lines.insert(0, f"**finished** at t = {d['sim_time']:.2f} s: press **Reset**, or switch **Loop** on")
        if d["error"]:
            lines.append(f"**{d['error']}**")
        text = "  \n".join(lines)
        return text

    def _follow_camera(self, clients) -> None:
        """Keep the bodies in every client's view: when part of their surfaces leaves it, move the
        camera (keeping its direction) to centre their bounding box, backing off if it is too big
        (not while a body is grabbed)."""
        c = self.controller
        with c.lock:
            if c.grabs:
                return                                       # never under the user's hand
            v = np.concatenate([c.scene.vertices(b) for b in range(c.n_bodies)])
        lo, hi = v.min(0), v.max(0)
        centre, radius = 0.5 * (lo + hi), 0.5 * float(np.linalg.norm(hi - lo)) or 1e-3
        pts = v[::max(1, len(v) // 2000)]                    # the surfaces, not their box's corners
        import viser.transforms as tf

        for client in clients:
            cam = client.camera
            w, h = float(cam.image_width or 0), float(cam.image_height or 0)
            if w <= 0 or h <= 0:
                continue
            R = tf.SO3(np.asarray(cam.wxyz)).as_matrix()
            pos, look = np.asarray(cam.position, float), np.asarray(cam.look_at, float)
            pc = (pts - pos) @ R                              # camera frame: +z forward
            t_v = math.tan(0.5 * float(cam.fov))
            t_h = t_v * w / h
            inside = (pc[:, 2] > 0) & (np.abs(pc[:, 0]) <= 0.98 * t_h * pc[:, 2]) & \
                (np.abs(pc[:, 1]) <= 0.98 * t_v * pc[:, 2])
            if inside.all():
                continue
            back = pos - look
            dist = float(np.linalg.norm(back)) or 1.0
            need = 1.2 * radius / math.sin(math.atan(min(t_v, t_h)))
            new_look = centre
            new_pos = new_look + back / dist * max(dist, need)
            with self._clients_lock:
                live = client.client_id in self._clients
            if not live:
                continue                                     # it left meanwhile
            with warnings.catch_warnings():
                # a client that leaves between the check and the send only makes viser warn that the
                # message will not be delivered: nothing to do about it
                warnings.simplefilter("ignore", UserWarning)
                with client.atomic():
                    # (viser's position setter carries look_at along: set look_at after it)
                    cam.position = tuple(float(x) for x in new_pos)
                    cam.look_at = tuple(float(x) for x in new_look)
            self.camera_moves += 1

    def _update_stats(self) -> None:
        h, c = self.gui, self.controller
        ready = self._ready_clients()
        if self.follow and ready:
            self._follow_camera(ready)
        h["stats"].content = self._stats_text()
        if "loop" in h and h["loop"].value != c.loop:
            h["loop"].value = c.loop
        if h["pause"].value != c.paused:                     # paused by a failed step
            h["pause"].value = c.paused
        if "explore" in h and h["explore"].value != c.explore:   # the explorer ends on interaction
            h["explore"].value = c.explore
