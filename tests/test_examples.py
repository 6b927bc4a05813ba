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


CHECKS = {"01_drop": (_drop, 0.8), "02_collide": (_collide, 0.5), "03_chain": (_chain, 0.3)}


@pytest.mark.parametrize("name", sorted(CHECKS))
def test_example(name):
    check, duration = CHECKS[name]
    rec = _runner().main([name, "--headless", "--duration", str(duration)])
    check(rec)
