"""GP posterior of the barrier residual (eqs. 17, 18) and the confidence scale beta (Thm. 3.2).

With the ADP kernel the posterior at a query state ``s*`` is affine in ``y = [1, u]`` for the
mean and a quadratic form for the variance::

    mu(u) = m^T y,          m = k_*Y (K_c + sigma_n^2 I)^-1 z                       (17)
    sigma^2(u) = y^T S y,   S = diag(k_1(s*,s*), k_2(s*,s*)) - k_*Y (K_c + s_n^2 I)^-1 k_*Y^T (18)

where ``k_*Y`` (2, N) stacks ``k_1(s*, X)`` and ``k_2(s*, X) * U``. The 2x2 ``S`` is returned as
an upper-triangular ``R`` with ``R^T R = S``, so ``sigma(u) = |R y|_2`` and the GP chance
constraint is a single second-order cone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import cho_solve, solve_triangular

from robot_safety.gp.greedy import greedy_max_variance
from robot_safety.gp.kernels import _D2_CUTOFF, ADPKernel, SquaredExponential
from robot_safety.gp.lowrank import ProjectedPosterior


@dataclass(frozen=True)
class GPPrediction:
    """Posterior of ``Delta(s*, u)`` as a function of ``u``.

    Attributes:
        mean: ``m`` with ``mu(u) = m[0] + m[1] u``, shape (2,).
        chol: upper-triangular ``R`` (2, 2) with ``sigma(u) = |R [1, u]|``.
    """

    mean: np.ndarray
    chol: np.ndarray

    def mu(self, u: float) -> float:
        """Posterior mean at input ``u``."""
        return float(self.mean[0] + self.mean[1] * u)

    def sigma(self, u: float) -> float:
        """Posterior standard deviation at input ``u``."""
        return float(np.linalg.norm(self.chol @ np.array([1.0, u])))


def gaussian_log_likelihood(Z: np.ndarray, alpha: np.ndarray, L: np.ndarray) -> float:
    """``log N(Z; 0, K)`` from ``alpha = K^-1 Z`` and the lower Cholesky factor ``L`` of ``K``."""
    n = len(Z)
    if n == 0:
        return 0.0
    return float(-0.5 * Z @ alpha - np.sum(np.log(np.diag(L))) - 0.5 * n * math.log(2.0 * math.pi))


def theorem_beta(rkhs_bound: float, info_gain: float, n_points: int, delta: float) -> float:
    """Theorem 3.2: ``beta = (2 B^2 + 300 gamma_{N+1} ln^3((N+1)/delta))^0.5``."""
    return math.sqrt(2.0 * rkhs_bound**2
                     + 300.0 * info_gain * math.log((n_points + 1) / delta) ** 3)


def _chol2(S: np.ndarray) -> np.ndarray:
    """Upper-triangular ``R`` with ``R^T R = S`` for a symmetric 2x2 ``S`` (PSD-clipped)."""
    r00, r01, r11 = chol2_values(float(S[0, 0]), float(S[0, 1]), float(S[1, 1]))
    return np.array([[r00, r01], [0.0, r11]])


def chol2_values(s00: float, s01: float, s11: float) -> tuple[float, float, float]:
    """``(r00, r01, r11)`` of :func:`_chol2` for ``S = [[s00, s01], [s01, s11]]``, in floats."""
    s00 = s00 if s00 > 0.0 else 0.0
    s11 = s11 if s11 > 0.0 else 0.0
    if s00 <= 1e-12 * (1.0 + s00 + s11):
        return 0.0, 0.0, math.sqrt(s11)
    r00 = math.sqrt(s00)
    r01 = s01 / r00
    d = s11 - r01 * r01
    return r00, r01, math.sqrt(d) if d > 0.0 else 0.0


def robust_cholesky(K: np.ndarray) -> np.ndarray:
    """Cholesky factor of ``K``, with diagonal jitter only if round-off made it indefinite.

    The jitter grows from 1e-12 to 1e-4 of the diagonal's scale (repeated points with a tiny
    ``sigma_n`` need it).
    """
    try:
        return np.linalg.cholesky(K)
    except np.linalg.LinAlgError:
        scale = float(np.mean(np.diag(K))) or 1.0
        for jitter in np.geomspace(1e-12, 1e-4, 9):
            try:
                return np.linalg.cholesky(K + jitter * scale * np.eye(len(K)))
            except np.linalg.LinAlgError:
                continue
        raise


class ADPGaussianProcess:
    """GP regression on ``Delta(s, u)`` with the ADP compound kernel.

    Keeps the Cholesky factor of ``K_c + sigma_n^2 I`` and appends to it as points arrive, so a
    prediction costs two kernel rows and one triangular solve.

    Args:
        length_scales: SE length scales on ``s = [x, xdot]``, shape (2,).
        amplitudes: SE standard deviations ``(sigma_1, sigma_2)`` of ``k_1`` and ``k_2``.
        noise_std: observation noise ``sigma_n``.
    """

    def __init__(self, length_scales: np.ndarray, amplitudes: tuple[float, float],
                 noise_std: float) -> None:
        self.length_scales = np.asarray(length_scales, dtype=float)
        self.noise_std = float(noise_std)
        self.set_amplitudes(amplitudes)
        self.S = np.zeros((0, 2))
        self.U = np.zeros(0)
        self.Z = np.zeros(0)
        self._L: np.ndarray = np.zeros((0, 0))
        self._alpha: np.ndarray = np.zeros(0)
        self._fast: tuple[Any, ...] | None = None
        self._lowrank: ProjectedPosterior | None = None  # of the inputs and hyper-parameters

    # -- hyper-parameters ---------------------------------------------------------------
    def set_amplitudes(self, amplitudes: tuple[float, float]) -> None:
        """Set ``(sigma_1, sigma_2)`` (refactor the data, if any)."""
        self.amplitudes = (float(amplitudes[0]), float(amplitudes[1]))
        self.kernel = ADPKernel(SquaredExponential(self.length_scales, self.amplitudes[0]),
                                SquaredExponential(self.length_scales, self.amplitudes[1]))
        if hasattr(self, "S") and len(self.U):
            self._refactor()

    @property
    def n_points(self) -> int:
        """Number of data points."""
        return len(self.U)

    # -- data ---------------------------------------------------------------------------
    def set_data(self, S: np.ndarray, U: np.ndarray, Z: np.ndarray) -> None:
        """Replace all data: states ``S`` (N, 2), inputs ``U`` (N,), targets ``Z`` (N,)."""
        self.S = np.asarray(S, dtype=float).reshape(-1, 2)
        self.U = np.asarray(U, dtype=float).reshape(-1)
        self.Z = np.asarray(Z, dtype=float).reshape(-1)
        if not len(self.S) == len(self.U) == len(self.Z):
            raise ValueError("S, U and Z must have the same number of rows")
        self._refactor()

    def set_targets(self, Z: np.ndarray) -> None:
        """Replace the targets only (the factor depends on inputs alone)."""
        self.Z = np.asarray(Z, dtype=float).reshape(-1)
        self._alpha = self._solve(self.Z)
        self._fast = None

    def _refactor(self) -> None:
        n = len(self.U)
        if n == 0:
            self._L = np.zeros((0, 0))
            self._alpha = np.zeros(0)
            self._fast, self._lowrank = None, None
            return
        K = self.kernel.gram(self.S, self.U) + self.noise_std**2 * np.eye(n)
        self._L = robust_cholesky(K)
        self._alpha = self._solve(self.Z)
        self._fast = None
        self._lowrank = None

    def _solve(self, rhs: np.ndarray) -> np.ndarray:
        if len(rhs) == 0:
            return np.zeros(0)
        return cho_solve((self._L, True), rhs)

    def append(self, s: np.ndarray, u: float, z: float) -> None:
        """Add one point, updating the Cholesky factor by one row (O(N^2))."""
        s = np.asarray(s, dtype=float).reshape(1, 2)
        n = len(self.U)
        kss = float(self.kernel.gram(s, np.array([u]))[0, 0]) + self.noise_std**2
        if n:
            k = self.kernel.gram(self.S, self.U, s, np.array([u]))[:, 0]
            row = solve_triangular(self._L, k, lower=True)
            d = math.sqrt(max(kss - float(row @ row), 1e-12 * kss))
            L = np.zeros((n + 1, n + 1))
            L[:n, :n] = self._L
            L[n, :n] = row
            L[n, n] = d
        else:
            L = np.array([[math.sqrt(kss)]])
        self._L = L
        self.S = np.vstack([self.S, s])
        self.U = np.append(self.U, u)
        self.Z = np.append(self.Z, z)
        self._alpha = self._solve(self.Z)
        self._fast = None
        self._lowrank = None

    # -- inference ----------------------------------------------------------------------
    @property
    def lowrank(self) -> ProjectedPosterior:
        """The projected posterior of the current data (:mod:`robot_safety.gp.lowrank`)."""
        if self._lowrank is None:
            self._lowrank = ProjectedPosterior(self.kernel.gram(self.S, self.U),
                                               np.full(self.n_points, self.noise_std**2))
        return self._lowrank

    def _prepare_fast(self) -> tuple[Any, ...]:
        """Per-data constants and buffers of :meth:`predict_values`.

        ``log r_i(s) = -|s_i / l|^2 / 2 + (s_i / l^2) . s - |s / l|^2 / 2`` is one (N, 4)
        matrix ``H`` times ``phi = [1, s, -|s / l|^2 / 2]``; ``k_*Y = r * W`` with ``W = [a_1^2,
        a_2^2 U]`` (2, N); the projected posterior's factor gets the weights ``alpha`` as one
        more column (``FA``), so one product gives the variance's projections and the mean.
        """
        if self._fast is None:
            n = self.n_points
            a1, a2 = self.amplitudes[0] ** 2, self.amplitudes[1] ** 2
            inv_l2 = 1.0 / self.length_scales**2
            H = np.column_stack([-0.5 * (self.S * self.S) @ inv_l2, self.S * inv_l2,
                                 np.ones(n)])
            self._fast = (np.ascontiguousarray(H), np.vstack([np.full(n, a1), a2 * self.U]),
                          np.hstack([self.lowrank.factor, self._alpha[:, None]]),
                          float(inv_l2[0]), float(inv_l2[1]), self.kernel.k1.diag_value(),
                          self.kernel.k2.diag_value(), self.lowrank.rank,
                          np.array([1.0, 0.0, 0.0, 0.0]), np.empty((2, n)), np.empty(n))
        return self._fast

    def predict(self, s: np.ndarray | tuple[float, float], exact: bool = False,
                ) -> GPPrediction:
        """Posterior of ``Delta(s, .)`` as an affine mean and a 2x2 variance factor.

        Both ADP components share the SE correlation ``r(s*, X)``, so ``k_*Y = r * W`` with
        ``W = [a_1^2, a_2^2 U]``. The mean is exact. By default the variance is the projected
        posterior's (:mod:`robot_safety.gp.lowrank`: never below the exact one, above it by a
        bounded, negligible amount), ``O(N r)``; ``exact=True`` uses the full inverse
        (``O(N^2)``), the reference the tests compare with.
        """
        if self.n_points == 0:
            G = np.diag([self.kernel.k1.diag_value(), self.kernel.k2.diag_value()])
            return GPPrediction(np.zeros(2), _chol2(G))
        m0, m1, r00, r01, r11 = self.predict_values(float(s[0]), float(s[1]), exact)
        return GPPrediction(np.array([m0, m1]), np.array([[r00, r01], [0.0, r11]]))

    def predict_values(self, s0: float, s1: float, exact: bool = False,
                       ) -> tuple[float, float, float, float, float]:
        """:meth:`predict` in plain floats: the filter's hot path.

        Returns ``(m0, m1, r00, r01, r11)``: ``mu(u) = m0 + m1 u`` and ``R = [[r00, r01], [0,
        r11]]``. One (N, 4) x (4,) product for the correlations, one (2, N) x (N, r + 1) for
        the projections and the means (``exact``: the full inverse instead).
        """
        if self.n_points == 0:
            p = self.predict((s0, s1))
            return (0.0, 0.0, float(p.chol[0, 0]), float(p.chol[0, 1]), float(p.chol[1, 1]))
        H, W, FA, il0, il1, g00, g11, r, phi, Ks, zbuf = self._prepare_fast()
        phi[1], phi[2], phi[3] = s0, s1, -0.5 * (s0 * s0 * il0 + s1 * s1 * il1)
        z = np.dot(H, phi, out=zbuf)
        np.maximum(z, -0.5 * _D2_CUTOFF, out=z)  # far points: 1e-30, not subnormal
        np.exp(z, out=z)
        np.multiply(W, z, out=Ks)  # (2, N): k_*Y
        if exact:
            m = (Ks @ self._alpha).tolist()
            g = (Ks @ cho_solve((self._L, True), Ks.T)).ravel().tolist()
        else:
            PA = np.dot(Ks, FA)  # (2, r + 1): projections and the mean
            P = PA[:, :r]
            g = P.dot(P.T).ravel().tolist()
            m = PA[:, r].tolist()
        return (m[0], m[1], *chol2_values(g00 - g[0], -g[1], g11 - g[3]))

    def predict_batch(self, S: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation at many ``(s_i, u_i)``, shapes (M,), (M,)."""
        S = np.asarray(S, dtype=float).reshape(-1, 2)
        U = np.asarray(U, dtype=float).reshape(-1)
        prior = self.kernel.k1.diag_value() + U * U * self.kernel.k2.diag_value()
        if self.n_points == 0:
            return np.zeros(len(U)), np.sqrt(prior)
        Kq = self.kernel.gram(self.S, self.U, S, U)  # (N, M)
        mean = Kq.T @ self._alpha
        V = solve_triangular(self._L, Kq, lower=True, check_finite=False)
        var = prior - np.sum(V * V, axis=0)
        return mean, np.sqrt(np.maximum(var, 0.0))

    def information_gain(self) -> float:
        """``0.5 log det(I + sigma_n^-2 K_c)`` on the current data (the usual gamma estimate)."""
        if self.n_points == 0:
            return 0.0
        logdet = 2.0 * float(np.sum(np.log(np.diag(self._L))))
        return 0.5 * (logdet - self.n_points * math.log(self.noise_std**2))

    def log_marginal_likelihood(self) -> float:
        """``log p(z | X, U)`` of the current data and hyper-parameters."""
        return gaussian_log_likelihood(self.Z, self._alpha, self._L)

    def greedy_append(self, S: np.ndarray, U: np.ndarray, Z: np.ndarray, budget: int,
                      ) -> list[int]:
        """Add up to ``budget`` of the candidates ``(S, U, Z)``, each of largest posterior std.

        Greedy maximum-variance design (:mod:`robot_safety.gp.greedy`): each pick is ranked by
        the posterior given the data and the earlier picks; the picks are then appended in
        order (one Cholesky row each). Returns the chosen indices.
        """
        S = np.asarray(S, dtype=float).reshape(-1, 2)
        U = np.asarray(U, dtype=float).reshape(-1)
        var = self.kernel.k1.diag_value() + U * U * self.kernel.k2.diag_value()
        V: np.ndarray | None = None
        if self.n_points:
            V = solve_triangular(self._L, self.kernel.gram(self.S, self.U, S, U), lower=True,
                                 check_finite=False)
            var = var - np.sum(V * V, axis=0)

        def column(j: int) -> np.ndarray:
            col = self.kernel.gram(S, U, S[j:j + 1], U[j:j + 1])[:, 0]
            return col if V is None else col - V.T @ V[:, j]

        chosen = greedy_max_variance(var, column, self.noise_std**2, min(budget, len(Z)))
        for j in chosen:
            self.append(S[j], float(U[j]), float(Z[j]))
        return chosen

    def fit_amplitudes(self, base: tuple[float, float],
                       factors: np.ndarray | None = None) -> tuple[float, float]:
        """Maximise the marginal likelihood over amplitudes ``base * factor`` on a log grid."""
        if self.n_points == 0:
            self.set_amplitudes(base)
            return self.amplitudes
        grid = np.geomspace(0.01, 100.0, 17) if factors is None else np.asarray(factors)
        best, best_lml = base, -math.inf
        for f1 in grid:
            for f2 in grid:
                self.set_amplitudes((base[0] * f1, base[1] * f2))
                lml = self.log_marginal_likelihood()
                if lml > best_lml:
                    best, best_lml = self.amplitudes, lml
        self.set_amplitudes(best)
        return best
