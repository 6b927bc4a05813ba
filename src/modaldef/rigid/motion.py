"""Advancing hybrid bodies over a step with held generalized forces (closed form for the modes).

For each body and a step h with force F, torque tau (world) and modal force g held constant:
- translation: x += h v + h^2/2 F/m, v += h F/m (exact);
- rotation: L += h/2 tau, the torque-free rotation over h, L += h/2 tau.  The torque-free flow is
  split into exact rotations about the principal axes (1: h/2, 2: h/2, 3: h, 2: h/2, 1: h/2), so
  the world angular momentum is conserved to round-off and the energy error stays bounded;
- modes: the exact per-mode 2x2 transition with zero-order hold (modaldef.runtime.oscillators),
  the same for any h, so the state at any time inside a step is closed form (used to back up to
  the time of first contact).
"""
from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np

from . import quaternion as quat
from .state import BodySet, State

_SPLIT = ((0, 0.5), (1, 0.5), (2, 1.0), (1, 0.5), (0, 0.5))


class Transitions:
    """Cache of modal transitions by step length (the scene's dt and a few back-up lengths)."""

    def __init__(self, bodies: BodySet, size: int = 8):
        self.lam, self.gamma = bodies.eigenvalues, bodies.gamma
        self.active = bodies.active
        self._cache: OrderedDict = OrderedDict()
        self.size = size

    def __call__(self, h: float):
        h = float(h)
        tr = self._cache.get(h)
        if tr is None:
            from ..runtime.oscillators import transition  # the runtime's exact 2x2 oscillator steps

            tr = transition(self.lam, self.gamma, h)
            if self.active is not None:
                # modes switched off are held at rest: their map and their response are zero
                import dataclasses

                on = self.active.astype(float)
                tr = dataclasses.replace(tr, col_z=tr.col_z * on, col_v=tr.col_v * on, hold=tr.hold * on)
            self._cache[h] = tr
            if len(self._cache) > self.size:
                self._cache.popitem(last=False)
        return tr


# Below this many bodies the split rotations are done per body with Python floats: on arrays of a
# few entries each numpy call costs far more than its arithmetic.
_SCALAR_BODIES = 4


def _split_rotation(I, p, h: float):
    """(w, x, y, z) of the split rotations of one body (principal moments I (3,), principal
    angular momentum p (3,)) over h, as Python floats (see free_rotation)."""
    rw, rx, ry, rz = 1.0, 0.0, 0.0, 0.0
    p0, p1, p2 = float(p[0]), float(p[1]), float(p[2])
    I0, I1, I2 = float(I[0]), float(I[1]), float(I[2])
    cos, sin = math.cos, math.sin
    for axis, frac in _SPLIT:
        if axis == 0:
            theta = p0 * (frac * h) / I0
            c, s = cos(0.5 * theta), sin(0.5 * theta)
            rw, rx, ry, rz = rw * c - rx * s, rx * c + rw * s, ry * c + rz * s, rz * c - ry * s
            ct, st = cos(theta), sin(theta)
            p1, p2 = ct * p1 + st * p2, -st * p1 + ct * p2
        elif axis == 1:
            theta = p1 * (frac * h) / I1
            c, s = cos(0.5 * theta), sin(0.5 * theta)
            rw, rx, ry, rz = rw * c - ry * s, rx * c - rz * s, ry * c + rw * s, rz * c + rx * s
            ct, st = cos(theta), sin(theta)
            p2, p0 = ct * p2 + st * p0, -st * p2 + ct * p0
        else:
            theta = p2 * (frac * h) / I2
            c, s = cos(0.5 * theta), sin(0.5 * theta)
            rw, rx, ry, rz = rw * c - rz * s, rx * c + ry * s, ry * c - rx * s, rz * c + rw * s
            ct, st = cos(theta), sin(theta)
            p0, p1 = ct * p0 + st * p1, -st * p0 + ct * p1
    return rw, rx, ry, rz


def free_rotation(bodies: BodySet, q: np.ndarray, L: np.ndarray, h: float) -> np.ndarray:
    """Orientations (n_bodies, 4) after a torque-free rotation of h [s] with world momentum L."""
    I, Qq = bodies.principal_moments, bodies.principal_quat
    qp = quat.multiply(q, Qq)                        # principal frame -> world
    R = quat.to_matrix(qp)
    pi = np.einsum("bji,bj->bi", R, L)              # principal-frame angular momentum
    if len(q) <= _SCALAR_BODIES:
        r = np.array([_split_rotation(I[b], pi[b], h) for b in range(len(q))]).reshape(len(q), 4)
        return quat.normalize(quat.multiply(quat.multiply(qp, r), bodies.principal_quat_conj))
    # r = r e for each split rotation e = (cos t/2, sin t/2 along one axis), written out
    rw, rx, ry, rz = (np.ones(len(q)), np.zeros(len(q)), np.zeros(len(q)), np.zeros(len(q)))
    p0, p1, p2 = pi[:, 0].copy(), pi[:, 1].copy(), pi[:, 2].copy()
    for axis, frac in _SPLIT:
        pa = (p0, p1, p2)[axis]
        theta = pa * (frac * h) / I[:, axis]
        c, s = np.cos(0.5 * theta), np.sin(0.5 * theta)
        if axis == 0:
            rw, rx, ry, rz = rw * c - rx * s, rx * c + rw * s, ry * c + rz * s, rz * c - ry * s
        elif axis == 1:
            rw, rx, ry, rz = rw * c - ry * s, rx * c - rz * s, ry * c + rw * s, rz * c + rx * s
        else:
            rw, rx, ry, rz = rw * c - rz * s, rx * c + ry * s, ry * c - rx * s, rz * c + rw * s
        ct, st = np.cos(theta), np.sin(theta)
        if axis == 0:
            p1, p2 = ct * p1 + st * p2, -st * p1 + ct * p2
        elif axis == 1:
            p2, p0 = ct * p2 + st * p0, -st * p2 + ct * p0
        else:
            p0, p1 = ct * p0 + st * p1, -st * p0 + ct * p1
    r = np.stack([rw, rx, ry, rz], axis=1)
    return quat.normalize(quat.multiply(quat.multiply(qp, r), bodies.principal_quat_conj))


