"""Modal warping (Choi & Ko, "Modal Warping", IEEE TVCG 2005): linear modes without the linear artefacts.

Linear modes move every point along a straight line, so a bent bar grows longer and a twisted one
swells.  Modal warping keeps the modal dynamics (the oscillators are untouched) and changes only
the map from modal coordinates z to positions: each point's linear displacement u = W z is taken
in a local frame that turns with the small-strain rotation field of the modes.

- The **rotation field** of mode i is half the curl of its displacement field: per linear tet
  (constant gradient) omega_t = 1/2 sum_a grad(lambda_a) x w_a, averaged over the tets around a
  node weighted by volume (:func:`rotation_field`, computed once by precompute and stored in the
  model as ``mode_rotations`` (3 n_nodes, n_modes), node-major like the modes).
- A point with linear displacement u and rotation vector theta = Theta z (theta = |theta|) is drawn at

      x = X + R~(theta) u,   R~ = I + (1 - cos t)/t^2 [theta]x + (t - sin t)/t^3 [theta]x^2

  R~ is the mean of the rotations exp(s [theta]x) for s in [0, 1]: the displacement integrated
  along a path on which the point turns steadily to theta (Choi & Ko's closed form, :func:`warp`).
  A pure twist then moves points along exact arcs (no swelling); to first order in z x = X + u.
- **Forces** are pulled back through the warp: a world force f at a point drives the modes as
  g = J^T f with J = d x / d z (:func:`warp_pullback`), the virtual work of f on the drawn motion,
  so a load that keeps its world direction stops bending a beam that has turned towards it, and
  a conservative load (gravity) keeps the energy balance.  (Choi & Ko rotate f into the local frame,
  g = W^T R(theta)^T f; against CalculiX NLGEOM on a cantilever the pull-back is closer: 2.4 % vs
  2.9 % of the length at 40 % deflection.)
- **Constraints** (a dragged or pinned point) are met in the warped configuration: the linear
  constraint solve is kept, and Newton's method finds the linear targets whose warped images are
  the requested targets (:func:`warped_targets`).

Shapes: points are rows of (k, 3) arrays; every function here is vectorized over points (and any
leading axes).  Derivatives are analytic (tests check them against complex-step derivatives).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .. import _compiled

# Below these |theta|^2 the coefficients use their Taylor series (the closed forms cancel
# there): s, a, b below 1e-4 (closed forms keep ~1e-11 relative there, the 3-term series
# ~1e-17), their derivatives da, db below 1e-2 (closed ~1e-11, 4-term series ~1e-16).
_SERIES_T2 = 1e-4
_SERIES_T2_DERIVATIVES = 1e-2


def _coefficients(t2: np.ndarray, derivatives: bool = True):
    """(s, a, b[, da, db]) for t^2 = |theta|^2 (n,): s = sin t / t, a = (1 - cos t) / t^2,
    b = (t - sin t) / t^3, and da, db their derivatives by t^2; Taylor series where t^2 is small."""
    t2 = np.asarray(t2, dtype=float)
    lo = float(t2.min()) if t2.size else 1.0
    out = _blend(t2, lo, _SERIES_T2, _closed, _series)
    if derivatives:
        out += _blend(t2, lo, _SERIES_T2_DERIVATIVES, _closed_derivatives, _series_derivatives)
    return out


def _blend(t2, lo, limit, closed, series):
    if lo >= limit:
        return closed(t2)
    small = t2 < limit
    if small.all():
        return series(t2)
    out = closed(np.where(small, 1.0, t2))         # keep the closed forms away from 0
    for c, sc in zip(out, series(t2[small])):
        c[small] = sc
    return out


def _closed(t2):
    t = np.sqrt(t2)
    sin_t = np.sin(t)
    return sin_t / t, (1.0 - np.cos(t)) / t2, (t - sin_t) / (t2 * t)


def _closed_derivatives(t2):
    s, a, b = _closed(t2)
    return (s - 2.0 * a) / (2.0 * t2), (a - 3.0 * b) / (2.0 * t2)


def _series(x):
    """s, a, b as Taylor series in x = t^2 (three terms)."""
    return (1.0 - x / 6.0 * (1.0 - x / 20.0), 0.5 - x / 24.0 * (1.0 - x / 30.0),
            1.0 / 6.0 - x / 120.0 * (1.0 - x / 42.0))


def _series_derivatives(x):
    """da, db as Taylor series in x = t^2 (four terms)."""
    return ((-1.0 / 24.0) * (1.0 - x / 15.0 * (1.0 - 3.0 * x / 112.0 * (1.0 - 2.0 * x / 135.0))),
            (-1.0 / 120.0) * (1.0 - x / 21.0 * (1.0 - x / 48.0 * (1.0 - 2.0 * x / 165.0))))


# ---- the point maps: compiled kernels where numba is there, numpy otherwise ---------------
# runtime/_warp_kernels.py (one loop over points), or the numpy maps below (the reference: tests
# compare the two); modaldef._compiled has the switch.
def kernels():
    """The compiled kernel module in use, or None (the numpy maps)."""
    return _compiled.load("modaldef.runtime._warp_kernels")


def _points(*arrays):
    """(k, 3) float64 C-contiguous views of same-shaped (..., 3) arrays, or None when their
    shapes differ (broadcasting: the numpy maps)."""
    shape = arrays[0].shape
    if shape[-1:] != (3,) or any(a.shape != shape for a in arrays[1:]):
        return None
    return [np.ascontiguousarray(a.reshape(-1, 3)) for a in arrays]


def warp(u, theta):
    """Warped displacements R~(theta) u: u, theta (..., 3) -> (..., 3)."""
    u = np.asarray(u, dtype=float)
    theta = np.asarray(theta, dtype=float)
    K = kernels()
    flat = None if K is None else _points(u, theta)
    if flat is None:
        return _warp_numpy(u, theta)
    return K.warp(*flat, np.empty_like(flat[0])).reshape(u.shape)


def warp_tangent(u, theta, du, dtheta):
    """The change of R~(theta) u along (du, dtheta), all (..., 3): R~ du + d(R~ u)/d theta dtheta
    (a warped velocity, from the linear velocity du and the rotation rate dtheta)."""
    u, theta, du, dtheta = (np.asarray(v, dtype=float) for v in (u, theta, du, dtheta))
    K = kernels()
    flat = None if K is None else _points(u, theta, du, dtheta)
    if flat is None:
        return _warp_tangent_numpy(u, theta, du, dtheta)
    return K.warp_tangent(*flat, np.empty_like(flat[0])).reshape(u.shape)


def warp_pullback(u, theta, f):
    """(f_u, f_theta), each (..., 3): a world force f (..., 3) at points with linear displacement
    u and rotation theta, pulled back through the warp: f_u = R~^T f, f_theta = (d(R~ u)/d theta)^T f,
    so f . dx = f_u . du + f_theta . dtheta (virtual work) and the modal force is W^T f_u + Theta^T f_theta."""
    u, theta, f = (np.asarray(v, dtype=float) for v in (u, theta, f))
    K = kernels()
    flat = None if K is None else _points(u, theta, f)
    if flat is None:
        return _warp_pullback_numpy(u, theta, f)
    f_u, f_theta = K.warp_pullback(*flat, np.empty_like(flat[0]), np.empty_like(flat[0]))
    return f_u.reshape(u.shape), f_theta.reshape(u.shape)


def warp_jacobians(u, theta):
    """(x, Rt, D) at k points, u, theta (k, 3): x (k, 3) = R~(theta) u, Rt (k, 3, 3) = R~(theta),
    D (k, 3, 3) = d(R~(theta) u)/d theta; the warped displacement moves by Rt du + D dtheta."""
    u = np.asarray(u, dtype=float)
    theta = np.asarray(theta, dtype=float)
    K = kernels()
    flat = None if K is None or u.ndim != 2 else _points(u, theta)
    if flat is None:
        return _warp_jacobians_numpy(u, theta)
    k = len(flat[0])
    return K.warp_jacobians(*flat, np.empty((k, 3)), np.empty((k, 3, 3)), np.empty((k, 3, 3)))


def warp_render(ut: np.ndarray, out: np.ndarray, work: np.ndarray) -> np.ndarray:
    """out (n, 3) float32 += R~(theta) u for the per-frame surface.

    ut (6, n) float32: the rows u_x, u_y, u_z, theta_x, theta_y, theta_z (one matrix-vector
    product with a component-major basis); work (6, n) float32 scratch.
    Polynomial coefficients in t^2 (no trigonometry per vertex) up to |theta| = 1 rad, the
    exact map beyond."""
    K = kernels()
    if K is None:
        return _warp_render_numpy(ut, out, work)
    return K.warp_render(ut, out, work)


_I1, _I2 = np.array([1, 2, 0]), np.array([2, 0, 1])


def _cross(a, b):
    """a x b over the last axis (3,) (np.cross is slow on many short rows)."""
    return a[..., _I1] * b[..., _I2] - a[..., _I2] * b[..., _I1]


def _dot(a, b):
    return np.einsum("...c,...c->...", a, b)


def _warp_numpy(u, theta):
    """Warped displacements R~(theta) u: u, theta (..., 3) -> (..., 3)."""
    u = np.asarray(u, dtype=float)
    theta = np.asarray(theta, dtype=float)
    t2 = _dot(theta, theta)
    _, a, b = _coefficients(t2, derivatives=False)
    # theta x (theta x u) = theta (theta . u) - u t^2
    ttu = theta * _dot(theta, u)[..., None] - u * t2[..., None]
    return u + a[..., None] * _cross(theta, u) + b[..., None] * ttu


def _warp_tangent_numpy(u, theta, du, dtheta):
    """The change of R~(theta) u along (du, dtheta), all (..., 3): R~ du + d(R~ u)/d theta dtheta
    (a warped velocity, from the linear velocity du and the rotation rate dtheta)."""
    u, theta, du, dtheta = (np.asarray(v, dtype=float) for v in (u, theta, du, dtheta))
    _, a, b, da, db = _coefficients(_dot(theta, theta))
    a, b, da, db = a[..., None], b[..., None], da[..., None], db[..., None]
    tu = _cross(theta, u)
    ttu = _cross(theta, tu)
    tdu = _cross(theta, du)
    tu_dot = _dot(theta, u)[..., None]
    s_dot = 2.0 * _dot(theta, dtheta)[..., None]              # d(t^2)
    return (du + a * tdu + b * _cross(theta, tdu)
            + a * _cross(dtheta, u)
            + b * (dtheta * tu_dot + theta * _dot(dtheta, u)[..., None] - u * s_dot)
            + s_dot * (da * tu + db * ttu))


def _warp_pullback_numpy(u, theta, f):
    """(f_u, f_theta), each (..., 3): a world force f (..., 3) at points with linear displacement
    u and rotation theta, pulled back through the warp: f_u = R~^T f, f_theta = (d(R~ u)/d theta)^T f,
    so f . dx = f_u . du + f_theta . dtheta (virtual work) and the modal force is W^T f_u + Theta^T f_theta."""
    u, theta, f = (np.asarray(v, dtype=float) for v in (u, theta, f))
    _, a, b, da, db = _coefficients(_dot(theta, theta))
    a, b, da, db = a[..., None], b[..., None], da[..., None], db[..., None]
    tu = _cross(theta, u)
    ttu = _cross(theta, tu)
    tf = _cross(theta, f)
    f_u = f - a * tf + b * _cross(theta, tf)                  # R~^T = I - a [theta]x + b [theta]x^2
    f_theta = (a * _cross(u, f)
               + b * (_dot(theta, u)[..., None] * f + u * _dot(theta, f)[..., None] - 2.0 * theta * _dot(u, f)[..., None])
               + 2.0 * theta * (da * _dot(tu, f)[..., None] + db * _dot(ttu, f)[..., None]))
    return f_u, f_theta


def warped_gravity(modes: np.ndarray, rotations: np.ndarray, node_mass: np.ndarray, z: np.ndarray,
                   acceleration: np.ndarray) -> np.ndarray:
    """(k,) modal force of a uniform acceleration (3,) on the nodes' masses (n_nodes,), pulled
    back through the warp at z (k,): W^T f_u + Theta^T f_theta; modes, rotations (3 n_nodes, k)."""
    f = node_mass[:, None] * np.asarray(acceleration, float)[None, :]
    f_u, f_theta = warp_pullback((modes @ z).reshape(-1, 3), (rotations @ z).reshape(-1, 3), f)
    return modes.T @ f_u.reshape(-1) + rotations.T @ f_theta.reshape(-1)


def _warp_jacobians_numpy(u, theta):
    """(x, Rt, D) at k points, u, theta (k, 3): x (k, 3) = R~(theta) u, Rt (k, 3, 3) = R~(theta),
    D (k, 3, 3) = d(R~(theta) u)/d theta; the warped displacement moves by Rt du + D dtheta."""
    u = np.asarray(u, dtype=float)
    theta = np.asarray(theta, dtype=float)
    t2 = np.einsum("kc,kc->k", theta, theta)
    _, a, b, da, db = _coefficients(t2)
    tu = _cross(theta, u)
    ttu = theta * np.einsum("kc,kc->k", theta, u)[:, None] - u * t2[:, None]     # theta x (theta x u)
    x = u + a[:, None] * tu + b[:, None] * ttu
    # R~ = I + a [theta]x + b [theta]x^2, with [theta]x^2 = theta theta^T - t^2 I.
    Rt = b[:, None, None] * theta[:, :, None] * theta[:, None, :]
    diag = 1.0 - b * t2
    Rt[:, 0, 0] += diag
    Rt[:, 1, 1] += diag
    Rt[:, 2, 2] += diag
    at = a[:, None] * theta
    Rt[:, 0, 1] -= at[:, 2]
    Rt[:, 0, 2] += at[:, 1]
    Rt[:, 1, 2] -= at[:, 0]
    Rt[:, 1, 0] += at[:, 2]
    Rt[:, 2, 0] -= at[:, 1]
    Rt[:, 2, 1] += at[:, 0]
    # d(theta x u) = -[u]x dtheta; d(theta x (theta x u)) = ((theta.u) I + theta u^T - 2 u theta^T) dtheta.
    bt = b[:, None] * theta
    D = bt[:, :, None] * u[:, None, :] - 2.0 * (b[:, None] * u)[:, :, None] * theta[:, None, :]
    D += (2.0 * (da[:, None] * tu + db[:, None] * ttu))[:, :, None] * theta[:, None, :]
    diag = b * np.einsum("kc,kc->k", theta, u)
    D[:, 0, 0] += diag
    D[:, 1, 1] += diag
    D[:, 2, 2] += diag
    au = a[:, None] * u
    D[:, 0, 1] += au[:, 2]
    D[:, 0, 2] -= au[:, 1]
    D[:, 1, 2] += au[:, 0]
    D[:, 1, 0] -= au[:, 2]
    D[:, 2, 0] += au[:, 1]
    D[:, 2, 1] -= au[:, 0]
    return x, Rt, D


# ---- precompute ---------------------------------------------------------------------------
def rotation_field(nodes: np.ndarray, tets: np.ndarray, modes: np.ndarray, chunk: int = 8192) -> np.ndarray:
    """(3 n_nodes, n_modes) float64: per-node rotation vectors per unit modal coordinate.

    nodes (n_nodes, 3); tets (n_tets, 4); modes (3 n_nodes, n_modes) node-major.  Per tet the
    rotation is half the curl of the (linear) displacement field, 1/2 sum_a grad(lambda_a) x w_a;
    a node takes the volume-weighted mean of its tets' (nodes in no tet get zero)."""
    nodes = np.asarray(nodes, dtype=float)
    tets = np.asarray(tets, dtype=np.int64)
    n, r = nodes.shape[0], modes.shape[1]
    W = np.asarray(modes, dtype=float).reshape(n, 3, r)
    out = np.zeros((n, 3, r))
    weight = np.zeros(n)
    for s in range(0, len(tets), chunk):
        T = tets[s:s + chunk]
        x = nodes[T]                                                   # (c, 4, 3)
        D = np.transpose(x[:, 1:] - x[:, :1], (0, 2, 1))               # (c, 3, 3) columns x_a - x_0
        vol6 = np.linalg.det(D)
        ok = np.abs(vol6) > 0
        Dinv = np.zeros_like(D)
        Dinv[ok] = np.linalg.inv(D[ok])
        g = np.empty((len(T), 4, 3))                                   # grad lambda_a
        g[:, 1:] = Dinv
        g[:, 0] = -Dinv.sum(axis=1)
        w = W[T]                                                       # (c, 4, 3, r)
        # 1/2 sum_a g_a x w_a, with the cross product written out over the component axis.
        ga = g[:, :, :, None]
        om = 0.5 * np.stack([(ga[:, :, 1] * w[:, :, 2] - ga[:, :, 2] * w[:, :, 1]).sum(1),
                             (ga[:, :, 2] * w[:, :, 0] - ga[:, :, 0] * w[:, :, 2]).sum(1),
                             (ga[:, :, 0] * w[:, :, 1] - ga[:, :, 1] * w[:, :, 0]).sum(1)], axis=1)
        vol = np.abs(vol6) / 6.0
        A = sp.csr_matrix((np.repeat(vol, 4), (T.ravel(), np.repeat(np.arange(len(T)), 4))),
                          shape=(n, len(T)))
        out += (A @ om.reshape(len(T), 3 * r)).reshape(n, 3, r)
        weight += np.asarray(A.sum(axis=1)).ravel()
    out /= np.where(weight > 0, weight, 1.0)[:, None, None]
    return out.reshape(3 * n, r)


