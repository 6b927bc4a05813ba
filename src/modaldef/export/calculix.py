"""CalculiX (ccx) input decks, eigenvalues and static solves: an independent reference for modaldef.

The frequency deck is a linear-tet (C3D4) eigenvalue analysis of the same mesh, materials and
fixed nodes::

    deck = write_inp("job.inp", nodes, tets, young, poisson, density, fixed_nodes, n_modes=20)
    run = run_ccx(deck)                        # ccx -i job, 1 thread (its fastest on small machines)
    lam = read_eigenvalues(run.dat_path, n_rigid=0)

or in one call, ``calculix_eigenvalues(model, n_modes=20)``.  The static deck applies nodal
forces to the same model, geometrically nonlinear (``*STEP, NLGEOM``: total Lagrangian, the
*ELASTIC law between Green strain and 2nd Piola-Kirchhoff stress, i.e. St. Venant-Kirchhoff,
dead loads) or linear; ``calculix_static(model, loads)`` returns the displacement at load
factor 1 (see :func:`write_static_inp` for the digits it carries).

Conventions.  C3D4 numbers its corners like modaldef does: det[x1-x0, x2-x0, x3-x0] > 0 (ccx
stops with "nonpositive jacobian" otherwise), so positively oriented tets are written as they
are; negatively oriented ones get corners 1 and 2 swapped.  C3D4 integrates mass at one point
(rho V / 16 for every node pair): compare with ``precompute(..., mass='onepoint')`` to agree to
round-off.  Ids in the deck are 1-based (node i -> i + 1, tet t -> element t + 1).  ccx reads
at most 20 characters of a number (and silently drops the rest), so every float is written in
at most 20: its shortest round-trip form where that fits, else rounded to the digits that do.
A free body's 6 rigid modes come out of ccx too (eigenvalues ~0): the deck asks for ``n_modes + n_rigid`` and
:func:`read_eigenvalues` drops the lowest ``n_rigid``.  The .dat table prints 7 significant digits
(up to 5e-7 relative rounding), so decks ask for ``*FREQUENCY, STORAGE=YES`` and the eigenvalues
are read in full precision from the binary ``JOB.eig`` file, checked against the printed table.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ModaldefError, OptionError, _ids

EIGEN_HEADER = "E I G E N V A L U E   O U T P U T"
DISP_HEADER = "displacements (vx,vy,vz) for set NALL and time"
# What run_ccx can insist on finding in the .dat file: the heading of its table.
RESULT_HEADERS = {"eigenvalues": EIGEN_HEADER, "displacements": DISP_HEADER}
INSTALL_HINT = "install CalculiX (Debian/Ubuntu: `apt-get install calculix-ccx`)"


class CalculixError(ModaldefError):
    """ccx is missing, failed (e.g. a static step that did not converge), timed out, or wrote no
    results; the message carries its output tail."""


@dataclass(frozen=True)
class CcxRun:
    """One finished ccx job: dat_path (the .dat with the result table), log_path (its stdout and
    stderr), wall_s [s], peak_rss_bytes (ccx's peak resident memory; None where unmeasurable)."""

    dat_path: Path
    log_path: Path
    wall_s: float
    peak_rss_bytes: int | None


def _per_tet(name: str, value, n_tets: int) -> np.ndarray:
    """A scalar or (n_tets,) material column as (n_tets,) float64, checked."""
    a = np.asarray(value, dtype=np.float64)
    if a.ndim == 0:
        a = np.full(n_tets, float(a))
    if a.shape != (n_tets,):
        raise OptionError(f"{name} must be a scalar or have shape ({n_tets},) (one per tet), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise OptionError(f"{name} is not finite on tets {np.where(~np.isfinite(a))[0][:5].tolist()}")
    return a


def _check_mesh(nodes, tets) -> tuple[np.ndarray, np.ndarray]:
    nodes = np.asarray(nodes, dtype=np.float64)
    tets = np.asarray(tets)
    if nodes.ndim != 2 or nodes.shape[1] != 3:
        raise OptionError(f"nodes must have shape (n_nodes, 3), got {nodes.shape}")
    if tets.ndim != 2 or tets.shape[1] != 4 or not np.issubdtype(tets.dtype, np.integer):
        raise OptionError(f"tets must be an integer array of shape (n_tets, 4), got {tets.dtype} {tets.shape}")
    if len(tets) == 0:
        raise OptionError("tets is empty: CalculiX needs at least one element")
    if tets.min() < 0 or tets.max() >= len(nodes):
        raise OptionError(f"tets refer to node ids outside [0, {len(nodes) - 1}] "
                          f"(min {int(tets.min())}, max {int(tets.max())})")
    return nodes, tets.astype(np.int64)


def _c3d4_connectivity(nodes: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """(n_tets, 4) 1-based C3D4 corner ids; negatively oriented tets get corners 1, 2 swapped."""
    X = nodes[tets]
    e1, e2, e3 = X[:, 1] - X[:, 0], X[:, 2] - X[:, 0], X[:, 3] - X[:, 0]
    det = np.einsum("ti,ti->t", e1, np.cross(e2, e3))
    if np.any(det == 0):
        bad = np.where(det == 0)[0]
        raise OptionError(f"tets {bad[:5].tolist()} have zero volume; CalculiX cannot integrate them")
    conn = tets.copy()
    neg = det < 0
    conn[neg, 1], conn[neg, 2] = tets[neg, 2], tets[neg, 1]
    return conn + 1


# ccx reads at most 20 characters of a number and silently drops the rest: "1.104854345603980E-05"
# (21) is read as 1.104854345603980E-0, i.e. 1e5 times too large (seen in ccx 2.20).
CCX_FIELD = 20


def _ccx_num(x: float) -> str:
    """x as a number ccx reads exactly: the shortest round-trip repr when it fits 20 characters, else
    the most digits that do (at least 13 significant: <= 5e-13 relative rounding)."""
    x = float(x)
    if not np.isfinite(x):
        raise OptionError(f"cannot write {x!r} into a CalculiX deck")
    r = repr(x)
    if len(r) <= CCX_FIELD:
        return r
    for digits in range(16, 0, -1):
        mant, exp = f"{x:.{digits}e}".split("e")
        r = f"{mant}e{int(exp)}"
        if len(r) <= CCX_FIELD:
            return r
    raise AssertionError(x)  # pragma: no cover - 1 digit always fits


def _write_node_rows(fh, nodes: np.ndarray) -> None:
    """*NODE data lines "id, x, y, z" (1-based ids), each coordinate in ccx's 20-character field."""
    for start in range(0, len(nodes), 20000):
        chunk = nodes[start:start + 20000].tolist()
        fh.write("".join(f"{start + i + 1}, {_ccx_num(x)}, {_ccx_num(y)}, {_ccx_num(z)}\n"
                         for i, (x, y, z) in enumerate(chunk)))


def _write_rows(fh, fmt: str, rows: np.ndarray) -> None:
    """Write rows with a printf format, in chunks (keeps memory flat on big meshes)."""
    for start in range(0, len(rows), 20000):
        chunk = rows[start:start + 20000]
        fh.write("".join(fmt % tuple(r) for r in chunk.tolist()))


def _check_model(nodes, tets, young, poisson, density, fixed_nodes):
    """Checked (nodes, tets, E, nu, rho, fixed) for a deck: per-tet material columns (rho None when
    density is None), fixed the sorted unique 0-based ids."""
    nodes, tets = _check_mesh(nodes, tets)
    n_tets = len(tets)
    E = _per_tet("young", young, n_tets)
    nu = _per_tet("poisson", poisson, n_tets)
    rho = None if density is None else _per_tet("density", density, n_tets)
    if (E <= 0).any() or (nu < 0).any() or (nu >= 0.5).any() or (rho is not None and (rho <= 0).any()):
        raise OptionError("materials out of range: need young > 0, 0 <= poisson < 0.5, density > 0 on every tet")
    fixed = np.unique(np.asarray(fixed_nodes, dtype=np.int64).ravel())
    if fixed.size and (fixed[0] < 0 or fixed[-1] >= len(nodes)):
        raise OptionError(f"fixed_nodes must be node ids in [0, {len(nodes) - 1}], "
                          f"got min {int(fixed[0])}, max {int(fixed[-1])}")
    return nodes, tets, E, nu, rho, fixed


def _materials(E: np.ndarray, nu: np.ndarray, rho: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Distinct material rows (k, 2 or 3) and each tet's row (n_tets,)."""
    cols = [E, nu] if rho is None else [E, nu, rho]
    mats, tet_mat = np.unique(np.stack(cols, axis=1), axis=0, return_inverse=True)
    return mats, tet_mat.ravel()


def _write_model(fh, nodes: np.ndarray, tets: np.ndarray, E: np.ndarray, nu: np.ndarray,
                 rho: np.ndarray | None, fixed: np.ndarray) -> None:
    """The model part of a deck: *NODE (set NALL), C3D4 *ELEMENTs, *MATERIAL and *SOLID SECTION per
    distinct material (no *DENSITY when rho is None), *BOUNDARY fixing all 3 DOFs of `fixed`."""
    conn = _c3d4_connectivity(nodes, tets)
    # One element set per distinct material; elements keep their tet number (t + 1).
    mats, tet_mat = _materials(E, nu, rho)
    fh.write("*NODE, NSET=NALL\n")
    _write_node_rows(fh, nodes)
    for k in range(len(mats)):
        sel = np.where(tet_mat == k)[0]
        fh.write(f"*ELEMENT, TYPE=C3D4, ELSET=EMAT{k + 1}\n")
        _write_rows(fh, "%d, %d, %d, %d, %d\n", np.column_stack([sel + 1, conn[sel]]))
    for k, row in enumerate(mats.tolist()):
        fh.write(f"*MATERIAL, NAME=MAT{k + 1}\n*ELASTIC\n{_ccx_num(row[0])}, {_ccx_num(row[1])}\n")
        if rho is not None:
            fh.write(f"*DENSITY\n{_ccx_num(row[2])}\n")
        fh.write(f"*SOLID SECTION, ELSET=EMAT{k + 1}, MATERIAL=MAT{k + 1}\n")
    if fixed.size:
        fh.write("*BOUNDARY\n")
        _write_rows(fh, "%d, 1, 3\n", (fixed + 1)[:, None])


def write_inp(path: str | os.PathLike, nodes: np.ndarray, tets: np.ndarray, young, poisson, density,
              fixed_nodes=(), n_modes: int = 20, *, n_rigid: int | None = None, storage: bool = True) -> Path:
    """Write a CalculiX C3D4 frequency deck for K w = lambda M w; returns the path.

    nodes (n_nodes, 3) float64; tets (n_tets, 4) int, 0-based; young [Pa], poisson [-],
    density [kg/m^3]: scalars or (n_tets,) (tets with equal (E, nu, rho) share one element set,
    *MATERIAL and *SOLID SECTION); fixed_nodes (n_fixed,) 0-based ids, all 3 DOFs fixed.
    n_modes: elastic modes wanted; the deck asks for n_modes + n_rigid, where n_rigid (default:
    6 for a body with no fixed node, else 0) is the number of rigid modes ccx will also return.
    storage: ``*FREQUENCY, STORAGE=YES`` (ccx also writes JOB.eig: full-precision eigenvalues,
    K, M and the modes in binary).
    """
    if density is None:
        raise OptionError("write_inp needs density= (a frequency analysis needs the mass)")
    nodes, tets, E, nu, rho, fixed = _check_model(nodes, tets, young, poisson, density, fixed_nodes)
    if n_rigid is None:
        n_rigid = 0 if fixed.size else 6
    if not isinstance(n_modes, (int, np.integer)) or n_modes < 1:
        raise OptionError(f"n_modes must be a positive integer, got {n_modes!r}")
    n_ask = int(n_modes) + int(n_rigid)
    n_free_dofs = 3 * (len(nodes) - fixed.size)
    if n_ask > n_free_dofs:
        raise OptionError(f"asked CalculiX for {n_ask} modes but the mesh has only {n_free_dofs} free DOFs")

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as fh:
        fh.write("** modaldef: linear-tet frequency analysis\n")
        fh.write(f"** {len(nodes)} nodes, {len(tets)} C3D4, {len(_materials(E, nu, rho)[0])} material(s), "
                 f"{fixed.size} fixed nodes; {n_modes} elastic + {n_rigid} rigid modes\n")
        _write_model(fh, nodes, tets, E, nu, rho, fixed)
        fh.write(f"*STEP\n*FREQUENCY{', STORAGE=YES' if storage else ''}\n{n_ask}\n*END STEP\n")
    return path


def _check_loads(loads, n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """(node ids (k,) int64 sorted unique, forces (k, 3) float64) from (n_loaded, 4) load rows
    (node id 0-based, fx, fy, fz); rows on the same node are summed."""
    try:
        a = np.asarray(loads, dtype=np.float64)
    except (TypeError, ValueError):
        raise OptionError("loads must be numbers: rows (node id 0-based, fx, fy, fz)") from None
    if a.ndim != 2 or a.shape[1] != 4:
        raise OptionError(f"loads must have shape (n_loaded, 4): rows (node id 0-based, fx, fy, fz), got {a.shape}")
    if len(a) == 0:
        raise OptionError("loads is empty: give at least one row (node id 0-based, fx, fy, fz)")
    bad = ~np.all(np.isfinite(a), axis=1)
    if bad.any():
        raise OptionError(f"loads are not finite in rows {_ids(np.where(bad)[0])}")
    ids = a[:, 0]
    if np.any(ids != np.round(ids)):
        raise OptionError(f"load node ids must be integers, got {ids[ids != np.round(ids)][:5].tolist()} "
                          f"(rows {_ids(np.where(ids != np.round(ids))[0])})")
    out = (ids < 0) | (ids >= n_nodes)
    if out.any():
        raise OptionError(f"load node ids {_ids(ids[out].astype(np.int64))} are out of range "
                          f"(mesh has {n_nodes} nodes, ids are 0-based)")
    uniq, inv = np.unique(ids.astype(np.int64), return_inverse=True)
    force = np.zeros((len(uniq), 3))
    np.add.at(force, inv.ravel(), a[:, 1:])
    if not np.any(force):
        raise OptionError("loads are all zero: a static analysis needs a nonzero force")
    return uniq, force


def write_static_inp(path: str | os.PathLike, nodes: np.ndarray, tets: np.ndarray, young, poisson, density,
                     fixed_nodes, loads, *, nlgeom: bool = True, increment: float = 0.05,
                     min_increment: float = 1e-5, max_increments: int = 1000) -> Path:
    """Write a CalculiX C3D4 static deck: nodal forces on a fixed model; returns the path.

    nodes, tets, young, poisson, fixed_nodes: as :func:`write_inp` (at least one fixed node);
    density: as there, or None (a static step does not need it: no *DENSITY card).  loads:
    (n_loaded, 4) rows (node id 0-based, fx, fy, fz) [N]; rows on one node are summed, and each
    nonzero component becomes one *CLOAD line (dead loads: their direction stays fixed).

    nlgeom: ``*STEP, NLGEOM`` (geometrically nonlinear, St. Venant-Kirchhoff) or a linear step.
    The step runs load factor (step time) 0 -> 1 with ``*STATIC`` ``increment, 1.0, min_increment,
    increment`` (first and largest increment, smallest one before ccx gives up) and at most
    `max_increments` increments (``INC=``); a linear step is solved in one increment.  ccx's own
    Newton tolerances apply (no *CONTROLS card); a step that cannot finish stops ccx with
    "*ERROR: increment size smaller than minimum" (or "too many cutbacks"), which
    :func:`run_ccx` raises as CalculixError.

    Output: ``*NODE PRINT, NSET=NALL`` U, only at the end of the step, in JOB.dat.  The .dat table
    prints 7 significant digits (%13.6E: up to 5e-7 relative rounding of each component), the .frd
    (``*NODE FILE``) only 6 (%12.5E), so the .dat is the one read.
    """
    nodes, tets, E, nu, rho, fixed = _check_model(nodes, tets, young, poisson, density, fixed_nodes)
    if fixed.size == 0:
        raise OptionError("a static analysis needs fixed nodes (a free body has rigid motions): give fixed_nodes")
    ids, force = _check_loads(loads, len(nodes))
    try:
        increment, min_increment = float(increment), float(min_increment)
    except (TypeError, ValueError):
        raise OptionError(f"increment and min_increment must be numbers, "
                          f"got {increment!r}, {min_increment!r}") from None
    if not (0 < increment <= 1):
        raise OptionError(f"increment must be in (0, 1] (a fraction of the load), got {increment!r}")
    if not (0 < min_increment <= increment):
        raise OptionError(f"min_increment must be in (0, increment={increment!r}], got {min_increment!r}")
    if not isinstance(max_increments, (int, np.integer)) or isinstance(max_increments, bool) or max_increments < 1:
        raise OptionError(f"max_increments must be a positive integer, got {max_increments!r}")
    if max_increments * increment < 1 - 1e-12:
        raise OptionError(f"max_increments={max_increments} increments of at most {increment!r} cannot reach "
                          "the full load: raise max_increments or increment")

    node, dof = np.nonzero(force)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as fh:
        fh.write(f"** modaldef: linear-tet static analysis, {'NLGEOM' if nlgeom else 'linear'}\n")
        fh.write(f"** {len(nodes)} nodes, {len(tets)} C3D4, {len(_materials(E, nu, rho)[0])} material(s), "
                 f"{fixed.size} fixed nodes, {len(ids)} loaded nodes\n")
        _write_model(fh, nodes, tets, E, nu, rho, fixed)
        fh.write(f"*STEP{', NLGEOM' if nlgeom else ''}, INC={int(max_increments)}\n*STATIC\n"
                 f"{_ccx_num(increment)}, 1.0, {_ccx_num(min_increment)}, {_ccx_num(increment)}\n*CLOAD\n")
        for i, d, f in zip((ids[node] + 1).tolist(), (dof + 1).tolist(), force[node, dof].tolist()):
            fh.write(f"{i}, {d}, {_ccx_num(f)}\n")
        # Printed only at the last increment: the end of the step is always written.
        fh.write(f"*NODE PRINT, NSET=NALL, FREQUENCY={int(max_increments) + 1}\nU\n*END STEP\n")
    return path


def _ccx_executable(executable: str) -> str:
    exe = shutil.which(executable)
    if exe is None:
        raise CalculixError(f"CalculiX executable '{executable}' not found on PATH; {INSTALL_HINT}")
    return exe


def _tail(path: Path, n_lines: int = 25) -> str:
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError:
        return "(no output)"
    return "\n".join(lines[-n_lines:])


def _wait(proc: subprocess.Popen, timeout: float | None) -> tuple[int, int | None]:
    """Wait for proc; returns (exit code, peak RSS in bytes) via wait4 where the OS has it."""
    if not hasattr(os, "wait4"):  # pragma: no cover - non-POSIX
        return proc.wait(timeout=timeout), None
    deadline = None if timeout is None else time.monotonic() + timeout
    pause = 0.001
    while True:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            proc.returncode = os.waitstatus_to_exitcode(status)
            return proc.returncode, int(usage.ru_maxrss) * 1024  # Linux reports KiB
        if deadline is not None and time.monotonic() > deadline:
            proc.kill()
            proc.wait()
            raise subprocess.TimeoutExpired(proc.args, timeout)
        time.sleep(pause)
        pause = min(2 * pause, 0.05)


def run_ccx(inp_path: str | os.PathLike, threads: int = 1, timeout: float | None = 3600.0,
            executable: str = "ccx", *, expect: str | None = "eigenvalues") -> CcxRun:
    """Run ``ccx -i JOB`` in the deck's folder with `threads` threads; returns a :class:`CcxRun`.

    expect: the result table JOB.dat must hold: 'eigenvalues' (a frequency deck), 'displacements'
    (``*NODE PRINT`` U, a static deck), or None (no check).  Raises CalculixError (with the tail of
    ccx's output) when ccx is missing, exits non-zero, prints ``*ERROR`` (e.g. a static step that
    does not converge: "increment size smaller than minimum", "too many cutbacks"), runs past
    `timeout` seconds, or writes no such table.
    """
    inp_path = Path(inp_path)
    if expect is not None and expect not in RESULT_HEADERS:
        raise OptionError(f"expect must be one of {', '.join(map(repr, RESULT_HEADERS))} or None, got {expect!r}")
    if inp_path.suffix != ".inp" or not inp_path.is_file():
        raise OptionError(f"'{inp_path}' is not an existing .inp deck")
    exe = _ccx_executable(executable)
    job, folder = inp_path.stem, inp_path.resolve().parent
    dat_path, log_path = folder / f"{job}.dat", folder / f"{job}.log"
    for old in (dat_path, folder / f"{job}.eig"):
        if old.exists():
            old.unlink()  # never read a previous run's results
    # 1 thread is ccx's fastest on small machines; set every pool it (and its BLAS) reads.
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "CCX_NPROC_STIFFNESS", "CCX_NPROC_EQUATION_SOLVER", "CCX_NPROC_RESULTS",
                "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = str(int(threads))
    t0 = time.perf_counter()
    with open(log_path, "wb") as log:
        proc = subprocess.Popen([exe, "-i", job], cwd=folder, env=env, stdin=subprocess.DEVNULL,
                                stdout=log, stderr=subprocess.STDOUT)
        try:
            code, peak = _wait(proc, timeout)
        except subprocess.TimeoutExpired:
            raise CalculixError(f"ccx ran past {timeout} s on '{inp_path}' and was stopped; last output:\n"
                                f"{_tail(log_path)}") from None
    wall = time.perf_counter() - t0
    text = log_path.read_text(errors="replace")
    if code != 0 or "*ERROR" in text:
        raise CalculixError(f"ccx failed on '{inp_path}' (exit code {code}); last output:\n{_tail(log_path)}")
    if expect is not None and (not dat_path.is_file()
                               or RESULT_HEADERS[expect] not in dat_path.read_text(errors="replace")):
        what = "eigenvalue" if expect == "eigenvalues" else "displacement"
        raise CalculixError(f"ccx wrote no {what} table to '{dat_path}'; last output:\n{_tail(log_path)}")
    return CcxRun(dat_path=dat_path, log_path=log_path, wall_s=wall, peak_rss_bytes=peak)


def _read_dat_table(dat_path: Path) -> np.ndarray:
    """The eigenvalue column of the first eigenvalue table of a ccx .dat file, in mode order."""
    try:
        lines = dat_path.read_text(errors="replace").splitlines()
    except OSError as exc:
        raise CalculixError(f"cannot read ccx results '{dat_path}': {exc.strerror or exc}") from None
    start = next((i for i, line in enumerate(lines) if EIGEN_HEADER in line), None)
    if start is None:
        raise CalculixError(f"'{dat_path}' has no '{EIGEN_HEADER}' table")
    modes, values = [], []
    for line in lines[start + 1:]:
        parts = line.split()
        if not parts or not parts[0].isdigit():
            if values:
                break  # the blank line (or next heading) that ends the table
            continue  # column headings
        try:
            modes.append(int(parts[0]))
            values.append(float(parts[1]))
        except (IndexError, ValueError):
            raise CalculixError(f"'{dat_path}': cannot read eigenvalue row {line.strip()!r}") from None
    if not values:
        raise CalculixError(f"'{dat_path}': the eigenvalue table is empty")
    if modes != list(range(1, len(modes) + 1)):
        raise CalculixError(f"'{dat_path}': eigenvalue table mode numbers are not 1..{len(modes)}")
    return np.asarray(values, dtype=np.float64)


def _read_eig_file(eig_path: Path, n_expected: int) -> np.ndarray | None:
    """Full-precision eigenvalues from a ccx STORAGE=YES .eig file, or None if the layout is unknown.

    Layout (real, non-cyclic runs): int32 cyclic flag (0), Hermitian flag (1), perturbation flag
    (ccx >= 2.x; 0 for linear runs), number of eigenvalues, then that many float64 eigenvalues.
    """
    with open(eig_path, "rb") as fh:
        head = fh.read(16 + 8 * n_expected)
    if len(head) < 16:
        return None
    ints = np.frombuffer(head[:16], dtype=np.int32)
    if ints[0] != 0 or ints[1] != 1:
        return None
    for n_off in (3, 2):  # with and without the perturbation flag
        off = 4 * (n_off + 1)
        if n_off == 3 and ints[2] != 0:
            continue
        if ints[n_off] == n_expected and len(head) >= off + 8 * n_expected:
            return np.frombuffer(head[off:off + 8 * n_expected], dtype=np.float64).copy()
    return None


def read_eigenvalues(dat_path: str | os.PathLike, n_rigid: int = 0) -> np.ndarray:
    """Eigenvalues [(rad/time)^2] (k,) ascending of a ccx frequency run, the lowest `n_rigid`
    (a free body's rigid modes) dropped.

    Reads the first "E I G E N V A L U E   O U T P U T" table of the .dat file (rows: mode no,
    eigenvalue, omega [rad/time], frequency [cycles/time], imaginary part [rad/time]); when the
    run also wrote JOB.eig (STORAGE=YES) next to it, its full-precision values are returned instead,
    after checking that they round to the printed ones.
    """
    dat_path = Path(dat_path)
    lam = _read_dat_table(dat_path)
    eig_path = dat_path.with_suffix(".eig")
    if eig_path.is_file():
        full = _read_eig_file(eig_path, len(lam))
        if full is not None:
            # 7 printed digits: |printed - exact| <= 5e-7 |printed|; allow a little slack.
            if not np.all(np.abs(full - lam) <= 1e-6 * np.abs(lam) + 1e-300):
                raise CalculixError(f"'{eig_path}' does not match the eigenvalue table of '{dat_path}' "
                                    "(unknown .eig layout?); remove it to use the printed values")
            lam = full
    lam = np.sort(lam)
    if n_rigid > len(lam):
        raise CalculixError(f"'{dat_path}' lists {len(lam)} eigenvalues, fewer than the {n_rigid} rigid modes to drop")
    return lam[n_rigid:]


def _resolve_source(who: str, source, young, poisson, density, fixed_nodes, *, need_density: bool):
    """(nodes, tets, young, poisson, density, fixed_nodes) of a ModalModel (its mesh, per-tet
    materials and fixed nodes; given keywords win), a TetMesh or a (nodes, tets) tuple (young and
    poisson required, density too where need_density, else it may stay None; fixed_nodes
    defaults to none)."""
    from ..model import ModalModel
    from ..mesh.types import TetMesh

    if isinstance(source, ModalModel):
        nodes, tets = source.rest_positions, source.tets
        young = source.tet_young if young is None else young
        poisson = source.tet_poisson if poisson is None else poisson
        density = source.tet_density if density is None else density
        fixed_nodes = source.fixed_nodes if fixed_nodes is None else fixed_nodes
    elif isinstance(source, TetMesh):
        nodes, tets = source.nodes, source.tets
    elif isinstance(source, tuple) and len(source) == 2:
        nodes, tets = source
    else:
        raise OptionError(f"{who} needs a ModalModel, a TetMesh or (nodes, tets), got {type(source).__name__}")
    if young is None or poisson is None or (need_density and density is None):
        raise OptionError(f"{who} on a bare mesh needs young=, poisson= and density="
                          if need_density else f"{who} on a bare mesh needs young= and poisson=")
    fixed_nodes = np.zeros(0, np.int64) if fixed_nodes is None else fixed_nodes
    return nodes, tets, young, poisson, density, fixed_nodes


def calculix_eigenvalues(source, n_modes: int, workdir: str | os.PathLike | None = None, *,
                         young=None, poisson=None, density=None, fixed_nodes=None, n_rigid: int | None = None,
                         threads: int = 1, timeout: float | None = 3600.0, executable: str = "ccx",
                         jobname: str = "modal") -> np.ndarray:
    """Lowest `n_modes` elastic eigenvalues [(rad/s)^2] (n_modes,) that CalculiX finds for a mesh.

    source: a ModalModel (its mesh, per-tet materials, fixed nodes and rigid-mode count are used;
    keyword materials override them), a TetMesh, or a (nodes, tets) tuple (then young, poisson and
    density are required; fixed_nodes defaults to none: a free body).  workdir: where the deck and
    ccx's files go (default: a temporary folder, removed afterwards).
    """
    from ..model import ModalModel

    nodes, tets, young, poisson, density, fixed_nodes = _resolve_source(
        "calculix_eigenvalues", source, young, poisson, density, fixed_nodes, need_density=True)
    if n_rigid is None and isinstance(source, ModalModel):
        n_rigid = source.n_rigid_modes if len(source.fixed_nodes) == 0 else 0
    if n_rigid is None:
        n_rigid = 0 if len(fixed_nodes) else 6

    _ccx_executable(executable)  # fail before writing a big deck
    tmp = tempfile.TemporaryDirectory(prefix="modaldef-ccx-") if workdir is None else None
    try:
        folder = Path(tmp.name if tmp else workdir)
        deck = write_inp(folder / f"{jobname}.inp", nodes, tets, young, poisson, density, fixed_nodes,
                         n_modes, n_rigid=n_rigid)
        run = run_ccx(deck, threads=threads, timeout=timeout, executable=executable)
        lam = read_eigenvalues(run.dat_path, n_rigid=n_rigid)
    finally:
        if tmp is not None:
            tmp.cleanup()
    if len(lam) < n_modes:
        raise CalculixError(f"ccx returned {len(lam)} elastic eigenvalues, expected {n_modes}")
    return lam[:n_modes]


def read_displacements(dat_path: str | os.PathLike, n_nodes: int, at_time: float | None = 1.0) -> np.ndarray:
    """Displacements (n_nodes, 3) float64 from the last "displacements (vx,vy,vz) for set NALL"
    table of a ccx .dat file (rows: node id 1..n_nodes, ux, uy, uz; 7 significant digits).

    at_time: the step time the table must be at (1.0: the full load of a static step; None: any).
    """
    dat_path = Path(dat_path)
    try:
        lines = dat_path.read_text(errors="replace").splitlines()
    except OSError as exc:
        raise CalculixError(f"cannot read ccx results '{dat_path}': {exc.strerror or exc}") from None
    starts = [i for i, line in enumerate(lines) if DISP_HEADER in line]
    if not starts:
        raise CalculixError(f"'{dat_path}' has no '{DISP_HEADER}' table")
    head = lines[starts[-1]]
    try:
        t = float(head.split(DISP_HEADER, 1)[1].split()[0])
    except (IndexError, ValueError):
        raise CalculixError(f"'{dat_path}': cannot read the time of {head.strip()!r}") from None
    if at_time is not None and abs(t - at_time) > 1e-6 * max(1.0, abs(at_time)):
        raise CalculixError(f"'{dat_path}': the last displacement table is at time {t:g}, not {at_time:g} "
                            "(the step stopped before the full load?)")
    ids, rows = [], []
    for line in lines[starts[-1] + 1:]:
        parts = line.split()
        if not parts:
            if rows:
                break  # the blank line that ends the table
            continue
        try:
            ids.append(int(parts[0]))
            rows.append([float(v) for v in parts[1:4]])
        except ValueError:
            if rows:
                break  # the next heading
            raise CalculixError(f"'{dat_path}': cannot read displacement row {line.strip()!r}") from None
        if len(parts) != 4:
            raise CalculixError(f"'{dat_path}': cannot read displacement row {line.strip()!r}")
    if ids != list(range(1, n_nodes + 1)):
        raise CalculixError(f"'{dat_path}': the displacement table lists {len(ids)} nodes, expected ids 1..{n_nodes}")
    return np.asarray(rows, dtype=np.float64)


def calculix_static(source, loads, *, nlgeom: bool = True, workdir: str | os.PathLike | None = None,
                    young=None, poisson=None, density=None, fixed_nodes=None, increment: float = 0.05,
                    min_increment: float = 1e-5, max_increments: int = 1000, threads: int = 1,
                    timeout: float | None = 600.0, executable: str = "ccx", jobname: str = "static") -> np.ndarray:
    """Displacement (n_nodes, 3) float64 [m] that CalculiX finds under nodal forces, at the end of
    the step (load factor 1): geometrically nonlinear (NLGEOM, St. Venant-Kirchhoff) or linear.

    source: a ModalModel (its rest mesh, per-tet materials and fixed nodes; keywords override
    them), a TetMesh, or a (nodes, tets) tuple (then young and poisson are required; density is
    optional, unused by a static step; fixed_nodes required).  loads: (n_loaded, 4) rows (node id
    0-based, fx, fy, fz) [N].  increment, min_increment, max_increments: the load stepping of
    :func:`write_static_inp`.  workdir: where the deck and ccx's files go (default: a temporary
    folder, removed afterwards).  Values carry 7 significant digits (ccx's .dat table).
    A step that does not converge raises CalculixError with ccx's last output.
    """
    nodes, tets, young, poisson, density, fixed_nodes = _resolve_source(
        "calculix_static", source, young, poisson, density, fixed_nodes, need_density=False)
    _ccx_executable(executable)  # fail before writing a big deck
    tmp = tempfile.TemporaryDirectory(prefix="modaldef-ccx-") if workdir is None else None
    try:
        folder = Path(tmp.name if tmp else workdir)
        deck = write_static_inp(folder / f"{jobname}.inp", nodes, tets, young, poisson, density, fixed_nodes,
                                loads, nlgeom=nlgeom, increment=increment, min_increment=min_increment,
                                max_increments=max_increments)
        run = run_ccx(deck, threads=threads, timeout=timeout, executable=executable, expect="displacements")
        u = read_displacements(run.dat_path, len(np.asarray(nodes)), at_time=1.0)
    finally:
        if tmp is not None:
            tmp.cleanup()
    return u
