"""step(): the one place the runtime stages of a scene (free and anchored bodies) are chained.

    forces (gravity, user loads) -> collision (deformed surfaces, refit trees, contacts,
    clusters) -> contact: position projection of penetrations -> velocity stage: contact and
    joint impulses, position constraints given their targets' velocity -> force stage: held
    contact, joint and position-constraint forces, exact at the end of the sub-step ->
    oscillators + rigid motion -> joint and constraint velocities settled (RATTLE) ->
    collision: swept test of fast pairs, back up to first contact

A step of dt may be cut into sub-steps: when a point that was clear at the start of a sub-step
ends it inside a ground or another body by more than the penetration tolerance, the sub-step is
backed up to the time it first touched (the modal state and the rigid motion are closed form at
any time inside the step), and the rest of dt starts from there with that contact active.  A body
pair that could travel more than a third of the thinner one's thickness relative to each other
over the sub-step (a bound, modaldef.collision.sweep) and whose swept boxes meet is also tested at
evenly spaced instants inside it, so that thin bodies cannot pass through each other between its
ends unseen; the first instant that finds a crossing backs the sub-step up the same way.
An anchored body takes part through its modes only (zero inverse mass and inertia, rigid.state).
A world where nothing can touch (one body, or bodies that do not collide, and no grounds) skips
the collision stages (its geometry is left to whoever asks: None); with no joints and no position
constraints either, the step is forces -> oscillators + rigid motion; if its bodies are all
anchored, its manipulation constraints (position, velocity, acceleration) are met by each body's
ModalStage (runtime/modal.py: the exact discrete form of paper 3.4.1, as in Simulation, which is
such a world of one body) unless a force bound binds (modal_step).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..collision.contacts import Contacts
from ..collision.detect import CollisionModel, cluster_contacts, detect, geometry, pair_contacts
from ..collision.sweep import swept_pairs, travel_bounds
from ..contact.constraint import force_stage, project_penetrations, settle_equalities, velocity_stage
from ..contact.lcp import get_solver
from ..contact.penalty import penalty_stage
from ..contact.rows import Rows, contact_rows, row_values
from ..rigid import quaternion as quat
from ..rigid.motion import Transitions, advance
from ..rigid.state import BodySet, State
from .modal import DENSE_MAX_MODES
from .oscillators import advance as advance_modes
from .targets import impulse_room


@dataclass(frozen=True)
class World:
    """Everything fixed about a running scene (read-only): bodies, collision data, joints, options."""

    bodies: BodySet
    collision: CollisionModel
    joint_rows: Rows | None
    dt: float
    gravity: np.ndarray
    contact: str = "constraint"            # or "penalty"
    friction_model: str = "clamped"        # or "coulomb"
    margin: float = 1e-3                   # contacts are active within this gap [m]
    penetration_tolerance: float = 1e-4    # a deeper new penetration triggers a back-up [m]
    cluster_radius: float = 0.0            # [m], 0: no clustering
    penalty_stiffness: float = 1e5         # [N/m per point]
    penalty_damping: float = 100.0         # [N s/m per point]
    approach_tolerance: float = 1e-6       # [m/s] normal speed that counts as approaching
    inertial_loads: bool = False
    solver: str = "daqp"
    max_substeps: int = 16
    swept: bool = True                     # test fast body pairs at samples inside each sub-step
    max_sweep_samples: int = 64            # samples a sub-step at most (faster pairs may tunnel)
    transitions: Transitions = field(default=None, compare=False)


@dataclass
class StepInfo:
    """What one step did: contacts (after clustering) at its end, sub-steps, back-ups, normal forces."""

    n_contacts: int = 0
    n_substeps: int = 0
    n_backups: int = 0
    max_penetration: float = 0.0
    contacts: Contacts | None = None
    normal_forces: np.ndarray | None = None
    constraint_impulses: np.ndarray | None = None   # (n_rows,) of the position constraints [N s]
    modal: bool = False               # the step was modal_step's (the constraints' stages met them)


def external_forces(world: World, state: State, extra=None):
    """Held (F (n_bodies, 3), tau (n_bodies, 3), g (n_modes,)): gravity (for a free body the rigid
    part only: its elastic modes are mass-orthogonal to translation, so uniform gravity does not
    deform it; for an anchored body the modal part only, pulled back through the warp at the
    current shape when the body warps) plus `extra` user loads."""
    bodies = world.bodies
    B = bodies.n_bodies
    F = bodies.mass[:, None] * world.gravity[None, :]
    tau = np.zeros((B, 3))
    g = np.zeros(state.modal.shape[1])
    if bodies.any_anchored:
        # an anchored body's frame takes no force; gravity deforms it instead (its modal load)
        F[bodies.anchored] = 0.0
        g = g + _anchored_gravity(world, state)
        for b in (bodies.warped if np.any(world.gravity) else ()):   # warped: pulled back at the current shape
            body = bodies.bodies[b]
            if body.anchored and body.n_modes:
                R = quat.to_matrix(state.orientation[b])
                g[bodies.modes_of(b)] = body.warped_gravity(state.modal[0, bodies.modes_of(b)], R.T @ world.gravity)
    if extra is not None:
        F, tau, g = F + extra[0], tau + extra[1], g + extra[2]
    return F, tau, g


def _modal_load(world: World, state: State, loads) -> np.ndarray:
    """(n_modes_total,) the modal load of a world of anchored bodies (their frames take none):
    gravity's (kept per gravity for linear bodies; a warped body's pulled back at its current
    shape) plus the user's."""
    if world.bodies.warped:
        return external_forces(world, state, loads)[2]
    g = _anchored_gravity(world, state)
    return g.copy() if loads is None else g + loads[2]


