"""Swept test between body pairs: crossings that an overlap test at the end of a step cannot see.

Body pairs are tested for overlap at the end of each (sub)step.  A pair whose relative travel over
the sub-step is large against the thinner body could pass through each other between the start
and the end, so it is also tested at samples inside the sub-step, spaced so that no point moves
more than a third of the thinner body's thickness relative to the other body between two samples.
A point that crosses a body of that thickness face on is then seen inside it at some sample, less
than half the thickness deep (so its nearest face is the one it came in by), and the step can be
backed up to the time it first touched.

The spacing comes from a bound, not from an estimate: over a sub-step of h with held forces, the
world speed of any render vertex of a body is at most

    |v| + max |w| r_max + sum_k c_k max |z_k'|,

v linear in time (|v| largest at an end), |w| <= |L| / I_min with |L| linear in time, r_max the
rest radius plus sum_k c_k max |z_k|, c_k the largest render-vertex norm of mode k, and each mode's
max |z_k'| and max |z_k| from its energy about the held force's equilibrium (which damping only
lowers).  Relative to a point of the other body of a pair, the centres' relative velocity takes
the place of v, and the rotation and mode terms of both bodies add up.

:func:`sweep_bounds` makes the per-body constants once; :func:`travel_bounds` bounds the
travel over a sub-step (one small product and a loop over the bodies: the cheap gate that most
sub-steps stop at, when no pair can travel one spacing);
:func:`swept_pairs` picks the pairs that need samples (their travel exceeds one spacing and their
swept boxes meet) and how many.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..rigid.state import BodySet, State

_DIRECTIONS = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1],
                        [1, 1, 0], [1, -1, 0], [1, 0, 1], [1, 0, -1], [0, 1, 1], [0, 1, -1],
                        [1, 1, 1], [1, 1, -1], [1, -1, 1], [-1, 1, 1]], float)
_DIRECTIONS /= np.linalg.norm(_DIRECTIONS, axis=1, keepdims=True)


_FEW = 8          # bodies up to which travel_bounds loops over them (see there)


@dataclass(frozen=True)
class SweepBounds:
    """Per-body constants of the swept test (read-only).

    thickness (n_bodies,) [m]: the rest render surface's smallest width over its principal axes and
    the 10 diagonals between them; spacing (n_bodies, n_bodies) [m]: the largest relative travel
    allowed between samples of a pair, a third of the thinner one's thickness, and min_spacing its
    smallest entry; radius (n_bodies,) [m]: the largest rest distance of a render vertex from the
    centre of mass; inv_mass, inv_inertia_min (n_bodies,): 1 / mass, 1 / the smallest principal
    moment.  Per mode (n_modes_total,): mode_reach [m per unit] the largest render-vertex norm of
    its shape, lam its eigenvalue (at least 1e-12), root_lam its square root, damp =
    min(1, sqrt(lam) / gamma) with gamma its damping rate (1 undamped); mode_weights
    (2, 3, n_modes_total): the quick bounds of each mode's rate and excursion as weights of
    |(z, z', g)| (see :func:`travel_bounds`), None without modes; modal_weights (2 n_bodies,
    3 n_modes_total): the same summed per body, as one dense matrix (only for a few bodies);
    mode_start (n_bodies,) each body's first mode, modeless the bodies without modes (or None).
    """

    thickness: np.ndarray
    spacing: np.ndarray
    min_spacing: float
    radius: np.ndarray
    inv_mass: np.ndarray
    inv_inertia_min: np.ndarray
    mode_reach: np.ndarray
    lam: np.ndarray
    root_lam: np.ndarray
    damp: np.ndarray
    mode_weights: np.ndarray | None
    modal_weights: np.ndarray | None
    mode_start: np.ndarray
    modeless: np.ndarray | None


def thickness(points: np.ndarray) -> float:
    """Smallest width [m] of points (n, 3) over their principal axes and the diagonals between
    them (an upper bound on the smallest width over all directions; exact for boxes and plates)."""
    c = points - points.mean(axis=0)
    _, axes = np.linalg.eigh(c.T @ c)
    proj = c @ (axes @ _DIRECTIONS.T)                   # (n, 13) along each direction
    return float(np.min(proj.max(axis=0) - proj.min(axis=0)))


def sweep_bounds(bodies: BodySet) -> SweepBounds:
    """The per-body constants of :class:`SweepBounds` (bodies sharing a model share them)."""
    B, n = bodies.n_bodies, int(bodies.mode_offsets[-1])
    thick, radius, reach = np.zeros(B), np.zeros(B), np.zeros(n)
    seen: dict = {}
    for b, body in enumerate(bodies.bodies):
        key = (id(body.model), body.n_render, body.n_modes)
        if key not in seen:
            rest = body.render_rest
            c = np.linalg.norm(body.render_basis, axis=1).max(axis=0) if body.n_modes else np.zeros(0)
            seen[key] = (thickness(rest), float(np.linalg.norm(rest, axis=1).max()), c)
        thick[b], radius[b], reach[bodies.modes_of(b)] = seen[key]
    lam = np.maximum(bodies.eigenvalues, 1e-12)
    counts = np.diff(bodies.mode_offsets)
    Wk = W = None
    if n:
        # per mode: |z'(t)| <= |z'| + sqrt(lam) |z| + |g| / sqrt(lam) and
        # |z(t)| <= |z| + |z'| / sqrt(lam) + 2 |g| / lam (see travel_bounds)
        rl = np.sqrt(lam)
        Wk = np.array([[reach * rl, reach, reach / rl], [reach, reach / rl, 2.0 * reach / lam]])
        if B <= _FEW:
            mode_body = np.repeat(np.arange(B), counts)
            W = np.zeros((2, B, 3, n))
            W[:, mode_body, :, np.arange(n)] = Wk.transpose(2, 0, 1)
            W = W.reshape(2 * B, 3 * n)
    spacing = np.minimum(thick[:, None], thick[None, :]) / 3.0
    modeless = np.nonzero(counts == 0)[0]
    gamma = np.asarray(bodies.gamma, float)
    with np.errstate(divide="ignore"):
        damp = np.where(gamma > 0, np.minimum(1.0, np.sqrt(lam) / gamma), 1.0)
    free = ~bodies.anchored
    return SweepBounds(thick, spacing, float(spacing.min()) if B else np.inf, radius,
                       np.where(free, 1.0 / bodies.mass, 0.0),
                       np.where(free, 1.0 / bodies.principal_moments.min(axis=1), 0.0), reach, lam, np.sqrt(lam), damp,
                       Wk, W, np.asarray(bodies.mode_offsets[:-1]), modeless if len(modeless) else None)


def _per_body(sb: SweepBounds, per_mode: np.ndarray) -> np.ndarray:
    """(2, n_bodies) sums of per_mode (2, n_modes_total) over each body's modes."""
    padded = np.concatenate((per_mode, np.zeros((2, 1))), axis=1)      # start n: a modeless last body
    out = np.add.reduceat(padded, sb.mode_start, axis=1)
    if sb.modeless is not None:
        out[:, sb.modeless] = 0.0                  # (reduceat gives them their neighbour's first mode)
    return out


