"""The collision stage: deformed render surfaces -> refit trees -> ground and body-pair contacts.

Deformed shapes collide, not rest shapes: every query uses the world positions of the render
vertices p_w = t + R (X + B z) of the state it is handed (t + R (X + R~(Th z) B z) for a body with
modal warping: the warped surface, rigid.body).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..rigid import quaternion as quat
from ..rigid.state import BodySet, State
from .aabb import AABBTree, build_tree, face_boxes, leaf_boxes_stack, query_pairs, refit_stack
from .cluster import cluster
from .contacts import Contacts
from .narrow import Surface, SurfaceTopology, surface_topology, vertex_face_gaps
from .sweep import SweepBounds, sweep_bounds


@dataclass(frozen=True)
class Ground:
    """An infinite plane: point (3,), unit normal (3,) (the free side), Coulomb friction."""

    point: np.ndarray
    normal: np.ndarray
    friction: float = 0.5


@dataclass(frozen=True)
class SurfaceGroup:
    """Bodies that share one render surface (the same model): ids (G,) of the bodies; rest (n, 3)
    render vertices relative to the centre of mass; basis_t (n_modes, 3 n) float32, the modal basis
    at the render vertices (transposed: a stack of modal coordinates times it is one product);
    tree: the AABB topology; topology: the surface connectivity; rot_t (n_modes, 3 n) float32, the
    rotation rows at the render vertices, for a group of bodies with modal warping (None: linear)."""

    ids: np.ndarray
    rest: np.ndarray
    basis_t: np.ndarray | None
    tree: AABBTree
    topology: SurfaceTopology
    face_reach: float = np.inf    # the largest face extent at rest, with room for deformation [m]
    rot_t: np.ndarray | None = None


@dataclass(frozen=True)
class CollisionModel:
    """Frozen collision data of a scene: the bodies grouped by render surface (one tree, one
    topology, one float32 basis per group), grounds, and whether body pairs collide."""

    groups: tuple
    grounds: tuple
    body_pairs: bool = True
    group_of: np.ndarray = None       # (n_bodies,) group index
    slot_of: np.ndarray = None        # (n_bodies,) index inside the group
    sweep: SweepBounds | None = None  # per-body constants of the swept test (None: no swept test)

    def tree(self, b: int) -> AABBTree:
        return self.groups[int(self.group_of[b])].tree

    def topology(self, b: int) -> SurfaceTopology:
        return self.groups[int(self.group_of[b])].topology


def collision_model(bodies: BodySet, grounds=(), body_pairs: bool = True) -> CollisionModel:
    """Group the bodies by render surface (and modal warping: warped and linear bodies of one model
    are two groups); build each group's tree on its rest surface."""
    keys, members = [], []
    for i, b in enumerate(bodies.bodies):
        key = (id(b.model), b.n_render, b.n_modes, b.warp)
        if key in keys:
            members[keys.index(key)].append(i)
        else:
            keys.append(key)
            members.append([i])
    groups = []
    group_of = np.zeros(bodies.n_bodies, np.int64)
    slot_of = np.zeros(bodies.n_bodies, np.int64)
    for g, ids in enumerate(members):
        b = bodies.bodies[ids[0]]
        lo, hi = face_boxes(b.render_rest, b.faces)
        basis_t = rot_t = None
        if b.n_modes:
            basis_t = np.ascontiguousarray(b.render_basis.reshape(b.n_render * 3, b.n_modes).T, np.float32)
            if b.warp:
                rot_t = np.ascontiguousarray(b.point_rot[:b.n_render].reshape(b.n_render * 3, b.n_modes).T,
                                             np.float32)
        groups.append(SurfaceGroup(np.array(ids, np.int64), np.ascontiguousarray(b.render_rest), basis_t,
                                   build_tree(lo, hi, b.faces), surface_topology(b.faces, b.n_render),
                                   2.0 * float(np.max(hi - lo)), rot_t))
        group_of[ids] = g
        slot_of[ids] = np.arange(len(ids))
    return CollisionModel(tuple(groups), tuple(grounds), body_pairs, group_of, slot_of, sweep_bounds(bodies))


