"""bar (paper figure 2): a clamped bar in its second transverse bending mode at growing amplitude.

The mode is driven at resonance (an undamped oscillator forced at its own frequency grows
linearly: q(t) = F0 / (2 w^2) (sin wt - wt cos wt)), so the video sweeps from small, correct
looking motion to large amplitudes where the linear model's distortion shows: points move
along straight lines, so the bent bar lengthens (by (1/2) int w'^2 dx to first order: four
times as much at twice the amplitude) instead of keeping its length.

Beside it the same bar with modal warping (runtime/warp.py) follows the same modal motion (the
same oscillator, the same forcing): each point's displacement is turned with the local rotation
of the mode.  What a person sees: at small amplitude the two bars are the same; as the amplitude
grows the linear bar (orange; below it in the video, in front in the still) stretches out, its
free end sliding along a straight vertical line, while the warped bar (blue; above, behind) curls,
its free end drawn back towards the clamp, and stretches about half as much.  Measured (the full run, the 1 m bar at its largest
amplitude, 0.3 m transverse): axis length 1.283 m linear, 1.146 m warped (``length_linear_m``,
``length_warped_m``).  Warping keeps the length well where the rotation along the bar is
moderate (this bar's first mode at the same 0.3 m: +5.1 % linear, -0.9 % warped), but the second
mode turns its sections by up to 1.4 rad with a sign change along the bar, and a point's warp
uses only its own rotation, not the turning integrated from the clamp: 14.7 % of the
lengthening is left (28.3 % linear).
"""
from __future__ import annotations

import numpy as np

from .common import Run, Timer, one_frame, precompute_timed, rec_from_frames

TITLE = "a bar in its second transverse mode at growing amplitude: linear and warped"
FIGURE = "2"
L, W, H = 1.0, 0.12, 0.06
TIP_DEFLECTION = 0.3 * L          # the largest transverse displacement reached [m]
BESIDE = 0.45                     # the warped bar's offset along y in the still and the live scene [m]
ABOVE = 0.8                       # ... and its offset along z in the video (the bars never overlap) [m]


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


def axis_length(model, positions) -> float:
    """The length [m] of the bar's axis (the polyline through its centreline nodes) at node positions (n_nodes, 3)."""
    x = positions[centreline(model)]
    return float(np.linalg.norm(np.diff(x, axis=0), axis=1).sum())


