"""A set of contacts (or constraint anchor pairs) as arrays: the hand-off from collision to contact."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Contacts:
    """m contacts between body_a and body_b (-1: the world, e.g. a ground plane).

    Each side's point is a weighted sum of up to three of that body's points (render vertices or
    extra points): pts_a (m, 3) int64, w_a (m, 3); pts_b, w_b likewise (unused for the world);
    world_b (m, 3) the world point of a world side; normal (m, 3) unit, from B to A (the direction
    A separates in); gap (m,) [m] along the normal at detection (< 0: penetrating); friction (m,)
    Coulomb coefficients; ground (m,) the ground plane index or -1; weight (m,) the surface area a
    point stands for (weights a cluster's normal).
    """

    body_a: np.ndarray
    body_b: np.ndarray
    pts_a: np.ndarray
    w_a: np.ndarray
    pts_b: np.ndarray
    w_b: np.ndarray
    world_b: np.ndarray
    normal: np.ndarray
    gap: np.ndarray
    friction: np.ndarray
    ground: np.ndarray
    weight: np.ndarray | None = None   # (m,) area weights for cluster normals (None: ones)
    cache: dict = field(default_factory=dict, repr=False, compare=False)   # derived data (rows)

    def __post_init__(self):
        if self.weight is None:
            self.weight = np.ones(len(self.body_a))

    def __len__(self) -> int:
        return int(self.body_a.shape[0])

    @staticmethod
    def empty() -> "Contacts":
        z3i = np.zeros((0, 3), np.int64)
        z3 = np.zeros((0, 3))
        zi = np.zeros(0, np.int64)
        return Contacts(zi, zi.copy(), z3i, z3, z3i.copy(), z3.copy(), z3.copy(), z3.copy(), np.zeros(0),
                        np.zeros(0), zi.copy(), np.zeros(0))

    def take(self, idx) -> "Contacts":
        """The contacts at indices/mask idx."""
        return Contacts(*(getattr(self, f)[idx] for f in _FIELDS))

    @staticmethod
    def concatenate(parts) -> "Contacts":
        parts = [p for p in parts if p is not None and len(p)]
        if not parts:
            return Contacts.empty()
        return Contacts(*(np.concatenate([getattr(p, f) for p in parts]) for f in _FIELDS))


_FIELDS = ("body_a", "body_b", "pts_a", "w_a", "pts_b", "w_b", "world_b", "normal", "gap", "friction", "ground", "weight")
