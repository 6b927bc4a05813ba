"""Scene.apply_force: a held force gives a = F / m, a second call replaces the first, zeros remove it."""
from __future__ import annotations

import numpy as np

import modaldef


def _scene():
    body = {"shape": "box:0.2,0.2,0.2:2,2,2", "young": 1e5, "modes": 6, "position": [0, 0, 1],
            "damping": [1e-4, 0.5]}
    return modaldef.Scene.from_dict({"dt": 1e-3, "gravity": [0, 0, 0], "body": [body]})


def test_apply_force_accelerates_replaces_and_is_removed_by_zeros():
    s = _scene()
    m = float(s.masses[0])
    s.apply_force(0, [2.0, 0.0, 0.0])
    s.apply_force(0, [0.0, 3.0, 0.0])        # replaces: no x force any more
    s.step(100)
    np.testing.assert_allclose(s.velocities[0], [0.0, 3.0 / m * 0.1, 0.0], rtol=1e-9, atol=1e-12)
    s.apply_force(0, [0.0, 0.0, 0.0])
    v = s.velocities[0]
    s.step(50)
    np.testing.assert_allclose(s.velocities[0], v, rtol=1e-12, atol=1e-15)
    # off the centre of mass it also spins the body: dL/dt = r x F
    s.apply_force(0, [0.0, 0.0, 1.0], point=s.positions[0] + [0.1, 0.0, 0.0])
    L0 = s.angular_momenta[0]
    s.step(10)
    np.testing.assert_allclose(s.angular_momenta[0] - L0, np.cross([0.1, 0.0, 0.0], [0.0, 0.0, 1.0]) * 0.01,
                               rtol=1e-6, atol=1e-12)