@dataclass
class Geometry:
    """World render vertices (list of (n_render_b, 3)), rotations (n_bodies, 3, 3) and root boxes
    (n_bodies, 3) x 2 of one state; each body's refit tree boxes and :class:`Surface` on demand
    (only bodies whose root boxes meet another's need them)."""

    R: np.ndarray
    verts: list
    root_lo: np.ndarray
    root_hi: np.ndarray
    _leaves: dict = field(default_factory=dict)
    _boxes: dict = field(default_factory=dict)
    _surfaces: dict = field(default_factory=dict)

    def leaf_boxes(self, cm: CollisionModel, b: int):
        """(lo, hi) leaf boxes (n_leaves, 3) of body b's tree (NaN: empty), once per state."""
        if b not in self._leaves:
            lo, hi = leaf_boxes_stack(cm.tree(b), self.verts[b][None])
            self._leaves[b] = (lo[0], hi[0])
        return self._leaves[b]

    def boxes(self, cm: CollisionModel, b: int):
        """(lo, hi) node boxes (n_nodes, 3) of body b's tree, refit once per state."""
        if b not in self._boxes:
            llo, lhi = self.leaf_boxes(cm, b)
            lo, hi = refit_stack(cm.tree(b), None, (llo[None], lhi[None]))
            self._boxes[b] = (lo[0], hi[0])
        return self._boxes[b]

    def surface(self, cm: CollisionModel, b: int) -> Surface:
        """Body b's deformed surface (normals on demand), made once per state."""
        if b not in self._surfaces:
            self._surfaces[b] = Surface(self.verts[b], cm.topology(b))
        return self._surfaces[b]


def geometry(bodies: BodySet, cm: CollisionModel, state: State, only: np.ndarray | None = None) -> Geometry:
    """Deformed world surfaces of `state`: per group of bodies sharing a surface, the modal
    displacements of all its bodies in one float32 product, then one batched rotation; root boxes
    from the vertices (the trees are refit only where root boxes meet, :meth:`Geometry.boxes`).
    only: (n_bodies,) bool, the bodies to deform (the others get no vertices and NaN root boxes,
    which meet nothing)."""
    R = quat.to_matrix(state.orientation)
    B = bodies.n_bodies
    verts = [None] * B
    if only is None:
        root_lo, root_hi = np.empty((B, 3)), np.empty((B, 3))
    else:
        root_lo, root_hi = np.full((B, 3), np.nan), np.full((B, 3), np.nan)
    z = state.modal[0]
    for grp in cm.groups:
        ids = grp.ids if only is None else grp.ids[only[grp.ids]]
        if not len(ids):
            continue
        n = len(grp.rest)
        if grp.basis_t is not None:
            k = grp.basis_t.shape[0]
            modes = bodies.mode_offsets[ids][:, None] + np.arange(k)
            zg = z[modes].astype(np.float32)
            disp = (zg @ grp.basis_t).reshape(len(ids), n, 3)
            if grp.rot_t is not None:                  # modal warping: R~(theta) u per vertex
                from ..runtime.warp import warp

                disp = warp(disp, (zg @ grp.rot_t).reshape(len(ids), n, 3))
            local = disp + grp.rest                                          # float64
        else:
            local = np.broadcast_to(grp.rest, (len(ids), n, 3))
        V = np.matmul(local, R[ids].transpose(0, 2, 1)) + state.position[ids][:, None, :]
        # (reduced along contiguous rows: numpy reduces a (G, n, 3) array along n 20x slower)
        Vt = np.ascontiguousarray(V.transpose(0, 2, 1))
        root_lo[ids], root_hi[ids] = Vt.min(axis=2), Vt.max(axis=2)
        for g, b in enumerate(ids):
            verts[b] = V[g]
    return Geometry(R, verts, root_lo, root_hi)


def _vertex_contact(verts, body_a, body_b, pts_b, w_b, world_b, normal, gap, friction, ground):
    m = len(verts)
    pa = np.repeat(verts[:, None], 3, axis=1)
    wa = np.zeros((m, 3))
    wa[:, 0] = 1.0
    return Contacts(np.full(m, body_a, np.int64), np.full(m, body_b, np.int64), pa, wa, pts_b, w_b,
                    world_b, normal, gap, friction, ground)


def ground_contacts(bodies: BodySet, cm: CollisionModel, geom: Geometry, margin: float) -> Contacts:
    """Render vertices within `margin` of (or below) each ground plane."""
    parts = []
    for g, plane in enumerate(cm.grounds):
        for b, body in enumerate(bodies.bodies):
            lo, hi = geom.root_lo[b], geom.root_hi[b]
            corner = np.where(plane.normal > 0, lo, hi)           # root-box corner deepest along n
            if np.dot(corner - plane.point, plane.normal) > margin:
                continue
            V = geom.verts[b]
            gap = (V - plane.point) @ plane.normal
            sel = np.nonzero(gap < margin)[0]
            if body.anchored:
                sel = sel[body.movable[sel]]       # fixed nodes' vertices never move: no contact
            if not len(sel):
                continue
            m = len(sel)
            parts.append(_vertex_contact(
                sel, b, -1, np.zeros((m, 3), np.int64), np.zeros((m, 3)),
                V[sel] - gap[sel, None] * plane.normal, np.tile(plane.normal, (m, 1)), gap[sel],
                np.full(m, plane.friction), np.full(m, g, np.int64)))
    return Contacts.concatenate(parts)


