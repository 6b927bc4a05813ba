"""Bodies of a scene (paper 3.4.2, DESIGN.md section 6): free or anchored, each a frame plus the
model's elastic modes.

A :class:`Body` is everything the runtime needs from one :class:`~modaldef.model.ModalModel` (mass,
inertia, principal axes, the modal basis at the render vertices and at extra points such as joint
anchors and constrained points). The body frame has its origin at the centre of mass and the axes
of the model's rest frame; a body-frame point is p_l = X + B z (X rest position relative to the
centre of mass, B (3, n_modes) the basis rows at that point) and its world position is p_w = t + R p_l.

- A *free* body's frame moves (rigid translation and rotation, paper 3.4.2).
- An *anchored* body (a model precomputed with fixed nodes) has a frame that never moves: its
  placement.  Its inverse mass and inverse inertia are zero, so every constraint, contact and
  joint acts on its modes only, through the same rows and the same step as a free body's; uniform
  gravity deforms it (its modes are not M-orthogonal to translation, `gravity_basis`).

Modal warping (runtime/warp.py; ``warp=True``, :meth:`Body.with_warp`): the body-frame point is
p_l = X + R~(Th z) B z instead, with Th (3, n_modes) the rotation rows of the modes at the point
(``point_rot``, beside ``point_basis``); its modal Jacobian d p_l / d z is then Rt B + D Th at the
current z (warp.warp_jacobians) in place of B (:func:`deformed_points`).  Everything that places a
point (rows, collision surfaces, scene outputs) goes through that one function.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import OptionError
from ..model import ModalModel


def deformed_points(X: np.ndarray, B: np.ndarray, Th: np.ndarray | None, z: np.ndarray, jacobian: bool = True):
    """(p (e, 3), J (e, 3, n_modes)): body-frame deformed points and their modal Jacobian
    d p / d z, for rest points X (e, 3), basis B (e, 3, n_modes), rotation rows Th (e, 3, n_modes)
    (None: the linear map, p = X + B z and J = B itself) and modal coordinates z (n_modes,).
    Warped: p = X + R~(Th z) B z and J = Rt B + D Th at z (exact at z; a linearization about it);
    jacobian=False: J is None (the positions only, cheaper when warped)."""
    if Th is None:
        return X + B @ z, B
    from ..runtime.warp import warp, warp_jacobians

    if not jacobian:
        return X + warp(B @ z, Th @ z), None
    x, Rt, D = warp_jacobians(B @ z, Th @ z)
    return X + x, Rt @ B + D @ Th


@dataclass(frozen=True)
class InertialLoads:
    """Precomputed projections for the centrifugal and Coriolis loads on the modes.

    centrifugal_rest (n_modes, 3, 3): W^T M (I (x) E_ab) X; centrifugal_modes (n_modes, n_modes, 3, 3):
    W^T M (I (x) E_ab) W; coriolis (3, n_modes, n_modes): W^T M (I (x) [e_c]) W.
    """

    centrifugal_rest: np.ndarray
    centrifugal_modes: np.ndarray
    coriolis: np.ndarray

    def modal_force(self, omega_local: np.ndarray, z: np.ndarray, zdot: np.ndarray) -> np.ndarray:
        """Modal load (n_modes,) of the frame's rotation: -W^T M (w x (w x p) + 2 w x p')."""
        S = np.outer(omega_local, omega_local) - np.dot(omega_local, omega_local) * np.eye(3)
        g = -np.einsum("kab,ab->k", self.centrifugal_rest, S)
        g -= np.einsum("klab,ab->kl", self.centrifugal_modes, S) @ z
        g -= 2.0 * np.einsum("c,ckl->kl", omega_local, self.coriolis) @ zdot
        return g


@dataclass(frozen=True)
class Body:
    """One body, free or anchored (read-only, except that material points are added to
    point_rest / point_basis when a constraint first attaches to them: see :meth:`add_points`).

    mass [kg]; inertia (3, 3) body frame about the centre of mass [kg m^2] and its inverse;
    principal_axes (3, 3) (columns) and principal_moments (3,); com (3,) the model-frame centre of
    mass; point_rest (n_points, 3) rest positions relative to the centre of mass, the first
    n_render of them the render vertices, then extra points; point_basis (n_points, 3, n_modes)
    float64; faces (n_faces, 3) render triangles; eigenvalues, gamma (n_modes,); size [m] the rest
    bounding-box diagonal; friction: Coulomb coefficient for body-body contact; anchored: fixed
    frame (see the module docstring); gravity_basis (n_modes, 3): the body-frame modal force of a
    unit uniform acceleration along each axis (W^T M t_c; zeros for a free body, whose elastic
    modes are M-orthogonal to translation); movable (n_render,) bool: render vertices that move
    with the modes (False at fixed nodes of an anchored body: they never collide); warp: modal
    warping (see the module docstring), point_rot (n_points, 3, n_modes) the points' rotation
    rows when warping (None otherwise), extra_rot those of the points after the render vertices
    (kept either way, so that warping can be switched on later: :meth:`with_warp`).
    """

    name: str
    model: ModalModel
    mass: float
    inertia: np.ndarray
    inertia_inv: np.ndarray
    principal_axes: np.ndarray
    principal_moments: np.ndarray
    com: np.ndarray
    point_rest: np.ndarray
    point_basis: np.ndarray
    n_render: int
    faces: np.ndarray
    eigenvalues: np.ndarray
    gamma: np.ndarray
    size: float
    friction: float = 0.5
    inertial: InertialLoads | None = None
    meta: dict = field(default_factory=dict)
    anchored: bool = False
    gravity_basis: np.ndarray | None = None
    movable: np.ndarray | None = None
    warp: bool = False
    point_rot: np.ndarray | None = None       # (n_points, 3, n_modes) rotation rows (warp only)
    extra_rot: np.ndarray | None = None       # (n_points - n_render, 3, n_modes) those of the extra points
    _point_keys: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def n_modes(self) -> int:
        return int(self.eigenvalues.shape[0])

    @property
    def n_points(self) -> int:
        return int(self.point_rest.shape[0])

    @property
    def render_rest(self) -> np.ndarray:
        """(n_render, 3) rest render vertices relative to the centre of mass."""
        return self.point_rest[:self.n_render]

    @property
    def render_basis(self) -> np.ndarray:
        """(n_render, 3, n_modes) modal basis at the render vertices."""
        return self.point_basis[:self.n_render]

    def local_points(self, z: np.ndarray, points: slice | np.ndarray = slice(None)) -> np.ndarray:
        """Deformed body-frame positions (n, 3) of `points` for modal coordinates z (n_modes,)."""
        if self.warp:
            return deformed_points(self.point_rest[points], self.point_basis[points], self.point_rot[points], z)[0]
        return self.point_rest[points] + self.point_basis[points] @ z

    def rot_rows(self, pts) -> np.ndarray | None:
        """The rotation rows (..., 3, n_modes) of points `pts` (indices) when warping, else None."""
        return None if not self.warp else self.point_rot[pts]

    def node_masses(self) -> np.ndarray:
        """(n_nodes,) row sums of the mass matrix (each node's share of a uniform acceleration), once."""
        if "node_mass" not in self.meta:
            self.meta["node_mass"] = self.model.node_masses()
        return self.meta["node_mass"]

    def node_motion(self, z: np.ndarray, zd: np.ndarray | None = None):
        """Body-frame node displacements (n_nodes, 3) at z (warped when the body warps), and with
        zd the node velocities (n_nodes, 3) (the warp's tangent map on zd): (u, v or None)."""
        k = self.n_modes
        W = np.asarray(self.model.modes)[:, :k]
        u = (W @ z).reshape(-1, 3)
        v = None if zd is None else (W @ zd).reshape(-1, 3)
        if self.warp:
            from ..runtime.warp import warp, warp_tangent

            Th = np.asarray(self.model.mode_rotations)[:, :k]
            th = (Th @ z).reshape(-1, 3)
            if v is not None:
                v = warp_tangent(u, th, v, (Th @ zd).reshape(-1, 3))
            u = warp(u, th)
        return u, v

    def warped_gravity(self, z: np.ndarray, acceleration: np.ndarray) -> np.ndarray:
        """(n_modes,) modal force of a uniform body-frame acceleration (3,) on the nodes' masses,
        pulled back through the warp at z (runtime.warp.warped_gravity)."""
        from ..runtime.warp import warped_gravity

        k = self.n_modes
        return warped_gravity(np.asarray(self.model.modes)[:, :k], np.asarray(self.model.mode_rotations)[:, :k],
                              self.node_masses(), z, acceleration)

    def with_warp(self, on: bool) -> "Body":
        """This body with modal warping on or off (the same points, indices and model)."""
        import dataclasses

        on = bool(on)
        if on == self.warp:
            return self
        rot = None
        if on:
            k = self.n_modes
            render = np.asarray(self.model.render_rotation_basis(np.float64))[:, :k].reshape(self.n_render, 3, k)
            rot = np.ascontiguousarray(np.concatenate([render, self.extra_rot]))
        return dataclasses.replace(self, warp=on, point_rot=rot)

    def add_points(self, key, rest: np.ndarray, basis: np.ndarray, rot: np.ndarray | None = None) -> np.ndarray:
        """Indices (k,) of material points with body-frame rest positions `rest` (k, 3) (relative
        to the centre of mass), modal basis `basis` (k, 3, n_modes) and rotation rows `rot`
        (k, 3, n_modes; None: zeros, points that do not warp), appended after the existing
        points the first time `key` is seen (the same key gives the same indices).  The arrays
        grow, existing indices stay valid; render vertices stay first."""
        got = self._point_keys.get(key)
        if got is None:
            n0 = self.n_points
            rot = np.zeros_like(basis) if rot is None else np.asarray(rot, float).reshape(basis.shape)
            # the one mutation of a Body: constraints attach to points chosen at run time
            object.__setattr__(self, "point_rest", np.ascontiguousarray(np.concatenate([self.point_rest, rest])))
            object.__setattr__(self, "point_basis", np.ascontiguousarray(np.concatenate([self.point_basis, basis])))
            object.__setattr__(self, "extra_rot", np.ascontiguousarray(np.concatenate([self.extra_rot, rot])))
            if self.warp:
                object.__setattr__(self, "point_rot", np.ascontiguousarray(np.concatenate([self.point_rot, rot])))
            got = np.arange(n0, n0 + len(rest), dtype=np.int64)
            got.setflags(write=False)
            self._point_keys[key] = got
        return got


def make_body(model: ModalModel, *, name: str = "", damping=None, friction: float = 0.5,
              extra_points: np.ndarray | None = None, inertial_loads: bool = False, warp: bool = False,
              hold_frame: bool = False) -> Body:
    """A :class:`Body` from a modal model: free when the model has no fixed nodes, anchored when
    it has some (or hold_frame: a free model whose frame is held where it is placed, so that only
    its elastic modes move, as Simulation shows a free model).

    damping: Rayleigh (alpha_K, alpha_M), default the model's; extra_points (n_extra, 3) body-frame
    points (relative to the centre of mass) that constraints attach to, embedded in the model's
    tets (extrapolated just outside them); inertial_loads: precompute the centrifugal and Coriolis
    projections (free bodies only: an anchored frame does not turn); warp: modal warping (see the
    module docstring).
    """
    from ..runtime.oscillators import rayleigh_gamma

    anchored = (not model.is_free) or bool(hold_frame)

    damp = model.damping if damping is None else np.asarray(damping, float)
    lam = np.maximum(np.asarray(model.eigenvalues, float), 0.0)
    gamma = rayleigh_gamma(lam, damp)
    com = np.asarray(model.center_of_mass, float)
    inertia = 0.5 * (model.inertia + model.inertia.T)
    moments, axes = np.linalg.eigh(inertia)
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1.0
    if not np.all(moments > 0):
        raise OptionError(f"body '{name}': the inertia is not positive definite ({moments})")
    k = model.n_modes
    rest = np.asarray(model.render_vertices, float) - com
    basis = np.asarray(model.render_basis(np.float64)).reshape(len(rest), 3, k)
    extra_rot = np.zeros((0, 3, k))
    if extra_points is not None and len(extra_points):
        from ..mesh.embedding import locate_points

        extra = np.asarray(extra_points, float).reshape(-1, 3)
        tet, bary = locate_points(model.rest_positions, model.tets, extra + com)
        W = np.asarray(model.modes).reshape(model.n_nodes, 3, k)
        eb = np.einsum("pa,paik->pik", bary, W[model.tets[tet]])
        Th = np.asarray(model.mode_rotations).reshape(model.n_nodes, 3, k)
        extra_rot = np.einsum("pa,paik->pik", bary, Th[model.tets[tet]])
        rest = np.concatenate([rest, extra])
        basis = np.concatenate([basis, eb])
    inertial = _inertial_loads(model, com) if inertial_loads and k and not anchored else None
    lo, hi = model.render_vertices.min(axis=0), model.render_vertices.max(axis=0)
    if anchored:
        from ..runtime.forces import gravity_basis

        gb = np.asarray(gravity_basis(model), float).reshape(k, 3)
        movable = np.abs(basis[:model.n_render_vertices]).reshape(model.n_render_vertices, -1).max(axis=1) > 0
    else:
        gb = np.zeros((k, 3))
        movable = np.ones(model.n_render_vertices, bool)
    body = Body(name=name, model=model, mass=float(model.mass), inertia=inertia,
                inertia_inv=np.linalg.inv(inertia), principal_axes=axes, principal_moments=moments,
                com=com, point_rest=np.ascontiguousarray(rest), point_basis=np.ascontiguousarray(basis),
                n_render=model.n_render_vertices, faces=np.asarray(model.render_faces, np.int64),
                eigenvalues=lam, gamma=np.asarray(gamma, float), size=float(np.linalg.norm(hi - lo)),
                friction=float(friction), inertial=inertial, anchored=anchored, gravity_basis=gb,
                movable=movable, extra_rot=np.ascontiguousarray(extra_rot))
    return body.with_warp(warp)


def _inertial_loads(model: ModalModel, com: np.ndarray) -> InertialLoads:
    n, k = model.n_nodes, model.n_modes
    W = np.asarray(model.modes, float)
    MW = np.asarray(model.mass_matrix() @ W).reshape(n, 3, k)
    X = np.asarray(model.rest_positions, float) - com
    Wn = W.reshape(n, 3, k)
    rest = np.einsum("nak,nb->kab", MW, X)
    modes = np.einsum("nak,nbl->klab", MW, Wn)
    eps = np.zeros((3, 3, 3))
    eps[0, 1, 2] = eps[1, 2, 0] = eps[2, 0, 1] = 1.0
    eps[0, 2, 1] = eps[2, 1, 0] = eps[1, 0, 2] = -1.0
    skew = -eps  # skew[c] = [e_c] (the cross-product matrix), [e_c]_ab = -eps_cab
    cor = np.einsum("cab,klab->ckl", skew, modes)
    return InertialLoads(rest, modes, cor)
