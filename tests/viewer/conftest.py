"""Small models for the viewer tests (precomputed in well under a second, once per session)."""
from __future__ import annotations

import pytest

import modaldef

# A cantilever beam along +x clamped at x = 0 (its tip moves most), and the demo creature, coarse.
BEAM = "beam:1,0.1,0.1:12"
BEAM_CLAMP = [(-1.0, -1.0, -1.0, 1e-6, 1.0, 1.0)]
BLOB = "blob:0.6:3"
BLOB_FEET = [(-1.0, -1.0, -1.0, 1.0, 1.0, -0.14)]


@pytest.fixture(scope="session")
def beam_model():
    """Soft clamped beam, 12 modes (first bending mode ~ 1 Hz)."""
    return modaldef.precompute(BEAM, fix_box=BEAM_CLAMP, modes=12, young=2e5, poisson=0.4)


@pytest.fixture(scope="session")
def blob_model():
    """The demo creature at low resolution (642 surface vertices), feet clamped."""
    return modaldef.precompute(BLOB, fix_box=BLOB_FEET, modes=12, young=2e5, poisson=0.4, embed=True, lattice=6)


@pytest.fixture(scope="session")
def free_model():
    """A free box (no fixed nodes)."""
    return modaldef.precompute("box:0.4,0.2,0.2:4,2,2", modes=8, young=2e5)
