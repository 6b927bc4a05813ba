"""`modaldef batch MANIFEST.toml -o OUTDIR`: precompute an asset library on Dask (modaldef.batch)."""
from __future__ import annotations

import argparse
import sys


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("batch", help="precompute many meshes (a TOML manifest) on a Dask cluster",
                       description="Precompute every [[job]] of a TOML manifest ([defaults] and per-job precompute "
                                   "options) on Dask: a local cluster (--workers) or a running one (--scheduler). "
                                   "Jobs are isolated (a bad mesh is reported, the others finish) and resumable "
                                   "(a rerun skips jobs whose output was made from the same input and options). "
                                   "Writes OUTDIR/report.json; exit status 1 when a job failed.")
    p.add_argument("manifest", help="the manifest (.toml)")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="folder for the models and report.json")
    p.add_argument("--workers", type=int, default=1, metavar="N",
                   help="worker processes of the local cluster (default %(default)s)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="use this running Dask scheduler (tcp://host:port) instead of a local cluster")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    return p


def run(args) -> int:
    from ..batch import REPORT, run_batch

    report = run_batch(args.manifest, args.output, workers=args.workers, scheduler=args.scheduler,
                       progress=not args.quiet)
    counts = {s: sum(j["status"] == s for j in report["jobs"]) for s in ("ok", "skipped", "error")}
    for j in report["jobs"]:
        if j["status"] == "error":
            print(f"modaldef batch: {j['input']}: {j['error']}", file=sys.stderr)
    print(f"{counts['ok']} ok, {counts['skipped']} skipped, {counts['error']} failed; "
          f"report: {args.output}/{REPORT}")
    return 1 if counts["error"] else 0
