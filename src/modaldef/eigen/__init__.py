"""Generalized eigensolvers for K w = lambda M w: block shift-invert Lanczos (default), a dense
solve for all or most of the modes, ARPACK reference."""
from .solve import EigenResult, check_n_modes, estimate_shift, factorize, residuals, solve_modes, solve_modes_arpack

__all__ = ["EigenResult", "check_n_modes", "estimate_shift", "factorize", "residuals", "solve_modes",
           "solve_modes_arpack"]
