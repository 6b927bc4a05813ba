"""Live sound in the browser viewer: the server synthesizes the bodies' modes (modaldef.sound,
driven by every physics step) and streams the samples to each page, which plays them through
WebAudio.

Why stream samples rather than run the resonators in the page: the synthesis already exists,
exact and tested, on the server (the same numbers as `simulate -o OUT.wav`); a page would need
every body's modal state each step to reproduce it.  The stream is 22,050 samples/s of 16-bit
PCM (about 60 kB/s of base64 per page on localhost), in chunks of about 40 ms.

Transport: viser 1.1.1 runs JavaScript sent in its RunJavascriptMessage (its own mechanism for
loading plotly).  Each page gets PAGE_JS once when it connects (it sets up the player, which
waits for the page's first click or key: browsers start audio only after a user gesture), then
one short call per chunk, sent to that page only (per-page messages are not kept by the server,
so nothing grows while it runs).

Level: the pressure (Pa) is scaled so that the loudest chunk heard so far reaches 90 % of full
scale, times the volume slider.  The scale only ever goes down (it never amplifies a decaying
ring), so decay rates sound as the damping makes them.
"""
from __future__ import annotations

import base64

import numpy as np

LIVE_RATE = 22050          # Hz: modes up to ~10 kHz (ModalSound silences those above 0.45 rate)
CHUNK_SECONDS = 0.04
AHEAD_SECONDS = 0.05       # the page schedules each chunk this far ahead of its clock (jitter room)

# The page's player: window.__modaldefAudio.push(seq, rate, base64 int16 PCM) plays a chunk
# gaplessly after the previous one.  It also keeps what the tests read back: samples received
# and played, chunks missed, the analyser's energy, and the time from a click to the first
# chunk with sound in it (the latency a person hears, less the AHEAD_SECONDS of scheduling).
PAGE_JS = """
(() => {
  if (window.__modaldefAudio) return;
  const A = window.__modaldefAudio = {ctx: null, gain: null, analyser: null, next: 0, seq: -1,
    received: 0, played: 0, missed: 0, peak: 0, clickAt: null, soundAt: null, error: null,
    ahead: %(ahead)s};
  const start = () => {
    try {
      if (!A.ctx) {
        A.ctx = new AudioContext();
        A.gain = A.ctx.createGain();
        A.analyser = A.ctx.createAnalyser();
        A.analyser.fftSize = 2048;
        A.gain.connect(A.analyser);
        A.analyser.connect(A.ctx.destination);
      }
      if (A.ctx.state !== "running") A.ctx.resume();
    } catch (e) { A.error = String(e); }
  };
  addEventListener("pointerdown", () => { A.clickAt = performance.now(); A.soundAt = null; start(); }, true);
  addEventListener("keydown", start, true);
  A.push = (seq, rate, b64) => {
    if (seq <= A.seq) return;
    if (A.seq >= 0 && seq > A.seq + 1) A.missed += seq - A.seq - 1;
    A.seq = seq;
    const bin = atob(b64), n = bin.length >> 1, x = new Float32Array(n);
    let pk = 0;
    for (let i = 0; i < n; i++) {
      let v = bin.charCodeAt(2 * i) | (bin.charCodeAt(2 * i + 1) << 8);
      if (v >= 32768) v -= 65536;
      x[i] = v / 32768;
      pk = Math.max(pk, Math.abs(x[i]));
    }
    A.received += n;
    A.peak = Math.max(A.peak, pk);
    if (pk > 1e-3 && A.clickAt !== null && A.soundAt === null) A.soundAt = performance.now();
    if (!A.ctx || A.ctx.state !== "running") return;
    const buf = A.ctx.createBuffer(1, n, rate);
    buf.copyToChannel(x, 0);
    const src = A.ctx.createBufferSource();
    src.buffer = buf;
    src.connect(A.gain);
    const now = A.ctx.currentTime;
    // late (a gap) or far ahead (the clock drifted): start again AHEAD_SECONDS from now
    if (A.next < now + 0.01 || A.next > now + 0.5) A.next = now + A.ahead;
    src.start(A.next);
    A.next += n / rate;
    A.played += n;
  };
  A.energy = () => {
    if (!A.analyser) return 0;
    const d = new Float32Array(A.analyser.fftSize);
    A.analyser.getFloatTimeDomainData(d);
    let s = 0;
    for (const v of d) s += v * v;
    return s / d.length;
  };
})();
""" % {"ahead": AHEAD_SECONDS}


class Leveler:
    """Pressure [Pa] to full-scale samples: the loudest chunk so far reaches 90 % of full scale,
    times `volume` (0..1); the scale never rises again (see the module docstring)."""

    def __init__(self):
        self.peak = 0.0

    def __call__(self, x: np.ndarray, volume: float) -> np.ndarray:
        """(n,) int16 samples of pressures x (n,)."""
        self.peak = max(self.peak, float(np.max(np.abs(x), initial=0.0)))
        if self.peak <= 0.0 or volume <= 0.0:
            return np.zeros(len(x), np.int16)
        y = np.clip(x * (0.9 * 32767.0 * float(volume) / self.peak), -32767.0, 32767.0)
        return np.round(y).astype("<i2")


def chunk_call(seq: int, rate: int, samples: np.ndarray) -> str:
    """The JavaScript that hands one chunk of int16 samples to the page's player."""
    b64 = base64.b64encode(np.asarray(samples, "<i2").tobytes()).decode("ascii")
    return f"window.__modaldefAudio && window.__modaldefAudio.push({int(seq)}, {int(rate)}, '{b64}');"
