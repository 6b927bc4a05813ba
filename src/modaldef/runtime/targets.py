"""Manipulation constraints of a scene (paper 3.4.1 on free and anchored bodies): the handles'
bookkeeping and the rows the step function meets.

A position constraint (pin, drag) holds k material points of one body at world targets: 3 rows
per point (the world axes) from the point to its target, met at the end of every (sub)step by
held forces like a joint (runtime.step), so after the step the point is where it was asked to be,
to round-off, and the body's momentum changes by exactly the constraint's impulse.  Within a
step the target moves linearly from where it was at the start of the step to its new value.
A constraint has a max_force [N] (default 100 g times its body's mass; inf: none).  It does two
things.  The point is taken to its target along a path whose acceleration stays below
max_force / (2 mass) (:func:`reachable_goal`: a target that jumps far is approached and braked for,
not reached in one step at any force); a target that moves no faster than that is met exactly.
And each row's force is bounded by max_force: a target that cannot be met, say one dragged into
the ground or into an anchored body's clamp, is pulled towards with that force while the contact
holds, instead of an infeasible problem whose forces grow without bound.

A velocity constraint holds the points' velocities at world targets at the end of every step: an
impulse at the end of the step (exact: velocities respond linearly to impulses).  An acceleration
constraint holds the points' accelerations at the end of the step under its held force, found by
Newton iterations on the step's own dynamics (the other held loads included, contact forces of
the same step not: a body accelerated into contact meets its target before the contact acts).
"""
from __future__ import annotations

import numpy as np

from ..contact.rows import Rows

_AXES = np.eye(3)


class PointSet:
    """k material points of body `body` as weighted body points: pts, w (k, 3) (indices into the
    body's point table and their weights, the form contact and joint rows use)."""

    def __init__(self, body: int, points, pts: np.ndarray, w: np.ndarray):
        self.body = body
        self.points = points
        self.pts = np.asarray(pts, np.int64)
        self.w = np.asarray(w, float)

    def __len__(self) -> int:
        return int(self.pts.shape[0])

    def rows(self, targets: np.ndarray | None = None, max_force: float = np.inf) -> Rows:
        """3k rows (point-major: x, y, z of point 0, ...) from the points to world targets (k, 3)
        (None: the origin; these are kept per max_force and reused), multipliers (forces along
        the world axes [N]) within +-max_force."""
        if targets is None:
            cache = self.__dict__.setdefault("_rows_by_force", {})
            got = cache.get(float(max_force))
            if got is None:
                got = cache[float(max_force)] = self._rows(None, max_force)
            return got
        return self._rows(targets, max_force)

    def _rows(self, targets, max_force: float) -> Rows:
        k = len(self)
        pts = np.repeat(self.pts, 3, axis=0)
        w = np.repeat(self.w, 3, axis=0)
        n = 3 * k
        world = np.zeros((n, 3)) if targets is None else np.repeat(np.asarray(targets, float), 3, axis=0)
        zi = np.zeros((n, 3), np.int64)
        return Rows(body_a=np.full(n, self.body, np.int64), pts_a=pts, w_a=w,
                    body_b=np.full(n, -1, np.int64), pts_b=zi, w_b=np.zeros((n, 3)), world_b=world,
                    direction=np.tile(_AXES, (k, 1)), lower=np.full(n, -max_force), upper=np.full(n, max_force))


class PositionTargets:
    """The active position constraints of a step: their rows (stacked in handle order), the
    targets at the start of the step and at its end.  rows_at(t) aims them at time t."""

    def __init__(self, constraints, t0: float, t1: float):
        self.constraints = list(constraints)
        self.t0, self.t1 = float(t0), float(t1)
        self.base = Rows.concatenate([c._set.rows(max_force=c.max_force) for c in self.constraints])
        # what the rows' Jacobians depend on (the step function caches them by it)
        self.key = tuple((c._set, float(c.max_force)) for c in self.constraints)
        self.start = np.concatenate([np.repeat(c._start, 3, axis=0) for c in self.constraints])
        self.end = np.concatenate([np.repeat(c._goal, 3, axis=0) for c in self.constraints])
        self.n_rows = len(self.base)
        # the targets' velocity over the step (n_rows,): the rows' relative velocity in the
        # velocity stage (a pin's is zero: it is a ball joint to the world)
        self.velocity = ((self.end - self.start) / (self.t1 - self.t0) if self.t1 > self.t0
                         else np.zeros_like(self.end))[np.arange(self.n_rows), np.tile([0, 1, 2], self.n_rows // 3)]
        # the impulse budget of the step per row [N s]: dt max_force each way, less what the
        # step's stages have used so far (`used`); `bounds` (lower, upper) [N], when set, are the
        # force stage's bounds for the current sub-step (what is left of the budget over its length)
        self.budget = (self.t1 - self.t0) * self.base.upper
        self.used = np.zeros(self.n_rows)
        self.bounds = None
        self._cache: dict = {}
        self.cache: dict = {}       # for the step function

    def rows_at(self, t: float) -> Rows:
        s = 1.0 if self.t1 <= self.t0 else min(max((t - self.t0) / (self.t1 - self.t0), 0.0), 1.0)
        key = (s, None if self.bounds is None else (self.bounds[0].tobytes(), self.bounds[1].tobytes()))
        got = self._cache.get(key)
        if got is None:
            r = self.base
            world = self.end if s == 1.0 else self.start + s * (self.end - self.start)
            lo, up = (r.lower, r.upper) if self.bounds is None else self.bounds
            got = Rows(r.body_a, r.pts_a, r.w_a, r.body_b, r.pts_b, r.w_b, world, r.direction, lo, up)
            # the body-frame sides of the points are the same for every target: computed once
            got._sides = self.base._sides
            self._cache[key] = got
        return got

    def slices(self):
        """[(constraint, slice of its rows)]."""
        out, r0 = [], 0
        for c in self.constraints:
            n = 3 * len(c._set)
            out.append((c, slice(r0, r0 + n)))
            r0 += n
        return out


def reachable_goal(ref: np.ndarray, vel: np.ndarray, target: np.ndarray, target_vel: np.ndarray,
                   a_max: float, h: float):
    """Where the points should be at the end of the next step (and their velocity), going from
    ref (k, 3) with velocity vel (k, 3) towards target (k, 3) moving at target_vel (k, 3), with
    accelerations of at most a_max [m/s^2] and always able to stop on the target: the goal is
    the target itself whenever reaching it takes no more than that (a smoothly moving target is
    met exactly), else the next point of a bounded-acceleration approach that brakes in time."""
    d = target - ref
    want = d / h - target_vel                                  # relative velocity to arrive now
    dist = np.linalg.norm(d, axis=1, keepdims=True)
    cap = np.sqrt(2.0 * a_max * dist)                          # relative speed it can still brake from
    n = np.linalg.norm(want, axis=1, keepdims=True)
    want = np.where(n > cap, want * (cap / np.maximum(n, 1e-300)), want)
    dv = target_vel + want - vel
    m = np.linalg.norm(dv, axis=1, keepdims=True)
    lim = a_max * h
    exact = bool(np.all(n <= cap) and np.all(m <= lim))
    if exact:
        return target.copy(), d / h, True
    dv = np.where(m > lim, dv * (lim / np.maximum(m, 1e-300)), dv)
    new_vel = vel + dv
    return ref + h * new_vel, new_vel, False


def impulse_room(targets: PositionTargets):
    """(lower, upper) (n_rows,) [N s]: the impulses the rows may still take in this step."""
    return -targets.budget - targets.used, targets.budget - targets.used
