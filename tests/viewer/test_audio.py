"""Live sound in the viewer: the server synthesizes the modes and streams them to the page, whose
WebAudio graph plays them (viewer/audio.py).

Controller level: silent at rest, the sound of a poke at the beam's audible modes, nothing kept
once handed over, off means nothing computed.  In headless Chromium: a click on the beam pokes it
and the page's analyser node then reports energy; the click-to-sound latency is printed (and
bounded loosely: the machine is shared and software WebGL takes most of it).
"""
from __future__ import annotations

import json
import time

import numpy as np
import pytest

import modaldef
from modaldef.viewer.audio import LIVE_RATE, Leveler, chunk_call
from modaldef.viewer.controller import ViewerController

from .test_browser import ARGS, CHROMIUM, VIEWPORT, project, sync_api, wait_for


@pytest.fixture(scope="module")
def bar():
    """A clamped bar with audible bending modes (first ~ 150 Hz), lightly damped."""
    return modaldef.precompute("beam:0.5,0.04,0.04:16", fix_box=[(-1.0, -1.0, -1.0, 1e-6, 1.0, 1.0)], modes=12,
                               young=2e9, poisson=0.35, density=1000.0, damping=(2e-7, 2.0))


def _tip(model):
    return model.render_vertices[np.argmax(model.render_vertices[:, 0])]


def test_a_poke_rings_at_the_bars_modes_and_nothing_piles_up(bar):
    c = ViewerController.from_model(bar, dt=1e-3)
    c.set_sound(True)
    c.advance(0.05)                                         # at rest: silence
    rate, quiet = c.take_audio()
    assert rate == LIVE_RATE and len(quiet) > 0 and not np.any(quiet)
    hit, _ = c.nearest(0, _tip(bar))
    c.poke(hit, [0.0, 0.0, -1.0])
    for _ in range(25):
        c.advance(0.02)
    rate, x = c.take_audio()
    assert len(x) == pytest.approx(0.5 * LIVE_RATE, abs=0.02 * LIVE_RATE)
    assert len(c.take_audio()[1]) == 0                      # handed over: none kept
    # the loudest peak of the ring is an audible bending mode of the bar (within 2 bins)
    n = len(x)
    spec = np.abs(np.fft.rfft(x * np.hanning(n)))
    f = np.fft.rfftfreq(n, 1.0 / rate)
    lam, gam = bar.eigenvalues, np.array(c.scene.bodies.gamma)
    fd = np.sqrt(lam - 0.25 * gam ** 2) / (2 * np.pi)
    peak = f[np.argmax(spec)]
    assert np.min(np.abs(fd - peak)) <= 2 * (f[1] - f[0]), (peak, fd)
    c.set_sound(False)
    c.advance(0.05)
    assert c.scene.sound is None and len(c.take_audio()[1]) == 0


def test_the_level_keeps_decay_rates_and_never_clips():
    lv = Leveler()
    ring = np.exp(-np.arange(2000) / 500.0) * np.sin(np.arange(2000) * 0.3)
    a, b = lv(ring[:1000], 1.0), lv(ring[1000:], 1.0)
    assert np.abs(a).max() == pytest.approx(0.9 * 32767, rel=0.01)
    # the second half keeps its true level relative to the first (no gain ride on the decay)
    assert np.abs(b).max() / np.abs(a).max() == pytest.approx(np.abs(ring[1000:]).max() / np.abs(ring[:1000]).max(),
                                                             rel=1e-3)
    loud = lv(3.0 * ring[:1000], 0.5)                        # louder: scaled down, not clipped
    assert np.abs(loud).max() == pytest.approx(0.45 * 32767, rel=0.01)
    assert "push(7, 22050, '" in chunk_call(7, 22050, a[:10])


def test_the_page_plays_the_sound_of_a_poke(bar):
    from modaldef.viewer.server import Viewer

    viewer = Viewer(ViewerController.from_model(bar, dt=1e-3), port=0, fps=30, shadows=False, grid=False).start()
    pw = sync_api.sync_playwright().start()
    browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
    try:
        page = browser.new_page(viewport=VIEWPORT)
        page.goto(viewer.url, timeout=30_000)
        client = wait_for(lambda: next(iter(viewer.server.get_clients().values()), None), timeout=30)
        c = viewer.controller
        assert wait_for(lambda: np.linalg.norm(client.camera.look_at - c.center) < 1e-3, timeout=20)

        def player():
            return json.loads(page.evaluate(
                "(() => { const A = window.__modaldefAudio; if (!A) return 'null';"
                " return JSON.stringify({received: A.received, played: A.played, missed: A.missed, peak: A.peak,"
                " state: A.ctx ? A.ctx.state : null, latency: A.soundAt === null ? null : A.soundAt - A.clickAt,"
                " energy: A.energy(), error: A.error}); })()"))

        # before any click: chunks arrive (silence), nothing plays (no user gesture yet)
        assert wait_for(lambda: (player() or {}).get("received", 0) > 0, timeout=20)
        p0 = player()
        assert p0["peak"] == 0 and p0["played"] == 0 and p0["state"] is None
        (u, v), = project(client.camera, 0.9 * _tip(bar) + 0.1 * bar.render_vertices.mean(axis=0))[0]
        page.mouse.click(u, v)
        assert wait_for(lambda: any(e.startswith("poke") for e in c.events), timeout=10), c.events
        got = wait_for(lambda: (lambda p: p if p["energy"] > 0 else None)(player()), timeout=10, step=0.02)
        assert got is not None, player()
        assert got["state"] == "running" and got["played"] > 0 and got["peak"] > 0.1 and got["error"] is None
        assert got["latency"] is not None and got["latency"] < 2000.0
        print(f"click -> first sound at the page: {got['latency']:.0f} ms (+ {1000 * 0.05:.0f} ms scheduled ahead); "
              f"{got['received']} samples received, {got['missed']} chunks missed")
    finally:
        browser.close()
        pw.stop()
        viewer.stop()
