"""Object-object tunnelling: thin and fast bodies do not pass through each other.

Body pairs are checked for overlap at the end of each (sub)step, and a point found inside the other
body is backed up to the time it first touched (grounds are planes and are never crossed).  On its
own that catches two thin bodies only while one step's relative travel leaves some of their points
inside each other (safely below half their combined thickness along the motion).  A pair whose
relative travel over a sub-step could exceed a third of the thinner body's thickness (a bound from
the velocities, spins and modal energies, not an estimate) and whose swept boxes meet is also
tested at samples inside the sub-step, spaced by that third, and backed up to the first touch from
the first sample that shows a crossing.

Remaining limits: at most `max_sweep_samples` (64) samples a sub-step, so relative travel beyond
about 21 thicknesses per sub-step can still tunnel; the thickness is the rest surface's smallest
width over a few directions, so a thin part of a thick body (a fin) is sampled too coarsely; a
crossing is seen through a vertex inside the other body, so an edge-through-edge crossing with no
vertex inside, or a corner that clips less than a sample spacing, is missed (as at the end of a
step); penalty contact has no back-up and no swept test.
"""
from __future__ import annotations

import dataclasses
import sys

import numpy as np
import pytest

from modaldef.rigid import quaternion as quat
from modaldef.runtime import Scene

from .helpers import box, scene

PLATE = "box:0.3,0.3,0.02:3,3,1"        # 2 cm thick
CUBE = "box:0.04,0.04,0.04:2,2,2"       # 4 cm
PLATE_HALF = 0.01                       # the plate's half thickness [m]
# The cube's elastic eigenvalues come in pairs (its mesh is symmetric about the main diagonal):
# 4.96e9 x2, 5.27e9, 5.29e9 x2, 5.50e9 x2.  Its model in the impacts below keeps whole pairs, 5 modes:
# 6 would keep one vector of the pair at 5.50e9, and which one is round-off's choice (the BLAS
# kernel the CPU gets), so the trajectory, and whether the cube's centre stayed above the bound,
# differed from machine to machine.  (With 7, both vectors of that pair, the impact at 250 m/s
# tilts the cube and spins it at ~160 rad/s, and a corner ends the next steps 2-4 mm inside the
# plate, its centre 0.3 mm below the bound: a known limit of the contacts of a fast-spinning corner,
# not a tunnelling.)
CUBE_MODES = 5
DT = 1e-3
STEP = sys.modules["modaldef.runtime.step"]


def _plates(speed, swept=True):
    a = box([0, 0, 0], shape=PLATE, friction=0.0, modes=6)
    b = box([0, 0, 0.1], shape=PLATE, velocity=[0, 0, -speed], friction=0.0, modes=6)
    sc = Scene.from_dict(scene([a, b], ground=False, gravity=[0, 0, 0], dt=DT))
    sc.world = dataclasses.replace(sc.world, swept=swept)
    backups = 0
    for _ in range(int(0.3 / (speed * DT)) + 20):
        sc.step()
        backups += sc.info.n_backups
    return sc, backups


def test_thin_plates_collide_below_half_their_thickness_per_step():
    sc, _ = _plates(20.0)                  # 20 mm a step: half the 40 mm they have together
    assert sc.body_positions[1, 2] - sc.body_positions[0, 2] >= 0.02 - 1e-3     # B stayed on top of A
    assert sc.body_velocities[1, 2] - sc.body_velocities[0, 2] >= -1e-6          # and no longer approaches


@pytest.mark.parametrize("speed", [150.0, 400.0])
def test_thin_plates_collide_beyond_both_thicknesses_per_step(speed):
    # 150 and 400 mm a step against 40 mm of plates: no end of a step sees them overlap
    sc, _ = _plates(speed, swept=False)
    assert sc.body_positions[1, 2] - sc.body_positions[0, 2] < -0.5                # without the sweep: through
    sc, backups = _plates(speed)
    assert backups >= 1
    assert sc.body_positions[1, 2] - sc.body_positions[0, 2] >= 0.02 - 1e-3     # B stayed on top of A
    assert sc.body_velocities[1, 2] - sc.body_velocities[0, 2] >= -1e-6          # and no longer approaches


