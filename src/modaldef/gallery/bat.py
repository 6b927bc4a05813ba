"""bat (the paper's video, Table 1): a bat with thin membrane wings (open single sheets in a
polygon soup, embedded in a lattice), its torso anchored, flapped by dragging the wing tips up
and down with position constraints, then let go to ring down.

Physics number: the work the constraints do equals the energy the wings hold.  Undamped, a
force held over a step changes an exact oscillator's energy by exactly g . (q1 - q0), so the sum
over steps of each tip force times its point's displacement is the modal energy, to round-off.
"""
from __future__ import annotations

import numpy as np

from ..runtime.points import Points
from . import shapes
from .common import Run, Timer, one_frame, precompute_timed, rec_from_frames

TITLE = "a bat with thin wings, its torso held, flapped by constraints on the wing tips"
FIGURE = "video"
FLAP_HZ, FLAP_M = 1.6, 0.09        # flapping frequency [Hz] and tip amplitude [m]
TORSO_BOX = (-1, -0.045, -1, 1, 0.045, 1)


def build(quick: bool, timer: Timer):
    """The bat, anchored at its torso (the lattice nodes within 4.5 cm of the mid-plane)."""
    return [precompute_timed(timer, shapes.bat(1 if quick else 2), embed=True, lattice=10 if quick else 14,
                             modes=12 if quick else 20, fix_box=[TORSO_BOX], young=4e5, poisson=0.4, density=400,
                             damping=(0.0, 0.0))]


def tips(model) -> np.ndarray:
    """Render vertex ids (2,) of the two wing tips (the leading edge's outer ends)."""
    v = model.render_vertices
    return np.array([np.argmin(v[:, 1] - 0.1 * v[:, 0]), np.argmax(v[:, 1] + 0.1 * v[:, 0])])


def flap(t: float) -> float:
    """Tip height [m] at time t [s]: a sine whose amplitude ramps in over its first period."""
    ramp = min(t * FLAP_HZ, 1.0)
    return FLAP_M * ramp * np.sin(2 * np.pi * FLAP_HZ * t)


def run(quick: bool) -> Run:
    from ..runtime.simulation import Simulation

    timer = Timer()
    (model,) = build(quick, timer)
    dt = 1e-3
    sim = Simulation(model, dt=dt, damping=(0.0, 0.0))
    ids = tips(model)
    pts = Points.vertices(ids)
    rest = model.render_vertices[ids]
    drag = sim.drag(pts, rest)
    t_flap = (1.0 if quick else 2.0) / FLAP_HZ * 2            # two (quick) or four flaps
    t_end = t_flap + (0.4 if quick else 1.0)
    n_steps = int(round(t_end / dt))
    every = max(1, int(round(1 / (30 * dt))))
    frames, times, markers = [sim.surface_positions().copy()], [0.0], [rest.copy()]
    work, work_err, err = 0.0, 0.0, 0.0
    step_timer = Timer()
    for k in range(n_steps):
        t1 = (k + 1) * dt
        if drag is not None and t1 > t_flap + 0.5 * dt:
            drag.release()
            drag = None
            sim.damping = (2e-3, 1.0)                         # let go: ring down
        before = sim.point_positions(pts)
        if drag is not None:
            target = rest + [0, 0, flap(t1)]
            drag.move(target)
        with step_timer:
            sim.step(1)
        if drag is not None:
            after = sim.point_positions(pts)
            work += float(np.sum(drag.force * (after - before)))
            work_err = max(work_err, abs(work - sim.energy()))
            err = max(err, float(np.abs(after - target).max()))
        if (k + 1) % every == 0 or k + 1 == n_steps:
            frames.append(sim.surface_positions().copy())
            times.append(t1)
            markers.append(target.copy() if drag is not None else np.full((2, 3), np.nan))
    ground = [((0, 0, -0.25), (0, 0, 1))]
    rec = rec_from_frames(times, [frames], [model.render_faces], [model.mass], ground, markers=markers)
    up = int(np.argmax([m[0, 2] if np.isfinite(m[0, 2]) else -1 for m in markers]))
    picture = one_frame(rec, up)
    spec = {"body": [{"color": [0.42, 0.36, 0.40]}], "caption": "bat", "camera": {"position": [0.42, -0.62, 0.32], "target": [0.0, 0.0, 0.0]}}
    physics = {"work_j": work, "energy_error_max_j": work_err, "constraint_error_max_m": err,
               "flap_hz": FLAP_HZ, "flap_m": FLAP_M, "lowest_frequency_hz": float(model.frequencies_hz[0])}
    return Run(models=[model], rec=rec, picture=picture, spec=spec, precompute_s=timer.seconds, n_steps=n_steps,
               step_s=step_timer.seconds, physics=physics, dt=dt,
               notes="wing tips dragged by position constraints, undamped while flapping")


def view_scene(quick: bool) -> dict:
    """The bat with its torso held: grab a wing and flap it."""
    (model,) = build(quick, Timer())
    return {"title": TITLE, "dt": 1e-3, "gravity": [0, 0, 0], "ground": [{"point": [0, 0, -0.25]}],
            "body": [{"model": model, "name": "bat", "damping": [2e-3, 1.0]}]}
