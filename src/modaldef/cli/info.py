"""`modaldef info MODEL [--json]`: what a model file holds."""
from __future__ import annotations

import argparse
import json
import sys


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("info", help="describe a model file")
    p.add_argument("model", help="model file (.npz)")
    p.add_argument("--json", action="store_true", help="print JSON")
    return p


def print_summary(model, file=sys.stdout) -> None:
    """Human-readable summary of a ModalModel."""
    s = model.summary()
    kind = "free body" if model.is_free else f"anchored ({s['n_fixed_nodes']} fixed nodes)"
    print(f"modal model: {s['n_nodes']} nodes, {s['n_tets']} tets, {kind}", file=file)
    print(f"  modes: {s['n_modes']} elastic, {s['n_rigid_modes']} rigid; max residual {s['max_residual']:.2e}", file=file)
    if s["n_modes"]:
        f = s["frequencies_hz"]
        shown = ", ".join(f"{v:.4g}" for v in f[:8]) + (" ..." if len(f) > 8 else "")
        print(f"  frequencies [Hz]: {shown}", file=file)
    cul = s["culling"]
    if cul.get("culled"):
        reasons = {}
        for c in cul["culled"]:
            reasons[c["reason"]] = reasons.get(c["reason"], 0) + 1
        print(f"  culled: {len(cul['culled'])} of {cul['computed']} ({', '.join(f'{k}: {v}' for k, v in reasons.items())})", file=file)
    print(f"  mass {s['mass']:.6g} kg, volume {s['volume']:.6g} m^3, mass rule {s['mass_rule']}", file=file)
    print(f"  centre of mass [{', '.join(f'{v:.4g}' for v in s['center_of_mass'])}]", file=file)
    print(f"  render surface: {s['n_render_vertices']} vertices, {s['n_render_faces']} triangles", file=file)
    print(f"  damping (AK, AM): {s['damping'][0]:g}, {s['damping'][1]:g}", file=file)
    t = s.get("timings_s") or {}
    if t:
        print(f"  precompute {sum(t.values()):.2f} s (" + ", ".join(f"{k} {v:.2f}" for k, v in t.items() if v >= 0.01) + ")", file=file)


def run(args) -> int:
    from ..model import load

    model = load(args.model)
    if args.json:
        print(json.dumps(model.summary(), indent=2))
    else:
        print_summary(model)
    return 0
