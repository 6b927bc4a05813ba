"""Manipulation constraints (paper 3.4.1) in their exact discrete form.

A constraint asks that the position, velocity or acceleration of points psi at the end of the
next step equal a target, using forces held over the step at points phi (psi by default).
With the one-step map of the oscillators, a modal quantity at the end of the step is
cz*z + cv*z' + cg*g (per mode; :meth:`Transition.coefficients`), so for the stacked rows
W_psi (m, r) and W_phi (n_f, r), the forces f (n_f,) solve

    (W_psi diag(cg) W_phi^T) f = target - W_psi (cz z + cv z' + cg g0)           (m equations)

where g0 is every other modal force of the step.  The system matrix has rank <= r (modes), so it
is factored through its thin factors: SVD of W_psi diag(cg) (m x r), QR of W_phi (n_f x r), and
an r x r core SVD; the pseudoinverse truncates singular values below rcond * the largest, which
gives the least-squares, minimum-norm forces and keeps them finite for infeasible sets.  The
factor depends only on the constrained points and the step, so moving targets costs three small
matrix-vector products per step.  Rows are weighted (2/dt^2 for positions, 1/dt for velocities,
1 for accelerations) so mixed sets are solved in comparable units.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .oscillators import Transition
from .points import Points

KINDS = ("position", "velocity", "acceleration")
# Default truncation of the constraint pseudoinverse, relative to the largest singular value.
DEFAULT_RCOND = 1e-10
# A set is reported feasible when the (weighted) residual is below this fraction of its scale.
FEASIBLE_TOL = 1e-8

_controller = None


def _one_blas_thread():
    """Context: BLAS on one thread.  The factorizations here are small (m x r, r x r), where threads
    never help, and on a loaded machine an idle spinning BLAS thread makes them 100x slower."""
    global _controller
    if _controller is None:
        from threadpoolctl import ThreadpoolController

        _controller = ThreadpoolController()
    return _controller.limit(limits=1, user_api="blas")


def row_weight(kind: str, dt: float) -> float:
    """Weight of a constraint row of this kind (makes rows of different kinds comparable)."""
    return {"position": 2.0 / (dt * dt), "velocity": 1.0 / dt, "acceleration": 1.0}[kind]


@dataclass(frozen=True)
class ConstraintFactor:
    """The factored constraint system for one set of points and one transition (m rows, n_f force
    DOFs, r active modes, rho kept singular directions).

    predict (m, 3r): weighted rows applied to [z, z', g0]; gain (m, r): weighted W_psi diag(cg);
    left (rho, m), right (n_f, rho): pseudoinverse factors (f = right @ left @ rhs);
    modal (r, rho): W_phi^T right; weights (m,); rank rho; singular (min(m, n_f, r),) values.
    """

    predict: np.ndarray
    gain: np.ndarray
    left: np.ndarray
    right: np.ndarray
    modal: np.ndarray
    weights: np.ndarray
    rank: int
    singular: np.ndarray

    @property
    def n_rows(self) -> int:
        return int(self.gain.shape[0])


def factor_constraints(psi_rows: np.ndarray, row_kinds: np.ndarray, phi_rows: np.ndarray,
                       tr: Transition, rcond: float = DEFAULT_RCOND) -> ConstraintFactor:
    """Factor the constraint system.

    psi_rows (m, r): modal rows of the constrained DOFs; row_kinds (m,) int index into KINDS;
    phi_rows (n_f, r): modal rows of the forcing DOFs; tr: the step's transition (r modes).
    """
    m, r = psi_rows.shape
    coef = np.stack([np.stack(tr.coefficients(kind)) for kind in KINDS])       # (3 kinds, 3, r)
    weights = np.array([row_weight(kind, tr.dt) for kind in KINDS])[row_kinds]  # (m,)
    c = coef[row_kinds]                                                        # (m, 3, r)
    wrows = weights[:, None] * psi_rows                                        # (m, r)
    predict = (wrows[:, None, :] * c).reshape(m, 3 * r)
    gain = wrows * c[:, 2, :]
    # Thin factors of gain @ phi_rows.T, then the core SVD.
    with _one_blas_thread():
        U1, s1, V1t = np.linalg.svd(gain, full_matrices=False)
        Qb, Rb = np.linalg.qr(phi_rows)
        core = (s1[:, None] * V1t) @ Rb.T
        U2, s2, V2t = np.linalg.svd(core, full_matrices=False)
    keep = s2 > (rcond * s2[0] if s2.size else 0.0)
    keep &= s2 > 0.0
    left = (U1 @ U2[:, keep]).T
    right = (Qb @ V2t[keep].T) / s2[keep]
    modal = phi_rows.T @ right
    out = [np.ascontiguousarray(a) for a in (predict, gain, left, right, modal, weights)]
    for a in out:
        a.setflags(write=False)
    return ConstraintFactor(*out, rank=int(keep.sum()), singular=s2)


@dataclass(frozen=True)
class ConstraintReport:
    """How the last step's constraints were met.

    feasible: every target met (relative residual <= FEASIBLE_TOL); rank: independent directions
    solved; n_rows: constrained scalar DOFs; n_force_dofs: forcing scalar DOFs; residual: the
    largest constraint error relative to the set's scale (weighted units); truncated: singular
    directions dropped (over-determined or degenerate sets).
    """

    feasible: bool
    rank: int
    n_rows: int
    n_force_dofs: int
    residual: float
    truncated: int


class Constraint:
    """A manipulation constraint, active until released.

    kind: 'position' | 'velocity' | 'acceleration'; points: constrained points (psi);
    force_points: where its forces act (phi); target (k, 3): world positions for 'position'
    (rest position + displacement), velocities [m/s] or accelerations [m/s^2] otherwise;
    force (k_phi, 3) [N]: the force it applied over the last step (what a haptic device renders);
    error: its largest deviation from the target after the last step (the kind's units).
    """

    def __init__(self, sim, kind: str, points: Points, force_points: Points, target: np.ndarray):
        self._sim = sim
        self.kind = kind
        self.points = points
        self.force_points = force_points
        self._target = np.array(target, dtype=float)
        self.active = True

    @property
    def target(self) -> np.ndarray:
        """(k, 3) current target (a copy)."""
        return self._target.copy()

    @property
    def force(self) -> np.ndarray:
        """(k_phi, 3) [N] force applied at force_points over the last step (zeros before one)."""
        return self._sim._constraint_force(self)

    @property
    def error(self) -> float:
        """Largest deviation from the target after the last step, in the kind's units (m, m/s, m/s^2)."""
        return self._sim._constraint_error(self)

    def move(self, target) -> None:
        """Set a new target (k, 3) (or (3,) for every point); takes effect on the next step."""
        self._sim._move_constraint(self, target)

    def release(self) -> None:
        """Remove the constraint (idempotent)."""
        if self.active:
            self._sim._release_constraint(self)

    def __repr__(self) -> str:
        state = "active" if self.active else "released"
        return f"Constraint({self.kind}, {len(self.points)} {self.points.kind}, {state})"
