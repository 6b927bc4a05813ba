"""Exact modal oscillators (paper 3.3, done exactly): per-mode 2x2 transitions with a zero-order hold.

Each mode obeys z'' + gamma z' + lambda z = g.  Over a step of length t with g held constant,

    [z, z'](t) = A [z, z'](0) + b g,    A = expm(t F),  b = integral_0^t expm(s F) ds [0, 1],
                                        F = [[0, 1], [-lambda, -gamma]]

exactly, in every regime.  With sigma = -gamma/2 and q = lambda - gamma^2/4 (gamma^2 split in
two doubles, so q is accurate next to critical damping), A = e^(sigma t) [c I + s (F - sigma I)]
where (c, s) = (cos, sin(w t)/w) for q = w^2 > 0 and (cosh, sinh(w t)/w) for q = -w^2 < 0.
The entries are

    P = Ec + (gamma/2) Es,  Q = Es,  R = -lambda Es,  S = Ec - (gamma/2) Es,   (Ec, Es) = e^(sigma t) (c, s)

and the hold gains are G = (1 - P) / lambda (displacement per unit held force) and H = Es (velocity).
Evaluation (all branch-free over arrays):
- under-damped: Ec, Es from cos / sin directly (sin(w t)/w is accurate for tiny w; no 0/0);
- over-damped and critical: from the two real exponentials, Ec = (e1 + e2)/2 and
  Es = t e1 (1 - e^(-2 w t)) / (2 w t) with expm1, r1 = -lambda / (gamma/2 + w) (no cancellation),
  so nothing overflows (no cosh * e^(sigma t) = inf * 0) and s -> 0 is smooth;
- G: (1 - P) / lambda when the step is long on both time scales (lambda t^2 >= 1/2 and
  lambda t >= gamma / 4); otherwise a power series in (gamma t, lambda t^2) when gamma t <= 2, and
  the divided difference of phi1(x) = (e^x - 1)/x over the two (well separated) real roots when
  gamma t > 2.  Each branch keeps its error to a few ulps of G's scale.
The state layout is structure-of-arrays: x (2, n_modes), row 0 the coordinates z, row 1 the
velocities z'.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Terms of the small-step power series for G (|gamma t| <= 2, lambda t^2 < 1/2): 2^k/k! < 1e-20 at k = 34.
_SERIES_TERMS = 36
_SPLIT = 134217729.0  # 2^27 + 1 (Dekker splitting)


@dataclass(frozen=True)
class Transition:
    """The exact one-step map of a bank of modal oscillators for one step length.

    dt [s]; lam, gamma (n_modes,) [(rad/s)^2, 1/s]; col_z, col_v (2, n_modes): the columns of
    the per-mode 2x2 transition ([P, R] multiplies z, [Q, S] multiplies z'); hold (2, n_modes):
    [G, H], the response to a unit modal force held over the step.  One step:
    x_new = col_z * x[0] + col_v * x[1] + hold * g.
    """

    dt: float
    lam: np.ndarray
    gamma: np.ndarray
    col_z: np.ndarray
    col_v: np.ndarray
    hold: np.ndarray

    @property
    def n_modes(self) -> int:
        return int(self.lam.shape[0])

    @property
    def matrix(self) -> np.ndarray:
        """(n_modes, 2, 2) per-mode transition [[P, Q], [R, S]]."""
        return np.stack([self.col_z.T, self.col_v.T], axis=2)

    def block(self, n_total: int | None = None) -> np.ndarray:
        """(2 n_total, 2 n_total) dense matrix of the map on the flattened state [z, z'] (zero rows and
        columns for modes n_modes..n_total-1).  Stepping with it is one matrix-vector product:
        faster than the per-mode form for a few tens of modes, and exact (the zeros add nothing)."""
        n, r = n_total or self.n_modes, self.n_modes
        B = np.zeros((2 * n, 2 * n))
        i = np.arange(r)
        for a in range(2):
            B[a * n + i, i] = self.col_z[a]
            B[a * n + i, n + i] = self.col_v[a]
        return B

    def coefficients(self, kind: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(cz, cv, cg), each (n_modes,): a modal quantity at the end of the step is
        cz*z + cv*z' + cg*g for kind 'position' (z), 'velocity' (z') or 'acceleration' (z'')."""
        (P, R), (Q, S), (G, H) = self.col_z, self.col_v, self.hold
        if kind == "position":
            return P, Q, G
        if kind == "velocity":
            return R, S, H
        if kind == "acceleration":
            # z'' = g - gamma z' - lambda z at the end of the step, with the force still held.
            return -self.lam * S, -self.lam * Q - self.gamma * S, S
        raise ValueError(f"kind must be 'position', 'velocity' or 'acceleration', got {kind!r}")


def _q_exact(lam: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """lambda - gamma^2/4 with gamma^2 split into hi + lo (Dekker): accurate near critical damping."""
    hi = gamma * gamma
    c = _SPLIT * gamma
    gh = c - (c - gamma)
    gl = gamma - gh
    lo = ((gh * gh - hi) + 2.0 * gh * gl) + gl * gl
    lo = np.where(np.isfinite(lo), lo, 0.0)
    return (lam - 0.25 * hi) - 0.25 * lo


def _phi1(x: np.ndarray) -> np.ndarray:
    """(e^x - 1) / x, 1 at x = 0."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(x == 0.0, 1.0, np.expm1(x) / np.where(x == 0.0, 1.0, x))


def _hold_series(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """G / t^2 as the power series of G'' + gamma G' + lambda G = 1, G(0) = G'(0) = 0,
    in u = gamma t, v = lambda t^2: a_2 = 1/2, (k+2)(k+1) a_(k+2) = -u (k+1) a_(k+1) - v a_k."""
    a_prev = np.zeros_like(u)        # a_1
    a_cur = np.full_like(u, 0.5)     # a_2
    total = a_cur.copy()
    for k in range(1, _SERIES_TERMS):
        a_next = -(u * (k + 1) * a_cur + v * a_prev) / ((k + 2) * (k + 1))
        total += a_next
        a_prev, a_cur = a_cur, a_next
    return total


def exact_parts(lam, gamma, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Ec, Es, G) arrays for z'' + gamma z' + lambda z = g over time t (broadcast; lambda, gamma,
    t >= 0): Ec = e^(sigma t) c, Es = e^(sigma t) s (see the module docstring), G the held-force
    displacement gain."""
    lam, gamma, t = np.broadcast_arrays(np.asarray(lam, float), np.asarray(gamma, float),
                                        np.asarray(t, float))
    sigma = -0.5 * gamma
    q = _q_exact(lam, gamma)
    w = np.sqrt(np.abs(q))
    under = q > 0.0
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        # Under-damped: one complex pair.
        e_sig = np.exp(sigma * t)
        wt = w * t
        w_safe = np.where(under, w, 1.0)
        ec_u = e_sig * np.cos(wt)
        es_u = e_sig * np.sin(wt) / w_safe
        # Over-damped / critical: two real exponents r1 >= r2, r1 without cancellation.
        den = 0.5 * gamma + w
        r1 = np.where(den > 0.0, -lam / np.where(den > 0.0, den, 1.0), 0.0)
        r2 = sigma - w
        e1, e2 = np.exp(r1 * t), np.exp(r2 * t)
        x = 2.0 * wt
        shape = np.where(x > 0.0, -np.expm1(-x) / np.where(x > 0.0, x, 1.0), 1.0)
        ec_o = 0.5 * (e1 + e2)
        es_o = t * e1 * shape
        Ec = np.where(under, ec_u, ec_o)
        Es = np.where(under, es_u, es_o)
        P = Ec + 0.5 * gamma * Es

        # Hold gain G = integral of Es: three evaluations, each where it is accurate.
        u, v = gamma * t, lam * t * t
        long_step = (v >= 0.5) & (lam * t >= 0.25 * gamma)
        g_direct = (1.0 - P) / np.where(lam > 0.0, lam, 1.0)
        g_series = t * t * _hold_series(np.minimum(u, 2.0), np.minimum(v, 0.5))
        a, b = r1 * t, r2 * t
        g_roots = t * t * (_phi1(a) - _phi1(b)) / np.where(a > b, a - b, 1.0)
        G = np.where(long_step, g_direct, np.where(u <= 2.0, g_series, g_roots))
    return Ec, Es, G


def transition(lam, gamma, dt: float) -> Transition:
    """The exact, unconditionally stable one-step map for modes with eigenvalues `lam` (n_modes,)
    [(rad/s)^2, >= 0] and damping rates `gamma` (n_modes,) [1/s, >= 0] over a step `dt` [s]."""
    lam = np.array(lam, dtype=float)                          # copies: the Transition freezes them
    gamma = np.array(np.broadcast_to(np.asarray(gamma, float), lam.shape))
    if lam.ndim != 1:
        raise ValueError(f"lam must be (n_modes,), got shape {lam.shape}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite positive number of seconds, got {dt!r}")
    if not (np.all(np.isfinite(lam)) and np.all(lam >= 0)):
        raise ValueError("eigenvalues must be finite and >= 0")
    if not (np.all(np.isfinite(gamma)) and np.all(gamma >= 0)):
        raise ValueError("damping rates must be finite and >= 0 (Rayleigh coefficients >= 0)")
    Ec, Es, G = exact_parts(lam, gamma, float(dt))
    half = 0.5 * gamma * Es
    col_z = np.ascontiguousarray(np.stack([Ec + half, -lam * Es]))
    col_v = np.ascontiguousarray(np.stack([Es, Ec - half]))
    hold = np.ascontiguousarray(np.stack([G, Es]))
    for arr in (lam, gamma, col_z, col_v, hold):
        arr.setflags(write=False)
    return Transition(float(dt), lam, gamma, col_z, col_v, hold)


def rayleigh_gamma(lam: np.ndarray, damping) -> np.ndarray:
    """Per-mode damping rate gamma = alpha_K lambda + alpha_M for Rayleigh damping (alpha_K, alpha_M)."""
    ak, am = (float(v) for v in damping)
    return ak * np.asarray(lam, float) + am


def advance(tr: Transition, x: np.ndarray, n: int, drive: np.ndarray | None = None,
            work: np.ndarray | None = None) -> np.ndarray:
    """Step the state x (2, n_modes) n times in place: x <- A x + drive.

    drive (2, n_modes) is the held-force term (tr.hold * g), or None for free motion; work is an
    optional (2, 2, n_modes) scratch array (no allocation per step when given).  Returns x.
    """
    if work is None:
        work = np.empty((2,) + x.shape)
    nxt, tmp = work[0], work[1]
    cz, cv = tr.col_z, tr.col_v
    z, v = x[0], x[1]
    for _ in range(n):
        np.multiply(cz, z, out=nxt)
        np.multiply(cv, v, out=tmp)
        if drive is not None:
            np.add(nxt, drive, out=nxt)
        np.add(nxt, tmp, out=x)
    return x


def advance_dense(block: np.ndarray, xf: np.ndarray, n: int, drive: np.ndarray, work: np.ndarray) -> np.ndarray:
    """Step the flattened state xf (2m,) n times in place with the dense map from
    :meth:`Transition.block`: xf <- block @ xf + drive (drive (2m,), work (2m,) scratch)."""
    for _ in range(n):
        np.dot(block, xf, out=work)
        np.add(work, drive, out=xf)
    return xf


def trajectory(tr: Transition, x0: np.ndarray, n: int, drive: np.ndarray | None = None,
               out: np.ndarray | None = None) -> np.ndarray:
    """States after 0..n steps, (n+1, 2, n_modes): out[0] = x0, out[k+1] = A out[k] + drive.

    The same arithmetic as :func:`advance`, writing every state (for checks and animation caches)."""
    if out is None:
        out = np.empty((n + 1,) + x0.shape)
    out[0] = x0
    tmp = np.empty_like(x0)
    cz, cv = tr.col_z, tr.col_v
    for k in range(n):
        nxt = out[k + 1]
        np.multiply(cz, out[k, 0], out=nxt)
        np.multiply(cv, out[k, 1], out=tmp)
        if drive is not None:
            np.add(nxt, drive, out=nxt)
        np.add(nxt, tmp, out=nxt)
    return out


def modal_energy(x: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Energy per mode, 0.5 (z'^2 + lambda z^2), for states x (..., 2, n_modes) [J per unit modal mass]."""
    return 0.5 * (x[..., 1, :] ** 2 + lam * x[..., 0, :] ** 2)
