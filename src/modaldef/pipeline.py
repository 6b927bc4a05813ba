"""precompute(): mesh in, verified modal model out.  The one place the precompute stages chain.

read -> volume mesh (validate | tetrahedralize | embedding lattice) -> render embedding
-> materials -> fixed nodes -> assemble K, M -> eigen-decomposition -> culling
-> rigid-body parameters -> ModalModel (-> file)
"""
from __future__ import annotations

import hashlib
import os
import platform
import sys
import time
import warnings
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from . import __version__
from .eigen.solve import solve_modes
from .errors import OptionError
from .fem.assemble import assemble_mass, assemble_stiffness, pair_pattern, reduce_dofs
from .fem.element import MASS_RULES
from .fem.fixed import check_anchored, node_components, nodes_in_boxes, read_node_ids
from .fem.materials import check_material, read_materials_toml, tet_materials
from .mesh.embedding import boundary_faces, locate_points, node_embedding
from .mesh.lattice import lattice_mesh
from .mesh.shapes import is_shape_spec, make_shape
from .mesh.types import SurfaceMesh, TetMesh
from .model import ModalModel
from .modes.cull import cull_modes
from .modes.rigid import mass_properties, rigid_basis

DEFAULTS = dict(young=1e6, poisson=0.45, density=1000.0, modes=40, mass="consistent",
                damping=(1e-4, 0.5), min_resolution=1e-4, max_force=6e4, lattice=10)


class Progress:
    """Per-stage progress: a bar for long stages and the time of each (silent when disabled)."""

    def __init__(self, enabled: bool, n_stages: int):
        self.enabled, self.n, self.i = enabled, n_stages, 0
        self.times: dict[str, float] = {}
        self._bar = None

    @contextmanager
    def stage(self, name: str):
        self.i += 1
        t0 = time.perf_counter()
        if self.enabled:
            from tqdm import tqdm

            # disable=None: no bar when stderr is not a terminal (logs get the timing lines only).
            self._bar = tqdm(total=1000, desc=f"[{self.i}/{self.n}] {name:<22}", leave=False,
                             bar_format="{desc} {bar} {elapsed}", file=sys.stderr, disable=None)
        try:
            yield self
        finally:
            dt = time.perf_counter() - t0
            self.times[name] = round(dt, 4)
            if self.enabled:
                self._bar.close()
                self._bar = None
                print(f"[{self.i}/{self.n}] {name:<22} {dt:8.2f} s", file=sys.stderr)

    def update(self, fraction: float, message: str = "") -> None:
        """Callback for long stages: fraction in [0, 1] of the current stage."""
        if self._bar is not None and not self._bar.disable:
            self._bar.n = int(1000 * min(max(fraction, 0.0), 1.0))
            if message:
                self._bar.set_postfix_str(message, refresh=False)
            self._bar.refresh()


def _read_input(source) -> tuple[TetMesh | SurfaceMesh, str]:
    """The input as a mesh, and a content hash for provenance."""
    if isinstance(source, (TetMesh, SurfaceMesh)):
        arrs = (source.nodes, source.tets) if isinstance(source, TetMesh) else (source.vertices, source.faces)
        return source, hashlib.sha256(b"".join(np.ascontiguousarray(a).tobytes() for a in arrs)).hexdigest()
    if isinstance(source, tuple) and len(source) == 2:
        nodes, tets = (np.asarray(a) for a in source)
        m = TetMesh(np.asarray(nodes, float), np.asarray(tets, np.int64), source="arrays")
        return _read_input(m)
    if isinstance(source, str) and is_shape_spec(source) and not os.path.exists(source):
        return make_shape(source), hashlib.sha256(source.encode()).hexdigest()
    from .mesh.io import read_mesh

    path = Path(source)
    mesh = read_mesh(path)
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    if path.suffix.lower() in (".node", ".ele"):
        other = path.with_suffix(".ele" if path.suffix.lower() == ".node" else ".node")
        if other.exists():
            h.update(other.read_bytes())
    return mesh, h.hexdigest()


