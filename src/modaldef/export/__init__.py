"""Export: write precompute inputs and results for other tools (CalculiX decks, ...)."""
from __future__ import annotations

from .calculix import CalculixError, calculix_eigenvalues, read_eigenvalues, run_ccx, write_inp

__all__ = ["write_inp", "run_ccx", "read_eigenvalues", "calculix_eigenvalues", "CalculixError"]
