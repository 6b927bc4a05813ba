"""Constraint-based contact and joints (paper 3.4.2, DESIGN.md section 8).

Two stages per (sub)step, both complementarity problems solved as convex QPs (contact.lcp):
- velocity stage: non-negative normal impulses so that no contact leaves with a negative normal
  velocity (w = K_imp lam + v_n >= 0, lam >= 0, lam w = 0), joints' relative velocity set to zero;
  no restitution coefficient: rebound comes from the elastic modes the impulse excites;
- force stage: non-negative normal forces held over the step so that no contact accelerates inward.
  It is posed exactly over the step, as DESIGN.md section 5 asks of constraints: with the
  unconstrained end-of-step gaps e (closed form, `motion.advance`) and the end-of-step response
  K_pos of held forces (rigid h^2/2, modal hold gain G), gap_end = K_pos f + e >= 0, f >= 0,
  f gap_end = 0: the integral of the contact acceleration over the step, so resting contact stays
  on the surface instead of drifting through it.  Joints: gap_end = 0 (no drift).
Friction (contact.friction) acts on the tangential velocity at the end of the step.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import friction as fr
from .rows import (Rows, contact_rows, generalized, linearize, response, row_values, row_velocities,
                   tangent_basis)


@dataclass
class ContactProblem:
    """Rows of one solve: [normals (m), joints (n_j), t1 (m_f), t2 (m_f)] and their bookkeeping."""

    rows: Rows
    n_contacts: int
    n_joint: int
    fric: np.ndarray       # (m_f,) indices of the contacts with friction
    mu: np.ndarray         # (m_f,)

    @property
    def n_normal(self) -> int:
        return self.n_contacts + self.n_joint


def problem(contacts, joint_rows: Rows | None) -> ContactProblem:
    """Rows for contacts (normals, tangents where mu > 0) and joint rows."""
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
    return ContactProblem(Rows.concatenate(parts), m, nj, fric, contacts.friction[fric] if m else np.zeros(0))


def _solve(prob: ContactProblem, Kn, cn, Kt, ct, Knt, Ktn, friction_model: str, solver, iters: int = 12):
    """Normal (+ joint) multipliers and tangential ones; see contact.friction."""
    rows = prob.rows
    nn = prob.n_normal
    lo, up = rows.lower[:nn], rows.upper[:nn]
    lam_n = solver(Kn, cn, lo, up)
    if not len(prob.fric):
        return lam_n, np.zeros(0)
    lam_t = np.zeros(2 * len(prob.fric))
    for it in range(iters if friction_model == "coulomb" else 2):
        ln = lam_n[prob.fric]
        vt = ct + Ktn @ lam_n
        if friction_model == "coulomb":
            new_t = fr.cone_qp(Kt, vt, ln, prob.mu, solver)
        else:
            new_t = fr.clamped(Kt, vt, ln, prob.mu)
        new_n = solver(Kn, cn + Knt @ new_t, lo, up)
        change = np.linalg.norm(new_t - lam_t) + np.linalg.norm(new_n - lam_n)
        scale = np.linalg.norm(new_t) + np.linalg.norm(new_n) + 1e-300
        lam_t, lam_n = new_t, new_n
        if change <= 1e-7 * scale:
            break
    return lam_n, lam_t


def velocity_stage(bodies, state, contacts, joint_rows, friction_model: str, solver,
                   approach_tol: float):
    """Impulses at contacts that approach faster than approach_tol [m/s] and at joints.

    Returns (new state, normal impulses (m,) or None when nothing approached)."""
    from .rows import apply_impulse

    nj = 0 if joint_rows is None else len(joint_rows)
    if len(contacts) == 0 and nj == 0:
        return state, None
    prob = problem(contacts, joint_rows)
    v = row_velocities(bodies, state, prob.rows)
    m = prob.n_contacts
    if nj == 0 and not np.any(v[:m] < -approach_tol):
        return state, None
    lin = linearize(bodies, state, prob.rows)
    K = response(bodies, lin, 1.0, 1.0, 1.0)
    nn = prob.n_normal
    lam_n, lam_t = _solve(prob, K[:nn, :nn], v[:nn], K[nn:, nn:], v[nn:], K[:nn, nn:], K[nn:, :nn],
                          friction_model, solver)
    lam = np.concatenate([lam_n, lam_t])
    return apply_impulse(bodies, state, lin, lam), lam_n[:m]


def force_stage(bodies, transitions, state, h: float, ext, contacts, joint_rows, friction_model: str,
                solver, inertial: bool = False):
    """Held contact and joint forces over the next h [s] (see the module docstring).

    ext = (F, tau, g) the other held forces.  Returns ((F, tau, g) of the constraint forces, normal
    forces (m,))."""
    from ..rigid.motion import advance

    nj = 0 if joint_rows is None else len(joint_rows)
    n_modes = state.modal.shape[1]
    if len(contacts) == 0 and nj == 0:
        B = bodies.n_bodies
        return (np.zeros((B, 3)), np.zeros((B, 3)), np.zeros(n_modes)), np.zeros(0)
    prob = problem(contacts, joint_rows)
    nn = prob.n_normal
    free = advance(bodies, transitions, state, h, *ext, inertial=inertial)
    rn = prob.rows.take(np.arange(nn))
    rt = prob.rows.take(np.arange(nn, len(prob.rows)))
    e = row_values(bodies, free, rn)
    vt = row_velocities(bodies, free, rt) if len(rt) else np.zeros(0)
    lin = linearize(bodies, state, prob.rows)
    tr = transitions(h)
    Kp = response(bodies, lin, 0.5 * h * h, 0.5 * h * h, tr.hold[0])
    if len(rt):
        Kv = response(bodies, lin, h, h, tr.hold[1])
        Kt, Ktn, Knt = Kv[nn:, nn:], Kv[nn:, :nn], Kp[:nn, nn:]
    else:
        Kt = Ktn = Knt = np.zeros((0, 0))
    lam_n, lam_t = _solve(prob, Kp[:nn, :nn], e, Kt, vt, Knt, Ktn, friction_model, solver)
    lam = np.concatenate([lam_n, lam_t])
    if nj:
        # Newton corrections of the joint forces for what the linear response misses (the rotation
        # over the step is not linear in the torque): the joint gap at the end goes to round-off
        jr = np.arange(prob.n_contacts, nn)
        Kjj = Kp[np.ix_(jr, jr)]
        rj = prob.rows.take(jr)
        for _ in range(2):
            gen = generalized(bodies, lin, lam, n_modes)
            end = advance(bodies, transitions, state, h, ext[0] + gen[0], ext[1] + gen[1], ext[2] + gen[2],
                          inertial=inertial)
            res = row_values(bodies, end, rj)
            if np.max(np.abs(res)) < 1e-13:
                break
            lam[jr] -= np.linalg.lstsq(Kjj, res, rcond=None)[0]
    return generalized(bodies, lin, lam, n_modes), lam[:prob.n_contacts]
