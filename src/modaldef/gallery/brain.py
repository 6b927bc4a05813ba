"""brain (paper figure 1): a folded, brain-like surface of ~18k vertices embedded in a coarse
tet lattice of ~300 nodes, held at its base and pushed by forces (drawn as arrows).

Physics numbers: the embedding reproduces affine fields exactly (each render vertex is a
barycentric combination of its lattice tet's nodes, so an affine displacement of the nodes is
the same affine map at the vertices); held forces settle to the modal static response
u = Phi Lambda^-1 Phi^T S^T f at the pushed points.
"""
from __future__ import annotations

import numpy as np

from ..runtime.points import Points
from . import shapes
from .common import Run, Timer, one_frame, precompute_timed, rec_from_frames

TITLE = "a folded brain (18k vertices) in a 300-node lattice, pushed by forces"
FIGURE = "1"
PUSH = 0.018          # the static displacement [m] of the most-pushed point the forces are scaled to


def build(quick: bool, timer: Timer):
    """The brain model, held on a small patch of its base (a brain stem)."""
    surf = shapes.brain(40, 54) if quick else shapes.brain()
    z0 = surf.vertices[:, 2].min()
    stem = (-0.04, -0.035, z0 - 0.05, 0.03, 0.035, z0 + 0.004)
    return [precompute_timed(timer, surf, embed=True, lattice=5 if quick else 7, modes=20 if quick else 40,
                             fix_box=[stem], young=1e5, poisson=0.45, density=1000)]


def push_points(model) -> tuple[np.ndarray, np.ndarray]:
    """Render vertex ids (3,) where the forces act and their unit directions (3, 3): into the
    left hemisphere, down on the crown, back on the frontal lobe."""
    v = model.render_vertices
    c = 0.5 * (v.min(axis=0) + v.max(axis=0))
    picks = [np.argmin(v[:, 1]), np.argmax(v[:, 2] - 2 * np.abs(v[:, 1] - c[1] + 0.03)),
             np.argmax(v[:, 0] - 2 * np.abs(v[:, 2] - c[2] - 0.01))]
    from ..export.video import vertex_normals

    n = vertex_normals(v, model.render_faces)[picks]
    return np.array(picks), -n


def force_profile(t: float, t_on: float, t_off: float) -> float:
    """0 -> 1 smoothly over [0, t_on], held to t_off, then 0 (released)."""
    if t >= t_off:
        return 0.0
    s = min(t / t_on, 1.0)
    return s * s * (3 - 2 * s)


def run(quick: bool) -> Run:
    from ..runtime.simulation import Simulation

    timer = Timer()
    (model,) = build(quick, timer)
    ids, dirs = push_points(model)
    pts = Points.vertices(ids)
    rows = pts.modal_rows(model)                                        # (9, n_modes)
    lam = np.asarray(model.eigenvalues)
    unit = rows @ ((rows.T @ dirs.ravel()) / lam)                      # static response to unit forces
    magnitude = PUSH / np.abs(unit).max()
    forces = magnitude * dirs                                           # (3, 3) [N]
    u_static = (rows @ ((rows.T @ forces.ravel()) / lam)).reshape(-1, 3)
    # damping: mass-proportional, 0.6 of critical on the lowest mode; every underdamped mode then
    # decays at the same rate 0.6 w1, so the push settles (to ~1e-4) within the hold
    w1 = float(np.sqrt(lam[0]))
    dt = 1e-3
    sim = Simulation(model, dt=dt, damping=(0.0, 1.2 * w1))
    t_on, t_off, t_end = (0.3, 1.2, 1.6) if quick else (0.4, 1.8, 2.6)
    held = sim.hold_force(pts, np.zeros((3, 3)))
    n_steps = int(round(t_end / dt))
    every = max(1, int(round(1 / (30 * dt))))
    rest_pts = model.render_vertices[ids]
    frames, times, arrows = [sim.surface_positions().copy()], [0.0], [np.full((3, 2, 3), np.nan)]
    settled = None
    step_timer = Timer()
    for k in range(n_steps):
        t = k * dt
        s = force_profile(t, t_on, t_off)
        held.set(s * forces)
        with step_timer:
            sim.step(1)
        if abs((k + 1) * dt - t_off) < 0.5 * dt:                        # the end of the hold
            settled = sim.point_positions(pts) - rest_pts
        if (k + 1) % every == 0 or k + 1 == n_steps:
            verts = sim.surface_positions().copy()
            frames.append(verts)
            times.append((k + 1) * dt)
            tip = verts[ids]
            arrows.append(np.stack([tip - 0.05 * s * dirs, tip], axis=1) if s > 0 else np.full((3, 2, 3), np.nan))
    rec = rec_from_frames(times, [frames], [model.render_faces], [model.mass],
                          [((0, 0, model.render_vertices[:, 2].min() - 0.002), (0, 0, 1))], arrows=arrows)
    # affine fields: an affine displacement of the lattice nodes, seen at the render vertices
    rng = np.random.default_rng(0)
    A, b = 0.05 * rng.normal(size=(3, 3)), 0.01 * rng.normal(size=3)
    u_nodes = model.rest_positions @ A.T + b
    u_verts = (model.render_matrix() @ u_nodes.ravel()).reshape(-1, 3)
    affine_err = np.abs(u_verts - (model.render_vertices @ A.T + b)).max() / np.abs(u_nodes).max()
    # the still: the deformed brain in front, the rest shape behind it (as in the paper)
    i = int(np.argmin(np.abs(np.asarray(times) - t_off + 2 * dt)))
    extent = np.ptp(model.render_vertices, axis=0)
    rest_copy = (model.render_vertices + [0.6 * extent[0], 1.6 * extent[1], 0], model.render_faces)
    picture = one_frame(rec, i, copies=[rest_copy])
    c = 0.5 * (model.render_vertices.min(axis=0) + model.render_vertices.max(axis=0))
    cam = {"position": list(c + np.array([-0.32, -0.36, 0.2])), "target": list(c + [0.05, 0.06, -0.01]), "fov": 40}
    pink = [0.88, 0.62, 0.62]
    spec = {"body": [{"color": pink}, {"color": [0.75, 0.68, 0.68]}], "caption": "brain (figure 1)", "camera": cam}
    physics = {
        "affine_error_rel": float(affine_err),
        "force_n": float(np.linalg.norm(forces, axis=1).max()),
        "static_displacement_m": float(np.abs(u_static).max()),
        "settled_displacement_m": float(np.abs(settled).max()),
        "force_response_error_rel": float(np.abs(settled - u_static).max() / np.abs(u_static).max()),
        "lowest_frequency_hz": float(model.frequencies_hz[0]),
        "render_vertices_per_node": model.n_render_vertices / model.n_nodes,
    }
    video = {"body": [{"color": pink}], "camera": {"position": cam["position"], "target": list(c)}}
    return Run(models=[model], rec=rec, picture=picture, spec=video, precompute_s=timer.seconds, n_steps=n_steps,
               step_s=step_timer.seconds, physics=physics, dt=dt,
               notes="held forces pushing three points, then released", picture_spec=spec)


def view_scene(quick: bool) -> dict:
    """The brain on its stem as a scene, gravity off: poke it, pull it, pin it."""
    (model,) = build(quick, Timer())
    w1 = float(np.sqrt(model.eigenvalues[0]))
    z0 = float(model.render_vertices[:, 2].min())
    return {"title": TITLE, "dt": 1e-3, "gravity": [0, 0, 0], "ground": [{"point": [0, 0, z0 - 0.002]}],
            "body": [{"model": model, "name": "brain", "damping": [0.0, 1.2 * w1]}]}
