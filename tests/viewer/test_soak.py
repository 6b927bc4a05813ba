"""The viewer server under load and faults, on 127.0.0.1, with browser-less clients speaking viser's
websocket protocol.

20 clients connect at once, report a camera, send drags, clicks and GUI updates (in and out of
range) at full speed, then end their connection badly (a malformed message, which makes viser close
it; or dropping it without a close handshake) or cleanly, and reconnect for a second round.  Afterwards a well-behaved client still gets frames at a good rate and the clock
still runs, and once the viewer stops its threads are gone and its memory has not grown beyond a
bound.  A failing simulation step is reported (the page's stats, the log) and pauses the clock
instead of freezing it silently.
"""
from __future__ import annotations

import asyncio
import gc
import math
import os
import threading
import time
import warnings

import numpy as np
import psutil

from modaldef.errors import ModaldefWarning
from modaldef.viewer.controller import ViewerController
from modaldef.viewer.server import Viewer

N_CLIENTS = 20
ROUNDS = 2
BURST = 60          # drags (3 messages each), clicks and GUI updates per client per round


def _encode(msg) -> bytes:
    import msgspec

    return msgspec.msgpack.encode(msg.as_serializable_dict())


def _camera(viewer) -> bytes:
    import viser._messages as M

    ic = viewer.server.initial_camera
    pos, look = np.asarray(ic.position, float), np.asarray(ic.look_at, float)
    return _encode(M.ViewerCameraMessage(wxyz=(1.0, 0.0, 0.0, 0.0), position=tuple(pos), fov=math.radians(40),
                                         near=0.01, far=100.0, image_height=500, image_width=800,
                                         look_at=tuple(look), up_direction=(0.0, 0.0, 1.0)))


def _burst(viewer, rng) -> list[bytes]:
    """A client's valid messages for one round: drags, clicks, GUI updates (some out of range)."""
    import viser._messages as M

    c = viewer.controller
    V = c.vertices(0)
    ids = {k: h._impl.uuid for k, h in viewer.gui.items() if hasattr(h, "_impl")}
    out = []
    for k in range(BURST):
        kind = k % 3
        p = V[rng.integers(len(V))]
        if kind == 0:
            for phase, q in (("start", p), ("update", p + [0, 0, 0.03]), ("end", p + [0, 0, 0.03])):
                out.append(_encode(M.SceneNodeDragMessage(
                    phase=phase, name="/bodies/0", instance_index=None, start_position=tuple(p),
                    start_screen_pos=(0.5, 0.5), end_position=tuple(q), end_screen_pos=(0.5, 0.45), button="left",
                    modifier=None)))
        elif kind == 1:
            out.append(_encode(M.SceneNodeClickMessage(
                name="/bodies/0", instance_index=None, ray_origin=tuple(p + [0, 0, 1.0]), ray_direction=(0, 0, -1.0),
                screen_pos=(0.5, 0.5), modifier=None if k % 12 else "shift")))
        else:
            key, value = [("time_scale", float(rng.uniform(0.5, 1.5))), ("stiffness", float(rng.uniform(0.5, 2))),
                          ("poke", float(rng.uniform(0, 2))), ("time_scale", -3.0), ("modes", 10_000),
                          ("tets", bool(k % 2)), ("colour", bool(k % 3 == 0))][k % 7]
            if key in ids:
                out.append(_encode(M.GuiUpdateMessage(uuid=ids[key], updates={"value": value})))
    return out


def _garbage(rng) -> bytes:
    """A malformed message (viser closes the connection that sent it)."""
    import msgspec

    return [os.urandom(int(rng.integers(1, 64))),                                 # not msgpack at all
            msgspec.msgpack.encode({"type": "NoSuchMessage", "x": 1}),            # unknown type
            msgspec.msgpack.encode({"type": "SceneNodeClickMessage", "name": 3})  # wrong fields
            ][int(rng.integers(3))]