def _check_options(o: dict) -> None:
    check_material(o["young"], o["poisson"], o["density"], "--young/--poisson/--density")
    if not isinstance(o["modes"], (int, np.integer)) or o["modes"] < 1:
        raise OptionError(f"--modes must be a positive integer, got {o['modes']!r}")
    if o["mass"] not in MASS_RULES:
        raise OptionError(f"--mass must be one of {', '.join(MASS_RULES)}, got {o['mass']!r}")
    ak, am = o["damping"]
    if not (np.isfinite(ak) and np.isfinite(am) and ak >= 0 and am >= 0):
        raise OptionError(f"--damping AK AM must be finite and >= 0, got {ak} {am}")
    if o["fps"] is not None and not (o["fps"] > 0):
        raise OptionError(f"--fps must be > 0, got {o['fps']}")
    if o["min_resolution"] is not None and not (o["min_resolution"] >= 0):
        raise OptionError(f"--min-resolution must be >= 0 m, got {o['min_resolution']}")
    if o["max_force"] is not None and not (o["max_force"] > 0):
        raise OptionError(f"--max-force must be > 0 N, got {o['max_force']}")
    if o["max_tets"] is not None and not (o["max_tets"] >= 10):
        raise OptionError(f"--max-tets must be at least 10, got {o['max_tets']}")
    if o["tet_size"] is not None and not (o["tet_size"] > 0):
        raise OptionError(f"--tet-size must be > 0, got {o['tet_size']}")


def _carry_tet_data(src: TetMesh, lat: TetMesh) -> TetMesh:
    """The lattice `lat` with the region tags and file materials of the tet mesh `src` it embeds:
    each lattice tet takes those of the input tet that holds its centroid (the nearest one for
    lattice tets that stick out of the object)."""
    import dataclasses

    if src.tet_regions is None and not src.tet_materials:
        return lat
    hit, _ = locate_points(src.nodes, src.tets, lat.nodes[lat.tets].mean(axis=1))
    regions = None if src.tet_regions is None else np.asarray(src.tet_regions)[hit]
    mats = None if not src.tet_materials else {k: np.asarray(v)[hit] for k, v in src.tet_materials.items()}
    return dataclasses.replace(lat, tet_regions=regions, tet_materials=mats)


UP_AXES = ("x", "y", "z")


def check_up(up) -> str:
    """The up axis 'x' | 'y' | 'z' (OptionError otherwise)."""
    if not isinstance(up, str) or up.lower() not in UP_AXES:
        raise OptionError(f"up must be one of x, y, z (the axis that points up in the input), got {up!r}")
    return up.lower()


def detect_up(source) -> str:
    """The up axis of an input: 'y' for glTF files (Y-up by the glTF specification), 'z' otherwise."""
    if isinstance(source, (str, os.PathLike)) and Path(source).suffix.lower() in (".gltf", ".glb"):
        return "y"
    return "z"


