"""bunny (paper figure 8): a bunny-class object dropped on the ground plane, squashing on
impact and bouncing back up.

The paper used the Stanford bunny, whose terms forbid commercial use; this is Spot the cow
(Keenan Crane, public domain; gallery/data/SPOT.txt), embedded in a coarse lattice.  Contact is
the constraint kind (no restitution coefficient): a rigid body would stop dead on landing, so the
rebound comes from the elastic modes alone, squashed by the impact and springing back.

Physics numbers: the rebound height (apex of the centre of mass over its height at touch-down,
as a fraction of the drop), the squash (how far the centre of mass sinks below its touch-down
height: a rigid body landing upright could not), the contact duration (first touch to
lift-off) against the half period pi / w of the lowest elastic mode, and the energy (never above
the initial one).
"""
from __future__ import annotations

from importlib import resources

import numpy as np

from .common import Run, Timer, precompute_timed, rec_from_frames, record_scene

TITLE = "Spot (a public-domain cow, for the Stanford bunny) bouncing off the ground"
FIGURE = "8"
HEIGHT = 0.3          # [m] Spot's standing height
DROP = 0.25           # [m] the centre of mass starts this far above its height at touch-down


def spot_surface():
    """Spot as a SurfaceMesh, z up, feet on z = 0, HEIGHT tall, facing -x."""
    from ..mesh.io import read_mesh
    from ..mesh.types import SurfaceMesh

    with resources.as_file(resources.files(__package__) / "data" / "spot.obj") as path:
        m = read_mesh(path)
    v = np.asarray(m.vertices, float)[:, [2, 0, 1]]            # (z, x, y) -> (x, y, z): z up, a rotation
    v -= [0.5 * (v[:, 0].min() + v[:, 0].max()), 0.5 * (v[:, 1].min() + v[:, 1].max()), v[:, 2].min()]
    v *= HEIGHT / v[:, 2].max()
    # (extra keeps the texture coordinates per face corner: a rotation and a scale do not move them)
    return SurfaceMesh(v, np.asarray(m.faces), source="spot (Keenan Crane, public domain)", extra=dict(m.extra))


def build(quick: bool, timer: Timer, modes: int | None = None):
    """Spot embedded in a lattice: a free body."""
    return [precompute_timed(timer, spot_surface(), embed=True, lattice=6 if quick else 10,
                             modes=(12 if quick else 32) if modes is None else modes,
                             young=8e4, poisson=0.4, density=1000, damping=(2e-4, 0.2))]


def _scene(model, dt: float):
    from ..runtime.scene import Scene

    com = np.asarray(model.center_of_mass, float)
    # the body's lowest point touches z = 0 when its centre of mass is at height com_z - min z
    touch = com[2] - model.render_vertices[:, 2].min()
    return Scene.from_models([model], dt=dt, gravity=[0, 0, -9.81], ground=[{"point": [0, 0, 0], "friction": 0.6}],
                             body=[{"position": [0.0, 0.0, touch + DROP], "color": [0.92, 0.92, 0.90]}]), touch


def bounce(model, dt: float, t_end: float, every: int = 1):
    """Drop `model` and measure the first bounce: (recording, step seconds, n_steps, numbers)."""
    scene, touch = _scene(model, dt)
    n_steps = int(round(t_end / dt))
    z, contacts, energy = [], [], []

    def after(s, k):
        z.append(float(s.body_positions[0, 2]))
        contacts.append(int(s.contact_count))
        energy.append(float(s.energy()))

    e0 = float(scene.energy())
    rec, seconds = record_scene(scene, n_steps, every, after=after)
    z, contacts = np.array(z), np.array(contacts)
    touching = np.flatnonzero(contacts > 0)
    out = {"drop_m": DROP, "touchdown_com_m": touch, "energy_start_j": e0, "energy_max_j": float(max(energy))}
    if len(touching):
        i0 = int(touching[0])
        free = np.flatnonzero(contacts[i0:] == 0)
        if len(free):
            i1 = i0 + int(free[0])
            back = np.flatnonzero(contacts[i1:] > 0)
            i2 = i1 + int(back[0]) if len(back) else len(z)
            apex = float(z[i1:i2].max())
            out.update(contact_duration_s=(i1 - i0) * dt, rebound_height_m=apex - touch,
                       rebound_ratio=(apex - touch) / DROP, flight_complete=bool(len(back) or z[-1] < apex))
        out["touchdown_time_s"] = (i0 + 1) * dt
        out["min_com_m"] = float(z[i0:].min())
        out["squash_m"] = touch - out["min_com_m"]      # how far the centre sank below its touch-down height
    return rec, seconds, n_steps, out


def run(quick: bool) -> Run:
    timer = Timer()
    (model,) = build(quick, timer)
    dt = 1e-3
    rec, seconds, n_steps, out = bounce(model, dt, 1.1 if quick else 1.8, every=int(round(1 / (30 * dt))))
    out["lowest_frequency_hz"] = float(model.frequencies_hz[0])
    out["half_period_lowest_s"] = float(np.pi / np.sqrt(model.eigenvalues[0]))
    # the still, a sequence as in the paper: falling, squashed on impact, at the top of the rebound
    t = rec["time"]
    V = rec["vertices_0"]
    squash = int(np.argmin([np.ptp(v[:, 2]) for v in V]))
    after = np.flatnonzero(t > t[squash] + 0.05)
    apex = int(after[np.argmax(rec["body_positions"][after, 0, 2])]) if len(after) else len(t) - 1
    falling = int(np.argmin(np.abs(t - 0.5 * out.get("touchdown_time_s", 0.2))))
    seq = [V[falling] + [-0.45, 0, 0], V[squash], V[apex] + [0.45, 0, 0]]
    picture = rec_from_frames([t[squash]], [[v] for v in seq], [rec["faces_0"]] * 3, [model.mass] * 3,
                              [((0, 0, 0), (0, 0, 1))])
    cream = [0.92, 0.90, 0.86]
    spec = {"body": [{"color": cream}], "caption": "bunny: Spot bouncing (figure 8)",
            "camera": {"position": [0.25, -1.3, 0.5], "target": [0.0, 0.0, 0.2]}}
    still = {"body": [{"color": cream}] * 3, "caption": "bunny (figure 8): Spot falls, squashes, rebounds",
             "camera": {"position": [0.1, -1.45, 0.45], "target": [0.0, 0.0, 0.17]}}
    return Run(models=[model], rec=rec, picture=picture, spec=spec, precompute_s=timer.seconds, n_steps=n_steps,
               step_s=seconds, physics=out, dt=dt,
               notes="Spot the cow (public domain) stands in for the Stanford bunny; constraint contact",
               picture_spec=still)


def view_scene(quick: bool) -> dict:
    """Spot above the ground: it drops and bounces; grab and throw it again."""
    (model,) = build(quick, Timer())
    com = np.asarray(model.center_of_mass, float)
    touch = com[2] - model.render_vertices[:, 2].min()
    return {"title": TITLE, "dt": 1e-3, "ground": [{"point": [0, 0, 0], "friction": 0.6}],
            "body": [{"model": model, "name": "spot", "position": [0.0, 0.0, touch + DROP]}]}
