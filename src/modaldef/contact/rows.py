"""Constraint rows and their linear response (paper eq. 21, DESIGN.md section 6).

A row is a scalar c = d . (p_a - p_b) between a point of body a and a point of body b (or a fixed
world point), d a world direction: a contact normal or tangent, or one axis of a ball joint.
A multiplier lambda on the row is a force (or an impulse) +lambda d at p_a and -lambda d at p_b.
On a body, a row with lever arm r = R p_l and modal basis B_p at its point has the generalized
Jacobian j = [d, r x d, B_p^T R^T d] over (translation, rotation, modes), and a generalized force
(F, tau, g) = sum_rows j lambda.  The response of the rows to multipliers is K lambda with

    K = sum_bodies J diag(c_t / m I_3, c_r R I^-1 R^T, c_m) J^T,

(c_t, c_r, c_m) = (1, 1, 1) for impulses (velocity change), (h, h, H) for forces held over a step h
(velocity at its end) and (h^2/2, h^2/2, G) (position at its end), with the modal hold gains G, H of
the exact transition.  K is symmetric positive semi-definite: the contact problems are convex.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..rigid.body import deformed_points
from ..rigid.state import BodySet, State
from ..rigid import quaternion as quat



def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (n, 3) arrays (np.cross is slow for small batches)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


@dataclass
class Rows:
    """n rows: body_a/body_b (n,) (-1: world), pts_*/w_* (n, 3) points as weighted body points,
    world_b (n, 3) world anchor of a world side, direction (n, 3), lower/upper (n,) multiplier bounds."""

    body_a: np.ndarray
    pts_a: np.ndarray
    w_a: np.ndarray
    body_b: np.ndarray
    pts_b: np.ndarray
    w_b: np.ndarray
    world_b: np.ndarray
    direction: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    _sides: dict = field(default_factory=dict, repr=False, compare=False)   # see _points

    def __len__(self) -> int:
        return int(self.body_a.shape[0])

    @staticmethod
    def concatenate(parts) -> "Rows":
        parts = [p for p in parts if p is not None and len(p)]
        if not parts:
            return empty_rows()
        if len(parts) == 1:
            return parts[0]             # rows are never changed in place: share it (and its caches)
        return Rows(*(np.concatenate([getattr(p, f) for p in parts]) for f in _FIELDS))

    def take(self, idx) -> "Rows":
        return Rows(*(getattr(self, f)[idx] for f in _FIELDS))


_FIELDS = ("body_a", "pts_a", "w_a", "body_b", "pts_b", "w_b", "world_b", "direction", "lower", "upper")


def empty_rows() -> Rows:
    zi, z3, z3i = np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    return Rows(zi, z3i, z3, zi.copy(), z3i.copy(), z3.copy(), z3.copy(), z3.copy(), np.zeros(0), np.zeros(0))


def tangent_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents (m, 3) each, orthogonal to unit normals n (m, 3)."""
    a = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    t1 = _cross(n, a)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return t1, _cross(n, t1)


def contact_rows(contacts, directions: np.ndarray | None = None, lower: float = 0.0) -> Rows:
    """Rows along contact normals (or along `directions` (m, 3)), multipliers in [lower, inf)."""
    d = contacts.normal if directions is None else directions
    m = len(contacts)
    return Rows(contacts.body_a, contacts.pts_a, contacts.w_a, contacts.body_b, contacts.pts_b,
                contacts.w_b, contacts.world_b, d, np.full(m, lower), np.full(m, np.inf))


@dataclass
class Linearization:
    """Per-body Jacobian blocks of a row set at one state.

    entries[b] = (rows (e,), sign (e,), Jt (e, 3), Jr (e, 3), Jm (e, n_modes_b)) for each body b that
    a row touches; Iw (n_bodies, 3, 3) world inverse inertias.
    """

    n_rows: int
    entries: dict
    Iw: np.ndarray


