"""Per-tet materials: a default (E, nu, rho) plus regions (mesh region tags or boxes).

Materials TOML (SI units)::

    [default]                 # optional; otherwise --young/--poisson/--density
    young = 1e6
    poisson = 0.45
    density = 1000

    [[region]]                # tets carrying this region tag in the mesh file
    tag = 2
    young = 5e7

    [[region]]                # tets whose centroid lies in this box (later regions win)
    box = [0.0, 0.0, 0.0, 0.1, 0.2, 0.3]
    young = 2e6
    density = 1200
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import OptionError
from ..fileio import read_text

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


@dataclass(frozen=True)
class TetMaterials:
    """young, poisson, density: (n_tets,) float64 [Pa, -, kg/m^3]."""

    young: np.ndarray
    poisson: np.ndarray
    density: np.ndarray


def check_material(young: float, poisson: float, density: float, where: str = "") -> None:
    """Raise OptionError when a material is outside the physical range."""
    at = f" ({where})" if where else ""
    for name, v in (("Young's modulus", young), ("Poisson's ratio", poisson), ("density", density)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise OptionError(f"{name}{at} must be a number, got {v!r}")
        if not _finite(v):
            raise OptionError(f"{name}{at} must be a finite number, got {v!r}")
    young, poisson, density = float(young), float(poisson), float(density)
    if not (np.isfinite(young) and young > 0):
        raise OptionError(f"Young's modulus must be > 0 Pa{at}, got {young}")
    if not (np.isfinite(poisson) and 0 <= poisson < 0.5):
        raise OptionError(f"Poisson's ratio must be in [0, 0.5){at}, got {poisson} "
                          "(0.5 is incompressible, which linear tets cannot represent)")
    if not (np.isfinite(density) and density > 0):
        raise OptionError(f"density must be > 0 kg/m^3{at}, got {density}")


_KEYS = {"young", "poisson", "density"}


def _finite(v) -> bool:
    try:
        return math.isfinite(float(v))
    except OverflowError:  # an integer beyond the float range
        return False


def _is_number(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float))


def check_materials_spec(data, where: str = "materials") -> None:
    """Raise OptionError unless `data` has the shape of a materials file (see module docstring):
    a [default] table and [[region]] tables with numbers where numbers go."""
    if not isinstance(data, dict):
        raise OptionError(f"{where} must be a table with [default] and [[region]], got {type(data).__name__}")
    unknown = set(data) - {"default", "region"}
    if unknown:
        raise OptionError(f"{where}: unknown table(s) {sorted(map(str, unknown))}; "
                          "expected [default] and [[region]]")
    d = data.get("default", {})
    if not isinstance(d, dict):
        raise OptionError(f"{where}: [default] must be a table of young / poisson / density, got {d!r}")
    bad = set(d) - _KEYS
    if bad:
        raise OptionError(f"{where}: [default] has unknown key(s) {sorted(repr(str(b))[1:-1] for b in bad)} (known: young, poisson, "
                          "density)")
    for k, v in d.items():
        if not _is_number(v):
            raise OptionError(f"{where}: [default] {k} must be a number, got {v!r}")
    regions = data.get("region", [])
    if isinstance(regions, dict):
        regions = [regions]
    if not (isinstance(regions, list) and all(isinstance(r, dict) for r in regions)):
        raise OptionError(f"{where}: 'region' must be [[region]] tables, got {regions!r}")
    for i, reg in enumerate(regions):
        bad = set(reg) - _KEYS - {"tag", "box", "name"}
        if bad:
            raise OptionError(f"{where}: region {i} has unknown key(s) {sorted(repr(str(b))[1:-1] for b in bad)}")
        if ("tag" in reg) == ("box" in reg):
            raise OptionError(f"{where}: region {i} needs exactly one of 'tag' or 'box'")
        if "tag" in reg and (isinstance(reg["tag"], bool) or not isinstance(reg["tag"], int)):
            raise OptionError(f"{where}: region {i} tag must be an integer region tag, got {reg['tag']!r}")
        if "box" in reg:
            b = reg["box"]
            if not (isinstance(b, list) and len(b) == 6 and all(_is_number(x) and _finite(x) for x in b)):
                raise OptionError(f"{where}: region {i} box needs 6 finite numbers x0 y0 z0 x1 y1 z1, got {b!r}")
        for k in _KEYS & set(reg):
            if not _is_number(reg[k]):
                raise OptionError(f"{where}: region {i} {k} must be a number, got {reg[k]!r}")


def read_materials_toml(path: str | Path) -> dict:
    """Parse and check a materials TOML file (see module docstring); returns the raw dict."""
    path = Path(path)
    text = read_text(path, f"materials file '{path}'", "save it as UTF-8 TOML")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise OptionError(f"materials file '{path}' is not valid TOML: {exc}") from None
    check_materials_spec(data, f"materials file '{path}'")
    return data


def tet_materials(nodes: np.ndarray, tets: np.ndarray, *, young: float, poisson: float, density: float,
                  regions: np.ndarray | None = None, spec: dict | None = None,
                  file_materials: dict | None = None) -> TetMaterials:
    """Per-tet material arrays.

    Precedence (later wins): the defaults, materials stored in the mesh file (e.g. Vega),
    the materials file's [default], then its [[region]] entries in order.
    """
    n = len(tets)
    spec = spec or {}
    check_materials_spec(spec)
    d = spec.get("default", {})
    base = {"young": d.get("young", young), "poisson": d.get("poisson", poisson),
            "density": d.get("density", density)}
    check_material(base["young"], base["poisson"], base["density"], "default material")
    arr = {k: np.full(n, float(v)) for k, v in base.items()}
    if file_materials and not d:
        for k in _KEYS:
            if k in file_materials:
                arr[k] = np.asarray(file_materials[k], dtype=float).copy()
    centroids = nodes[tets].mean(axis=1)
    regs = spec.get("region", [])
    for i, reg in enumerate([regs] if isinstance(regs, dict) else regs):
        if "tag" in reg:
            if regions is None:
                raise OptionError(f"materials region {i} selects tag {reg['tag']}, but the mesh has no region tags")
            sel = regions == int(reg["tag"])
        else:
            b = np.asarray(reg["box"], float)
            sel = np.all((centroids >= b[:3]) & (centroids <= b[3:]), axis=1)
        if not sel.any():
            raise OptionError(f"materials region {i} ({'tag ' + str(reg['tag']) if 'tag' in reg else 'box ' + str(reg['box'])}) "
                              "matches no tets; check the tag or box")
        m = {k: float(reg.get(k, base[k])) for k in _KEYS}
        check_material(m["young"], m["poisson"], m["density"], f"region {i}")
        for k in _KEYS:
            if k in reg:
                arr[k][sel] = m[k]
    for k in _KEYS:
        bad = ~np.isfinite(arr[k])
        if bad.any():
            raise OptionError(f"material '{k}' is not finite on some tets")
    if (arr["young"] <= 0).any() or ((arr["poisson"] < 0) | (arr["poisson"] >= 0.5)).any() or (arr["density"] <= 0).any():
        bad = np.where((arr["young"] <= 0) | (arr["poisson"] < 0) | (arr["poisson"] >= 0.5) | (arr["density"] <= 0))[0]
        from ..errors import _ids
        raise OptionError(f"tets {_ids(bad)} have out-of-range materials (need E > 0, 0 <= nu < 0.5, rho > 0)")
    return TetMaterials(arr["young"], arr["poisson"], arr["density"])