def travel_bounds(sb: SweepBounds, state: State, h: float, force: np.ndarray, torque: np.ndarray,
                  modal_force: np.ndarray, tight: bool = False, few: bool | None = None):
    """Bounds on the motion of the bodies' render vertices over a sub-step of h [s] from `state`
    with force, torque (n_bodies, 3) and modal_force (n_modes_total,) held (the centrifugal modal
    loads of `inertial_loads` left out: they are tiny).  Returns (bound, spread, turn): spread [m]
    bounds h |v_a - v_b| for every pair of centres of mass at any time of the sub-step (v is linear
    in time: within the ranges of the velocities at its two ends), turn (n_bodies,) [m] the path of
    any vertex relative to its centre of mass (rotation and modes), and bound = spread + twice the
    largest turn [m] the relative path of any two points of any two bodies.

    Each mode obeys z'' + gamma z' + lam z = g with g held, gamma >= 0: about z_eq = g / lam, with
    y = z - z_eq, its energy y'^2 + lam y^2 = e^2 can only fall, so |z'(t)| <= e and |z(t)| <=
    |z_eq| + e / sqrt(lam).  The quick form (tight=False: a product with fixed weights) takes
    e <= |z'| + sqrt(lam) (|z| + |z_eq|) (start values); tight=True (a dozen array operations, for
    the sub-steps that the quick form does not clear) uses e itself and also the damping: the rate
    is pulled towards -lam y / gamma, so |z'(t)| <= max(|z'|, sqrt(lam) e / gamma), and
    |z(t)| <= |z_eq| + |y| + h max |z'|.

    few: up to _FEW bodies (the default for them) the rigid part is a plain loop and the quick
    modal part one dense product, which cost less than the array operations that scale."""
    B = len(sb.radius)
    few = B <= _FEW if few is None else few
    if sb.mode_weights is None:
        m = np.zeros((2, B))
    elif not tight:
        x = np.abs(np.concatenate((state.modal.ravel(), modal_force)))       # |(z, z', g)|
        if few:
            m = (sb.modal_weights @ x).reshape(2, B)
        else:
            m = _per_body(sb, np.einsum("rkn,kn->rn", sb.mode_weights, x.reshape(3, -1)))
    else:
        eq = modal_force / sb.lam
        y = state.modal[0] - eq
        zd = np.abs(state.modal[1])
        e = np.sqrt(zd * zd + sb.lam * y * y)
        rate = np.maximum(zd, sb.damp * e)                          # <= e: damp <= 1, |z'| <= e
        reach = np.minimum(e / sb.root_lam, np.abs(y) + h * rate) + np.abs(eq)
        m = _per_body(sb, sb.mode_reach * np.stack((rate, reach)))
    if not few:
        v0 = state.velocity
        V = np.concatenate((v0, v0 + (h * sb.inv_mass)[:, None] * force))
        r = V.max(axis=0) - V.min(axis=0)
        L = np.concatenate((state.angular_momentum, state.angular_momentum + h * torque))
        L2 = np.einsum("bi,bi->b", L, L)
        w = np.sqrt(np.maximum(L2[:B], L2[B:])) * sb.inv_inertia_min
        spread, turn = h * math.sqrt(float(r @ r)), h * (w * (sb.radius + m[1]) + m[0])
        return spread + 2.0 * float(turn.max()), spread, turn
    speed, excursion = m.tolist()
    inv_m, inv_i, radius = sb.inv_mass.tolist(), sb.inv_inertia_min.tolist(), sb.radius.tolist()
    v0, f0 = state.velocity.tolist(), force.tolist()
    L0, t0 = state.angular_momentum.tolist(), torque.tolist()
    ends, turn = list(v0), []                   # the velocities at both ends, turn per body
    for b in range(B):
        (va, vb, vc), (fa, fb, fc), k = v0[b], f0[b], h * inv_m[b]
        ends.append((va + k * fa, vb + k * fb, vc + k * fc))
        (La, Lb, Lc), (ta, tb, tc) = L0[b], t0[b]
        ea, eb, ec = La + h * ta, Lb + h * tb, Lc + h * tc
        w = math.sqrt(max(La * La + Lb * Lb + Lc * Lc, ea * ea + eb * eb + ec * ec)) * inv_i[b]
        turn.append(h * (w * (radius[b] + excursion[b]) + speed[b]))
    spread = h * math.sqrt(sum((max(c) - min(c)) ** 2 for c in zip(*ends)))
    return spread + 2.0 * max(turn), spread, np.array(turn)


