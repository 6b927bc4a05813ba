"""Contact response: constraint rows and their response (rows), the QP/LCP solver (lcp), friction,
penalty forces and the constraint-based velocity and force stages (constraint)."""
from .constraint import force_stage, velocity_stage
from .penalty import penalty_stage

__all__ = ["velocity_stage", "force_stage", "penalty_stage"]
