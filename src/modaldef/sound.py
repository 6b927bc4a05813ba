"""Sound from the same modes (offline): every body's modes ring at an audio rate, driven exactly by
what the physics step did to them.

Per physics step of dt and per mode, the step's effect on (z, z') is recovered as an impulse j at
the start of the step and a force g held over it: the exact transition maps (z0, z0' + j) with g
held to the (z1, z1') the step produced, two linear equations in (j, g).  This needs nothing from
inside the step (contacts, pokes, drags, joints, gravity all act through it) and reproduces the
physics at every step's end.  The same oscillators are then sampled at the audio rate (default
44.1 kHz) with the exact transition of one sample period, (j, g) applied in each step (the
paper's zero-order hold), so modes up to the Nyquist frequency stay exact and stable.

Scene.enable_sound() (or a scene file's [sound] table) and Simulation.enable_sound() attach one;
scene.audio() / sim.audio() return the samples so far.

Radiation (a simple model, no boundary elements): the pressure at the listener is
p(t) = sum over bodies b and audible modes k of a_bk z''_bk(t), with
a_bk = sqrt(sum over render faces f of A_f (n_f . phi_bk(f))^2) / (4 pi r_b): the mode's surface
normal displacement per unit modal coordinate (its radiating strength at high frequency, ka >> 1)
and spherical spreading from the body's centre at distance r_b.  Modes below 20 Hz or above
20 kHz (or the Nyquist frequency) are silent.  Only the modes the model has are heard: a model
precomputed with more modes sounds richer.
"""
from __future__ import annotations

import wave
from pathlib import Path

import numpy as np

from . import _compiled
from .errors import OptionError
from .runtime.oscillators import transition

AUDIO_RATE = 44100


def _resonate():
    """The compiled sample loop (modaldef/_sound_kernels.py), or None: the numpy loop
    (modaldef._compiled has the switch)."""
    k = _compiled.load("modaldef._sound_kernels")
    return None if k is None else k.resonate


AUDIBLE_HZ = (20.0, 20000.0)


# Materials that sound like themselves: elastic constants and a loss factor eta (the fraction of a
# mode's energy lost per radian of its swing, nearly constant over the audible band in real
# materials).  Rayleigh damping gamma(omega) = alpha_K omega^2 + alpha_M has the loss factor
# eta(omega) = gamma / omega = alpha_K omega + alpha_M / omega; the presets make it exactly eta at
# 200 Hz and 5 kHz (alpha_K = eta / (w1 + w2), alpha_M = eta w1 w2 / (w1 + w2)) and within a
# factor of 2.8 between.  A mode rings for about 2 / (eta omega) seconds (its amplitude falls by
# e): pick eta for how long a tap should ring at a given pitch.
PRESET_BAND_HZ = (200.0, 5000.0)
MATERIALS = {              # young [Pa], poisson, density [kg/m^3], loss factor
    "metal": (2.0e11, 0.30, 7800.0, 2e-4),     # steel
    "glass": (6.5e10, 0.23, 2500.0, 1e-3),
    "wood": (1.1e10, 0.35, 700.0, 1e-2),       # hardwood, along the grain
    "plastic": (2.3e9, 0.35, 1050.0, 3e-2),    # ABS
}


def rayleigh_for_loss_factor(eta: float, band_hz=PRESET_BAND_HZ) -> tuple[float, float]:
    """(alpha_K, alpha_M) whose loss factor is exactly eta at both ends of band_hz (Hz)."""
    w1, w2 = (2 * np.pi * f for f in band_hz)
    return eta / (w1 + w2), eta * w1 * w2 / (w1 + w2)


def material_preset(name: str) -> dict:
    """{young, poisson, density, damping} of a sound material preset (MATERIALS)."""
    if name not in MATERIALS:
        raise OptionError(f"unknown material {name!r}: the presets are {', '.join(MATERIALS)}")
    E, nu, rho, eta = MATERIALS[name]
    return {"young": E, "poisson": nu, "density": rho, "damping": rayleigh_for_loss_factor(eta)}


