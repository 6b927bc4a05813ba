"""The live scene viewer's logic without a browser, checked on physics.

grab a body and drag it up (it lifts off the ground against gravity, light and heavy alike), the
grabbed point is the one picked and moves with the body, release = throw (it keeps its velocity),
the grab force is capped, a poke is the impulse it says, pause / single step / reset, gravity
switch, and the real-time clock: never ahead of the wall clock, slower than it (and saying so)
when the steps cannot keep up.  Also Scene.hold_force / release_force, which the grab uses.
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

import modaldef
from modaldef.errors import OptionError
from modaldef.rigid import quaternion as quat
from modaldef.viewer.controller import MAX_ACCEL, POKE_SPEED, ViewerController

BOX = "box:0.2,0.2,0.2:2,2,2"          # 0.2 m cube, 26 surface vertices, 6 modes: fast to step
REST_Z = 0.1005                          # its centre just above the ground (0.5 mm clear)


def scene_dict(*, gravity=True, ground=True, density=1000.0, position=(0.0, 0.0, REST_Z), velocity=(0, 0, 0)):
    body = {"shape": BOX, "young": 1e5, "modes": 6, "density": density, "position": list(position),
            "velocity": list(velocity), "damping": [1e-4, 0.5]}
    d = {"dt": 1e-3, "gravity": [0, 0, -9.81] if gravity else [0, 0, 0], "body": [body]}
    if ground:
        d["ground"] = [{"point": [0, 0, 0], "normal": [0, 0, 1]}]
    return d


def controller(**kw) -> ViewerController:
    spec = scene_dict(**kw)
    return ViewerController(lambda: modaldef.Scene.from_dict(spec))


def run_for(c: ViewerController, seconds: float, tick: float = 0.02) -> None:
    """Advance simulated time by `seconds` in display-sized ticks, as the simulation thread does but
    without its wall-time budget (so that a loaded machine cannot change the result)."""
    for _ in range(round(seconds / tick)):
        c.advance(tick, budget=math.inf)


def grab_top(c: ViewerController, xy=(0.03, 0.02)):
    """Grab the top face of body 0 by a ray straight down through (x, y); the camera looks along +y."""
    x = c.scene.body_positions[0]
    hit = c.pick([x[0] + xy[0], x[1] + xy[1], 1.0], [0, 0, -1])
    assert hit is not None and hit.body == 0
    return hit, c.grab(hit, view_direction=[0, 1, 0])


@pytest.mark.parametrize("density", [200.0, 5000.0])
def test_dragging_up_lifts_the_body_off_the_ground(density):
    c = controller(density=density)
    run_for(c, 0.1)
    assert c.scene.contact_count > 0                      # resting on the ground
    z0 = c.scene.body_positions[0, 2]
    hit, g = grab_top(c)
    target = hit.position + [0.0, 0.0, 0.2]
    c.drag_to(target)
    run_for(c, 1.2)
    # The body followed the pointer up, off the ground, against gravity ...
    assert c.scene.body_positions[0, 2] - z0 > 0.14
    assert c.scene.contact_count == 0 and c.scene.min_ground_gap() > 0.1
    # ... the grabbed point hangs just below the pointer (sag = g / (2 pi f)^2, the same for any mass) ...
    p = c.point_position(0, g.point)
    sag = 9.81 / (2 * np.pi * c.grab_hz) ** 2
    assert np.linalg.norm(p - (target - [0, 0, sag])) < 0.4 * sag + 0.01
    # ... held by a force that carries its weight.
    assert c.grab_force()[2] == pytest.approx(c.masses[0] * 9.81, rel=0.25)


def test_the_grabbed_point_is_the_picked_one_and_moves_with_the_body():
    c = controller(gravity=False, ground=False, position=(0, 0, 0))
    hit, g = grab_top(c, xy=(0.06, -0.04))
    np.testing.assert_allclose(hit.position, [0.06, -0.04, 0.1], atol=1e-6)   # where the ray meets the top face
    np.testing.assert_allclose(c.point_position(0, g.point), hit.position, atol=1e-9)
    # Pull it sideways and down: the body swings and turns; the grabbed point stays the same material point.
    c.drag_to(hit.position + [0.25, 0.0, -0.15])
    run_for(c, 1.0)
    R = quat.to_matrix(c.scene.body_orientations[0])
    assert np.degrees(np.arccos((np.trace(R) - 1) / 2)) > 10          # it turned
    p = c.point_position(0, g.point)
    local = R.T @ (p - c.scene.body_positions[0])
    assert np.linalg.norm(local - g.local) < 0.01 * c.size             # same body-frame point, up to deformation
    assert np.linalg.norm(p - (hit.position + [0.25, 0.0, -0.15])) < 0.02   # and it is the point that was pulled there
    pts, _ = c.frame().grabs[0]
    np.testing.assert_allclose(pts, p, atol=1e-5)


def test_release_throws_the_body():
    c = controller(gravity=False, ground=False, position=(0, 0, 0))
    hit, _ = grab_top(c)
    u = np.array([1.0, 0.0, 0.5])                          # the pointer moves at 1.1 m/s
    pointer = hit.position.copy()
    for _ in range(40):                                    # 0.8 s of dragging, pointer events every 20 ms
        pointer = pointer + 0.02 * u
        c.drag_to(pointer)
        c.advance(0.02, budget=math.inf)
    v = c.scene.body_velocities[0]
    assert v @ u / (u @ u) > 0.8 and np.linalg.norm(np.cross(v, u)) < 0.3 * np.linalg.norm(u) ** 2
    assert c.release() and not c.grabs and c.scene.held_forces == ()
    v0, x0, t0 = c.scene.body_velocities[0], c.scene.body_positions[0], c.sim_time
    run_for(c, 0.5)
    # Free flight: the velocity it had when let go, kept (no force, no gravity).
    np.testing.assert_allclose(c.scene.body_velocities[0], v0, atol=1e-9)
    np.testing.assert_allclose(c.scene.body_positions[0], x0 + v0 * (c.sim_time - t0), atol=1e-9)


def test_the_grab_force_is_capped():
    c = controller(gravity=False, ground=False, position=(0, 0, 0))
    hit, _ = grab_top(c)
    c.drag_to(hit.position + [50.0, 0, 0])
    c.single_step(3)
    f = c.grab_force()
    assert np.linalg.norm(f) == pytest.approx(MAX_ACCEL * c.masses[0], rel=1e-9)
    assert f[0] > 0.99 * np.linalg.norm(f)


def test_a_click_pokes_with_the_impulse_it_says():
    c = controller(gravity=False, ground=False, position=(0, 0, 0))
    d = np.array([1.0, 0.0, 0.0])
    o = np.array([-1.0, 0.05, 0.04])                       # hits the -x face off centre
    hit = c.pick(o, d)
    j = c.poke(hit, d)
    np.testing.assert_allclose(j, POKE_SPEED * c.masses[0] * d)
    L0 = c.scene.body_angular_momenta[0]
    c.single_step(2)
    np.testing.assert_allclose(c.scene.body_velocities[0], j / c.masses[0], rtol=1e-9, atol=1e-12)   # held over one step
    np.testing.assert_allclose(c.scene.body_angular_momenta[0] - L0, np.cross(hit.position, j), rtol=1e-6, atol=1e-12)
    assert c.scene.held_forces == ()
    assert c.click([5, 5, 5], [0, 0, 1]) == "miss"
    assert c.click(o, d) == "poke"


def test_pause_single_step_and_reset_restore_the_start():
    c = controller()
    x0, v0 = c.scene.body_positions, c.scene.body_velocities
    hit, _ = grab_top(c)
    c.drag_to(hit.position + [0.1, 0, 0.2])
    run_for(c, 0.3)
    c.set_paused(True)
    t = c.sim_time
    assert c.advance(0.5) == 0 and c.sim_time == t          # paused: time stands still
    c.single_step()
    assert c.sim_time == pytest.approx(t + c.steps_per_frame * c.dt)
    assert c.steps_per_frame == round(1 / (60 * c.dt))
    c.set_paused(False)
    assert c.advance(0.01, budget=math.inf) == 10
    assert np.linalg.norm(c.scene.body_positions[0] - x0[0]) > 0.05
    assert c.reset()
    assert c.sim_time == 0.0 and c.steps == 0 and c.grabs == {} and c.scene.held_forces == ()
    np.testing.assert_array_equal(c.scene.body_positions, x0)
    np.testing.assert_array_equal(c.scene.body_velocities, v0)
    np.testing.assert_allclose(c.scene.vertices(0), modaldef.Scene.from_dict(scene_dict()).vertices(0))


def test_reset_reads_the_file_again_and_survives_a_broken_one(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(f'dt = 0.002\n[[body]]\nshape = "{BOX}"\nmodes = 4\nposition = [0, 0, 1]\n')
    c = ViewerController.from_toml(path)
    assert c.dt == 0.002 and c.source == "s.toml"
    path.write_text(path.read_text().replace("[0, 0, 1]", "[0, 0, 2]"))
    assert c.reset() and c.scene.body_positions[0, 2] == 2.0
    path.write_text(path.read_text().replace("modes", "modez"))
    run_for(c, 0.1)
    assert not c.reset()                                    # the running scene is kept
    assert "modez" in c.last_error and c.sim_time > 0 and c.describe()["error"] == c.last_error
    path.write_text(path.read_text().replace("modez", "modes"))
    assert ViewerController.from_toml(path, dt=5e-4).dt == 5e-4   # --dt overrides the file's
    with pytest.raises(OptionError, match="--dt"):
        ViewerController.from_toml(path, dt=0)


def test_gravity_switch():
    c = controller(ground=False, position=(0, 0, 1))
    run_for(c, 0.1)
    assert c.scene.body_velocities[0, 2] == pytest.approx(-9.81 * 0.1, rel=1e-6)
    c.set_gravity(False)
    v = c.scene.body_velocities[0]
    run_for(c, 0.1)
    np.testing.assert_allclose(c.scene.body_velocities[0], v, atol=1e-12)
    assert c.describe()["potential"] == 0.0
    c.reset()                                               # the switch survives a reset
    run_for(c, 0.1)
    assert c.scene.body_velocities[0, 2] == 0.0
    c.set_gravity(True)
    run_for(c, 0.1)
    assert c.scene.body_velocities[0, 2] < -0.9
    assert not controller(gravity=False).gravity_available


class SimThread:
    """The server's simulation loop (advance by the wall time since the last tick, 250 ticks/s)."""

    def __init__(self, c: ViewerController):
        self.c, self.stop = c, threading.Event()
        self.thread = threading.Thread(target=self._loop)

    def _loop(self):
        last = time.perf_counter()
        while not self.stop.is_set():
            now = time.perf_counter()
            self.c.advance(now - last)
            last = now
            self.stop.wait(0.004)

    def __enter__(self):
        self.t0 = time.perf_counter()
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join()
        self.wall = time.perf_counter() - self.t0


