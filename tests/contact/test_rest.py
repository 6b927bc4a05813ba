"""Rest on a frictional ground: a box and an embedded blob dropped on the ground come to rest, and
their total energy (rigid kinetic + modal + gravitational) never rises over 10 s at rest, with
either friction model."""
from __future__ import annotations

import numpy as np
import pytest

from modaldef.runtime import Scene

from .helpers import box, scene

DT = 4e-3
REST_SPEED = 1e-4      # [m/s] the fastest point (|v| + |w| size/2) after settling
ROUND_OFF = 1e-12      # [J] allowed rise of the total energy at rest: a few thousand ulps of the 5-8 J
SETTLE = {"box": 2.0, "blob": 6.0}   # [s] from release (the blob rocks on its legs for a while)


def _body(which):
    if which == "box":
        return box([0, 0, 0], orientation=[0.96, 0.2, 0.1, 0.0], young=1e6)
    # the 162-vertex blob embedded in a 4-cell lattice
    return dict(shape="blob:0.3:2", embed=True, lattice=4, modes=12, young=2e5, poisson=0.4, density=1000,
                damping=[1e-3, 1.0], orientation=[0.98, 0.1, 0.15, 0.0])


def _dropped(which, model):
    """The body 2 cm above a mu = 0.5 ground, tilted."""
    body = _body(which)
    body["position"] = [0, 0, 1.0]
    probe = Scene.from_dict(scene([body], friction=0.5, friction_model=model, dt=DT))
    body["position"] = [0, 0, 1.0 - probe.min_ground_gap() + 0.02]
    return Scene.from_dict(scene([body], friction=0.5, friction_model=model, dt=DT))


def _total_energy(sc):
    e = sc.energies()
    return float(e["kinetic"].sum() + e["elastic"].sum() + e["potential"].sum())


@pytest.mark.slow
@pytest.mark.parametrize("model", ["clamped", "coulomb"])
@pytest.mark.parametrize("which", ["box", "blob"])
def test_dropped_body_comes_to_rest_and_gains_no_energy(which, model):
    sc = _dropped(which, model)
    size = sc.bodies.bodies[0].size
    sc.step(int(round(SETTLE[which] / DT)))
    energy, speed, gap = [], [], []
    for _ in range(int(round(10.0 / DT))):                               # 10 s at rest
        sc.step()
        energy.append(_total_energy(sc))
        speed.append(np.linalg.norm(sc.body_velocities[0]) + 0.5 * size * np.linalg.norm(sc.body_angular_velocities[0]))
        gap.append(sc.min_ground_gap())
    energy = np.array(energy)
    rise = np.max(energy - np.minimum.accumulate(energy))                # above the lowest energy so far
    assert max(speed) < REST_SPEED, max(speed)
    assert rise <= ROUND_OFF, rise
    assert min(gap) >= -sc.world.penetration_tolerance
    assert sc.contact_count >= 3