def _cube_at_plate(v_normal, v_tangent, tilt_deg, swept=True, steps=25, offset=0.0, record=None):
    """A 4 cm cube shot at a 2 cm plate tilted by tilt_deg about x, with velocity v_normal [m/s]
    into it and v_tangent along it (x), aimed to touch the plate's centre (shifted by `offset` [m]
    along the normal) 0.4 ms after the start.  Stiff bodies (1 GPa: waves at 1000 m/s, well above
    the impact speeds), frictionless, no gravity, no ground.  Returns (scene, its plate normals and
    the cube's heights over the plate's mid-plane at each step's end, back-ups, momenta).  A dict
    `record` gets, per step's end, "depth": how far the cube's deepest surface vertex is below the
    plate's near face (its signed distance to the plate's mid-plane, less the half thickness,
    negated: > 0 inside), "plate_flex": the plate's largest elastic displacement, and
    "penetration": the step's max_penetration; and "energy0", "momentum0": the total energy and
    the cube's momentum at the start."""
    q = quat.from_rotation_vector(np.array([np.radians(tilt_deg), 0.0, 0.0]))
    R = quat.to_matrix(q)
    n, t = R @ [0, 0, 1.0], R @ [1.0, 0, 0]
    v = -v_normal * n + v_tangent * t
    start = (0.03 + offset) * n - 0.4e-3 * v                # 0.03: the plate's and cube's half widths
    bodies = [box([0, 0, 0], shape=PLATE, friction=0.0, young=1e9, orientation=q.tolist()),
              box(start.tolist(), shape=CUBE, velocity=v.tolist(), friction=0.0, young=1e9,
                  modes=CUBE_MODES)]
    sc = Scene.from_dict(scene(bodies, ground=False, gravity=[0, 0, 0], dt=DT))
    sc.world = dataclasses.replace(sc.world, swept=swept)
    momenta, heights, backups = [sc.masses @ sc.body_velocities], [], 0
    if record is not None:
        record.update(depth=[], plate_flex=[], penetration=[], energy0=sc.energy(),
                      momentum0=sc.masses[1] * sc.body_velocities[1])
    for _ in range(steps):
        sc.step()
        backups += sc.info.n_backups
        normal = quat.to_matrix(sc.body_orientations[0]) @ [0, 0, 1.0]
        heights.append(normal @ (sc.body_positions[1] - sc.body_positions[0]))
        momenta.append(sc.masses @ sc.body_velocities)
        if record is not None:
            d = (sc.surface_positions(1) - sc.body_positions[0]) @ normal
            record["depth"].append(PLATE_HALF - float(d.min()))
            record["plate_flex"].append(float(np.abs(sc.displacements(0)).max()))
            record["penetration"].append(sc.info.max_penetration)
    return sc, np.array(heights), backups, np.array(momenta)


@pytest.mark.parametrize("v_normal,v_tangent,tilt", [(250, 0, 0), (200, 100, 30), (300, -50, 75),
                                                     (150, 150, 120)])
def test_fast_cube_bounces_off_a_thin_plate_at_an_angle(v_normal, v_tangent, tilt):
    # 150-300 mm a step into 2 cm of plate (face on, then sideways into tilted plates).  Physical
    # bounds, not a trajectory: the impact's details (which corner leads, how fast the cube spins
    # afterwards: up to ~1400 rad/s) turn on round-off, what a caught impact must do does not.
    q = quat.from_rotation_vector(np.array([np.radians(tilt), 0.0, 0.0]))
    n0 = quat.to_matrix(q) @ [0, 0, 1.0]                  # the plate's normal at the start

    # without the swept test the cube ends up far behind the plate: every bound below on depth fails
    rec = {}
    _, heights, _, _ = _cube_at_plate(v_normal, v_tangent, tilt, swept=False, record=rec)
    assert heights[-1] < -1.0 and max(rec["depth"]) > 1.0

    rec = {}
    sc, heights, backups, _ = _cube_at_plate(v_normal, v_tangent, tilt, record=rec)
    tol = sc.world.penetration_tolerance                  # 69 um here (1e-3 of the smallest body size)
    assert backups >= 1
    # never through the plate: every vertex of the cube stays, at every step's end, ten penetration
    # tolerances (0.7 mm) on the near side of the plate's mid-plane, counted from the plate's rest
    # shape less its own flexing (up to 1 mm).  A vertex past the mid-plane is nearer the far face
    # and would be pushed out there: that is tunnelling.  Seen: 0.16 mm deep at most here; up to
    # 3.6 mm (52 tolerances: a corner of the cube spinning at ~1000 rad/s) with the speeds changed by
    # 0.3 % and the tilt by 0.2 degrees, so a bound of a few tolerances would be a trajectory detail
    depth, flex = np.array(rec["depth"]), np.array(rec["plate_flex"])
    assert np.all(depth <= PLATE_HALF - 10 * tol + flex), (depth - flex).max() / tol
    # the contacts agree: the deepest penetration they report stays short of the mid-plane too
    assert max(rec["penetration"]) <= PLATE_HALF - 10 * tol
    # and so the centre stays a half width above the near face, less that depth
    assert heights.min() >= 0.02 + 10 * tol - flex.max()
    # rebound: the relative normal velocity reverses, with a restitution 0 < e <= 1 (seen 0.01-0.32)
    normal = quat.to_matrix(sc.body_orientations[0]) @ [0, 0, 1.0]
    e = normal @ (sc.body_velocities[1] - sc.body_velocities[0]) / v_normal
    assert 0.0 < e <= 1.0
    # energy: no gravity, no ground, so the kinetic energy at the end plus the elastic energy left
    # (the modes' damping takes most) is at most the kinetic energy before (seen: 3-43 % of it)
    assert sc.energy() <= rec["energy0"] * (1 + 1e-6)
    # friction: frictionless (mu = 0), so the cube's momentum change along the plate is only what
    # contact normals off the plate's normal give: those of the faces of the cube, which spins up
    # during the impact, and of the flexing plate; bounded here by 0.2 (normals within 11 degrees).
    # Seen: 0.009-0.10, and up to 0.115 with the speeds and tilt changed as above
    dp = sc.masses[1] * sc.body_velocities[1] - rec["momentum0"]
    dp_n = dp @ n0
    dp_t = np.linalg.norm(dp - dp_n * n0)
    mu = 0.0
    assert dp_n > 0 and dp_t <= mu * dp_n + 0.2 * dp_n