def _points(bodies: BodySet, rows: Rows, side: int):
    """[(body, rows of it (e,), rest points X (e, 3), basis B_p (e, 3, n_modes_b), rotation rows
    Th_p (e, 3, n_modes_b) or None)] of one side of `rows`, body frame: fixed for the rows (and
    the bodies' warping), so computed once and kept with them.  Th_p is None for a body without
    modal warping (its points are X + B_p z); see :func:`~modaldef.rigid.body.deformed_points`."""
    key = (side, bodies.warped)
    if key not in rows._sides:
        body_ids = rows.body_a if side == 0 else rows.body_b
        pts = rows.pts_a if side == 0 else rows.pts_b
        w = rows.w_a if side == 0 else rows.w_b
        out = []
        for b in np.unique(body_ids):
            if b < 0:
                continue
            b = int(b)
            sel = np.nonzero(body_ids == b)[0]
            body = bodies.bodies[b]
            ws, ps = w[sel], pts[sel]
            Th = None
            if not ws[:, 1:].any() and np.all(ws[:, 0] == 1.0):
                # vertex points (ground contacts, the vertex side of a pair): no combination
                X, Bp = body.point_rest[ps[:, 0]], body.point_basis[ps[:, 0]]
                if body.warp:
                    Th = body.point_rot[ps[:, 0]]
            else:
                X = np.einsum("ej,ejk->ek", ws, body.point_rest[ps])
                Bp = np.einsum("ej,ejkl->ekl", ws, body.point_basis[ps])
                if body.warp:
                    Th = np.einsum("ej,ejkl->ekl", ws, body.point_rot[ps])
            out.append((b, sel, X, Bp, Th))
        rows._sides[key] = out
    return rows._sides[key]


def linearize(bodies: BodySet, state: State, rows: Rows, R: np.ndarray | None = None) -> Linearization:
    """Jacobian blocks of `rows` at `state` (lever arms at the deformed points)."""
    R = quat.to_matrix(state.orientation) if R is None else R
    entries = {}
    for side in (0, 1):
        sign = 1.0 if side == 0 else -1.0
        for b, sel, X, Bp, Th in _points(bodies, rows, side):
            z = state.modal[0, bodies.modes_of(b)]
            pl, Bp = deformed_points(X, Bp, Th, z)           # warped: the Jacobian at z in place of B_p
            d = sign * rows.direction[sel]
            r = pl @ R[b].T
            Jt, Jr = d, _cross(r, d)
            Jm = np.einsum("eik,ei->ek", Bp, d @ R[b])
            if bodies.active is not None:
                Jm = Jm * bodies.active[bodies.modes_of(b)]      # modes switched off do not respond
            if b in entries:
                e = entries[b]
                entries[b] = (np.concatenate([e[0], sel]), None, np.concatenate([e[2], Jt]),
                              np.concatenate([e[3], Jr]), np.concatenate([e[4], Jm]))
            else:
                entries[b] = (sel, None, Jt, Jr, Jm)
    return Linearization(len(rows), entries, bodies.world_inertia_inv(R))


def _rigid_products(bodies: BodySet, lin: Linearization, b: int, Jt, Jr):
    """(Jt Jt^T / m, Jr I_w^-1 Jr^T) of body b's rows: its frame's response; zeros for an
    anchored body (its frame does not move)."""
    if bodies.bodies[b].anchored:
        z = np.zeros((len(Jt), len(Jt)))
        return z, z
    return Jt @ Jt.T / bodies.mass[b], Jr @ lin.Iw[b] @ Jr.T


def responses(bodies: BodySet, lin: Linearization, coefs) -> list:
    """[K (n_rows, n_rows)] for several (c_t, c_r, c_m) (see the module docstring), dense: the
    reference `part_responses` is tested against; the rigid products of each body are made once."""
    out = [np.zeros((lin.n_rows, lin.n_rows)) for _ in coefs]
    for b, (sel, _, Jt, Jr, Jm) in lin.entries.items():
        Tt, Tr = _rigid_products(bodies, lin, b, Jt, Jr)
        ix = np.ix_(sel, sel)
        s = bodies.modes_of(b)
        for K, (c_t, c_r, c_m) in zip(out, coefs):
            gm = c_m[s] if isinstance(c_m, np.ndarray) else c_m
            K[ix] += c_t * Tt + c_r * Tr + (Jm * gm) @ Jm.T   # a body meets each row at most once
    return out