def precompute(source, *, young: float = DEFAULTS["young"], poisson: float = DEFAULTS["poisson"],
               density: float = DEFAULTS["density"], materials: str | os.PathLike | dict | None = None,
               fix_box=(), fix_nodes: str | os.PathLike | np.ndarray | None = None,
               mass: str = DEFAULTS["mass"], modes: int = DEFAULTS["modes"], embed: bool = False,
               lattice: int | None = None, max_tets: int | None = None, tet_size: float | None = None,
               min_resolution: float | None = DEFAULTS["min_resolution"],
               max_force: float | None = DEFAULTS["max_force"], fps: float | None = None,
               damping: tuple[float, float] = DEFAULTS["damping"], output: str | os.PathLike | None = None,
               progress: bool = False, up: str | None = None) -> ModalModel:
    """Build a modal model from a mesh.

    source: a mesh file (tet: .msh .mesh .vtk .vtu .node/.ele .veg .npz; surface: .obj .ply .stl
      .off .gltf .glb), a built-in shape spec ('box:1,1,1:4,4,4', 'beam', 'sheet', 'sphere',
      'blob'), a TetMesh / SurfaceMesh, or a (nodes (n,3), tets (m,4)) tuple.
    young [Pa], poisson, density [kg/m^3]: the default material; `materials`: a TOML file (or its
      parsed dict) with [default] and [[region]] entries (tag or box).
    fix_box: iterable of (x0, y0, z0, x1, y1, z1) boxes; fix_nodes: file of 0-based node ids (or an
      array).  No fixed nodes: a free body (6 rigid modes per component, stored apart).
    mass: 'consistent' | 'lumped' | 'onepoint'.  modes: number of elastic modes to compute.
    embed / lattice: put the surface in a coarse lattice with `lattice` cells along its longest side
      (paper section 4) instead of tetrahedralizing it; max_tets / tet_size: tetrahedralizer size.
    min_resolution [m] / max_force [N] / fps: culling (paper 3.2); None disables a criterion.
    damping: Rayleigh (alpha_K, alpha_M) stored as the model's default.
    output: write the model there (atomically).  progress: show per-stage progress on stderr.
    up: 'x' | 'y' | 'z', the input's up axis (stored with the model: the viewer's camera and
      gravity, mode pictures); None detects it: 'y' for glTF (Y-up by specification), else 'z'
      (OBJ, PLY, STL and OFF carry no up axis; most CAD and FEM files are Z-up, scans often Y-up:
      say --up y for those).
    """
    opts = dict(young=float(young), poisson=float(poisson), density=float(density), modes=modes, mass=mass,
                damping=tuple(float(v) for v in damping), min_resolution=min_resolution, max_force=max_force,
                fps=fps, max_tets=max_tets, tet_size=tet_size, embed=bool(embed), lattice=lattice)
    if isinstance(modes, float) and modes.is_integer():
        opts["modes"] = int(modes)
    _check_options(opts)
    up = detect_up(source) if up is None else check_up(up)
    spec = materials if isinstance(materials, dict) else (read_materials_toml(materials) if materials else None)
    fix_boxes = [tuple(float(v) for v in b) for b in (fix_box or ())]
    prog = Progress(progress, 10)

    with prog.stage("read input"):
        mesh, input_hash = _read_input(source)

    with prog.stage("volume mesh"):
        node_map = None
        surface = None
        if isinstance(mesh, SurfaceMesh):
            from .mesh.surface import require_closed_manifold, validate_surface

            surface = validate_surface(mesh)
            if embed:
                vol = lattice_mesh(surface, lattice or DEFAULTS["lattice"])
            else:
                require_closed_manifold(surface)
                from .mesh.tetrahedralize import tetrahedralize

                vol = tetrahedralize(surface, max_tets=max_tets, tet_size=tet_size)
        else:
            from .mesh.validate import validate_tet_mesh

            vol, node_map = validate_tet_mesh(mesh)
            if embed:
                faces = boundary_faces(vol.tets)
                used = np.unique(faces)
                remap = np.full(vol.n_nodes, -1, np.int64)
                remap[used] = np.arange(len(used))
                surface = SurfaceMesh(vol.nodes[used], remap[faces], source=vol.source)
                vol = _carry_tet_data(vol, lattice_mesh(surface, lattice or DEFAULTS["lattice"]))
                node_map = None
        nodes, tets = vol.nodes, vol.tets

    with prog.stage("render embedding"):
        face_uv = None
        if surface is not None:
            render_vertices = surface.vertices
            render_faces = surface.faces
            face_uv = surface.extra.get("face_uv")
            if face_uv is not None and np.shape(face_uv) != (len(render_faces), 3, 2):
                face_uv = None                              # not this surface's (edited after reading)
            render_tet, render_bary = locate_points(nodes, tets, render_vertices)
        else:
            faces = boundary_faces(tets)
            used = np.unique(faces)
            remap = np.full(len(nodes), -1, np.int64)
            remap[used] = np.arange(len(used))
            render_vertices, render_faces = nodes[used], remap[faces]
            render_tet, render_bary = node_embedding(tets, used)

    with prog.stage("materials"):
        mats = tet_materials(nodes, tets, young=opts["young"], poisson=opts["poisson"], density=opts["density"],
                             regions=vol.tet_regions, spec=spec, file_materials=vol.tet_materials)

    with prog.stage("fixed nodes"):
        fixed = np.zeros(0, np.int64)
        if fix_boxes:
            fixed = nodes_in_boxes(nodes, fix_boxes)
        if fix_nodes is not None:
            n_in = len(node_map) if node_map is not None else len(nodes)
            ids = (read_node_ids(fix_nodes, n_in) if not isinstance(fix_nodes, np.ndarray)
                   else np.unique(np.asarray(fix_nodes, np.int64)))
            if node_map is not None:
                mapped = node_map[ids]
                if (mapped < 0).any():
                    warnings.warn(f"{int((mapped < 0).sum())} --fix-nodes ids refer to unreferenced nodes "
                                  "that were dropped; ignoring them", stacklevel=2)
                ids = mapped[mapped >= 0]
            fixed = np.union1d(fixed, ids)
        components = node_components(tets, len(nodes))
        check_anchored(components, fixed, tets)

    with prog.stage("assemble K, M"):
        pat = pair_pattern(tets, len(nodes))
        K = assemble_stiffness(nodes, tets, mats.young, mats.poisson, pat)
        M = assemble_mass(nodes, tets, mats.density, opts["mass"], pat)

    with prog.stage("eigen-decomposition"):
        n_dof = 3 * len(nodes)
        if fixed.size:
            is_free = np.ones(n_dof, bool)
            is_free[(3 * fixed[:, None] + np.arange(3)).ravel()] = False
            free_dofs = np.where(is_free)[0]
            R = np.zeros((n_dof, 0))
            # solve_modes checks the count (check_n_modes: at most the free DOFs) and serves a
            # request for all or most of them with a dense solve.
            res = solve_modes(reduce_dofs(K, free_dofs), reduce_dofs(M, free_dofs), opts["modes"],
                              progress=prog.update)
            W = np.zeros((n_dof, res.vectors.shape[1]))
            W[free_dofs] = res.vectors
        else:
            R = rigid_basis(nodes, M, components)      # 6 per component, stored apart
            # At most n_dof - 6 components elastic modes (checked by solve_modes).
            res = solve_modes(K, M, opts["modes"], rigid_basis=R, progress=prog.update)
            W = res.vectors
        lam = res.eigenvalues

    with prog.stage("culling"):
        keep, record = cull_modes(lam, W, min_resolution=opts["min_resolution"], max_force=opts["max_force"],
                                  fps=opts["fps"], damping=opts["damping"], cap=opts["modes"])
        if len(keep) == 0:
            reasons = sorted({c["reason"] for c in record})
            raise OptionError(f"all {len(lam)} modes were culled ({', '.join(reasons)}): relax --min-resolution, "
                              "--max-force or --fps (0 / unset disables a criterion)")
        lam, W, resid = lam[keep], W[:, keep], res.residuals[keep]

    with prog.stage("rigid-body parameters"):
        mp = mass_properties(nodes, tets, mats.density)

    with prog.stage("rotation fields"):             # for modal warping (runtime/warp.py)
        from .runtime.warp import rotation_field

        rotations = rotation_field(nodes, tets, W)

    import scipy

    provenance = {"input": str(source) if isinstance(source, (str, os.PathLike)) else type(source).__name__,
                  "input_sha256": input_hash, "modaldef": __version__, "numpy": np.__version__,
                  "scipy": scipy.__version__, "python": platform.python_version(),
                  "eigen": {k: v for k, v in res.info.items() if isinstance(v, (int, float, str))},
                  "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    options = {k: (list(v) if isinstance(v, tuple) else v) for k, v in opts.items()}
    options.update(fix_box=[list(b) for b in fix_boxes], fix_nodes=str(fix_nodes) if isinstance(fix_nodes, (str, os.PathLike)) else None,
                   materials=str(materials) if isinstance(materials, (str, os.PathLike)) else (materials is not None))
    with prog.stage("write model"):
        model = ModalModel(
            rest_positions=np.ascontiguousarray(nodes, float), tets=np.ascontiguousarray(tets, np.int64),
            tet_young=mats.young, tet_poisson=mats.poisson, tet_density=mats.density,
            tet_regions=(np.asarray(vol.tet_regions, np.int64) if vol.tet_regions is not None
                         else np.full(len(tets), -1, np.int64)),
            fixed_nodes=fixed.astype(np.int64), node_component=components,
            eigenvalues=np.ascontiguousarray(lam), modes=np.ascontiguousarray(W), residuals=np.asarray(resid),
            rigid_modes=np.ascontiguousarray(R), mass=mp["mass"], volume=mp["volume"],
            center_of_mass=mp["center_of_mass"], inertia=mp["inertia"],
            damping=np.asarray(opts["damping"], float), render_vertices=np.ascontiguousarray(render_vertices, float),
            render_faces=np.ascontiguousarray(render_faces, np.int64), render_tet=render_tet,
            render_bary=render_bary, mass_rule=opts["mass"],
            render_face_uv=None if face_uv is None else np.ascontiguousarray(face_uv, float),
            mode_rotations=rotations,
            meta={"culling": {"computed": int(len(res.eigenvalues)), "kept": int(len(keep)), "culled": record},
                  "options": options, "provenance": provenance, "timings_s": prog.times, "up": up},
        )
        if output is not None:
            model.save(output)
    return model
