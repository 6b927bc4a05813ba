"""The live viewer's clock over a scene's life, without a browser: it waits for the first viewer,
holds at the scene's `duration` ("finished") or starts again there with Loop on, Reset after the
end runs the scene again, a second page does not restart it, and a page that comes after every
page has left starts it over from t = 0.  The controller is driven directly (the server only calls
connected() / disconnected() as pages come and go)."""
from __future__ import annotations

import math

import numpy as np
import pytest

import modaldef
from modaldef.viewer.controller import ViewerController

from .test_scene_controller import BOX, scene_dict

DURATION = 0.255      # [s]: not a whole number of the 20 ms ticks below, so the last tick is cut short


def controller(duration=DURATION, **kw) -> ViewerController:
    """A box dropped 5 cm onto the ground (it lands at 0.1 s and bounces: the state keeps changing)."""
    spec = scene_dict(position=(0.0, 0.0, 0.15), **kw)
    return ViewerController(lambda: modaldef.Scene.from_dict(spec), duration=duration)


def run_for(c: ViewerController, seconds: float, tick: float = 0.02) -> int:
    """Advance by `seconds` of wall time in display-sized ticks, without the wall-time budget (a
    loaded machine cannot change the result); returns the steps taken."""
    return sum(c.advance(tick, budget=math.inf) for _ in range(round(seconds / tick)))


def test_the_clock_holds_at_the_scenes_duration():
    c = controller()
    assert run_for(c, 0.6) == round(DURATION / c.dt)         # it stopped at the end, mid-tick
    assert c.finished and c.sim_time == pytest.approx(DURATION, abs=1e-9)
    d = c.describe()
    assert d["finished"] and d["duration"] == DURATION and not d["loop"]
    assert c.events[-1].startswith("finished at t = 0.26 s")
    # It holds: more wall time moves nothing.
    x, verts = c.scene.body_positions, c.vertices(0)
    assert run_for(c, 0.5) == 0 and c.sim_time == pytest.approx(DURATION, abs=1e-9)
    np.testing.assert_array_equal(c.scene.body_positions, x)
    np.testing.assert_array_equal(c.vertices(0), verts)
    # Without a duration the scene runs on.
    free = controller(duration=None)
    run_for(free, 0.6)
    assert not free.finished and free.sim_time == pytest.approx(0.6, abs=1e-9)


def test_loop_starts_the_scene_again_and_it_runs_the_same():
    c = controller()
    c.set_loop(True)
    run_for(c, 0.12)
    x1, v1 = c.scene.body_positions, c.vertices(0)
    assert c.scene.contact_count > 0                         # landed: not a trivial state to repeat
    gen = c.generation
    run_for(c, 0.14)                                         # reaches the end on the 7th tick
    assert c.generation == gen + 1 and c.events[-1] == "loop: started again" and not c.finished
    assert c.sim_time == pytest.approx(0.0, abs=1e-12)
    run_for(c, 0.12)                                         # the same 0.12 s again, to round-off
    assert c.sim_time == pytest.approx(0.12, abs=1e-9)
    np.testing.assert_allclose(c.scene.body_positions, x1, atol=1e-12)
    np.testing.assert_allclose(c.vertices(0), v1, atol=1e-12)
    # Loop off: the next end holds.
    c.set_loop(False)
    run_for(c, 0.4)
    assert c.finished and c.sim_time == pytest.approx(DURATION, abs=1e-9)
    # Switching Loop on at the end starts it again at once, and it runs.
    c.set_loop(True)
    assert not c.finished and c.sim_time == 0.0 and c.describe()["loop"]
    run_for(c, 0.1)
    assert c.sim_time == pytest.approx(0.1, abs=1e-9)


def test_reset_after_the_end_runs_the_scene_again():
    c = controller()
    x0 = c.scene.body_positions
    run_for(c, 0.4)
    assert c.finished
    assert c.reset()
    assert not c.finished and not c.describe()["finished"] and c.sim_time == 0.0
    np.testing.assert_array_equal(c.scene.body_positions, x0)
    run_for(c, 0.1)
    assert c.sim_time == pytest.approx(0.1, abs=1e-9) and c.scene.body_positions[0, 2] < x0[0, 2] - 0.01   # falling
    run_for(c, 0.4)
    assert c.finished and c.sim_time == pytest.approx(DURATION, abs=1e-9)   # and it holds at the end again


def test_the_clock_waits_for_a_viewer_and_starts_over_for_one_after_all_left():
    c = controller(duration=None)
    x0 = c.scene.body_positions
    c.waiting = True                                         # what the viewer sets before any page comes
    assert run_for(c, 0.3) == 0 and c.sim_time == 0.0 and c.describe()["waiting"]
    c.connected(1)
    run_for(c, 0.2)
    assert c.sim_time == pytest.approx(0.2, abs=1e-9)
    gen = c.generation
    c.connected(2)                                           # a second page joins: it goes on
    c.disconnected(1)                                        # one of two leaves: it goes on
    run_for(c, 0.1)
    assert c.generation == gen and c.sim_time == pytest.approx(0.3, abs=1e-9)
    c.disconnected(0)                                        # the last one leaves: it waits
    assert run_for(c, 0.3) == 0 and c.sim_time == pytest.approx(0.3, abs=1e-9) and c.describe()["waiting"]
    c.connected(1)                                           # a new page: the scene from its start
    assert c.generation == gen + 1 and c.sim_time == 0.0 and not c.waiting
    np.testing.assert_array_equal(c.scene.body_positions, x0)
    run_for(c, 0.04)
    assert c.sim_time == pytest.approx(0.04, abs=1e-9)


def test_a_scene_that_finished_unwatched_starts_over_for_the_next_viewer():
    c = controller()
    c.waiting = True
    c.connected(1)
    run_for(c, 0.4)
    assert c.finished
    c.disconnected(0)
    c.connected(1)
    assert not c.finished and c.sim_time == 0.0
    run_for(c, 0.1)
    assert c.sim_time == pytest.approx(0.1, abs=1e-9)


def test_a_scene_files_duration_is_where_the_viewer_holds(tmp_path):
    body = f'[[body]]\nshape = "{BOX}"\nmodes = 4\n'
    timed, untimed = tmp_path / "timed.toml", tmp_path / "untimed.toml"
    timed.write_text(f"duration = 0.1\ngravity = [0, 0, 0]\n{body}")
    untimed.write_text(f"gravity = [0, 0, 0]\n{body}")       # read_scene's 2 s default is for offline runs
    c = ViewerController.from_toml(timed)
    assert c.duration == 0.1
    run_for(c, 0.3)
    assert c.finished and c.sim_time == pytest.approx(0.1, abs=1e-9)
    assert c.reset() and c.duration == 0.1                   # the file is read again; the end stays
    u = ViewerController.from_toml(untimed)
    assert u.duration is None
    run_for(u, 2.2)
    assert not u.finished and u.sim_time == pytest.approx(2.2, abs=1e-9)
