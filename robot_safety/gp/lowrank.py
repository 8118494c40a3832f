"""A GP posterior from the data's leading whitened directions: fast and never over-confident.

With ``K = K_c + Sigma`` (``Sigma`` the diagonal noise) and the whitened Gram matrix
``B = Sigma^-1/2 K_c Sigma^-1/2 = Q diag(lambda) Q^T``, the exact posterior of a query with
covariance ``c`` to the data is::

    mu = c^T K^-1 y,   var = k** - c^T K^-1 c,   K^-1 = Sigma^-1/2 Q (Lambda + I)^-1 Q^T Sigma^-1/2

A smooth kernel's ``B`` has few eigenvalues above noise level. Keeping the ``r`` above ``tau``
(``Q_r``) gives the posterior conditioned on the ``r`` linear functionals ``Q_r^T Sigma^-1/2 y``
of the data, whose covariance is exactly ``Lambda_r + I``::

    var_r = k** - c^T A_r c,      A_r = Sigma^-1/2 Q_r (Lambda_r + I)^-1 Q_r^T Sigma^-1/2

It is a genuine GP posterior (of less information), so ``var_r >= var`` for every query; it
exceeds the exact variance by ``sum_{lambda_j <= tau} (q_j^T c_w)^2 / (1 + lambda_j) <=
|(I - Q_r Q_r^T) c_w|^2`` (``c_w = Sigma^-1/2 c``: the query's energy outside the kept
directions, tiny for a kernel section; :meth:`ProjectedPosterior.excess_bound`). The package
pairs ``var_r`` with the exact mean (``O(N)`` anyway): the band ``mu +- beta sqrt(var_r)`` then
contains the exact band ``mu +- beta sqrt(var)``, so a bound built on it is never narrower. A
bilinear form costs ``O(N r)`` instead of ``O(N^2)``, and using the same ``A_r`` for a variance
and its derivatives keeps them those of one smooth function.
"""

from __future__ import annotations

import numpy as np

#: Whitened eigenvalues at or below this are dropped (the noise variance is 1 in these units).
#: At 300 points of the benchmark's data it keeps 43 directions of the force GP and 64 of the
#: acceleration GP (49 and 78 at 1e-4), the acceleration GP's sigma at most 1.3e-5 wider.
LOWRANK_TAU: float = 1e-3


class ProjectedPosterior:
    """``A_r`` of the module docstring for ``K = K_c + diag(noise_var)``.

    Args:
        K_c: the noise-free Gram matrix of the data, shape (N, N).
        noise_var: the noise variance of each data point, shape (N,) (all > 0).
        tau: eigenvalue threshold of the whitened ``K_c``.
    """

    def __init__(self, K_c: np.ndarray, noise_var: np.ndarray, tau: float = LOWRANK_TAU) -> None:
        noise_var = np.asarray(noise_var, dtype=float).reshape(-1)
        if not np.all(noise_var > 0.0):
            raise ValueError("noise variances must be positive")
        self.tau = float(tau)
        d = 1.0 / np.sqrt(noise_var)
        lam, Q = np.linalg.eigh(K_c * d[:, None] * d[None, :])
        keep = lam > self.tau
        self.rank = int(np.count_nonzero(keep))
        #: ``Sigma^-1/2 Q_r (Lambda_r + I)^-1/2`` (N, r): ``A_r = F F^T``
        self.factor = np.ascontiguousarray(Q[:, keep] * d[:, None] / np.sqrt(1.0 + lam[keep]))
        self._q = np.ascontiguousarray(Q[:, keep])
        self._d = d

    def gram(self, C: np.ndarray) -> np.ndarray:
        """``C A_r C^T`` for rows ``C`` (m, N): every bilinear form of the rows, shape (m, m)."""
        P = C @ self.factor  # (m, r)
        return P @ P.T

    def excess_bound(self, c: np.ndarray) -> float:
        """Upper bound of ``c^T (K^-1 - A_r) c >= 0`` for one query vector ``c`` (N,)."""
        cw = self._d * np.asarray(c, dtype=float)
        rest = cw - self._q @ (self._q.T @ cw)
        return float(rest @ rest)
