"""Static friction holds: a soft box (E = 1e5 Pa) resting on a slope below atan(mu), or on flat
ground, under exact Coulomb friction does not creep.  (It crept at up to 4e-5 m/s: the sticking
solve fell back to the staggered friction iterations whenever its start impulse pushed a contact
past the budget it checked separately, and its regularization left a slip of eps * lambda every
step.)"""
from __future__ import annotations

import numpy as np
import pytest

from modaldef.runtime import Scene

from .helpers import box, scene

DT = 4e-3
MU = 0.5
SETTLE = 2.5        # [s] released 0.1 mm above the slope, it lands, rocks and rings down
WINDOW = 2.5        # [s] then it must stay put
MAX_SPEED = 1e-5    # [m/s] of the centre of mass at any step (what is left of the ringing)
MAX_DRIFT = 1e-8    # [m/s] mean speed of the centre of mass over the window (the creep)


@pytest.mark.slow
@pytest.mark.parametrize("slope", [0.0, 0.8])
def test_soft_box_sticks_without_creep(slope):
    theta = slope * np.arctan(MU)
    n = np.array([-np.sin(theta), 0.0, np.cos(theta)])
    q = [np.cos(theta / 2), 0.0, -np.sin(theta / 2), 0.0]
    body = box([0, 0, 1.0], shape="box:0.2,0.2,0.2:3,3,3", modes=12, young=1e5, orientation=q)
    ground = [dict(point=[0, 0, 0], normal=list(n), friction=MU)]
    probe = Scene.from_dict(scene([body], ground=ground, friction_model="coulomb", dt=DT))
    body["position"] = list(np.array([0, 0, 1.0]) - (probe.min_ground_gap() - 1e-4) * n)
    sc = Scene.from_dict(scene([body], ground=ground, friction_model="coulomb", dt=DT))
    sc.step(int(round(SETTLE / DT)))
    p0 = sc.body_positions[0].copy()
    speed = []
    for _ in range(int(round(WINDOW / DT))):
        sc.step()
        speed.append(float(np.linalg.norm(sc.body_velocities[0])))
    drift = float(np.linalg.norm(sc.body_positions[0] - p0)) / WINDOW
    assert max(speed) < MAX_SPEED, max(speed)
    assert drift < MAX_DRIFT, drift
    assert sc.contact_count >= 4