async def _client(viewer, url, rng, rounds: int, stats: dict) -> None:
    """Rounds of: connect, report a camera (the page "shows" the scene: the clock runs), a burst of
    messages at full speed, then end badly (a malformed message, or dropping the connection
    without a close handshake) or cleanly."""
    import viser
    import websockets

    for r in range(rounds):
        async with websockets.connect(url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None,
                                      open_timeout=20) as ws:
            async def drain():
                try:
                    async for m in ws:
                        stats["bytes"] += len(m)
                except websockets.ConnectionClosed:
                    pass

            reader = asyncio.create_task(drain())
            await ws.send(_camera(viewer))
            await asyncio.sleep(0.7)                 # counted as showing the scene (stats refresh 2/s)
            for m in _burst(viewer, rng):
                await ws.send(m)
                stats["sent"] += 1
                await asyncio.sleep(0)
            await asyncio.sleep(0.2)
            end = int(rng.integers(3))
            if end == 0:
                await ws.send(_garbage(rng))
                stats["malformed"] += 1
                await asyncio.sleep(0.1)
            elif end == 1:
                ws.transport.abort()                 # drop without a close handshake
                stats["dropped"] += 1
            reader.cancel()


async def _watch(viewer, url, seconds: float):
    """A well-behaved client: report a camera, then receive for `seconds`.  Returns (surface updates
    the viewer sent meanwhile, bytes this client received (viser batches messages into websocket
    frames, more of them per frame when it is busy), simulated seconds from 0.6 s in (once it
    counts as showing the scene) to the end)."""
    import viser
    import websockets

    c = viewer.controller
    n, t_sim0, f0 = 0, None, viewer.frames_sent
    async with websockets.connect(url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None) as ws:
        await ws.send(_camera(viewer))
        t_start = time.monotonic()
        t_end = t_start + seconds
        while time.monotonic() < t_end:
            if t_sim0 is None and time.monotonic() - t_start > 0.6:
                t_sim0 = c.scene.time
            try:
                n += len(await asyncio.wait_for(ws.recv(), timeout=max(0.01, t_end - time.monotonic())))
            except asyncio.TimeoutError:
                break
        sim = c.scene.time - (t_sim0 or 0.0)
    return viewer.frames_sent - f0, n, sim


def _warm_compiled_kernels():
    """Load and compile the sound's numba kernel once (the live viewer synthesizes sound): LLVM's
    one-time memory (about 100 MiB) is not the server's to grow, so it precedes the baseline."""
    from modaldef.runtime.oscillators import transition
    from modaldef.sound import ModalSound

    lam, gam = np.array([4e6]), np.array([1.0])
    snd = ModalSound(lam, gam, np.ones(1), rate=22050)
    x0, x1 = np.zeros((2, 1)), np.array([[1e-6], [0.0]])
    snd.feed(transition(lam, gam, 1e-3), x0, x1, 0.0, 1e-3)