def _anchored_gravity(world: World, state: State) -> np.ndarray:
    """(n_modes_total,) gravity's modal load on the linear anchored bodies (zero elsewhere): constant,
    as their frames never turn, so it is kept per body set and gravity (a read-only array)."""
    bodies = world.bodies
    cache = world.transitions.__dict__.setdefault("_gravity", {})
    key = world.gravity.tobytes()
    got = cache.get(key)
    steady = got[1] if got is not None and got[0] is bodies else None     # the same body set, not its id
    if steady is None:
        steady = np.zeros(state.modal.shape[1])
        for b in np.nonzero(bodies.anchored)[0]:
            body = bodies.bodies[b]
            if body.n_modes and not body.warp:
                R = quat.to_matrix(state.orientation[b])
                steady[bodies.modes_of(b)] = body.gravity_basis @ (R.T @ world.gravity)
        steady.setflags(write=False)
        if len(cache) > 4:
            cache.clear()
        cache[key] = (bodies, steady)
    return steady


def can_touch(world: World) -> bool:
    """Whether contact can happen at all: a ground, or body pairs that collide."""
    return bool(world.collision.grounds) or (bool(world.collision.body_pairs) and world.bodies.n_bodies > 1)


def _add(a, b):
    return a[0] + b[0], a[1] + b[1], a[2] + b[2]


def _equalities(world: World, targets, t: float) -> Rows | None:
    """The joint rows and the position constraints' rows aimed at their targets at time t: the
    equality rows of the force stage (held forces that close them at the end of the sub-step)."""
    if targets is None:
        return world.joint_rows
    own = targets.rows_at(t)
    got = targets.cache.get(id(own))
    if got is None or got[0] is not own:
        got = targets.cache[id(own)] = (own, Rows.concatenate([world.joint_rows, own]))
    return got[1]


