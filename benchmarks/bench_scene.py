"""Free-body scene speed: bunny-class bodies (the 2,562-vertex `blob:0.6:4` embedded in an 8-cell
lattice, 35 modes each) in three phases, for 2, 10 and 50 bodies, constraint vs penalty contact:

- free fall: high above the ground, apart (no contacts);
- collide: standing on the ground (friction 0.4), pairs 1 cm apart driven into each other at
  2 m/s relative: impacts, body-body and ground contacts, sliding;
- rest: standing on the ground at rest, after 0.3 s to settle (sustained resting contact).

Each cell is the median over `--repeats` windows of `--steps` steps of dt = 1 ms (steps per second
of wall time, one `Scene.step()` call per step), with the scene's `blas_threads` (default 1: BLAS
limited to one thread around each step; `--threads 0`: numpy's default pools).  Prints a Markdown
table and the load average.

    python benchmarks/bench_scene.py [--bodies 2 10 50] [--steps N] [--repeats R] [--threads T]
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

SHAPE = dict(shape="blob:0.6:4", embed=True, lattice=8, modes=35, young=2e5, poisson=0.4, damping=[1e-4, 0.5],
             friction=0.4)
HALF = (0.30, 0.135, 0.149)        # the blob's half extents (x, y, below the centre of mass) [m]


def _scene(n_bodies: int, contact: str, phase: str, threads: int = 1):
    from modaldef.runtime import Scene

    side = int(np.ceil(np.sqrt(n_bodies)))
    bodies = []
    for i in range(n_bodies):
        r, c = divmod(i, side)
        pair, member = divmod(c, 2)
        if phase == "fall":
            pos, vel = [1.0 * c, 0.5 * r, 5.0 + 0.05 * (i % 3)], [0, 0, 0]
        else:
            # pairs side by side along x, 1 cm apart; bottoms 0.1 mm above the ground
            x = pair * 1.6 + member * (2 * HALF[0] + 0.01)
            pos = [x, 0.5 * r, HALF[2] + 1e-4]
            vel = [0, 0, 0] if phase == "rest" else [1.0 if member == 0 else -1.0, 0, 0]
        bodies.append(dict(SHAPE, position=pos, velocity=vel))
    d = dict(dt=1e-3, duration=1.0, gravity=[0, 0, -9.81], contact=contact, blas_threads=threads,
             ground=[dict(point=[0, 0, 0], normal=[0, 0, 1], friction=0.4)], body=bodies)
    return Scene.from_dict(d)


def bench(n_bodies: int, contact: str, phase: str, steps: int, repeats: int, threads: int = 1):
    """(median steps/s, max contacts seen) of one cell."""
    sc = _scene(n_bodies, contact, phase, threads)
    sc.step(300 if phase == "rest" else 5)
    rates, contacts = [], 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            sc.step()
            contacts = max(contacts, sc.contact_count)
        rates.append(steps / (time.perf_counter() - t0))
    return float(np.median(rates)), contacts


def _rate(s: float) -> str:
    return f"{s:.0f}" if s >= 10 else f"{s:.1f}"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bodies", type=int, nargs="+", default=[2, 10, 50])
    p.add_argument("--contact", nargs="+", default=["constraint", "penalty"])
    p.add_argument("--phases", nargs="+", default=["fall", "collide", "rest"])
    p.add_argument("--steps", type=int, default=0, help="steps per window (default 200 / bodies^0.5)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=1, help="BLAS threads of the steps (0: numpy's default)")
    a = p.parse_args(argv)
    load0 = os.getloadavg()
    rows = []
    for n in a.bodies:
        steps = a.steps or max(20, int(200 / np.sqrt(n)))
        for contact in a.contact:
            cells = []
            for phase in a.phases:
                sps, c = bench(n, contact, phase, steps, a.repeats, a.threads)
                cells.append((sps, c))
                print(f"{n} bodies {contact} {phase}: {_rate(sps)} steps/s (max {c} contacts)", flush=True)
            rows.append((n, contact, cells))
    load1 = os.getloadavg()
    print(f"\nBLAS threads: {a.threads or 'default'}; load average {load0[0]:.1f} before, {load1[0]:.1f} after")
    print("\n| bodies | contact | " + " | ".join(f"{ph} steps/s (contacts)" for ph in a.phases) + " |")
    print("|---|---|" + "---|" * len(a.phases))
    for n, contact, cells in rows:
        print(f"| {n} | {contact} | " + " | ".join(f"{_rate(s)} ({c})" for s, c in cells) + " |")


if __name__ == "__main__":
    main()
