"""Shared pieces of the fuzz suite: byte/text mutations, a per-case time box, the outcome check."""
from __future__ import annotations

import atexit
import re
import shutil
import signal
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from modaldef.errors import ModaldefError

# derandomized: the same cases on every run (CI reproducible); the deadline catches slow cases,
# the time box below catches hangs
FUZZ = dict(derandomize=True, deadline=2000, database=None,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                   HealthCheck.function_scoped_fixture])
TIME_BOX_S = 10


def fuzz_settings(n: int):
    return settings(max_examples=n, **FUZZ)


_WORK = Path(tempfile.mkdtemp(prefix="modaldef-fuzz-"))
atexit.register(shutil.rmtree, _WORK, ignore_errors=True)


def workdir() -> Path:
    return _WORK


class Hang(Exception):
    pass


@contextmanager
def time_box(seconds: float = TIME_BOX_S):
    """Raise Hang when the block runs longer than `seconds` (main thread only; no-op elsewhere)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def _alarm(signum, frame):
        raise Hang(f"case ran past {seconds} s")

    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def outcome(fn, *args, **kwargs):
    """Run fn: return its result, or None when it raised a ModaldefError (the accepted refusal).

    Any other exception (or a hang) fails the case: that is a reader bug.
    """
    with time_box():
        try:
            return fn(*args, **kwargs)
        except ModaldefError as exc:
            msg = str(exc)
            assert msg and "\n" not in msg.strip(), f"error message not one line: {msg!r}"
            return None


# ---- mutations ------------------------------------------------------------------------------

NASTY_NUMBERS = ["nan", "NaN", "inf", "-inf", "1e308", "1e309", "-1", "-2147483649", "0", "1e12",
                 "999999999999", "18446744073709551617", "4294967296", "1.5", "-0", "0x10", "abc", "", "1e-320"]
_NUM = re.compile(rb"-?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?")


@st.composite
def byte_mutation(draw, data: bytes, text: bool = False):
    """1-4 mutations of `data`: byte flips, truncation, inserted garbage, deletions, duplications,
    and (for text formats) numbers replaced by nasty ones (NaN, inf, huge counts, negatives)."""
    data = bytearray(data)
    ops = ["flip", "truncate", "insert", "delete", "dup"] + (["number"] * 4 if text else [])
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(ops))
        n = len(data)
        if op == "flip" and n:
            i = draw(st.integers(0, n - 1))
            data[i] = draw(st.integers(0, 255))
        elif op == "truncate":
            data = data[:draw(st.integers(0, n))]
        elif op == "insert":
            i = draw(st.integers(0, n))
            junk = draw(st.one_of(st.binary(max_size=16),
                                  st.sampled_from([b"\n", b"\x00" * 8, b"\xff" * 8, b" -1 ", b" nan ",
                                                   b"\n999999999999\n", b"#", b"*VERTICES\n", b"$Nodes\n"])))
            data[i:i] = junk
        elif op == "delete" and n:
            i = draw(st.integers(0, n - 1))
            data[i:i + draw(st.integers(1, 16))] = b""
        elif op == "dup" and n:
            i = draw(st.integers(0, n - 1))
            data[i:i] = data[i:i + draw(st.integers(1, 64))]
        elif op == "number":
            spans = [m.span() for m in _NUM.finditer(bytes(data))]
            if spans:
                a, b = spans[draw(st.integers(0, len(spans) - 1))]
                data[a:b] = draw(st.sampled_from(NASTY_NUMBERS)).encode()
    return bytes(data)
