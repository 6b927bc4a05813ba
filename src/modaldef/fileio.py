"""Small file helpers shared by the readers and writers."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np


def atomic_write(path: str | os.PathLike, write, suffix: str | None = None) -> Path:
    """Write a file atomically: write(tmp) fills a temporary path in the same folder, which then
    replaces `path` (permissions as for an ordinary new file).  A failed write leaves an existing
    `path` untouched and no temporary file behind."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".modaldef-", suffix=path.suffix if suffix is None else suffix,
                               dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)     # mkstemp makes 0600; an output is an ordinary file
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_savez(path: str | os.PathLike, arrays: dict, compressed: bool = False) -> Path:
    """Write arrays as an .npz atomically (atomic_write)."""
    def write(tmp):
        with open(tmp, "wb") as fh:
            (np.savez_compressed if compressed else np.savez)(fh, **arrays)

    return atomic_write(path, write, suffix=".npz")


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write bytes to path atomically (atomic_write)."""
    return atomic_write(path, lambda tmp: Path(tmp).write_bytes(data))


def read_text(path: str | os.PathLike, what: str, fix: str) -> str:
    """The UTF-8 text of a user's file, or OptionError naming `what` (e.g. "scene file 'a.toml'")
    and, for a file that is not UTF-8, `fix` (what to do)."""
    from .errors import OptionError

    try:
        return Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise OptionError(f"{what} is not UTF-8 text (byte {exc.start}): {fix}") from None
    except OSError as exc:
        raise OptionError(f"cannot read {what}: {exc.strerror or exc}; check the path and its permissions") from None
