"""The modal stage of an anchored body: its modes over one step, with its manipulation constraints
met in the exact discrete form of paper 3.4.1 (linear, or in the warped shape).

One ModalStage per anchored body.  The world's step (runtime/step.py) runs it for worlds of
anchored bodies that nothing can touch (Simulation is such a world of one body, and so is a scene
of anchored bodies without grounds or contact); a stage keeps what lasts between steps: the
transition of the body's current parameters (dt, Rayleigh damping, stiffness scale, active modes)
with its dense one-step matrix, and the factored system of the current constraint set.

Everything here is in the body's own frame (the model's coordinates: rest position plus
displacement); a body placed in the world (scenes) converts targets in and forces out with its
frame.  Constraint rows come in as modal rows of their points, S W (3k, n_modes), and for warping
their rotation rows S Theta.  Per step the stage is given the body's z, z' and the held modal
force g of the step, and returns g plus the constraint forces that meet every target at the end
of the step (least squares, minimum norm where infeasible; constraints.py).
"""
from __future__ import annotations

from collections import OrderedDict

import numpy as np

from ..errors import OptionError
from .constraints import DEFAULT_RCOND, FEASIBLE_TOL, KINDS, ConstraintFactor, ConstraintReport, factor_constraints, row_weight
from .oscillators import transition
from .warp import warp, warp_jacobians, warp_tangent, warped_targets

_TRANSITION_CACHE = 16    # transitions kept per stage (dt, damping, scale, active modes)
# Up to this many modes a step is one dense (2n x 2n) matrix-vector product (fewer calls than the
# per-mode form, which takes over for larger models where the dense map would cost O(n^2)).
DENSE_MAX_MODES = 96
# A warped position constraint is taken only with each point's linear displacement y within
# WARP_REACH |d| of its target displacement d (rotations up to 2 rad); the warped map also has
# far-off, wildly turned solutions.
WARP_REACH = 1.7
# Warped constraints are met to this fraction of the body's size (its diagonal; per dt and dt^2
# for velocity and acceleration rows): 1e-10 m on a 1 m body.
WARP_TOL = 1e-10


# ---- the modal parameters a user sets (Simulation, Scene.set_modal_parameters) ------------
def check_dt(dt) -> float:
    """dt [s] as a float, or an OptionError saying what is wrong."""
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise OptionError(f"dt must be a number of seconds, got {dt!r}") from None
    if not (np.isfinite(dt) and dt > 0):
        raise OptionError(f"dt must be a finite positive number of seconds, got {dt}")
    return dt


def check_stiffness_scale(value) -> float:
    """A stiffness scale s > 0 as a float, or an OptionError."""
    try:
        s = float(value)
    except (TypeError, ValueError):
        s = np.nan
    if not (np.isfinite(s) and s > 0):
        raise OptionError(f"stiffness_scale must be a finite number > 0, got {value!r}")
    return s


def check_damping(damping) -> tuple[float, float]:
    """A Rayleigh pair (alpha_K, alpha_M) >= 0 as floats, or an OptionError."""
    try:
        ak, am = (float(v) for v in np.asarray(damping, dtype=float).reshape(-1))
    except (TypeError, ValueError):
        raise OptionError(f"damping must be a Rayleigh pair (alpha_K, alpha_M), got {damping!r}") from None
    if not (np.isfinite(ak) and np.isfinite(am) and ak >= 0 and am >= 0):
        raise OptionError(f"damping (alpha_K, alpha_M) must be finite and >= 0, got ({ak}, {am})")
    return ak, am


