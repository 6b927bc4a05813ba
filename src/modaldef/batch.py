"""Asset libraries: many meshes precomputed on a Dask cluster (``modaldef batch MANIFEST -o DIR``).

The manifest is TOML::

    [defaults]                 # any precompute option, as the Python API's keywords
    modes = 20
    young = 1e6
    [[job]]
    input = "meshes/a.obj"     # relative to the manifest (or a built-in shape spec)
    output = "a.npz"           # relative to the output folder; default: the input's stem + .npz
    fix_box = [[-1, -1, -1, 1, 1, 0.01]]   # per-job options override the defaults

Each job runs :func:`modaldef.precompute` on a Dask worker (a local cluster of ``workers``
processes by default, or the running cluster at ``scheduler``), isolated: a bad mesh is reported
and the others finish.  A job's output gets a sidecar ``<output>.job.json`` with the hash of its
input file and options; a rerun skips a job whose output exists with the same hash.
``report.json`` in the output folder lists every job: input, output, status ("ok" | "error" |
"skipped"), error, seconds.
"""
from __future__ import annotations

import hashlib
import inspect
import json
import os
import sys
import time
from pathlib import Path

from .errors import ModaldefError, OptionError
from .fileio import read_text

REPORT = "report.json"
_NOT_OPTIONS = {"source", "output", "progress"}


def precompute_options() -> set[str]:
    """The keyword options of modaldef.precompute (what [defaults] and a [[job]] may set)."""
    from .pipeline import precompute

    return {n for n in inspect.signature(precompute).parameters if n not in _NOT_OPTIONS}


def read_manifest(path) -> list[dict]:
    """The jobs of a manifest: [{"input", "output" (relative to the output folder), "options"}],
    with [defaults] merged in; errors name the file, the job and the key."""
    import tomllib

    path = Path(path)
    text = read_text(path, f"batch manifest '{path}'", "save it as UTF-8")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise OptionError(f"batch manifest '{path}' is not valid TOML: {exc}") from None
    known = precompute_options()
    unknown = sorted(set(data) - {"defaults", "job"})
    if unknown:
        raise OptionError(f"{path}: unknown top-level keys {unknown}: a manifest has [defaults] and [[job]] tables")
    defaults = data.get("defaults", {})
    if not isinstance(defaults, dict):
        raise OptionError(f"{path}: [defaults] must be a table of precompute options")
    bad = sorted(set(defaults) - known)
    if bad:
        raise OptionError(f"{path}: [defaults] has unknown options {bad}; precompute takes {sorted(known)}")
    jobs = data.get("job", [])
    if not isinstance(jobs, list) or not jobs or not all(isinstance(j, dict) for j in jobs):
        raise OptionError(f"{path}: no [[job]] tables: add one per mesh, with input = \"...\"")
    out, seen = [], {}
    for i, j in enumerate(jobs):
        where = f"{path}: job {i + 1}"
        if not isinstance(j.get("input"), str) or not j["input"]:
            raise OptionError(f"{where} has no input = \"mesh file or shape spec\"")
        bad = sorted(set(j) - known - {"input", "output"})
        if bad:
            raise OptionError(f"{where} has unknown options {bad}; precompute takes {sorted(known)}")
        src = j["input"]
        if ":" not in src or os.path.exists(path.parent / src):           # a file, not a shape spec
            src = str((path.parent / src) if not os.path.isabs(src) else Path(src))
        name = j.get("output") or (Path(j["input"]).stem if ":" not in j["input"] else f"job{i + 1}") + ".npz"
        if not isinstance(name, str) or os.path.isabs(name) or ".." in Path(name).parts:
            raise OptionError(f"{where}: output must be a path inside the output folder, got {name!r}")
        if name in seen:
            raise OptionError(f"{where}: output '{name}' is also job {seen[name]}'s: give each job its own")
        seen[name] = i + 1
        opts = {**defaults, **{k: v for k, v in j.items() if k not in ("input", "output")}}
        out.append({"input": src, "output": name, "options": opts})
    return out


