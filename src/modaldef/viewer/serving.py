"""What both browser viewers share: the viser server, a simulation thread and a frame thread.

A subclass sets up its fields, calls ``_init_serving`` and provides ``_build()`` (scene and GUI,
called once the server runs), ``_sim_loop()`` (run in its own thread until ``_stop`` is set),
and ``_push(frame)`` / ``_update_stats()`` for the shared frame loop; its ``controller`` has
``frame()`` (with a ``serial``) and ``note_frame(seconds)``.
"""
from __future__ import annotations

import contextlib
import io
import math
import threading
import time
import warnings

from ..errors import ModaldefError, ModaldefWarning

LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")


def _import_viser():
    try:
        import viser
    except ImportError as exc:  # pragma: no cover - viser is a core dependency
        raise ModaldefError(f"the browser viewer needs the 'viser' package ({exc}); "
                            "install it with `pip install viser==1.1.1`") from None
    return viser


PIN_COLOR = (220, 30, 60)


class ViserApp:
    """Lifecycle of a viewer: start() / stop() / a `with` block / serve_forever(), and its url."""

    thread_prefix = "modaldef"

    def _sync_pin_markers(self, pins) -> None:
        """Pin markers at [(pin id, position (3,))] (click one to remove it: the controller's
        remove_pin); kept in self._pin_nodes."""
        s, c = self.server, self.controller
        want = dict(pins)
        for pid in [p for p in self._pin_nodes if p not in want]:
            self._pin_nodes.pop(pid).remove()
        for pid, pos in want.items():
            if pid not in self._pin_nodes:
                node = s.scene.add_icosphere(f"/pins/{pid}", radius=c.pin_radius, color=PIN_COLOR,
                                             position=tuple(float(v) for v in pos))

                def _remove(event, pid=pid) -> None:
                    c.remove_pin(pid)

                node.on_click(_remove)
                self._pin_nodes[pid] = node
            else:
                self._pin_nodes[pid].position = tuple(float(v) for v in pos)

    def _init_serving(self, host: str, port: int, fps: float) -> None:
        if not (fps > 0 and math.isfinite(fps)):
            raise ModaldefError(f"the frame rate must be > 0 per second, got {fps}")
        if not 0 <= int(port) <= 65535:
            raise ModaldefError(f"--port must be in 0..65535, got {port}")
        self.host, self.port, self.fps = host, int(port), float(fps)
        self.server = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    def _build(self) -> None:
        raise NotImplementedError

    def _sim_loop(self) -> None:
        raise NotImplementedError

    def _frame_loop(self) -> None:
        """Push the controller's latest frame at `fps` (when it changed), refresh the stats panel twice a
        second; the subclass provides _push(frame) -> bool and _update_stats()."""
        period = 1.0 / self.fps
        last_serial, next_stats = -1, 0.0
        while not self._stop.is_set():
            t0 = time.perf_counter()
            try:
                frame = self.controller.frame()
                if frame.serial != last_serial:
                    last_serial = frame.serial
                    if self._push(frame):
                        self.controller.note_frame(time.perf_counter() - t0)
                if t0 >= next_stats:
                    self._update_stats()
                    next_stats = t0 + 0.5
            except Exception as exc:  # keep drawing through one bad frame, but say so
                if self._stop.is_set() or self.server is None:
                    return
                warnings.warn(f"viewer frame failed: {type(exc).__name__}: {exc}", ModaldefWarning)
                self._stop.wait(0.5)
            rest = period - (time.perf_counter() - t0)
            if rest > 0:
                self._stop.wait(rest)


    @property
    def url(self) -> str:
        """The address to open in a browser."""
        if self.server is None:
            raise RuntimeError("the viewer is not running (call start())")
        host = self.server.get_host()
        shown = "localhost" if host in ("127.0.0.1", "localhost") else ("[::1]" if host == "::1" else host)
        return f"http://{shown}:{self.server.get_port()}"

    def start(self):
        """Start the server, the simulation thread and the frame thread; returns self."""
        viser = _import_viser()
        if self.host not in LOCAL_HOSTS:
            warnings.warn(f"the viewer listens on {self.host}: anyone who can reach this machine can "
                          "connect and drive it", ModaldefWarning, stacklevel=2)
        # viser prints its own address box; the caller prints `url` instead.
        with contextlib.redirect_stdout(io.StringIO()):
            self.server = viser.ViserServer(host=self.host, port=self.port, verbose=False)
        self._build()
        self._stop.clear()
        loops = [("sim", self._sim_loop), ("frames", self._frame_loop)]
        if getattr(self, "sound", False):
            loops.append(("audio", self._audio_loop))
        for name, target in loops:
            t = threading.Thread(target=target, name=f"{self.thread_prefix}-{name}", daemon=True)
            t.start()
            self._threads.append(t)
        return self

    def stop(self) -> None:
        """Stop the loops and the server (idempotent)."""
        self._stop.set()
        for t in self._threads:
            t.join(timeout=5.0)
        self._threads.clear()
        if self.server is not None:
            server, self.server = self.server, None
            # viser prints a "Server stopped" line from its thread; keep shutdown quiet.
            with contextlib.redirect_stdout(io.StringIO()):
                server.stop()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def serve_forever(self) -> None:
        """Block until Ctrl-C, then stop cleanly."""
        try:
            while not self._stop.wait(0.25):
                pass
        except KeyboardInterrupt:
            pass
        finally:
            self.stop()
