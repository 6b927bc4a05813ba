"""Free-body scene speed: two bunny-class bodies (2,562-vertex blob embedded in a coarse lattice,
35 modes) colliding with each other and the ground, constraint vs penalty contact, and 10 / 50
bodies (how the cost grows).  Prints a Markdown table (steps per second of simulated dt = 1 ms).

    python benchmarks/bench_scene.py [--steps N] [--quick]
"""
from __future__ import annotations

import argparse
import time

import numpy as np


def _scene(n_bodies: int, contact: str, shape: str, modes: int, spacing: float):
    from modaldef.scene import Scene

    bodies = []
    side = int(np.ceil(np.sqrt(n_bodies)))
    for i in range(n_bodies):
        r, c = divmod(i, side)
        # pairs approach each other along x
        vx = 1.0 if i % 2 == 0 else -1.0
        bodies.append(dict(shape=shape, embed=True, lattice=8, modes=modes, young=2e5, poisson=0.4,
                           damping=[1e-4, 0.5], position=[c * spacing, r * spacing, 0.45 + 0.05 * (i % 3)],
                           velocity=[vx, 0, 0], friction=0.4))
    d = dict(dt=1e-3, duration=1.0, gravity=[0, 0, -9.81], contact=contact,
             ground=[dict(point=[0, 0, 0], normal=[0, 0, 1], friction=0.4)], body=bodies)
    return Scene.from_dict(d)


def bench(n_bodies, contact, steps, shape="blob:0.6:4", modes=35, spacing=0.75):
    sc = _scene(n_bodies, contact, shape, modes, spacing)
    sc.step(20)
    t0 = time.perf_counter()
    contacts = 0
    for _ in range(steps):
        sc.step()
        contacts = max(contacts, sc.contact_count)
    dt = time.perf_counter() - t0
    nv = sc.bodies.bodies[0].n_render
    return steps / dt, nv, sc.bodies.bodies[0].n_modes, contacts


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--quick", action="store_true", help="fewer steps, skip 50 bodies")
    a = p.parse_args(argv)
    steps = 60 if a.quick else a.steps
    rows = []
    for n, contact in [(2, "constraint"), (2, "penalty"), (10, "constraint"), (10, "penalty"),
                       (50, "constraint")][: 4 if a.quick else 5]:
        sps, nv, k, c = bench(n, contact, steps if n < 50 else max(steps // 3, 20))
        rows.append((n, contact, nv, k, c, sps))
        print(f"{n} bodies {contact}: {sps:.0f} steps/s", flush=True)
    print("\n| bodies | contact | render verts / body | modes / body | max contacts | steps/s |")
    print("|---|---|---|---|---|---|")
    for n, contact, nv, k, c, sps in rows:
        print(f"| {n} | {contact} | {nv} | {k} | {c} | {sps:.0f} |")


if __name__ == "__main__":
    main()
