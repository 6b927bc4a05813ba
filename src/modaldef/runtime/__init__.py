"""Runtime (paper 3.3, 3.4.1): the modal model in motion.

Stages, in the order :meth:`Simulation.step` chains them: ``forces`` (point forces, impulses,
held loads, gravity) -> ``constraints`` (manipulation constraints, exact discrete form) ->
``oscillators`` (exact per-mode transitions) -> bookkeeping and output in ``simulation``.
``points`` names where forces act and constraints hold.
"""
from __future__ import annotations

from .constraints import Constraint, ConstraintReport
from .forces import HeldForce
from .oscillators import Transition, advance, modal_energy, trajectory, transition
from .points import Points
from .simulation import ModalState, Simulation, Snapshot

__all__ = ["Simulation", "Points", "Constraint", "ConstraintReport", "HeldForce", "ModalState", "Snapshot",
           "Transition", "transition", "advance", "trajectory", "modal_energy"]
