"""Sound from the same modes (offline): every body's modes ring at an audio rate, driven exactly by
what the physics step did to them.

Per physics step of dt and per mode, the step's effect on (z, z') is recovered as an impulse j at
the start of the step and a force g held over it: the exact transition maps (z0, z0' + j) with g
held to the (z1, z1') the step produced, two linear equations in (j, g).  This needs nothing from
inside the step (contacts, pokes, drags, joints, gravity all act through it) and reproduces the
physics at every step's end.  The same oscillators are then sampled at the audio rate (default
44.1 kHz) with the exact transition of one sample period, (j, g) applied in each step (the
paper's zero-order hold), so modes up to the Nyquist frequency stay exact and stable.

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

from .errors import OptionError
from .runtime.oscillators import transition

AUDIO_RATE = 44100
AUDIBLE_HZ = (20.0, 20000.0)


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


def radiation_gains(body, distance: float) -> np.ndarray:
    """(n_modes,) a_k: the mode's surface normal displacement, sqrt(sum_f A_f (n_f . phi_k(f))^2),
    over spherical spreading 1 / (4 pi r) (r: listener to the body's centre, >= the body's size)."""
    V, F = body.render_rest, body.faces
    tri = V[F]
    cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cr, axis=1)
    n = cr / np.maximum(2.0 * area[:, None], 1e-300)
    phi = body.render_basis[F].mean(axis=1)                       # (n_faces, 3, n_modes) at the centroids
    un = np.einsum("fi,fik->fk", n, phi)
    r = max(float(distance), float(body.size))
    return np.sqrt(np.einsum("f,fk->k", area, un ** 2)) / (4.0 * np.pi * r)


class SoundRecorder:
    """Steps a :class:`~modaldef.Scene` and synthesizes the sound of its bodies' modes.

    scene: the Scene (stepped by :meth:`step`; ``scene.run(stepper=recorder.step)`` records a
    whole run); listener (3,) world position [m] (default: 1 m above the first body's centre of
    mass); rate [Hz].  :meth:`audio` returns the
    samples so far (float64 pressure [Pa]); :meth:`write_wav` writes them as 16-bit PCM, peak-
    normalized."""

    def __init__(self, scene, listener=None, rate: int = AUDIO_RATE):
        if int(rate) != rate or not 8000 <= rate <= 192000:
            raise OptionError(f"the audio rate must be an integer from 8000 to 192000 Hz, got {rate!r}")
        self.scene, self.rate = scene, int(rate)
        if listener is None:
            listener = np.asarray(scene.body_positions[0], float) + [0.0, 0.0, 1.0]
        self.listener = np.asarray(listener, float).reshape(3)
        self._samples: list[np.ndarray] = []
        self._t_next = scene.time                                 # the next sample's time
        self._gains = None

    def _setup(self):
        s = self.scene
        bodies = s.bodies
        lam, gam = bodies.eigenvalues, bodies.gamma
        w = np.sqrt(np.maximum(lam - 0.25 * gam ** 2, 0.0)) / (2 * np.pi)    # damped frequency [Hz]
        gains = np.zeros(len(lam))
        for b, body in enumerate(bodies.bodies):
            if body.n_modes:
                d = np.linalg.norm(self.listener - s.body_positions[b])
                gains[bodies.modes_of(b)] = radiation_gains(body, d)
        audible = (w >= AUDIBLE_HZ[0]) & (w <= min(AUDIBLE_HZ[1], 0.45 * self.rate))
        if bodies.active is not None:
            audible &= bodies.active
        self._gains = np.where(audible, gains, 0.0)
        self._sample_tr = transition(lam, gam, 1.0 / self.rate)
        self._key = (id(bodies),)

    def step(self, n: int = 1) -> None:
        """Advance the scene n steps, synthesizing the audio of each."""
        s = self.scene
        for _ in range(int(n)):
            if self._gains is None or self._key != (id(s.bodies),):
                self._setup()                                     # (modal parameters changed)
            t0, h = s.time, s.dt
            x0 = s.state.modal.copy()
            s._advance(1)                                         # (inside run()'s BLAS limit, or alone)
            x1 = s.state.modal
            tr = s.world.transitions(h)
            j, g = step_drive(tr, x0, x1)
            self._synthesize(x0, j, g, t0, t0 + h)

    def _synthesize(self, x0, j, g, t0: float, t1: float) -> None:
        """The samples in [t0, t1): the modes from (z0, z0' + j) with g held, exact at each sample."""
        n = int(np.ceil((t1 - self._t_next) * self.rate - 1e-9))
        if n <= 0:
            return
        sel = self._gains != 0
        if not np.any(sel):
            self._samples.append(np.zeros(n))
            self._t_next += n / self.rate
            return
        lam, gam = self.scene.bodies.eigenvalues[sel], self.scene.bodies.gamma[sel]
        z, v = x0[0, sel].copy(), x0[1, sel] + j[sel]
        gk, a = g[sel], self._gains[sel]
        off = self._t_next - t0                                   # to the first sample
        if off > 0:
            tr = transition(lam, gam, off)
            z, v = (tr.col_z[0] * z + tr.col_v[0] * v + tr.hold[0] * gk,
                    tr.col_z[1] * z + tr.col_v[1] * v + tr.hold[1] * gk)
        st = self._sample_tr
        cz0, cz1 = st.col_z[0][sel], st.col_z[1][sel]
        cv0, cv1 = st.col_v[0][sel], st.col_v[1][sel]
        h0, h1 = st.hold[0][sel], st.hold[1][sel]
        out = np.empty(n)
        for k in range(n):
            out[k] = a @ (gk - gam * v - lam * z)                 # p = sum a_k z''_k
            z, v = cz0 * z + cv0 * v + h0 * gk, cz1 * z + cv1 * v + h1 * gk
        self._samples.append(out)
        self._t_next += n / self.rate

    def audio(self) -> np.ndarray:
        """(n_samples,) the sound pressure at the listener so far [Pa], at `rate`."""
        return np.concatenate(self._samples) if self._samples else np.zeros(0)

    def write_wav(self, path) -> Path:
        """Write the audio so far as a mono 16-bit PCM .wav, normalized to 90 % of full scale."""
        from .fileio import atomic_write_bytes
        import io

        x = self.audio()
        peak = float(np.max(np.abs(x), initial=0.0))
        pcm = (np.round(x * (0.9 * 32767 / peak)) if peak > 0 else np.zeros_like(x)).astype("<i2")
        buf = io.BytesIO()
        with wave.open(buf, "wb") as wv:
            wv.setnchannels(1)
            wv.setsampwidth(2)
            wv.setframerate(self.rate)
            wv.writeframes(pcm.tobytes())
        return atomic_write_bytes(path, buf.getvalue())
