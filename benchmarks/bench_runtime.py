"""Runtime speed: one modal step, surface reconstruction against the memory-bandwidth bound,
constrained points, and a full-mesh implicit integrator on the same mesh, in one run.

The model is a cantilevered plate, 1 x 0.25 x 0.01 m in 266 x 66 x 2 cells (53,667 nodes,
210,672 tets), whose boundary has 36,442 render vertices, with 40 modes.  Its precompute is
cached in the temporary directory (keyed by the spec), so reruns start at once.

    python benchmarks/bench_runtime.py            # the full run; updates benchmarks/README.md
    python benchmarks/bench_runtime.py --quick    # a small smoke run, nothing written

Every number is the median of repeats (the machine may be shared and noisy); ratios are taken
between numbers measured in the same run.  The modal measurements run with numpy's BLAS on one
thread (on a loaded 2-core machine its second thread spins against other work and one 17 MB
matrix-vector product takes tens of ms instead of under one); a row shows the default threads.
The implicit integrator keeps CHOLMOD's default threads (its best).
"""
from __future__ import annotations

import argparse
import hashlib
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from readme_section import replace_section

HERE = Path(__file__).resolve().parent
COMMAND = "python benchmarks/bench_runtime.py"

FULL = dict(spec="box:1,0.25,0.01:266,66,2", modes=40)
QUICK = dict(spec="box:1,0.25,0.01:60,15,2", modes=40)
CLAMP_X0 = [(-1.0, -1.0, -1.0, 1e-6, 2.0, 2.0)]
DT = 1.0 / 60.0
GOALS = dict(step_us=20.0, render_ratio=1.5, constrained_ms=0.5, implicit_speedup=100.0, warp_render_ratio=3.0,
             warp_drag_ms=0.5)   # "well under a millisecond": half of one


