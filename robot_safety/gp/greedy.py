"""Greedy maximum-variance design: pick the candidates a GP is least sure of, one at a time.

Each pick is the candidate of largest posterior variance given the data and the earlier picks
(a noisy observation of it downdates the candidates' covariance by ``c c^T / (c_j +
sigma_n^2)``, ``c`` its covariance column). The covariance is never formed: the downdates are
the columns ``l_k = c / (c_j + sigma_n^2)^1/2`` of a pivoted Cholesky factor, so a pick costs
one covariance column and ``O(M k)`` for the earlier picks, not ``O(M^2)``. The variance does
not depend on the targets, so the picks can be made before the data are appended.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np


def greedy_max_variance(var: np.ndarray, column: Callable[[int], np.ndarray], noise2: float,
                        budget: int, floor: float = 0.0) -> list[int]:
    """Indices of up to ``budget`` candidates, each of largest posterior variance.

    Args:
        var: the candidates' posterior variances given the data, shape (M,).
        column: ``j`` -> the candidates' posterior covariance with candidate ``j`` given the
            data (not the picks), shape (M,).
        noise2: the observation noise variance of a pick.
        budget: most picks.
        floor: stop when the largest remaining variance is at or below this.

    Returns:
        The picks, in order.
    """
    var = np.asarray(var, dtype=float)
    downdates: list[np.ndarray] = []
    chosen: list[int] = []
    for _ in range(min(budget, len(var))):
        ranked = np.maximum(var, 0.0)
        ranked[chosen] = -1.0
        j = int(np.argmax(ranked))
        if ranked[j] <= floor:
            break
        chosen.append(j)
        col = column(j)
        if downdates:
            Lk = np.array(downdates)
            col = col - Lk.T @ Lk[:, j]
        lk = col / math.sqrt(max(float(col[j]), 0.0) + noise2)
        var = var - lk * lk
        downdates.append(lk)
    return chosen
