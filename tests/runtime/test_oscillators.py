"""Exact oscillators: closed forms in every regime, the zero-order hold, energy over 10^6 steps."""
from __future__ import annotations

from decimal import Decimal, localcontext

import numpy as np
import pytest

import modaldef
from modaldef.runtime.oscillators import advance, advance_dense, modal_energy, trajectory, transition

# ---- a 50-digit reference: the textbook closed forms (DESIGN section 4) --------------------------------


def _pi() -> Decimal:
    """pi to the context precision (Python decimal recipe)."""
    with localcontext() as ctx:
        ctx.prec += 2
        three = Decimal(3)
        lasts, t, s, n, na, d, da = 0, three, 3, 1, 0, 0, 24
        while s != lasts:
            lasts = s
            n, na = n + na, na + 8
            d, da = d + da, da + 32
            t = (t * n) / d
            s += t
    return +s


def _cos_sin(x: Decimal) -> tuple[Decimal, Decimal]:
    """cos and sin by Taylor series after reduction to [-pi, pi]."""
    with localcontext() as ctx:
        ctx.prec += 10
        two_pi = 2 * _pi()
        x = x - two_pi * (x / two_pi).to_integral_value()
        c = s = Decimal(0)
        term_c, term_s, i = Decimal(1), x, 0
        while True:
            c += term_c
            s += term_s
            term_c = -term_c * x * x / ((2 * i + 1) * (2 * i + 2))
            term_s = -term_s * x * x / ((2 * i + 2) * (2 * i + 3))
            i += 1
            if abs(term_c) < Decimal(10) ** (-ctx.prec) and abs(term_s) < Decimal(10) ** (-ctx.prec):
                break
    return +c, +s


def closed_form(lam: float, gamma: float, g: float, z0: float, v0: float, t: Decimal) -> tuple[float, float]:
    """z(t), z'(t) of z'' + gamma z' + lam z = g (g constant) to 50 digits, from the float inputs."""
    with localcontext() as ctx:
        ctx.prec = 50
        L, G, F, Z, V = (Decimal(float(v)) for v in (lam, gamma, g, z0, v0))
        if L == 0:   # no restoring force: z'' + G z' = F
            if G == 0:
                return float(Z + V * t + F * t * t / 2), float(V + F * t)
            e = (-G * t).exp()
            return float(Z + (V - F / G) * (1 - e) / G + F * t / G), float((V - F / G) * e + F / G)
        zp = F / L
        y0 = Z - zp
        disc = G * G - 4 * L
        if disc > 0:   # over-damped: c1 e^(r+ t) + c2 e^(r- t)
            s = disc.sqrt()
            rp, rm = (-G + s) / 2, (-G - s) / 2
            c1 = y0 / 2 + (G * y0 + 2 * V) / (2 * s)
            c2 = y0 / 2 - (G * y0 + 2 * V) / (2 * s)
            ep, em = (rp * t).exp(), (rm * t).exp()
            return float(zp + c1 * ep + c2 * em), float(c1 * rp * ep + c2 * rm * em)
        sig = -G / 2
        e = (sig * t).exp()
        if disc == 0:  # critical: (c1 t + c2) e^(sigma t)
            c1, c2 = G * y0 / 2 + V, y0
            return float(zp + (c1 * t + c2) * e), float((c1 + sig * (c1 * t + c2)) * e)
        w = (-disc).sqrt() / 2   # under-damped
        B = (V - sig * y0) / w
        c, s = _cos_sin(w * t)
        return float(zp + e * (y0 * c + B * s)), float(e * ((sig * y0 + w * B) * c + (sig * B - w * y0) * s))


def _near_critical(lam: float, rel: float) -> float:
    """gamma with gamma^2 - 4 lam = rel * lam (to rounding of gamma)."""
    gamma = float(np.sqrt(4 * lam + rel * lam))
    assert np.sign(Decimal(gamma) ** 2 - 4 * Decimal(lam)) == np.sign(rel)
    return gamma


REGIMES = {
    "undamped": (40.0, 0.0),
    "under-damped": (40.0, 2.0),
    "critical": (16.0, 8.0),                       # gamma^2 = 4 lambda exactly
    "near-critical-over": (40.0, _near_critical(40.0, 1e-12)),
    "near-critical-under": (40.0, _near_critical(40.0, -1e-12)),
    "over-damped": (40.0, 30.0),
    "heavily-over-damped": (1.0, 1e3),           # slow mode, gamma t > 2 every step
    "stiff-near-critical": (1e8, _near_critical(1e8, -1e-12)),
    "no-stiffness": (0.0, 0.5),                   # the lambda -> 0 limits
    "free-particle": (0.0, 0.0),
}