def broad_phase(geom: Geometry, margin: float) -> np.ndarray:
    """Body pairs (n_pairs, 2), a < b, whose root boxes overlap within `margin`."""
    B = len(geom.verts)
    if B < 2:
        return np.zeros((0, 2), np.int64)
    lo, hi = geom.root_lo, geom.root_hi
    ov = _boxes_meet(lo[:, None], hi[:, None], lo[None], hi[None], margin)
    a, b = np.nonzero(np.triu(ov, 1))
    return np.stack([a, b], axis=1)


def face_pairs(cm: CollisionModel, geom: Geometry, a: int, b: int, margin: float, brute: int = 1 << 16):
    """Face pairs (ia, ib) of bodies a and b whose boxes overlap within `margin`.  Only faces whose
    boxes reach the overlap of the two root boxes can pair: those with a vertex within a face's
    reach of it are boxed and tested against it; when few remain (at most `brute` pairs, the usual
    contact patch) they are all tested at once, otherwise the two trees are walked."""
    lo = np.maximum(geom.root_lo[a], geom.root_lo[b]) - margin
    hi = np.minimum(geom.root_hi[a], geom.root_hi[b]) + margin
    near = []
    for body in (a, b):
        grp = cm.groups[int(cm.group_of[body])]
        V, F = geom.verts[body], grp.topology.faces
        r = grp.face_reach + margin
        inside = _in_box(V, lo - r, hi + r)
        f = np.nonzero(inside[F[:, 0]] | inside[F[:, 1]] | inside[F[:, 2]])[0]
        flo, fhi = face_boxes(V, F[f])
        hit = _boxes_meet(flo, fhi, lo, hi, margin)
        near.append((f[hit], flo[hit], fhi[hit]))
    (fa, alo, ahi), (fb, blo, bhi) = near
    if not len(fa) or not len(fb):
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    if len(fa) * len(fb) > brute:
        return query_pairs(cm.tree(a), geom.boxes(cm, a), cm.tree(b), geom.boxes(cm, b), margin)
    ov = _boxes_meet(alo[:, None], ahi[:, None], blo[None], bhi[None], margin)
    i, j = np.nonzero(ov)
    return fa[i], fb[j]


def _in_box(V, lo, hi):
    """(n,) whether points V (n, 3) lie in the box [lo, hi] (by column: numpy's all() along a
    length-3 axis costs several times more)."""
    return ((V[:, 0] >= lo[0]) & (V[:, 0] <= hi[0]) & (V[:, 1] >= lo[1]) & (V[:, 1] <= hi[1])
            & (V[:, 2] >= lo[2]) & (V[:, 2] <= hi[2]))


def _boxes_meet(alo, ahi, blo, bhi, margin):
    """Whether boxes a and b (..., 3) (broadcast) overlap within margin."""
    out = (alo[..., 0] - margin <= bhi[..., 0]) & (blo[..., 0] - margin <= ahi[..., 0])
    for k in (1, 2):
        out &= (alo[..., k] - margin <= bhi[..., k]) & (blo[..., k] - margin <= ahi[..., k])
    return out


