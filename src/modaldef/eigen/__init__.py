"""Generalized eigensolvers for K w = lambda M w: block shift-invert Lanczos (default), ARPACK reference."""
from .solve import EigenResult, estimate_shift, factorize, residuals, solve_modes, solve_modes_arpack

__all__ = ["EigenResult", "estimate_shift", "factorize", "residuals", "solve_modes", "solve_modes_arpack"]