# ---- constraints --------------------------------------------------------------------------
def warped_targets(values, jacobian, y0, targets, scale, tol: float = 1e-12, max_iter: int = 12):
    """Newton's method for the linear targets y whose warped images meet the requested targets.

    values(y) -> (m,): the warped values of the constrained rows when the linear constraint
    solve is given targets y (m,); jacobian(y) -> (m, m): d values / d y.  y0: the start (last
    step's answer, or the targets themselves).  Stops when every row is within tol * scale (scale
    (m,) or a scalar: the rows' natural sizes, e.g. the body's size for positions).  The Jacobian
    is kept while each step cuts the residual tenfold (chord steps: one values call each) and
    recomputed otherwise.  A step that does not lower the residual's 2-norm is halved (up to 8
    times); a set that cannot be met stops at its least-squares compromise instead of
    diverging, and within 1000 tol of the targets a step that does not help ends the solve (the
    round-off floor).  Returns (y, residual (m,), iterations)."""
    y = np.array(y0, dtype=float)
    r = values(y) - targets
    norm = float(r @ r)
    limit = tol * np.asarray(scale)
    inv, fresh = None, False
    for it in range(max_iter):
        if np.all(np.abs(r) <= limit):
            return y, r, it
        if inv is None:
            J = jacobian(y)
            try:
                inv = np.linalg.inv(J)
                if not np.all(np.isfinite(inv)):
                    raise np.linalg.LinAlgError
            except np.linalg.LinAlgError:
                inv = np.linalg.pinv(J, rcond=1e-9)          # a degenerate set: least squares
            fresh = True
        step = inv @ r
        tries = 1 if np.all(np.abs(r) <= 1e3 * limit) else 8
        for _ in range(tries):
            y_new = y - step
            r_new = values(y_new) - targets
            n_new = float(r_new @ r_new)
            if n_new < norm:
                break
            step *= 0.5
        else:
            if not fresh:                         # a stale Jacobian: retry with a fresh one
                inv = None
                continue
            return y, r, it + 1                   # no descent left: the least-squares compromise
        stalled = n_new > (1.0 - 1e-3) * norm     # a set that cannot be met: the compromise is reached
        if n_new > 1e-2 * norm:                   # slow: refresh the Jacobian for the next step
            inv = None
        fresh = False
        y, r, norm = y_new, r_new, n_new
        if stalled and inv is not None:
            return y, r, it + 1
    return y, r, max_iter