def step_drive(tr, x0: np.ndarray, x1: np.ndarray):
    """(j, g) (n_modes,) each: the impulse at the start and the force held over a step of the
    transition `tr` that take the modal state x0 (2, n) to x1 (2, n).  Modes whose 2x2 system is
    singular (none for a positive step) get j = g = 0."""
    rz = x1[0] - tr.col_z[0] * x0[0] - tr.col_v[0] * x0[1]
    rv = x1[1] - tr.col_z[1] * x0[0] - tr.col_v[1] * x0[1]
    # rz = Q j + G g, rv = S j + H g  (the impulse enters as a velocity: the z' column)
    Q, S, G, H = tr.col_v[0], tr.col_v[1], tr.hold[0], tr.hold[1]
    det = Q * H - G * S
    ok = np.abs(det) > 1e-300
    j = np.where(ok, (rz * H - G * rv) / np.where(ok, det, 1.0), 0.0)
    g = np.where(ok, (Q * rv - S * rz) / np.where(ok, det, 1.0), 0.0)
    return j, g


def radiation_gains(rest: np.ndarray, faces: np.ndarray, basis: np.ndarray, size: float,
                    distance: float) -> np.ndarray:
    """(n_modes,) a_k: the mode's surface normal displacement, sqrt(sum_f A_f (n_f . phi_k(f))^2),
    over spherical spreading 1 / (4 pi r).  rest (n, 3) render vertices, faces (m, 3), basis
    (n, 3, n_modes) their modal displacements; r: the listener's distance to the body (at least
    its size: the model is not meant for the near field)."""
    tri = rest[faces]
    cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cr, axis=1)
    n = cr / np.maximum(2.0 * area[:, None], 1e-300)
    phi = basis[faces].mean(axis=1)                               # (n_faces, 3, n_modes) at the centroids
    un = np.einsum("fi,fik->fk", n, phi)
    r = max(float(distance), float(size))
    return np.sqrt(np.einsum("f,fk->k", area, un ** 2)) / (4.0 * np.pi * r)


