"""Physics figures: the values that the physics tests bound, measured and printed.

The tests (tests/rigid/test_free_flight.py, tests/contact/test_pair.py, test_ground.py, test_rest.py,
test_joints.py) assert thresholds; this script builds the same scenes with the same parameters (the
contact scenes through `tests.contact.helpers`) and prints what they actually reach, one Markdown
table row per figure, with the scene, the measured value and the bound the test applies.  Extremes
are taken over every step of the run (the tests sometimes look only at the end).  About a minute
on 2 cores.

    python benchmarks/physics_figures.py            # print the table
    python benchmarks/physics_figures.py --readme   # also write it into benchmarks/README.md
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))                     # for tests.contact.helpers

import modaldef
from modaldef.rigid import (
    Transitions,
    advance,
    kinetic_energy,
    make_body,
    make_body_set,
)
from modaldef.runtime import Scene
from tests.contact.helpers import box, scene
from tests.contact.test_joints import hanging_chain, worst_joint_error   # the joint test's scene and measure

TOL = 2e-4          # test_ground.py: the penetration tolerance its scenes state [m]
G = 9.81

ROWS: list[tuple[str, str, str, str, str]] = []     # (group, scene, quantity, measured, test bound)
TIMES: dict[str, float] = {}


def row(group, scn, quantity, value, bound=""):
    ROWS.append((group, scn, quantity, value, bound))


def e(x, digits=2):
    """Scientific notation, or 0 exactly."""
    return "0" if x == 0 else f"{x:.{digits}e}"


def total_energy(sc, potential=True):
    en = sc.energies()
    out = en["kinetic"].sum() + en["elastic"].sum()
    return float(out + en["potential"].sum()) if potential else float(out)


def penetration(sc):
    return max(0.0, -sc.min_ground_gap())


# ---- 1. free flight (tests/rigid/test_free_flight.py) ------------------------------------------------
def free_flight():
    brick = modaldef.precompute("box:0.3,0.2,0.1:3,2,1", modes=6, young=1e5)
    grp = "free flight"
    desc = "brick 0.3 x 0.2 x 0.1 m (3x2x1 cells, 6 modes, E 1e5 Pa), dt 1 ms"

    def fresh():
        bs = make_body_set([make_body(brick)])
        return bs, Transitions(bs)

    # momenta
    bs, tr = fresh()
    s = bs.state(position=[[0, 0, 1]], velocity=[[1, -2, 3]], angular_velocity=[[3, 5, 7]])
    P0 = bs.mass[0] * s.velocity[0]
    H0 = s.angular_momentum[0] + np.cross(s.position[0], P0)
    dP = dH = 0.0
    for _ in range(3000):
        s = advance(bs, tr, s, 1e-3)
        P = bs.mass[0] * s.velocity[0]
        H = s.angular_momentum[0] + np.cross(s.position[0], P)
        dP = max(dP, np.linalg.norm(P - P0) / np.linalg.norm(P0))
        dH = max(dH, np.linalg.norm(H - H0) / np.linalg.norm(H0))
    scn = f"{desc}; no gravity, v = (1, -2, 3) m/s, w = (3, 5, 7) rad/s, 3 s"
    row(grp, scn, "linear momentum: max over steps of abs(P - P0) / abs(P0)", e(dP), "<= 1e-9 (at the end)")
    row(grp, scn, "world angular momentum (spin + r x P): max abs(H - H0) / abs(H0)", e(dH), "<= 1e-9 (at the end)")

    # rigid kinetic energy of a spinning body
    bs, tr = fresh()
    s = bs.state(angular_velocity=[[3, 5, 7]])
    E0, dE = kinetic_energy(bs, s)[0], 0.0
    for _ in range(3000):
        s = advance(bs, tr, s, 1e-3)
        dE = max(dE, abs(kinetic_energy(bs, s)[0] - E0) / E0)
    row(grp, f"{desc}; tumbling spin w = (3, 5, 7) rad/s, 3 s", "rigid kinetic energy: max abs(E - E0) / E0",
        e(dE), "< 1e-6")
    axis = bs.principal_axes[0][:, 2]
    s = bs.state(angular_velocity=[10 * axis])
    E0, dE = kinetic_energy(bs, s)[0], 0.0
    for _ in range(1000):
        s = advance(bs, tr, s, 1e-3)
        dE = max(dE, abs(kinetic_energy(bs, s)[0] - E0) / E0)
    row(grp, f"{desc}; spin 10 rad/s about the third principal axis, 1 s",
        "rigid kinetic energy: max abs(E - E0) / E0", e(dE), "<= 1e-12 (at the end)")

    # gravity parabola
    bs, tr = fresh()
    g = np.array([0.0, 0.0, -G])
    M = brick.mass_matrix()
    load = brick.modes.T @ (M @ np.tile(g, brick.n_nodes))
    x0, v0 = np.array([0.0, 0, 2]), np.array([1.0, 0, 4])
    s = bs.state(position=[x0], velocity=[v0])
    F = bs.mass[:, None] * g
    err = zmax = 0.0
    for k in range(1, 1001):
        s = advance(bs, tr, s, 1e-3, force=F)
        t = k * 1e-3
        err = max(err, float(np.max(np.abs(s.position[0] - (x0 + v0 * t + 0.5 * g * t * t)))))
        zmax = max(zmax, float(np.max(np.abs(s.modal))))
    scn = f"{desc}; gravity 9.81 m/s^2, from z = 2 m at v = (1, 0, 4) m/s, 1 s"
    row(grp, scn, "modal load of uniform gravity: max abs / (m g)", e(np.max(np.abs(load)) / (brick.mass * G)),
        "< 1e-10")
    row(grp, scn, "max over steps of the position error vs the closed-form parabola [m]", e(err),
        "<= 1e-12 (allclose at t = 1 s)")
    row(grp, scn, "max over steps of abs(modal coordinate or velocity)", e(zmax), "== 0")


# ---- 2. head-on pair (tests/contact/test_pair.py) ----------------------------------------------------
def pair():
    grp = "body-body impact"

    def bodies(damping):
        return [box([-0.16, 0.0, 0.0], velocity=[1.5, 0, 0], friction=0.0, damping=damping),
                box([0.16, 0.03, 0.02], velocity=[-1.0, 0, 0], friction=0.0, damping=damping, density=500)]

    desc = ("two 0.2 m boxes (6 modes, E 1e5 Pa, 8 and 4 kg) head-on at +1.5 and -1.0 m/s, offset (0.03, "
            "0.02) m, frictionless, no gravity, constraint contact, dt 1 ms, 250 steps")
    sc = Scene.from_dict(scene(bodies([1e-4, 0.0]), ground=False, gravity=[0, 0, 0]))
    m = sc.masses
    P0 = (m[:, None] * sc.body_velocities).sum(axis=0)
    dP, touched = 0.0, 0
    for _ in range(250):
        sc.step()
        touched = max(touched, sc.contact_count)
        dP = max(dP, float(np.linalg.norm((m[:, None] * sc.body_velocities).sum(axis=0) - P0)))
    row(grp, desc + ", modal damping [1e-4, 0]",
        f"total linear momentum: max over steps of abs(P - P0) / abs(P0) ({touched} contacts at most)",
        e(dP / np.linalg.norm(P0)), "end: <= 1e-6 x sum m abs(v) (start + end)")

    sc = Scene.from_dict(scene(bodies([0.0, 0.0]), ground=False, gravity=[0, 0, 0]))
    E0 = total_energy(sc, potential=False)
    lowest, rise = E0, 0.0
    for _ in range(250):
        sc.step()
        E = total_energy(sc, potential=False)
        rise = max(rise, E - lowest)
        lowest = min(lowest, E)
    scn = desc + ", undamped modes"
    row(grp, scn, f"total energy (rigid + modal, E0 = {E0:.3g} J): largest rise above the lowest so far / E0",
        e(rise / E0), "<= 1e-9")
    row(grp, scn, "energy lost in the impact: (E_end - E0) / E0", f"{(total_energy(sc, False) - E0) / E0:.3g}",
        "< 0")
    row(grp, scn, f"final separating speed v1x - v0x [m/s] (approach 2.5; {sc.contact_count} contacts at the end)",
        f"{sc.body_velocities[1, 0] - sc.body_velocities[0, 0]:.3g}", "> 0.5, 0 contacts")


# ---- 3. ground: penetration, rest, rebound (tests/contact/test_ground.py, test_rest.py) -----------------
def ground():
    grp = "ground"
    # frictionless tilted drop, 3 s then 10 s at rest
    sc = Scene.from_dict(scene([box([0, 0, 0.4], orientation=[0.96, 0.2, 0.1, 0.0])], friction=0.0,
                               penetration_tolerance=TOL, dt=4e-3))
    pen = 0.0
    for _ in range(750):
        sc.step()
        pen = max(pen, penetration(sc))
    E = []
    for _ in range(2500):
        sc.step()
        E.append(total_energy(sc))
        pen = max(pen, penetration(sc))
    E = np.array(E)
    scn = "0.2 m box (6 modes, E 1e5 Pa), tilted, dropped from z = 0.4 m, frictionless, dt 4 ms, 3 s + 10 s at rest"
    row(grp, scn, "largest penetration at any step [m] vs the tolerance", f"{e(pen)} (tolerance {e(TOL)})",
        f"<= {e(TOL)}")
    mg = sc.masses[0] * G * 0.1
    row(grp, scn, "10 s at rest: max (E - E_first) / (m g 0.1 m); net change E_end - E_first [J]",
        f"{e(np.max(E - E[0]) / mg)}; {e(E[-1] - E[0])}", "<= 1e-6")
    row(grp, scn, "speed at the end [m/s]", e(float(np.linalg.norm(sc.body_velocities[0]))), "< 1e-3")

    # fast drop
    sc = Scene.from_dict(scene([box([0, 0, 0.13], velocity=[0, 0, -40.0])], friction=0.0,
                               penetration_tolerance=TOL, dt=1e-2))
    pen = 0.0
    for _ in range(30):
        sc.step()
        pen = max(pen, penetration(sc))
    scn = "0.2 m box 3 cm above the ground at 40 m/s down, dt 10 ms (crosses the ground in one step), 0.3 s"
    row(grp, scn, "largest penetration at any step [m] vs the tolerance", f"{e(pen)} (tolerance {e(TOL)})",
        f"<= {e(TOL)}")
    row(grp, scn, "centre height [m]; vertical velocity [m/s] at the end (it bounced)",
        f"{sc.body_positions[0, 2]:.3f}; {sc.body_velocities[0, 2]:+.2f}", "height > 0.09")


def rest():
    """test_rest.py: a box and a blob dropped 2 cm onto a mu = 0.5 ground, settle, 10 s at rest."""
    grp = "rest"
    DT, SETTLE = 4e-3, {"box": 2.0, "blob": 6.0}
    for which in ("box", "blob"):
        for model in ("clamped", "coulomb"):
            if which == "box":
                body = box([0, 0, 0], orientation=[0.96, 0.2, 0.1, 0.0], young=1e6)
                what = "0.2 m box (6 modes, E 1e6 Pa)"
            else:
                body = dict(shape="blob:0.3:2", embed=True, lattice=4, modes=12, young=2e5, poisson=0.4,
                            density=1000, damping=[1e-3, 1.0], orientation=[0.98, 0.1, 0.15, 0.0])
                what = "blob:0.3:2 in a 4-cell lattice (12 modes, E 2e5 Pa)"
            body["position"] = [0, 0, 1.0]
            probe = Scene.from_dict(scene([body], friction=0.5, friction_model=model, dt=DT))
            body["position"] = [0, 0, 1.0 - probe.min_ground_gap() + 0.02]
            sc = Scene.from_dict(scene([body], friction=0.5, friction_model=model, dt=DT))
            size = sc.bodies.bodies[0].size
            pen_drop = pen = 0.0
            for _ in range(round(SETTLE[which] / DT)):
                sc.step()
                pen_drop = max(pen_drop, penetration(sc))
            energy, speed = [], 0.0
            for _ in range(round(10.0 / DT)):
                sc.step()
                energy.append(total_energy(sc))
                speed = max(speed, np.linalg.norm(sc.body_velocities[0])
                            + 0.5 * size * np.linalg.norm(sc.body_angular_velocities[0]))
                pen = max(pen, penetration(sc))
            energy = np.array(energy)
            rise = float(np.max(energy - np.minimum.accumulate(energy)))
            scn = (f"{what}, tilted, dropped 2 cm onto a mu = 0.5 ground, {model} friction, dt 4 ms; "
                   f"{SETTLE[which]:g} s to settle, then 10 s")
            row(grp, scn, f"10 s at rest (E about {energy[0]:.3g} J): largest rise above the lowest so far; "
                "net change E_end - E_start [J]", f"{e(rise)}; {e(energy[-1] - energy[0])}", "rise <= 1e-12 J")
            row(grp, scn, "10 s at rest: fastest point abs(v) + abs(w) size/2 [m/s]", e(speed), "< 1e-4")
            tol = sc.world.penetration_tolerance
            row(grp, scn, "largest penetration [m]: drop and settling / 10 s at rest (tolerance: the "
                "scene default, 1e-3 size)", f"{e(pen_drop)} / {e(pen)} (tolerance {e(tol)})",
                f"at rest <= {e(tol)}")


def rebound():
    grp = "rebound"
    h = {}
    for name, young, damping in (("soft", 2e4, [1e-5, 0.0]), ("stiff", 2e6, [5e-3, 100.0])):
        sc = Scene.from_dict(scene([box([0, 0, 0.35], young=young, damping=damping, modes=20)], friction=0.0,
                                   penetration_tolerance=TOL))
        z = []
        for _ in range(700):
            sc.step()
            z.append(sc.body_positions[0, 2])
        z = np.array(z)
        hit = int(np.argmin(z[:400]))
        h[name] = float(z[hit:].max() - 0.1)
    scn = ("0.2 m box, 20 modes, dropped flat from z = 0.35 m (0.25 m fall), frictionless, dt 1 ms, 0.7 s: "
           "soft E 2e4 Pa damping [1e-5, 0] vs stiff E 2e6 Pa damping [5e-3, 100]")
    row(grp, scn, "rebound height of the bottom, soft / stiff [m]", f"{h['soft']:.4f} / {e(h['stiff'])}",
        "soft > 0.02, soft > 3 stiff")


# ---- 4. friction (tests/contact/test_ground.py) ------------------------------------------------------
def friction():
    grp = "friction"
    mu = 0.3
    for model in ("clamped", "coulomb"):
        sc = Scene.from_dict(scene([box([0, 0, 0.1001], velocity=[2.0, 0, 0], young=1e6)], friction=mu,
                                   friction_model=model, penetration_tolerance=TOL))
        v = []
        for _ in range(400):
            sc.step()
            v.append(sc.body_velocities[0, 0])
        v = np.array(v)
        t = 1e-3 * np.arange(1, 401)
        sel = (t > 0.1) & (t < 0.4)
        a = -np.polyfit(t[sel], v[sel], 1)[0]
        row(grp, f"0.2 m box (E 1e6 Pa) sliding at 2 m/s on a mu = 0.3 ground, {model} friction, dt 1 ms; "
            "fit of v(t) over 0.1-0.4 s", "deceleration [m/s^2]; (a - mu g) / (mu g)",
            f"{a:.4f}; {(a - mu * G) / (mu * G):+.2e}", "abs <= 0.02")

    mu = 0.5
    for frac, steps in ((0.8, 400), (1.3, 200)):
        theta = frac * np.arctan(mu)
        n = [-np.sin(theta), 0.0, np.cos(theta)]
        q = [np.cos(theta / 2), 0, -np.sin(theta / 2), 0]
        for model in ("clamped", "coulomb"):
            sc = Scene.from_dict(scene([box(list(0.1001 * np.array(n)), orientation=q, young=1e6)],
                                       ground=[dict(point=[0, 0, 0], normal=n, friction=mu)],
                                       friction_model=model, penetration_tolerance=TOL))
            p0 = sc.body_positions[0].copy()
            vmax = 0.0
            for _ in range(steps):
                sc.step()
                vmax = max(vmax, float(np.linalg.norm(sc.body_velocities[0])))
            slip = float(np.linalg.norm(sc.body_positions[0] - p0))
            vend = float(np.linalg.norm(sc.body_velocities[0]))
            scn = (f"0.2 m box (E 1e6 Pa) on a slope of {frac:g} atan(mu) = {np.degrees(theta):.1f} deg, mu = 0.5, "
                   f"{model} friction, dt 1 ms, {steps * 1e-3:g} s")
            if frac < 1:
                row(grp, scn, "displacement [m]; speed at the end / max over the run [m/s]",
                    f"{e(slip)}; {e(vend)} / {e(vmax)}", "displacement < 2e-3")
            else:
                free = 0.5 * G * (np.sin(theta) - mu * np.cos(theta)) * (steps * 1e-3) ** 2
                row(grp, scn, "displacement [m] (sliding block closed form g (sin - mu cos) t^2 / 2: "
                    f"{free:.4f}); speed at the end [m/s]", f"{slip:.4f}; {vend:.3f}", "displacement > 0.01")


# ---- 5. joints (tests/contact/test_joints.py) --------------------------------------------------------
def joints():
    sc = hanging_chain()
    size = sc.bodies.bodies[0].size
    worst = worst_joint_error(sc, 600)
    scn = ("two 0.2 m boxes (6 modes, E 1e5 Pa) in a chain of ball joints hanging from the world at a corner, "
           "swinging and spinning under gravity, dt 1 ms, 0.6 s")
    row("joints", scn, f"largest separation of joined points / body size ({size:.3g} m); speed at the end [m/s]",
        f"{e(worst / size)}; {np.linalg.norm(sc.body_velocities):.3g}", "<= 1e-6; > 0.1")


# ---- 6. penalty vs constraint (tests/contact/test_ground.py) -------------------------------------------
def penalty_vs_constraint():
    heights, speeds = {}, {}
    for mode in ("constraint", "penalty"):
        sc = Scene.from_dict(scene([box([0, 0, 0.1005], young=1e6)], contact=mode, friction=0.5,
                                   penalty_stiffness=2e5))
        sc.step(1500)
        heights[mode] = float(sc.body_positions[0, 2])
        speeds[mode] = float(np.linalg.norm(sc.body_velocities[0]))
        mass = float(sc.masses[0])
    scn = ("0.2 m box (E 1e6 Pa) released 0.5 mm above a mu = 0.5 ground, dt 1 ms, 1.5 s; penalty stiffness "
           "2e5 N/m per point")
    grp = "penalty vs constraint"
    row(grp, scn, "rest height of the centre, constraint / penalty [m]",
        f"{heights['constraint']:.6f} / {heights['penalty']:.6f}", "")
    row(grp, scn, f"difference constraint - penalty [m] (m g / (9 k) = {mass * G / (9 * 2e5):.2e})",
        e(heights["constraint"] - heights["penalty"]), "abs < 1e-4")
    row(grp, scn, "speed at the end, constraint / penalty [m/s]",
        f"{e(speeds['constraint'])} / {e(speeds['penalty'])}", "< 1e-2")


def _git(*args):
    try:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def table() -> str:
    out = ["| group | scene | quantity | measured | test bound |", "|---|---|---|---|---|"]
    last = None
    for grp, scn, *rest in ROWS:
        out.append("| " + " | ".join([grp, scn if scn != last else "(same)", *rest]) + " |")
        last = scn
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--readme", action="store_true", help="also write the table into benchmarks/README.md")
    args = ap.parse_args(argv)
    t_all = time.perf_counter()
    for name, fn in (("free flight", free_flight), ("pair", pair), ("ground", ground), ("rest", rest),
                     ("rebound", rebound), ("friction", friction), ("joints", joints),
                     ("penalty vs constraint", penalty_vs_constraint)):
        t0 = time.perf_counter()
        fn()
        TIMES[name] = time.perf_counter() - t0
        print(f"  {name}: {TIMES[name]:.1f} s", file=sys.stderr, flush=True)
    wall = time.perf_counter() - t_all
    commit = _git("rev-parse", "--short", "HEAD")
    dirty = _git("status", "--porcelain", "--", "src")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    tab = table()
    foot = (f"Total wall time {wall:.0f} s ({', '.join(f'{k} {v:.0f} s' for k, v in TIMES.items())}); "
            f"commit {commit}" + (" with uncommitted changes under src/" if dirty and dirty != "unknown" else "")
            + f"; numpy {np.__version__}, Python {sys.version.split()[0]}, {os.cpu_count()} CPUs, "
            f"load average {load:.1f} at the end.")
    print(tab)
    print()
    print(foot)
    if args.readme:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from readme_section import replace_section

        body = ("## Physics figures (`physics_figures.py`)\n\n"
                "Regenerate with `python benchmarks/physics_figures.py --readme` (about a minute). "
                "The scenes of the physics tests (tests/rigid/test_free_flight.py, tests/contact/test_pair.py, "
                "test_ground.py, test_rest.py, test_joints.py) with the tests' parameters; each row gives the "
                "value reached (extremes over every step of the run) next to the bound the test asserts. "
                "Constraint contact and the clamped friction model unless a row says otherwise.\n\n"
                f"{tab}\n\n{foot}\n")
        replace_section("physics", body)


if __name__ == "__main__":
    main()
