"""Scene: the one world.  Free and anchored bodies, grounds, joints, loads and manipulation
constraints, from a TOML file, a dict or in-memory models, stepped by one step function
(:func:`modaldef.runtime.step.step`).

>>> scene = Scene.from_toml("examples/01_drop/scene.toml")      # doctest: +SKIP
>>> scene.step(100)                                              # doctest: +SKIP
>>> scene.body_positions.shape                                   # doctest: +SKIP
(1, 3)
"""
from __future__ import annotations

import os

import numpy as np

from ..collision.detect import Ground, collision_model, detect, geometry
from ..contact.penalty import penalty_defaults
from ..contact.rows import Rows
from ..errors import OptionError
from ..rigid import quaternion as quat
from ..contact.rows import apply_impulse, linearize, responses, row_velocities
from ..rigid.body import deformed_points, make_body
from ..rigid.motion import Transitions, advance, kinetic_energy, modal_energy
from ..rigid.state import make_body_set
from .constraints import DEFAULT_RCOND, Constraint, ConstraintReport
from .forces import HeldForce, point_vectors
from .modal import check_damping, check_dt, check_stiffness_scale
from .points import Points, as_points
from .step import World, can_touch, external_forces, step
from .targets import PointSet, PositionTargets, reachable_goal
from .scenefile import check_scene, read_scene

_MODEL_CACHE: dict = {}
MAX_FORCE_G = 100.0       # a constraint's default max_force: this many g times its body's mass
_BLAS: list = []


def _blas_controller():
    """threadpoolctl's controller, made once (finding the loaded BLAS libraries is the slow part)."""
    if not _BLAS:
        from threadpoolctl import ThreadpoolController

        _BLAS.append(ThreadpoolController())
    return _BLAS[0]


def _model_for(b: dict):
    """The body's modal model (precomputed once per distinct source and options in this process)."""
    import modaldef
    from ..model import ModalModel

    if isinstance(b["model"], ModalModel):
        return b["model"]
    if b["model"] is not None:
        key = ("model", b["model"], os.path.getmtime(b["model"]))
        if key not in _MODEL_CACHE:
            _MODEL_CACHE[key] = modaldef.load(b["model"])
        return _MODEL_CACHE[key]
    src = b["shape"] if b["shape"] is not None else b["mesh"]
    opts = dict(young=b["young"], poisson=b["poisson"], density=b["density"], modes=max(b["modes"], 1),
                mass=b["mass"], embed=b["embed"], lattice=b["lattice"], max_tets=b["max_tets"],
                tet_size=b["tet_size"])
    if b["damping"] is not None:
        opts["damping"] = tuple(b["damping"])
    if b.get("fix_box"):
        opts["fix_box"] = tuple(tuple(x) for x in b["fix_box"])
    key = ("src", src, os.path.getmtime(src) if b["mesh"] else 0, tuple(sorted(opts.items())))
    if key not in _MODEL_CACHE:
        _MODEL_CACHE[key] = modaldef.precompute(src, **opts)
    return _MODEL_CACHE[key]


