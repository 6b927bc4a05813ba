"""`modaldef precompute INPUT -o MODEL`: mesh in, modal model file out."""
from __future__ import annotations

import argparse
import sys

from ..pipeline import DEFAULTS


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("precompute", help="build a modal model from a mesh or built-in shape",
                       description="Build a modal model file from a tet mesh, a surface mesh or a built-in shape "
                                   "(box:LX,LY,LZ:NX,NY,NZ, beam:L,W,H:N, sheet:LX,LY,T:NX,NY, sphere:R:N, blob:SIZE:S).")
    p.add_argument("input", help="mesh file or built-in shape spec")
    p.add_argument("-o", "--output", required=True, help="model file to write (.npz)")
    add_precompute_options(p)
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    return p


def add_precompute_options(p: argparse.ArgumentParser) -> None:
    """Options shared by precompute and the commands that precompute on the fly."""
    g = p.add_argument_group("material")
    g.add_argument("--young", type=float, default=DEFAULTS["young"], metavar="E", help="Young's modulus [Pa] (default %(default)g)")
    g.add_argument("--poisson", type=float, default=DEFAULTS["poisson"], metavar="NU", help="Poisson's ratio (default %(default)g)")
    g.add_argument("--density", type=float, default=DEFAULTS["density"], metavar="RHO", help="density [kg/m^3] (default %(default)g)")
    g.add_argument("--materials", metavar="TOML", help="per-region materials file ([default], [[region]] with tag or box)")
    g.add_argument("--mass", choices=["consistent", "lumped", "onepoint"], default=DEFAULTS["mass"],
                   help="mass matrix rule (onepoint = CalculiX C3D4's; default %(default)s)")
    g.add_argument("--up", choices=["x", "y", "z"], default=None,
                   help="the input's up axis (default: y for glTF, z for the other formats); the viewer's "
                        "camera and gravity and the mode pictures use it")
    g = p.add_argument_group("anchoring")
    g.add_argument("--fix-box", type=float, nargs=6, action="append", metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"),
                   help="fix the nodes inside this box (repeatable); none: a free body")
    g.add_argument("--fix-nodes", metavar="FILE", help="file of 0-based node ids to fix")
    g = p.add_argument_group("volume mesh")
    g.add_argument("--embed", action="store_true", help="embed the surface in a coarse tet lattice (any surface, even a soup)")
    g.add_argument("--lattice", type=int, default=None, metavar="N", help=f"lattice cells along the longest side (default {DEFAULTS['lattice']})")
    g.add_argument("--max-tets", type=int, default=None, metavar="N", help="tetrahedralizer: about this many tets at most")
    g.add_argument("--tet-size", type=float, default=None, metavar="H", help="tetrahedralizer: target edge length [m]")
    g = p.add_argument_group("modes")
    g.add_argument("--modes", type=int, default=DEFAULTS["modes"], metavar="N", help="elastic modes to compute (default %(default)s)")
    g.add_argument("--min-resolution", type=float, default=DEFAULTS["min_resolution"], metavar="M",
                   help="cull modes that move no node more than this [m] under --max-force (default %(default)g; 0 disables)")
    g.add_argument("--max-force", type=float, default=DEFAULTS["max_force"], metavar="N",
                   help="largest force expected at a node [N] (default %(default)g)")
    g.add_argument("--fps", type=float, default=None, help="cull modes that alias at this frame rate (default: off)")
    g.add_argument("--damping", type=float, nargs=2, default=list(DEFAULTS["damping"]), metavar=("AK", "AM"),
                   help="Rayleigh damping C = AK K + AM M stored as the model default (default %(default)s)")


def precompute_kwargs(args) -> dict:
    """Keyword arguments for modaldef.precompute() from parsed options."""
    return dict(young=args.young, poisson=args.poisson, density=args.density, materials=args.materials,
                mass=args.mass, fix_box=args.fix_box or (), fix_nodes=args.fix_nodes, embed=args.embed,
                lattice=args.lattice, max_tets=args.max_tets, tet_size=args.tet_size, modes=args.modes,
                min_resolution=args.min_resolution or None, max_force=args.max_force, fps=args.fps,
                damping=tuple(args.damping), up=args.up)


def run(args) -> int:
    from ..pipeline import precompute
    from .info import print_summary

    model = precompute(args.input, output=args.output, progress=not args.quiet, **precompute_kwargs(args))
    if not args.quiet:
        print_summary(model, file=sys.stdout)
        print(f"wrote {args.output}")
    return 0