class ModalStage:
    """The modes of one anchored body over a step (see the module docstring).

    n_modes: the body's modes; size [m]: its size (the warped constraints' tolerance scale).
    Constraints are added with their rows (:meth:`add`); their targets (k, 3) are read in the
    body's frame by ``target_of(c)`` (default ``c._target``), and ``c.kind``, ``c.points``,
    ``c.force_points`` are the handle's own.
    """

    def __init__(self, n_modes: int, size: float):
        self.n_modes = int(n_modes)
        self.size = float(size) or 1.0
        self.rcond = DEFAULT_RCOND
        self.warp = False
        self.constraints: list = []
        self._rows: dict = {}               # id(constraint) -> (psi, phi, rot, phi_rot, rest)
        self._system: dict | None = None
        self.solved = False
        self._tr_cache: OrderedDict = OrderedDict()
        self.tr = None
        self.k = self.n_modes
        # c's target (k, 3) in the body's frame: its own by default (Simulation); a scene gives
        # the step's goal turned into the body's frame
        self.target_of = lambda c: c._target

    # ---- the transition ------------------------------------------------------------------
    def configure(self, lam: np.ndarray, gamma: np.ndarray, dt: float, k: int):
        """Use the transition of the first k modes of eigenvalues lam and damping rates gamma (n,)
        over dt (cached by its inputs); the constraint system is factored again for it when it
        changed.  Returns the transition."""
        lam, gamma = np.asarray(lam, float)[:k], np.asarray(gamma, float)[:k]
        key = (float(dt), int(k), lam.tobytes(), gamma.tobytes())
        cached = self._tr_cache.get(key)
        if cached is None:
            tr = transition(lam, gamma, dt)
            cached = tr
            self._tr_cache[key] = cached
            if len(self._tr_cache) > _TRANSITION_CACHE:
                self._tr_cache.popitem(last=False)
        else:
            self._tr_cache.move_to_end(key)
        if cached is not self.tr:
            self.tr = cached
            self.k = int(k)
            self._system = None
        return self.tr

    # ---- constraints ---------------------------------------------------------------------
    def add(self, c, psi: np.ndarray, phi: np.ndarray, rot: np.ndarray | None, phi_rot: np.ndarray | None,
            rest: np.ndarray | None) -> None:
        """Add constraint c with its modal rows psi (3k, n) and force rows phi (3k_phi, n), their
        rotation rows (warping; None: not warped), and the points' rest positions (3k,) (position
        constraints)."""
        self.constraints.append(c)
        self._rows[id(c)] = (psi, phi, rot, phi_rot, rest)
        self.changed()

    def remove(self, c) -> None:
        self.constraints = [o for o in self.constraints if o is not c]
        self._rows.pop(id(c), None)
        self.changed()

    def changed(self) -> None:
        """The set, the transition or the warp switch changed: factor again at the next step."""
        self._system = None
        self.solved = False

    def retarget(self, c) -> None:
        """c's target moved (target_of(c)): only the right-hand side changes."""
        if self._system is not None:
            s = self._system
            s["target_w"][s["row_slices"][id(c)]] = self._weighted_target(c)

    def _weighted_target(self, c) -> np.ndarray:
        rest = self._rows[id(c)][4]
        t = np.asarray(self.target_of(c), float).reshape(-1)
        t = t if rest is None else t - rest
        return row_weight(c.kind, self.tr.dt) * t

    def _build_system(self) -> dict:
        """Stack and factor the active constraints for the current transition."""
        k = self.k
        psi, phi, kinds, row_slices, force_slices, targets = [], [], [], {}, {}, []
        r0 = f0 = 0
        for c in self.constraints:
            rp, rf = self._rows[id(c)][0][:, :k], self._rows[id(c)][1][:, :k]
            psi.append(rp)
            phi.append(rf)
            kinds.append(np.full(rp.shape[0], KINDS.index(c.kind)))
            row_slices[id(c)] = slice(r0, r0 + rp.shape[0])
            force_slices[id(c)] = slice(f0, f0 + rf.shape[0])
            targets.append(self._weighted_target(c))
            r0 += rp.shape[0]
            f0 += rf.shape[0]
        psi_all, kinds_all = np.vstack(psi), np.concatenate(kinds)
        fac = factor_constraints(psi_all, kinds_all, np.vstack(phi), self.tr, self.rcond)
        system = {"factor": fac, "row_slices": row_slices, "force_slices": force_slices,
                  "target_w": np.concatenate(targets), "zvg": np.empty((3, k)), "rhs": np.empty(r0),
                  "y": np.empty(fac.rank), "forces": np.zeros(f0), "gc": np.empty(k),
                  "g_total": np.empty(k), "resid": np.empty(r0), "rcond": self.rcond}
        if self.warp:
            system["warp"] = self._warp_system(psi_all, kinds_all)
        return system

    def _warp_system(self, psi_all: np.ndarray, kinds_all: np.ndarray) -> dict:
        """What the warped constraint solve needs while the constraint set and the step stay."""
        k = self.k
        coef = np.stack([np.stack(self.tr.coefficients(kind)) for kind in KINDS])   # (3 kinds, 3, k)
        dt = self.tr.dt
        weights = np.array([row_weight(kind, dt) for kind in KINDS])[kinds_all]
        rows = [self._rows[id(c)] for c in self.constraints]
        return {"psi": psi_all, "kinds": kinds_all, "coef": coef, "weights": weights,
                "used": sorted({0, *np.unique(kinds_all).tolist()}),             # positions always
                "rot": np.vstack([r[2][:, :k] for r in rows]),
                "phi_lin": np.vstack([r[1][:, :k] for r in rows]),
                "phi_rot": np.vstack([r[3][:, :k] for r in rows]),
                "same_points": all(c.force_points.key == c.points.key for c in self.constraints),
                # the rows' natural sizes: the body's size, per second, per second squared
                "scale": np.array([self.size, self.size / dt, self.size / dt ** 2])[kinds_all],
                "y": None, "iterations": 0, "residual": np.zeros(len(kinds_all)), "linear": False,
                "wanted": None, "offset": None}

    @staticmethod
    def _warped_values(wsys: dict, q: np.ndarray) -> np.ndarray:
        """(m,) the constrained rows' warped values for modal quantities q (3 kinds, k) (z, z', z''):
        positions R~ u (the displacement from rest), rates the warp's tangent map of z' or z''."""
        kinds, psi, rot = wsys["kinds"], wsys["psi"], wsys["rot"]
        P = len(kinds) // 3
        u, th = (psi @ q[0]).reshape(P, 3), (rot @ q[0]).reshape(P, 3)
        out = warp(u, th).reshape(-1)
        for K in (1, 2):
            rows = kinds == K
            if rows.any():
                out[rows] = warp_tangent(u, th, (psi @ q[K]).reshape(P, 3), (rot @ q[K]).reshape(P, 3)).reshape(-1)[rows]
        return out

    def forces(self, x_k: np.ndarray, g: np.ndarray | None) -> np.ndarray | None:
        """The step's modal force (k,) with the constraints' forces added: g (k,) (None: none) plus
        the forces that meet every constraint at the end of the step, for the active modes' state
        x_k (2, k) at its start (exact discrete form)."""
        if not self.constraints:
            return g
        if self._system is None or self._system["rcond"] != self.rcond:
            self._system = self._build_system()
        s = self._system
        fac: ConstraintFactor = s["factor"]
        zvg, rhs, y, gc = s["zvg"], s["rhs"], s["y"], s["gc"]
        zvg[:2] = x_k
        if g is None:
            zvg[2] = 0.0
        else:
            zvg[2] = g
        if "warp" in s and not s["warp"]["linear"]:
            gc_w = self._warped_constraint_forces(s, zvg, x_k)
            if gc_w is not None:
                gc[:] = gc_w
                self.solved = True
                return np.add(zvg[2], gc, out=s["g_total"])
            # Not met in the warped shape (a target beyond its reach, e.g. one that would stretch
            # the body, or met only by far-off bent answers): from this step until the constraint
            # set changes, the linear constraint is met (linear displacement = target - rest),
            # which is always stable; switching back and forth would pump energy into the body.
            # It continues from where the points are (their linear displacement now) and follows
            # the targets' moves, so the switch makes no jump.  The report gives the warped miss.
            wsys = s["warp"]
            wsys["linear"] = True
            if wsys["wanted"] is not None:
                here = wsys["psi"] @ x_k[0]
                wsys["offset"] = np.where(wsys["kinds"] == 0, here - wsys["wanted"], 0.0)
        target_w = s["target_w"]
        if "warp" in s and s["warp"]["offset"] is not None:
            target_w = target_w + s["warp"]["weights"] * s["warp"]["offset"]
        np.dot(fac.predict, zvg.reshape(-1), out=rhs)
        np.subtract(target_w, rhs, out=rhs)
        np.dot(fac.left, rhs, out=y)
        np.dot(fac.right, y, out=s["forces"])
        np.dot(fac.modal, y, out=gc)
        np.dot(fac.gain, gc, out=s["resid"])
        np.subtract(rhs, s["resid"], out=s["resid"])
        self.solved = True
        g_total = np.add(zvg[2], gc, out=s["g_total"])
        if "warp" in s:                           # the miss of the warped shape
            wsys = s["warp"]
            zvg_end = np.stack([zvg[0], zvg[1], s["g_total"]])
            q_end = np.einsum("kcr,cr->kr", wsys["coef"], zvg_end)
            wsys["residual"] = self._warped_values(wsys, q_end) - s["target_w"] / wsys["weights"]
            np.multiply(wsys["residual"], wsys["weights"], out=s["resid"])
        return g_total

    def _warped_constraint_forces(self, s: dict, zvg: np.ndarray, x_k: np.ndarray) -> np.ndarray | None:
        """(k,) modal force of the constraints, met in the warped shape; None when not met.

        The forces f act at the force points along the warp's Jacobian at the step's start,
        Phi = R~ W_p + D Theta_p (world forces pulled back: they do no work along the
        constraint's own manifold, which would pump energy), so gc = Phi^T f, and a modal quantity
        of kind K after the step is q_K = pred_K + cg_K gc.  The unknowns are the constrained
        rows' linear values y after the step (linear displacements, or their rates), which the
        linear solve L f = y - psi pred (L = psi diag(cg) Phi^T, m x m; least squares when
        over-determined) turns into forces: so q_K = c_K + B_K y is affine in y.  Position rows
        ask X + R~(Theta q) W q = target, velocity and acceleration rows that the warp's tangent
        map applied to q', q'' equals the target.  Newton's method on y starts from the last
        step's y (positions move smoothly) and else from the targets themselves (the linear
        answer).  An answer is taken when it meets every row and stays near the linear answer
        (each point's |y - d| <= WARP_REACH |d|: the warped map also has far-off, wildly turned
        solutions)."""
        wsys = s["warp"]
        k = self.k
        coef, kinds, used, wrow = wsys["coef"], wsys["kinds"], wsys["used"], wsys["weights"]
        psi, rot, lin, frot = wsys["psi"], wsys["rot"], wsys["phi_lin"], wsys["phi_rot"]
        P, F = len(kinds) // 3, lin.shape[0] // 3
        z = x_k[0]
        _, Rt, D = warp_jacobians((lin @ z).reshape(F, 3), (frot @ z).reshape(F, 3))
        phi = (np.einsum("fij,fjr->fir", Rt, lin.reshape(F, 3, k))
               + np.einsum("fij,fjr->fir", D, frot.reshape(F, 3, k))).reshape(3 * F, k)
        pred = np.einsum("kcr,cr->kr", coef, zvg)                 # (3 kinds, k): each kind without gc
        wanted = s["target_w"] / wrow                             # d = target - rest, v, a
        L, base = np.empty((len(kinds), 3 * F)), np.empty(len(kinds))
        for K in used:
            rows = kinds == K
            L[rows] = (psi[rows] * coef[K, 2]) @ phi.T
            base[rows] = psi[rows] @ pred[K]
        if L.shape[0] == L.shape[1]:
            try:
                L_inv = np.linalg.inv(L)
            except np.linalg.LinAlgError:
                L_inv = np.linalg.pinv(L, rcond=1e-12)
        else:                                  # weighted least squares, minimum-norm forces
            L_inv = np.linalg.pinv(L * wrow[:, None], rcond=1e-12) * wrow[None, :]
        to_gc = phi.T @ L_inv                                     # (k, m): gc per unit y
        B = {K: coef[K, 2][:, None] * to_gc for K in used}
        c = {K: pred[K] - B[K] @ base for K in used}

        # u and theta of every point (and their rates) as affine maps of y: [psi; Theta] (c + B y).
        both = np.vstack([psi, rot])                              # (2m, k)
        c_ut = {K: both @ c[K] for K in used}
        B_ut = {K: both @ B[K] for K in used}                     # (2m, m)
        m = len(kinds)
        rate_rows = [(K, kinds == K) for K in used[1:]]

        def values(y):
            ut = c_ut[0] + B_ut[0] @ y
            u, th = ut[:m].reshape(P, 3), ut[m:].reshape(P, 3)
            out = warp(u, th).reshape(-1)
            for K, rows in rate_rows:
                dut = c_ut[K] + B_ut[K] @ y
                out[rows] = warp_tangent(u, th, dut[:m].reshape(P, 3), dut[m:].reshape(P, 3)).reshape(-1)[rows]
            return out

        calls = [0]

        def jacobian(y):
            calls[0] += 1
            if calls[0] == 1 and wsys["same_points"]:
                # the force points are the constrained points: the warp's Jacobian at the step's
                # start (computed above for the forces) serves the first, chord, iterations
                Rp, Dp = Rt, D
            else:
                ut = c_ut[0] + B_ut[0] @ y
                _, Rp, Dp = warp_jacobians(ut[:m].reshape(P, 3), ut[m:].reshape(P, 3))
            J = np.empty((m, m))
            for K in used:
                # rate rows: the tangent map at the end-of-step shape times the rate's own change
                # (their Jacobian leaves out the tangent's change: quasi-Newton for them)
                JK = (np.einsum("pij,pjn->pin", Rp, B_ut[K][:m].reshape(P, 3, m))
                      + np.einsum("pij,pjn->pin", Dp, B_ut[K][m:].reshape(P, 3, m))).reshape(m, m)
                if len(used) == 1:
                    return JK
                rows = kinds == K
                J[rows] = JK[rows]
            return J

        scale = wsys["scale"]
        pos = (kinds == 0).reshape(P, 3)[:, 0]                   # points under position constraints
        d_len = np.linalg.norm(wanted.reshape(P, 3)[pos], axis=1)

        def good(y, r):
            # R~(theta) y = d turns y by at most |theta| (and shortens it a little): |y - d| <=
            # 2 sin(|theta| / 2) |d| / (shortening); 1.7 |d| allows rotations of 2 rad
            if not np.all(np.abs(r) <= 1e-9 * scale):
                return False
            off = np.linalg.norm((y - wanted).reshape(P, 3)[pos], axis=1)
            return bool(np.all(off <= WARP_REACH * d_len + 1e-9 * scale[0]))

        it = 0
        last = wsys["y"]
        starts = (wanted,)
        if last is not None and last.shape == wanted.shape:
            # the warp's correction y - d changes smoothly: carry it (extrapolated) to the new
            # targets; then the last answer itself; then the linear answer
            corr = last - wsys["wanted"]
            prev = wsys.get("corr")
            guess = wanted + (2.0 * corr - prev if prev is not None and prev.shape == corr.shape else corr)
            starts = (guess, last, wanted)
            wsys["corr"] = corr
        goal, now = wanted, None
        for frac in (1.0, 0.5, 0.25, 0.125, 0.0625):
            if frac < 1.0:
                # Too far for one step (a jump of the targets) or out of reach: move towards the
                # targets from where the rows are now, as far as a warped answer goes (reported
                # as a miss; the next steps go on from there).
                if now is None:              # where the rows are now (acceleration rows: as wanted)
                    now = self._warped_values(wsys, np.stack([x_k[0], x_k[1], x_k[1]]))
                    now[kinds == 2] = wanted[kinds == 2]
                goal = now + frac * (wanted - now)
            for start in starts:
                y, r, it_s = warped_targets(values, jacobian, start, goal, scale, tol=WARP_TOL)
                it += it_s
                ok = good(y, r)
                if ok:
                    break
            if ok:
                break
        wsys["iterations"] = it
        if not ok:
            return None
        r = r + goal - wanted                                     # the miss of the wanted targets
        f = L_inv @ (y - base)
        wsys["residual"] = r
        wsys["wanted"], wsys["y"] = wanted, y
        s["forces"][:] = f
        s["resid"][:] = r * wrow
        return phi.T @ f

    # ---- what the last step did ----------------------------------------------------------
    def report(self) -> ConstraintReport | None:
        """How the last step met its constraints (None before a constrained step)."""
        if not self.solved or self._system is None:
            return None
        s = self._system
        fac: ConstraintFactor = s["factor"]
        if "warp" in s:                  # relative to the rows' natural sizes (the body's size, ...)
            wsys = s["warp"]
            rel = float(np.abs(wsys["residual"] / wsys["scale"]).max())
        else:
            scale = max(float(np.abs(s["target_w"]).max()), float(np.abs(s["target_w"] - s["rhs"]).max()))
            res = float(np.abs(s["resid"]).max())
            rel = res / scale if scale > 0 else (0.0 if res == 0 else np.inf)
        return ConstraintReport(feasible=bool(rel <= FEASIBLE_TOL), rank=fac.rank, n_rows=fac.n_rows,
                                n_force_dofs=int(fac.right.shape[0]), residual=rel,
                                truncated=int(fac.singular.size - fac.rank))

    def force(self, c) -> np.ndarray:
        """(k_phi, 3) force constraint c applied over the last step, body frame [N]."""
        if not (self.solved and self._system is not None and c.active and id(c) in self._system["force_slices"]):
            return np.zeros((len(c.force_points), 3))
        return self._system["forces"][self._system["force_slices"][id(c)]].reshape(-1, 3).copy()

    def error(self, c) -> float:
        """Largest deviation of constraint c's values from its target after the last step."""
        if not (self.solved and self._system is not None and c.active and id(c) in self._system["row_slices"]):
            return 0.0
        rows = self._system["row_slices"][id(c)]
        return float(np.abs(self._system["resid"][rows]).max()) / row_weight(c.kind, self.tr.dt)

    @property
    def warp_info(self) -> dict | None:
        """The warped solve's bookkeeping of the last step (iterations, residual, whether it went
        linear), or None when not warped or not yet solved."""
        return None if self._system is None else self._system.get("warp")