def lengthening(model, mode: int, q: float, warped: bool = False) -> float:
    """Relative change of the axis length when mode `mode` has amplitude q, averaged over +q and
    -q (the mode's small axial part changes the length to first order in q, one way for each sign);
    warped: through modal warping (the displacement turned by the mode's rotation field)."""
    from ..runtime.warp import warp

    out = 0.0
    for sign in (1.0, -1.0):
        u = sign * q * model.modes[:, mode].reshape(-1, 3)
        if warped:
            u = warp(u, sign * q * model.mode_rotations[:, mode].reshape(-1, 3))
        out += 0.5 * (axis_length(model, model.rest_positions + u) / L - 1.0)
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
    # the linear bar and the warped one, driven by the same modal force: the same modal motion
    sim = Simulation(model, dt=dt, damping=(0.0, 0.0))
    warped = Simulation(model, dt=dt, damping=(0.0, 0.0), warp=True)
    beside = np.array([0.0, 0.0, ABOVE], np.float32)
    g = np.zeros(model.n_modes)
    every = max(1, int(round(1 / (30 * dt))))
    frames, frames_w = [sim.surface_positions().copy()], [warped.surface_positions() + beside]
    times, q_sim = [0.0], [0.0]
    step_timer = Timer()
    for i in range(n_steps):
        g[k] = f0 * np.sin(omega * (i + 0.5) * dt)      # the force at mid-step, held over it
        sim.apply_modal_force(g)
        warped.apply_modal_force(g)
        with step_timer:
            sim.step(1)
        warped.step(1)
        if (i + 1) % every == 0 or i + 1 == n_steps:
            frames.append(sim.surface_positions().copy())
            frames_w.append(warped.surface_positions() + beside)
            times.append((i + 1) * dt)
        q_sim.append(float(sim.modal_state()[0][k]))
    same_motion = float(np.abs(warped.modal_state()[0] - sim.modal_state()[0]).max())
    t = np.arange(n_steps + 1) * dt
    q_exact = f0 / (2 * omega ** 2) * (np.sin(omega * t) - omega * t * np.cos(omega * t))
    others = np.abs(np.delete(sim.modal_state()[0], k)).max()
    ground = [((0, 0, -0.45), (0, 0, 1))]
    rec = rec_from_frames(times, [frames, frames_w], [model.render_faces] * 2, [model.mass] * 2, ground)
    # the still: the rest bar at the back, then the mode at the final amplitude warped and, in
    # front, linear (the same modal coordinate)
    from ..runtime.warp import warp

    R = model.render_matrix()
    u = q_final * (R @ model.modes[:, k]).reshape(-1, 3)
    uw = warp(u, q_final * (R @ model.mode_rotations[:, k]).reshape(-1, 3))
    copies = [(model.render_vertices + uw + [0, 2 * BESIDE, 0], model.render_faces),
              (model.render_vertices + u, model.render_faces)]
    rest = rec_from_frames([0.0], [[model.render_vertices + [0, 4 * BESIDE, 0]]], [model.render_faces], [model.mass],
                           ground)
    picture = one_frame(rest, 0, copies=copies)
    spec = {"body": [{"color": [0.6, 0.62, 0.68]}, {"color": [0.30, 0.52, 0.85]}, {"color": [0.85, 0.42, 0.30]}],
            "camera": {"position": [0.75, -2.3, 0.75], "target": [0.5, 0.7, -0.05], "fov": 40},
            "caption": "bar (figure 2): linear front, warped behind"}
    final_lin = sim.positions()
    final_warp = warped.positions()
    freq = model.frequencies_hz
    physics = {
        "mode_index": k, "frequency_hz": float(freq[k]),
        "bending_frequency_ratio": float(freq[zb[1]] / freq[zb[0]]),
        "euler_bernoulli_ratio": (4.694091 / 1.875104) ** 2,
        "amplitude_final": float(q_sim[-1]), "amplitude_exact": float(q_exact[-1]),
        "amplitude_error_rel": float(np.abs(np.array(q_sim) - q_exact).max() / np.abs(q_exact).max()),
        "other_modes_max": float(others),
        "lengthening_rel_at": {f"{s:g}": lengthening(model, k, s * q_final) for s in (0.05, 0.1, 0.5, 1.0)},
        "warped_lengthening_rel_at": {f"{s:g}": lengthening(model, k, s * q_final, warped=True)
                                      for s in (0.05, 0.1, 0.5, 1.0)},
        "length_linear_m": axis_length(model, final_lin),
        "length_warped_m": axis_length(model, final_warp),
        "warped_same_motion": same_motion,
        "peak_transverse_m": TIP_DEFLECTION,
    }
    video = {"body": [{"color": [0.85, 0.42, 0.30]}, {"color": [0.30, 0.52, 0.85]}],
             "camera": {"position": [0.3, -2.6, 0.6], "target": [0.5, 0.0, 0.3]},
             "caption": "linear (below), warped (above)"}
    return Run(models=[model], rec=rec, picture=picture, spec=video, precompute_s=timer.seconds,
               n_steps=n_steps, step_s=step_timer.seconds, physics=physics, dt=dt,
               notes="resonant forcing of the second z-bending mode, undamped; the same modal motion drawn "
                     "linear and warped side by side", picture_spec=spec)


def view_scene(quick: bool) -> dict:
    """The clamped bar twice as a scene, gravity off: the front one linear, the one behind with
    modal warping; grab them and pull to see the linear one stretch and the warped one keep its length."""
    (model,) = build(quick, Timer())
    return {"title": TITLE, "dt": 1e-3, "gravity": [0, 0, 0], "ground": [{"point": [0, 0, -0.45]}],
            "body": [{"model": model, "name": "bar", "damping": [1e-3, 0.5]},
                     {"model": model, "name": "bar (warped)", "damping": [1e-3, 0.5], "warp": True,
                      "position": [0.0, BESIDE, 0.0]}]}
