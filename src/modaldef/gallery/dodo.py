"""dodo (paper figure 5): a bird built as a polygon soup (separate, intersecting pieces, open
feather fans sharing one vertex: non-manifold), embedded in a lattice, with legs and beak of a
stiffer material than the body; a ball is thrown at it and both land on the ground.

Physics numbers: the local stiffness of each part.  With the body's centre held, a unit force at
the beak tip (and one at a foot, and one on the back) is solved on the full FEM stiffness K;
the part's own bending (its middle point's departure from the line through its ends) is
compared with that of the same lattice made of the body's material throughout: the stiff parts
bend far less, the body as much as before.
"""
from __future__ import annotations

import numpy as np

from ..runtime.points import Points
from . import shapes
from .common import Run, Timer, one_frame, precompute_timed, record_scene

TITLE = "a polygon-soup dodo with stiff legs and beak, hit by a ball"
FIGURE = "5"
BODY_YOUNG, STIFF_YOUNG = 6e4, 2.4e6          # [Pa]: the body, and the legs and beak (40 x)


def materials(stiff: bool = True) -> dict:
    """The materials spec (the --materials TOML layout): a soft default, stiff beak and legs."""
    spec = {"default": {"young": BODY_YOUNG, "poisson": 0.4, "density": 900}}
    if stiff:
        spec["region"] = [{"box": list(shapes.DODO_BEAK_BOX), "young": STIFF_YOUNG},
                          {"box": list(shapes.DODO_LEGS_BOX), "young": STIFF_YOUNG}]
    return spec


def build(quick: bool, timer: Timer, stiff: bool = True):
    """[dodo (free, embedded soup), ball (free)]."""
    surf = shapes.dodo(1 if quick else 2)
    lattice = 9 if quick else 12
    dodo = precompute_timed(timer, surf, embed=True, lattice=lattice, modes=16 if quick else 40,
                            materials=materials(stiff), damping=(1e-3, 0.5))
    if not stiff:
        return [dodo]
    ball = precompute_timed(timer, "sphere:0.06:3" if quick else "sphere:0.06:4", modes=8 if quick else 20,
                            young=3e5, poisson=0.4, density=500, damping=(1e-3, 0.5))
    return [dodo, ball]


# (loaded point, three points along the part, force direction): the beak tip pushed down, a
# foot pushed forward, the back pushed down; the part's bending is its middle point's departure
# from the line through its ends, which no rigid motion of the part (a soft neck turning it) changes
PROBES = {
    "beak": ((0.33, 0.0, 0.34), ((0.21, 0.0, 0.357), (0.26, 0.0, 0.35), (0.31, 0.0, 0.343)), (0, 0, -1.0)),
    "leg": ((0.03, 0.06, 0.01), ((0.001, 0.06, 0.14), (0.005, 0.06, 0.09), (0.008, 0.06, 0.04)), (1.0, 0, 0)),
    "body": ((-0.05, 0.0, 0.35), ((-0.13, 0.0, 0.3), (-0.05, 0.0, 0.35), (0.03, 0.0, 0.35)), (0, 0, -1.0)),
}


def local_compliance(model) -> dict:
    """For each probe: the bending of the part [m/N] (its middle point's displacement relative
    to the mean of its ends, along the force) under a unit force at the loaded point, solved on
    the full K with the nodes of the tet at the body's centre fixed."""
    import scipy.sparse.linalg as spla

    from ..mesh.embedding import locate_points

    K = model.stiffness_matrix().tocsc()
    centre = np.array([0.0, 0.0, 0.24])
    cen = model.rest_positions[model.tets].mean(axis=1)
    held = model.tets[np.argmin(np.linalg.norm(cen - centre, axis=1))]
    free = np.setdiff1d(np.arange(3 * model.n_nodes), (3 * held[:, None] + np.arange(3)).ravel())
    solve = spla.factorized(K[free][:, free])
    out = {}
    for name, (p, line, d) in PROBES.items():
        d = np.asarray(d, float)
        tet, bary = locate_points(model.rest_positions, model.tets, np.array([p, *line], float))
        pts = Points.embedded(tet, bary)                              # material points, in the lattice
        S = pts.matrix(model)                                         # (12, 3 n_nodes)
        f = S[:3].T @ d
        u = np.zeros(3 * model.n_nodes)
        u[free] = solve(f[free])
        disp = (S @ u).reshape(4, 3)
        out[name] = float(abs((disp[2] - 0.5 * (disp[1] + disp[3])) @ d))
    return out


