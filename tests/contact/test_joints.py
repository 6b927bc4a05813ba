"""Ball joints: the joined points stay together (body to body, and body to world)."""
from __future__ import annotations

import numpy as np
import pytest

from modaldef.rigid.motion import world_points
from modaldef.runtime import Scene

from .helpers import box, scene


def _joint_error(sc):
    err = 0.0
    rows = sc.world.joint_rows
    for r in range(0, len(rows), 3):
        a, pa = int(rows.body_a[r]), int(rows.pts_a[r, 0])
        p = world_points(sc.bodies, sc.state, a, slice(pa, pa + 1))[0]
        b = int(rows.body_b[r])
        q = world_points(sc.bodies, sc.state, b, slice(int(rows.pts_b[r, 0]), int(rows.pts_b[r, 0]) + 1))[0] \
            if b >= 0 else rows.world_b[r]
        err = max(err, float(np.linalg.norm(p - q)))
    return err


def hanging_chain() -> Scene:
    """A two-box chain hanging from the world at a corner, swinging and spinning under gravity."""
    bodies = [box([0.0, 0.0, 1.0], angular_velocity=[0, 2.0, 0]),
              box([0.2, 0.0, 1.0], velocity=[0, 0.5, 0], angular_velocity=[1.0, 0, 0])]
    joints = [dict(bodies=[0], point=[-0.1, -0.1, 1.1]), dict(bodies=[0, 1], point=[0.1, 0.0, 1.0])]
    return Scene.from_dict(scene(bodies, ground=False, joint=joints))


def worst_joint_error(sc, steps: int) -> float:
    """The largest separation of joined points [m] over `steps` steps of `sc`."""
    worst = 0.0
    for _ in range(steps):
        sc.step()
        worst = max(worst, _joint_error(sc))
    return worst


@pytest.mark.slow
def test_ball_joints_hold_points_together():
    sc = hanging_chain()
    size = sc.bodies.bodies[0].size
    worst = worst_joint_error(sc, 600)
    assert worst <= 1e-6 * size, worst
    # and it moved (the chain swings)
    assert np.linalg.norm(sc.body_velocities) > 0.1