def median_time(fn, calls: int, repeats: int) -> float:
    """Median over `repeats` of the mean seconds per call of `calls` back-to-back calls."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        out.append((time.perf_counter() - t0) / calls)
    return float(np.median(out))


def median_cold(fn, flush, repeats: int) -> float:
    """Median seconds of single calls, each after `flush` (evicts the caches)."""
    out = []
    for _ in range(repeats):
        flush()
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return float(np.median(out))


def get_model(spec: str, modes: int, cache: bool):
    import modaldef

    key = hashlib.sha256(f"{spec}|{modes}|{CLAMP_X0}|{modaldef.__version__}".encode()).hexdigest()[:16]
    path = Path(tempfile.gettempdir()) / f"modaldef-bench-runtime-{key}.npz"
    if cache and path.is_file():
        try:
            return modaldef.load(path), "cached"
        except modaldef.ModelFileError:
            pass
    t0 = time.perf_counter()
    model = modaldef.precompute(spec, fix_box=CLAMP_X0, modes=modes, progress=True)
    took = time.perf_counter() - t0
    if cache:
        model.save(path)
    return model, f"{took:.0f} s"


def implicit_integrator(model, dt: float, node: int, force: np.ndarray):
    """Backward Euler on the full mesh: (M + dt C + dt^2 K) v+ = M v + dt (f - K d), d+ = d + dt v+,
    with C = alpha_K K + alpha_M M, one prefactored sparse Cholesky, one back-solve per step."""
    from sksparse.cholmod import cholesky

    from modaldef.fem.assemble import reduce_dofs

    ak, am = model.damping
    n_dof = 3 * model.n_nodes
    is_free = np.ones(n_dof, bool)
    is_free[(3 * model.fixed_nodes[:, None] + np.arange(3)).ravel()] = False
    free = np.where(is_free)[0]
    K = reduce_dofs(model.stiffness_matrix(), free)
    M = reduce_dofs(model.mass_matrix(), free)
    A = (M + dt * (ak * K + am * M) + dt * dt * K).tocsc()
    t0 = time.perf_counter()
    factor = cholesky(A)
    t_factor = time.perf_counter() - t0
    f = np.zeros(n_dof)
    f[3 * node:3 * node + 3] = force
    f = f[free]
    state = {"d": np.zeros(len(free)), "v": np.zeros(len(free))}

    def step():
        rhs = M @ state["v"] + dt * (f - K @ state["d"])
        state["v"] = factor(rhs)
        state["d"] += dt * state["v"]

    return step, t_factor, len(free)


def run(quick: bool, repeats: int, cache: bool) -> tuple[list[tuple], dict]:
    from threadpoolctl import threadpool_limits

    cfg = QUICK if quick else FULL
    model, how = get_model(cfg["spec"], cfg["modes"], cache)
    info = {"spec": cfg["spec"], "nodes": model.n_nodes, "tets": model.n_tets, "modes": model.n_modes,
            "render_vertices": model.n_render_vertices, "precompute": how}
    with threadpool_limits(limits=1, user_api="blas"):
        rows, sim, t_step, t_render, corner, tip_force = run_modal(model, repeats)
    t_default = median_time(sim.surface_positions, 20, repeats)
    rows.insert(5, ("  reconstruction with the default BLAS threads (informational)",
                    f"{t_default * 1e6:.0f} us", "", None))
    rows += run_implicit(model, t_step, t_render, corner, tip_force, repeats)
    return rows, info


def run_modal(model, repeats: int):
    import modaldef
    from modaldef.runtime import Points

    sim = modaldef.Simulation(model, DT)
    corner = int(np.argmax(model.rest_positions @ np.array([1.0, 0.3, 0.0])))     # the free corner
    tip_force = np.array([0.0, 0.0, -0.5])
    tip_load = sim.hold_force([corner], tip_force)
    rows = []

    # 1. one step (held load, no reconstruction)
    sim.step(100)
    t_step = median_time(sim.step, 2000, repeats)
    rows.append(("one step (held tip force, no reconstruction)", f"{t_step * 1e6:.1f} us",
                 f"<= {GOALS['step_us']:.0f} us", t_step * 1e6 <= GOALS["step_us"]))

    # 2. surface reconstruction vs a copy of the same bytes
    sim.prepare_render()
    basis = model.render_basis(np.float32)
    dst = np.empty_like(basis)
    n_bytes = basis.nbytes
    sim.surface_positions()
    t_render = median_time(sim.surface_positions, 20, repeats)
    t_copy = median_time(lambda: np.copyto(dst, basis), 20, repeats)
    junk = np.ones(64 * 2 ** 20 // 8)

    def flush():
        junk.sum()
    t_render_cold = median_cold(sim.surface_positions, flush, 3 * repeats)
    t_copy_cold = median_cold(lambda: np.copyto(dst, basis), flush, 3 * repeats)
    ratio, ratio_cold = t_render / t_copy, t_render_cold / t_copy_cold
    rows.append((f"surface reconstruction, {model.n_render_vertices:,} vertices x {model.n_modes} modes "
                 f"(float32 basis, {n_bytes / 2 ** 20:.1f} MiB)", f"{t_render * 1e6:.0f} us", "", None))
    rows.append(("  numpy copy of the same bytes (bandwidth bound)", f"{t_copy * 1e6:.0f} us", "", None))
    rows.append(("  reconstruction / copy, warm caches", f"{ratio:.2f}x",
                 f"<= {GOALS['render_ratio']}x", ratio <= GOALS["render_ratio"]))
    rows.append(("  reconstruction / copy, caches flushed before each call",
                 f"{ratio_cold:.2f}x ({t_render_cold * 1e6:.0f} / {t_copy_cold * 1e6:.0f} us)",
                 f"<= {GOALS['render_ratio']}x", ratio_cold <= GOALS["render_ratio"]))

    # 3. constrained points: drag moving targets, solve + step
    rng = np.random.default_rng(0)
    far = np.where(model.render_vertices[:, 0] > 0.3)[0]
    warm = sim.drag(Points.vertices(far[:5]), model.render_vertices[far[:5]])   # first LAPACK calls
    sim.step()
    warm.release()
    for n_pts in (100, 8):
        sim.reset()
        pts = Points.vertices(np.sort(rng.choice(far, n_pts, replace=False)))
        start = sim.point_positions(pts)
        t0 = time.perf_counter()
        h = sim.drag(pts, start)
        sim.step()
        t_first = time.perf_counter() - t0
        phase = np.linspace(0, 2 * np.pi, 240)
        targets = start[None] + 0.01 * np.stack([0 * phase, np.sin(phase), 1 - np.cos(phase)], 1)[:, None, :]
        it = {"k": 0}

        def solve_step():
            k = it["k"] = (it["k"] + 1) % len(targets)
            h.move(targets[k])
            sim.step()
        t_con = median_time(solve_step, 200, repeats)
        rep = sim.constraint_report()
        how_met = ("least squares, flagged infeasible" if not rep.feasible
                   else f"met to {rep.residual:.0e} (relative)")
        rows.append((f"{n_pts} dragged points ({3 * n_pts} rows, rank {rep.rank}; {how_met}): move + solve + step",
                     f"{t_con * 1e3:.3f} ms", f"<= {GOALS['constrained_ms']} ms" if n_pts == 100 else "",
                     t_con * 1e3 <= GOALS["constrained_ms"] if n_pts == 100 else None))
        rows.append((f"  first step after the set changed (factor {3 * n_pts} x {model.n_modes} rows)",
                     f"{t_first * 1e3:.2f} ms", "", None))
        h.release()

    rows += run_warped(model, sim, t_render, far, tip_load, repeats)
    return rows, sim, t_step, t_render, corner, tip_force


def run_warped(model, sim, t_render: float, far: np.ndarray, tip_load, repeats: int) -> list[tuple]:
    """Modal warping: the warped surface against the linear one (in the same run, interleaved),
    a warped step with the held load, and 8 dragged points met in the warped shape (the load
    released: under it this thin plate bends by 0.8 m, beyond modal warping's range)."""
    from modaldef.runtime import Points
    from modaldef.runtime import warp as warp_module
    from modaldef import _compiled

    rows = []
    compiled = warp_module.kernels() is not None
    sim.reset()
    sim.warp = True
    sim.step(30)                                   # bent by the held tip force, then scaled to turn
    z, zd = sim.modal_state()                      # by at most 0.5 rad (under the full load this
    turn = np.linalg.norm((model.mode_rotations @ z).reshape(-1, 3), axis=1).max()   # plate turns 2)
    sim.set_modal_state(z * (0.5 / turn), zd)
    sim.surface_positions()
    t_warp, t_lin = [], []
    for _ in range(repeats):                       # linear and warped back to back: a noisy machine
        sim.warp = False
        t_lin.append(median_time(sim.surface_positions, 10, 1))
        sim.warp = True
        t_warp.append(median_time(sim.surface_positions, 10, 1))
    t_warp, t_lin = float(np.median(t_warp)), float(np.median(t_lin))
    ratio = t_warp / t_lin
    rows.append((f"warped surface reconstruction ({model.n_render_vertices:,} vertices x {model.n_modes} modes, "
                 "u and theta in one float32 product, then R~(theta) u)", f"{t_warp * 1e6:.0f} us", "", None))
    if compiled:                                   # the numpy maps in the same run (the fallback)
        t_np, t_nb = [], []
        for _ in range(repeats):
            _compiled.KERNELS = "numpy"
            t_np.append(median_time(sim.surface_positions, 10, 1))
            _compiled.KERNELS = "numba"
            t_nb.append(median_time(sim.surface_positions, 10, 1))
        rows.append((f"  the same with the numpy maps (no numba; compiled in the same loop {np.median(t_nb) * 1e6:.0f} us)",
                     f"{np.median(t_np) * 1e6:.0f} us", "", None))
    junk = np.ones(64 * 2 ** 20 // 8)
    cold_w, cold_l = [], []
    for _ in range(repeats):                       # caches flushed before each call, as a frame finds them
        sim.warp = False
        cold_l.append(median_cold(sim.surface_positions, junk.sum, 3))
        sim.warp = True
        cold_w.append(median_cold(sim.surface_positions, junk.sum, 3))
    cold_w, cold_l = float(np.median(cold_w)), float(np.median(cold_l))
    rows.append(("  warped / linear reconstruction, caches flushed before each call",
                 f"{cold_w / cold_l:.2f}x ({cold_w * 1e6:.0f} / {cold_l * 1e6:.0f} us)",
                 f"<= {GOALS['warp_render_ratio']}x", cold_w / cold_l <= GOALS["warp_render_ratio"]))
    mib = model.n_render_vertices * 3 * model.n_modes * 4 / 2 ** 20
    rows.append((f"  warped / linear reconstruction, warm caches (linear {t_lin * 1e6:.0f} us in the same loop; "
                 f"its {mib:.1f} MiB basis can stay in the cache, the warped {2 * mib:.1f} MiB less so)", f"{ratio:.2f}x",
                 f"<= {GOALS['warp_render_ratio']}x",
                 ratio <= GOALS["warp_render_ratio"]))
    t_step = median_time(sim.step, 200, repeats)
    rows.append(("warped step (held tip force re-pulled back through the warp each step)",
                 f"{t_step * 1e6:.0f} us", "", None))
    tip_load.release()
    rng = np.random.default_rng(1)
    pts = Points.vertices(np.sort(rng.choice(far, 8, replace=False)))
    phase = np.linspace(0, 2 * np.pi, 240)
    circle = 0.01 * np.stack([0 * phase, np.sin(phase), 1 - np.cos(phase)], 1)[:, None, :]
    # 48 steps (0.8 s) of the 1 cm circle from rest, timed per step, repeated from rest: on this
    # floppy plate the warped drag of 8 scattered points grows in energy after about a second
    # (the warp's geometric stiffness under the constraint forces) and goes on as a linear drag
    # then, which would time the linear path
    times, worst, iters, met = [], 0.0, [], 0
    times_np = []
    for rep in range(2 * repeats if compiled else repeats):
        numpy_run = compiled and rep % 2 == 1        # interleaved: compiled, numpy, compiled, ...
        _compiled.KERNELS = "numpy" if numpy_run or not compiled else "numba"
        sim.reset()
        start = sim.point_positions(pts)
        h = sim.drag(pts, start)
        sim.step()
        t0 = time.perf_counter()
        for k in range(1, 49):
            h.move(start + circle[k])
            sim.step()
        (times_np if numpy_run else times).append((time.perf_counter() - t0) / 48)
        _compiled.KERNELS = "numba"
        if numpy_run:
            h.release()
            continue
        for k in (48,):
            worst = max(worst, float(np.abs(sim.point_positions(pts) - (start + circle[k])).max()))
        iters.append(sim._stage.warp_info["iterations"])
        met += bool(sim.constraint_report().feasible and not sim._stage.warp_info["linear"])
        h.release()
    t_con = float(np.median(times))
    rows.append((f"8 dragged points, warped (48 steps of the 1 cm circle above from rest; met in {met}/{repeats} "
                 f"runs, miss at the end {worst:.0e} m, Newton iterations {int(np.median(iters))}): move + solve + step",
                 f"{t_con * 1e3:.3f} ms", f"< {GOALS['warp_drag_ms']} ms", t_con * 1e3 < GOALS["warp_drag_ms"]))
    if times_np:
        rows.append(("  the same with the numpy maps (no numba), runs interleaved with the compiled ones",
                     f"{np.median(times_np) * 1e3:.3f} ms", "", None))
    sim.warp = False
    sim.hold_force(tip_load.points, tip_load.forces)
    return rows


def run_implicit(model, t_step, t_render, corner, tip_force, repeats: int):
    # 4. full-mesh implicit integrator, same excitation, same mesh
    from threadpoolctl import threadpool_limits

    rows = []
    step_full, t_factor, n_dof = implicit_integrator(model, DT, corner, tip_force)
    step_full()
    # its best of the default threads and one thread
    t_full = median_time(step_full, 3, max(3, repeats // 3))
    with threadpool_limits(limits=1, user_api="blas"):
        t_full = min(t_full, median_time(step_full, 3, max(3, repeats // 3)))
    speed = t_full / t_step
    speed_draw = t_full / (t_step + t_render)
    rows.append((f"full-mesh implicit step (backward Euler, {n_dof:,} DOFs, one CHOLMOD back-solve)",
                 f"{t_full * 1e3:.1f} ms", "", None))
    rows.append(("  its factorization (once)", f"{t_factor:.1f} s", "", None))
    rows.append(("  speed-up of the modal step", f"{speed:,.0f}x", f">= {GOALS['implicit_speedup']:.0f}x",
                 speed >= GOALS["implicit_speedup"]))
    rows.append(("  speed-up of the modal step + surface reconstruction", f"{speed_draw:,.0f}x", "", None))
    return rows


def table(rows, info) -> str:
    head = (f"Model `{info['spec']}` clamped at x = 0: {info['nodes']:,} nodes, {info['tets']:,} tets, "
            f"{info['render_vertices']:,} render vertices, {info['modes']} modes; dt = 1/60 s; "
            f"{os.cpu_count()} cores; numpy {np.__version__}; modal rows with numpy's BLAS on 1 thread.\n\n")
    lines = ["| measurement | result | target | met |", "|---|---|---|---|"]
    for name, value, goal, ok in rows:
        lines.append(f"| {name} | {value} | {goal} | {'' if ok is None else ('yes' if ok else 'NO')} |")
    return head + "\n".join(lines) + "\n"


def write_readme(text: str) -> None:
    notes = ("\nNotes: the copy reads and writes the basis bytes, the reconstruction only reads them (one "
             "float32 matrix-vector product into a preallocated buffer), so it can beat the copy.  The 100 "
             "dragged points give 300 constrained DOFs for 40 modes: the solve is least squares and is "
             "flagged infeasible; the 8-point row is a feasible set, met to round-off.  The implicit step "
             "is the best of default and single-threaded BLAS.  Warped rows: `Simulation(model, dt, warp=True)` "
             "(modal warping, runtime/warp.py); the warped drag meets its targets in the warped shape by "
             "Newton's method on the linear targets.\n")
    replace_section("runtime", f"## Runtime\n\nRegenerate with `{COMMAND}` (medians of repeats; the precompute of "
                    f"the model is cached between runs).\n\n{text}{notes}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a small model, nothing written")
    ap.add_argument("--repeats", type=int, default=15, help="repeats per measurement (median)")
    ap.add_argument("--no-cache", action="store_true", help="precompute the model even if it is cached")
    args = ap.parse_args(argv)
    rows, info = run(args.quick, args.repeats, cache=not args.no_cache)
    text = table(rows, info)
    print(text)
    if not args.quick:
        write_readme(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