def advance(bodies: BodySet, transitions: Transitions, state: State, h: float,
            force: np.ndarray | None = None, torque: np.ndarray | None = None,
            modal_force: np.ndarray | None = None, inertial: bool = False) -> State:
    """The state after h [s] with force, torque (n_bodies, 3) world and modal_force (n_modes_total,)
    held over the step (None: zero).  inertial: add the centrifugal and Coriolis modal loads of
    each body that has them (evaluated at the start of the step, held).  Inputs are not mutated."""
    m = bodies.mass[:, None]
    v, L = state.velocity, state.angular_momentum
    if force is not None:
        acc = force / m
        pos = state.position + h * v + (0.5 * h * h) * acc
        vel = v + h * acc
    else:
        pos = state.position + h * v
        vel = v.copy()
    if torque is not None:
        L_half = L + (0.5 * h) * torque
        q = free_rotation(bodies, state.orientation, L_half, h)
        L_new = L_half + (0.5 * h) * torque
    else:
        q = free_rotation(bodies, state.orientation, L, h)
        L_new = L.copy()
    if inertial:
        extra = inertial_modal_force(bodies, state)
        modal_force = extra if modal_force is None else modal_force + extra
    modal = state.modal
    if modal.shape[1]:
        tr = transitions(h)
        new = tr.col_z * modal[0] + tr.col_v * modal[1]
        if modal_force is not None:
            new += tr.hold * modal_force
    else:
        new = modal.copy()
    return bodies.pin_frames(State(state.time + h, pos, q, vel, L_new, new), state)


def nudge(bodies: BodySet, transitions: Transitions, state: State, h: float, force: np.ndarray,
          torque: np.ndarray, modal_force: np.ndarray) -> State:
    """`state` (the end of a step of h [s]) changed by the first-order effect of small extra held
    forces over that step: translation and modes exactly (they are linear), the rotation by the
    extra angle h^2/2 I_w^-1 torque (its effect on the torque-free turn over the step is of second
    order).  For Newton corrections of tiny size: a second `advance` costs far more."""
    out = state.copy()
    m = bodies.mass[:, None]
    out.position += (0.5 * h * h) * force / m
    out.velocity += h * force / m
    out.angular_momentum += h * torque
    R = quat.to_matrix(state.orientation)
    rot = (0.5 * h * h) * np.einsum("bij,bj->bi", bodies.world_inertia_inv(R), torque)
    if np.any(rot):
        out.orientation = quat.normalize(quat.multiply(quat.from_rotation_vector(rot), state.orientation))
    if out.modal.shape[1]:
        out.modal += transitions(h).hold * modal_force
    return bodies.pin_frames(out, state)


def inertial_modal_force(bodies: BodySet, state: State) -> np.ndarray:
    """Centrifugal + Coriolis modal loads (n_modes_total,) of the frames' rotation (zero for bodies
    built without inertial_loads)."""
    g = np.zeros(state.modal.shape[1])
    R = quat.to_matrix(state.orientation)
    Ll = np.einsum("bji,bj->bi", R, state.angular_momentum)
    wl = np.einsum("bij,bj->bi", bodies.inertia_inv, Ll)
    for b, body in enumerate(bodies.bodies):
        if body.inertial is not None:
            s = bodies.modes_of(b)
            g[s] = body.inertial.modal_force(wl[b], state.modal[0, s], state.modal[1, s])
    return g


def kinetic_energy(bodies: BodySet, state: State) -> np.ndarray:
    """Rigid kinetic energy per body (n_bodies,) [J]: 1/2 m v^2 + 1/2 L . w."""
    w = bodies.angular_velocity(state)
    return 0.5 * bodies.mass * np.einsum("bi,bi->b", state.velocity, state.velocity) + \
        0.5 * np.einsum("bi,bi->b", state.angular_momentum, w)


def modal_energy(bodies: BodySet, state: State) -> np.ndarray:
    """Elastic energy per body (n_bodies,) [J]: 1/2 sum (z'^2 + lambda z^2) (mass-normalised modes)."""
    e = 0.5 * (state.modal[1] ** 2 + bodies.eigenvalues * state.modal[0] ** 2)
    return np.array([e[bodies.modes_of(b)].sum() for b in range(bodies.n_bodies)])


def world_points(bodies: BodySet, state: State, b: int, points=slice(None), R: np.ndarray | None = None):
    """World positions (n, 3) of body b's points (default: all, render vertices first)."""
    body = bodies.bodies[b]
    z = state.modal[0, bodies.modes_of(b)]
    Rb = quat.to_matrix(state.orientation[b]) if R is None else R[b]
    return body.local_points(z, points) @ Rb.T + state.position[b]
