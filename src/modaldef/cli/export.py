"""`modaldef export MODEL.npz -o OUT`: a model for other programs.

OUT.glb / OUT.gltf: glTF 2.0, the render surface with a morph target per mode; OUT.html: the
standalone web player; OUT.U: Vega FEM's modal matrix (and OUT.eig, the eigenvalues).  With
``--vega-modes FILE.U`` the model's modes are replaced by Vega's (OUT.npz: a new model).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..errors import OptionError

EXTENSIONS = (".glb", ".gltf", ".html", ".u", ".npz")


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("export", help="write a model as glTF (.glb/.gltf), a web player (.html) or Vega modes (.U)",
                       description="Export a model: .glb/.gltf (render surface, one morph target per elastic "
                                   "mode), .html (a standalone web player: poke and drag it in any browser), "
                                   ".U (Vega FEM's modal matrix, with the eigenvalues in .eig next to it), or, with "
                                   "--vega-modes, .npz (the model with modes read from Vega files).")
    p.add_argument("model", help="model file (.npz, from `modaldef precompute`)")
    p.add_argument("-o", "--output", required=True, help="output file: .glb, .gltf, .html, .U or .npz")
    p.add_argument("--modes", type=int, default=None,
                   help="export the N lowest modes (default all; some engines play only 8 morph targets)")
    p.add_argument("--targets", choices=("auto", "sparse", "dense"), default="auto",
                   help="morph-target storage: sparse where smaller (auto, default), always sparse, or dense")
    p.add_argument("--vega-modes", metavar="FILE.U", default=None,
                   help="read Vega modes (binary .U) into the model; -o must be .npz")
    p.add_argument("--vega-eigenvalues", metavar="FILE", default=None,
                   help="eigenvalues [(rad/s)^2] for --vega-modes, a Vega matrix file or text (default: the "
                        ".U's name with .eig)")
    p.add_argument("--vega-frequencies", metavar="FILE", default=None,
                   help="instead of eigenvalues: the modes' natural frequencies [Hz], a Vega matrix file or text")
    return p


def run(args) -> int:
    from ..model import load

    out = Path(args.output)
    ext = out.suffix.lower()
    if ext not in EXTENSIONS:
        raise OptionError(f"-o/--output must end in .glb, .gltf, .html, .U or .npz, got '{out}'")
    if (ext == ".npz") != (args.vega_modes is not None):
        raise OptionError("-o OUT.npz goes with --vega-modes FILE.U (a model with Vega's modes), and "
                          "--vega-modes needs -o OUT.npz")
    if (args.vega_eigenvalues is not None or args.vega_frequencies is not None) and args.vega_modes is None:
        raise OptionError("--vega-eigenvalues and --vega-frequencies need --vega-modes")
    t0 = time.perf_counter()
    model = load(args.model)
    sparse = {"auto": "auto", "sparse": "always", "dense": "never"}[args.targets]
    if args.targets != "auto" and ext not in (".glb", ".gltf", ".html"):
        raise OptionError("--targets applies to glTF output (.glb, .gltf, .html) only")
    if ext in (".glb", ".gltf"):
        from ..export.gltf import write_model_gltf

        write_model_gltf(out, model, args.modes, sparse)
    elif ext == ".html":
        from ..export.player import write_player

        write_player(out, model, args.modes, sparse=sparse)
    elif ext == ".u":
        from ..export.vega import write_vega_modes

        write_vega_modes(out, model, args.modes)
    else:
        from ..export.vega import read_vega_modes

        if args.modes is not None:
            raise OptionError("--modes does not apply to --vega-modes (every mode in the file is read)")
        new = read_vega_modes(model, args.vega_modes, args.vega_eigenvalues, args.vega_frequencies)
        new.save(out)
    size = out.stat().st_size
    print(f"{args.model}: wrote {out} ({size / 1e6:.2f} MB, {time.perf_counter() - t0:.2f} s)", file=sys.stderr)
    return 0
