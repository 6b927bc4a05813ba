"""Small file helpers shared by the readers and writers."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np


def atomic_savez(path: str | os.PathLike, arrays: dict, compressed: bool = False) -> Path:
    """Write arrays as an .npz atomically: temp file in the same folder, then rename.

    A failed write leaves an existing `path` untouched and no temp file behind.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".modaldef-", suffix=".npz", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            (np.savez_compressed if compressed else np.savez)(fh, **arrays)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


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


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write bytes to path via a temp file in the same folder and a rename (no partial file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".modaldef-", suffix=path.suffix, dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)     # mkstemp makes 0600; an export is an ordinary file
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
