"""`modaldef batch` throughput: the same manifest on a local Dask cluster of 1 and of 2 workers,
and the same jobs one after another in this process (precompute, no Dask), in one run.

    python benchmarks/bench_batch.py            # 8 jobs, writes the table to benchmarks/README.md
    python benchmarks/bench_batch.py --quick    # 2 small jobs, nothing written
"""
from __future__ import annotations

import argparse
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

from readme_section import replace_section

COMMAND = "python benchmarks/bench_batch.py"
# A mixed library: tetrahedralized-box shapes and embedded blobs, a few seconds of work each.
JOBS = ["box:0.4,0.2,0.2:16,8,8", "beam:1,0.1,0.1:48", "sphere:0.2:14", "blob:0.6:5",
        "box:0.3,0.3,0.3:12,12,12", "sheet:1,1,0.05:30,30", "sphere:0.3:16", "blob:0.5:5"]


def manifest(jobs, path: Path) -> None:
    lines = ["[defaults]", "modes = 30", "young = 1e6", ""]
    for i, spec in enumerate(jobs):
        lines += ["[[job]]", f"input = \"{spec}\"", f"output = \"job{i}.npz\""]
        if spec.startswith("blob"):
            lines.append("embed = true")
        lines.append("")
    path.write_text("\n".join(lines))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    import modaldef
    from modaldef.batch import read_manifest, run_batch

    jobs = JOBS[:2] if args.quick else JOBS
    tmp = Path(tempfile.mkdtemp(prefix="modaldef-bench-batch-"))
    try:
        m = tmp / "lib.toml"
        manifest(jobs, m)
        rows = []
        t0 = time.perf_counter()
        for j in read_manifest(m):                     # the baseline: one after another, no Dask
            modaldef.precompute(j["input"], **{k: v for k, v in j["options"].items()})
        serial = time.perf_counter() - t0
        rows.append(("in this process, one after another (no Dask)", serial, None))
        for workers in (1, 2):
            out = tmp / f"out{workers}"
            t0 = time.perf_counter()
            rep = run_batch(m, out, workers=workers, progress=False, log=open(os.devnull, "w"))
            wall = time.perf_counter() - t0
            assert all(j["status"] == "ok" for j in rep["jobs"]), rep
            rows.append((f"modaldef batch --workers {workers}", wall, sum(j["seconds"] for j in rep["jobs"])))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    n = len(jobs)
    text = [f"{n} jobs ({', '.join(jobs)}; 30 modes each); {platform.machine()}, {os.cpu_count()} cores, "
            f"Python {platform.python_version()}; wall time includes starting and stopping the local cluster.", "",
            "| run | wall time | jobs/min | work in the jobs (sum) |", "|---|---:|---:|---:|"]
    for name, wall, work in rows:
        text.append(f"| {name} | {wall:.1f} s | {60 * n / wall:.1f} | {'' if work is None else f'{work:.1f} s'} |")
    text += ["", "A precompute already keeps both cores busy (BLAS and CHOLMOD threads), so on this 2-core machine "
                 "a second worker overlaps mostly the single-threaded parts (reading, assembly, the Python "
                 "stages) and the cluster's start-up; with jobs this small the start-up of the local cluster "
                 "(a few seconds) is much of the wall time.  Workers pay off on more cores or machines "
                 "(`--scheduler`)."]
    body = "## Batch (asset libraries on Dask)\n\nRegenerate with `" + COMMAND + "`.\n\n" + "\n".join(text)
    print(body)
    if not args.quick:
        replace_section("batch", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
