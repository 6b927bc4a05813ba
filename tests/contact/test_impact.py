"""A soft box (E = 2e5 Pa: waves at 14 m/s) thrown at the ground at 40 m/s with 10 ms steps
(constraint contact): no point ends a step deeper than the penetration tolerance, the box does not
gain energy, bounces back slower than it came and does not tunnel.

Each landing vertex of a soft box is a back-up of its own: the impulse that stops a struck corner
goes into the corner's modes (its effective mass is a fiftieth of the box's) and barely slows the
rest, so the face lands one vertex after the other (about 20 back-ups in the first 10 ms step of
this tilted box).  With 16 sub-steps a step, the 16th kept its crossings: a surface vertex ended the
step 2.6 cm (76 tolerances) below the ground, the centre 1.5 cm above it.  Also, the start
friction impulse of the force stage, which stops a resting contact's slip, drove the struck corner
into the ground at 12 m/s through its modes; the held force, posed on the end of the sub-step,
let it dip 11 mm inside the sub-step, and the next back-up found it 6.6 mm deep (moved out by a
position projection).
"""
from __future__ import annotations

import importlib

import numpy as np
import pytest

from modaldef.runtime import Scene

from .helpers import scene

STEP = importlib.import_module("modaldef.runtime.step")
SPEED = 40.0
DT = 1e-2


def _thrown(orientation, **kw):
    body = dict(shape="box:0.2,0.2,0.2:4,4,4", young=2e5, poisson=0.35, modes=20, damping=[2e-3, 1.0],
                position=[0, 0, 0.2], velocity=[0, 0, -SPEED], orientation=list(orientation))
    return Scene.from_dict(scene([body], friction=0.5, dt=DT, **kw))


def _energy(sc):
    e = sc.energies()
    return float(e["kinetic"].sum() + e["elastic"].sum() + e["potential"].sum())


def _impact(sc, steps=30):
    """(deepest step-end penetration, largest rise of the total energy above its lowest so far,
    fastest upward speed, lowest centre) over `steps` steps."""
    lowest = _energy(sc)
    deepest, rise, up, low = 0.0, 0.0, -np.inf, np.inf
    for _ in range(steps):
        info = sc.step()
        deepest = max(deepest, info.max_penetration, -sc.min_ground_gap())
        E = _energy(sc)
        rise, lowest = max(rise, E - lowest), min(lowest, E)
        up = max(up, float(sc.body_velocities[0, 2]))
        low = min(low, float(sc.body_positions[0, 2]))
    return deepest, rise, up, low


@pytest.mark.parametrize("orientation", [(1.0, 0.0, 0.0, 0.0), (0.96, 0.2, 0.1, 0.0), (0.8, 0.5, 0.3, 0.1)])
@pytest.mark.parametrize("max_substeps", [None, 16])
def test_soft_box_thrown_at_the_ground_stays_out_of_it(orientation, max_substeps):
    # the default sub-step budget resolves the landing; with 16 a step runs out of them and ends
    # at the last first touch (the rest of the step is dropped) instead of letting points cross
    kw = {} if max_substeps is None else dict(max_substeps=max_substeps)
    sc = _thrown(orientation, **kw)
    tol = sc.world.penetration_tolerance
    deepest, rise, up, low = _impact(sc)
    assert deepest <= 2 * tol, deepest / tol
    assert rise <= 1e-9 * 0.5 * sc.masses[0] * SPEED ** 2, rise        # never gains energy
    assert 0.0 < up < SPEED, up                                       # bounced, slower than it came
    assert low > 0.0 and sc.body_positions[0, 2] > 0.1 and sc.body_velocities[0, 2] > 0   # no tunnelling


def test_start_friction_impulse_does_not_drive_the_struck_corner_into_the_ground(monkeypatch):
    # the penetrations a sub-step starts with, while the box still moves down (compression): moved
    # out by the position projection, they were up to 6.6 mm (19 tolerances) deep
    seen = []
    inner = STEP.project_penetrations

    def recorded(bodies, state, contacts, *args):
        if len(contacts) and state.velocity[0, 2] < 0:
            seen.append(float(contacts.gap.min()))
        return inner(bodies, state, contacts, *args)

    monkeypatch.setattr(STEP, "project_penetrations", recorded)
    sc = _thrown((0.96, 0.2, 0.1, 0.0))
    _impact(sc, steps=3)
    assert len(seen) > 10
    assert -min(seen) <= sc.world.penetration_tolerance, -min(seen) / sc.world.penetration_tolerance