def step(world: World, state: State, geom=None, raw: Contacts | None = None, loads=None, targets=None,
         stages=None, n: int = 1):
    """Advance `state` by world.dt.  geom/raw: the geometry and raw contacts of `state` if known
    (the previous step's end); loads: (F, tau, g) user loads held over the step; targets: the
    position constraints (an object with n_rows and rows_at(t) -> Rows from a body point to a
    world target, the target where the point must be at time t: see Scene and runtime.targets),
    met at the end of every sub-step like joints, their impulse within dt max_force per row and
    recorded in StepInfo.constraint_impulses; stages: for a world of anchored bodies that
    nothing can touch, the bodies' constraints as ModalStages (see modal_step), which then meet
    them (StepInfo.modal) unless a force bound binds (then targets are met as above).  n > 1: n
    steps at once, for a world of anchored bodies that nothing can touch, with no constraints and
    loads whose modal force does not change over them (modal_run).  Returns (new state, its
    geometry, its raw contacts, StepInfo)."""
    bodies, cm, tr = world.bodies, world.collision, world.transitions
    touch = can_touch(world)
    if not touch and world.joint_rows is None:
        anchored = bodies.all_anchored
        if stages and anchored:
            got = modal_step(world, state, loads, stages)
            if got is not None:
                return got
        if anchored and targets is None and not stages:
            return modal_run(world, state, loads, n)
        if n != 1:
            raise ValueError("step(n > 1) is for anchored bodies with nothing to touch or meet")
        if targets is None:
            # nothing can touch anything: the forces and the closed-form motion are the whole step
            # (the collision geometry is left to whoever asks for it: None)
            new = advance(bodies, tr, state, world.dt, *external_forces(world, state, loads),
                          inertial=world.inertial_loads)
            new.time = state.time + world.dt
            return new, None, None, StepInfo(n_substeps=1)
    solver = get_solver(world.solver)
    info = StepInfo()
    nj = 0 if world.joint_rows is None else len(world.joint_rows)
    if targets is not None:
        info.constraint_impulses = np.zeros(targets.n_rows)
    record = {}
    eq_vel = None if targets is None else np.concatenate([np.zeros(nj), targets.velocity])
    h_left = world.dt
    t_end = state.time + world.dt
    halvings = 4
    sweeping = (world.swept and world.contact != "penalty" and cm.sweep is not None and cm.body_pairs
                and bodies.n_bodies > 1)
    for sub in range(world.max_substeps):
        info.n_substeps += 1
        if not touch:                                                           # nothing to collide
            geom, raw = None, Contacts.empty()
        if geom is None and touch:
            geom = geometry(bodies, cm, state)                                  # collision: refit
        if raw is None:
            raw = detect(bodies, cm, geom, world.margin)                        # collision: contacts
        ext = external_forces(world, state, loads)                              # forces
        last = sub == world.max_substeps - 1
        if world.contact == "penalty":
            pen = raw.take(raw.gap < 0)
            state, pf, fn = penalty_stage(bodies, tr, state, pen, h_left, world.penalty_stiffness,
                                          world.penalty_damping, ext)          # contact: penalty
            ext = _add(ext, pf)
            jf, _, _, _ = force_stage(bodies, tr, state, h_left, ext, Contacts.empty(),
                                      _equalities(world, targets, t_end), world.friction_model, solver,
                                      world.inertial_loads, record=record)   # joints, constraints
            new = advance(bodies, tr, state, h_left, *_add(ext, jf), inertial=world.inertial_loads)
            info.normal_forces = fn
            if len(record.get("joint", ())):
                eq = _equalities(world, targets, t_end)
                held = record.pop("joint")
                new, kick = settle_equalities(bodies, state, new, eq, held, h_left, eq_vel)
                if targets is not None:
                    info.constraint_impulses += (h_left * held + kick)[nj:]
                    targets.used += (h_left * held + kick)[nj:]
            state, geom, raw = new, None, None
            break
        contacts = cluster_contacts(raw, geom, world.cluster_radius)           # collision: clusters
        state, _ = project_penetrations(bodies, state, contacts, world.joint_rows, solver,
                                        0.01 * world.penetration_tolerance)    # contact: positions
        if targets is None:
            state, _ = velocity_stage(bodies, state, contacts, world.joint_rows, world.friction_model,
                                      solver, world.approach_tolerance)        # contact: impulses
        else:
            # constraint points move with their targets' velocity over the step (joints: zero),
            # their impulses within h_left max_force; the force stage gets what is left of it
            targets.bounds = None
            lo, up = impulse_room(targets)
            state, _ = velocity_stage(bodies, state, contacts, _equalities(world, targets, t_end),
                                      world.friction_model, solver, world.approach_tolerance,
                                      eq_vel, record, (np.concatenate([np.full(nj, -np.inf), lo]),
                                                       np.concatenate([np.full(nj, np.inf), up])))
            kick = record.pop("joint")[nj:]
            info.constraint_impulses += kick
            targets.used += kick
            lo, up = impulse_room(targets)
            targets.bounds = (np.minimum(lo / h_left, 0.0), np.maximum(up / h_left, 0.0))
        h = h_left
        for grow in range(6):
            swept, rows, touching = None, None, None
            cf, fn, start, new = force_stage(bodies, tr, state, h, ext, contacts,
                                             _equalities(world, targets, state.time + h),
                                             world.friction_model, solver, world.inertial_loads,
                                             gap_tol=0.01 * world.penetration_tolerance,
                                             slop=np.inf, settle=_settle(state),
                                             record=record)    # contact: forces; joints, constraints
            total = _add(ext, cf)
            if new is None:
                new = advance(bodies, tr, start, h, *total, inertial=world.inertial_loads)  # oscillators + rigid
            if touch:
                geom1 = geometry(bodies, cm, new)                               # collision at the end
                raw1 = detect(bodies, cm, geom1, world.margin)
            else:
                geom1, raw1 = None, Contacts.empty()
            deep = raw1.take(raw1.gap < -world.penetration_tolerance)
            if sweeping:
                swept = _swept_crossing(world, state, start, h, total, geom, geom1)   # collision: sweep
                if swept is not None:
                    break
            if len(deep) == 0 or last:
                break
            rows = contact_rows(deep)
            gap0 = row_values(bodies, state, rows)
            touching = gap0 <= world.margin
            if np.all(~touching) or grow == 5:
                break
            # points that were already at the surface but not represented: add them and re-solve
            extra = _not_in(deep.take(touching), contacts)
            if len(extra):
                contacts = Contacts.concatenate([contacts, extra])
            elif halvings and h > world.dt / 64:
                # represented, yet their end gaps missed the linear prediction (a fast spin over a
                # long step): solve a shorter sub-step (a few times per step at most)
                h *= 0.5
                halvings -= 1
            else:
                break
        info.normal_forces = fn
        held = record.pop("joint", None)          # the equality rows' held forces, if any
        if held is not None and not len(held):
            held = None
        eq = _equalities(world, targets, state.time + h) if held is not None else None
        # points that were clear at the start and crossed into another body: inside at the end, or
        # at a sample of the swept test (fraction `upto` of the sub-step)
        crossings = [] if swept is None else [swept]
        if len(deep):
            if touching is None:
                rows = contact_rows(deep)
                touching = row_values(bodies, state, rows) <= world.margin
            if np.any(~touching):
                crossings.append((1.0, rows.take(np.nonzero(~touching)[0])))
        if not crossings:
            if held is not None:
                new, kick = settle_equalities(bodies, start, new, eq, held, h, eq_vel)
                if targets is not None:
                    info.constraint_impulses += (h * held + kick)[nj:]
                    targets.used += (h * held + kick)[nj:]
            state, geom, raw = new, geom1, raw1
            h_left -= h
            if h_left <= 1e-12 * world.dt:
                break
            continue
        # collision: back up to the time the crossing points first touch
        s = min(upto * _first_contact(bodies, tr, start, upto * h, total, rows_c, world)
                for upto, rows_c in crossings)
        info.n_backups += 1
        state = advance(bodies, tr, start, s * h, *total, inertial=world.inertial_loads)
        if held is not None:
            state, kick = settle_equalities(bodies, start, state, eq, held, s * h, eq_vel)
            if targets is not None:
                info.constraint_impulses += (s * h * held + kick)[nj:]
                targets.used += (s * h * held + kick)[nj:]
        h_left -= s * h
        geom, raw = None, None
        if h_left <= 1e-12 * world.dt or last:
            break           # out of sub-steps: the rest of dt is dropped, nothing crosses
    state.time = t_end
    if not touch:
        return state, None, None, info
    if geom is None:
        geom = geometry(bodies, cm, state)
    if raw is None:
        raw = detect(bodies, cm, geom, world.margin)
    info.contacts = cluster_contacts(raw, geom, world.cluster_radius) if len(raw) else raw
    info.n_contacts = int(np.sum(info.contacts.gap < world.penetration_tolerance)) if len(raw) else 0
    info.max_penetration = float(max(0.0, -raw.gap.min())) if len(raw) else 0.0
    return state, geom, raw, info