def test_the_simulation_keeps_to_the_wall_clock():
    c = controller(gravity=False, ground=False, position=(0, 0, 0), velocity=(0.1, 0, 0))
    with SimThread(c) as th:
        time.sleep(0.8)
    assert 0.6 * th.wall < c.sim_time <= th.wall + c.dt      # real time: never ahead of the clock
    c.set_time_scale(0.25)
    t0 = c.sim_time
    with SimThread(c) as th:
        time.sleep(0.8)
    assert 0.15 * th.wall < c.sim_time - t0 <= 0.25 * th.wall + c.dt
    assert c.describe()["real_time_factor"] == pytest.approx(0.25, abs=0.08)


def test_a_slow_scene_runs_slower_than_real_time_without_piling_up_lag(monkeypatch):
    c = controller(gravity=False, ground=False, position=(0, 0, 0))
    real_step = c.scene.step
    slow = [True]

    def step(n=1):                                          # 4 ms a step: at most 0.25 x real time
        if slow[0]:
            t = time.perf_counter() + 0.004 * n
            while time.perf_counter() < t:                  # busy, as a real step is (holding the GIL)
                pass
        return real_step(n)

    monkeypatch.setattr(c.scene, "step", step)
    with SimThread(c):
        waits = []                                          # meanwhile the frame thread draws
        t_end = time.perf_counter() + 1.2
        while time.perf_counter() < t_end:
            t = time.perf_counter()
            c.frame()
            waits.append(time.perf_counter() - t)
            time.sleep(1 / 60)
        t_slow, wall = c.sim_time, time.perf_counter()
        ratio = c.describe()["real_time_factor"]
        slow[0] = False                                     # fast again ...
        time.sleep(0.3)
        gained, wall = c.sim_time - t_slow, time.perf_counter() - wall
    assert t_slow < 0.3 * 1.2 and 0.1 < ratio < 0.3         # slower than real time, and the stats say so
    assert len(waits) > 40 and np.median(waits) < 0.01 and max(waits) < 0.1   # frames never wait for long
    # ... it does not race to catch up the time it lost: real time from here on.
    assert gained <= wall + 2 * c.max_lag                 # (a step in flight at the switch, one capped catch-up)


