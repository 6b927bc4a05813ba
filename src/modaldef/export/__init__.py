"""Export: precompute inputs and results for other tools: CalculiX decks, eigenvalues and static
solves (calculix), scene videos and arrays (video), glTF 2.0 models and animated scenes (gltf),
the standalone web player (player), USD point caches (usd) and Vega FEM modal matrices (vega)."""
from __future__ import annotations

from .calculix import (CalculixError, calculix_eigenvalues, calculix_static, read_displacements, read_eigenvalues,
                       run_ccx, write_inp, write_static_inp)

__all__ = ["write_inp", "write_static_inp", "run_ccx", "read_eigenvalues", "read_displacements",
           "calculix_eigenvalues", "calculix_static", "CalculixError"]