def modal_step(world: World, state: State, loads, stages):
    """The step of a world of anchored bodies that nothing can touch (no grounds, no colliding
    pairs, no joints), with manipulation constraints: the held loads, then per body with
    constraints the forces its ModalStage finds (runtime/modal.py: every constraint met at the
    end of the step in the exact discrete form of paper 3.4.1, least squares and minimum norm
    where infeasible, in the warped shape for a warped body: Simulation's solve), then the modes'
    exact transition.  stages: [(b, ModalStage, k, R)] per body with constraints: its stage
    (targets already set for this step), its active modes k and its frame's rotation R (3, 3).
    Returns (state, None, None, StepInfo(modal=True)), or None when a constraint's force would
    exceed its max_force (per point and world axis): the general step's bounded stages take over."""
    h = world.dt
    g = _modal_load(world, state, loads)
    modal = state.modal
    for b, stage, k, R in stages:
        s0 = int(world.bodies.mode_offsets[b])
        sl = slice(s0, s0 + k)
        gk = stage.forces(modal[:, sl], g[sl].copy())
        for c in stage.constraints:
            if np.isfinite(c.max_force) and np.any(np.abs(stage.force(c) @ R.T) > c.max_force):
                return None
        g[sl] = gk
    tr = world.transitions(h)
    new_modal = tr.col_z * modal[0] + tr.col_v * modal[1] + tr.hold * g
    # the anchored frames never move: the new state shares them (nothing writes them in place)
    new = State(state.time + h, state.position, state.orientation, state.velocity, state.angular_momentum,
                new_modal)
    return new, None, None, StepInfo(n_substeps=1, modal=True)


