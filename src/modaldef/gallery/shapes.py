"""Procedural surfaces for the gallery: a folded brain, a dodo made of intersecting pieces, a bat.

All are our own constructions (no external meshes): closed pieces from parametric grids, warped
along their rays; the dodo and the bat are deliberately left as polygon soups (separate pieces
that intersect, open fans and membranes, a vertex shared by several fans) for the embedding to
handle.  Units are metres; z is up.
"""
from __future__ import annotations

import numpy as np

from ..mesh.types import SurfaceMesh


def uv_sphere(n_lat: int, n_lon: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit sphere from a latitude-longitude grid: (n_lat*n_lon + 2, 3) directions and
    (2*n_lon*n_lat, 3) outward-wound triangles (n_lat rings between the two poles)."""
    theta = np.linspace(0, np.pi, n_lat + 2)[1:-1]                    # polar angle of each ring
    phi = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    ring = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1).reshape(-1, 3)
    d = np.vstack([[0, 0, 1.0], ring, [0, 0, -1.0]])
    top, bottom = 0, len(d) - 1
    idx = 1 + np.arange(n_lat * n_lon).reshape(n_lat, n_lon)
    nxt = np.roll(idx, -1, axis=1)
    faces = [np.stack([np.full(n_lon, top), idx[0], nxt[0]], axis=1)]
    a, b, c, e = idx[:-1], nxt[:-1], idx[1:], nxt[1:]
    faces.append(np.stack([a, c, e], axis=-1).reshape(-1, 3))
    faces.append(np.stack([a, e, b], axis=-1).reshape(-1, 3))
    faces.append(np.stack([np.full(n_lon, bottom), nxt[-1], idx[-1]], axis=1))
    return d, np.concatenate(faces).astype(np.int64)


def brain(n_lat: int = 118, n_lon: int = 160, length: float = 0.16, seed: int = 3) -> SurfaceMesh:
    """A brain-like closed surface: two hemispheres split by a deep fissure, covered in gyri.

    The folds follow the level sets of a smooth random field on the unit sphere (a sum of plane
    waves): a sulcus is cut wherever sin(2 field) crosses zero, so the grooves come in nested,
    winding bands like a cortex's.  n_lat*n_lon + 2 vertices (18,882 by default); `length`
    front to back [m].
    """
    d, faces = uv_sphere(n_lat, n_lon)
    rng = np.random.default_rng(seed)
    k = rng.normal(size=(14, 3))
    k *= (rng.uniform(6.0, 9.0, size=14) / np.linalg.norm(k, axis=1))[:, None]
    field = np.sin(d @ k.T + rng.uniform(0, 2 * np.pi, 14)).sum(axis=1) / np.sqrt(14 / 2)
    sulci = np.exp(-(np.sin(2.0 * field) / 0.35) ** 2)                 # 1 in a sulcus, 0 on a gyrus
    fissure = np.exp(-(d[:, 1] / 0.07) ** 2) * np.clip(d[:, 2] + 0.6, 0, None)   # between the hemispheres
    r = 1.0 - 0.06 * sulci - 0.2 * fissure
    shape = np.array([1.0, 0.82, 0.68])                                  # long, wide, flatter
    v = d * r[:, None] * shape
    v[:, 2] -= 0.18 * np.clip(-d[:, 2], 0, None) ** 2 * np.clip(1 - (d[:, 0] / 0.7) ** 2, 0, None)   # flatter base
    v *= length / (v[:, 0].max() - v[:, 0].min())
    return SurfaceMesh(v, faces, source="gallery:brain")


def _ellipsoid(center, radii, n_lat=10, n_lon=16):
    d, f = uv_sphere(n_lat, n_lon)
    return d * np.asarray(radii) + np.asarray(center), f


def _tube(p0, p1, radius, n_around=10, n_along=4):
    """Closed capped cylinder from p0 to p1: vertices, outward triangles."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    axis = p1 - p0
    a = np.cross(axis, [1.0, 0, 0] if abs(axis[0]) < 0.9 * np.linalg.norm(axis) else [0, 1.0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(axis / np.linalg.norm(axis), a)
    ang = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    s = np.linspace(0, 1, n_along + 1)
    ring = np.cos(ang)[:, None] * a + np.sin(ang)[:, None] * b
    v = (p0 + s[:, None, None] * axis + radius * ring[None]).reshape(-1, 3)
    v = np.vstack([v, p0, p1])
    c0, c1 = len(v) - 2, len(v) - 1
    idx = np.arange((n_along + 1) * n_around).reshape(n_along + 1, n_around)
    nxt = np.roll(idx, -1, axis=1)
    f = [np.stack([idx[:-1], idx[1:], nxt[1:]], -1).reshape(-1, 3), np.stack([idx[:-1], nxt[1:], nxt[:-1]], -1).reshape(-1, 3),
         np.stack([np.full(n_around, c0), nxt[0], idx[0]], 1), np.stack([np.full(n_around, c1), idx[-1], nxt[-1]], 1)]
    f = np.concatenate(f)
    # wind outwards whichever way a and b turned out
    tri = v[f]
    out = np.einsum("ij,ij->i", np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), tri.mean(1) - 0.5 * (p0 + p1))
    if np.sum(out) < 0:
        f = f[:, ::-1]
    return v, f


def _cone(base, tip, radius, n_around=12):
    """Closed cone (base disc at `base`, apex at `tip`)."""
    v, f = _tube(base, tip, radius, n_around, n_along=1)
    v[n_around:2 * n_around] = tip                                     # collapse the far ring to the apex
    return v, f


def _soup(pieces) -> tuple[np.ndarray, np.ndarray]:
    """Concatenate (vertices, faces) pieces without welding anything."""
    vs, fs, n = [], [], 0
    for v, f in pieces:
        vs.append(np.asarray(v, float))
        fs.append(np.asarray(f, np.int64) + n)
        n += len(v)
    return np.vstack(vs), np.vstack(fs)


def _fan(hub, rim):
    """Open triangle fan from `hub` over the polyline `rim` (k, 3): a zero-thickness feather."""
    v = np.vstack([hub, rim])
    f = np.array([[0, i, i + 1] for i in range(1, len(rim))])
    return v, f


# Where the dodo's stiff parts are (body-frame boxes [x0, y0, z0, x1, y1, z1], metres): the
# materials regions select the lattice tets whose centroids lie in them.
DODO_BEAK_BOX = (0.19, -0.10, 0.26, 0.42, 0.10, 0.47)
DODO_LEGS_BOX = (-0.10, -0.15, -0.01, 0.10, 0.15, 0.15)


def dodo(detail: int = 2) -> SurfaceMesh:
    """A dodo as a genuine polygon soup: body, head, beak, two legs, two feet and a tail of open
    feather fans sharing one hub vertex, all separate pieces that intersect where they meet.
    About 0.45 m tall, feet on z = 0, beak pointing along +x.  `detail` scales the tessellation."""
    n = max(1, int(detail))
    pieces = [
        _ellipsoid((0.0, 0.0, 0.24), (0.16, 0.13, 0.12), 6 * n, 10 * n),      # body
        _ellipsoid((0.12, 0.0, 0.36), (0.065, 0.06, 0.065), 5 * n, 8 * n),    # head
        _cone((0.16, 0.0, 0.365), (0.33, 0.0, 0.34), 0.035, 6 * n),           # beak
        _ellipsoid((0.315, 0.0, 0.335), (0.03, 0.028, 0.025), 3 * n, 6 * n),  # hooked beak tip
    ]
    for y in (-0.06, 0.06):
        pieces.append(_tube((0.0, y, 0.16), (0.01, y, 0.02), 0.022, 4 * n, 2 * n))   # leg
        pieces.append(_ellipsoid((0.03, y, 0.015), (0.05, 0.03, 0.015), 3 * n, 6 * n))  # foot
    hub = np.array([-0.14, 0.0, 0.28])
    for k, y in enumerate((-0.05, 0.0, 0.05)):                                # tail feathers
        s = np.linspace(0, 1, 3 * n + 1)[:, None]
        rim = np.array([-0.26, y - 0.03, 0.38 - 0.03 * k]) * (1 - s) + np.array([-0.26, y + 0.03, 0.33 - 0.03 * k]) * s
        pieces.append(_fan(hub, rim))
    v, f = _soup(pieces)
    # the three fans share their hub: one vertex, three sheets (non-manifold)
    hubs = np.flatnonzero(np.all(np.isclose(v, hub), axis=1))
    f = np.where(np.isin(f, hubs), hubs[0], f)
    return SurfaceMesh(v, f, source="gallery:dodo")


def bat(detail: int = 2) -> SurfaceMesh:
    """A bat: a closed torso and head, and two thin open wing membranes (single sheets of
    triangles, scalloped trailing edge) that pass into the torso.  Span 0.6 m along y; z up."""
    n = max(1, int(detail))
    pieces = [_ellipsoid((0.0, 0.0, 0.0), (0.09, 0.045, 0.045), 5 * n, 10 * n),
              _ellipsoid((0.10, 0.0, 0.01), (0.035, 0.03, 0.03), 4 * n, 8 * n)]
    for ear in (-0.015, 0.015):
        pieces.append(_cone((0.11, ear, 0.03), (0.115, 1.6 * ear, 0.07), 0.012, 4 * n))
    nu, nv = 8 * n, 4 * n
    for side in (-1.0, 1.0):
        u = np.linspace(0.0, 1.0, nu + 1)                          # along the span
        w = np.linspace(0.0, 1.0, nv + 1)                          # leading edge to trailing edge
        uu, ww = np.meshgrid(u, w, indexing="ij")
        y = side * (0.02 + 0.28 * uu)
        lead = 0.05 + 0.03 * np.sin(np.pi * uu)                    # leading edge x
        chord = 0.16 * (1 - 0.55 * uu) * (1 - 0.18 * np.abs(np.sin(3 * np.pi * uu)))   # scallops
        x = lead - ww * chord
        z = 0.025 * np.sin(np.pi * uu) - 0.01 * ww
        v = np.stack([x, y, z], -1).reshape(-1, 3)
        idx = np.arange((nu + 1) * (nv + 1)).reshape(nu + 1, nv + 1)
        a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
        f = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
        pieces.append((v, f if side > 0 else f[:, ::-1]))
    v, f = _soup(pieces)
    return SurfaceMesh(v, f, source="gallery:bat")