@pytest.mark.parametrize("regime", list(REGIMES))
@pytest.mark.parametrize("force, z0, v0", [(0.0, 0.7, -1.3), (3.0, 0.7, -1.3), (3.0, 0.0, 0.0)],
                         ids=["free", "forced", "forced-from-rest"])
def test_one_mode_matches_closed_form(regime, force, z0, v0):
    lam, gamma = REGIMES[regime]
    n_steps = 40
    worst = 0.0
    for dt in (1e-5, 3e-3, 0.1, 0.9, 7.0):
        tr = transition(np.array([lam]), np.array([gamma]), dt)
        x = np.array([[z0], [v0]])
        traj = trajectory(tr, x, n_steps, drive=tr.hold * force)
        ref = np.array([closed_form(lam, gamma, force, z0, v0, Decimal(k) * Decimal(dt))
                        for k in range(n_steps + 1)])                          # (n+1, 2)
        scale = np.abs(ref).max(axis=0)
        scale[scale == 0] = 1.0                       # a column that stays exactly 0: absolute error
        err = (np.abs(traj[:, :, 0] - ref) / scale).max()
        worst = max(worst, err)
        assert err <= 1e-9, f"{regime}, dt={dt}, g={force}, z0={z0}: relative error {err:.2e}"
    print(f"{regime} g={force} z0={z0}: worst relative error {worst:.1e}")


def test_transition_is_continuous_across_critical_damping():
    # Entries of A and the hold gain, for gamma swept through 2 sqrt(lam) (no 0/0, no jump).
    lam = 250.0
    rel = np.concatenate([-np.logspace(-2, -16, 30), [0.0], np.logspace(-16, -2, 30)])
    gamma = np.sqrt(4 * lam * (1 + rel))
    for dt in (1e-4, 0.05, 2.0):
        tr = transition(np.full_like(gamma, lam), gamma, dt)
        for arr in (tr.col_z, tr.col_v, tr.hold):
            assert np.all(np.isfinite(arr))
            # differences between neighbours shrink with the neighbours' spacing: a smooth curve
            jumps = np.abs(np.diff(arr, axis=1)) / np.abs(arr).max(axis=1, keepdims=True)
            assert jumps[:, 25:35].max() <= 1e-8


def test_any_dt_is_stable_and_finite():
    lam = np.logspace(-3, 12, 40)
    for ak, am in ((0.0, 0.0), (1e-4, 0.5), (1.0, 1e3)):
        gamma = ak * lam + am
        for dt in (1e-9, 1e-3, 10.0, 1e6):
            tr = transition(lam, gamma, dt)
            assert all(np.all(np.isfinite(a)) for a in (tr.col_z, tr.col_v, tr.hold))
            # spectral radius of every 2x2 map <= 1 (exactly 1 undamped)
            rho = np.abs(np.linalg.eigvals(tr.matrix)).max(axis=1)
            assert np.all(rho <= 1 + 1e-12)


def test_zero_order_hold_limit_is_static_deflection():
    # A held force over a very long step ends at the static solution g / lambda.
    lam = np.array([1e-2, 1.0, 1e4, 1e9])
    tr = transition(lam, 0.3 + 1e-4 * lam, 1e5)
    assert np.allclose(tr.hold[0] * lam, 1.0, rtol=1e-14)
    # ...and over a very short one it is its Taylor series (u = gamma t, v = lambda t^2), no cancellation.
    lam, dt = np.array([0.0, 1e-2, 1.0, 1e4]), 1e-7
    gamma = 0.3 + 1e-4 * lam
    u, v = gamma * dt, lam * dt * dt
    tr = transition(lam, gamma, dt)
    assert np.allclose(tr.hold[0], dt * dt / 2 * (1 - u / 3 + (u * u - v) / 12), rtol=1e-14, atol=0)
    assert np.allclose(tr.hold[1], dt * (1 - u / 2 + (u * u - v) / 6), rtol=1e-14, atol=0)


