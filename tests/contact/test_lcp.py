"""The contact QP/LCP solver against exhaustive active-set enumeration (slow and obvious)."""
from __future__ import annotations

import itertools

import numpy as np

from modaldef.contact.lcp import daqp_solver


def _enumerate_lcp(K, c):
    """Solve w = K x + c >= 0, x >= 0, x.w = 0 by trying every active set (n <= 8)."""
    n = len(c)
    best = None
    for mask in itertools.product([0, 1], repeat=n):
        S = np.array(mask, bool)
        x = np.zeros(n)
        if S.any():
            try:
                x[S] = np.linalg.solve(K[np.ix_(S, S)], -c[S])
            except np.linalg.LinAlgError:
                continue
        w = K @ x + c
        if np.all(x >= -1e-9) and np.all(w >= -1e-9):
            best = x
            break
    return best


def test_daqp_solves_contact_lcps_with_complementarity():
    rng = np.random.default_rng(3)
    for trial in range(20):
        n = int(rng.integers(1, 8))
        J = rng.normal(size=(n, n + 3))
        K = J @ J.T + 1e-3 * np.eye(n)
        c = rng.normal(size=n)
        x = daqp_solver(K, c, np.zeros(n), np.full(n, np.inf))
        w = K @ x + c
        scale = np.abs(c).max()
        assert np.all(x >= 0)
        assert np.all(w >= -1e-9 * scale)
        assert abs(x @ w) <= 1e-9 * scale * (1 + np.abs(x).sum())
        ref = _enumerate_lcp(K, c)
        assert np.allclose(x, ref, atol=1e-8 * (1 + np.abs(ref).max()))


def test_mixed_bounds_free_rows_are_equalities():
    rng = np.random.default_rng(4)
    J = rng.normal(size=(5, 9))
    K = J @ J.T
    c = rng.normal(size=5)
    lo = np.array([0, 0, -np.inf, -np.inf, 0])
    x = daqp_solver(K, c, lo, np.full(5, np.inf))
    w = K @ x + c
    assert np.allclose(w[2:4], 0, atol=1e-9)
    for i in (0, 1, 4):
        assert x[i] >= 0 and w[i] >= -1e-9 and abs(x[i] * w[i]) < 1e-9
