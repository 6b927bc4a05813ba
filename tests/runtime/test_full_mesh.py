"""With every mode kept, the modal simulation is the full-mesh linear system (paper: "not an
approximation of the original linear system"), and modal energy is physical energy."""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla

import modaldef
from modaldef.runtime import Points

from .conftest import dense_model


def _full_reference(K, M, C, free, d0, v0, f, times):
    """Direct integration of M d'' + C d' + K d = f (f constant) on the free DOFs: the matrix
    exponential of the first-order system, augmented with the constant force."""
    Kf, Mf, Cf = (A[np.ix_(free, free)] for A in (K, M, C))
    n = len(free)
    Minv = np.linalg.inv(Mf)
    A = np.zeros((2 * n + 1, 2 * n + 1))
    A[:n, n:2 * n] = np.eye(n)
    A[n:2 * n, :n] = -Minv @ Kf
    A[n:2 * n, n:2 * n] = -Minv @ Cf
    A[n:2 * n, 2 * n] = Minv @ f[free]
    y0 = np.concatenate([d0[free], v0[free], [1.0]])
    out = []
    for t in times:
        y = sla.expm(A * t) @ y0
        d, v = np.zeros_like(d0), np.zeros_like(d0)
        d[free], v[free] = y[:n], y[n:2 * n]
        out.append((d, v))
    return out


def test_all_modes_equal_direct_integration(box_all_modes):
    model, full = box_all_modes
    K, M, free = full["K"], full["M"], full["free"]
    assert model.n_modes == len(free) == 24
    rng = np.random.default_rng(5)
    # Damping that makes the low modes under-damped and the high ones over-damped.
    ak, am = 2e-2, 0.8
    gam = ak * model.eigenvalues + am
    assert (gam ** 2 < 4 * model.eigenvalues).any() and (gam ** 2 > 4 * model.eigenvalues).any()
    C = ak * K + am * M
    d0, v0, f = np.zeros(3 * model.n_nodes), np.zeros(3 * model.n_nodes), np.zeros(3 * model.n_nodes)
    d0[free] = rng.standard_normal(len(free)) * 1e-3
    v0[free] = rng.standard_normal(len(free)) * 1e-2
    tip = model.n_nodes - 1
    f[3 * tip:3 * tip + 3] = [2.0, -1.0, 4.0]
    dt = 2e-3
    checkpoints = [1, 7, 50, 400]
    ref = _full_reference(K, M, C, free, d0, v0, f, [k * dt for k in checkpoints])

    sim = modaldef.Simulation(model, dt, damping=(ak, am))
    W = model.modes
    sim.set_modal_state(W.T @ (M @ d0), W.T @ (M @ v0))       # z = W^T M d
    assert np.allclose(W @ (W.T @ (M @ d0)), d0, atol=1e-15)  # all modes: the basis is complete
    sim.hold_force([tip], f[3 * tip:3 * tip + 3])
    done, worst = 0, 0.0
    for k, (d_ref, v_ref) in zip(checkpoints, ref):
        sim.step(k - done)
        done = k
        err_d = np.linalg.norm(sim.displacements().ravel() - d_ref) / np.linalg.norm(d_ref)
        err_v = np.linalg.norm(sim.velocities().ravel() - v_ref) / np.linalg.norm(v_ref)
        worst = max(worst, err_d, err_v)
        assert err_d <= 1e-8 and err_v <= 1e-8, (k, err_d, err_v)
    print(f"modal vs full-mesh: worst relative error {worst:.1e}")


def test_modal_energy_is_physical_energy(box_all_modes):
    model, full = box_all_modes
    K, M = full["K"], full["M"]
    sim = modaldef.Simulation(model, 1e-3)
    sim.apply_impulse(Points.nodes([5, 11]), [[0.3, 0.0, -0.2], [0.0, 0.5, 0.1]])
    sim.step(17)
    d, v = sim.displacements().ravel(), sim.velocities().ravel()
    physical = 0.5 * v @ M @ v + 0.5 * d @ K @ d
    assert abs(sim.energy() - physical) <= 1e-12 * physical


def test_gravity_static_deflection_of_anchored_body(box_all_modes):
    # A very long step from rest under held gravity ends at the static solution K d = M g.
    model, full = box_all_modes
    K, M, free = full["K"], full["M"], full["free"]
    sim = modaldef.Simulation(model, dt=1e3)
    sim.set_gravity((0.0, 0.0, -9.81))
    sim.step()
    f = M @ np.tile([0.0, 0.0, -9.81], model.n_nodes)
    d_ref = np.zeros_like(f)
    d_ref[free] = np.linalg.solve(K[np.ix_(free, free)], f[free])
    d = sim.displacements().ravel()
    assert np.linalg.norm(d - d_ref) <= 1e-9 * np.linalg.norm(d_ref)
    assert d_ref[2::3].min() < -1e-4                      # it does sag


def test_gravity_does_not_deform_a_free_body():
    model, full = dense_model(cells=(2, 1, 1), anchored=False)
    sim = modaldef.Simulation(model, dt=0.05)
    sim.set_gravity((0.0, -9.81, 0.0))
    sim.step(20)
    # the elastic modes are M-orthogonal to translation: gravity only moves the rigid body
    assert np.abs(sim.displacements()).max() <= 1e-12
    sim_anchored = modaldef.Simulation(dense_model(cells=(2, 1, 1))[0], dt=0.05)
    sim_anchored.set_gravity((0.0, -9.81, 0.0))
    sim_anchored.step(20)
    assert np.abs(sim_anchored.displacements()).max() > 1e-5


def test_superposition_of_two_forces(beam_model):
    a, b = Points.nodes([beam_model.n_nodes - 1]), Points.surface([7], [[0.2, 0.3, 0.5]])
    fa, fb = np.array([[1.0, 2.0, -3.0]]), np.array([[-4.0, 0.5, 2.0]])
    out = {}
    for name, loads in (("a", [(a, fa)]), ("b", [(b, fb)]), ("ab", [(a, fa), (b, fb)]),
                        ("2a", [(a, 2 * fa)])):
        sim = modaldef.Simulation(beam_model, 1 / 120)
        for _ in range(30):
            for p, f in loads:
                sim.apply_force(p, f)
            sim.step()
        sim.step(10)
        out[name] = sim.displacements()
    scale = np.abs(out["ab"]).max()
    assert scale > 1e-6
    assert np.abs(out["ab"] - out["a"] - out["b"]).max() <= 1e-12 * scale
    assert np.abs(out["2a"] - 2 * out["a"]).max() <= 1e-12 * scale
