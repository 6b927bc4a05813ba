"""Mutable state of a set of hybrid bodies (structure of arrays), and the frozen set it belongs to."""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from . import quaternion as quat
from .body import Body


@dataclass
class State:
    """Time [s]; per body: position (n_bodies, 3) centre of mass [m], orientation (n_bodies, 4) unit
    quaternion (w, x, y, z) body -> world, velocity (n_bodies, 3) [m/s], angular_momentum
    (n_bodies, 3) world, about the centre of mass [kg m^2/s]; modal (2, n_modes_total): row 0 the
    modal coordinates z, row 1 their rates z', all bodies concatenated (BodySet.mode_slices)."""

    time: float
    position: np.ndarray
    orientation: np.ndarray
    velocity: np.ndarray
    angular_momentum: np.ndarray
    modal: np.ndarray

    def copy(self) -> "State":
        return State(self.time, self.position.copy(), self.orientation.copy(), self.velocity.copy(),
                     self.angular_momentum.copy(), self.modal.copy())


@dataclass(frozen=True)
class BodySet:
    """The bodies of a scene, read-only, with their parameters stacked for vectorized stepping.

    An anchored body has inv_mass 0 and inertia_inv 0: its frame takes no part in any response,
    so contacts, joints and constraints act on its modes only (see rigid.body)."""

    bodies: tuple[Body, ...]
    mass: np.ndarray              # (n_bodies,)
    inertia_inv: np.ndarray       # (n_bodies, 3, 3) body frame (zeros: anchored)
    principal_axes: np.ndarray    # (n_bodies, 3, 3)
    principal_moments: np.ndarray  # (n_bodies, 3)
    principal_quat: np.ndarray     # (n_bodies, 4) principal frame -> body frame
    principal_quat_conj: np.ndarray  # (n_bodies, 4)
    mode_offsets: np.ndarray      # (n_bodies + 1,)
    eigenvalues: np.ndarray       # (n_modes_total,)
    gamma: np.ndarray             # (n_modes_total,)
    inv_mass: np.ndarray = None   # (n_bodies,) 1 / mass, 0 for anchored bodies
    anchored: np.ndarray = None   # (n_bodies,) bool
    any_anchored: bool = False
    active: np.ndarray | None = None   # (n_modes_total,) bool: modes that move (None: all)
    warped: tuple = ()                 # the ids of the bodies with modal warping on (rigid.body)

    def pin_frames(self, new: State, old: State) -> State:
        """`new` with the anchored bodies' frames put back exactly where `old` has them (their
        frames never move; the quaternion products of a step would leave round-off in them)."""
        if self.any_anchored:
            a = self.anchored
            new.position[a] = old.position[a]
            new.orientation[a] = old.orientation[a]
            new.velocity[a] = 0.0
            new.angular_momentum[a] = 0.0
        return new

    @property
    def n_bodies(self) -> int:
        return len(self.bodies)

    @functools.cached_property
    def all_anchored(self) -> bool:
        """Every body anchored (an empty set too)."""
        return bool(np.all(self.anchored)) if self.anchored is not None else False

    def modes_of(self, b: int) -> slice:
        """Slice of body b's modes in the concatenated modal vector."""
        return slice(int(self.mode_offsets[b]), int(self.mode_offsets[b + 1]))

    def rotations(self, state: State) -> np.ndarray:
        """(n_bodies, 3, 3) rotation matrices body -> world."""
        return quat.to_matrix(state.orientation)

    def angular_velocity(self, state: State, R: np.ndarray | None = None) -> np.ndarray:
        """(n_bodies, 3) world angular velocities w = R I^-1 R^T L."""
        R = self.rotations(state) if R is None else R
        Ll = np.einsum("bji,bj->bi", R, state.angular_momentum)
        return np.einsum("bij,bj->bi", R, np.einsum("bij,bj->bi", self.inertia_inv, Ll))

    def world_inertia_inv(self, R: np.ndarray) -> np.ndarray:
        """(n_bodies, 3, 3) R I^-1 R^T."""
        return np.einsum("bij,bjk,blk->bil", R, self.inertia_inv, R)

    def state(self, position=None, orientation=None, velocity=None, angular_velocity=None,
              time: float = 0.0) -> State:
        """A state with the given (n_bodies, ...) arrays (defaults: origin, identity, at rest, modes at rest)."""
        B = self.n_bodies
        pos = np.zeros((B, 3)) if position is None else np.array(position, float).reshape(B, 3)
        q = np.tile([1.0, 0, 0, 0], (B, 1)) if orientation is None else quat.normalize(
            np.array(orientation, float).reshape(B, 4))
        vel = np.zeros((B, 3)) if velocity is None else np.array(velocity, float).reshape(B, 3)
        w = np.zeros((B, 3)) if angular_velocity is None else np.array(angular_velocity, float).reshape(B, 3)
        if self.any_anchored and (np.any(vel[self.anchored]) or np.any(w[self.anchored])):
            raise ValueError("anchored bodies cannot be given a velocity or an angular velocity")
        R = quat.to_matrix(q)
        # L = R I R^T w
        inertia = np.stack([b.inertia for b in self.bodies]) if B else np.zeros((0, 3, 3))
        L = np.einsum("bij,bjk,blk,bl->bi", R, inertia, R, w)
        return State(float(time), pos, q, vel, L, np.zeros((2, int(self.mode_offsets[-1]))))


def make_body_set(bodies, active=None) -> BodySet:
    """Stack the parameters of a sequence of :class:`Body`; active: (n_modes_total,) bool, the
    modes that move (the others are held at rest), default all."""
    bodies = tuple(bodies)
    offs = np.concatenate([[0], np.cumsum([b.n_modes for b in bodies])]).astype(np.int64)
    pq = np.array([quat.from_matrix(b.principal_axes) for b in bodies]).reshape(-1, 4)
    cat = (lambda xs: np.concatenate(xs) if xs else np.zeros(0))
    anchored = np.array([b.anchored for b in bodies], bool)
    mass = np.array([b.mass for b in bodies], float)
    return BodySet(bodies=bodies,
                   mass=mass,
                   inertia_inv=np.array([np.zeros((3, 3)) if b.anchored else b.inertia_inv
                                         for b in bodies]).reshape(-1, 3, 3),
                   principal_axes=np.array([b.principal_axes for b in bodies]).reshape(-1, 3, 3),
                   principal_moments=np.array([b.principal_moments for b in bodies]).reshape(-1, 3),
                   principal_quat=pq, principal_quat_conj=pq * np.array([1.0, -1, -1, -1]),
                   mode_offsets=offs,
                   eigenvalues=cat([b.eigenvalues for b in bodies]),
                   gamma=cat([b.gamma for b in bodies]),
                   inv_mass=np.where(anchored, 0.0, 1.0 / mass), anchored=anchored,
                   any_anchored=bool(anchored.any()),
                   active=None if active is None or np.all(active) else np.asarray(active, bool),
                   warped=tuple(i for i, b in enumerate(bodies) if b.warp))