def test_held_forces_set_and_release():
    scene = modaldef.Scene.from_dict(scene_dict(gravity=False, ground=False, position=(0, 0, 0)))
    m = scene.masses[0]
    a = scene.hold_force(0, None, [1.0, 0, 0])
    a.set([0, 2.0, 0])                                     # replaces its force
    p = scene.surface_point(0, [0.1, 0, 0])
    r = scene.point_positions(0, p)[0] - scene.body_positions[0]
    b = scene.hold_force(0, p, [0, 0, 3.0])
    assert scene.held_forces == (a, b)
    L0 = scene.body_angular_momenta[0]
    scene.step(1)
    np.testing.assert_allclose(scene.body_angular_momenta[0] - L0, np.cross(r, [0, 0, 3.0]) * scene.dt, rtol=1e-9)
    scene.step(99)
    np.testing.assert_allclose(scene.body_velocities[0], np.array([0, 2.0, 3.0]) * 0.1 / m, rtol=1e-9)
    a.release()
    b.release()
    b.release()                                            # idempotent
    assert scene.held_forces == ()
    v = scene.body_velocities[0]
    scene.step(10)
    np.testing.assert_allclose(scene.body_velocities[0], v, atol=1e-15)
    with pytest.raises(OptionError, match="body 3 is not in the scene"):
        scene.hold_force(3, None, [0, 0, 1])


