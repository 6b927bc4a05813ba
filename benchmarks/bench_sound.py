"""Sound synthesis cost: seconds of CPU per second of sound for 1, 10 and 50 bodies with 40 sound
modes each, at 44.1 kHz, fed one physics step (dt = 1 ms) at a time as a scene feeds it.

Each body has 40 modes spread log-uniformly over 80 Hz - 12 kHz with wood-like damping (loss
factor 1e-2) and unit gains; every 50 ms one body is struck (a modal impulse), so the modes
ring all the time.  The physics states come from the exact per-step transition (precomputed:
only ModalSound.feed is timed).  Rows: the compiled sample loop (numba, the default) and the
numpy reference loop (MODALDEF_KERNELS=numpy), run back to back in the same process.

    python benchmarks/bench_sound.py [--seconds S] [--bodies 1 10 50]

Prints the table and puts it in benchmarks/README.md between the sound markers.
"""
from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
from readme_section import replace_section

COMMAND = "python benchmarks/bench_sound.py"


def trajectory(n_bodies: int, n_modes: int, steps: int, dt: float, seed: int = 0):
    """(lam, gamma, [x_0 .. x_steps] (2, N) modal states) of n_bodies x n_modes struck modes."""
    from modaldef.runtime.oscillators import transition
    from modaldef.sound import rayleigh_for_loss_factor

    rng = np.random.default_rng(seed)
    f = np.exp(rng.uniform(np.log(80.0), np.log(12000.0), n_bodies * n_modes))
    lam = (2 * np.pi * f) ** 2
    ak, am = rayleigh_for_loss_factor(1e-2)
    gam = ak * lam + am
    tr = transition(lam, gam, dt)
    x = np.zeros((2, lam.size))
    xs = [x.copy()]
    for k in range(steps):
        j = np.zeros(lam.size)
        if k % 50 == 0:                                   # a strike on one body every 50 ms
            b = (k // 50) % n_bodies
            j[b * n_modes:(b + 1) * n_modes] = rng.normal(size=n_modes) * 1e-3
        x = tr.col_z * x[0] + tr.col_v * (x[1] + j)
        xs.append(x.copy())
    return lam, gam, tr, xs


def cost(n_bodies: int, seconds: float, kernels: str, n_modes: int = 40, dt: float = 1e-3) -> float:
    """CPU seconds of ModalSound.feed per second of sound."""
    import modaldef.sound as S
    from modaldef import _compiled

    steps = int(round(seconds / dt))
    lam, gam, tr, xs = trajectory(n_bodies, n_modes, steps, dt)
    _compiled.KERNELS = kernels
    snd = S.ModalSound(lam, gam, np.ones(lam.size))
    snd.feed(tr, xs[0], xs[1], 0.0, dt)                   # compile / warm up outside the timing
    snd = S.ModalSound(lam, gam, np.ones(lam.size))
    t0 = time.process_time()
    for k in range(steps):
        snd.feed(tr, xs[k], xs[k + 1], k * dt, (k + 1) * dt)
    spent = time.process_time() - t0
    _compiled.KERNELS = "numba"
    assert len(snd.audio()) == int(round(seconds * snd.rate)) and np.abs(snd.audio()).max() > 0
    return spent / seconds


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bodies", type=int, nargs="+", default=[1, 10, 50])
    p.add_argument("--seconds", type=float, default=2.0, help="seconds of sound per measurement")
    p.add_argument("--no-write", action="store_true", help="print only, leave benchmarks/README.md")
    a = p.parse_args(argv)
    import modaldef.sound as S

    compiled = S._resonate() is not None
    lines = ["| bodies x sound modes | compiled loop (numba): CPU s per s of sound | real time | numpy loop | speed-up |",
             "|---|---:|---|---:|---:|"]
    for n in a.bodies:
        c_nb = cost(n, a.seconds, "numba") if compiled else float("nan")
        c_np = cost(n, min(a.seconds, 1.0), "numpy")
        lines.append(f"| {n} x 40 | {c_nb:.3f} | {'yes' if c_nb < 1 else 'NO'} | {c_np:.3f} | {c_np / c_nb:.0f}x |")
        print(lines[-1], flush=True)
    text = (f"`{COMMAND}`: {', '.join(map(str, a.bodies))} bodies x 40 modes (80 Hz - 12 kHz, loss factor 1e-2, "
            f"a strike every 50 ms), 44.1 kHz, fed per 1 ms physics step; CPU time of `ModalSound.feed` only "
            f"({a.seconds:g} s of sound per row, the numpy loop over at most 1 s).  "
            f"{platform.machine()}, {os.cpu_count()} cores, numpy {np.__version__}.\n\n" + "\n".join(lines) +
            "\n\nTarget: real time for 10 bodies (the issue's).  The compiled loop is one pass over the modes per "
            "sample; the numpy loop spends its time in per-sample numpy calls, whatever the number of modes.")
    print(text)
    if not a.no_write:
        replace_section("sound", text)


if __name__ == "__main__":
    main()
