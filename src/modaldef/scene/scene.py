"""Scene: free bodies, grounds and joints from a TOML file or a dict, stepped from Python.

>>> scene = Scene.from_toml("examples/01_drop/scene.toml")      # doctest: +SKIP
>>> for _ in range(100):
...     scene.step()
>>> scene.positions.shape                                        # doctest: +SKIP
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
from ..rigid.body import make_body
from ..rigid.motion import Transitions, kinetic_energy, modal_energy
from ..rigid.state import make_body_set
from .step import World, step
from .toml import check_scene, read_scene

_MODEL_CACHE: dict = {}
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
    key = ("src", src, os.path.getmtime(src) if b["mesh"] else 0, tuple(sorted(opts.items())))
    if key not in _MODEL_CACHE:
        _MODEL_CACHE[key] = modaldef.precompute(src, **opts)
    return _MODEL_CACHE[key]


class Scene:
    """A running free-body scene: `step()` advances dt; the properties give the state as arrays."""

    def __init__(self, spec: dict):
        self.spec = spec
        where = spec["_where"]
        models = []
        for b in spec["body"]:
            try:
                models.append(_model_for(b))
            except OptionError as exc:
                raise OptionError(f"{b['_where']}: {exc}") from None
        # joint anchors become extra points of each body (body frame, relative to the centre of mass)
        extra = [[] for _ in models]
        joint_refs = []
        for j in spec["joint"]:
            refs = []
            for bi in j["bodies"]:
                bb = spec["body"][bi]
                q = quat.normalize(np.array(bb["orientation"]))
                local = quat.to_matrix(q).T @ (np.array(j["point"]) - np.array(bb["position"]))
                refs.append((bi, models[bi].n_render_vertices + len(extra[bi])))
                extra[bi].append(local)
            joint_refs.append(refs)
        bodies = []
        for i, (b, m) in enumerate(zip(spec["body"], models)):
            if not m.is_free:
                raise OptionError(f"{b['_where']}: the model has fixed nodes; scene bodies must be free")
            if b["modes"] == 0:
                m = _without_modes(m)
            bodies.append(make_body(m, name=b["name"], damping=b["damping"], friction=b["friction"],
                                    extra_points=np.array(extra[i]) if extra[i] else None,
                                    inertial_loads=spec["inertial_loads"]))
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
        B = self.bodies.n_bodies
        self.state = self.bodies.state(
            position=[b["position"] for b in spec["body"]], orientation=[b["orientation"] for b in spec["body"]],
            velocity=[b["velocity"] for b in spec["body"]],
            angular_velocity=[b["angular_velocity"] for b in spec["body"]])
        self._geom = geometry(self.bodies, self.collision, self.state)
        self._raw = detect(self.bodies, self.collision, self._geom, margin)
        self._check_start(tol, where)
        self.info = None
        self.n_steps = 0
        self._loads = None
        self._held: dict = {}   # hold_force() loads by key: (body, force, torque, modal load)
        assert B == len(spec["body"])

    # ---- construction ------------------------------------------------------------------
    @classmethod
    def from_toml(cls, path) -> "Scene":
        """Read, check and build a scene file (errors name the file, line and key)."""
        return cls(read_scene(path))

    @classmethod
    def from_dict(cls, data: dict, base_dir=".") -> "Scene":
        """Build a scene from a dict with the TOML layout."""
        return cls(check_scene(data, base_dir=base_dir))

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
        with self._blas():
            self._advance(n)
        return self.info

    def _advance(self, n: int):
        for _ in range(n):
            self.state, self._geom, self._raw, self.info = step(self.world, self.state, self._geom,
                                                                self._raw, self._loads)
            self.n_steps += 1

    def apply_force(self, body: int, force, point=None):
        """Hold a world force [N] at a world point (default the centre of mass) on `body` from now on,
        replacing the force this method held on that body before (zeros remove it); it drives the
        rigid part and the modes (paper eq. 21).  hold_force() keeps several named loads."""
        self.hold_force(("apply_force", int(body)), body, force, point)

    # ---- state as arrays ---------------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self.state.time)

    @property
    def n_bodies(self) -> int:
        return self.bodies.n_bodies

    @property
    def masses(self) -> np.ndarray:
        return self.bodies.mass.copy()

    @property
    def inertias(self) -> np.ndarray:
        """(n_bodies, 3, 3) body frame, about the centre of mass."""
        return np.array([b.inertia for b in self.bodies.bodies])

    @property
    def positions(self) -> np.ndarray:
        return self.state.position.copy()

    @property
    def orientations(self) -> np.ndarray:
        return self.state.orientation.copy()

    @property
    def velocities(self) -> np.ndarray:
        return self.state.velocity.copy()

    @property
    def angular_velocities(self) -> np.ndarray:
        return self.bodies.angular_velocity(self.state)

    @property
    def angular_momenta(self) -> np.ndarray:
        return self.state.angular_momentum.copy()

    def vertices(self, b: int) -> np.ndarray:
        """(n_render_b, 3) world positions of body b's deformed render surface."""
        return self._geom.verts[b].copy()

    def faces(self, b: int) -> np.ndarray:
        return self.bodies.bodies[b].faces

    def modal_coordinates(self, b: int) -> np.ndarray:
        return self.state.modal[0, self.bodies.modes_of(b)].copy()

    @property
    def contact_count(self) -> int:
        return 0 if self.info is None else self.info.n_contacts

    def energies(self) -> dict:
        """Rigid kinetic, elastic (modal) and gravitational energy per body [J]."""
        pe = -self.bodies.mass * (self.state.position @ self.world.gravity)
        return {"kinetic": kinetic_energy(self.bodies, self.state), "elastic": modal_energy(self.bodies, self.state),
                "potential": pe}

    def min_ground_gap(self) -> float:
        """The lowest signed distance of any render vertex to any ground (inf without grounds)."""
        out = np.inf
        for g in self.collision.grounds:
            for V in self._geom.verts:
                out = min(out, float(np.min((V - g.point) @ g.normal)))
        return out

    # ---- recording ---------------------------------------------------------------------
    def frame(self) -> dict:
        """The current state as the arrays of one output frame."""
        d = {"time": self.time, "body_positions": self.positions, "body_orientations": self.orientations,
             "body_velocities": self.velocities, "body_angular_velocities": self.angular_velocities,
             "contact_counts": self.contact_count}
        for b in range(self.n_bodies):
            d[f"vertices_{b}"] = self.vertices(b)
            d[f"modal_coordinates_{b}"] = self.modal_coordinates(b)
        return d

    def run(self, duration: float | None = None, fps: float | None = None, progress: bool = False,
            callback=None) -> dict:
        """Step for `duration` [s] (default the scene's), recording a frame every 1/fps; returns the
        arrays of the output file (see docs/scenes.md)."""
        duration = self.spec["duration"] if duration is None else float(duration)
        fps = self.spec["fps"] if fps is None else float(fps)
        dt = self.world.dt
        n_steps = int(round(duration / dt))
        every = max(1, int(round(1.0 / (fps * dt))))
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
                if k % every == 0 or k == n_steps:
                    frames.append(self.frame())
                    if callback is not None:
                        callback(self)
        if bar is not None:
            bar.close()
        out = {"time": np.array([f["time"] for f in frames]), "body_masses": self.masses,
               "body_inertias": self.inertias}
        for key in frames[0]:
            if key != "time":
                out[key] = np.array([f[key] for f in frames])
        for b in range(self.n_bodies):
            out[f"faces_{b}"] = self.faces(b)
        out["ground_points"] = np.array([g.point for g in self.collision.grounds]).reshape(-1, 3)
        out["ground_normals"] = np.array([g.normal for g in self.collision.grounds]).reshape(-1, 3)
        return out

    # ---- interactive tools: named held loads, stepping with a hook, gravity --------------
    def hold_force(self, key, body: int, force, point=None, torque=None, vertices=None, weights=None) -> None:
        """Hold a world force [N] at a world point (default the centre of mass), plus an optional
        world torque [N m], on `body` under the name `key`, replacing whatever `key` held before;
        loads of other keys are kept.  The force's modal load is taken at the
        render vertices `vertices` (ids) with `weights` (e.g. a face and its barycentric weights),
        by default at the render vertex nearest `point`.  release_force(key) removes it."""
        body = int(body)
        if not 0 <= body < self.n_bodies:
            raise IndexError(f"body {body} is not in the scene ({self.n_bodies} bodies)")
        self.release_force(key)
        f = np.asarray(force, float).reshape(3)
        t = np.zeros(3) if torque is None else np.asarray(torque, float).reshape(3)
        g = np.zeros(self.bodies.bodies[body].n_modes)
        if point is not None:
            p = np.asarray(point, float).reshape(3)
            R = quat.to_matrix(self.state.orientation[body])
            t = t + np.cross(p - self.state.position[body], f)
            basis = self.bodies.bodies[body].point_basis
            if vertices is None:
                vertices = [int(np.argmin(np.linalg.norm(self._geom.verts[body] - p, axis=1)))]
                weights = [1.0]
            w = np.ones(len(vertices)) if weights is None else np.asarray(weights, float)
            g = np.einsum("k,kij->ij", w, basis[np.asarray(vertices, np.int64)]).T @ (R.T @ f)
        self._held[key] = (body, f, t, g)
        self._add_held(body, f, t, g, 1.0)

    def release_force(self, key) -> bool:
        """Remove the load held under `key` by hold_force(); False when there is none."""
        if key not in self._held:
            return False
        self._add_held(*self._held.pop(key), -1.0)
        return True

    @property
    def held_forces(self) -> dict:
        """{key: (body, world force (3,), world torque about the centre of mass (3,))} of hold_force()."""
        return {k: (b, f.copy(), t.copy()) for k, (b, f, t, _) in self._held.items()}

    def _add_held(self, body, f, t, g, sign):
        B = self.bodies.n_bodies
        F, tau, gg = self._loads if self._loads is not None else (np.zeros((B, 3)), np.zeros((B, 3)),
                                                                  np.zeros(self.state.modal.shape[1]))
        F, tau, gg = F.copy(), tau.copy(), gg.copy()
        F[body] += sign * f
        tau[body] += sign * t
        gg[self.bodies.modes_of(body)] += sign * g
        self._loads = (F, tau, gg)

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

    @property
    def gravity(self) -> np.ndarray:
        """(3,) the gravity acceleration in use [m/s^2]."""
        return np.array(self.world.gravity, float)

    def set_gravity(self, gravity) -> None:
        """Change the gravity acceleration [m/s^2] (3,) from the next step on."""
        import dataclasses

        g = np.asarray(gravity, float).reshape(3)
        if not np.all(np.isfinite(g)):
            raise OptionError(f"gravity must be finite, got {g.tolist()}")
        self.world = dataclasses.replace(self.world, gravity=g)


def _without_modes(m):
    """A copy of model m with no elastic modes (a rigid body)."""
    import dataclasses

    k = 0
    return dataclasses.replace(m, eigenvalues=m.eigenvalues[:k], modes=m.modes[:, :k], residuals=m.residuals[:k])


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
