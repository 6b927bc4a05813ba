"""Every numbered example runs headless and checks one number."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _runner():
    spec = importlib.util.spec_from_file_location("run_example", EXAMPLES / "run_example.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_every_example_folder_is_checked():
    names = sorted(p.name for p in EXAMPLES.iterdir() if p.is_dir() and (p / "scene.toml").exists())
    assert names == sorted(CHECKS), names


def _drop(rec):
    # it landed and stays above the ground (the box's half-height is 0.1 m)
    z = rec["vertices_0"][..., 2]
    assert z.min() > -1e-3 and rec["body_positions"][-1, 0, 2] < 0.2


def _collide(rec):
    # they met and bounced: the gap between the centres grew again after the impact
    d = rec["body_positions"][:, 1, 0] - rec["body_positions"][:, 0, 0]
    k = int(np.argmin(d))
    assert 0 < k < len(d) - 1 and d[-1] > d[k] + 0.05


def _chain(rec):
    # the chain swings: body 0 moved
    assert np.linalg.norm(rec["body_positions"][-1, 0] - rec["body_positions"][0, 0]) > 0.01


def _diving_board(rec):
    # the box lands on the board's free end: the tip dips below where the board's own weight
    # holds it, and the box leaves upwards again (thrown by the board's modes), never inside it
    tip = rec["vertices_0"][:, :, 0].argmax(axis=1)[0]
    z_tip = rec["vertices_0"][:, tip, 2]
    settled = z_tip[:5].min()
    assert z_tip.min() < settled - 0.02, (z_tip.min(), settled)
    vz = rec["body_velocities"][:, 1, 2]
    first_down = int(np.argmax(vz < -1.0))
    assert np.any(vz[first_down:] > 0.3)
    assert rec["body_anchored"].tolist() == [True, False]
    np.testing.assert_array_equal(rec["body_positions"][:, 0], rec["body_positions"][:1, 0].repeat(len(vz), 0))


def _pulled_chain(rec):
    # the drag holds the last link's bottom on its path (to round-off at every step end; at its
    # end, t >= 1 s, on the last keyframe) while the joints hold the links together
    from modaldef.runtime import Scene

    sc = Scene.from_toml(EXAMPLES / "05_pulled_chain" / "scene.toml")
    drag = sc.constraints[0]
    worst = 0.0
    for _ in range(1000):
        sc.step()
        worst = max(worst, drag.error)
    assert worst <= 1e-12, worst
    np.testing.assert_allclose(sc.point_positions(3, drag.points)[0], [0.76, 0.35, 0.95], atol=1e-12)
    assert sc.body_positions[2, 1] > 0.05                   # the middle link followed
    assert rec["body_positions"][-1, 3, 1] > 0.0


def _ball_and_plant(rec):
    # the ball hits the stalk: the stalk sways by centimetres and the ball comes back off it
    sway = np.abs(rec["vertices_0"][:, :, 0] - rec["vertices_0"][0, :, 0]).max()
    assert sway > 0.05, sway
    vx = rec["body_velocities"][:, 1, 0]
    assert vx[0] == 5.0 and vx[-1] < 0.5 * vx[0]


CHECKS = {"01_drop": (_drop, 0.8), "02_collide": (_collide, 0.5), "03_chain": (_chain, 0.3),
          "04_diving_board": (_diving_board, 1.0), "05_pulled_chain": (_pulled_chain, 0.05),
          "06_ball_and_plant": (_ball_and_plant, 0.6)}


@pytest.mark.parametrize("name", sorted(CHECKS))
def test_example(name):
    check, duration = CHECKS[name]
    rec = _runner().main([name, "--headless", "--duration", str(duration)])
    check(rec)