def test_rejects_bad_parameters():
    c = controller()
    for bad in (lambda: c.set_time_scale(0), lambda: c.set_grab_stiffness(-1), lambda: c.set_poke_strength(-1)):
        with pytest.raises(OptionError):
            bad()
    d = c.describe()
    assert d["n_bodies"] == 1 and d["contacts"] >= 0 and np.isfinite(d["energy"])


def test_constraint_drag_holds_the_point_exactly_on_the_gliding_target():
    c = controller()
    c.set_drag_mode("constraint")
    run_for(c, 0.1)
    hit, g = grab_top(c)
    target = hit.position + [0.1, 0.0, 0.25]
    c.drag_to(target)
    run_for(c, 1.0)
    # no sag: the point is where the glide put it (after 1 s the glide has reached the pointer)
    np.testing.assert_allclose(c.point_position(0, g.point), g.applied, atol=1e-9)
    assert np.linalg.norm(g.applied - target) < 1e-6
    assert c.scene.min_ground_gap() > 0.1 and c.describe()["drag_mode"] == "constraint"
    assert c.grab_force()[2] > 0.5 * c.masses[0] * 9.81      # it carries the weight
    assert c.release() and c.scene.constraints == ()
    with pytest.raises(OptionError):
        c.set_drag_mode("magnet")


def test_shift_click_pins_a_point_and_clicking_the_pin_removes_it():
    c = controller(ground=False, position=(0, 0, 0))
    x = c.scene.body_positions[0]
    assert c.click([x[0] + 0.05, x[1] + 0.05, 1.0], [0, 0, -1], "shift") == "pin"
    (pid, p0), = c.frame().pins
    run_for(c, 0.5)                                        # it hangs from the pin and swings
    (_, p1), = c.frame().pins
    np.testing.assert_allclose(p1, p0, atol=1e-12)
    com = c.scene.body_positions[0]
    assert com[2] < x[2] - 0.003                           # falling into its swing about the pin ...
    assert np.linalg.norm(com - p1) == pytest.approx(np.linalg.norm(x - p0), rel=0.05)   # ... on its sphere (the soft box stretches)
    assert c.remove_pin(pid) and c.frame().pins == [] and not c.remove_pin(pid)


def test_an_anchored_body_is_drawn_and_pulled():
    beam = {"shape": "beam:0.6,0.06,0.06:12", "fix_box": [[-1, -1, -1, 1e-6, 1, 1]], "young": 1e6, "modes": 10,
            "position": [0, 0, 0.5], "damping": [1e-3, 2.0]}
    c = ViewerController(lambda: modaldef.Scene.from_dict({"dt": 1e-3, "gravity": [0, 0, 0], "body": [beam]}))
    assert c.describe()["n_anchored"] == 1 and len(c.frame().vertices[0]) > 0
    x0 = c.scene.body_positions
    hit = c.pick([0.58, 0.03, 1.0], [0, 0, -1])
    assert hit is not None and hit.body == 0
    for mode in ("spring", "constraint"):
        c.reset()
        c.set_drag_mode(mode)
        hit = c.pick([0.58, 0.03, 1.0], [0, 0, -1])
        g = c.grab(hit, view_direction=[0, 1, 0])
        c.drag_to(hit.position + [0, 0, 0.05])
        run_for(c, 0.6)
        lift = c.point_position(0, g.point)[2] - hit.position[2]
        if mode == "constraint":
            assert abs(lift - 0.05) < 1e-6, lift             # exactly where the glide has taken it
        else:
            assert 0.02 < lift < 0.1, lift                   # a spring: it follows, ringing about the target
        np.testing.assert_array_equal(c.scene.body_positions, x0)   # the frame stays put
        c.release()


def test_stiffness_and_damping_scales_reach_every_body_and_survive_a_reset():
    c = controller()
    d0 = c.scene.modal_parameters(0)["damping"]
    c.set_stiffness_scale(4.0)
    c.set_damping_scale(2.0)
    p = c.scene.modal_parameters(0)
    assert p["stiffness_scale"] == 4.0 and p["damping"] == pytest.approx((2 * d0[0], 2 * d0[1]))
    lam = c.scene.bodies.bodies[0].eigenvalues
    np.testing.assert_allclose(lam, 4.0 * c.scene.bodies.bodies[0].model.eigenvalues[:len(lam)])
    c.reset()
    assert c.scene.modal_parameters(0)["stiffness_scale"] == 4.0
    assert c.describe()["damping_scale"] == 2.0
    with pytest.raises(OptionError):
        c.set_stiffness_scale(0)
