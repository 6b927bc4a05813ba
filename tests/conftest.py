"""Shared tiny fixtures (meshes generated in code; nothing is downloaded)."""
from __future__ import annotations

import numpy as np
import pytest

from modaldef.mesh.types import TetMesh


@pytest.fixture
def single_tet() -> TetMesh:
    """The unit right tet (volume 1/6)."""
    nodes = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    return TetMesh(nodes, np.array([[0, 1, 2, 3]]))


@pytest.fixture
def skewed_tet() -> TetMesh:
    """A general, positively oriented tet."""
    nodes = np.array([[0.1, -0.2, 0.05], [1.3, 0.1, -0.1], [0.2, 0.9, 0.3], [0.4, 0.2, 1.1]])
    return TetMesh(nodes, np.array([[0, 1, 2, 3]]))


def rigid_motions(nodes: np.ndarray) -> np.ndarray:
    """(3n, 6) translations and infinitesimal rotations of the node set."""
    n = len(nodes)
    R = np.zeros((n, 3, 6))
    for i in range(3):
        R[:, i, i] = 1.0
    x, y, z = nodes.T
    R[:, :, 3] = np.stack([0 * x, -z, y], 1)
    R[:, :, 4] = np.stack([z, 0 * x, -x], 1)
    R[:, :, 5] = np.stack([-y, x, 0 * x], 1)
    return R.reshape(3 * n, 6)
