"""Built-in shapes, generated in code (no downloads): conforming tet meshes, and one smooth surface.

Spec strings (all lengths in metres, counts are cells):
  box:LX,LY,LZ:NX,NY,NZ      axis-aligned box with corner at the origin
  beam:L,W,H:N               box of length L along x, N cells along x (cross-section cells by aspect)
  sheet:LX,LY,T:NX,NY        thin plate one cell thick
  sphere:R:N                 ball of radius R centred at the origin, N cells across
  blob:SIZE:S                a smooth creature-like closed surface (head, tail, four legs), icosphere
                             subdivision level S (4: 2,562 vertices); precompute embeds or tetrahedralizes it
Parts may be omitted from the right: ``box``, ``sphere:0.5``, ``beam:2,0.2,0.1``.
"""
from __future__ import annotations

import numpy as np

from ..errors import OptionError
from .types import SurfaceMesh, TetMesh

# Kuhn (Freudenthal) subdivision of a unit cube into 6 tets: one path 000 -> 111 per axis order.
# Every cube is cut the same way, so neighbouring cubes share face diagonals: the mesh conforms.
_PERMS = [(0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)]


def _kuhn_corners() -> np.ndarray:
    """(6, 4, 3) int: corner offsets of the six Kuhn tets, positively oriented."""
    out = []
    for perm in _PERMS:
        v = [np.zeros(3, int)]
        for axis in perm:
            nxt = v[-1].copy()
            nxt[axis] = 1
            v.append(nxt)
        v = np.array(v)
        if np.linalg.det((v[1:] - v[0]).T.astype(float)) < 0:
            v[[1, 2]] = v[[2, 1]]
        out.append(v)
    return np.array(out)


def grid_tets(nx: int, ny: int, nz: int) -> tuple[np.ndarray, np.ndarray]:
    """Structured grid of the unit box [0,1]^3: nodes ((nx+1)(ny+1)(nz+1), 3), tets (6 nx ny nz, 4).

    Node (i, j, k) has index (i*(ny+1) + j)*(nz+1) + k.
    """
    i, j, k = np.meshgrid(np.arange(nx + 1), np.arange(ny + 1), np.arange(nz + 1), indexing="ij")
    nodes = np.stack([i.ravel() / nx, j.ravel() / ny, k.ravel() / nz], axis=1).astype(np.float64)
    ci, cj, ck = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    cells = np.stack([ci.ravel(), cj.ravel(), ck.ravel()], axis=1)  # (n_cells, 3)
    corners = _kuhn_corners()  # (6, 4, 3)
    ijk = cells[:, None, None, :] + corners[None]  # (n_cells, 6, 4, 3)
    idx = (ijk[..., 0] * (ny + 1) + ijk[..., 1]) * (nz + 1) + ijk[..., 2]
    return nodes, idx.reshape(-1, 4).astype(np.int64)


def box(lx: float = 1.0, ly: float = 1.0, lz: float = 1.0, nx: int = 4, ny: int = 4, nz: int = 4) -> TetMesh:
    """Box [0,lx]x[0,ly]x[0,lz] cut into nx*ny*nz cubes of 6 tets each."""
    nodes, tets = grid_tets(nx, ny, nz)
    return TetMesh(nodes * np.array([lx, ly, lz]), tets, source=f"box:{lx},{ly},{lz}:{nx},{ny},{nz}")


def _cube_to_sphere(u: np.ndarray) -> np.ndarray:
    """Smooth bijection from the surface of the cube [-1,1]^3 to the unit sphere (rows of u)."""
    x, y, z = u[:, 0], u[:, 1], u[:, 2]
    x2, y2, z2 = x * x, y * y, z * z
    return np.stack([
        x * np.sqrt(np.maximum(1 - y2 / 2 - z2 / 2 + y2 * z2 / 3, 0)),
        y * np.sqrt(np.maximum(1 - z2 / 2 - x2 / 2 + z2 * x2 / 3, 0)),
        z * np.sqrt(np.maximum(1 - x2 / 2 - y2 / 2 + x2 * y2 / 3, 0)),
    ], axis=1)


