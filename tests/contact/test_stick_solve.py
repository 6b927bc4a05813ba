"""The sticking solve's contract, checked on every answer it gives in a real resting scene (two
soft blobs on the ground, most of their contacts carrying no load): normal forces non-negative,
end gaps non-negative and closed where there is a normal force (to gap_tol), every friction
inside its Coulomb disk, friction
only where there is a normal force, and the held points not slipping beyond the lift the
polygon relaxation allows (mu |slip| <= gap_tol)."""
from __future__ import annotations

import numpy as np

import modaldef.contact.constraint as constraint
from modaldef.runtime import Scene

BLOB = dict(shape="blob:0.3:3", embed=True, lattice=6, modes=12, young=2e5, poisson=0.4, density=1000,
            damping=[1e-3, 2.0], friction=0.5)


def _scene():
    bodies = [dict(BLOB, position=[x, 0, 0.5]) for x in (0.0, 0.4)]
    d = dict(dt=2e-3, duration=1.0, gravity=[0, 0, -9.81], contact="constraint", body=bodies,
             ground=[dict(point=[0, 0, 0], normal=[0, 0, 1], friction=0.5)])
    probe = Scene.from_dict(d)
    lift = probe.min_ground_gap() - 1e-4
    for b in bodies:
        b["position"][2] -= lift
    return Scene.from_dict(d)


def test_sticking_answers_keep_their_contract(monkeypatch):
    seen = []
    solve = constraint._stick_solve

    def record(Kp, Ki, K1, e, dx, v0, lo, up, lam_n, fric, mu, h, solver, gap_tol, **kw):
        out = solve(Kp, Ki, K1, e, dx, v0, lo, up, lam_n, fric, mu, h, solver, gap_tol, **kw)
        if out is not None:
            seen.append((np.array(Kp), np.array(Ki), np.array(e), np.array(dx), np.asarray(fric), np.array(mu),
                         h, gap_tol, out))
        return out

    monkeypatch.setattr(constraint, "_stick_solve", record)
    sc = _scene()
    sc.step(300)
    assert len(seen) > 20                      # the resting case is the sticking solve's
    unloaded = 0
    for Kp, Ki, e, dx, fric, mu, h, gap_tol, (f_n, held, imp) in seen:
        nn, mf = len(e), len(fric)
        full = np.concatenate([f_n, held])
        gap_end = e + Ki[:nn, nn:] @ imp + Kp[:nn] @ full
        scale_f = max(float(np.max(np.abs(f_n))), 1e-300)
        assert np.all(f_n >= -1e-9 * scale_f)
        # (to gap_tol, the solve's own tolerance: force_stage's Newton corrections then hold the
        # loaded points to round-off)
        assert np.all(gap_end >= -gap_tol)
        assert np.all(np.abs(gap_end[f_n > 1e-7 * scale_f]) <= gap_tol)
        # friction: inside the disk, and none without a normal force
        budget = mu * np.maximum(f_n[fric], 0.0)
        tot = imp + h * held
        assert np.all(np.hypot(tot[:mf], tot[mf:]) <= h * budget * (1 + 1e-3) + 1e-15)
        none = f_n[fric] <= 1e-7 * scale_f
        unloaded += int(np.sum(none))
        assert np.all(held[:mf][none] == 0) and np.all(held[mf:][none] == 0)
        # the loaded points do not slip beyond what the relaxation's lift allows (a contact
        # without load has nothing to hold it: it may slide)
        slip = dx + Ki[nn:, nn:] @ imp + Kp[nn:] @ full
        lift = mu * np.hypot(slip[:mf], slip[mf:])
        assert np.all(lift[~none] <= gap_tol * (1 + 1e-6))
    assert unloaded > 0                        # the scene does exercise contacts without load
