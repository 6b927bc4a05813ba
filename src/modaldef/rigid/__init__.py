"""Hybrid free bodies: rigid frames carrying elastic modes (paper 3.4.2, DESIGN.md section 6).

body: the frozen per-body data (:class:`Body`, :func:`make_body`); state: the mutable state of a
set of bodies and the stacked parameters (:class:`State`, :class:`BodySet`); motion: advancing
them over a step with held forces (closed form for the modes, exact translation, split rotation).
"""
from .body import Body, make_body
from .motion import Transitions, advance, kinetic_energy, modal_energy
from .state import BodySet, State, make_body_set

__all__ = ["Body", "make_body", "BodySet", "State", "make_body_set", "Transitions", "advance",
           "kinetic_energy", "modal_energy"]
