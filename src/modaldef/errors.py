"""Errors and warnings that name the problem and the fix.

Every problem a user can cause (a bad file, a bad option, a bad mesh) raises
:class:`ModaldefError` (or a subclass) with a one-line message; the CLI prints it and exits 2.
"""
from __future__ import annotations


class ModaldefError(Exception):
    """A problem with the user's input or options; the message names it and the fix."""


class MeshError(ModaldefError):
    """The mesh cannot be used (bad file, bad coordinates, bad tets, bad surface)."""


class OptionError(ModaldefError):
    """An option is out of range or contradicts another one."""


class ModelFileError(ModaldefError):
    """A model file is corrupt, truncated, of the wrong version or unsafe to load."""


class ModaldefWarning(UserWarning):
    """Something was repaired or dropped; the result is usable but the user should know."""


def _ids(ids, limit: int = 5) -> str:
    """Format the first few ids of a list: '3, 17, 40 (and 12 more)'."""
    ids = [int(i) for i in ids]
    head = ", ".join(str(i) for i in ids[:limit])
    return head + (f" (and {len(ids) - limit} more)" if len(ids) > limit else "")
