"""USD export of a simulated scene: a point cache of each body's render surface (``usd-core``).

One ``UsdGeom.Mesh`` per body under ``/World`` with its world-space ``points`` (and ``extent``)
time-sampled at every recorded frame, grounds as static quads.  The stage is Z-up in metres
(``upAxis = "Z"``, ``metersPerUnit = 1``), ``timeCodesPerSecond`` is the scene's frame rate and
frame i is at time code ``time[i] * fps``.  ``.usda`` is text, ``.usdc`` and ``.usd`` are binary
(crate).  usd-core (Pixar's OpenUSD, Tomorrow Open Source Technology License 1.0) is an optional
dependency: ``pip install "modaldef[usd]"``.
"""
from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from ..errors import ModaldefError, OptionError
from ..fileio import atomic_write
from ..runtime.scene import frame_rate
from .gltf import PALETTE

USD_EXTENSIONS = (".usd", ".usda", ".usdc")


def _pxr():
    try:
        from pxr import Gf, Sdf, Usd, UsdGeom, Vt
    except ImportError:
        raise ModaldefError("writing USD needs the 'usd-core' package: pip install usd-core "
                            "(or pip install \"modaldef[usd]\")") from None
    return Gf, Sdf, Usd, UsdGeom, Vt


def _prim_name(name: str, used: set) -> str:
    """A valid, unique USD prim name from a body name."""
    base = re.sub(r"[^A-Za-z0-9_]", "_", name) or "body"
    if base[0].isdigit():
        base = "_" + base
    out, i = base, 1
    while out in used:
        i += 1
        out = f"{base}_{i}"
    used.add(out)
    return out


def scene_stage(scene, rec: dict, fps: float | None = None):
    """An in-memory USD stage of a recorded scene (see the module docstring)."""
    Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
    times = np.asarray(rec["time"], float)
    spec = getattr(scene, "spec", None) or {}
    if fps is None:
        fps = frame_rate(times) if len(times) > 1 else float(spec.get("fps", 30.0))
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    codes = times * fps
    stage.SetStartTimeCode(float(codes[0]))
    stage.SetEndTimeCode(float(codes[-1]))
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    used: set = set()
    n_bodies = len(rec["body_masses"])
    names = [b.name for b in scene.bodies.bodies] if hasattr(scene, "bodies") else [""] * n_bodies
    for b in range(n_bodies):
        name = _prim_name(names[b] or f"body_{b}", used)
        mesh = UsdGeom.Mesh.Define(stage, f"/World/{name}")
        F = np.asarray(rec[f"faces_{b}"], np.int64)
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(F)))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(F.reshape(-1).astype(np.int32)))
        mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        color = (spec.get("body", [{}] * n_bodies)[b].get("color") if spec else None) or PALETTE[b % len(PALETTE)]
        mesh.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, color))]))
        points, extent = mesh.CreatePointsAttr(), mesh.CreateExtentAttr()
        V = np.asarray(rec[f"vertices_{b}"], np.float32)
        for i, code in enumerate(codes):
            points.Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(V[i])), Usd.TimeCode(float(code)))
            extent.Set(Vt.Vec3fArray([Gf.Vec3f(*map(float, V[i].min(axis=0))), Gf.Vec3f(*map(float, V[i].max(axis=0)))]),
                       Usd.TimeCode(float(code)))
        prim = mesh.GetPrim()
        prim.SetCustomDataByKey("modaldef:anchored", bool(rec["body_anchored"][b]))
        prim.SetCustomDataByKey("modaldef:mass", float(rec["body_masses"][b]))
    _usd_grounds(stage, rec, Gf, UsdGeom, Vt)
    return stage


def _usd_grounds(stage, rec, Gf, UsdGeom, Vt) -> None:
    points = np.asarray(rec.get("ground_points", np.zeros((0, 3))), float).reshape(-1, 3)
    normals = np.asarray(rec.get("ground_normals", np.zeros((0, 3))), float).reshape(-1, 3)
    if not len(points):
        return
    n_bodies = len(rec["body_masses"])
    V = np.concatenate([np.asarray(rec[f"vertices_{b}"]).reshape(-1, 3) for b in range(n_bodies)])
    lo, hi = V.min(axis=0), V.max(axis=0)
    centre, half = 0.5 * (lo + hi), 2.0 * max(float(np.linalg.norm(hi - lo)), 1e-3)
    for i, (p, nrm) in enumerate(zip(points, normals)):
        nrm = nrm / np.linalg.norm(nrm)
        a = np.cross(nrm, [1.0, 0, 0]) if abs(nrm[0]) < 0.9 else np.cross(nrm, [0, 1.0, 0])
        a /= np.linalg.norm(a)
        b = np.cross(nrm, a)
        foot = centre - np.dot(centre - p, nrm) * nrm
        quad = np.array([foot + half * (sa * a + sb * b) for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
        mesh = UsdGeom.Mesh.Define(stage, f"/World/ground_{i}")
        mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(quad.astype(np.float32)))
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray([4]))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray([0, 1, 2, 3]))
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        mesh.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, quad.min(axis=0))),
                                             Gf.Vec3f(*map(float, quad.max(axis=0)))]))
        mesh.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(0.82, 0.82, 0.78)]))


def write_scene_usd(path, scene, rec: dict) -> Path:
    """Write a recorded scene as .usd / .usda / .usdc atomically (temp file + rename)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in USD_EXTENSIONS:
        raise OptionError(f"a USD file must end in .usd, .usda or .usdc, got '{path}'")
    stage = scene_stage(scene, rec)

    def write(tmp):
        os.unlink(tmp)                  # the layer writer creates the file itself
        if not stage.GetRootLayer().Export(tmp):
            raise ModaldefError(f"USD could not write '{path}'")

    return atomic_write(path, write)
