"""Means of sampled signals over the learning windows ``[k, k + W]`` (both GP learners use them).

A state is sampled at both ends of every control step, so its window mean is trapezoidal
(second-order accurate for a rate over the window); an input or a force held over each step
has the plain mean of the ``W`` steps. Both are computed from cumulative sums, vectorised over
the window starts.
"""

from __future__ import annotations

import numpy as np


def held_mean(v: np.ndarray, starts: np.ndarray, W: int) -> np.ndarray:
    """Mean of ``v[k:k+W]`` for each ``k`` in ``starts``: a signal held over each step, (M,)."""
    csum = np.concatenate([[0.0], np.cumsum(v)])
    return (csum[starts + W] - csum[starts]) / W


def trapezoid_mean(S: np.ndarray, starts: np.ndarray, W: int) -> np.ndarray:
    """Trapezoidal mean of the sampled rows ``S[k..k+W]`` (N, d) for each start, (M, d)."""
    csum = np.vstack([np.zeros(S.shape[1]), np.cumsum(S, axis=0)])
    return (csum[starts + W + 1] - csum[starts] - 0.5 * (S[starts] + S[starts + W])) / W
