"""Compiled (numba) loop of modaldef.sound: the modes' oscillators sampled at the audio rate.

The same arithmetic as the numpy loop in ModalSound.feed (which stays the reference and the
fallback where numba is missing): per sample, the pressure sum_k a_k z''_k, then one exact
transition of a sample period with the step's force held.
"""
from __future__ import annotations

from numba import njit


@njit(cache=True, nogil=True)
def resonate(z, v, g, a, lam, gam, cz0, cz1, cv0, cv1, h0, h1, out):
    """Fill out (n,) with the pressure of len(z) modes started from (z, v) (updated in place to
    the state after the last sample) under the held modal force g; a: the modes' gains;
    cz*, cv*, h*: the one-sample transition's columns and hold gains (each (k,))."""
    k = z.shape[0]
    for s in range(out.shape[0]):
        p = 0.0
        for i in range(k):
            zi, vi, gi = z[i], v[i], g[i]
            p += a[i] * (gi - gam[i] * vi - lam[i] * zi)
            z[i] = cz0[i] * zi + cv0[i] * vi + h0[i] * gi
            v[i] = cz1[i] * zi + cv1[i] * vi + h1[i] * gi
        out[s] = p
    return out
