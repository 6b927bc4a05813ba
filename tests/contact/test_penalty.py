"""Penalty contact with its defaults: a soft box dropped tilted on a frictional ground comes to rest
within a couple of seconds near the constraint-contact rest height, and explicit stiffness and
damping win over the defaults.  (With the former defaults, k = 1e5 N/m and c = 2 sqrt(k m / 20)
per point, c w dt reached 5 along the softest contact direction of this box, beyond the explicit
limit of 2, and the friction, held against the start slip, reversed that slip every step: through
its third second the box still moved at 0.05-0.3 m/s, its centre height varying by 9.7 mm.)"""
from __future__ import annotations

import numpy as np
import pytest

from modaldef.contact.penalty import FREQ_DT, penalty_defaults, support_compliance
from modaldef.runtime import Scene

from .helpers import scene

DT = 1e-3
SOFT_BOX = dict(shape="box:0.2,0.2,0.2:4,4,4", young=2e5, poisson=0.35, modes=20, damping=[2e-3, 1.0])
REST_SPEED = 1e-2          # [m/s] centre of mass and every render vertex, through the third second
HEIGHT = 3e-3              # [m] centre height against the constraint-contact rest height


def _soft_box(contact, position, orientation=(1.0, 0.0, 0.0, 0.0), **kw):
    body = dict(SOFT_BOX, position=list(position), orientation=list(orientation))
    return Scene.from_dict(scene([body], friction=0.5, contact=contact, dt=DT, **kw))


@pytest.mark.slow
def test_dropped_soft_box_comes_to_rest_with_the_default_penalty():
    # the box of the constraint test resting flat on its face: its rest height
    ref = _soft_box("constraint", [0, 0, 0.1001])
    ref.step(500)
    rest_z = float(ref.body_positions[0, 2])
    assert np.linalg.norm(ref.body_velocities[0]) < 1e-4

    sc = _soft_box("penalty", [0, 0, 0.4], orientation=(0.96, 0.2, 0.1, 0.0))
    sc.step(2000)                                      # fall, bounce, rock, settle
    prev = sc.vertices(0)
    z, v_com, v_vert = [], [], []
    for _ in range(1000):                              # the third second
        sc.step()
        verts = sc.vertices(0)
        z.append(sc.body_positions[0, 2])
        v_com.append(np.linalg.norm(sc.body_velocities[0]))
        v_vert.append(np.linalg.norm(verts - prev, axis=1).max() / DT)
        prev = verts
    z = np.array(z)
    assert max(v_com) < REST_SPEED, max(v_com)
    assert max(v_vert) < REST_SPEED, max(v_vert)
    assert abs(z.mean() - rest_z) < HEIGHT, (z.mean(), rest_z)
    assert np.ptp(z) < 1e-4, np.ptp(z)
    # it sinks into its contact springs, below the constraint rest height, by a fraction of a mm
    assert z.mean() < rest_z


def test_penalty_defaults_follow_the_stability_bounds_and_explicit_values_win():
    sc = _soft_box("penalty", [0, 0, 0.4])
    k, c = sc.world.penalty_stiffness, sc.world.penalty_damping
    w = support_compliance(sc.bodies.bodies[0])
    # the softest support's contact frequency is FREQ_DT / dt, critically damped: c w dt < 2 (the
    # explicit limit) and c > k dt / 2 (below it the held spring gains energy every step)
    assert np.isclose(np.sqrt(k * w) * DT, FREQ_DT)
    assert c * w * DT <= 1.0 + 1e-12
    assert c >= k * DT
    # the static sinking of the box on its face (25 points) is a small fraction of its 0.2 m size
    m = sc.masses[0]
    assert m * 9.81 / (25 * k) < 1e-3 * 0.2
    # a rigid body's support is its mass and rotation only: stiffer
    rigid = Scene.from_dict(scene([dict(SOFT_BOX, modes=0, position=[0, 0, 0.4])], contact="penalty", dt=DT))
    assert rigid.world.penalty_stiffness > 4 * k
    # a given stiffness keeps its value and gets its own damping; a given damping is kept too
    sc2 = _soft_box("penalty", [0, 0, 0.4], penalty_stiffness=2e5)
    assert sc2.world.penalty_stiffness == 2e5
    assert np.isclose(sc2.world.penalty_damping, penalty_defaults(sc2.bodies, DT, 2e5)[1])
    sc3 = _soft_box("penalty", [0, 0, 0.4], penalty_stiffness=3e4, penalty_damping=55.0)
    assert (sc3.world.penalty_stiffness, sc3.world.penalty_damping) == (3e4, 55.0)
    sc4 = _soft_box("penalty", [0, 0, 0.4], penalty_damping=55.0)
    assert (sc4.world.penalty_stiffness, sc4.world.penalty_damping) == (k, 55.0)