def test_momentum_is_conserved_across_a_caught_impact():
    # frictionless, no gravity, no ground: the impulses and held forces of the caught impact act
    # equally and oppositely on the two bodies, the back-ups and position corrections change no
    # velocity
    sc, heights, backups, momenta = _cube_at_plate(200, 100, 30)
    assert backups >= 1 and heights.min() > 0.02
    scale = float(np.sum(sc.masses * np.linalg.norm(sc.body_velocities, axis=1))) + np.linalg.norm(momenta[0])
    assert np.max(np.linalg.norm(momenta - momenta[0], axis=1)) <= 1e-6 * scale


def _sample_count(monkeypatch):
    """Count the swept test's samples inside sub-steps (its geometries of some bodies only)."""
    calls = [0]
    inner = STEP.geometry

    def counted(bodies, cm, state, only=None):
        calls[0] += only is not None
        return inner(bodies, cm, state, only)

    monkeypatch.setattr(STEP, "geometry", counted)
    return calls


@pytest.mark.parametrize("case", ["over the face", "past the edge"])
def test_a_fast_close_pass_is_not_backed_up(case, monkeypatch):
    # 100 m/s past the plate, 3 mm clear of its face (both tilted 45 degrees: the bounding boxes
    # overlap all the way) or of its edge: the swept test samples the sub-steps (the pair is fast
    # and close) but finds nothing, and the motion is the same as without it, bit for bit
    tilt = 45.0 if case == "over the face" else 0.0
    q = quat.from_rotation_vector(np.array([np.radians(tilt), 0.0, 0.0]))
    R = quat.to_matrix(q)
    if case == "over the face":
        start, v = (0.01 + 0.02 + 0.003) * R[:, 2] - 0.3 * R[:, 1], 100.0 * R[:, 1]
    else:
        start, v = np.array([0.15 + 0.02 + 0.003, 0.0, 0.3]), np.array([0, 0, -100.0])

    def run(swept):
        bodies = [box([0, 0, 0], shape=PLATE, friction=0.0, young=1e9, orientation=q.tolist()),
                  box(start.tolist(), shape=CUBE, velocity=v.tolist(), friction=0.0, young=1e9,
                      orientation=q.tolist())]
        sc = Scene.from_dict(scene(bodies, ground=False, gravity=[0, 0, 0], dt=DT))
        sc.world = dataclasses.replace(sc.world, swept=swept)
        out, backups = [], 0
        for _ in range(8):
            sc.step()
            backups += sc.info.n_backups
            out.append(np.concatenate([sc.body_positions.ravel(), sc.body_velocities.ravel(), sc.body_orientations.ravel()]))
        return np.array(out), backups

    samples = _sample_count(monkeypatch)
    with_sweep, backups = run(True)
    assert samples[0] > 0 and backups == 0
    without, _ = run(False)
    assert np.array_equal(with_sweep, without)
    assert np.allclose(with_sweep[-1][3:6], start + 8 * DT * v)    # it flew straight by