def ball(radius: float = 0.5, n: int = 8) -> TetMesh:
    """Ball of the given radius: a cube grid mapped shell by shell onto concentric spheres."""
    nodes, tets = grid_tets(n, n, n)
    p = nodes * 2.0 - 1.0
    s = np.abs(p).max(axis=1)
    u = np.divide(p, s[:, None], out=np.zeros_like(p), where=s[:, None] > 0)
    q = s[:, None] * _cube_to_sphere(u) * radius
    return TetMesh(q, tets, source=f"sphere:{radius}:{n}")


def blob(size: float = 0.6, subdivisions: int = 4) -> SurfaceMesh:
    """A smooth creature-like body about `size` long (head, tail, four stubby legs).

    A closed, manifold triangle surface: an icosphere warped along its rays, so it stays
    star-shaped and never folds.  It is a surface, so precompute tetrahedralizes or embeds it.
    """
    import trimesh

    ico = trimesh.creation.icosphere(subdivisions=int(subdivisions))
    d = np.asarray(ico.vertices, dtype=np.float64)
    bumps = [((1, 0, 0.35), 0.45, 0.15), ((-1, 0, 0.25), 0.3, 0.12),
             ((0.5, 0.45, -1), 0.35, 0.12), ((0.5, -0.45, -1), 0.35, 0.12),
             ((-0.5, 0.45, -1), 0.35, 0.12), ((-0.5, -0.45, -1), 0.35, 0.12)]
    r = np.ones(len(d))
    for c, h, w in bumps:
        c = np.asarray(c, float) / np.linalg.norm(c)
        r += h * np.exp(-(1.0 - d @ c) / w)
    q = d * r[:, None] * np.array([1.0, 0.6, 0.55])
    q *= size / (q[:, 0].max() - q[:, 0].min())
    return SurfaceMesh(q, np.asarray(ico.faces, dtype=np.int64), source=f"blob:{size}:{subdivisions}")


_DEFAULTS = {
    "box": ([1.0, 1.0, 1.0], [4, 4, 4]),
    "beam": ([1.0, 0.1, 0.1], [20]),
    "sheet": ([1.0, 1.0, 0.02], [12, 12]),
    "sphere": ([0.5], [8]),
    "blob": ([0.6], [4]),
}


def is_shape_spec(text: str) -> bool:
    """True when `text` names a built-in shape (e.g. 'box:1,1,1:4,4,4')."""
    return isinstance(text, str) and text.split(":", 1)[0] in _DEFAULTS


def _parse_list(part: str, default: list, kind, name: str, what: str) -> list:
    if part == "":
        return list(default)
    try:
        vals = [kind(v) for v in part.split(",")]
    except ValueError:
        raise OptionError(f"shape '{name}': cannot read {what} '{part}'; "
                          f"expected {len(default)} comma-separated {kind.__name__}s, e.g. "
                          f"{','.join(str(v) for v in default)}") from None
    if len(vals) != len(default):
        raise OptionError(f"shape '{name}': {what} needs {len(default)} values, got {len(vals)} ('{part}')")
    if any(not np.isfinite(v) or v <= 0 for v in vals):
        raise OptionError(f"shape '{name}': {what} must be positive, got '{part}'")
    return vals


def make_shape(spec: str) -> TetMesh | SurfaceMesh:
    """Build a built-in shape from its spec string (see module docstring)."""
    parts = spec.split(":")
    name = parts[0]
    if name not in _DEFAULTS or len(parts) > 3:
        raise OptionError(f"unknown shape '{spec}'; use one of box:LX,LY,LZ:NX,NY,NZ, beam:L,W,H:N, "
                          "sheet:LX,LY,T:NX,NY, sphere:R:N, blob:SIZE:N")
    dsize, dcount = _DEFAULTS[name]
    size = _parse_list(parts[1] if len(parts) > 1 else "", dsize, float, name, "sizes")
    count = _parse_list(parts[2] if len(parts) > 2 else "", dcount, int, name, "cell counts")
    if name == "box":
        return box(*size, *count)
    if name == "beam":
        length, w, h = size
        nl = count[0]
        ny, nz = (max(1, int(round(nl * w / length))), max(1, int(round(nl * h / length))))
        m = box(length, w, h, nl, ny, nz)
        return TetMesh(m.nodes, m.tets, source=spec)
    if name == "sheet":
        m = box(size[0], size[1], size[2], count[0], count[1], 1)
        return TetMesh(m.nodes, m.tets, source=spec)
    if name == "sphere":
        return ball(size[0], count[0])
    return blob(size[0], count[0])