def job_hash(job: dict) -> str:
    """sha256 of what determines a job's output: its input (the file's bytes, or the shape spec),
    its options and the modaldef version."""
    from . import __version__

    h = hashlib.sha256()
    h.update(json.dumps({"v": __version__, "options": job["options"]}, sort_keys=True, default=str).encode())
    src = Path(job["input"])
    if src.is_file():
        with open(src, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    else:
        h.update(job["input"].encode())
    return h.hexdigest()


def _sidecar(output: Path) -> Path:
    return output.with_name(output.name + ".job.json")


def run_job(job: dict, out_dir: str) -> dict:
    """Precompute one job (on a worker): its report entry.  Every failure is caught and reported."""
    from .pipeline import precompute

    t0 = time.perf_counter()
    output = Path(out_dir) / job["output"]
    entry = {"input": job["input"], "output": str(output), "status": "ok", "error": None, "seconds": 0.0}
    try:
        opts = dict(job["options"])
        if "fix_box" in opts:
            opts["fix_box"] = [tuple(b) for b in opts["fix_box"]]
        if "damping" in opts:
            opts["damping"] = tuple(opts["damping"])
        output.parent.mkdir(parents=True, exist_ok=True)
        precompute(job["input"], output=output, **opts)
        _sidecar(output).write_text(json.dumps({"hash": job["hash"], "input": job["input"]}))
    except ModaldefError as exc:
        entry.update(status="error", error=str(exc))
    except TypeError as exc:                                   # a wrong option type in the manifest
        entry.update(status="error", error=f"bad options: {exc}")
    except Exception as exc:  # noqa: BLE001 - one job's failure must not stop the others
        entry.update(status="error", error=f"{type(exc).__name__}: {exc}")
    entry["seconds"] = time.perf_counter() - t0
    return entry


def up_to_date(job: dict, out_dir: Path) -> bool:
    """The job's output exists and was made from the same input and options."""
    output = out_dir / job["output"]
    try:
        return output.is_file() and json.loads(_sidecar(output).read_text()).get("hash") == job["hash"]
    except (OSError, ValueError):
        return False


def run_batch(manifest, out_dir, workers: int | None = None, scheduler: str | None = None,
              progress: bool = True, log=sys.stderr) -> dict:
    """Run a manifest's jobs on Dask; write and return the report ({"jobs": [...]})."""
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise ModaldefError("`modaldef batch` needs Dask: pip install \"modaldef[batch]\"") from None
    jobs = read_manifest(manifest)
    if workers is not None and (int(workers) != workers or workers < 1):
        raise OptionError(f"--workers must be an integer >= 1, got {workers!r}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for j in jobs:
        j["hash"] = job_hash(j)
    entries: dict[int, dict] = {}
    todo = []
    for i, j in enumerate(jobs):
        if up_to_date(j, out_dir):
            entries[i] = {"input": j["input"], "output": str(out_dir / j["output"]), "status": "skipped",
                          "error": None, "seconds": 0.0}
        else:
            todo.append(i)
    if todo:
        cluster = None
        try:
            if scheduler:
                client = Client(scheduler, timeout="20s")
            else:
                cluster = LocalCluster(n_workers=int(workers or 1), threads_per_worker=1, processes=True,
                                       dashboard_address="127.0.0.1:0", host="127.0.0.1")
                client = Client(cluster)
        except Exception as exc:  # noqa: BLE001 - the cluster itself: say what and where
            raise ModaldefError(f"cannot reach a Dask cluster ({scheduler or 'local'}): {exc}") from None
        try:
            print(f"modaldef batch: {len(todo)} of {len(jobs)} jobs on Dask "
                  f"(dashboard: {client.dashboard_link})", file=log, flush=True)
            futures = {client.submit(run_job, jobs[i], str(out_dir), pure=False, key=f"modaldef-job-{i}-{jobs[i]['hash'][:8]}"): i
                       for i in todo}
            bar = None
            if progress:
                from tqdm import tqdm

                bar = tqdm(total=len(futures), unit="job", file=log)
            for fut in as_completed(futures):
                i = futures[fut]
                try:
                    entries[i] = fut.result()
                except Exception as exc:  # noqa: BLE001 - a worker that died (a crash in a native library)
                    entries[i] = {"input": jobs[i]["input"], "output": str(out_dir / jobs[i]["output"]),
                                  "status": "error", "error": f"the worker failed: {type(exc).__name__}: {exc}",
                                  "seconds": 0.0}
                if bar is not None:
                    bar.update(1)
            if bar is not None:
                bar.close()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    report = {"jobs": [entries[i] for i in range(len(jobs))]}
    from .fileio import atomic_write_bytes

    atomic_write_bytes(out_dir / REPORT, json.dumps(report, indent=1).encode())
    return report
