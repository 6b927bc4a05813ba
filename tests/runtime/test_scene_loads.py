"""Scene loads: apply_force holds for one step, hold_force until released, apply_impulse at once;
each changes momentum by exactly its impulse (a = F / m, dL/dt = r x F)."""
from __future__ import annotations

import numpy as np
import pytest

import modaldef
from modaldef import OptionError, Points


def _scene():
    body = {"shape": "box:0.2,0.2,0.2:2,2,2", "young": 1e5, "modes": 6, "position": [0, 0, 1],
            "damping": [1e-4, 0.5]}
    return modaldef.Scene.from_dict({"dt": 1e-3, "gravity": [0, 0, 0], "body": [body]})


def test_apply_force_lasts_one_step_and_hold_force_until_released():
    s = _scene()
    m = float(s.masses[0])
    s.apply_force(0, None, [2.0, 0.0, 0.0])          # at the centre of mass, for the next step only
    s.step(10)
    np.testing.assert_allclose(s.body_velocities[0], [2.0 / m * 1e-3, 0.0, 0.0], rtol=1e-9, atol=1e-15)
    h = s.hold_force(0, None, [0.0, 3.0, 0.0])
    s.step(100)
    np.testing.assert_allclose(s.body_velocities[0], [2.0 / m * 1e-3, 3.0 / m * 0.1, 0.0], rtol=1e-9, atol=1e-12)
    h.set([0.0, 0.0, 0.0])
    v = s.body_velocities[0]
    s.step(5)
    np.testing.assert_allclose(s.body_velocities[0], v, rtol=1e-12, atol=1e-15)
    h.release()
    assert s.held_forces == ()


def test_a_force_off_the_centre_of_mass_spins_the_body_and_loads_its_modes():
    s = _scene()
    # the render vertex nearest a corner: r x F about the centre of mass
    p = s.surface_point(0, s.body_positions[0] + [0.1, 0.1, 0.1])
    r = s.point_positions(0, p)[0] - s.body_positions[0]
    L0 = s.body_angular_momenta[0]
    s.apply_force(0, p, [0.0, 0.0, 1.0])
    s.step(1)
    np.testing.assert_allclose(s.body_angular_momenta[0] - L0, np.cross(r, [0.0, 0.0, 1.0]) * 1e-3,
                               rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(s.body_velocities[0] * s.masses[0], [0, 0, 1e-3], rtol=1e-9, atol=1e-15)
    assert np.any(s.modal_state(0)[1] != 0)         # and it deforms the body


def test_impulse_changes_momentum_at_once():
    s = _scene()
    s.apply_impulse(0, Points.vertices([0]), [0.0, 0.0, 0.5])
    np.testing.assert_allclose(s.body_velocities[0] * s.masses[0], [0, 0, 0.5], rtol=1e-12)


def test_bad_body_and_points_are_named():
    s = _scene()
    with pytest.raises(OptionError, match="body 3 is not in the scene"):
        s.apply_force(3, None, [0, 0, 1])
    with pytest.raises(OptionError, match="render vertex ids"):
        s.pin(0, Points.vertices([10 ** 6]))
    with pytest.raises(OptionError, match="shape"):
        s.hold_force(0, Points.vertices([0, 1]), [[0, 0, 1]])