class ModalSound:
    """The audio of a bank of modes (eigenvalues lam, damping rates gamma (n,)), radiated with
    gains (n,) [Pa per m/s^2 of modal acceleration] at `rate` [Hz], fed one physics step at a
    time with the state before and after it (:meth:`feed`)."""

    def __init__(self, lam, gamma, gains, rate: int = AUDIO_RATE, t0: float = 0.0, gain: float = 1.0):
        if int(rate) != rate or not 8000 <= rate <= 192000:
            raise OptionError(f"the audio rate must be an integer from 8000 to 192000 Hz, got {rate!r}")
        self.rate = int(rate)
        self.set_modes(lam, gamma, gains, gain)
        self._samples: list[np.ndarray] = []
        self._t_next = float(t0)                                  # the next sample's time

    def set_modes(self, lam, gamma, gains, gain: float = 1.0) -> None:
        """(Re)set the modes (after a change of stiffness, damping or active modes)."""
        lam, gamma = np.asarray(lam, float), np.asarray(gamma, float)
        fd = np.sqrt(np.maximum(lam - 0.25 * gamma ** 2, 0.0)) / (2 * np.pi)      # damped frequency [Hz]
        audible = (fd >= AUDIBLE_HZ[0]) & (fd <= min(AUDIBLE_HZ[1], 0.45 * self.rate))
        self.lam, self.gamma = lam, gamma
        self.gains = np.where(audible, float(gain) * np.asarray(gains, float), 0.0)
        self._sample_tr = transition(lam, gamma, 1.0 / self.rate)
        # what feed() needs of the audible modes, sliced once
        sel = np.flatnonzero(self.gains != 0)
        st = self._sample_tr
        self._sel = sel
        self._audible = (lam[sel], gamma[sel], self.gains[sel], st.col_z[0][sel], st.col_z[1][sel],
                         st.col_v[0][sel], st.col_v[1][sel], st.hold[0][sel], st.hold[1][sel])
        self._offsets: dict = {}        # transitions from a step's start to its first sample, by offset

    def _offset_transition(self, off: float):
        """The audible modes' transition over `off` [s] (< 1 sample): the offsets of a run repeat
        with the period of dt against the sample period, so they are kept (a few dozen at most)."""
        key = round(off * self.rate * 2 ** 20)          # 2^-20 of a sample: far below any audible effect
        got = self._offsets.get(key)
        if got is None:
            lam, gam = self._audible[:2]
            got = transition(lam, gam, key / (self.rate * 2 ** 20))
            if len(self._offsets) > 256:
                self._offsets.clear()
            self._offsets[key] = got
        return got

    def feed(self, tr, x0: np.ndarray, x1: np.ndarray, t0: float, t1: float) -> None:
        """One physics step [t0, t1) of transition `tr` from the modal state x0 (2, n) to x1: the
        samples in it, the modes started from (z0, z0' + j) with g held (step_drive)."""
        j, g = step_drive(tr, x0, x1)
        n = int(np.ceil((t1 - self._t_next) * self.rate - 1e-9))
        if n <= 0:
            return
        sel = self._sel
        if not len(sel):
            self._samples.append(np.zeros(n))
            self._t_next += n / self.rate
            return
        lam, gam, a, cz0, cz1, cv0, cv1, h0, h1 = self._audible
        z, v = x0[0, sel], x0[1, sel] + j[sel]
        gk = g[sel]
        off = self._t_next - t0                                   # to the first sample
        if off * self.rate * 2 ** 20 >= 0.5:
            tr_off = self._offset_transition(off)
            z, v = (tr_off.col_z[0] * z + tr_off.col_v[0] * v + tr_off.hold[0] * gk,
                    tr_off.col_z[1] * z + tr_off.col_v[1] * v + tr_off.hold[1] * gk)
        out = np.empty(n)
        kernel = _resonate()
        if kernel is not None:
            kernel(z, v, gk, a, lam, gam, cz0, cz1, cv0, cv1, h0, h1, out)
        else:
            for k in range(n):
                out[k] = a @ (gk - gam * v - lam * z)             # p = sum a_k z''_k
                z, v = cz0 * z + cv0 * v + h0 * gk, cz1 * z + cv1 * v + h1 * gk
        self._samples.append(out)
        self._t_next += n / self.rate

    def drain(self) -> np.ndarray:
        """(n,) the samples made since the last drain() (or the start), handed over and no
        longer kept (a live player's way: memory stays flat); audio() then starts after them."""
        out = self.audio()
        self._samples = []
        return out

    def audio(self) -> np.ndarray:
        """(n_samples,) the sound pressure at the listener so far [Pa], at `rate`."""
        return np.concatenate(self._samples) if self._samples else np.zeros(0)

    def write_wav(self, path) -> Path:
        """Write the audio so far as a mono 16-bit PCM .wav, normalized to 90 % of full scale."""
        return write_wav(path, self.audio(), self.rate)


def write_wav(path, x: np.ndarray, rate: int) -> Path:
    """Mono 16-bit PCM .wav of x, normalized to 90 % of full scale (written atomically)."""
    import io

    from .fileio import atomic_write_bytes

    peak = float(np.max(np.abs(x), initial=0.0))
    pcm = (np.round(x * (0.9 * 32767 / peak)) if peak > 0 else np.zeros_like(x)).astype("<i2")
    buf = io.BytesIO()
    with wave.open(buf, "wb") as wv:
        wv.setnchannels(1)
        wv.setsampwidth(2)
        wv.setframerate(int(rate))
        wv.writeframes(pcm.tobytes())
    return atomic_write_bytes(path, buf.getvalue())


def scene_sound(scene, listener=None, rate: int = AUDIO_RATE, gain: float = 1.0) -> ModalSound:
    """The ModalSound of a scene's bodies heard at `listener` (3,) [m] (default 1 m above the first
    body's centre of mass); Scene.enable_sound() attaches one."""
    bodies = scene.bodies
    if listener is None:
        listener = np.asarray(scene.body_positions[0], float) + [0.0, 0.0, 1.0]
    listener = np.asarray(listener, float).reshape(3)
    gains = np.zeros(len(bodies.eigenvalues))
    for b, body in enumerate(bodies.bodies):
        if body.n_modes:
            d = np.linalg.norm(listener - scene.body_positions[b])
            gains[bodies.modes_of(b)] = radiation_gains(body.render_rest, body.faces, body.render_basis,
                                                        body.size, d)
    if bodies.active is not None:
        gains = np.where(bodies.active, gains, 0.0)
    snd = ModalSound(bodies.eigenvalues, bodies.gamma, gains, rate, t0=scene.time, gain=gain)
    snd.listener = listener
    return snd