def swept_pairs(sb: SweepBounds, h: float, state: State, force: np.ndarray, turn, lo0: np.ndarray,
                hi0: np.ndarray, lo1: np.ndarray, hi1: np.ndarray, margin: float):
    """Body pairs (n_pairs, 2), a < b, that need samples inside a sub-step of h from `state` under
    the held `force`, and the number of samples (intervals) the sub-step needs for them all (1:
    none); turn (n_bodies,) from :func:`travel_bounds`.

    The relative travel of any point of a against any point of b is at most h max |v_a - v_b| (at
    an end) + turn_a + turn_b; a pair needs samples when that exceeds its spacing and the boxes swept
    by its two bodies meet: the union of each body's root boxes (n_bodies, 3) at the start (lo0,
    hi0) and the end (lo1, hi1), grown by half its own travel (no point leaves that) and `margin`."""
    turn = np.asarray(turn)
    v0 = state.velocity
    v1 = v0 + (h * sb.inv_mass)[:, None] * force
    d0, d1 = v0[:, None] - v0[None], v1[:, None] - v1[None]
    rel = h * np.sqrt(np.maximum(np.einsum("abi,abi->ab", d0, d0), np.einsum("abi,abi->ab", d1, d1)))
    ratio = (rel + turn[:, None] + turn[None, :]) / sb.spacing
    fast = np.triu(ratio > 1.0, 1)
    if not fast.any():
        return np.zeros((0, 2), np.int64), 1
    a, b = np.nonzero(fast)
    own = h * np.sqrt(np.maximum(np.einsum("bi,bi->b", v0, v0), np.einsum("bi,bi->b", v1, v1))) + turn
    pad = (0.5 * own + margin)[:, None]
    lo, hi = np.minimum(lo0, lo1) - pad, np.maximum(hi0, hi1) + pad
    meet = np.all((lo[a] <= hi[b]) & (lo[b] <= hi[a]), axis=1)
    if not meet.any():
        return np.zeros((0, 2), np.int64), 1
    a, b = a[meet], b[meet]
    return np.stack([a, b], axis=1), int(np.ceil(ratio[a, b].max()))
