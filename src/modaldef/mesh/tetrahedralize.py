"""Fill a triangle surface with tets using fTetWild (``pytetwild``).

fTetWild re-meshes the surface inside an envelope (here 0.1 % of the bounding-box diagonal,
up to 0.2 % when it must coarsen), so the result's boundary vertices are not the input's: the
user's surface stays the render surface and is embedded in these tets.  It also accepts open
surfaces and polygon soups (it fills what the surface encloses by winding number).  It runs on
a copy scaled to a unit bounding box (fTetWild crashes on very small inputs); flat surfaces are
refused before it sees them (it crashes on those too).

Size: ``tet_size`` is the target edge length (at most a fifth of the bounding-box diagonal:
longer edges make fTetWild slow, not coarser); ``max_tets`` is an approximate cap (a result
over 1.25 x max_tets is redone coarser, at most twice).  With neither, about 5,000 tets.  fTetWild
never goes below what the surface detail needs inside the envelope, so a fine surface cannot be
coarsened without limit (a warning says when the cap could not be met).

Timing on 2 cores: the 2,562-vertex ``blob`` with the default size takes one fTetWild run of
about 5-6 s (5.6k-5.9k tets: its surface detail sets that floor; volume within 0.3 %).
fTetWild is multi-threaded and not deterministic: tet counts vary by a few % between runs.
"""
from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import tempfile
import warnings

import numpy as np

from ..errors import MeshError, ModaldefError, ModaldefWarning, OptionError
from .surface import validate_surface
from .types import SurfaceMesh, TetMesh
from .validate import signed_volumes, validate_tet_mesh

DEFAULT_MAX_TETS = 5000
CAP_SLACK = 1.25            # accept up to this factor over max_tets
EDGE_FACTOR = 1.7           # fTetWild makes 2-4x the tets of a packing of regular tets of edge h
EPSILONS = (1e-3, 1.5e-3, 2e-3)  # fTetWild envelope per attempt, relative to the bbox diagonal
MAX_EDGE = 0.2              # relative to the bbox diagonal: longer edges only make fTetWild slow
FLAT_VOLUME = 1e-9          # enclosed volume / bbox_diag^3 below which a surface is flat
MAX_ESTIMATE = 5e6          # refuse a tet_size that asks for more tets than this


def _enclosed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Volume the surface encloses; its convex hull's when it is not closed (0 when flat)."""
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        vol = abs(float(mesh.volume)) if mesh.is_watertight else 0.0
        if vol > 0 and math.isfinite(vol):
            return vol
        try:
            vol = float(mesh.convex_hull.volume)
        except Exception:  # flat input: qhull fails
            vol = 0.0
    return vol if math.isfinite(vol) else 0.0


def edge_length_for(volume: float, n_tets: float) -> float:
    """Edge length h such that about `n_tets` tets fill `volume` (regular tet: h^3 / (6 sqrt 2))."""
    return EDGE_FACTOR * (6.0 * math.sqrt(2.0) * volume / n_tets) ** (1.0 / 3.0)


