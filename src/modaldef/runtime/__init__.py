"""Runtime (paper 3.3, 3.4): everything that moves, in one package.

- ``scene``: :class:`Scene`, the one world: free and anchored bodies, grounds, joints, loads and
  manipulation constraints; ``step`` is the one step function that chains the stages of the
  other packages for it: forces -> collision (``modaldef.collision``) -> contact, joints and
  position constraints (``modaldef.contact``, ``targets``) -> oscillators and rigid motion
  (``oscillators``, ``modaldef.rigid``) -> back-ups to the time of first contact;
  ``scenefile`` reads and checks scene files (TOML).
- ``modal``: :class:`~modaldef.runtime.modal.ModalStage`, an anchored body's modes over a step
  with its manipulation constraints in the exact discrete form (``constraints``: the low-rank
  modal factor; linear or warped): the step of worlds of anchored bodies that nothing can touch.
- ``simulation``: :class:`Simulation`, one model in motion: a Scene of that one body (anchored,
  or a free model held by its frame), stepped by the same step function, with the vocabulary of
  one body, snapshots and a float32 render path.
- ``points`` names where forces act and constraints hold; ``forces`` the held-force handle and
  the modal loads of point forces and gravity.
"""
from __future__ import annotations

from .constraints import Constraint, ConstraintReport
from .forces import HeldForce
from .oscillators import Transition, advance, modal_energy, trajectory, transition
from .points import Points
from .scene import Scene
from .simulation import ModalState, Simulation, Snapshot
from .step import StepInfo, World, step

__all__ = ["Scene", "Simulation", "Points", "Constraint", "ConstraintReport", "HeldForce", "ModalState",
           "Snapshot", "Transition", "transition", "advance", "trajectory", "modal_energy", "World", "StepInfo",
           "step"]
