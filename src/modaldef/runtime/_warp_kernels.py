"""Compiled (numba) kernels of the warp's point maps: the same formulas as the numpy functions
of runtime/warp.py, one loop over points instead of tens of numpy passes.

The numpy versions stay the reference (tests compare the two to round-off) and the fallback
where numba is missing.  Per point, t2 = |theta|^2 picks the Taylor series or the closed form
at the same thresholds as warp.py, so both give the same numbers, branch for branch.

Shapes: u, theta, du, dtheta, f are (k, 3) float64, C-contiguous; ut is (6, n) float32.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .warp import _RENDER_T2 as RENDER_T2, _SERIES_T2 as SERIES_T2, _SERIES_T2_DERIVATIVES as SERIES_T2_DERIVATIVES

_JIT = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")


@njit(**_JIT)
def _sab(t2):
    """(a, b) = ((1 - cos t) / t^2, (t - sin t) / t^3), Taylor series below SERIES_T2."""
    if t2 < SERIES_T2:
        return 0.5 - t2 / 24.0 * (1.0 - t2 / 30.0), 1.0 / 6.0 - t2 / 120.0 * (1.0 - t2 / 42.0)
    t = math.sqrt(t2)
    st = math.sin(t)
    return (1.0 - math.cos(t)) / t2, (t - st) / (t2 * t)


@njit(**_JIT)
def _coef(t2):
    """(a, b, da, db): da, db the derivatives of a, b by t^2 (series below SERIES_T2_DERIVATIVES)."""
    a, b = _sab(t2)
    if t2 < SERIES_T2_DERIVATIVES:
        x = t2
        da = (-1.0 / 24.0) * (1.0 - x / 15.0 * (1.0 - 3.0 * x / 112.0 * (1.0 - 2.0 * x / 135.0)))
        db = (-1.0 / 120.0) * (1.0 - x / 21.0 * (1.0 - x / 48.0 * (1.0 - 2.0 * x / 165.0)))
    else:
        t = math.sqrt(t2)
        s = math.sin(t) / t
        da = (s - 2.0 * a) / (2.0 * t2)
        db = (a - 3.0 * b) / (2.0 * t2)
    return a, b, da, db


@njit(**_JIT)
def warp(u, theta, out):
    """out (k, 3) = R~(theta) u."""
    for p in range(u.shape[0]):
        ux, uy, uz = u[p, 0], u[p, 1], u[p, 2]
        tx, ty, tz = theta[p, 0], theta[p, 1], theta[p, 2]
        t2 = tx * tx + ty * ty + tz * tz
        a, b = _sab(t2)
        tdu = tx * ux + ty * uy + tz * uz
        out[p, 0] = ux + a * (ty * uz - tz * uy) + b * (tx * tdu - ux * t2)
        out[p, 1] = uy + a * (tz * ux - tx * uz) + b * (ty * tdu - uy * t2)
        out[p, 2] = uz + a * (tx * uy - ty * ux) + b * (tz * tdu - uz * t2)
    return out


@njit(**_JIT)
def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(**_JIT)
def warp_tangent(u, theta, du, dtheta, out):
    """out (k, 3): the change of R~(theta) u along (du, dtheta)."""
    for p in range(u.shape[0]):
        ux, uy, uz = u[p, 0], u[p, 1], u[p, 2]
        tx, ty, tz = theta[p, 0], theta[p, 1], theta[p, 2]
        vx, vy, vz = du[p, 0], du[p, 1], du[p, 2]
        wx, wy, wz = dtheta[p, 0], dtheta[p, 1], dtheta[p, 2]
        a, b, da, db = _coef(tx * tx + ty * ty + tz * tz)
        tux, tuy, tuz = _cross(tx, ty, tz, ux, uy, uz)
        ttux, ttuy, ttuz = _cross(tx, ty, tz, tux, tuy, tuz)
        tvx, tvy, tvz = _cross(tx, ty, tz, vx, vy, vz)
        ttvx, ttvy, ttvz = _cross(tx, ty, tz, tvx, tvy, tvz)
        wux, wuy, wuz = _cross(wx, wy, wz, ux, uy, uz)
        tu_dot = tx * ux + ty * uy + tz * uz
        wu_dot = wx * ux + wy * uy + wz * uz
        s_dot = 2.0 * (tx * wx + ty * wy + tz * wz)
        out[p, 0] = (vx + a * tvx + b * ttvx + a * wux + b * (wx * tu_dot + tx * wu_dot - ux * s_dot)
                     + s_dot * (da * tux + db * ttux))
        out[p, 1] = (vy + a * tvy + b * ttvy + a * wuy + b * (wy * tu_dot + ty * wu_dot - uy * s_dot)
                     + s_dot * (da * tuy + db * ttuy))
        out[p, 2] = (vz + a * tvz + b * ttvz + a * wuz + b * (wz * tu_dot + tz * wu_dot - uz * s_dot)
                     + s_dot * (da * tuz + db * ttuz))
    return out


@njit(**_JIT)
def warp_pullback(u, theta, f, f_u, f_theta):
    """f_u = R~^T f and f_theta = (d(R~ u)/d theta)^T f, (k, 3) each."""
    for p in range(u.shape[0]):
        ux, uy, uz = u[p, 0], u[p, 1], u[p, 2]
        tx, ty, tz = theta[p, 0], theta[p, 1], theta[p, 2]
        fx, fy, fz = f[p, 0], f[p, 1], f[p, 2]
        a, b, da, db = _coef(tx * tx + ty * ty + tz * tz)
        tux, tuy, tuz = _cross(tx, ty, tz, ux, uy, uz)
        ttux, ttuy, ttuz = _cross(tx, ty, tz, tux, tuy, tuz)
        tfx, tfy, tfz = _cross(tx, ty, tz, fx, fy, fz)
        ttfx, ttfy, ttfz = _cross(tx, ty, tz, tfx, tfy, tfz)
        f_u[p, 0] = fx - a * tfx + b * ttfx
        f_u[p, 1] = fy - a * tfy + b * ttfy
        f_u[p, 2] = fz - a * tfz + b * ttfz
        ufx, ufy, ufz = _cross(ux, uy, uz, fx, fy, fz)
        tu_dot = tx * ux + ty * uy + tz * uz
        tf_dot = tx * fx + ty * fy + tz * fz
        uf_dot = ux * fx + uy * fy + uz * fz
        r = 2.0 * (da * (tux * fx + tuy * fy + tuz * fz) + db * (ttux * fx + ttuy * fy + ttuz * fz))
        f_theta[p, 0] = a * ufx + b * (tu_dot * fx + ux * tf_dot - 2.0 * tx * uf_dot) + tx * r
        f_theta[p, 1] = a * ufy + b * (tu_dot * fy + uy * tf_dot - 2.0 * ty * uf_dot) + ty * r
        f_theta[p, 2] = a * ufz + b * (tu_dot * fz + uz * tf_dot - 2.0 * tz * uf_dot) + tz * r
    return f_u, f_theta


@njit(**_JIT)
def warp_jacobians(u, theta, x, Rt, D):
    """x (k, 3) = R~ u, Rt (k, 3, 3) = R~, D (k, 3, 3) = d(R~ u)/d theta."""
    for p in range(u.shape[0]):
        ux, uy, uz = u[p, 0], u[p, 1], u[p, 2]
        tx, ty, tz = theta[p, 0], theta[p, 1], theta[p, 2]
        t2 = tx * tx + ty * ty + tz * tz
        a, b, da, db = _coef(t2)
        tux, tuy, tuz = _cross(tx, ty, tz, ux, uy, uz)
        tu_dot = tx * ux + ty * uy + tz * uz
        ttux, ttuy, ttuz = tx * tu_dot - ux * t2, ty * tu_dot - uy * t2, tz * tu_dot - uz * t2
        x[p, 0] = ux + a * tux + b * ttux
        x[p, 1] = uy + a * tuy + b * ttuy
        x[p, 2] = uz + a * tuz + b * ttuz
        th = (tx, ty, tz)
        uu = (ux, uy, uz)
        cc = (2.0 * (da * tux + db * ttux), 2.0 * (da * tuy + db * ttuy), 2.0 * (da * tuz + db * ttuz))
        diag_r = 1.0 - b * t2
        diag_d = b * tu_dot
        for i in range(3):
            for j in range(3):
                Rt[p, i, j] = b * th[i] * th[j]
                D[p, i, j] = b * th[i] * uu[j] - 2.0 * b * uu[i] * th[j] + cc[i] * th[j]
            Rt[p, i, i] += diag_r
            D[p, i, i] += diag_d
        # R~ += a [theta]x;  D -= a [u]x
        Rt[p, 0, 1] -= a * tz
        Rt[p, 0, 2] += a * ty
        Rt[p, 1, 2] -= a * tx
        Rt[p, 1, 0] += a * tz
        Rt[p, 2, 0] -= a * ty
        Rt[p, 2, 1] += a * tx
        D[p, 0, 1] += a * uz
        D[p, 0, 2] -= a * uy
        D[p, 1, 2] += a * ux
        D[p, 1, 0] -= a * uz
        D[p, 2, 0] += a * uy
        D[p, 2, 1] -= a * ux
    return x, Rt, D


@njit(**_JIT)
def warp_render(ut, out, work):
    """out (n, 3) float32 += R~(theta) u, ut (6, n) float32 rows u_x, u_y, u_z, theta_x, theta_y,
    theta_z; work (>= 4, n) float32 scratch.  As warp._warp_render_numpy: float32 polynomials in
    t^2 up to RENDER_T2 (a loop the compiler vectorizes: component-major in and out), the exact
    closed forms in float64 beyond (rare), then the interleaved (n, 3) output."""
    n = ut.shape[1]
    for p in range(n):
        ux, uy, uz = ut[0, p], ut[1, p], ut[2, p]
        tx, ty, tz = ut[3, p], ut[4, p], ut[5, p]
        t2 = tx * tx + ty * ty + tz * tz
        a = ((((t2 * np.float32(1.0 / 3628800.0) - np.float32(1.0 / 40320.0)) * t2 + np.float32(1.0 / 720.0)) * t2
              - np.float32(1.0 / 24.0)) * t2 + np.float32(0.5))
        b = (((t2 * np.float32(-1.0 / 362880.0) + np.float32(1.0 / 5040.0)) * t2 - np.float32(1.0 / 120.0)) * t2
             + np.float32(1.0 / 6.0))
        tdu = tx * ux + ty * uy + tz * uz
        work[0, p] = ux + a * (ty * uz - tz * uy) + b * (tx * tdu - ux * t2)
        work[1, p] = uy + a * (tz * ux - tx * uz) + b * (ty * tdu - uy * t2)
        work[2, p] = uz + a * (tx * uy - ty * ux) + b * (tz * tdu - uz * t2)
        work[3, p] = t2
    for p in range(n):
        if work[3, p] > RENDER_T2:
            vx, vy, vz = np.float64(ut[0, p]), np.float64(ut[1, p]), np.float64(ut[2, p])
            sx, sy, sz = np.float64(ut[3, p]), np.float64(ut[4, p]), np.float64(ut[5, p])
            s2 = sx * sx + sy * sy + sz * sz
            ca, cb = _sab(s2)
            sdv = sx * vx + sy * vy + sz * vz
            work[0, p] = vx + ca * (sy * vz - sz * vy) + cb * (sx * sdv - vx * s2)
            work[1, p] = vy + ca * (sz * vx - sx * vz) + cb * (sy * sdv - vy * s2)
            work[2, p] = vz + ca * (sx * vy - sy * vx) + cb * (sz * sdv - vz * s2)
        out[p, 0] += work[0, p]
        out[p, 1] += work[1, p]
        out[p, 2] += work[2, p]
    return out
