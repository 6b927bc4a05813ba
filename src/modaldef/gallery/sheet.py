"""sheet (paper figure 6): a thin sheet clamped along one edge, its two free corners lifted by
position constraints along smooth paths (one up, one down: a twist), then
released to ring down.

The physics number: after every step the dragged corners are at their targets to round-off
(the paper solves the constraint for the step's end state, section 3.3).
"""
from __future__ import annotations

import numpy as np

from ..runtime.points import Points
from .common import Run, Timer, node_nearest, one_frame, precompute_timed, rec_from_frames

TITLE = "a sheet clamped on one edge, its corners dragged by constraints"
FIGURE = "6"
LX, LY, T = 0.8, 0.4, 0.01


def build(quick: bool, timer: Timer):
    """The clamped sheet (one ModalModel)."""
    nx, ny = (7, 3) if quick else (13, 6)                  # 13 x 6 cells: 196 nodes, the paper's 195
    return [precompute_timed(timer, f"sheet:{LX},{LY},{T}:{nx},{ny}", fix_box=[(-1, -1, -1, 1e-6, 1, 1)],
                             modes=12 if quick else 20, young=2e6, poisson=0.35, density=800,
                             damping=(2e-4, 1.0))]


def corner_path(t: np.ndarray) -> np.ndarray:
    """(len(t), 2, 3) offsets of the two dragged corners from rest at times t [s]: a smooth
    lift of one corner by 0.22 m and a drop of the other by 0.12 m (a twist) from t = 0 to 1 s,
    then held."""
    s = np.clip(np.asarray(t, float), 0, 1)
    e = s * s * (3 - 2 * s)                                 # smoothstep: no jump in velocity
    # out of the plane only: a linear model turns in-plane pulls into stretching (kN), lifts into bending
    lift = np.stack([0 * e, 0 * e, 0.22 * e], axis=-1)
    twist = np.stack([0 * e, 0 * e, -0.12 * e], axis=-1)
    return np.stack([lift, twist], axis=1)


def run(quick: bool) -> Run:
    from ..runtime.simulation import Simulation

    timer = Timer()
    (model,) = build(quick, timer)
    dt = 1e-3 if quick else 5e-4
    sim = Simulation(model, dt=dt)
    corners = [node_nearest(model, (LX, 0, T)), node_nearest(model, (LX, LY, T))]
    pts = Points.nodes(corners)
    rest = model.rest_positions[corners]
    drag = sim.drag(pts, rest)
    t_drag, t_end = 1.2, (1.4 if quick else 2.0)
    n_steps = int(round(t_end / dt))
    every = max(1, int(round(1 / (30 * dt))))
    frames, times, markers = [sim.surface_positions().copy()], [0.0], [rest.copy()]
    max_err, travel, max_force = 0.0, 0.0, 0.0
    step_timer = Timer()
    for k in range(n_steps):
        t1 = (k + 1) * dt
        if t1 <= t_drag + 0.5 * dt:
            target = rest + corner_path(np.array([t1]))[0]
            drag.move(target)
        elif drag is not None:
            drag.release()
            drag = None
        with step_timer:
            sim.step(1)
        if drag is not None:
            got = sim.point_positions(pts)
            max_err = max(max_err, float(np.abs(got - target).max()))
            travel = max(travel, float(np.linalg.norm(target - rest, axis=1).max()))
            max_force = max(max_force, float(np.linalg.norm(drag.force, axis=1).max()))
        if (k + 1) % every == 0 or k + 1 == n_steps:
            frames.append(sim.surface_positions().copy())
            times.append(t1)
            markers.append(target.copy() if drag is not None else np.full((2, 3), np.nan))
    ground = [((0, 0, -0.25), (0, 0, 1))]
    rec = rec_from_frames(times, [frames], [model.render_faces], [model.mass], ground, markers=markers)
    # the still: the rest sheet beside the dragged one (just before the release)
    i = int(np.argmin(np.abs(np.asarray(times) - (t_drag - 0.1))))
    rest_copy = (model.render_vertices + [0, -1.4 * LY, 0], model.render_faces)
    picture = one_frame(rec, i, copies=[rest_copy])
    spec = {"body": [{"color": [0.30, 0.55, 0.85]}, {"color": [0.55, 0.60, 0.70]}], "caption": "sheet (figure 6)"}
    physics = {"constraint_error_max_m": max_err, "corner_travel_m": travel, "constraint_force_max_n": max_force,
               "drag_seconds": t_drag}
    return Run(models=[model], rec=rec, picture=picture, spec=spec, precompute_s=timer.seconds, n_steps=n_steps,
               step_s=step_timer.seconds, physics=physics, dt=dt,
               notes="two corners dragged by exact position constraints, then released")


def view_scene(quick: bool) -> dict:
    """The example as a scene (TOML layout; models in memory): the same drag as a scripted path."""
    (model,) = build(quick, Timer())
    ts = np.linspace(0, 1, 6)
    drags = []
    for c, p0 in enumerate([(LX, 0, T), (LX, LY, T)]):
        path = np.asarray(p0) + corner_path(ts)[:, c]
        drags.append({"body": 0, "point": list(p0), "path": [[float(t), *map(float, q)] for t, q in zip(ts, path)],
                      "release": 1.2})
    return {"title": TITLE, "dt": 1e-3, "gravity": [0, 0, 0], "ground": [{"point": [0, 0, -0.25]}],
            "body": [{"model": model, "name": "sheet"}], "drag": drags}
