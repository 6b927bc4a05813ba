"""Constraint-based contact and joints (paper 3.4.2, DESIGN.md section 8).

Two stages per (sub)step, both complementarity problems solved as convex QPs (contact.lcp):
- velocity stage: non-negative normal impulses so that no contact leaves with a negative normal
  velocity (w = K_imp lam + v_n >= 0, lam >= 0, lam w = 0), joints' relative velocity set to zero;
  no restitution coefficient: rebound comes from the elastic modes the impulse excites; friction
  impulses within mu times the normal impulses;
- force stage: non-negative normal forces held over the step so that no contact accelerates inward.
  It is posed exactly over the step, as DESIGN.md section 5 asks of constraints: with the
  unconstrained end-of-step gaps e (closed form, `motion.advance`) and the end-of-step response
  K_pos of held forces (rigid h^2/2, modal hold gain G), gap_end = K_pos f + e >= 0, f >= 0,
  f gap_end = 0: the integral of the contact acceleration over the step, so resting contact stays
  on the surface instead of drifting through it.  Joints: gap_end = 0 (no drift).
  Friction in the force stage: the step's friction is found as one held force against the slip
  at the end of the step (clamped or Coulomb, within mu f_n), and a sticking contact receives it as
  two parts inside its budget: an impulse at the start that stops its slip there and a held rest
  that keeps the point in place over the step (not where that impulse would make a contact
  approach: at an impact it can drive a struck corner into the ground through the modes).  Its
  point then neither moves nor creeps, so its (possibly large) static friction does no work;
  delivered as one held force, the point would creep by h v0/2 a step and the static friction
  would pump energy in and out (the mm/s jitter of a body resting under clamped friction).  A
  sliding contact keeps the held force.  When every loaded contact sticks (rest), normal forces
  and friction are one QP (`_stick_solve`), polished on its active set and Newton-corrected for
  the rotation over the step, so the held points stay put to round-off (no creep, no sinking, no
  work); otherwise normal and friction problems alternate (staggered projections).
- penetrations: a held contact is held at the depth it has (a force that pushed it out would
  leave the bodies the separating speed of the push: energy from nothing); depths beyond a slop
  are moved out at the start of the step by a position projection of the rigid frames that
  changes no velocity (`project_penetrations`).
Friction (contact.friction) never adds energy in either stage, and neither does contact.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import friction as fr
from .lcp import lstsq_min_norm, polish

STAGGER_TOL = 1e-3        # relative change at which the staggered friction iterations stop
GROUP_ROWS = 48        # rows of independent parts solved together (see _groups)
# a start friction impulse may make a contact approach by at most PUSH_IN gap_tol over the step
# (v h / 2; the scene's gap_tol is 1 % of its penetration tolerance: a quarter of it)
PUSH_IN = 25.0
from .rows import (PartMatrix, Rows, contact_rows, generalized, linearize, part_index, part_responses, row_values,
                   row_velocities, tangent_basis)


@dataclass
class ContactProblem:
    """Rows of one solve: [normals (m), joints (n_j), t1 (m_f), t2 (m_f)] and their bookkeeping;
    parts: the independent sub-problems (bodies linked by contacts or joints), each (normal rows,
    friction contacts) as index arrays into [0, n_normal) and [0, m_f)."""

    rows: Rows
    n_contacts: int
    n_joint: int
    fric: np.ndarray       # (m_f,) indices of the contacts with friction
    mu: np.ndarray         # (m_f,)
    parts: tuple = ()
    cache: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def n_normal(self) -> int:
        return self.n_contacts + self.n_joint

    def part(self, i: int):
        """(rows of part i into the full row set: normals then t1 then t2, its normal rows, the
        normal row of each of its friction contacts within them, their mu); kept, read-only."""
        key = ("part", i)
        got = self.cache.get(key)
        if got is None:
            nc, fc = self.parts[i]
            nn, mf = self.n_normal, len(self.fric)
            sel = np.concatenate([nc, nn + fc, nn + mf + fc])
            got = (sel, nc, np.searchsorted(nc, self.fric[fc]), self.mu[fc])
            for a in got:
                a.flags.writeable = False
            self.cache[key] = got
        return got

    def part_rows(self):
        """[the sorted rows of each part] (normals, then t1, then t2)."""
        got = self.cache.get("part_rows")
        if got is None:
            got = self.cache["part_rows"] = [self.part(i)[0] for i in range(len(self.parts))]
        return got

    def part_index(self):
        """:func:`rows.part_index` of :meth:`part_rows` (kept: every response matrix uses it)."""
        got = self.cache.get("part_index")
        if got is None:
            got = self.cache["part_index"] = part_index(len(self.rows), self.part_rows())
        return got

    def group(self, ids):
        """:meth:`part` for the union of parts `ids`: independent blocks solved as one problem
        (the same answer; one set of solver calls instead of one per part, whose fixed cost is
        most of the time for small parts)."""
        if len(ids) == 1:
            return self.part(ids[0])
        nc = np.sort(np.concatenate([self.parts[i][0] for i in ids]))
        fc = np.sort(np.concatenate([self.parts[i][1] for i in ids]))
        nn, mf = self.n_normal, len(self.fric)
        sel = np.concatenate([nc, nn + fc, nn + mf + fc])
        return sel, nc, np.searchsorted(nc, self.fric[fc]), self.mu[fc]


def _norm(x: np.ndarray) -> float:
    """The 2-norm of a vector (what np.linalg.norm computes, without its dispatch)."""
    return math.sqrt(float(x @ x))


def _linear(bodies, state, prob: ContactProblem):
    """(Linearization, impulse response K1) of the problem's rows at `state`; both stages of a step
    see the same positions (impulses change only velocities), so they are made once."""
    key = (state.position.tobytes(), state.orientation.tobytes(), state.modal[0].tobytes())
    got = prob.cache.get("linear")
    if got is None or got[0] != key:
        lin = linearize(bodies, state, prob.rows)
        got = (key, lin, part_responses(bodies, lin, [(1.0, 1.0, 1.0)], prob.part_rows(), prob.part_index())[0])
        prob.cache["linear"] = got
    return got[1], got[2]


def _parts(rows: Rows, nn: int, fric: np.ndarray):
    """Independent sub-problems: the connected components of the bodies under the normal (and joint)
    rows; a problem over bodies that do not touch splits into blocks, each solved alone."""
    if nn == 0:
        return ()
    a, b = rows.body_a[:nn], rows.body_b[:nn]
    label = a.copy()                       # a body's rows against the world: the body is the part
    pair = b >= 0
    if np.any(pair):
        ids = np.unique(np.concatenate([a, b[pair]]))
        parent = list(range(len(ids)))

        def root(i):
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        links = set(zip(np.searchsorted(ids, a[pair]).tolist(), np.searchsorted(ids, b[pair]).tolist()))
        for x, y in links:
            rx, ry = root(x), root(y)
            if rx != ry:
                parent[rx] = ry
        roots = np.array([root(i) for i in range(len(ids))])
        label = ids[roots[np.searchsorted(ids, a)]]
    flabel = label[fric] if len(fric) else np.zeros(0, np.int64)
    out = []
    for lab in np.unique(label):
        out.append((np.nonzero(label == lab)[0], np.nonzero(flabel == lab)[0]))
    return tuple(out)


def problem(contacts, joint_rows: Rows | None) -> ContactProblem:
    """Rows for contacts (normals, tangents where mu > 0) and joint rows (kept with the contacts:
    both stages of a step ask for the same)."""
    key = ("problem", id(joint_rows))
    got = contacts.cache.get(key)
    if got is None or got[0] is not joint_rows:        # (an id can be reused once its rows are gone)
        got = contacts.cache[key] = (joint_rows, _problem(contacts, joint_rows))
    return got[1]


def _problem(contacts, joint_rows: Rows | None) -> ContactProblem:
    m = len(contacts)
    parts = [contact_rows(contacts)]
    nj = 0 if joint_rows is None else len(joint_rows)
    if nj:
        parts.append(joint_rows)
    fric = np.nonzero(contacts.friction > 0)[0] if m else np.zeros(0, np.int64)
    if len(fric):
        c = contacts.take(fric)
        t1, t2 = tangent_basis(c.normal)
        parts.append(contact_rows(c, t1, -np.inf))
        parts.append(contact_rows(c, t2, -np.inf))
    rows = Rows.concatenate(parts)
    return ContactProblem(rows, m, nj, fric, contacts.friction[fric] if m else np.zeros(0),
                          _parts(rows, m + nj, fric))


def _solve(lo, up, fric, mu, Kn, cn, Kt, ct, Knt, Ktn, friction_model: str, solver, iters: int = 12):
    """Normal (+ joint) multipliers and tangential ones of one part (fric: the normal row of each
    friction contact); see contact.friction."""
    lam_n = solver(Kn, cn, lo, up)
    if not len(fric):
        return lam_n, np.zeros(0)
    lam_t = np.zeros(2 * len(fric))
    for it in range(iters if friction_model == "coulomb" else 1):
        vt = ct + Ktn @ lam_n
        new_t = _friction(friction_model, Kt, vt, mu * np.maximum(lam_n[fric], 0.0), solver, 0.5)
        new_n = solver(Kn, cn + Knt @ new_t, lo, up)
        change = _norm(new_t - lam_t) + _norm(new_n - lam_n)
        scale = _norm(new_t) + _norm(new_n) + 1e-300
        lam_t, lam_n = new_t, new_n
        if change <= 1e-7 * scale:
            break
    return lam_n, lam_t


def project_penetrations(bodies, state, contacts, joint_rows, solver, slop: float):
    """`state` with penetrations deeper than `slop` [m] moved out (to 0.9 slop deep) by a position
    projection: pseudo-impulses p >= 0 on the normal rows (joints kept, to first order) move the
    rigid frames only (dx = F / m, a world rotation by I_w^-1 tau), with no change to any velocity,
    momentum or modal coordinate.  Pushing a penetration out with held forces would leave the
    bodies the separating speed of the push (kinetic energy from nothing, every step a
    penetration is corrected); the projection adds none (a change of gravitational energy aside),
    so contact never adds energy.  The pseudo-impulses solve the complementarity problem
    gap + K_r p >= -0.9 slop, p >= 0, p (gap + K_r p + 0.9 slop) = 0 of the rigid response K_r (a
    small compliance so that contacts outnumbering the freedoms share), one per independent
    part.  Returns (state, whether it moved)."""
    m = len(contacts)
    if m == 0 or not np.any(contacts.gap < -slop):
        return state, False
    prob = problem(contacts, joint_rows)
    nn = prob.n_normal
    normal = prob.cache.get("normal_rows")
    if normal is None:
        normal = prob.rows.take(np.arange(nn))
        prob.cache["normal_rows"] = normal
    gap = row_values(bodies, state, normal)
    deep = gap[:m] < -slop
    if not np.any(deep):
        return state, False
    lin = linearize(bodies, state, normal)
    K = part_responses(bodies, lin, [(1.0, 1.0, 0.0)], [nc for nc, _ in prob.parts])[0]
    p = np.zeros(nn)
    target = np.zeros(nn)
    target[:m] = -0.9 * slop
    c = gap - target
    c[m:] = gap[m:]                                  # joints: keep their (zero) separation
    for nc, _ in prob.parts:
        if not np.any(deep[nc[nc < m]]):
            continue
        Kp = K.sub(nc)
        top = float(np.max(np.diag(Kp)))
        if not top > 0:
            continue                   # anchored bodies only: no frame to move (the force stage holds them)
        Kp = Kp + 1e-6 * top * np.eye(len(nc))
        p[nc] = solver(Kp, c[nc], normal.lower[nc], normal.upper[nc])
    F, tau, _ = generalized(bodies, lin, p, state.modal.shape[1])
    if not np.any(F) and not np.any(tau):
        return state, False
    from ..rigid import quaternion as quat

    out = state.copy()
    out.position += F / bodies.mass[:, None]
    rot = np.einsum("bij,bj->bi", lin.Iw, tau)
    out.orientation = quat.normalize(quat.multiply(quat.from_rotation_vector(rot), state.orientation))
    return bodies.pin_frames(out, state), True


def velocity_stage(bodies, state, contacts, joint_rows, friction_model: str, solver,
                   approach_tol: float, joint_velocity: np.ndarray | None = None, record: dict | None = None,
                   joint_bounds=None):
    """Impulses at contacts that approach faster than approach_tol [m/s] and at joints (whose rows
    get the relative velocity joint_velocity (n_joint_rows,), default zero: a moving constraint
    target's velocity).

    Returns (new state, normal impulses (m,) or None when nothing approached); record: a dict that
    receives "joint" (n_joint_rows,), the joint rows' impulses [N s].  joint_bounds: (lower,
    upper) (n_joint_rows,) [N s] bounds of the joint rows' impulses (default: the rows' own)."""
    from .rows import apply_impulse

    nj = 0 if joint_rows is None else len(joint_rows)
    if len(contacts) == 0 and nj == 0:
        return state, None
    prob = problem(contacts, joint_rows)
    v_now = row_velocities(bodies, state, prob.rows)
    m = prob.n_contacts
    v = v_now
    if joint_velocity is not None and nj:
        v = v_now.copy()
        v[m:m + nj] -= joint_velocity
    if nj == 0 and not np.any(v[:m] < -approach_tol):
        _keep_velocities(prob, state, v_now)
        return state, None
    lin, K = _linear(bodies, state, prob)
    lam = np.zeros(len(prob.rows))
    # the parts where something approaches (or with joints), solved in groups of bounded size
    live = [i for i, (nc, _) in enumerate(prob.parts) if np.any(nc >= m) or np.any(v[nc] < -approach_tol)]
    lower, upper = prob.rows.lower, prob.rows.upper
    if joint_bounds is not None and nj:
        lower, upper = lower.copy(), upper.copy()
        lower[m:m + nj], upper[m:m + nj] = joint_bounds
    for ids in _groups(prob, live, normal_only=True):
        sel, nc, fl, mu = prob.group(ids)
        Ks, vs, k = K.sub(sel), v[sel], len(nc)
        lam_n, lam_t = _solve(lower[nc], upper[nc], fl, mu, Ks[:k, :k], vs[:k],
                              Ks[k:, k:], vs[k:], Ks[:k, k:], Ks[k:, :k], friction_model, solver)
        lam[sel] = np.concatenate([lam_n, lam_t])
    out = apply_impulse(bodies, state, lin, lam)
    _keep_velocities(prob, out, v_now + K @ lam)      # the impulse response is exact for velocities
    if record is not None:
        record["joint"] = lam[m:m + nj].copy()
    return out, lam[:m]


def _state_key(state) -> bytes:
    return b"".join(a.tobytes() for a in (state.position, state.orientation, state.velocity,
                                          state.angular_momentum, state.modal))


def _keep_velocities(prob: ContactProblem, state, v) -> None:
    """Remember the row velocities v of `state` (the force stage asks for them next)."""
    prob.cache["velocities"] = (_state_key(state), v)


def _velocities(bodies, state, prob: ContactProblem):
    got = prob.cache.get("velocities")
    if got is not None and got[0] == _state_key(state):
        return got[1]
    return row_velocities(bodies, state, prob.rows)


def _groups(prob: ContactProblem, ids, max_rows: int = GROUP_ROWS, normal_only: bool = False):
    """`ids` (parts) in consecutive groups of at most max_rows rows (a part larger than that
    alone; normal_only: counting the normal rows only): dense solves grow with the cube of the
    rows, the fixed cost of a solve does not."""
    out, cur, size = [], [], 0
    for i in ids:
        nc, fc = prob.parts[i]
        r = len(nc) + (0 if normal_only else 2 * len(fc))
        if cur and size + r > max_rows:
            out.append(cur)
            cur, size = [], 0
        cur.append(i)
        size += r
    if cur:
        out.append(cur)
    return out


def _friction(friction_model: str, K, c, radius, solver, alpha):
    if friction_model == "coulomb":
        return fr.cone_qp(K, c, radius, solver, alpha)
    return fr.clamped(K, c, radius, alpha)


def _split(total, budget, K1, v0, h):
    """(start impulses, held forces), each (2m,), delivering the held friction `total` (2m,) of a
    step: contacts inside their disk (sticking) whose start slip the budget can stop get the impulse
    that stops it and hold the rest (both parts inside the disk), so the point neither moves nor
    creeps over the step; the others keep `total` as a held force."""
    mf = len(budget)
    mag = np.hypot(total[:mf], total[mf:])
    stick = (budget > 0) & (mag < budget * (1 - 1e-6))
    imp = np.zeros(2 * mf)
    for _ in range(mf):
        idx = np.nonzero(stick)[0]
        if not len(idx):
            return np.zeros(2 * mf), total
        rows = np.concatenate([idx, mf + idx])
        imp[:] = 0.0
        imp[rows] = fr.stop(K1.take(rows, 0).take(rows, 1), v0[rows])
        held = total - imp / h
        fits = (np.hypot(imp[:mf], imp[mf:]) <= h * budget) & (np.hypot(held[:mf], held[mf:]) <= budget)
        if np.all(fits[idx]):
            return imp, held
        stick &= fits
    return np.zeros(2 * mf), total


_FACETS: dict = {}


def _facets(mf: int, n_facets: int):
    """(facet row (mf n_facets,), its contact, the facet normal's t1 and t2 components) of the
    friction polygons of mf contacts: the fixed pattern of the sticking QP's rows, kept by size."""
    got = _FACETS.get((mf, n_facets))
    if got is None:
        P = fr.polygon(n_facets)
        got = (np.arange(mf * n_facets), np.repeat(np.arange(mf), n_facets), np.tile(P[:, 0], mf),
               np.tile(P[:, 1], mf))
        if len(_FACETS) > 256:
            _FACETS.clear()
        _FACETS[(mf, n_facets)] = got
    return got


def _stick_solve(Kp, Ki, K1, e, dx, v0, lo, up, lam_n, fric, mu, h, solver, gap_tol, n_facets: int = 16,
                 tries: int = 3, reg: float = 1e-6):
    """(normal forces, held friction, friction impulses) when every loaded contact sticks, or None.

    Sticking is linear: the impulse that stops each loaded contact's start slip, then one QP for the
    normal forces (gap_end >= 0) and the held friction (the points do not move over the step)
    together, each loaded contact's friction inside a polygon inscribed in its Coulomb disk (linear
    in its normal force; the polygon bounds the step's whole friction, start impulse included).
    The loaded contacts are those that carry a normal force without friction; the others are left
    frictionless (an unloaded contact has no friction to give, and its 2 tangents and polygon rows
    would make the QP several times larger: most contacts of a body on the ground carry nothing).
    When no friction ends on its polygon, the solution is the sticking one exactly (any contact
    may be lifted by at most mu times its slip: checked against gap_tol, as is a contact that
    reaches its polygon and slips, or one the QP loads that had no friction); otherwise None, and
    the staggered iterations take over.  This is the resting case.  Both QPs are polished on their
    final active set (lcp.daqp_solver), so the held points stay put to round-off: no creep, no
    sinking."""
    nn, mf = len(e), len(fric)
    n = nn + 2 * mf
    fric = np.asarray(fric)
    shrink = np.cos(np.pi / n_facets)
    # statically indeterminate contacts (more rows than freedoms): a small compliance picks the
    # least-norm forces, spread over the contacts rather than at the corners of their cones (its
    # own displacement, eps lam, is polished away: it would be a creep and a sinking every step)
    Kreg = np.array(Kp)
    Kreg.ravel()[::n + 1] += reg * float(Kp.diagonal().max())
    # contacts carrying less than the solver's tolerance are unloaded (no friction)
    S = lam_n[fric] > 1e-7 * max(float(np.abs(lam_n).max(initial=0.0)), 1e-300)
    first = True
    for _ in range(tries):
        # the loaded contacts' start slip is stopped (the unloaded have no budget for it)
        idx = np.nonzero(S)[0]
        k = len(idx)
        rt = np.concatenate([idx, mf + idx])
        imp = np.zeros(2 * mf)
        if k:
            imp[rt] = fr.stop(K1.take(rt, 0).take(rt, 1), v0[rt])
            # sliding (or just struck): stopping the slip takes more than twice the budget of the
            # frictionless normal forces, so do not try the QPs
            if np.sum(np.hypot(imp[idx], imp[mf + idx])) > 2.0 * h * np.sum(mu[idx] * lam_n[fric][idx]):
                return None
        c = np.concatenate([e + Ki[:nn, nn:] @ imp, dx + Ki[nn:, nn:] @ imp])
        # the QPs' variables: the normal forces and the loaded contacts' held friction
        sel = np.concatenate([np.arange(nn), nn + rt])
        Ks, cs = Kreg.take(sel, 0).take(sel, 1), c[sel]
        inf = np.full(2 * k, np.inf)
        if first:
            # cheapest first: no cone in the QP (bounds only); it stands when the loaded set stays
            # and every friction lies inside its disk
            first = False
            bl, bu = np.concatenate([lo, -inf]), np.concatenate([up, inf])
            lam, act = solver(Ks, cs, bl, bu, active=True)
            new_n = lam[:nn]
            held = np.zeros(2 * mf)
            held[rt] = lam[nn:]
            loaded = new_n[fric] > 1e-7 * max(float(np.abs(new_n).max(initial=0.0)), 1e-300)
            budget = np.where(loaded, mu * np.maximum(new_n[fric], 0.0), 0.0)
            tot = imp + h * held
            if np.array_equal(loaded, S) and np.all(
                    (np.hypot(held[:mf], held[mf:]) < budget * (1 - 1e-6))[idx]
                    & (np.hypot(tot[:mf], tot[mf:]) <= h * budget)[idx]):
                lam = polish(Kp.take(sel, 0).take(sel, 1), cs, lam, bl, bu, act=act)
                held[rt] = lam[nn:]
                return lam[:nn], held, imp
        # the polygon bounds the step's whole friction, the start impulse included:
        # P . (held + imp / h) <= mu cos(pi / n) f_n
        r, ci, P0, P1 = _facets(k, n_facets)
        A = np.zeros((k * n_facets, nn + 2 * k))
        A[r, nn + ci] = P0
        A[r, nn + k + ci] = P1
        A[r, fric[idx][ci]] = -np.repeat(mu[idx], n_facets) * shrink
        b = -(P0 * imp[idx][ci] + P1 * imp[mf + idx][ci]) / h
        bl, bu = np.concatenate([lo, -inf]), np.concatenate([up, inf])
        lam, act = solver(Ks, cs, bl, bu, A, b, active=True)
        new_n = lam[:nn]
        loaded = new_n[fric] > 1e-7 * max(float(np.abs(new_n).max(initial=0.0)), 1e-300)
        if not np.any(S & ~loaded):
            break
        S = S & loaded
    else:
        return None
    lam = polish(Kp.take(sel, 0).take(sel, 1), cs, lam, bl, bu, A, b, act)
    new_n = lam[:nn]
    held = np.zeros(2 * mf)
    held[rt] = lam[nn:]
    full = np.concatenate([new_n, held])
    budget = np.where(loaded, mu * np.maximum(new_n[fric], 0.0), 0.0)
    # a contact whose friction ends on its polygon may slip, and so may a contact the QP loaded
    # without friction; the relaxation then lifts it by mu times its slip over the step: within
    # gap_tol that is round-off, beyond it the sticking assumption fails (it is sliding)
    slip = Kp[nn:] @ full + c[nn:]
    lift = mu * np.hypot(slip[:mf], slip[mf:])
    tot = imp + h * held
    # (a friction at a polygon corner is on the disk: the start impulse may take it a hair past)
    fits = np.hypot(tot[:mf], tot[mf:]) <= h * budget * (1 + 1e-3)
    ok = np.where(loaded, fits, True) & (lift <= gap_tol)
    if not np.all(ok):
        return None
    held = np.where(np.concatenate([loaded, loaded]), held, 0.0)
    return new_n, held, imp


def _pushes_in(K1nt, vn, lo, tol: float):
    """A test of start friction impulses (2m,): whether they would make a contact (a normal row
    with lower bound 0) approach faster than `tol` [m/s] beyond its approach before them (its
    start normal velocities vn, K1nt their response to the impulses).  A tangential impulse
    moves the normals too, through the rotation and, at a soft body's contact, its modes: at an
    impact the impulse that stops a struck corner's slip can drive the corner into the ground at
    m/s, and the held normal force, posed on the end of the step only, lets it dip by
    centimetres inside the step.  Such an impulse is not the sticking friction of a resting
    contact; the friction is then held over the step instead."""
    contact = lo == 0.0

    def test(imp):
        if not np.any(contact) or not np.any(imp):
            return False
        after = vn + K1nt @ imp
        return bool(np.any((after < np.minimum(vn, 0.0) - tol)[contact]))
    return test


def _held(Kp, Kv, Ki, K1, e, v0, vt, dx, lo, up, fric, mu, h, friction_model, solver, gap_tol, iters,
          lam_n=None, stick=True, stagger=True):
    """(normal forces, held friction, start impulses over all rows, the rows held in place or
    None) of a part (or a group of parts) of the force stage: its matrices over [normals, t1, t2],
    e its end gaps, v0 the start velocities of all its rows, vt / dx the free slip at the end and
    over the step; fric the normal row of each friction contact (see force_stage).  lam_n: its
    frictionless normal forces if known; stick / stagger: try the sticking solve / the staggered
    iterations (None when neither gives an answer)."""
    nn, mf = len(e), len(fric)
    Knn = Kp[:nn, :nn]
    if lam_n is None:
        lam_n = solver(Knn, e, lo, up)
    lam_t = np.zeros(2 * mf)
    imp_t = np.zeros(2 * mf)
    K1t = K1[nn:, nn:]
    pushes_in = _pushes_in(K1[:nn, nn:], v0[:nn], lo, 2.0 * PUSH_IN * gap_tol / h)
    v0 = v0[nn:]
    if stick:
        stuck = _stick_solve(Kp, Ki, K1t, e, dx, v0, lo, up, lam_n, fric, mu, h, solver, gap_tol)
        if stuck is not None and pushes_in(stuck[2]):
            stuck = None
        if stuck is not None:
            new_n, held, imp = stuck
            loaded = new_n[fric] > 1e-7 * max(float(np.abs(new_n).max(initial=0.0)), 1e-300)
            li = np.nonzero(loaded)[0]
            held_rows = np.concatenate([np.asarray(fric)[li], nn + li, nn + mf + li])
            return new_n, held, np.concatenate([np.zeros(nn), imp]), held_rows
    if not stagger:
        return lam_n, None, None, None
    Kvt, Kvtn = Kv[nn:, nn:], Kv[nn:, :nn]
    Kpt, Kptn, Kpnt = Kp[nn:, nn:], Kp[nn:, :nn], Kp[:nn, nn:]
    Kitt, Kint = Ki[nn:, nn:], Ki[:nn, nn:]
    last_change = np.inf
    for it in range(iters):
        budget = mu * np.maximum(lam_n[fric], 0.0)                          # [N]
        # the step's friction as one held force against the slip at its end (the paper's rule) ...
        total = _friction(friction_model, Kvt, vt + Kvtn @ lam_n, budget, solver, None)
        # ... delivered as an impulse that stops the start slip of the sticking contacts and a
        # held rest that keeps them in place; sliding contacts keep the held force
        new_i, new_t = _split(total, budget, K1t, v0, h)
        if pushes_in(new_i):
            new_i, new_t = np.zeros(2 * mf), total
        new_i = fr.no_gain(K1t, v0, new_i, 0.5)
        new_t = fr.no_gain(Kpt, dx + Kptn @ lam_n + Kitt @ new_i, new_t, 1.0)
        new_n = solver(Knn, e + Kpnt @ new_t + Kint @ new_i, lo, up)
        change = (h * _norm(new_t - lam_t) + _norm(new_i - imp_t)
                  + h * _norm(new_n - lam_n))
        scale = h * (_norm(new_t) + _norm(new_n)) + _norm(new_i) + 1e-300
        lam_t, imp_t, lam_n = new_t, new_i, new_n
        # converged, or cycling between stick/slide sets (no progress): the last normal solve is
        # exact for the friction it was given
        if change <= STAGGER_TOL * scale or (it > 1 and change >= last_change):
            break
        last_change = change
    return lam_n, lam_t, np.concatenate([np.zeros(nn), imp_t]), None


def force_stage(bodies, transitions, state, h: float, ext, contacts, joint_rows, friction_model: str,
                solver, inertial: bool = False, iters: int = 12, gap_tol: float = np.inf, slop: float = 0.0,
                settle: float = 0.0, record: dict | None = None):
    """Held contact and joint forces over the next h [s], and friction impulses at its start (see
    the module docstring).

    ext = (F, tau, g) the other held forces.  Returns ((F, tau, g) of the held constraint forces,
    normal forces (m,), the start state: `state` with the friction impulses applied (`state` itself
    when there are none), and the end state (the start state advanced by h with ext and the held
    forces) when it was made on the way, else None.  gap_tol [m]: when the end
    gaps of the contacts miss their linear prediction by more (the rotation over the step is not
    linear in the torque: fast spins), the normal forces are re-solved with the miss added (two
    Newton corrections at most).  slop [m]: penetrations at the start shallower than this are held
    where they are rather than pushed out (no energy gain at rest).  record: a dict that receives
    "joint" (n_joint_rows,), the held multipliers [N] of the joint rows."""
    from ..rigid.motion import advance, nudge
    from .rows import apply_impulse

    nj = 0 if joint_rows is None else len(joint_rows)
    n_modes = state.modal.shape[1]
    if len(contacts) == 0 and nj == 0:
        B = bodies.n_bodies
        return (np.zeros((B, 3)), np.zeros((B, 3)), np.zeros(n_modes)), np.zeros(0), state, None
    prob = problem(contacts, joint_rows)
    nn = prob.n_normal
    rows = prob.rows
    free = advance(bodies, transitions, state, h, *ext, inertial=inertial)
    lin, K1 = _linear(bodies, state, prob)                                   # start velocity per start impulse
    tr = transitions(h)
    mf = len(prob.fric)
    if mf:
        # end position and velocity per held force, end position per start impulse
        # (the end velocity per held force, Kv, only if some part needs the staggered iterations)
        Kp, Ki = part_responses(bodies, lin, [(0.5 * h * h, 0.5 * h * h, tr.hold[0]), (h, h, tr.col_v[0])],
                                prob.part_rows(), prob.part_index())
        Kv = None
    else:
        Kp = part_responses(bodies, lin, [(0.5 * h * h, 0.5 * h * h, tr.hold[0])], prob.part_rows(),
                            prob.part_index())[0]
    m = prob.n_contacts
    at0, at1 = row_values(bodies, state, rows), row_values(bodies, free, rows)   # all rows at once
    # a penetration left by the last step that is shallower than `slop` is held, not pushed out
    # (pushing it out lifts the body: energy from nothing at rest); deeper ones go back to -slop.
    # A held depth is taken `settle` deeper than measured: the measured gaps carry the round-off of
    # the positions, and a target that followed them exactly would let a resting body random-walk
    # on it, up as often as down (a rise of the energy by round-off, accumulated over many steps)
    target = np.zeros(nn)
    if m and slop > 0:
        target[:m] = np.clip(at0[:m], -slop, 0.0)
        if settle > 0:
            # (at least four times what the Newton corrections below leave of a held point's miss)
            settle = max(settle, 4e-11 * float(np.max(np.abs(at1 - at0), initial=0.0)))
            target[:m] = np.minimum(target[:m], at0[:m] - settle)
    e = at1[:nn] - target
    lam = np.zeros(len(rows))                      # [normal forces, held friction]
    imp = np.zeros(len(rows))                      # friction impulses at the start (tangent rows)
    if mf:
        slip0 = _velocities(bodies, state, prob)                             # at the start
        slip1 = None                            # ... and at the end (when some part slides)
        moved = at1 - at0                                                    # over the step
    gt = gap_tol if np.isfinite(gap_tol) else 1e-9
    stuck, stuck_nc = [], []                       # rows held in place by each stuck part
    # the parts (bodies linked by contacts and joints) are independent problems: those without
    # friction and those whose contacts all stick are solved one by one (the sticking solve
    # decides per part), the rest by the staggered iterations in groups (one set of solver calls
    # for many small parts)
    # frictionless normal forces of every part first, in groups (the answer for parts without
    # friction, the start of the others)
    for ids in _groups(prob, range(len(prob.parts)), normal_only=True):
        _, nc, _, _ = prob.group(ids)
        lam[nc] = solver(Kp.sub(nc), e[nc], rows.lower[nc], rows.upper[nc])
    sliding = []
    for stage, ids_list in (("stick", [[i] for i, (_, fc) in enumerate(prob.parts) if len(fc)]),
                            ("stagger", None)):
        if stage == "stagger":
            ids_list = _groups(prob, sliding, normal_only=True)
            if ids_list:
                Kv = part_responses(bodies, lin, [(h, h, tr.hold[1])], prob.part_rows(), prob.part_index())[0]
                slip1 = row_velocities(bodies, free, rows)
        for ids in ids_list:
            sel, nc, fl, mu = prob.group(ids)
            k = len(nc)
            Kp_s, Kv_s, Ki_s, K1_s = PartMatrix.subs([Kp, Kv, Ki, K1], sel)
            ln, lt, it, held_rows = _held(Kp_s, Kv_s, Ki_s, K1_s, e[nc], slip0[sel],
                                          None if slip1 is None else slip1[sel][k:],
                                          moved[sel][k:], rows.lower[nc], rows.upper[nc], fl, mu, h,
                                          friction_model, solver, gt, iters,
                                          lam_n=lam[nc],
                                          stick=stage == "stick", stagger=stage == "stagger")
            if lt is None:                     # it does not stick: staggered, with the others
                lam[nc] = ln
                sliding.extend(ids)
                continue
            lam[sel] = np.concatenate([ln, lt])
            imp[sel] = it
            if held_rows is not None:
                stuck.append(sel[held_rows])
                stuck_nc.append(nc)
    start = state
    if mf and np.any(imp):
        start = apply_impulse(bodies, state, lin, imp)
    end = None                         # the end state of the final forces, when it is known
    if m and np.isfinite(gap_tol):
        # Newton corrections for what the linear response misses (the rotation over the step is
        # not linear in the torque, and it turns the displacement the forces make): the rows a
        # stuck part holds are held to round-off (their points must not move: a miss of 1e-13 m
        # under 10 N is work, and a resting body would gain energy), other contacts to gap_tol
        loose_ok = np.ones(nn, bool)
        for nc in stuck_nc:
            loose_ok[nc] = False
        loose_ok = loose_ok[:m]
        tight = 1e-11 * float(np.max(np.abs(at1 - at0), initial=0.0))
        off = np.zeros(len(rows))                     # the misses found so far
        for it_ in range(3):
            gen = generalized(bodies, lin, lam, n_modes)
            end = advance(bodies, transitions, start, h, ext[0] + gen[0], ext[1] + gen[1], ext[2] + gen[2],
                          inertial=inertial)
            if it_ == 2:
                break
            model = at1 + off + Kp @ lam + (Ki @ imp if mf else 0.0)
            miss = row_values(bodies, end, rows) - model
            off += miss
            again = False
            loose = loose_ok & (np.abs(miss[:m]) > gap_tol)
            dlam = np.zeros(len(rows))
            for r_ in stuck:
                if len(r_) and np.max(np.abs(miss[r_])) > tight:
                    dlam[r_] = lstsq_min_norm(Kp.sub(r_), -miss[r_], 1e-10)
            if np.any(dlam):
                lam += dlam
                if not np.any(loose):
                    # the correction is tiny (it takes out a miss of a few nm): its effect on the
                    # end state is linear to far below the miss it corrects
                    end = nudge(bodies, transitions, end, h, *generalized(bodies, lin, dlam, n_modes))
                    break
                again = True
            if np.any(loose):
                coupled = ((Kp @ np.concatenate([np.zeros(nn), lam[nn:]]))[:nn] + (Ki @ imp)[:nn]) if mf \
                    else np.zeros(nn)
                en = e + off[:nn]
                for i in range(len(prob.parts)):
                    nc = prob.parts[i][0]
                    if np.any(loose[nc[nc < m]]):
                        lam[nc] = solver(Kp.sub(nc), (en + coupled)[nc], rows.lower[nc], rows.upper[nc])
                again = True
            if not again:
                break
    if nj:
        # Newton corrections of the joint forces for what the linear response misses (the rotation
        # over the step is not linear in the torque): the joint gap at the end goes to round-off
        jr = np.arange(prob.n_contacts, nn)
        Kjj = Kp.sub(jr)
        rj = rows.take(jr)
        # (quadratic convergence: a few iterations take a fast-moving target to round-off; the
        # bound is 64 ulps of the largest coordinate of the rows' world points)
        tol = 64.0 * float(np.spacing(max(float(np.max(np.abs(state.position), initial=0.0)),
                                          float(np.max(np.abs(rj.world_b), initial=0.0)), 1e-3)))
        # (rows at a force bound, a constraint that cannot be met within its max_force against a
        # contact, are left there: the correction is for the rows that can be met)
        lo_j, up_j = rows.lower[jr], rows.upper[jr]
        for _ in range(6):
            gen = generalized(bodies, lin, lam, n_modes)
            end = advance(bodies, transitions, start, h, ext[0] + gen[0], ext[1] + gen[1], ext[2] + gen[2],
                          inertial=inertial)
            res = row_values(bodies, end, rj)
            inside = (lam[jr] > lo_j) & (lam[jr] < up_j)
            if np.max(np.abs(res[inside]), initial=0.0) < max(tol, 1e-13):
                break
            ii = np.nonzero(inside)[0]
            lam[jr[ii]] = np.clip(lam[jr[ii]] - np.linalg.lstsq(Kjj[np.ix_(ii, ii)], res[ii], rcond=None)[0],
                                  lo_j[ii], up_j[ii])
        end = None
    if record is not None:
        record["joint"] = lam[prob.n_contacts:nn].copy()
    return generalized(bodies, lin, lam, n_modes), lam[:prob.n_contacts], start, end


def settle_equalities(bodies, start, end, rows, held: np.ndarray, h: float, velocity=None):
    """The end state of a sub-step with its equality rows' (joints, position constraints)
    velocities settled the RATTLE way, and the impulse (n_rows,) [N s] that did it.

    The force stage holds the rows' multipliers `held` (n_rows,) [N] over the sub-step so that
    the points end where they must; the same held force also kicks the velocities for the whole
    sub-step, which is a first-order energy error (a pendulum on a joint gains energy at a rate
    proportional to the step).  As RATTLE does, the second half of that kick is taken back (at
    the start state's lever arms, where it was given) and replaced by the impulse at the end
    state that gives the rows their target relative velocity `velocity` (n_rows,), default zero.
    Positions are untouched, so the points stay where the force stage put them."""
    from .rows import apply_impulse

    if rows is None or len(rows) == 0:
        return end, np.zeros(0)
    # rows held at a force bound (a constraint that could not be met within its max_force) are a
    # capped pull towards their target, not a constraint: they keep their kick and get no
    # velocity target (which would brake the pull)
    inside = (held > rows.lower) & (held < rows.upper)
    if not np.all(inside):
        out = np.zeros(len(rows))
        sel = np.nonzero(inside)[0]
        if len(sel):
            end, out[sel] = settle_equalities(bodies, start, end, rows.take(sel), held[sel], h,
                                              None if velocity is None else velocity[sel])
        return end, out
    lin0 = linearize(bodies, start, rows)
    back = -0.5 * h * held
    mid = apply_impulse(bodies, end, lin0, back)
    lin1 = linearize(bodies, mid, rows)
    v = row_velocities(bodies, mid, rows)
    if velocity is not None:
        v = v - velocity
    from .rows import responses

    K = responses(bodies, lin1, [(1.0, 1.0, 1.0)])[0]
    mu = lstsq_min_norm(K, -v, 1e-12)
    if np.any(np.isfinite(rows.upper)):
        # the sub-step's whole impulse on a row, h held + back + mu, stays within h times its
        # bounds (a row held at its bound, a target it cannot reach, is then slowed towards its
        # target's velocity as far as the bound allows: it is not kicked on at full force, which
        # would pump energy into the body step after step)
        mu = np.clip(mu, h * rows.lower - (h * held + back), h * rows.upper - (h * held + back))
    return apply_impulse(bodies, mid, lin1, mu), back + mu