def modal_run(world: World, state: State, loads, n: int):
    """n steps of a world of anchored bodies that nothing can touch or join, with no constraints:
    the modes only (the frames stay), x <- A x + hold * g with the loads' modal force g taken at
    the start and held (the caller's promise that it does not change over the n steps: no warped
    body under loads), as one dense matrix-vector product a step up to DENSE_MAX_MODES modes
    (the per-mode form beyond; the same map).  Returns (state, None, None, StepInfo(modal=True))."""
    h = world.dt
    tr = world.transitions(h)
    g = _modal_load(world, state, loads)
    x = state.modal.copy()
    N = x.shape[1]
    if N and N <= DENSE_MAX_MODES:
        cache = world.transitions.__dict__.setdefault("_blocks", {})
        block = cache.get(h)
        if block is None or block[0] is not tr:
            block = cache[h] = (tr, tr.block(N))
        xf, work, drive = x.reshape(-1), np.empty(x.size), (tr.hold * g).reshape(-1)
        for _ in range(n):
            np.dot(block[1], xf, out=work)
            np.add(work, drive, out=xf)
    elif N:
        advance_modes(tr, x, n, tr.hold * g)
    # the anchored frames never move: the new state shares them (nothing writes them in place)
    new = State(state.time + n * h, state.position, state.orientation, state.velocity, state.angular_momentum, x)
    return new, None, None, StepInfo(n_substeps=1, modal=True)


def _settle(state: State) -> float:
    """How much deeper than measured a held contact is held [m]: 64 ulps of the positions, above
    their round-off (a resting body must not random-walk upwards on it)."""
    return 64.0 * float(np.spacing(max(float(np.max(np.abs(state.position), initial=0.0)), 1e-3)))