def test_twenty_rough_clients_leave_the_server_serving_and_clean(blob_model):
    proc = psutil.Process()
    _warm_compiled_kernels()
    gc.collect()
    threads0, rss0 = threading.active_count(), proc.memory_info().rss
    c = ViewerController.from_model(blob_model)
    viewer = Viewer(c, port=0, fps=60, shadows=False).start()
    url = f"ws://127.0.0.1:{viewer.server.get_port()}"
    stats = {"sent": 0, "bytes": 0, "dropped": 0, "malformed": 0}
    calls = {"drag start": 0, "click": 0}             # count what reached the viewer's handlers

    def count(obj, attr, key):
        f = getattr(obj, attr)

        def counted(*a, **k):
            calls[key] += 1
            return f(*a, **k)
        setattr(obj, attr, counted)
    count(viewer, "_grab", "drag start")
    count(c, "click", "click")
    try:
        async def soak():
            rng = np.random.default_rng(0)
            seeds = rng.integers(0, 2**31, N_CLIENTS)
            await asyncio.gather(*(_client(viewer, url, np.random.default_rng(int(s)), ROUNDS, stats)
                                   for s in seeds))

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")                  # out-of-range GUI values are refused loudly
            asyncio.run(asyncio.wait_for(soak(), timeout=120))
        print(f"soak: {stats}, reached the handlers: {calls}, simulated {c.scene.time:.2f} s")
        assert stats["sent"] >= N_CLIENTS * ROUNDS * BURST and stats["bytes"] > 0
        assert stats["dropped"] > 0 and stats["malformed"] > 0
        # the messages were handled, not just received: most drags and clicks reached the handlers
        # (a connection that ends, badly or not, loses what it still had queued: on two busy cores
        # a fifth or so of a round's messages)
        assert calls["drag start"] >= 0.5 * N_CLIENTS * ROUNDS * BURST / 3, calls
        assert calls["click"] >= 0.5 * N_CLIENTS * ROUNDS * BURST / 3, calls
        # the server is still serving: a polite client gets frames of a moving object at a good rate
        c.set_paused(False)
        c.set_time_scale(1.0)
        c.clear_pins()
        for cl in list(c.grabs):
            c.release(cl)
        # the body came through the flood finite.  It may be wildly deformed: hundreds of pokes
        # (a slow machine delivers many in one step) ring its linear modes far beyond its size
        # (seen in full-suite runs: 0.9 m on a 0.72 m body, where a ray down its middle then
        # missed it), so the polite phase pokes the surface point nearest the top of its box
        assert np.isfinite(c.scene.vertices(0)).all(), c.describe()
        hit, _ = c.nearest(0, c.center + [0.0, 0.0, 0.5 * c.size])

        async def watch():
            async def keep_poking():
                for _ in range(16):
                    c.poke(hit, [0, 0, -1], 2.0)
                    await asyncio.sleep(0.25)
            poker = asyncio.create_task(keep_poking())
            n = await _watch(viewer, url, 4.0)
            await poker
            return n

        # 4 s: right after the flood the server's event loop may still be draining the dropped
        # clients' queues, and a new client's frames can stall for up to ~2 s (seen in 2 of 9 runs
        # with a 2 s window: 100 kB received, the scene's initial state only); it must recover
        frames, received, simulated = asyncio.run(watch())
        print(f"soak: afterwards, in 4 s, {frames} surface updates sent, {received / 1e3:.0f} kB received by a "
              f"polite client; {simulated:.2f} s simulated in 3.4 s")
        assert frames >= 40, frames                           # >= 10 frames/s in the soak's aftermath
        # ... and they reached it: the vertex data (float32 positions) of a good part of them (on two
        # shared cores a busy moment delays delivery: a quarter is the bound, most runs get all)
        assert received >= 0.25 * frames * blob_model.n_render_vertices * 12, (received, frames)
        assert simulated > 1.0, simulated                     # the clock runs for it
        assert c.last_error is None
    finally:
        viewer.stop()
    del viewer, c
    gc.collect()
    time.sleep(0.5)
    assert threading.active_count() <= threads0 + 1, [t.name for t in threading.enumerate()]
    grown = (proc.memory_info().rss - rss0) / 2**20
    print(f"soak: threads {threads0} -> {threading.active_count()}, RSS {rss0 / 2**20:.0f} -> "
          f"{proc.memory_info().rss / 2**20:.0f} MiB")
    assert grown < 150, f"RSS grew by {grown:.0f} MiB"


def test_a_failing_step_is_reported_and_pauses(blob_model):
    c = ViewerController.from_model(blob_model)
    viewer = Viewer(c, port=0, fps=60, shadows=False, wait_for_viewer=False)

    def broken(n):
        raise FloatingPointError("the step blew up")

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        viewer.start()
        try:
            t = time.monotonic()
            while c.scene.time < 0.05 and time.monotonic() - t < 10:
                time.sleep(0.02)
            c._step = broken                                  # the next chunk of steps fails
            t = time.monotonic()
            while not c.paused and time.monotonic() - t < 10:
                time.sleep(0.02)
            assert c.paused and "step failed" in c.last_error and "blew up" in c.last_error
            time.sleep(0.7)                                   # the stats panel refreshes twice a second
            assert "step failed" in viewer.gui["stats"].content
            assert viewer.gui["pause"].value                  # the page's Paused box says so too
            assert all(t.is_alive() for t in viewer._threads)  # nothing died: Reset goes on
            del c._step
            assert c.reset()
            c.set_paused(False)
            t0, t = c.scene.time, time.monotonic()
            while c.scene.time <= t0 + 0.05 and time.monotonic() - t < 10:
                time.sleep(0.02)
            assert c.scene.time > t0 + 0.05
        finally:
            viewer.stop()
    assert any(issubclass(w.category, ModaldefWarning) and "blew up" in str(w.message) for w in caught)