class Scene:
    """The one world: free and anchored bodies, grounds, joints, loads and manipulation
    constraints, stepped by :func:`modaldef.runtime.step.step`.

    Build it with :meth:`from_toml`, :meth:`from_dict` (the TOML layout; a body's ``model`` may be
    a :class:`~modaldef.model.ModalModel` as well as a file) or :meth:`from_models`.  A body is
    *free* (a rigid frame plus its elastic modes) when its model has no fixed nodes and *anchored*
    (its modes in world space, placed once) when it has some (``fix_box``, or a ``model``
    precomputed with fixed nodes).  Bodies are numbered from 0 in the order given; every method
    that concerns one body takes its index first.  Points are :class:`~modaldef.runtime.Points`
    (nodes, render vertices, surface points, embedded points; plain integers mean node ids), or a
    world point turned into the nearest surface point by :meth:`surface_point`.

    A body with ``warp = true`` (or :meth:`set_warp`) deforms by modal warping (runtime/warp.py,
    as ``Simulation(model, dt, warp=True)``): its positions, velocities, surface (drawn and
    colliding) and points are X + R~(Th z) W z in its frame, and every force, contact, joint and
    constraint acts on its modes through the warp's Jacobian at the current state, J = Rt W_p +
    D Th_p (the pull-back J^T f; for a free body the elastic part in the body frame).  The rows
    are linearized at the start of each (sub)step: contact is posed on that linearization and
    position constraints (pin, drag) are met in the warped shape by the step's Newton corrections
    on the warped row values, not exactly: a dragged tip of a warped anchored cantilever (1 m, 240
    steps/s, tests/runtime/test_scene_warp.py) with a ground far below (the general step) ends its
    steps within 1e-13 m of the step's goal on a 7 cm swing; on a 27 cm swing whose target starts
    at about 2 m/s the median miss is 4e-14 m and the worst 8e-10 m (the first steps; the linear
    body: 2e-16 m).  Anchored bodies that nothing can touch meet their constraints as Simulation
    does (runtime/modal.py: Newton on the linear targets, to 1e-10 of the body's size: on the
    7 cm swing a median miss of 1e-11 m, the worst 1e-10 m).  Uniform gravity on an
    anchored warped body is pulled back at the current shape every step; a free body's frame takes
    gravity as before (its elastic modes do not).  Acceleration constraints use J z'' and leave
    out the J' z' term of the warp's curvature.  The swept test's travel bounds (collision.sweep) use
    the linear modes' reach: a warped displacement is never longer (|R~ u| <= |u|), though its rate
    has the turning term besides.  glTF export refuses warped bodies (its morph targets are
    linear).  Off by default: the linear map, exactly as before.
    """

    def __init__(self, spec: dict):
        self.spec = spec
        where = spec["_where"]
        models = []
        for b in spec["body"]:
            try:
                models.append(_model_for(b))
            except OptionError as exc:
                raise OptionError(f"{b['_where']}: {exc}") from None
        # Placement.  The frame origin is the centre of mass: a free body's `position` is its centre
        # of mass, an anchored body's is where its mesh origin goes.
        centres, quats = [], []
        for b, m in zip(spec["body"], models):
            q = quat.normalize(np.array(b["orientation"], float))
            p = np.array(b["position"], float)
            if not m.is_free or b.get("hold_frame"):
                if any(b["velocity"]) or any(b["angular_velocity"]):
                    raise OptionError(f"{b['_where']}: the body is anchored (its model has fixed nodes), so "
                                      "it cannot have a 'velocity' or 'angular_velocity'; remove them")
                p = p + quat.to_matrix(q) @ np.asarray(m.center_of_mass, float)
            centres.append(p)
            quats.append(q)
        # joint anchors become extra points of each body (body frame, relative to the centre of mass)
        extra = [[] for _ in models]
        joint_refs = []
        for j in spec["joint"]:
            refs = []
            for bi in j["bodies"]:
                local = quat.to_matrix(quats[bi]).T @ (np.array(j["point"]) - centres[bi])
                refs.append((bi, models[bi].n_render_vertices + len(extra[bi])))
                extra[bi].append(local)
            joint_refs.append(refs)
        bodies = []
        for i, (b, m) in enumerate(zip(spec["body"], models)):
            if b["modes"] == 0:
                m = _without_modes(m)
            bodies.append(make_body(m, name=b["name"], damping=b["damping"], friction=b["friction"],
                                    extra_points=np.array(extra[i]) if extra[i] else None,
                                    inertial_loads=spec["inertial_loads"], warp=b.get("warp", False),
                                    hold_frame=b.get("hold_frame", False)))
        self.bodies = make_body_set(bodies)
        grounds = [Ground(np.array(g["point"]), np.array(g["normal"]) / np.linalg.norm(g["normal"]),
                          g["friction"]) for g in spec["ground"]]
        self.collision = collision_model(self.bodies, grounds)
        size = min(b.size for b in bodies)
        self.joint_rows = _joint_rows(joint_refs, spec["joint"])
        margin = spec["margin"] if spec["margin"] is not None else 2e-3 * size
        tol = spec["penetration_tolerance"] if spec["penetration_tolerance"] is not None else 1e-3 * size
        radius = spec["cluster_radius"]
        if radius is None:
            radius = 0.05 * size if max(b.n_render for b in bodies) > 200 else 0.0
        pk, pd = penalty_defaults(self.bodies, spec["dt"], spec["penalty_stiffness"], spec["penalty_damping"],
                                  pairs=self.collision.body_pairs and len(bodies) > 1)
        self.world = World(self.bodies, self.collision, self.joint_rows, spec["dt"], np.array(spec["gravity"]),
                           contact=spec["contact"], friction_model=spec["friction_model"], margin=margin,
                           penetration_tolerance=tol, cluster_radius=radius,
                           penalty_stiffness=pk, penalty_damping=pd,
                           inertial_loads=spec["inertial_loads"], solver=spec["solver"],
                           max_substeps=spec["max_substeps"], transitions=Transitions(self.bodies))
        self.state = self.bodies.state(
            position=centres, orientation=[b["orientation"] for b in spec["body"]], velocity=[b["velocity"] for b in spec["body"]],
            angular_velocity=[b["angular_velocity"] for b in spec["body"]])
        self._geom = geometry(self.bodies, self.collision, self.state)
        self._raw = detect(self.bodies, self.collision, self._geom, margin)
        self._check_start(tol, where)
        # every body anchored and nothing to touch or join: the step is modal (step.modal_step)
        self._modal = bool(np.all(self.bodies.anchored)) and not can_touch(self.world) and self.world.joint_rows is None
        self.info = None
        self.n_steps = 0
        self._held: list[HeldForce] = []      # hold_force() handles
        self._held_cache: dict = {}           # their constant modal forces on linear anchored bodies

        self._once = None                     # apply_force() loads of the next step: (F, tau, g)
        self._constraints: list[Constraint] = []
        self._stages: dict = {}               # body -> (key, its ModalStage, R) (_modal_stages)
        self.constraint_rcond = DEFAULT_RCOND     # the constraint pseudoinverse's truncation (relative)
        self._point_sets: dict = {}
        self._modal_params: dict = {}         # set_modal_parameters() per body
        self._loads_for_acc = None            # the last step's loads with its acceleration-constraint forces
        self._damping0 = [tuple(float(v) for v in (b["damping"] if b["damping"] is not None else m.damping))
                          for b, m in zip(spec["body"], models)]
        self._scripted = []                   # (constraint, path (n, 4) or None, release time or None)
        self.sound = None                     # enable_sound(): the modes' audio (modaldef.sound)
        snd = spec.get("sound") or {}
        if snd.get("enable"):
            self.enable_sound(snd.get("listener"), snd.get("rate", 44100), snd.get("gain", 1.0))
        for kind in ("pin", "drag"):
            for c in spec.get(kind, []):
                self._script(kind, c)

    # ---- construction ------------------------------------------------------------------
    @classmethod
    def from_toml(cls, path) -> "Scene":
        """Read, check and build a scene file (errors name the file, line and key)."""
        return cls(read_scene(path))

    @classmethod
    def from_dict(cls, data: dict, base_dir=".") -> "Scene":
        """Build a scene from a dict with the TOML layout (a body's ``model`` may be a ModalModel)."""
        return cls(check_scene(data, base_dir=base_dir))

    @classmethod
    def from_models(cls, models, dt: float = 1e-3, **options) -> "Scene":
        """A scene of in-memory models, one body each (anchored where the model has fixed nodes),
        at rest at their mesh placement unless options say otherwise: ``body=[{...}, ...]``
        per-body keys (position, velocity, ...) in the order of `models`, and any top-level key
        (gravity, ground, joint, pin, ...)."""
        from ..model import ModalModel

        models = [models] if isinstance(models, ModalModel) else list(models)
        per_body = options.pop("body", [{} for _ in models])
        if len(per_body) != len(models):
            raise OptionError(f"body= has {len(per_body)} entries for {len(models)} models")
        bodies = []
        for m, extra in zip(models, per_body):
            b = {"model": m}
            if m.is_free and not extra.get("hold_frame") and "position" not in extra:
                b["position"] = [float(v) for v in m.center_of_mass]
            b.update(extra)
            bodies.append(b)
        return cls.from_dict({"dt": dt, **options, "body": bodies})

    def _check_start(self, tol, where):
        raw = self._raw
        if not len(raw):
            return
        bad = raw.gap < -tol
        if not np.any(bad):
            return
        c = raw.take(bad)
        i = int(np.argmin(c.gap))
        a, b = int(c.body_a[i]), int(c.body_b[i])
        if b < 0:
            raise OptionError(f"{self.spec['body'][a]['_where']} starts {-c.gap[i]:.4g} m below ground "
                              f"{int(c.ground[i])}; raise its 'position'")
        raise OptionError(f"{self.spec['body'][a]['_where']} and body[{b}] start inside each other "
                          f"(by {-c.gap[i]:.4g} m); move them apart")

    def _script(self, kind: str, c: dict) -> None:
        """A [[pin]] / [[drag]] table: the constraint, made now at the body's nearest surface point."""
        b = c["body"]
        pts = self.surface_point(b, c["point"])
        if kind == "pin":
            h = self.pin(b, pts)
            path = None
        else:
            path = np.asarray(c["path"], float)
            h = self.drag(b, pts, _on_path(path, 0.0))
        self._scripted.append((h, path, c.get("release")))

    # ---- parameters --------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return float(self.state.time)

    @property
    def dt(self) -> float:
        """Step length [s]; settable."""
        return float(self.world.dt)

    @dt.setter
    def dt(self, value) -> None:
        import dataclasses

        self.world = dataclasses.replace(self.world, dt=check_dt(value))

    @property
    def gravity(self) -> np.ndarray:
        """(3,) the gravity acceleration in use [m/s^2]."""
        return np.array(self.world.gravity, float)

    def modal_parameters(self, body: int = 0) -> dict:
        """Body `body`'s modal parameters, as Simulation has them: damping (alpha_K, alpha_M),
        stiffness_scale, n_active_modes, n_modes."""
        b = self._body(body)
        p = self._modal_params.get(b)
        body_ = self.bodies.bodies[b]
        if p is None:
            p = {"damping": self._damping0[b], "stiffness_scale": 1.0, "n_active_modes": body_.n_modes}
        return {**p, "n_modes": body_.n_modes}

    def set_modal_parameters(self, body: int, damping=None, stiffness_scale=None, n_active_modes=None) -> None:
        """Change body `body`'s Rayleigh damping (alpha_K, alpha_M), stiffness scale s > 0
        (eigenvalues s lambda_i) or number of active modes (the first k move, the others are held
        at rest), from the next step on, as Simulation's settable attributes of the same names."""
        import dataclasses

        from ..collision.sweep import sweep_bounds
        from .oscillators import rayleigh_gamma

        b = self._body(body)
        p = self.modal_parameters(b)
        n = p.pop("n_modes")
        if damping is not None:
            p["damping"] = check_damping(damping)
        if stiffness_scale is not None:
            p["stiffness_scale"] = check_stiffness_scale(stiffness_scale)
        if n_active_modes is not None:
            try:
                k = int(n_active_modes)
            except (TypeError, ValueError):
                k = -1
            if not (0 <= k <= n) or k != n_active_modes:
                raise OptionError(f"n_active_modes must be an integer from 0 to {n}, got {n_active_modes!r}")
            p["n_active_modes"] = k
        self._modal_params[b] = p
        old = self.bodies.bodies[b]
        lam = np.maximum(np.asarray(old.model.eigenvalues, float)[:old.n_modes], 0.0) * p["stiffness_scale"]
        new = dataclasses.replace(old, eigenvalues=lam, gamma=np.asarray(rayleigh_gamma(lam, p["damping"]), float))
        bodies = list(self.bodies.bodies)
        bodies[b] = new
        active = np.ones(int(self.bodies.mode_offsets[-1]), bool)
        for i, bd in enumerate(bodies):
            q = self._modal_params.get(i)
            if q is not None:
                active[self.bodies.modes_of(i)] = np.arange(bd.n_modes) < q["n_active_modes"]
        self.bodies = make_body_set(bodies, active)
        self._loads_changed()                         # the held loads' kept modal forces are of the old bodies
        st = self.state.copy()
        st.modal[:, ~active] = 0.0                    # modes switched off start (and stay) at rest
        self.state = st
        self.collision = dataclasses.replace(self.collision, sweep=sweep_bounds(self.bodies))
        self.world = dataclasses.replace(self.world, bodies=self.bodies, collision=self.collision,
                                         transitions=Transitions(self.bodies))
        self._geom = geometry(self.bodies, self.collision, self.state)
        self._raw = detect(self.bodies, self.collision, self._geom, self.world.margin)

    def warp(self, body: int = 0) -> bool:
        """Whether body `body` deforms by modal warping (its ``warp`` key; :meth:`set_warp`)."""
        return bool(self.bodies.bodies[self._body(body)].warp)

    def set_warp(self, body: int | None, on) -> None:
        """Switch modal warping of body `body` (None: every body) on or off from now on (as
        Simulation's settable ``warp``): the state (z, z') is kept, so the drawn shape changes at
        once from the linear to the warped map of the same modal coordinates or back."""
        import dataclasses

        if not isinstance(on, (bool, np.bool_)):
            raise OptionError(f"warp must be True or False, got {on!r}")
        ids = range(self.n_bodies) if body is None else [self._body(body)]
        bodies = list(self.bodies.bodies)
        for b in ids:
            bodies[b] = bodies[b].with_warp(bool(on))
        if all(new is old for new, old in zip(bodies, self.bodies.bodies)):
            return
        self.bodies = make_body_set(bodies, self.bodies.active)
        self._loads_changed()
        grounds = self.collision.grounds
        self.collision = collision_model(self.bodies, grounds, self.collision.body_pairs)
        self.world = dataclasses.replace(self.world, bodies=self.bodies, collision=self.collision)
        self._geom = geometry(self.bodies, self.collision, self.state)
        self._raw = detect(self.bodies, self.collision, self._geom, self.world.margin)
        for c in self._constraints:            # position constraints go on from the new shape
            if c.kind == "position":
                c._start = self._world_points(c._set)

    def set_gravity(self, acceleration=(0.0, 0.0, -9.81)) -> None:
        """Uniform gravity (3,) [m/s^2] from the next step on (None removes it).  It moves a free
        body's frame (its elastic modes are M-orthogonal to it) and deforms an anchored body."""
        import dataclasses

        g = np.zeros(3) if acceleration is None else np.asarray(acceleration, dtype=float)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise OptionError(f"gravity must be a finite 3-vector [m/s^2], got {acceleration!r}")
        self.world = dataclasses.replace(self.world, gravity=g)

    # ---- stepping ----------------------------------------------------------------------
    def _blas(self):
        """The BLAS thread limit of the scene's steps (`blas_threads`, 0: leave the pools alone): a
        step's matrices are small, and on a loaded machine two BLAS threads fight over them."""
        n = self.spec.get("blas_threads", 1)
        if not n:
            import contextlib

            return contextlib.nullcontext()
        return _blas_controller().limit(limits=n, user_api="blas")

    def step(self, n: int = 1):
        """Advance n steps of dt; returns the last StepInfo."""
        if int(n) != n or n < 0:
            raise OptionError(f"step(n) needs an integer n >= 0, got {n!r}")
        if self._quiet():                 # modes only: no matrices to keep BLAS threads off
            self._advance(int(n))
            return self.info
        with self._blas():
            self._advance(int(n))
        return self.info

    def step_with(self, n: int, before=None):
        """Advance n steps of dt like step(n), calling before(self, k) ahead of step k = 0 .. n-1 (to
        update held forces between steps) with the BLAS pools limited once for all n; returns the
        last StepInfo."""
        with self._blas():
            for k in range(int(n)):
                if before is not None:
                    before(self, k)
                self._advance(1)
        return self.info

    def _advance(self, n: int):
        if n > 0 and self._quiet():
            self._modal_run(n)
            return
        for _ in range(n):
            t1 = self.state.time + self.world.dt
            x0 = None if self.sound is None else (self.state.modal.copy(), self.state.time, id(self.bodies))
            self._follow_scripts(t1)
            loads = self._loads()
            pos = [c for c in self._constraints if c.kind == "position"]
            for c in pos:
                self._aim(c)
            # anchored bodies that nothing can touch: each body's ModalStage meets its constraints
            stages = self._modal_stages() if self._constraints and self._modal_world() else None
            acc = [c for c in self._constraints if c.kind == "acceleration"] if stages is None else []
            if acc:
                loads = self._acceleration_forces(acc, loads)
            # the general step's position targets (not needed where the stages meet them and no
            # force bound can send the step there)
            needed = stages is None or any(np.isfinite(c.max_force) for c in self._constraints)
            targets = PositionTargets(pos, self.state.time, t1) if pos and needed else None
            self.state, self._geom, self._raw, self.info = step(self.world, self.state, self._geom, self._raw,
                                                                loads, targets, stages)
            if self.info.modal and stages is not None:
                for b, stage, k, R in stages:
                    for c in stage.constraints:
                        c._impulse = self.world.dt * (stage.force(c) @ R.T)
                for c in pos:
                    c._start = c._goal
                    c._last_target = c._target
            else:
                if targets is not None:
                    for c, sl in targets.slices():
                        c._impulse = self.info.constraint_impulses[sl].reshape(-1, 3)
                        c._start = c._goal.copy()
                        c._last_target = c._target.copy()
                vel = [c for c in self._constraints if c.kind == "velocity"]
                if vel:
                    self._velocity_impulses(vel)
            self._once = None
            self.n_steps += 1
            if x0 is not None:
                self._feed_sound(*x0)

    def _modal_world(self) -> bool:
        """Every body anchored and nothing to touch or join: the world's step is modal (step.modal_step)."""
        return self._modal

    def _quiet(self) -> bool:
        """A modal world whose steps change nothing but the modes under constant loads: no
        constraints, scripts, one-step loads or sound, and no warped body under loads (those
        are pulled back at the current shape)."""
        if not self._modal or self._constraints or self._once is not None or self.sound is not None:
            return False
        if any(h.active for h, _, _ in self._scripted):
            return False
        return not (self.bodies.warped and (self._held or np.any(self.world.gravity)))

    def _modal_run(self, n: int) -> None:
        """n steps of a quiet modal world (see _quiet): the world's step, n at a time."""
        self.state, self._geom, self._raw, self.info = step(self.world, self.state, loads=self._loads(), n=n)
        self.n_steps += n

    def _modal_stages(self) -> list:
        """[(b, ModalStage, k, R)] of the bodies with constraints, aimed at this step's targets:
        each body's stage is made once per constraint set and body parameters (runtime/modal.py)."""
        from .modal import ModalStage

        by_body: dict = {}
        for c in self._constraints:
            by_body.setdefault(c.body, []).append(c)
        out = []
        h = self.world.dt
        for b, cons in by_body.items():
            body = self.bodies.bodies[b]
            # a stage is dropped whenever its body's constraint set changes (_add_constraint,
            # _release_constraint): kept, it is for these constraints; the body may be a new one
            # (set_modal_parameters, set_warp), which the key holds on to (ids are not enough)
            got = self._stages.get(b)
            if got is None or got[0] is not body:
                stage = ModalStage(body.n_modes, body.size)
                stage.warp = body.warp
                stage._configured = None
                R = quat.to_matrix(self.state.orientation[b])
                p = self.state.position[b].copy()
                # targets into the body's frame: positions relative to its centre of mass
                stage.target_of = (lambda c, R=R, p=p: (c._goal - p) @ R if c.kind == "position" else c._target @ R)
                for c in cons:
                    X, B, Th = self._rows_of(c._set)
                    _, Bf, Thf = self._rows_of(c._force_set)
                    n = body.n_modes
                    stage.add(c, B.reshape(-1, n), Bf.reshape(-1, n), None if Th is None else Th.reshape(-1, n),
                              None if Thf is None else Thf.reshape(-1, n), X.reshape(-1) if c.kind == "position" else None)
                got = self._stages[b] = (body, stage, R)
            _, stage, R = got
            stage.rcond = self.constraint_rcond
            p = self._modal_params.get(b)
            k = body.n_modes if p is None else p["n_active_modes"]
            if stage._configured != (h, k):            # its body (the key) is the same object
                stage.configure(body.eigenvalues, body.gamma, h, k)
                stage._configured = (h, k)
            for c in cons:
                stage.retarget(c)
            out.append((b, stage, k, R))
        return out

    def _rows_of(self, ps: PointSet):
        """(X (k, 3) rest points relative to the centre of mass, B (k, 3, n_modes) their modal
        rows, Th (k, 3, n_modes) their rotation rows or None when the body does not warp)."""
        body = self.bodies.bodies[ps.body]
        X = np.einsum("kj,kjc->kc", ps.w, body.point_rest[ps.pts])
        B = np.einsum("kj,kjcm->kcm", ps.w, body.point_basis[ps.pts])
        Th = None if not body.warp else np.einsum("kj,kjcm->kcm", ps.w, body.point_rot[ps.pts])
        return X, B, Th

    # ---- sound ---------------------------------------------------------------------
    def enable_sound(self, listener=None, rate: int = 44100, gain: float = 1.0):
        """Synthesize the sound of every body's modes from now on (modaldef.sound): heard at
        `listener` (3,) [m] (default 1 m above body 0's centre of mass), `rate` [Hz]; returns the
        ModalSound.  audio() gives the samples so far."""
        from ..sound import scene_sound

        self.sound = scene_sound(self, listener, rate, gain)
        self._sound_gain = float(gain)
        return self.sound

    def audio(self) -> np.ndarray:
        """(n_samples,) the sound pressure at the listener since enable_sound() [Pa]."""
        if self.sound is None:
            raise OptionError("this scene makes no sound: call scene.enable_sound() (or set [sound] enable = true "
                              "in the scene file) before stepping")
        return self.sound.audio()

    def _feed_sound(self, modal0, t0: float, bodies_id: int) -> None:
        snd = self.sound
        if bodies_id != id(self.bodies):                  # the modal parameters changed: retune
            from ..sound import scene_sound

            fresh = scene_sound(self, snd.listener, snd.rate, self._sound_gain)
            snd.set_modes(fresh.lam, fresh.gamma, fresh.gains)
        snd.feed(self.world.transitions(self.world.dt), modal0, self.state.modal, t0, self.state.time)

    def _geometry(self):
        """The collision geometry of the current state (computed when a step did not need it)."""
        if self._geom is None:
            self._geom = geometry(self.bodies, self.collision, self.state)
        return self._geom

    def _aim(self, c: Constraint) -> None:
        """This step's goal of a position constraint: its target, or the next point of an
        approach within max_force / mass where the target is out of reach (runtime.targets)."""
        h = self.world.dt
        target_vel = (c._target - c._last_target) / h
        if not np.isfinite(c.max_force):
            c._goal, c._goal_vel = c._target.copy(), target_vel
            return
        # half the force budget for the path, half left for gravity, spin and the rest
        a_max = 0.5 * c.max_force / float(self.bodies.mass[c.body])
        c._goal, c._goal_vel, _ = reachable_goal(c._start, c._goal_vel, c._target, target_vel, a_max, h)

    def _follow_scripts(self, t1: float) -> None:
        for h, path, release in self._scripted:
            if not h.active:
                continue
            if release is not None and t1 > release + 1e-12 * max(1.0, release):
                h.release()
            elif path is not None:
                h.move(_on_path(path, t1))

    # ---- points ------------------------------------------------------------------------
    def _body(self, body) -> int:
        try:
            b = int(body)
        except (TypeError, ValueError):
            b = None
        if b is None or b != body or not 0 <= b < self.n_bodies:
            raise OptionError(f"body {body!r} is not in the scene: it has {self.n_bodies} bodies, "
                              f"numbered 0 to {self.n_bodies - 1}")
        return b

    def surface_point(self, body: int, point) -> Points:
        """The material point of body `body`'s render surface nearest to the world point (3,) now
        (a Points.surface of one point: it follows the body however it moves and deforms)."""
        from ..viewer.picking import nearest_surface_point

        b = self._body(body)
        p = np.asarray(point, float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise OptionError(f"a world point must be 3 finite numbers [m], got {point!r}")
        sp, _ = nearest_surface_point(p, self._geometry().verts[b], self.bodies.bodies[b].faces)
        return Points.surface([sp.face], sp.bary[None])

    def _point_set(self, body: int, points) -> PointSet:
        """Points of body `body` as weighted body points (made once per body and points)."""
        b = self._body(body)
        p = as_points(points)
        key = (b, p.key)
        got = self._point_sets.get(key)
        if got is None:
            body_ = self.bodies.bodies[b]
            model = body_.model
            p.check(model)
            k = len(p)
            if k == 0:
                raise OptionError("no points given")
            if p.kind == "vertices":
                pts, w = np.repeat(p.ids[:, None], 3, axis=1), np.tile([1.0, 0.0, 0.0], (k, 1))
            elif p.kind == "surface":
                pts, w = np.asarray(body_.faces)[p.ids], np.asarray(p.bary, float)
            else:
                # nodes and embedded points become points of the body's own table
                rest = p.rest_positions(model) - body_.com
                basis = p.modal_rows(model).reshape(k, 3, body_.n_modes)
                rot = np.asarray(p.matrix(model) @ model.mode_rotations).reshape(k, 3, body_.n_modes)
                ids = body_.add_points(p.key, rest, basis, rot)
                pts, w = np.repeat(ids[:, None], 3, axis=1), np.tile([1.0, 0.0, 0.0], (k, 1))
            got = self._point_sets[key] = PointSet(b, p, pts, w)
        return got

    def _local(self, ps: PointSet, z: np.ndarray):
        """(p (k, 3) deformed points, J (k, 3, n_modes_b) their modal Jacobian) of a point set at
        modal coordinates z, body frame: X + B z and B, or warped (rigid.body.deformed_points)."""
        return deformed_points(*self._rows_of(ps), z)

    def _world_points(self, ps: PointSet, state=None) -> np.ndarray:
        st = self.state if state is None else state
        b = ps.body
        pl, _ = self._local(ps, st.modal[0, self.bodies.modes_of(b)])
        R = quat.to_matrix(st.orientation[b])
        return pl @ R.T + st.position[b]

    def _world_point_velocities(self, ps: PointSet, state=None) -> np.ndarray:
        st = self.state if state is None else state
        b = ps.body
        s = self.bodies.modes_of(b)
        pl, B = self._local(ps, st.modal[0, s])
        R = quat.to_matrix(st.orientation[b])
        w = self.bodies.angular_velocity(st, quat.to_matrix(st.orientation))[b]
        r = pl @ R.T
        return st.velocity[b] + np.cross(w, r) + (B @ st.modal[1, s]) @ R.T

    def point_positions(self, body: int, points) -> np.ndarray:
        """(k, 3) world positions of points of body `body` [m]."""
        return self._world_points(self._point_set(body, points))

    def point_velocities(self, body: int, points) -> np.ndarray:
        """(k, 3) world velocities of points of body `body` [m/s]."""
        return self._world_point_velocities(self._point_set(body, points))

    # ---- loads -------------------------------------------------------------------------
    def _generalized(self, b: int, ps: PointSet | None, vectors: np.ndarray, torque=None, state=None):
        """(F (3,), tau (3,), g (n_modes_b,)) of world forces (k, 3) at points ps of body b (None:
        one force at the centre of mass), plus a world torque; the frame's part is zero when anchored."""
        st = self.state if state is None else state
        body = self.bodies.bodies[b]
        g = np.zeros(body.n_modes)
        if body.anchored:                   # the frame takes nothing: the modal part only
            if ps is not None:
                _, B = self._local(ps, st.modal[0, self.bodies.modes_of(b)])   # warped: B is J, g = J^T f
                g = np.einsum("kcm,kc->m", B, vectors @ quat.to_matrix(st.orientation[b]))
            return np.zeros(3), np.zeros(3), g
        F = vectors.sum(axis=0)
        tau = np.zeros(3) if torque is None else np.asarray(torque, float).copy()
        if ps is not None:
            pl, B = self._local(ps, st.modal[0, self.bodies.modes_of(b)])     # warped: B is J, g = J^T f
            R = quat.to_matrix(st.orientation[b])
            r = pl @ R.T
            tau += np.cross(r, vectors).sum(axis=0)
            g = np.einsum("kcm,kc->m", B, vectors @ R)
        return F, tau, g

    def _vectors(self, body, points, values, what):
        b = self._body(body)
        if points is None:
            if self.bodies.bodies[b].anchored:
                raise OptionError(f"body {b} is anchored: give the points the {what} act at")
            return b, None, point_vectors(values, 1, what)
        ps = self._point_set(b, points)
        return b, ps, point_vectors(values, len(ps), what)

    def _add_load(self, b, gen, once=True):
        B = self.n_bodies
        F, tau, g = self._once if self._once is not None else (np.zeros((B, 3)), np.zeros((B, 3)),
                                                                 np.zeros(self.state.modal.shape[1]))
        F[b] += gen[0]
        tau[b] += gen[1]
        g[self.bodies.modes_of(b)] += gen[2]
        self._once = (F, tau, g)

    def apply_force(self, body: int, points, forces) -> None:
        """Forces (k, 3) [N] (or (3,) on every point) at points of `body`, held over the next step
        only (points None: one force at a free body's centre of mass)."""
        b, ps, f = self._vectors(body, points, forces, "forces")
        self._add_load(b, self._generalized(b, ps, f))

    def apply_impulse(self, body: int, points, impulses) -> None:
        """Impulses (k, 3) [N s] at points of `body` (None: a free body's centre of mass), at the
        start of the next step: the body's momentum changes by their sum at once."""
        b, ps, j = self._vectors(body, points, impulses, "impulses")
        F, tau, g = self._generalized(b, ps, j)
        if self.bodies.active is not None:
            g = g * self.bodies.active[self.bodies.modes_of(b)]
        st = self.state.copy()
        if not self.bodies.bodies[b].anchored:
            st.velocity[b] += F / self.bodies.mass[b]
            st.angular_momentum[b] += tau
        st.modal[1, self.bodies.modes_of(b)] += g
        self.state = st

    def apply_modal_force(self, body: int, g) -> None:
        """A modal force g (n_modes_b,) [N per unit modal mass] on body `body`'s modes, held over
        the next step only."""
        b = self._body(body)
        self._add_load(b, (np.zeros(3), np.zeros(3), self._modal_vector(b, g, "g")))

    def apply_modal_impulse(self, body: int, j) -> None:
        """A modal impulse j (n_modes_b,): a jump of body `body`'s modal velocities, now."""
        b = self._body(body)
        j = self._modal_vector(b, j, "j")
        if self.bodies.active is not None:
            j = j * self.bodies.active[self.bodies.modes_of(b)]
        st = self.state.copy()
        st.modal[1, self.bodies.modes_of(b)] += j
        self.state = st

    def set_modal_state(self, body: int, z, zdot) -> None:
        """Set body `body`'s modal coordinates and velocities, (n_modes_b,) each (modes switched
        off by set_modal_parameters are kept at rest)."""
        b = self._body(body)
        st = self.state.copy()
        s = self.bodies.modes_of(b)
        for row, (name, v) in enumerate((("z", z), ("zdot", zdot))):
            a = self._modal_vector(b, v, name)
            st.modal[row, s] = a if self.bodies.active is None else a * self.bodies.active[s]
        self.state = st
        self._geom, self._raw = None, None
        for stage in self._stages.values():
            stage[1].solved = False

    def _modal_vector(self, b: int, v, name: str) -> np.ndarray:
        n = self.bodies.bodies[b].n_modes
        a = np.asarray(v, dtype=float)
        if a.shape != (n,) or not np.all(np.isfinite(a)):
            raise OptionError(f"{name} must be a finite ({n},) modal vector of body {b}, got shape {a.shape}")
        return a

    def hold_force(self, body: int, points, forces, torque=None) -> HeldForce:
        """Hold forces (k, 3) [N] at points of `body` (None: a free body's centre of mass), plus an
        optional world torque (3,) [N m], on every step until the handle is released; each force
        keeps its world direction and acts at its material point wherever the body has moved.
        handle.set(forces, torque=None) changes it."""
        b, ps, f = self._vectors(body, points, forces, "forces")
        h = HeldForce(self, ps.points if ps is not None else None, f)
        h.body, h._set, h.torque = b, ps, None if torque is None else np.asarray(torque, float).reshape(3)
        self._held.append(h)
        self._loads_changed()
        return h

    @property
    def held_forces(self) -> tuple:
        """The active hold_force() handles."""
        return tuple(self._held)

    def _loads_changed(self) -> None:
        """(HeldForce.set) Held loads are taken at the current state at every step; the modal
        forces of those on linear anchored bodies, which do not change with the state, are kept
        until a load changes."""
        self._held_cache.clear()

    def _release_load(self, h: HeldForce) -> None:
        self._held = [o for o in self._held if o is not h]
        self._loads_changed()

    def _held_generalized(self, h: HeldForce):
        """(F, tau, g) of held force h now: kept for a linear anchored body (constant), else computed."""
        body = self.bodies.bodies[h.body]
        if not body.anchored or body.warp:
            return self._generalized(h.body, h._set, h.forces.reshape(-1, 3), h.torque)
        key = id(h)                                   # a held handle (alive while it is held)
        got = self._held_cache.get(key)
        if got is None:
            got = self._held_cache[key] = self._generalized(h.body, h._set, h.forces.reshape(-1, 3), h.torque)
        return got

    def _loads(self):
        """(F, tau, g) user loads of the next step (held + one-step), or None."""
        if not self._held and self._once is None:
            return None
        if self._once is None and self._held_cache.get("all") is not None:
            return self._held_cache["all"]            # only held loads, all of them constant
        B = self.n_bodies
        if self._once is not None:
            F, tau, g = (a.copy() for a in self._once)
        else:
            F, tau, g = np.zeros((B, 3)), np.zeros((B, 3)), np.zeros(self.state.modal.shape[1])
        for h in self._held:
            f, t_, gg = self._held_generalized(h)
            F[h.body] += f
            tau[h.body] += t_
            g[self.bodies.modes_of(h.body)] += gg
        if self._once is None and all(self.bodies.bodies[h.body].anchored and not self.bodies.bodies[h.body].warp
                                      for h in self._held):
            for a in (F, tau, g):
                a.setflags(write=False)
            self._held_cache["all"] = (F, tau, g)
        return F, tau, g

    # ---- manipulation constraints -------------------------------------------------------
    def pin(self, body: int, points, force_points=None) -> Constraint:
        """Hold points of `body` where they are now (a position constraint)."""
        ps = self._point_set(body, points)
        return self._add_constraint("position", ps, force_points, self._world_points(ps))

    def drag(self, body: int, points, targets, force_points=None) -> Constraint:
        """Move points of `body` to world positions targets (k, 3) [m] at the end of each step (the
        target moves linearly from its last value over the step); move it with ``handle.move``."""
        ps = self._point_set(body, points)
        return self._add_constraint("position", ps, force_points, point_vectors(targets, len(ps), "targets"))

    def constrain_velocity(self, body: int, points, velocities, force_points=None) -> Constraint:
        """Make the points' world velocities (k, 3) [m/s] equal the targets at the end of each step
        (an impulse at the end of the step)."""
        ps = self._point_set(body, points)
        return self._add_constraint("velocity", ps, force_points, point_vectors(velocities, len(ps), "velocities"))

    def constrain_acceleration(self, body: int, points, accelerations, force_points=None) -> Constraint:
        """Make the points' world accelerations (k, 3) [m/s^2] equal the targets at the end of each
        step, by a force held over it (with that step's other held loads; see runtime.targets)."""
        ps = self._point_set(body, points)
        return self._add_constraint("acceleration", ps, force_points,
                                    point_vectors(accelerations, len(ps), "accelerations"))

    @property
    def constraints(self) -> tuple:
        """The active constraints."""
        return tuple(self._constraints)

    def release_all(self) -> None:
        """Release every constraint."""
        for c in list(self._constraints):
            c.release()

    def _add_constraint(self, kind: str, ps: PointSet, force_points, target) -> Constraint:
        phi = ps
        if force_points is not None and as_points(force_points).key != ps.points.key:
            if not self._modal_world():
                raise OptionError("the constraint forces can act at other points (force_points) only in a "
                                  "scene of anchored bodies with nothing to touch (no grounds, no colliding "
                                  "pairs, no joints); here they act at the constrained points themselves")
            phi = self._point_set(ps.body, force_points)
        c = Constraint(self, kind, ps.points, phi.points, target)
        c.body, c._set, c._force_set = ps.body, ps, phi
        # the largest force per point and axis [N]: far above any feasible drag, finite so that a
        # target inside an obstacle gives a capped pull, not forces without bound (runtime.targets)
        c.max_force = MAX_FORCE_G * 9.81 * float(self.bodies.mass[ps.body])
        if kind == "position":
            # the point goes from where it is (at rest relative to the frame's own motion) to the
            # target: _start/_goal the goal at the start and end of the step, _last_target the
            # target one step ago
            c._start = self._world_points(ps)
            c._goal, c._goal_vel = c._start.copy(), self._world_point_velocities(ps)
            c._last_target = c._target.copy()
        c._impulse = np.zeros((len(ps), 3))
        self._constraints.append(c)
        self._stages.pop(ps.body, None)              # its body's constraint set changed
        return c

    def constraint_report(self, body: int = 0) -> ConstraintReport | None:
        """How the last step met body `body`'s constraints when its world is modal (anchored bodies
        that nothing can touch: rank, rows, residual; runtime/constraints.py), else None."""
        got = self._stages.get(self._body(body))
        return None if got is None or self.info is None or not self.info.modal else got[1].report()

    def _move_constraint(self, c: Constraint, target) -> None:
        if not c.active:
            raise OptionError("this constraint was released; create a new one")
        c._target = np.array(point_vectors(target, len(c.points), "targets"), dtype=float)

    def _release_constraint(self, c: Constraint) -> None:
        c.active = False
        self._constraints = [o for o in self._constraints if o is not c]
        self._stages.pop(c.body, None)               # its body's constraint set changed

    def _constraint_force(self, c: Constraint) -> np.ndarray:
        """(k, 3) [N] the constraint's force over the last step (its impulse / dt)."""
        return c._impulse / self.world.dt

    def _constraint_error(self, c: Constraint) -> float:
        if not c.active:
            return 0.0
        if c.kind == "position":
            now = self._world_points(c._set)
        elif c.kind == "velocity":
            now = self._world_point_velocities(c._set)
        elif self.info is not None and self.info.modal and c.body in self._stages:
            return self._stages[c.body][1].error(c)          # the modal step's own end-of-step miss
        else:
            now = self._point_accelerations(c._set, self.state, self._loads_for_acc)
        return float(np.abs(now - c._target).max())

    def _velocity_impulses(self, cons) -> None:
        """End-of-step impulses that set the velocity constraints' points to their targets."""
        rows = Rows.concatenate([c._set.rows() for c in cons])
        target = np.concatenate([c._target.reshape(-1) for c in cons])
        lin = linearize(self.bodies, self.state, rows)
        K = responses(self.bodies, lin, [(1.0, 1.0, 1.0)])[0]
        v = row_velocities(self.bodies, self.state, rows)
        lam = np.linalg.lstsq(K, target - v, rcond=1e-12)[0]
        self.state = apply_impulse(self.bodies, self.state, lin, lam)
        r0 = 0
        for c in cons:
            n = 3 * len(c._set)
            c._impulse = lam[r0:r0 + n].reshape(-1, 3)
            r0 += n

    def _point_accelerations(self, ps: PointSet, state, loads):
        """(k, 3) world accelerations of points at `state` under held loads (F, tau, g) (all
        bodies; with gravity): rigid (paper eq. 20) plus modal, z'' = g - gamma z' - lambda z."""
        b = ps.body
        body = self.bodies.bodies[b]
        F, tau, g = external_forces(self.world, state, loads)
        s = self.bodies.modes_of(b)
        R = quat.to_matrix(state.orientation[b])
        z, zd = state.modal[0, s], state.modal[1, s]
        pl, B = self._local(ps, z)                  # warped: J z'' (the J' z' term left out)
        zdd = g[s] - body.gamma * zd - body.eigenvalues * z
        if self.bodies.active is not None:
            zdd = zdd * self.bodies.active[s]
        r = pl @ R.T
        vl = (B @ zd) @ R.T
        al = (B @ zdd) @ R.T
        if body.anchored:
            return al
        w = self.bodies.angular_velocity(state, quat.to_matrix(state.orientation))[b]
        Iw = R @ self.bodies.inertia_inv[b] @ R.T
        alpha = Iw @ (tau[b] - np.cross(w, state.angular_momentum[b]))
        return (F[b] / self.bodies.mass[b] + np.cross(alpha, r) + np.cross(w, np.cross(w, r))
                + 2.0 * np.cross(w, vl) + al)

    def _acceleration_forces(self, cons, loads):
        """The loads of the step plus the held forces that give the acceleration constraints'
        points their target accelerations at the end of the step (Newton on the step's own
        dynamics, contact left out)."""
        B = self.n_bodies
        base = loads if loads is not None else (np.zeros((B, 3)), np.zeros((B, 3)),
                                                np.zeros(self.state.modal.shape[1]))
        rows = Rows.concatenate([c._set.rows() for c in cons])
        target = np.concatenate([c._target.reshape(-1) for c in cons])
        h = self.world.dt
        tr = self.world.transitions(h)
        cacc = 1.0 - self.bodies.gamma * tr.hold[1] - self.bodies.eigenvalues * tr.hold[0]
        lam = np.zeros(len(rows))

        def total(lam_, state):
            lin_ = linearize(self.bodies, state, rows)
            from ..contact.rows import generalized

            Fc, tc, gc = generalized(self.bodies, lin_, lam_, state.modal.shape[1])
            return (base[0] + Fc, base[1] + tc, base[2] + gc)

        def accel(lam_):
            ld = total(lam_, self.state)
            end = advance(self.bodies, self.world.transitions, self.state, h, *external_forces(self.world,
                          self.state, ld), inertial=self.world.inertial_loads)
            return np.concatenate([self._point_accelerations(c._set, end, ld).reshape(-1) for c in cons])

        lin = linearize(self.bodies, self.state, rows)
        K = responses(self.bodies, lin, [(1.0, 1.0, cacc)])[0]
        for _ in range(12):
            res = accel(lam) - target
            if np.max(np.abs(res)) <= 1e-12 * max(1.0, float(np.abs(target).max())):
                break
            lam -= np.linalg.lstsq(K, res, rcond=1e-12)[0]
        r0 = 0
        for c in cons:
            n = 3 * len(c._set)
            c._impulse = h * lam[r0:r0 + n].reshape(-1, 3)
            r0 += n
        out = total(lam, self.state)
        self._loads_for_acc = out
        return out

    # ---- state as arrays ---------------------------------------------------------------
    @property
    def n_bodies(self) -> int:
        return self.bodies.n_bodies

    @property
    def anchored(self) -> np.ndarray:
        """(n_bodies,) bool: which bodies are anchored."""
        return self.bodies.anchored.copy()

    @property
    def masses(self) -> np.ndarray:
        """(n_bodies,) [kg]."""
        return self.bodies.mass.copy()

    @property
    def inertias(self) -> np.ndarray:
        """(n_bodies, 3, 3) body frame, about the centre of mass [kg m^2]."""
        return np.array([b.inertia for b in self.bodies.bodies])

    @property
    def body_positions(self) -> np.ndarray:
        """(n_bodies, 3) world centres of mass of the body frames [m] (fixed for anchored bodies)."""
        return self.state.position.copy()

    @property
    def body_orientations(self) -> np.ndarray:
        """(n_bodies, 4) unit quaternions (w, x, y, z), body -> world."""
        return self.state.orientation.copy()

    @property
    def body_velocities(self) -> np.ndarray:
        """(n_bodies, 3) world velocities of the frames' centres of mass [m/s]."""
        return self.state.velocity.copy()

    @property
    def body_angular_velocities(self) -> np.ndarray:
        """(n_bodies, 3) world angular velocities of the frames [rad/s]."""
        return self.bodies.angular_velocity(self.state)

    @property
    def body_angular_momenta(self) -> np.ndarray:
        """(n_bodies, 3) world angular momenta about the centres of mass [kg m^2/s]."""
        return self.state.angular_momentum.copy()

    def _nodes(self, b: int, velocities: bool = False):
        """(X (n_nodes, 3) rest relative to the centre of mass, u (n_nodes, 3) body-frame
        displacements, v body-frame deformation velocities or None) of body b (warped if it warps)."""
        body = self.bodies.bodies[b]
        s = self.bodies.modes_of(b)
        u, v = body.node_motion(self.state.modal[0, s], self.state.modal[1, s] if velocities else None)
        return np.asarray(body.model.rest_positions, float) - body.com, u, v

    def positions(self, body: int = 0) -> np.ndarray:
        """(n_nodes, 3) world positions of body `body`'s tet-mesh nodes [m]."""
        b = self._body(body)
        X, u, _ = self._nodes(b)
        R = quat.to_matrix(self.state.orientation[b])
        return (X + u) @ R.T + self.state.position[b]

    def velocities(self, body: int = 0) -> np.ndarray:
        """(n_nodes, 3) world velocities of body `body`'s nodes [m/s]."""
        b = self._body(body)
        X, u, v = self._nodes(b, velocities=True)
        R = quat.to_matrix(self.state.orientation[b])
        w = self.body_angular_velocities[b]
        r = (X + u) @ R.T
        return self.state.velocity[b] + np.cross(w, r) + v @ R.T

    def displacements(self, body: int = 0) -> np.ndarray:
        """(n_nodes, 3) elastic node displacements W z of body `body` in world axes [m] (the
        deformation, warped if the body warps; a free body's rigid motion is its frame's)."""
        b = self._body(body)
        _, u, _ = self._nodes(b)
        R = quat.to_matrix(self.state.orientation[b])
        return u @ R.T

    def surface_positions(self, body: int = 0) -> np.ndarray:
        """(n_render_b, 3) world positions of body `body`'s deformed render surface [m] (a copy)."""
        return self._geometry().verts[self._body(body)].copy()

    def vertices(self, body: int = 0) -> np.ndarray:
        """The same as :meth:`surface_positions` (the name of the output file's arrays)."""
        return self.surface_positions(body)

    def faces(self, body: int = 0) -> np.ndarray:
        """(n_faces_b, 3) body `body`'s render triangles."""
        return self.bodies.bodies[self._body(body)].faces

    def modal_state(self, body: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(z, zdot): copies of body `body`'s modal coordinates and velocities, (n_modes_b,) each."""
        s = self.bodies.modes_of(self._body(body))
        return self.state.modal[0, s].copy(), self.state.modal[1, s].copy()

    def modal_coordinates(self, body: int = 0) -> np.ndarray:
        """(n_modes_b,) body `body`'s modal coordinates z."""
        return self.modal_state(body)[0]

    @property
    def contact_count(self) -> int:
        return 0 if self.info is None else self.info.n_contacts

    def energies(self) -> dict:
        """Per body (n_bodies,) [J]: "kinetic" of the frame, "elastic" of the modes (strain and
        deformation kinetic energy), "potential" of gravity (the deformation's share included for
        anchored bodies)."""
        g = self.world.gravity
        pe = -self.bodies.mass * (self.state.position @ g)
        for b in np.nonzero(self.bodies.anchored)[0]:
            body = self.bodies.bodies[b]
            if body.n_modes:
                R = quat.to_matrix(self.state.orientation[b])
                if body.warp:             # -sum m_i g . d_i with the warped displacements
                    pe[b] -= float(body.node_masses() @ (self._nodes(b)[1] @ (R.T @ g)))
                else:
                    pe[b] -= float((body.gravity_basis @ (R.T @ g)) @ self.state.modal[0, self.bodies.modes_of(b)])
        return {"kinetic": kinetic_energy(self.bodies, self.state), "elastic": modal_energy(self.bodies, self.state),
                "potential": pe}

    def energy(self) -> float:
        """Total mechanical energy [J]: the sum of energies() over its kinds and the bodies."""
        return float(sum(v.sum() for v in self.energies().values()))

    def min_ground_gap(self) -> float:
        """The lowest signed distance of any movable render vertex to any ground (inf without
        grounds; an anchored body's fixed vertices are left out: they never move)."""
        out = np.inf
        for g in self.collision.grounds:
            for b, V in enumerate(self._geometry().verts):
                body = self.bodies.bodies[b]
                if body.anchored:
                    V = V[body.movable]
                if len(V):
                    out = min(out, float(np.min((V - g.point) @ g.normal)))
        return out

    # ---- recording ---------------------------------------------------------------------
    def frame(self) -> dict:
        """The current state as the arrays of one output frame."""
        d = {"time": self.time, "body_positions": self.body_positions, "body_orientations": self.body_orientations,
             "body_velocities": self.body_velocities, "body_angular_velocities": self.body_angular_velocities,
             "contact_counts": self.contact_count}
        for b in range(self.n_bodies):
            d[f"vertices_{b}"] = self.surface_positions(b)
            d[f"modal_coordinates_{b}"] = self.modal_coordinates(b)
        return d

    def run(self, duration: float | None = None, fps: float | None = None, progress: bool = False,
            callback=None) -> dict:
        """Step for `duration` [s] (default the scene's), recording a frame at the step nearest to
        every multiple of 1/fps (and the last step); returns the arrays of the output file (see
        docs/scenes.md)."""
        duration = self.spec["duration"] if duration is None else float(duration)
        fps = self.spec["fps"] if fps is None else float(fps)
        dt = self.world.dt
        n_steps = int(round(duration / dt))
        # frame j is recorded at the step nearest to j / fps (every step when dt > 1 / fps), so
        # the frames keep the requested rate on average (within dt / 2 each) whatever dt is
        per_frame = 1.0 / (fps * dt)
        j, mark = 1, max(1, int(round(per_frame)))
        frames = [self.frame()]
        bar = None
        if progress:
            import sys

            from tqdm import tqdm

            bar = tqdm(total=n_steps, desc="simulate", unit="step", file=sys.stderr, disable=None)
        with self._blas():
            for k in range(1, n_steps + 1):
                self._advance(1)
                if bar is not None:
                    bar.update(1)
                if k >= mark or k == n_steps:
                    frames.append(self.frame())
                    if callback is not None:
                        callback(self)
                    while mark <= k:
                        j += 1
                        mark = int(round(j * per_frame))
        if bar is not None:
            bar.close()
        return self.recording(frames)

    def recording(self, frames: list) -> dict:
        """The arrays of a run (the .npz output's keys, docs/scenes.md) from a list of frame()s:
        per-frame arrays stacked (F, ...), plus the bodies' masses, inertias, anchoring and faces
        and the grounds."""
        out = {"time": np.array([f["time"] for f in frames]), "body_masses": self.masses,
               "body_inertias": self.inertias, "body_anchored": self.anchored}
        for key in frames[0]:
            if key != "time":
                out[key] = np.array([f[key] for f in frames])
        for b in range(self.n_bodies):
            out[f"faces_{b}"] = self.faces(b)
        out["ground_points"] = np.array([g.point for g in self.collision.grounds]).reshape(-1, 3)
        out["ground_normals"] = np.array([g.normal for g in self.collision.grounds]).reshape(-1, 3)
        return out


def frame_rate(times) -> float | None:
    """The mean frame rate [1/s] of a recording's frame times (F,): (F - 1) over the time they
    span (frames sit at the steps nearest to multiples of 1/fps, so their spacing varies by up to
    a step); None for a single frame."""
    t = np.asarray(times, dtype=float)
    if len(t) < 2 or not t[-1] > t[0]:
        return None
    return float((len(t) - 1) / (t[-1] - t[0]))


def _on_path(path: np.ndarray, t: float) -> np.ndarray:
    """(3,) the point of keyframes path (n, 4) rows (t, x, y, z) at time t (linear, held at the ends)."""
    return np.array([np.interp(t, path[:, 0], path[:, c]) for c in (1, 2, 3)])


def _without_modes(m):
    """A copy of model m with no elastic modes (a rigid body)."""
    import dataclasses

    k = 0
    return dataclasses.replace(m, eigenvalues=m.eigenvalues[:k], modes=m.modes[:, :k], residuals=m.residuals[:k],
                               mode_rotations=m.mode_rotations[:, :k])


def _joint_rows(joint_refs, joints) -> Rows | None:
    if not joint_refs:
        return None
    rows = []
    for refs, j in zip(joint_refs, joints):
        (a, pa) = refs[0]
        b, pb = refs[1] if len(refs) == 2 else (-1, 0)
        for axis in range(3):
            d = np.zeros(3)
            d[axis] = 1.0
            rows.append((a, pa, b, pb, np.array(j["point"]), d))
    n = len(rows)
    one = np.zeros((n, 3))
    one[:, 0] = 1.0
    return Rows(body_a=np.array([r[0] for r in rows], np.int64),
                pts_a=np.repeat(np.array([r[1] for r in rows], np.int64)[:, None], 3, axis=1), w_a=one.copy(),
                body_b=np.array([r[2] for r in rows], np.int64),
                pts_b=np.repeat(np.array([r[3] for r in rows], np.int64)[:, None], 3, axis=1),
                w_b=np.where(np.array([r[2] for r in rows])[:, None] >= 0, one, 0.0),
                world_b=np.array([r[4] for r in rows]), direction=np.array([r[5] for r in rows]),
                lower=np.full(n, -np.inf), upper=np.full(n, np.inf))
