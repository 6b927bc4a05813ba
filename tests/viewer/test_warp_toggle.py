"""The viewer's modal-warping switch (controller level, no browser) and `modaldef view --warp`."""
from __future__ import annotations

import math

import numpy as np
import pytest

from modaldef.cli.main import build_parser, main
from modaldef.errors import OptionError
from modaldef.runtime.warp import warp
from modaldef.viewer.controller import ViewerController


def _bend(c: ViewerController, model) -> None:
    """Put the beam in a large first-mode bend, at rest (the state the switch must redraw)."""
    s = c.scene
    z = np.zeros(s.state.modal.shape[1])
    peak = np.abs(model.render_basis(np.float64)[:, 0]).max()
    z[0] = 0.4 / peak                                   # 0.4 m at the tip of the 1 m beam
    s.state.modal[0] = z
    s.state.modal[1] = 0.0
    s._geom = None


def test_the_warp_switch_redraws_the_same_state_warped(beam_model):
    c = ViewerController.from_model(beam_model, dt=1e-3)
    assert c.describe()["warp"] is False and c.warping is False
    _bend(c, beam_model)
    lin = c.frame().vertices[0].copy()
    z = c.scene.modal_coordinates(0)
    c.set_warp(True)
    d = c.describe()
    assert d["warp"] is True and d["n_warped"] == 1
    warped = c.frame().vertices[0]
    # what is drawn is the warped map of the same modal coordinates
    m = beam_model
    u = (m.render_basis(np.float64) @ z).reshape(-1, 3)
    th = (m.render_rotation_basis(np.float64) @ z).reshape(-1, 3)
    want = m.render_vertices + warp(u, th)
    assert np.abs(warped - want).max() < 1e-5
    assert np.abs(warped - lin).max() > 0.02                   # a visible change: cm at the tip
    # the warped tip is drawn back towards the clamp (the linear one slides straight down)
    assert warped[:, 0].max() < lin[:, 0].max() - 0.02
    c.set_warp(False)
    np.testing.assert_array_equal(c.frame().vertices[0], lin)
    with pytest.raises(OptionError, match="warp must be true or false"):
        c.set_warp("on")


def test_the_warp_switch_survives_a_reset_and_keeps_the_simulation_going(beam_model):
    c = ViewerController.from_model(beam_model, dt=1e-3, warp=True)
    assert c.warping
    tip = int(np.argmax(beam_model.render_vertices[:, 0]))
    hit, _ = c.nearest(0, beam_model.render_vertices[tip])
    c.poke(hit, [0.0, 0.0, -1.0])
    for _ in range(10):
        c.advance(0.02, budget=math.inf)
    assert np.all(np.isfinite(c.frame().vertices[0]))
    assert c.reset() and c.warping                             # kept over resets, like the material scales


def test_view_takes_warp(monkeypatch, capsys, beam_model, tmp_path):
    args = build_parser().parse_args(["view", "beam.npz", "--warp"])
    assert args.warp is True
    assert build_parser().parse_args(["view", "beam.npz"]).warp is False
    assert build_parser().parse_args(["simulate", "s.toml", "-o", "o.npz", "--warp"]).warp is True
    seen = {}
    original = ViewerController.from_model.__func__

    def spy(cls, model, **kw):
        c = original(cls, model, **kw)
        seen["warping"] = c.warping
        return c

    monkeypatch.setattr(ViewerController, "from_model", classmethod(spy))
    path = beam_model.save(tmp_path / "beam.npz")
    assert main(["view", str(path), "--warp", "--port", "0", "--duration", "0"]) == 0
    assert seen["warping"] is True
