"""Precompute speed and memory, against CalculiX and against the paper's Table 1.

The big case is the 32x32x32 box (196,608 tets, 35,937 nodes; E = 1 MPa, nu = 0.3, rho = 1000),
clamped at x = 0 and free, 40 modes, with the one-point mass rule (CalculiX C3D4's, so the two
solve the same eigenproblem) and with the default consistent mass.  Every precompute runs in a
fresh subprocess, which reports its stage times and its own peak RSS; CalculiX (1 thread, its
fastest here) runs on the same mesh in the same invocation, and its eigenvalues are compared.
Then meshes of the sizes of the paper's Table 1 (Hauser, Shen & O'Brien 2003), next to its times.

    python benchmarks/bench_precompute.py            # the full run (CalculiX takes minutes)
    python benchmarks/bench_precompute.py --repeat 1 # one precompute per case instead of 3
    python benchmarks/bench_precompute.py --quick    # a small smoke run, nothing written

Each big-box case runs --repeat times (default 3, in rounds over the four cases, each in a fresh
process): the machines this runs on are shared and the same run varies by 10-20 %.  The tables show
the run with the median total, and the range of the totals.

Writes the tables to stdout and to benchmarks/results/precompute.md, and puts them in
benchmarks/README.md between the precompute markers.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from readme_section import replace_section

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results" / "precompute.md"
RAW = HERE / "results" / "precompute.json"  # raw numbers; --reuse-calculix reads CalculiX's from here
README = HERE / "README.md"
COMMAND = "python benchmarks/bench_precompute.py"

MATERIAL = dict(young=1e6, poisson=0.3, density=1000.0)
CLAMP_X0 = [(-1.0, -1.0, -1.0, 1e-9, 2.0, 2.0)]  # the x = 0 face of a box at the origin
GOALS = dict(total_s=15.0, speedup=5.0, peak_gb=4.0)

# The paper's Table 1: name, nodes, tets, modes, seconds (2003 hardware), and a mesh of that size.
PAPER = [
    ("Brain", 304, 997, 40, 68.5, "box:0.14,0.1,0.1:7,5,5", False),
    ("Dodo", 113, 295, 40, 6.2, "box:0.1,0.1,0.075:4,4,3", False),
    ("Bunny", 37114, 15507, 32, 24 * 60.0, "sphere:0.1:14", False),
    ("Sphere", 80, 282, 40, 2.9, "sphere:0.1:4", False),
    ("Sheet", 195, 486, 20, 14.4, "sheet:1,1,0.02:9,9", True),
    ("Bat", 310, 1030, 20, 68.9, "box:0.14,0.1,0.1:7,5,5", False),
]
STAGE_ORDER = ["read input", "volume mesh", "render embedding", "materials", "fixed nodes", "assemble K, M",
               "eigen-decomposition", "culling", "rigid-body parameters", "write model"]


# ---- one precompute, in a fresh process -------------------------------------------------------
def eigen_sources_sha() -> str:
    """Short sha256 of src/modaldef/eigen/*.py: names the eigensolver version a run used."""
    import hashlib

    h = hashlib.sha256()
    for f in sorted((ROOT / "src" / "modaldef" / "eigen").glob("*.py")):
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:12]


def worker(job: dict) -> dict:
    """Run one precompute (this process is fresh); returns timings, sizes, eigenvalues, peak RSS."""
    sha = eigen_sources_sha()
    t0 = time.perf_counter()
    import modaldef

    t_import = time.perf_counter() - t0
    t0 = time.perf_counter()
    model = modaldef.precompute(job["source"], fix_box=job["fix_box"], mass=job["mass"], modes=job["modes"],
                                min_resolution=None, max_force=None, **MATERIAL)
    total = time.perf_counter() - t0
    eigen = model.meta.get("provenance", {}).get("eigen", {})
    return {"total_s": total, "import_s": t_import, "timings_s": model.meta["timings_s"],
            "n_nodes": model.n_nodes, "n_tets": model.n_tets, "n_modes": model.n_modes,
            "n_fixed": int(len(model.fixed_nodes)), "eigenvalues": [float(v) for v in model.eigenvalues],
            "max_residual": float(model.residuals.max()), "eigen": eigen, "eigen_sha": sha,
            "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}


def run_precompute(source: str, *, fixed: bool, mass: str, modes: int) -> dict:
    """precompute in a fresh subprocess (so its peak RSS is its own)."""
    job = dict(source=source, fix_box=CLAMP_X0 if fixed else [], mass=mass, modes=modes)
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", json.dumps(job)],
                         capture_output=True, text=True, env=env, cwd=ROOT)
    if out.returncode != 0:
        raise RuntimeError(f"precompute {job} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def run_calculix(source: str, *, fixed: bool, modes: int) -> dict:
    """CalculiX on the same mesh and materials, 1 thread: wall time, peak RSS, eigenvalues."""
    from modaldef.export import read_eigenvalues, run_ccx, write_inp
    from modaldef.fem.fixed import nodes_in_boxes
    from modaldef.mesh.shapes import make_shape

    mesh = make_shape(source)
    fixed_nodes = nodes_in_boxes(mesh.nodes, CLAMP_X0) if fixed else np.zeros(0, np.int64)
    n_rigid = 0 if fixed else 6
    with tempfile.TemporaryDirectory(prefix="bench-ccx-") as tmp:
        t0 = time.perf_counter()
        deck = write_inp(Path(tmp) / "bench.inp", mesh.nodes, mesh.tets, MATERIAL["young"], MATERIAL["poisson"],
                         MATERIAL["density"], fixed_nodes, modes, n_rigid=n_rigid)
        t_deck = time.perf_counter() - t0
        run = run_ccx(deck, threads=1, timeout=1800)
        lam = read_eigenvalues(run.dat_path, n_rigid=n_rigid)
    return {"total_s": run.wall_s, "deck_s": t_deck, "peak_rss_bytes": run.peak_rss_bytes,
            "eigenvalues": [float(v) for v in lam[:modes]]}


# ---- tables ---------------------------------------------------------------------------------
def _gb(b) -> str:
    return "n/a" if b is None else f"{b / 1e9:.2f} GB"


def _eigen_version(res: dict) -> str:
    e = res.get("eigen", {})
    keys = [k for k in ("backend", "method", "block_size", "n_blocks", "n_backsolves", "basis_size") if k in e]
    return ", ".join(f"{k} {e[k]}" for k in keys) or "unknown"


def _git_version(shas: set[str]) -> str:
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                             check=True).stdout.strip()
        eig = subprocess.run(["git", "log", "-1", "--format=%h %s", "--", "src/modaldef/eigen"], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "src/modaldef/eigen"], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    used = (f"eigen/*.py sha256 {next(iter(shas))}" if len(shas) == 1
            else f"**mixed eigensolver versions across runs: {', '.join(sorted(shas))}**")
    return (f"HEAD {rev}; last eigensolver commit: {eig}"
            + (" plus uncommitted eigensolver changes" if dirty else "") + f"; {used}")


def median_run(rs: list[dict]) -> dict:
    """The run with the median total (the lower middle one of an even count)."""
    return sorted(rs, key=lambda r: r["total_s"])[(len(rs) - 1) // 2]


def _range(rs: list[dict]) -> str:
    t = sorted(r["total_s"] for r in rs)
    return f" ({t[0]:.1f}–{t[-1]:.1f})" if len(t) > 1 else ""


def big_tables(runs: dict, ccx: dict, every: dict | None = None) -> list[str]:
    """Main table (one row per case: its median run), stage table, goals.  every: case -> all its runs."""
    every = every or {k: [r] for k, r in runs.items()}
    n_rep = max(len(v) for v in every.values())
    out = [f"| run | mass | nodes | tets | modes | total{' (range of ' + str(n_rep) + ')' if n_rep > 1 else ''} | "
           "assemble | eigen | other stages | peak RSS | CalculiX / modaldef time | "
           "max rel. eigenvalue error vs CalculiX |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for (bc, mass), r in runs.items():
        t = r["timings_s"]
        asm, eig = t.get("assemble K, M", 0.0), t.get("eigen-decomposition", 0.0)
        other = sum(t.values()) - asm - eig
        c = ccx.get(bc)
        ratio = err = "–"
        if c is not None:
            ratio = f"{c['total_s'] / r['total_s']:.1f}×"
            if mass == "onepoint":
                a, b = np.asarray(r["eigenvalues"]), np.asarray(c["eigenvalues"])
                err = f"{np.max(np.abs(a - b) / np.abs(b)):.1e}"
        out.append(f"| modaldef {bc} | {mass} | {r['n_nodes']:,} | {r['n_tets']:,} | {r['n_modes']} | "
                   f"{r['total_s']:.1f} s{_range(every[(bc, mass)])} | {asm:.1f} s | {eig:.1f} s | {other:.1f} s | "
                   f"{_gb(max(x['peak_rss_bytes'] for x in every[(bc, mass)]))} | "
                   f"{ratio} | {err} |")
    for bc, c in ccx.items():
        n = next(r for (b, _), r in runs.items() if b == bc)
        out.append(f"| CalculiX 2.20 {bc} (1 thread) | one-point (C3D4) | {n['n_nodes']:,} | {n['n_tets']:,} | "
                   f"{len(c['eigenvalues'])} | {c['total_s']:.1f} s | | | | {_gb(c['peak_rss_bytes'])} | 1.0× | |")
    out += ["", "Seconds per precompute stage (`meta['timings_s']`):", "",
            "| stage | " + " | ".join(f"{bc}, {mass}" for bc, mass in runs) + " |",
            "|---|" + "---|" * len(runs)]
    stages = [s for s in STAGE_ORDER if any(s in r["timings_s"] for r in runs.values())]
    stages += sorted({s for r in runs.values() for s in r["timings_s"]} - set(stages))
    for s in stages:
        out.append(f"| {s} | " + " | ".join(f"{r['timings_s'].get(s, 0.0):.2f}" for r in runs.values()) + " |")
    for key, label in (("factor_s", "  eigen: sparse Cholesky factor"), ("backsolve_s", "  eigen: back-solves"),
                       ("orthogonalize_s", "  eigen: M-orthogonalization")):
        if all(key in r.get("eigen", {}) for r in runs.values()):
            out.append(f"| {label} | " + " | ".join(f"{r['eigen'][key]:.2f}" for r in runs.values()) + " |")
    out.append("| **total (precompute call)** | " + " | ".join(f"**{r['total_s']:.2f}**" for r in runs.values()) + " |")

    worst_t = max(r["total_s"] for r in runs.values())
    slowest = max(x["total_s"] for v in every.values() for x in v)
    n_over = sum(x["total_s"] > GOALS["total_s"] for v in every.values() for x in v)
    n_all = sum(len(v) for v in every.values())
    worst_m = max(x["peak_rss_bytes"] for v in every.values() for x in v)
    speedups = [ccx[bc]["total_s"] / r["total_s"] for (bc, mass), r in runs.items() if bc in ccx and mass == "onepoint"]
    ok = lambda cond: "met" if cond else "**not met**"  # noqa: E731
    label = "worst case's median run" if n_rep > 1 else "worst run"
    out += ["", f"| goal | measured ({label}) | |", "|---|---|---|",
            f"| total ≤ {GOALS['total_s']:.0f} s | {worst_t:.1f} s"
            + (f" (slowest single run {slowest:.1f} s; {n_over} of {n_all} runs over)" if n_rep > 1 else "")
            + f" | {ok(worst_t <= GOALS['total_s'])} |"]
    if speedups:
        out.append(f"| ≥ {GOALS['speedup']:.0f}× faster than CalculiX | {min(speedups):.1f}× | "
                   f"{ok(min(speedups) >= GOALS['speedup'])} |")
    out.append(f"| peak RSS ≤ {GOALS['peak_gb']:.0f} GB | {_gb(worst_m)} | {ok(worst_m <= GOALS['peak_gb'] * 1e9)} |")
    return out


def paper_table(rows: list[tuple]) -> list[str]:
    out = ["| paper model | paper nodes / tets / modes | paper time (2003) | our mesh | nodes / tets / modes | "
           "precompute | peak RSS | paper / ours |", "|---|---|---|---|---|---|---|---|"]
    for (name, pn, pt, pm, ps, spec, fixed), r in rows:
        bc = "clamped edge" if fixed else "free"
        out.append(f"| {name} | {pn:,} / {pt:,} / {pm} | {ps:g} s | `{spec}` ({bc}) | "
                   f"{r['n_nodes']:,} / {r['n_tets']:,} / {r['n_modes']} | {r['total_s']:.2f} s | "
                   f"{_gb(r['peak_rss_bytes'])} | {ps / r['total_s']:,.0f}× |")
    return out


def update_readme(block: str) -> None:
    """Replace only the text between the precompute markers (create the file if it is missing)."""
    replace_section("precompute", f"## Precompute (`bench_precompute.py`)\n\n{block.rstrip()}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--quick", action="store_true", help="small meshes, nothing written (smoke test)")
    ap.add_argument("--calculix", choices=("all", "clamped", "none"), default="all",
                    help="which big-box cases CalculiX also solves (default: all)")
    ap.add_argument("--reuse-calculix", action="store_true",
                    help=f"take CalculiX's numbers from {RAW.relative_to(ROOT)} when it has them for this mesh "
                         "(CalculiX does not change when modaldef does)")
    ap.add_argument("--render-only", action="store_true",
                    help=f"rebuild the tables from {RAW.relative_to(ROOT)} without measuring anything")
    ap.add_argument("--no-write", action="store_true", help="print only; do not write results or README")
    ap.add_argument("--repeat", type=int, default=3, help="precomputes per big-box case (default 3; the median is shown)")
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(json.loads(args.worker))))
        return 0

    sys.path.insert(0, str(ROOT / "src"))
    big = "box:1,1,1:8,8,8" if args.quick else "box:1,1,1:32,32,32"
    modes = 40
    if args.repeat < 1:
        ap.error(f"--repeat must be at least 1, got {args.repeat}")
    cases = [(bc, mass) for bc in ("clamped", "free") for mass in ("onepoint", "consistent")]
    every: dict[tuple, list[dict]] = {c: [] for c in cases}
    ccx, paper_rows = {}, []
    if args.render_only:
        raw = json.loads(RAW.read_text())
        big, modes, ccx = raw["mesh"], raw["modes"], raw["calculix"]
        every = {tuple(k.split(",")): v for k, v in raw.get("modaldef_runs", {}).items()}
        every = every or {tuple(k.split(",")): [r] for k, r in raw["modaldef"].items()}
        paper_rows = [(row, raw["paper_sizes"][row[0]]) for row in PAPER]
    # In rounds over the cases, so that a slow spell of the machine does not hit one case only.
    for i in range(args.repeat if not args.render_only else 0):
        for bc, mass in cases:
            print(f"precompute {big} {bc} {mass} ({i + 1}/{args.repeat}) ...", file=sys.stderr, flush=True)
            every[(bc, mass)].append(run_precompute(big, fixed=bc == "clamped", mass=mass, modes=modes))
            print(f"  {every[(bc, mass)][-1]['total_s']:.1f} s", file=sys.stderr, flush=True)
    runs = {c: median_run(v) for c, v in every.items()}
    cached = {}
    if args.reuse_calculix and RAW.exists():
        old = json.loads(RAW.read_text())
        if old.get("mesh") == big and old.get("modes") == modes:
            cached = old.get("calculix", {})
    for bc in {"all": ("clamped", "free"), "clamped": ("clamped",), "none": ()}[args.calculix] if not args.render_only else ():
        if bc in cached:
            ccx[bc] = dict(cached[bc], reused=True)
            print(f"CalculiX {big} {bc}: reusing {ccx[bc]['total_s']:.1f} s from {RAW.name}", file=sys.stderr)
            continue
        print(f"CalculiX {big} {bc} ...", file=sys.stderr, flush=True)
        ccx[bc] = run_calculix(big, fixed=bc == "clamped", modes=modes)
        print(f"  {ccx[bc]['total_s']:.1f} s", file=sys.stderr, flush=True)
    for row in PAPER if not args.render_only else ():
        name, _, _, pm, _, spec, fixed = row
        print(f"precompute {name}-sized {spec} ...", file=sys.stderr, flush=True)
        paper_rows.append((row, run_precompute(spec, fixed=fixed, mass="consistent", modes=pm)))

    import scipy

    first = next(iter(runs.values()))
    lines = [f"Regenerate with `{COMMAND}` (CalculiX takes minutes; `--quick` is a smoke run).", "",
             f"Box `{big}` (E = 1 MPa, ν = 0.3, ρ = 1000 kg/m³), {modes} modes, culling off; clamped = the x = 0 "
             "face fixed. Each precompute ran in a fresh process (peak RSS is that process's, interpreter "
             f"included; the largest of the runs), {max(len(v) for v in every.values())} times per case in rounds; "
             "each row is the run with the median total, with the range of the totals; CalculiX 2.20 ran `*FREQUENCY` on the same mesh with 1 thread. The one-point mass rows "
             "solve CalculiX's eigenproblem; their last column is the largest relative difference of the "
             f"{modes} eigenvalues.", "", *big_tables(runs, ccx, every), "",
             "Meshes of the sizes in the paper's Table 1 (consistent mass; the paper's seconds are from 2003 "
             "hardware and its own solver). The paper lists the Bunny with more nodes (37,114) than tets "
             "(15,507), which no tet mesh has; the row matches its tet count.", "",
             *paper_table(paper_rows), "",
             *(["CalculiX figures reused from an earlier run of this script on the same mesh "
                "(`--reuse-calculix`).", ""] if any(c.get("reused") for c in ccx.values()) else []),
             f"Eigensolver: {_eigen_version(first)} "
             f"({_git_version({r['eigen_sha'] for r in [*(x for v in every.values() for x in v), *(r for _, r in paper_rows)]})}). numpy {np.__version__}, scipy "
             f"{scipy.__version__}, Python {platform.python_version()}, {os.cpu_count()} CPUs; "
             f"{time.strftime('%Y-%m-%d')}."]
    block = "\n".join(lines) + "\n"
    print(block)
    if not (args.quick or args.no_write):
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        RESULTS.write_text("# Precompute benchmark\n\n" + block)
        if not args.render_only:
            RAW.write_text(json.dumps({"mesh": big, "modes": modes, "calculix": ccx,
                                       "modaldef": {f"{bc},{mass}": r for (bc, mass), r in runs.items()},
                                       "modaldef_runs": {f"{bc},{mass}": v for (bc, mass), v in every.items()},
                                       "paper_sizes": {row[0]: r for row, r in paper_rows}}, indent=1) + "\n")
        update_readme(block)
    return 0


if __name__ == "__main__":
    sys.exit(main())