# The render path's coefficients as polynomials in t^2 (no trigonometry per vertex): a to 5
# terms, b to 4; below t^2 = _RENDER_T2 (|theta| <= 1 rad) their errors are below 1e-8 of a and
# 2e-7 of b (float32 round-off); vertices turned further take the exact map.
_RENDER_T2 = 1.0


def _warp_render_numpy(ut: np.ndarray, out: np.ndarray, work: np.ndarray) -> np.ndarray:
    """out (n, 3) float32 += R~(theta) u for the per-frame surface.

    ut (6, n) float32: the rows u_x, u_y, u_z, theta_x, theta_y, theta_z (one matrix-vector
    product with a component-major basis); work (6, n) float32 scratch.  The same map as
    :func:`warp`, written as x = s u + a (theta x u) + b (theta . u) theta with s = 1 - b t^2,
    in about 55 passes over contiguous float32 arrays."""
    ux, uy, uz, tx, ty, tz = ut
    t2, a, b, d, w, c = work
    np.multiply(tx, tx, out=t2)
    np.multiply(ty, ty, out=w)
    t2 += w
    np.multiply(tz, tz, out=w)
    t2 += w
    np.multiply(t2, 1.0 / 3628800.0, out=a)     # a = 1/2 - x/24 + x^2/720 - x^3/40320 + x^4/3628800
    a -= 1.0 / 40320.0
    a *= t2
    a += 1.0 / 720.0
    a *= t2
    a -= 1.0 / 24.0
    a *= t2
    a += 0.5
    np.multiply(t2, -1.0 / 362880.0, out=b)     # b = 1/6 - x/120 + x^2/5040 - x^3/362880
    b += 1.0 / 5040.0
    b *= t2
    b -= 1.0 / 120.0
    b *= t2
    b += 1.0 / 6.0
    np.multiply(tx, ux, out=d)                                   # d = b (theta . u)
    np.multiply(ty, uy, out=w)
    d += w
    np.multiply(tz, uz, out=w)
    d += w
    d *= b
    np.multiply(b, t2, out=b)                                    # s = 1 - b t^2 (b is spent)
    np.subtract(1.0, b, out=b)
    s = b
    for col, (p, q, r, k) in enumerate(((ty, uz, tz, uy), (tz, ux, tx, uz), (tx, uy, ty, ux))):
        np.multiply(p, q, out=c)                                 # (theta x u)_col
        np.multiply(r, k, out=w)
        c -= w
        c *= a
        np.multiply(s, ut[col], out=w)
        c += w
        np.multiply(d, ut[3 + col], out=w)
        c += w
        out[:, col] += c
    if float(t2.max()) > _RENDER_T2:                              # rare: far turned vertices, exactly
        far = np.flatnonzero(t2 > _RENDER_T2)
        u = ut[:3, far].T.astype(float)
        th = ut[3:, far].T.astype(float)
        out[far] += (_warp_numpy(u, th) - (s[far, None] * u + a[far, None] * _cross(th, u)
                                    + d[far, None] * th)).astype(np.float32)
    return out