class PartMatrix:
    """A row response matrix that is block diagonal over independent parts (bodies linked by
    rows), kept as its dense blocks: a scene of many separate groups would otherwise build, fill
    and scan an (n_rows, n_rows) matrix that is almost all zeros (quadratic in the bodies).

    blocks: [(rows (k,) sorted global row indices, dense (k, k))]; every row in one block.
    index: (block of each row, its index in the block), both (n_rows,), if known (`part_index`)."""

    def __init__(self, n_rows: int, blocks, index=None):
        self.n_rows = n_rows
        self.blocks = blocks
        if index is None:
            index = part_index(n_rows, [r for r, _ in blocks])
        self.block_of, self.local = index

    def sub(self, rows: np.ndarray, cols: np.ndarray | None = None) -> np.ndarray:
        """The dense submatrix K[rows][:, cols] (cols default rows)."""
        rows = np.asarray(rows, np.int64)
        if cols is None:
            return self._take(self._layout(rows), len(rows))
        cols = np.asarray(cols, np.int64)
        br, bc = self.block_of[rows], self.block_of[cols]
        out = np.zeros((len(rows), len(cols)))
        for b in np.unique(br):
            i = np.nonzero(br == b)[0]
            j = np.nonzero(bc == b)[0]
            if len(j):
                B = self.blocks[int(b)][1]
                out[np.ix_(i, j)] = B.take(self.local[rows[i]], 0).take(self.local[cols[j]], 1)
        return out

    def _layout(self, rows: np.ndarray):
        """Where the square submatrix of `rows` comes from: ("whole", block) when rows are one
        whole block in order (the common case: a read-only view, no copy), ("one", block, local
        rows) inside one block, else ("many", [(block, positions in rows, local rows)])."""
        if not len(rows):
            return ("many", [])
        b0 = int(self.block_of[rows[0]])
        r = self.blocks[b0][0]
        if r is rows or (len(r) == len(rows) and np.array_equal(r, rows)):
            return ("whole", b0)
        br = self.block_of[rows]
        if br.min() == br.max():
            return ("one", b0, self.local[rows])
        parts = []
        for b in np.unique(br):
            i = np.nonzero(br == b)[0]
            parts.append((int(b), i, self.local[rows[i]]))
        return ("many", parts)

    def _take(self, layout, n: int) -> np.ndarray:
        if layout[0] == "whole":
            view = self.blocks[layout[1]][1].view()
            view.flags.writeable = False
            return view
        if layout[0] == "one":
            lr = layout[2]
            return self.blocks[layout[1]][1].take(lr, 0).take(lr, 1)
        out = np.zeros((n, n))
        for b, i, lr in layout[1]:
            out[np.ix_(i, i)] = self.blocks[b][1].take(lr, 0).take(lr, 1)
        return out

    @staticmethod
    def subs(mats, rows: np.ndarray) -> list:
        """[K.sub(rows) for K in mats] (None stays None) for matrices over the same parts (one
        `part_responses` index), the layout of `rows` found once."""
        rows = np.asarray(rows, np.int64)
        ref = next((K for K in mats if K is not None), None)
        if ref is None:
            return list(mats)
        layout = ref._layout(rows)
        return [None if K is None else K._take(layout, len(rows)) for K in mats]

    def __matmul__(self, x: np.ndarray) -> np.ndarray:
        out = np.zeros(self.n_rows)
        for r, B in self.blocks:
            out[r] = B @ x[r]
        return out

    def dense(self) -> np.ndarray:
        out = np.zeros((self.n_rows, self.n_rows))
        for r, B in self.blocks:
            out[np.ix_(r, r)] = B
        return out


def part_index(n_rows: int, part_rows):
    """(part of each row, its index within the part's rows), both (n_rows,) int64 (-1 and 0 for
    rows in no part), of parts given as sorted global rows."""
    where = np.full(n_rows, -1, np.int64)
    local = np.zeros(n_rows, np.int64)
    for i, r in enumerate(part_rows):
        where[r] = i
        local[r] = np.arange(len(r))
    return where, local


def part_responses(bodies: BodySet, lin: Linearization, coefs, part_rows, index=None) -> list:
    """:func:`responses` as :class:`PartMatrix` over the parts `part_rows` (each the sorted global
    rows of one part; each body's rows lie in one part); index: their `part_index` if known."""
    n = lin.n_rows
    index = part_index(n, part_rows) if index is None else index
    where, local = index
    blocks = [[np.zeros((len(r), len(r))) for r in part_rows] for _ in coefs]
    rigid = lin.__dict__.setdefault("_rigid", {})        # the rigid products, made once per linearization
    for b, (sel, _, Jt, Jr, Jm) in lin.entries.items():
        if b not in rigid:
            rigid[b] = _rigid_products(bodies, lin, b, Jt, Jr)
        Tt, Tr = rigid[b]
        p = int(where[sel[0]])
        loc = local[sel]
        # a body alone in its part with its rows in order (a body on the ground): the whole block
        whole = len(loc) == len(part_rows[p]) and bool(np.all(loc[1:] > loc[:-1]))
        ix = slice(None) if whole else np.ix_(loc, loc)
        s = bodies.modes_of(b)
        for out, (c_t, c_r, c_m) in zip(blocks, coefs):
            gm = c_m[s] if isinstance(c_m, np.ndarray) else c_m
            out[p][ix] += c_t * Tt + c_r * Tr + (Jm * gm) @ Jm.T
    return [PartMatrix(n, list(zip(part_rows, bl)), index) for bl in blocks]


