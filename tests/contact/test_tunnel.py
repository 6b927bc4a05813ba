"""Object-object tunnelling: the speed limit of body-body contact for thin bodies.

Body pairs are checked for overlap at the end of each (sub)step, and a point found inside the other
body is backed up to the time it first touched (grounds are planes and are never crossed).  Two
thin bodies are caught as long as one step's relative travel leaves some of their points inside
each other: safely below half their combined thickness along the motion.  A relative travel of
more than both thicknesses in one step can carry one through the other unseen (no swept or
conservative-advancement test between bodies yet); the second test records that limit."""
from __future__ import annotations

import pytest

from modaldef.scene import Scene

from .helpers import box, scene

PLATE = "box:0.3,0.3,0.02:3,3,1"        # 2 cm thick
DT = 1e-3


def _plates(speed):
    a = box([0, 0, 0], shape=PLATE, friction=0.0, modes=6)
    b = box([0, 0, 0.1], shape=PLATE, velocity=[0, 0, -speed], friction=0.0, modes=6)
    sc = Scene.from_dict(scene([a, b], ground=False, gravity=[0, 0, 0], dt=DT))
    for _ in range(int(0.3 / (speed * DT)) + 20):
        sc.step()
    return sc


def test_thin_plates_collide_below_half_their_thickness_per_step():
    sc = _plates(20.0)                     # 20 mm a step: half the 40 mm they have together
    assert sc.positions[1, 2] - sc.positions[0, 2] >= 0.02 - 1e-3     # B stayed on top of A
    assert sc.velocities[1, 2] - sc.velocities[0, 2] >= -1e-6          # and no longer approaches


@pytest.mark.xfail(strict=True, reason="known limit: no swept test between bodies; a relative travel "
                                        "of more than both thicknesses in one step passes through")
def test_thin_plates_tunnel_beyond_both_thicknesses_per_step():
    sc = _plates(150.0)                    # 150 mm a step against 40 mm of plates
    assert sc.positions[1, 2] - sc.positions[0, 2] >= 0.02 - 1e-3