def _contact_keys(c: Contacts) -> np.ndarray:
    """(m, 9) int64 identities of contacts (bodies, points, ground)."""
    return np.concatenate([c.body_a[:, None], c.pts_a, c.body_b[:, None], c.pts_b, c.ground[:, None]], axis=1)


def _not_in(new: Contacts, old: Contacts) -> Contacts:
    """The contacts of `new` that `old` does not already hold (the same points of the same bodies)."""
    if not len(old) or not len(new):
        return new
    a, b = _contact_keys(new), _contact_keys(old)
    same = np.all(a[:, None, :] == b[None, :, :], axis=2).any(axis=1)
    return new.take(~same)


def _swept_crossing(world: World, state: State, start: State, h: float, total, geom0, geom1):
    """The swept test of a sub-step of h from `start` (`state` with its start impulses) under the
    held loads `total`, whose ends have the geometries geom0 (before the position projection, which
    moves bodies by held depths only: within the margin) and geom1: for the body pairs that could
    travel more than their spacing relative to each other and whose swept boxes meet, the first
    sample s in (0, 1) of the sub-step (at most world.max_sweep_samples, evenly spaced) at which a
    point that was clear at the start is inside the other body.  Returns (s, its rows) or None;
    None at once, after a few operations, for pairs far apart or slow against their size."""
    bodies, cm, sb = world.bodies, world.collision, world.collision.sweep
    if travel_bounds(sb, start, h, *total)[0] <= sb.min_spacing:
        return None
    bound, _, turn = travel_bounds(sb, start, h, *total, tight=True)
    if bound <= sb.min_spacing:
        return None
    pairs, n = swept_pairs(sb, h, start, total[0], turn, geom0.root_lo, geom0.root_hi, geom1.root_lo,
                           geom1.root_hi, world.margin)
    if n <= 1:
        return None
    n = min(n, world.max_sweep_samples)
    only = np.zeros(bodies.n_bodies, bool)
    only[pairs.ravel()] = True
    for k in range(1, n):
        st = advance(bodies, world.transitions, start, (k / n) * h, *total, inertial=world.inertial_loads)
        g = geometry(bodies, cm, st, only)
        found = []
        for a, b in pairs:
            if (np.any(g.root_lo[a] - world.margin > g.root_hi[b])
                    or np.any(g.root_lo[b] - world.margin > g.root_hi[a])):
                continue
            c = pair_contacts(bodies, cm, g, int(a), int(b), world.margin)
            deep = c.take(c.gap < -world.penetration_tolerance) if len(c) else c
            if len(deep):
                rows = contact_rows(deep)
                clear = row_values(bodies, state, rows) > world.margin
                if np.any(clear):
                    found.append(rows.take(np.nonzero(clear)[0]))
        if found:
            return k / n, Rows.concatenate(found)
    return None


def _first_contact(bodies, tr, state, h, total, rows, world, iters: int = 40) -> float:
    """Fraction s in (0, 1] of the sub-step at which the first of `rows` reaches gap 0
    (regula falsi, Illinois variant, on the closed-form state), a little before rather than after."""
    def gmin(s):
        st = advance(bodies, tr, state, s * h, *total, inertial=world.inertial_loads)
        return float(np.min(row_values(bodies, st, rows)))

    a, fa = 0.0, float(np.min(row_values(bodies, state, rows)))
    b, fb = 1.0, gmin(1.0)
    if fa <= 0:
        return 1e-6
    side = 0
    tol_lo = -0.25 * world.penetration_tolerance
    for _ in range(iters):
        s = (a * fb - b * fa) / (fb - fa)
        s = min(max(s, a + 1e-9), b - 1e-9) if b - a > 2e-9 else 0.5 * (a + b)
        fs = gmin(s)
        if tol_lo <= fs <= 0.25 * world.margin:
            return max(s, 1e-6)
        if fs > 0:
            a, fa = s, fs
            if side == 1:
                fb *= 0.5
            side = 1
        else:
            b, fb = s, fs
            if side == -1:
                fa *= 0.5
            side = -1
    return max(a, 1e-6)