def generalized(bodies: BodySet, lin: Linearization, lam: np.ndarray, n_modes: int):
    """(F (n_bodies, 3), tau (n_bodies, 3), g (n_modes_total,)) of multipliers lam (n_rows,)."""
    B = bodies.n_bodies
    F, tau, g = np.zeros((B, 3)), np.zeros((B, 3)), np.zeros(n_modes)
    for b, (sel, _, Jt, Jr, Jm) in lin.entries.items():
        l = lam[sel]
        F[b] = l @ Jt
        tau[b] = l @ Jr
        g[bodies.modes_of(b)] = l @ Jm
    return F, tau, g


def row_values(bodies: BodySet, state: State, rows: Rows, R: np.ndarray | None = None) -> np.ndarray:
    """(n_rows,) d . (p_a - p_b) at `state` for the rows' material points (directions fixed)."""
    R = quat.to_matrix(state.orientation) if R is None else R
    pa = _world(bodies, state, R, rows, 0)
    pb = _world(bodies, state, R, rows, 1)
    return np.einsum("ij,ij->i", rows.direction, pa - pb)


def row_velocities(bodies: BodySet, state: State, rows: Rows, R: np.ndarray | None = None) -> np.ndarray:
    """(n_rows,) d . (v_a - v_b) at `state` (paper eq. 19 at each point)."""
    R = quat.to_matrix(state.orientation) if R is None else R
    w = bodies.angular_velocity(state, R)
    va = _world_vel(bodies, state, R, w, rows, 0)
    vb = _world_vel(bodies, state, R, w, rows, 1)
    return np.einsum("ij,ij->i", rows.direction, va - vb)


def _world(bodies, state, R, rows, side):
    out = np.array(rows.world_b, float, copy=True)
    for b, sel, X, Bp, Th in _points(bodies, rows, side):
        pl = deformed_points(X, Bp, Th, state.modal[0, bodies.modes_of(b)], jacobian=False)[0]
        out[sel] = pl @ R[b].T + state.position[b]
    return out


def _world_vel(bodies, state, R, omega, rows, side):
    out = np.zeros((len(rows), 3))
    for b, sel, X, Bp, Th in _points(bodies, rows, side):
        s = bodies.modes_of(b)
        pl, J = deformed_points(X, Bp, Th, state.modal[0, s])
        r = pl @ R[b].T
        out[sel] = state.velocity[b] + _cross(omega[b], r) + (J @ state.modal[1, s]) @ R[b].T
    return out


def apply_impulse(bodies: BodySet, state: State, lin: Linearization, lam: np.ndarray) -> State:
    """A copy of `state` with row impulses lam (n_rows,) applied (v, L and z' change at once)."""
    F, tau, g = generalized(bodies, lin, lam, state.modal.shape[1])
    out = state.copy()
    out.velocity += F / bodies.mass[:, None]
    out.angular_momentum += tau
    out.modal[1] += g
    return bodies.pin_frames(out, state)


def response_times(bodies: BodySet, lin: Linearization, lam: np.ndarray, c_t: float, c_r: float,
                   c_m: np.ndarray | float) -> np.ndarray:
    """K lam (n_rows,) without forming K (for many rows)."""
    out = np.zeros(lin.n_rows)
    for b, (sel, _, Jt, Jr, Jm) in lin.entries.items():
        l = lam[sel]
        gm = c_m[bodies.modes_of(b)] if isinstance(c_m, np.ndarray) else c_m
        F, tau, g = l @ Jt, l @ Jr, l @ Jm
        ct = c_t * bodies.inv_mass[b] if bodies.bodies[b].anchored else c_t / bodies.mass[b]
        out[sel] += Jt @ (ct * F) + Jr @ (c_r * lin.Iw[b] @ tau) + Jm @ (gm * g)
    return out
