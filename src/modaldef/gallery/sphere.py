"""sphere (the paper's video, Table 1): two soft balls thrown at each other, colliding in the
air, then falling and bouncing on the ground.

Physics numbers: through the mid-air collision the horizontal momentum is kept and the vertical
momentum changes by exactly gravity's impulse M g t (contact impulses are equal and opposite),
to round-off; the total energy never rises above its start.
"""
from __future__ import annotations

import numpy as np

from .common import Run, Timer, one_frame, precompute_timed, record_scene

TITLE = "two soft balls colliding in the air, then bouncing"
FIGURE = "video"
R = 0.1


def build(quick: bool, timer: Timer):
    """Two balls of the same mesh, one denser (their models differ only in density)."""
    n = 3 if quick else 4                            # 4 cells across: 125 nodes (the paper's: 80)
    modes = 12 if quick else 40
    a = precompute_timed(timer, f"sphere:{R}:{n}", modes=modes, young=2e5, poisson=0.4, density=600, damping=(5e-4, 0.2))
    b = precompute_timed(timer, f"sphere:{R}:{n}", modes=modes, young=2e5, poisson=0.4, density=900, damping=(5e-4, 0.2))
    return [a, b]


BODIES = [{"position": [-0.45, 0.0, 0.6], "velocity": [1.6, 0.0, 2.0], "angular_velocity": [0, 4.0, 0]},
          {"position": [0.45, 0.04, 0.62], "velocity": [-1.6, 0.0, 2.0]}]


def run(quick: bool) -> Run:
    from ..runtime.scene import Scene

    timer = Timer()
    models = build(quick, timer)
    dt = 1e-3
    scene = Scene.from_models(models, dt=dt, gravity=[0, 0, -9.81], ground=[{"point": [0, 0, 0]}], body=BODIES)
    m = scene.masses
    p0 = (m[:, None] * scene.body_velocities).sum(axis=0)
    g = 9.81
    t_end = 1.0 if quick else 1.5
    n_steps = int(round(t_end / dt))
    p_err, collided, energy, aloft = [0.0], [False], [], [True]
    e0 = float(scene.energy())

    def after(s, k):
        energy.append(float(s.energy()))
        aloft[0] = aloft[0] and s.min_ground_gap() > 0.02
        if aloft[0]:
            p = (m[:, None] * s.body_velocities).sum(axis=0)
            expect = p0 - [0, 0, m.sum() * g * s.time]
            p_err[0] = max(p_err[0], float(np.abs(p - expect).max()))
            collided[0] = collided[0] or bool(s.body_velocities[0, 0] < 0)

    rec, seconds = record_scene(scene, n_steps, int(round(1 / (30 * dt))), after=after)
    vx = rec["body_velocities"][:, :, 0]
    hit = int(np.argmax(vx[:, 0] < 0)) if np.any(vx[:, 0] < 0) else 0
    picture = one_frame(rec, max(hit - 1, 0))
    colours = [{"color": [0.85, 0.42, 0.30]}, {"color": [0.30, 0.55, 0.85]}]
    spec = {"body": colours, "caption": "sphere"}             # the video frames the balls' whole paths
    still = {**spec, "camera": {"position": [0.3, -1.5, 1.0], "target": [0.0, 0.0, 0.45]}}
    momentum_scale = float(np.abs(m[:, None] * np.array([b["velocity"] for b in BODIES])).max())
    physics = {"momentum_error_max_ns": p_err[0], "momentum_scale_ns": momentum_scale, "collided": collided[0],
               "vx_after_collision": [float(v) for v in vx[min(hit + 2, len(vx) - 1)]],
               "energy_start_j": e0, "energy_max_j": float(max(energy)), "energy_end_j": energy[-1]}
    return Run(models=models, rec=rec, picture=picture, spec=spec, precompute_s=timer.seconds, n_steps=n_steps,
               step_s=seconds, physics=physics, dt=dt, notes="two free balls, constraint contact",
               picture_spec=still)


def view_scene(quick: bool) -> dict:
    models = build(quick, Timer())
    return {"title": TITLE, "dt": 1e-3, "ground": [{"point": [0, 0, 0]}],
            "body": [{"model": mm, **b} for mm, b in zip(models, BODIES)]}
