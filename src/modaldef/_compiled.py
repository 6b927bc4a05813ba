"""Compiled kernels (numba) and their numpy fallbacks: one switch for the whole package.

KERNELS = "numba" (the default) uses the compiled loops of runtime/_warp_kernels.py and
_sound_kernels.py (compiled on first use and cached on disk); "numpy" (or numba not installed)
the numpy versions, which are the reference the tests compare the compiled ones with.  Set it
with MODALDEF_KERNELS=numpy in the environment, or modaldef._compiled.KERNELS at run time.
"""
from __future__ import annotations

import importlib
import os

KERNELS = os.environ.get("MODALDEF_KERNELS", "numba")
_loaded: dict = {}


def load(module: str):
    """The compiled kernel module `module` (a dotted name), or None: KERNELS is not "numba", or
    numba is missing (the caller's numpy version runs)."""
    if KERNELS != "numba":
        return None
    if module not in _loaded:
        try:
            _loaded[module] = importlib.import_module(module)
        except ImportError:                      # numba not installed: the numpy versions
            _loaded[module] = None
    return _loaded[module]