@pytest.mark.slow
def test_energy_over_a_million_steps():
    """Every dt from 1e-5 to 10 s, undamped (constant) and damped (never increasing), really stepped:
    one bank of 140 oscillators (10 eigenvalues x 7 dt x {undamped, Rayleigh}) for 10^6 steps."""
    model_lam = np.array([40.0 * (3.0 ** i) for i in range(10)])           # 40 .. 7.9e5 (rad/s)^2
    dts = np.array([1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0])
    parts = []
    for damped in (False, True):
        for dt in dts:
            parts.append(transition(model_lam, (1e-4 * model_lam + 0.5) if damped else 0.0 * model_lam, dt))
    lam = np.concatenate([t.lam for t in parts])
    damped = np.repeat([False, True], model_lam.size * dts.size)
    bank = type(parts[0])(0.0, lam, np.concatenate([t.gamma for t in parts]),
                          *(np.concatenate([getattr(t, f) for t in parts], axis=1)
                            for f in ("col_z", "col_v", "hold")))
    x = np.random.default_rng(7).standard_normal((2, lam.size))
    e0 = modal_energy(x, lam)
    n_total, chunk = 10 ** 6, 5000
    buf = np.empty((chunk + 1, 2, lam.size))
    worst_drift = 0.0
    for _ in range(n_total // chunk):
        traj = trajectory(bank, x, chunk, out=buf)                        # traj[0] is the last state
        e = modal_energy(traj, lam)                                       # (chunk+1, n)
        # damped: each step may not raise the energy beyond the rounding of computing it
        rise = e[1:, damped] - e[:-1, damped] * (1 + 4e-16)
        assert rise.max() <= 1e-300, f"damped energy increased by {rise.max():.2e}"
        drift = (np.abs(e[1:, ~damped] - e0[~damped]) / e0[~damped]).max()
        worst_drift = max(worst_drift, drift)
        x = traj[-1].copy()
    assert worst_drift <= 1e-9, f"undamped energy drifted by {worst_drift:.2e}"
    assert np.all(e[-1, damped] <= e0[damped])
    print(f"undamped: max relative energy drift over 1e6 steps {worst_drift:.1e}")


def test_simulation_step_million_undamped(beam_model):
    sim = modaldef.Simulation(beam_model, dt=1e-3, damping=(0.0, 0.0))
    rng = np.random.default_rng(3)
    sim.set_modal_state(rng.standard_normal(sim.n_modes) * 1e-3, rng.standard_normal(sim.n_modes) * 1e-2)
    e0 = sim.modal_energy()
    sim.step(10 ** 6)
    assert sim.time == pytest.approx(1e3, rel=1e-12)
    drift = np.abs(sim.modal_energy() - e0) / e0
    assert drift.max() <= 1e-9, f"energy drift {drift.max():.2e} after 1e6 steps"


def test_half_steps_equal_full_steps(beam_model):
    """Two steps of dt/2 equal one of dt: free motion, a held force, and a force re-applied each step."""
    rng = np.random.default_rng(11)
    z0, v0 = rng.standard_normal(20) * 1e-3, rng.standard_normal(20) * 1e-2
    node = [beam_model.n_nodes - 3]
    for dt in (1e-4, 1 / 60, 0.7):
        results = {}
        for name, h, n in (("full", dt, 1), ("half", dt / 2, 2)):
            for mode in ("free", "held", "applied"):
                sim = modaldef.Simulation(beam_model, h)
                sim.set_modal_state(z0, v0)
                if mode == "held":
                    sim.hold_force(node, [3.0, -2.0, 5.0])
                    sim.step(3 * n)
                elif mode == "applied":
                    for _ in range(3 * n):
                        sim.apply_force(node, [3.0, -2.0, 5.0])
                        sim.step()
                else:
                    sim.step(3 * n)
                results[name, mode] = np.concatenate(sim.modal_state())
        for mode in ("free", "held", "applied"):
            a, b = results["full", mode], results["half", mode]
            assert np.abs(a - b).max() <= 1e-11 * np.abs(a).max(), (dt, mode)


def test_advance_equals_trajectory_and_dense_map():
    lam = np.array([1.0, 50.0, 3e3])
    tr = transition(lam, 1e-3 * lam + 0.2, 0.01)
    x = np.array([[1.0, -0.5, 0.1], [0.0, 2.0, -1.0]])
    drive = tr.hold * np.array([0.3, -1.0, 4.0])
    a = advance(tr, x.copy(), 37, drive)
    b = trajectory(tr, x, 37, drive)[-1]
    assert np.array_equal(a, b)
    # the dense form (what a Simulation with few modes uses), padded with two inactive modes
    xf = np.zeros((2, 5))
    xf[:, :3] = x
    df = np.zeros((2, 5))
    df[:, :3] = drive
    c = advance_dense(tr.block(5), xf.reshape(-1), 37, df.reshape(-1), np.empty(10)).reshape(2, 5)
    assert np.abs(c[:, :3] - a).max() <= 1e-14 * np.abs(a).max() and np.all(c[:, 3:] == 0)
