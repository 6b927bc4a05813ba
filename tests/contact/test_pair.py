"""Object-object contact: head-on collision without friction or gravity."""
from __future__ import annotations

import numpy as np

from modaldef.runtime import Scene

from .helpers import box, scene


def test_head_on_collision_conserves_momentum_and_separates():
    bodies = [box([-0.16, 0.0, 0.0], velocity=[1.5, 0, 0], friction=0.0, damping=[1e-4, 0.0]),
              box([0.16, 0.03, 0.02], velocity=[-1.0, 0, 0], friction=0.0, damping=[1e-4, 0.0],
                  density=500)]
    sc = Scene.from_dict(scene(bodies, ground=False, gravity=[0, 0, 0]))
    m = sc.masses
    P0 = (m[:, None] * sc.body_velocities).sum(axis=0)
    touched = 0
    for _ in range(250):
        sc.step()
        touched = max(touched, sc.contact_count)
    P1 = (m[:, None] * sc.body_velocities).sum(axis=0)
    scale = np.sum(m * np.linalg.norm(sc.body_velocities, axis=1)) + np.sum(m * np.linalg.norm([[1.5, 0, 0], [1, 0, 0]], axis=1))
    assert touched > 0
    assert np.linalg.norm(P1 - P0) <= 1e-6 * scale
    # they bounced apart: relative velocity reversed, and no overlap at the end
    assert sc.body_velocities[1, 0] - sc.body_velocities[0, 0] > 0
    assert sc.body_positions[1, 0] - sc.body_positions[0, 0] > 0.2


def _total_energy(sc):
    e = sc.energies()
    return float(e["kinetic"].sum() + e["elastic"].sum())


def test_head_on_collision_adds_no_energy():
    # frictionless, no gravity, undamped modes: the impulses at the contact points only take energy
    # out (inelastic), the held forces keep the points where they are (no work) and penetrations are
    # moved out by a position projection (no velocity); pushing them out with held forces instead
    # gave the bodies the push's separating speed, +0.57 J of 11 J over this collision.
    # 7 modes: the box's eigenvalues come in pairs (its mesh is symmetric about the main diagonal:
    # 19835 x2, 21066, 21144 x2, 21992 x2), and 6 would keep one vector of the last pair, which
    # round-off picks (the BLAS kernel the CPU gets): the collision, its energy loss (36% to 44% of
    # E0 over the vectors tried) and whether anything rose then differed from machine to machine.
    # (Some of those vectors, and 5 modes, show a rise of up to 3e-6 E0 in the steps of sustained
    # contact, which shrinks with dt: a time-step error of the held forces, not round-off, and a
    # known limit of this check.)
    bodies = [box([-0.16, 0.0, 0.0], velocity=[1.5, 0, 0], friction=0.0, damping=[0.0, 0.0], modes=7),
              box([0.16, 0.03, 0.02], velocity=[-1.0, 0, 0], friction=0.0, damping=[0.0, 0.0], density=500,
                  modes=7)]
    sc = Scene.from_dict(scene(bodies, ground=False, gravity=[0, 0, 0]))
    E0 = _total_energy(sc)
    lowest, rise, touched = E0, 0.0, 0
    for _ in range(250):
        sc.step()
        touched = max(touched, sc.contact_count)
        E = _total_energy(sc)
        rise = max(rise, E - lowest)
        lowest = min(lowest, E)
    assert touched > 0
    assert rise <= 1e-9 * E0, rise                   # round-off: nothing rises above the lowest so far
    assert _total_energy(sc) < E0
    # and they separated: moving apart, out of contact
    assert sc.body_velocities[1, 0] - sc.body_velocities[0, 0] > 0.5
    assert sc.contact_count == 0