def _run_ftetwild(vertices, faces, edge: float, epsilon: float) -> tuple[np.ndarray, np.ndarray]:
    """fTetWild in a child process (it can abort on odd input, and writes scratch files to its cwd)."""
    try:
        import pytetwild  # noqa: F401
    except ImportError:
        raise ModaldefError("tetrahedralizing a surface needs fTetWild: pip install pytetwild==0.2.3 "
                            "(or use --embed)") from None
    scratch = tempfile.mkdtemp(prefix="modaldef-ftetwild-")
    try:
        src, dst = os.path.join(scratch, "in.npz"), os.path.join(scratch, "out.npz")
        np.savez(src, vertices=np.asarray(vertices, np.float64), faces=np.asarray(faces, np.int64))
        proc = subprocess.run([sys.executable, "-m", "modaldef.mesh._ftetwild_worker", src, dst, repr(float(edge)),
                               repr(float(epsilon))], cwd=scratch, capture_output=True, text=True)
        if proc.returncode != 0 or not os.path.exists(dst):
            tail = (proc.stderr.strip().splitlines() or [""])[-1][:160]
            if "MemoryError" in proc.stderr or "bad_alloc" in proc.stderr:
                raise MeshError("fTetWild ran out of memory: ask for fewer tets (--max-tets) or use --embed")
            how = f"crashed (signal {-proc.returncode})" if proc.returncode < 0 else f"failed ({tail or 'no output'})"
            raise MeshError(f"fTetWild {how} on this surface: repair the surface or use --embed")
        with np.load(dst, allow_pickle=False) as d:
            return d["nodes"], d["tets"]
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def tetrahedralize(surface: SurfaceMesh, *, max_tets: int | None = None,
                   tet_size: float | None = None) -> TetMesh:
    """Tet mesh of the solid a triangle surface encloses.

    surface: vertices (n_verts, 3), faces (n_faces, 3); closed surfaces give the best result,
    open ones and soups are filled by winding number.  tet_size: target edge length [m];
    max_tets: approximate cap on the tet count (default about 5,000 when neither is given).
    Returns a validated TetMesh (positive volumes, no unused nodes) with source = surface.source.
    """
    if max_tets is not None and not (isinstance(max_tets, (int, np.integer)) and max_tets >= 1):
        raise OptionError(f"max_tets must be a positive integer, got {max_tets!r}")
    if tet_size is not None and not (math.isfinite(float(tet_size)) and float(tet_size) > 0):
        raise OptionError(f"tet_size must be a positive length, got {tet_size!r}")
    surface = validate_surface(surface)
    name = f"surface '{surface.source}'" if surface.source else "surface"

    # work in a unit frame (centre at 0, bbox diagonal 1): fTetWild has absolute tolerances
    # and crashes on very small or flat inputs, so those are refused here instead
    lo, hi = surface.vertices.min(axis=0), surface.vertices.max(axis=0)
    centre, scale = (lo + hi) / 2.0, float(np.linalg.norm(hi - lo))
    if not scale > 0:
        raise MeshError(f"{name} has all its vertices at one point: nothing to fill with tets")
    vertices = (surface.vertices - centre) / scale
    faces = surface.faces
    volume = _enclosed_volume(vertices, faces)
    if not volume > FLAT_VOLUME:
        raise MeshError(f"{name} is flat (it encloses no volume): it cannot be tetrahedralized; "
                        "give it a thickness or use --embed")

    cap = max_tets if max_tets is not None else (None if tet_size is not None else DEFAULT_MAX_TETS)
    edge = float(tet_size) / scale if tet_size is not None else edge_length_for(volume, cap)
    if cap is not None and tet_size is not None:
        edge = max(edge, edge_length_for(volume, cap))  # tet_size, unless that breaks the cap
    edge = min(edge, MAX_EDGE)
    estimate = 6.0 * math.sqrt(2.0) * volume / (edge / EDGE_FACTOR) ** 3
    if estimate > MAX_ESTIMATE:
        raise OptionError(f"{name}: tet_size={tet_size} / max_tets={max_tets} asks for about {estimate:.2g} tets, "
                          f"more than {MAX_ESTIMATE:.0e}: use a larger tet_size or a smaller max_tets")
    for attempt, epsilon in enumerate(EPSILONS):
        try:
            nodes, tets = _run_ftetwild(vertices, faces, edge, epsilon)
        except MeshError as exc:
            raise MeshError(f"{name}: {exc}") from None
        if tets.shape[0] == 0:
            raise MeshError(f"{name}: fTetWild produced no tets (the surface encloses no volume): "
                            "close the surface or use --embed")
        if cap is None or tets.shape[0] <= CAP_SLACK * cap or attempt == len(EPSILONS) - 1 \
                or edge >= MAX_EDGE:
            break
        # over the cap: the count near the surface scales like 1/h^2, so coarsen by that, and
        # widen the envelope a little (the surface detail it must follow sets a floor)
        edge = min(MAX_EDGE, edge * min(2.0, max(1.15, math.sqrt(tets.shape[0] / cap))))
    if cap is not None and tets.shape[0] > CAP_SLACK * cap:
        warnings.warn(f"{name}: fTetWild made {tets.shape[0]} tets, more than max_tets={cap}; the surface "
                      "detail needs them (use --embed for a coarser model)", ModaldefWarning, stacklevel=2)
    nodes = nodes * scale + centre

    # fTetWild's own conventions, not the user's problem: negative orientation, stray nodes
    if np.count_nonzero(signed_volumes(nodes, tets) < 0) * 2 > tets.shape[0]:
        tets = tets[:, [0, 2, 1, 3]]
    used = np.zeros(nodes.shape[0], dtype=bool)
    used[tets.ravel()] = True
    if not used.all():
        remap = np.cumsum(used) - 1
        nodes, tets = nodes[used], remap[tets]
    mesh, _ = validate_tet_mesh(TetMesh(nodes, tets, source=surface.source))
    return mesh


__all__ = ["tetrahedralize", "edge_length_for", "DEFAULT_MAX_TETS"]