def _scene(models, dt: float):
    from ..runtime.scene import Scene

    dodo, ball = models
    lift = 0.002 - dodo.render_vertices[:, 2].min()
    return Scene.from_models(models, dt=dt, gravity=[0, 0, -9.81], ground=[{"point": [0, 0, 0], "friction": 0.8}],
                             body=[{"position": list(np.asarray(dodo.center_of_mass) + [0, 0, lift])},
                                   {"position": [0.75, 0.02, 0.34], "velocity": [-3.4, 0.0, 1.2]}])


def run(quick: bool) -> Run:
    timer = Timer()
    models = build(quick, timer)
    (uniform,) = build(quick, Timer(), stiff=False)          # the comparison: not part of the example's time
    stiff, soft = local_compliance(models[0]), local_compliance(uniform)
    dt = 1e-3
    scene = _scene(models, dt)
    t_end = 0.8 if quick else 1.6
    n_steps = int(round(t_end / dt))
    gaps, ball_vx = [], []

    def after(s, k):
        gaps.append(s.min_ground_gap())
        ball_vx.append(float(s.body_velocities[1, 0]))

    vx0 = float(scene.body_velocities[1, 0])
    rec, seconds = record_scene(scene, n_steps, int(round(1 / (30 * dt))), after=after)
    spec = {"body": [{"color": [0.55, 0.50, 0.62]}, {"color": [0.90, 0.70, 0.25]}], "caption": "dodo (figure 5)",
            "camera": {"position": [0.35, -1.35, 0.75]}}
    hit = int(np.argmax(rec["body_velocities"][:, 0, 0] < -0.05)) if np.any(rec["body_velocities"][:, 0, 0] < -0.05) else len(rec["time"]) // 2
    picture = one_frame(rec, min(hit + 3, len(rec["time"]) - 1))
    young = np.unique(models[0].tet_young)
    physics = {
        "young_pa": [float(y) for y in young],
        "stiff_tets": int(np.sum(models[0].tet_young > BODY_YOUNG)),
        "soup_vertices": int(shapes.dodo(1 if quick else 2).vertices.shape[0]),
        **{f"{k}_compliance_m_per_n": stiff[k] for k in stiff},
        **{f"{k}_compliance_ratio": stiff[k] / soft[k] for k in stiff},
        "ball_vx_before": vx0, "ball_vx_min_after": float(min(ball_vx)), "ball_vx_end": ball_vx[-1],
        "dodo_vx_min": float(rec["body_velocities"][:, 0, 0].min()),
        "min_ground_gap_m": float(min(gaps)),
    }
    return Run(models=models, rec=rec, picture=picture, spec=spec, precompute_s=timer.seconds, n_steps=n_steps,
               step_s=seconds, physics=physics, dt=dt,
               notes="polygon soup embedded; beak and legs 40x stiffer than the body")


def view_scene(quick: bool) -> dict:
    """The dodo standing, and the ball thrown at it."""
    models = build(quick, Timer())
    dodo = models[0]
    lift = 0.002 - dodo.render_vertices[:, 2].min()
    return {"title": TITLE, "dt": 1e-3, "ground": [{"point": [0, 0, 0], "friction": 0.8}],
            "body": [{"model": dodo, "name": "dodo", "position": list(np.asarray(dodo.center_of_mass) + [0, 0, lift])},
                     {"model": models[1], "name": "ball", "position": [0.75, 0.02, 0.34], "velocity": [-3.4, 0.0, 1.2]}]}
