"""The collision stage: deformed render surfaces -> refit trees -> ground and body-pair contacts.

Deformed shapes collide, not rest shapes: every query uses the world positions of the render
vertices p_w = t + R (X + B z) of the state it is handed.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..rigid import quaternion as quat
from ..rigid.state import BodySet, State
from .aabb import AABBTree, build_tree, face_boxes, query_pairs, refit
from .cluster import cluster
from .contacts import Contacts
from .narrow import edge_neighbours, normals, pseudo_normals, vertex_face_gaps, vertex_face_incidence


@dataclass(frozen=True)
class Ground:
    """An infinite plane: point (3,), unit normal (3,) (the free side), Coulomb friction."""

    point: np.ndarray
    normal: np.ndarray
    friction: float = 0.5


@dataclass(frozen=True)
class CollisionModel:
    """Frozen collision data of a scene: per body one AABB tree (topology), the vertex-face incidence
    and the faces' edge neighbours."""

    trees: tuple
    incidence: tuple
    grounds: tuple
    body_pairs: bool = True
    neighbours: tuple = ()


def collision_model(bodies: BodySet, grounds=(), body_pairs: bool = True) -> CollisionModel:
    """Build each body's tree on its rest render surface."""
    trees, inc, nbr = [], [], []
    for b in bodies.bodies:
        lo, hi = face_boxes(b.render_rest, b.faces)
        trees.append(build_tree(lo, hi))
        inc.append(vertex_face_incidence(b.faces, b.n_render))
        nbr.append(edge_neighbours(b.faces))
    return CollisionModel(tuple(trees), tuple(inc), tuple(grounds), body_pairs, tuple(nbr))


@dataclass
class Geometry:
    """World render vertices (list of (n_render_b, 3)), rotations (n_bodies, 3, 3), refit node boxes
    and (lazily) normals of one state."""

    R: np.ndarray
    verts: list
    boxes: list
    _normals: dict = field(default_factory=dict)

    def normals(self, cm: CollisionModel, bodies: BodySet, b: int):
        """(face area vectors, unit vertex normals, (unit face normals, angle-weighted vertex normals,
        edge neighbours)) of body b, computed once per state."""
        if b not in self._normals:
            faces = bodies.bodies[b].faces
            fa, vn = normals(self.verts[b], faces, cm.incidence[b])
            self._normals[b] = (fa, vn, pseudo_normals(self.verts[b], faces, fa) + (cm.neighbours[b],))
        return self._normals[b]


def geometry(bodies: BodySet, cm: CollisionModel, state: State) -> Geometry:
    """Deformed world surfaces and refit trees of `state`."""
    R = quat.to_matrix(state.orientation)
    verts, boxes = [], []
    for b, body in enumerate(bodies.bodies):
        z = state.modal[0, bodies.modes_of(b)]
        local = body.render_rest + body.render_basis @ z if body.n_modes else body.render_rest
        V = local @ R[b].T + state.position[b]
        verts.append(V)
        boxes.append(refit(cm.trees[b], *face_boxes(V, body.faces)))
    return Geometry(R, verts, boxes)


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
            lo, hi = geom.boxes[b][0][0], geom.boxes[b][1][0]
            corner = np.where(plane.normal > 0, lo, hi)           # root-box corner deepest along n
            if np.dot(corner - plane.point, plane.normal) > margin:
                continue
            V = geom.verts[b]
            gap = (V - plane.point) @ plane.normal
            sel = np.nonzero(gap < margin)[0]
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
    lo = np.array([bx[0][0] for bx in geom.boxes])
    hi = np.array([bx[1][0] for bx in geom.boxes])
    ov = np.all((lo[:, None] - margin <= hi[None]) & (lo[None] - margin <= hi[:, None]), axis=2)
    a, b = np.nonzero(np.triu(ov, 1))
    return np.stack([a, b], axis=1)


def pair_contacts(bodies: BodySet, cm: CollisionModel, geom: Geometry, a: int, b: int,
                  margin: float) -> Contacts:
    """Vertex/triangle contacts between bodies a < b, both directions, oriented a vs b."""
    fa_ids, fb_ids = query_pairs(cm.trees[a], geom.boxes[a], cm.trees[b], geom.boxes[b], margin)
    if not len(fa_ids):
        return Contacts.empty()
    A, Bd = bodies.bodies[a], bodies.bodies[b]
    area_a, vn_a, pseudo_a = geom.normals(cm, bodies, a)
    area_b, vn_b, pseudo_b = geom.normals(cm, bodies, b)
    # per-vertex areas (a third of the incident face areas) weight the cluster normals
    va_w = cm.incidence[a] @ np.linalg.norm(area_a, axis=1) / 6.0
    vb_w = cm.incidence[b] @ np.linalg.norm(area_b, axis=1) / 6.0
    mu = float(np.sqrt(A.friction * Bd.friction))
    parts = []
    # vertices of a against faces of b
    r = vertex_face_gaps(geom.verts[a], vn_a, va_w, geom.verts[b], Bd.faces, vn_b,
                         A.faces[fa_ids].ravel(), np.repeat(fb_ids, 3), margin, pseudo_b)
    if r is not None:
        v, f, w, q, n, gap, wt = r
        c = _vertex_contact(v, a, b, Bd.faces[f], w, q, n, gap, np.full(len(v), mu), np.full(len(v), -1))
        c.weight = wt
        parts.append(c)
    # vertices of b against faces of a, flipped to "a vs b"
    r = vertex_face_gaps(geom.verts[b], vn_b, vb_w, geom.verts[a], A.faces, vn_a,
                         Bd.faces[fb_ids].ravel(), np.repeat(fa_ids, 3), margin, pseudo_a)
    if r is not None:
        v, f, w, q, n, gap, wt = r
        m = len(v)
        pb = np.repeat(v[:, None], 3, axis=1)
        wb = np.zeros((m, 3))
        wb[:, 0] = 1.0
        c = Contacts(np.full(m, a, np.int64), np.full(m, b, np.int64), A.faces[f], w, pb, wb,
                     geom.verts[b][v], -n, gap, np.full(m, mu), np.full(m, -1, np.int64), wt)
        parts.append(c)
    return Contacts.concatenate(parts)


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
