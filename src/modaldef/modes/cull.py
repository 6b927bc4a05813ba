"""Mode culling (paper 3.2): unobservable modes, aliasing modes, and the cap."""
from __future__ import annotations

import numpy as np


def cull_modes(eigenvalues: np.ndarray, modes: np.ndarray, *, min_resolution: float | None,
               max_force: float | None, fps: float | None, damping: tuple[float, float],
               cap: int | None = None) -> tuple[np.ndarray, list[dict]]:
    """Indices of modes to keep (ascending) and a record of every culled mode and why.

    unobservable: the largest nodal displacement a force of max_force can cause statically,
      max_node |w(node)|^2 / lambda * max_force, is below min_resolution;
    aliasing: damped frequency sqrt(lambda - gamma^2/4) above the Nyquist rate pi * fps;
    cap: beyond the first `cap` surviving modes.
    modes: (3 n_nodes, n_modes), eigenvalues (n_modes,).
    """
    ak, am = damping
    n = len(eigenvalues)
    node_amp2 = (modes.reshape(-1, 3, n) ** 2).sum(axis=1).max(axis=0)   # (n_modes,)
    keep, record = [], []
    for i, lam in enumerate(eigenvalues):
        f_hz = float(np.sqrt(max(lam, 0)) / (2 * np.pi))
        if min_resolution and max_force:
            reach = node_amp2[i] / lam * max_force
            if reach < min_resolution:
                record.append({"index": i, "eigenvalue": float(lam), "frequency_hz": f_hz,
                               "reason": "unobservable",
                               "detail": f"max static displacement {reach:.3g} m under {max_force:g} N "
                                         f"< min resolution {min_resolution:g} m"})
                continue
        if fps:
            gamma = ak * lam + am
            q = lam - gamma * gamma / 4.0
            if q > 0 and np.sqrt(q) > np.pi * fps:
                record.append({"index": i, "eigenvalue": float(lam), "frequency_hz": f_hz, "reason": "aliasing",
                               "detail": f"damped frequency {np.sqrt(q) / (2 * np.pi):.4g} Hz above Nyquist "
                                         f"{fps / 2:g} Hz at {fps:g} frames/s"})
                continue
        if cap is not None and len(keep) >= cap:
            record.append({"index": i, "eigenvalue": float(lam), "frequency_hz": f_hz, "reason": "cap",
                           "detail": f"beyond the cap of {cap} modes"})
            continue
        keep.append(i)
    return np.asarray(keep, dtype=np.int64), record