def pair_contacts(bodies: BodySet, cm: CollisionModel, geom: Geometry, a: int, b: int,
                  margin: float) -> Contacts:
    """Vertex/triangle contacts between bodies a < b, both directions, oriented a vs b."""
    fa_ids, fb_ids = face_pairs(cm, geom, a, b, margin)
    if not len(fa_ids):
        return Contacts.empty()
    A, Bd = bodies.bodies[a], bodies.bodies[b]
    sa, sb = geom.surface(cm, a), geom.surface(cm, b)
    mu = float(np.sqrt(A.friction * Bd.friction))
    parts = []
    for side in (0, 1):
        # vertices of one body against faces of the other: the normal n_B(c) - n_A(v), each point
        # weighted by its area (a third of its faces') for the cluster normals
        s_v, s_f = (sa, sb) if side == 0 else (sb, sa)
        cand_v = (A.faces[fa_ids] if side == 0 else Bd.faces[fb_ids]).ravel()
        cand_f = np.repeat(fb_ids if side == 0 else fa_ids, 3)
        r = vertex_face_gaps(s_v.vertices, s_f, cand_v, cand_f, margin)
        if r is None:
            continue
        v, f, w, q, nb, sn, dist = r
        n = nb - s_v.vertex_normals(v)
        nn = np.linalg.norm(n, axis=1, keepdims=True)
        n = np.where(nn > 1e-12, n / np.maximum(nn, 1e-300), nb)
        # the rows measure the gap along n, so n must see the signed distance: where the overlap
        # normal leans more than 60 degrees off the direction to the closest point (or its wrong
        # side: at edges and corners n_B - n_A can flip), take B's pseudo-normal there instead
        d = s_v.vertices[v] - q
        dn = np.linalg.norm(d, axis=1)
        toward = np.sign(dist)[:, None] * d / np.maximum(dn, 1e-300)[:, None]
        bad = (dn > 1e-12) & (np.einsum("ij,ij->i", n, toward) < 0.5)
        n[bad] = sn[bad]
        gap = np.where(dn > 1e-12, np.einsum("ij,ij->i", n, d), dist)
        wt = s_v.vertex_areas(v)
        m = len(v)
        if side == 0:
            c = _vertex_contact(v, a, b, Bd.faces[f], w, q, n, gap, np.full(m, mu), np.full(m, -1))
            c.weight = wt
        else:
            # flipped to "a vs b"
            pb = np.repeat(v[:, None], 3, axis=1)
            wb = np.zeros((m, 3))
            wb[:, 0] = 1.0
            c = Contacts(np.full(m, a, np.int64), np.full(m, b, np.int64), A.faces[f], w, pb, wb,
                         geom.verts[b][v], -n, gap, np.full(m, mu), np.full(m, -1, np.int64), wt)
        parts.append(c)
    out = Contacts.concatenate(parts)
    if A.anchored and Bd.anchored and len(out):
        # two anchored bodies: a contact between points that neither body's modes can move
        # (fixed vertices against fixed vertices) has no response; it is left out
        mob_a = np.any(A.movable[out.pts_a] & (out.w_a != 0), axis=1)
        mob_b = np.any(Bd.movable[out.pts_b] & (out.w_b != 0), axis=1)
        out = out.take(mob_a | mob_b)
    return out


def detect(bodies: BodySet, cm: CollisionModel, geom: Geometry, margin: float) -> Contacts:
    """All raw contacts (not clustered) of a state within `margin`."""
    parts = [ground_contacts(bodies, cm, geom, margin)]
    if cm.body_pairs:
        for a, b in broad_phase(geom, margin):
            parts.append(pair_contacts(bodies, cm, geom, int(a), int(b), margin))
    return Contacts.concatenate(parts)


def point_a_world(contacts: Contacts, geom: Geometry) -> np.ndarray:
    """World positions (m, 3) of the A-side points (render-vertex combinations)."""
    out = np.empty((len(contacts), 3))
    for b in np.unique(contacts.body_a):
        s = contacts.body_a == b
        out[s] = np.einsum("ij,ijk->ik", contacts.w_a[s], geom.verts[b][contacts.pts_a[s]])
    return out


def cluster_contacts(contacts: Contacts, geom: Geometry, radius: float) -> Contacts:
    """One contact per cluster of nearby points of the same body pair (the deepest point), with the
    cluster's area-weighted mean normal for body pairs (the plane's normal for grounds)."""
    if len(contacts) == 0 or radius <= 0:
        return contacts
    key = ("clustered", radius)
    if key not in contacts.cache:          # the end of a step and the start of the next ask alike
        contacts.cache[key] = _cluster_contacts(contacts, geom, radius)
    return contacts.cache[key]


def _cluster_contacts(contacts: Contacts, geom: Geometry, radius: float) -> Contacts:
    pa = point_a_world(contacts, geom)
    group = (contacts.body_a * 1_000_003 + contacts.body_b + 1) * 64 + contacts.ground + 1
    labels, rep = cluster(pa, group, contacts.gap, radius)
    out = contacts.take(rep)
    pair = contacts.body_b >= 0
    if np.any(pair):
        wt = contacts.weight
        nsum = np.zeros((len(rep), 3))
        np.add.at(nsum, labels, contacts.normal * wt[:, None])
        cid = np.arange(len(rep))
        rp = pair[rep]
        nn = nsum[cid[rp]]
        nn /= np.maximum(np.linalg.norm(nn, axis=1, keepdims=True), 1e-300)
        out.normal[rp] = nn
        pb = out.world_b[rp]
        out.gap[rp] = np.einsum("ij,ij->i", pa[rep][rp] - pb, nn)
    return out
