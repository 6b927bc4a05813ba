"""bar (paper figure 2): a clamped bar in its second transverse bending mode at growing amplitude.

The mode is driven at resonance (an undamped oscillator forced at its own frequency grows
linearly: q(t) = F0 / (2 w^2) (sin wt - wt cos wt)), so the video sweeps from small, correct
looking motion to large amplitudes where the linear model's distortion shows: points move
along straight lines, so the bent bar lengthens (by (1/2) int w'^2 dx to first order: four
times as much at twice the amplitude) instead of keeping its length.
"""
from __future__ import annotations

import numpy as np

from .common import Run, Timer, one_frame, precompute_timed, rec_from_frames

TITLE = "a bar in its second transverse mode at growing amplitude (linear distortion)"
FIGURE = "2"
L, W, H = 1.0, 0.12, 0.06
TIP_DEFLECTION = 0.3 * L          # the largest transverse displacement reached [m]


def build(quick: bool, timer: Timer):
    """The bar clamped at x = 0 (thin along z, so z bending is its lowest family)."""
    n = (12, 2, 2) if quick else (24, 4, 2)
    return [precompute_timed(timer, f"box:{L},{W},{H}:{n[0]},{n[1]},{n[2]}", fix_box=[(-1, -1, -1, 1e-6, 1, 1)],
                             modes=8 if quick else 16, young=1e6, poisson=0.3, density=1000, damping=(0.0, 0.0))]


def z_bending_modes(model) -> np.ndarray:
    """Indices of the modes whose displacement is mostly along z (transverse), lowest first."""
    phi = model.modes.reshape(model.n_nodes, 3, -1)
    share = (phi[:, 2] ** 2).sum(axis=0) / (phi ** 2).sum(axis=(0, 1))
    return np.flatnonzero(share > 0.9)


def centreline(model) -> np.ndarray:
    """Node ids on the bar's axis (y = W/2, z = H/2), ordered along x."""
    p = model.rest_positions
    on = np.flatnonzero((np.abs(p[:, 1] - W / 2) < 1e-9) & (np.abs(p[:, 2] - H / 2) < 1e-9))
    return on[np.argsort(p[on, 0])]


def lengthening(model, mode: int, q: float) -> float:
    """Relative change of the axis length when mode `mode` has amplitude q, averaged over +q and
    -q (the mode's small axial part changes the length to first order in q, one way for each sign)."""
    ids = centreline(model)
    out = 0.0
    for sign in (1.0, -1.0):
        x = model.rest_positions[ids] + sign * q * model.modes[:, mode].reshape(-1, 3)[ids]
        out += 0.5 * (np.linalg.norm(np.diff(x, axis=0), axis=1).sum() / L - 1.0)
    return float(out)


def run(quick: bool) -> Run:
    from ..runtime.simulation import Simulation

    timer = Timer()
    (model,) = build(quick, timer)
    zb = z_bending_modes(model)
    k = int(zb[1])                                     # the second transverse mode
    omega = float(np.sqrt(model.eigenvalues[k]))
    cycles = 3 if quick else 6
    t_end = cycles * 2 * np.pi / omega
    dt = (2 * np.pi / omega) / 100
    n_steps = int(round(t_end / dt))
    t_end = n_steps * dt
    peak = np.abs(model.render_matrix() @ model.modes[:, k]).reshape(-1, 3)[:, 2].max()
    q_final = TIP_DEFLECTION / peak
    f0 = 2 * omega * q_final / t_end                   # envelope F0 t / (2 w) reaches q_final at t_end
    sim = Simulation(model, dt=dt, damping=(0.0, 0.0))
    g = np.zeros(model.n_modes)
    every = max(1, int(round(1 / (30 * dt))))
    frames, times, q_sim = [sim.surface_positions().copy()], [0.0], [0.0]
    step_timer = Timer()
    for i in range(n_steps):
        g[k] = f0 * np.sin(omega * (i + 0.5) * dt)      # the force at mid-step, held over it
        sim.apply_modal_force(g)
        with step_timer:
            sim.step(1)
        if (i + 1) % every == 0 or i + 1 == n_steps:
            frames.append(sim.surface_positions().copy())
            times.append((i + 1) * dt)
        q_sim.append(float(sim.modal_state()[0][k]))
    t = np.arange(n_steps + 1) * dt
    q_exact = f0 / (2 * omega ** 2) * (np.sin(omega * t) - omega * t * np.cos(omega * t))
    others = np.abs(np.delete(sim.modal_state()[0], k)).max()
    ground = [((0, 0, -0.45), (0, 0, 1))]
    rec = rec_from_frames(times, [frames], [model.render_faces], [model.mass], ground)
    # the still: the rest bar and the mode at a third, two thirds and all of the final amplitude
    R = model.render_matrix()
    copies = []
    for j, s in enumerate((1 / 3, 2 / 3, 1.0)):
        v = model.render_vertices + s * q_final * (R @ model.modes[:, k]).reshape(-1, 3)
        copies.append((v + [0, 0.5 * (2 - j), 0], model.render_faces))
    # the rest bar at the back, the largest amplitude in front
    rest = rec_from_frames([0.0], [[model.render_vertices + [0, 1.5, 0]]], [model.render_faces], [model.mass], ground)
    picture = one_frame(rest, 0, copies=copies)
    spec = {"body": [{"color": [0.6, 0.62, 0.68]}] + [{"color": [0.85, 0.42, 0.30]}] * 3,
            "camera": {"position": [0.75, -2.3, 0.75], "target": [0.5, 0.7, -0.05], "fov": 40},
            "caption": "bar, second transverse mode (figure 2)"}
    freq = model.frequencies_hz
    physics = {
        "mode_index": k, "frequency_hz": float(freq[k]),
        "bending_frequency_ratio": float(freq[zb[1]] / freq[zb[0]]),
        "euler_bernoulli_ratio": (4.694091 / 1.875104) ** 2,
        "amplitude_final": float(q_sim[-1]), "amplitude_exact": float(q_exact[-1]),
        "amplitude_error_rel": float(np.abs(np.array(q_sim) - q_exact).max() / np.abs(q_exact).max()),
        "other_modes_max": float(others),
        "lengthening_rel_at": {f"{s:g}": lengthening(model, k, s * q_final) for s in (0.05, 0.1, 0.5, 1.0)},
        "peak_transverse_m": TIP_DEFLECTION,
    }
    video = {"body": [{"color": [0.85, 0.42, 0.30]}], "camera": {"position": [0.2, -2.1, 0.35], "target": [0.5, 0.0, 0.0]}}
    return Run(models=[model], rec=rec, picture=picture, spec=video, precompute_s=timer.seconds,
               n_steps=n_steps, step_s=step_timer.seconds, physics=physics, dt=dt,
               notes="resonant forcing of the second z-bending mode, undamped", picture_spec=spec)


def view_scene(quick: bool) -> dict:
    """The clamped bar as a scene, gravity off: grab it and pull to see the linear distortion."""
    (model,) = build(quick, Timer())
    return {"title": TITLE, "dt": 1e-3, "gravity": [0, 0, 0], "ground": [{"point": [0, 0, -0.45]}],
            "body": [{"model": model, "name": "bar", "damping": [1e-3, 0.5]}]}
