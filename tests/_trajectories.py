"""Synthetic trajectories for tests of what reads them (metrics, episode bookkeeping)."""

from __future__ import annotations

import numpy as np

from robot_safety.trajectory import COLUMNS, Trajectory


def synthetic(n: int, **columns: np.ndarray) -> Trajectory:
    """A trajectory of ``n`` steps with the given columns; the others NaN (``feasible`` true,
    ``fallback`` 0, ``theta_hat`` of shape (n, 2))."""
    unknown = set(columns) - set(COLUMNS)
    if unknown:
        raise ValueError(f"not columns: {sorted(unknown)}")
    arrays: dict[str, np.ndarray] = {name: np.full(n, np.nan) for name in COLUMNS}
    arrays.update(t=np.arange(n) * 1e-3, theta_hat=np.full((n, 2), np.nan),
                  feasible=np.ones(n, dtype=bool), fallback=np.zeros(n, dtype=np.int8))
    arrays.update(columns)
    return Trajectory(**arrays)
