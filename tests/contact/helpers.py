"""Tiny scenes for contact tests (coarse boxes, few modes)."""
from __future__ import annotations

BOX = "box:0.2,0.2,0.2:2,2,2"


def box(position, **kw):
    d = dict(shape=BOX, modes=6, young=1e5, poisson=0.3, density=1000, damping=[1e-3, 1.0], position=position)
    d.update(kw)
    return d


def scene(bodies, ground=True, friction=0.5, **kw):
    d = dict(dt=1e-3, duration=1.0, gravity=[0, 0, -9.81], contact="constraint", body=bodies)
    if ground is True:
        d["ground"] = [dict(point=[0, 0, 0], normal=[0, 0, 1], friction=friction)]
    elif ground:
        d["ground"] = ground
    d.update(kw)
    return d
