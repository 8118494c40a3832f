"""GP on a contact-force residual that is Kelvin-Voigt with smoothly varying coefficients.

The residual of the force against a Kelvin-Voigt trend is modelled as::

    r(s) = x g_1(x) + xdot g_2(s),   g_1 ~ GP(0, a_1^2 rho_x(x, x')),
                                      g_2 ~ GP(0, a_2^2 rho_x(x, x') rho_v(xdot, xdot')),

with ``s = [x, xdot]`` and ``rho_x``, ``rho_v`` squared-exponential correlations: a stiffness
error ``g_1`` [N/m] that varies with the penetration alone (a contact law's static force is a
function of the penetration) and a damping error ``g_2`` [N s/m] that varies over the state.
The covariance of ``r`` is ``(x x' a_1^2 + xdot xdot' a_2^2 rho_v) rho_x`` — the compound
structure of the paper's ADP kernel (Def. 3.1) with the features ``[x, xdot]`` in place of ``[1,
u]``. Three properties make it the right prior for a force bound:

* ``r(0, xdot = 0) = 0`` exactly: the surface exerts no force at the contact point.
* Away from the data the posterior of ``g_1`` returns to ``N(0, a_1^2)``: the bound extrapolates
  as a stiffness error, so its width grows in proportion to the penetration.
* How the force changes with the rate at one penetration, ``(r(x, xdot) - r(x, 0)) / xdot``, is
  ``g_2(x, xdot)`` exactly: what the data say about the damping is the posterior of ``g_2``, and
  a stiffness error cannot take up a rate effect (were ``g_1`` to vary over the rate too, it
  would, with its larger amplitude, and ``g_2`` would stay at its prior).

On the static slice ``xdot = 0`` the residual is ``x g_1(x)``; :meth:`VaryingCoefficientGP.
stiffness_slice` returns the posterior mean and variance of ``g_1`` there with their first two
derivatives in ``x`` (what a higher-order CBF on the bound needs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import cho_solve, solve_triangular

from robot_safety.gp.greedy import greedy_max_variance
from robot_safety.gp.kernels import _D2_CUTOFF, se_correlation
from robot_safety.gp.lowrank import ProjectedPosterior
from robot_safety.gp.model import gaussian_log_likelihood, robust_cholesky


def box_least_squares(A: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                      ) -> np.ndarray:
    """``argmin |A theta - b|^2`` over the box ``lo <= theta <= hi``, for two unknowns, exactly.

    The problem is a convex quadratic in the plane: its minimiser is the unconstrained one if
    that lies in the box, else on an edge, where it is the clipped one-dimensional minimiser
    with the other coordinate on that face. Four candidates, no iterations (``lsq_linear``
    does the same in ~100x the time).

    Args:
        A: design matrix, shape (N, 2).
        b: targets, shape (N,).
        lo: lower corner of the box, shape (2,).
        hi: upper corner of the box, shape (2,).

    Returns:
        The minimiser, shape (2,).
    """
    A = np.asarray(A, dtype=float).reshape(-1, 2)
    b = np.asarray(b, dtype=float).reshape(-1)
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    G = A.T @ A
    g = A.T @ b

    def cost(th: np.ndarray) -> float:
        return float(th @ G @ th - 2.0 * g @ th)

    det = G[0, 0] * G[1, 1] - G[0, 1] * G[1, 0]
    if det > 1e-12 * (G[0, 0] * G[1, 1] + 1e-300):
        th = np.linalg.solve(G, g)
        if np.all(th >= lo) and np.all(th <= hi):
            return th
    best, best_cost = np.clip(np.zeros(2), lo, hi), math.inf
    for i in range(2):
        j = 1 - i
        for face in (lo[i], hi[i]):
            th = np.empty(2)
            th[i] = face
            th[j] = (g[j] - G[j, i] * face) / G[j, j] if G[j, j] > 0.0 else lo[j]
            th[j] = min(max(th[j], lo[j]), hi[j])
            c = cost(th)
            if c < best_cost:
                best, best_cost = th, c
    return best


@dataclass(frozen=True)
class FitGrid:
    """Factors of the marginal-likelihood grid, relative to the prior hyper-parameters."""

    amplitude_1: tuple[float, ...] = tuple(np.geomspace(0.01, 100.0, 17).tolist())
    amplitude_2: tuple[float, ...] = (0.1, 0.3, 1.0, 3.0, 10.0)
    length_x: tuple[float, ...] = (0.1, 0.3, 1.0)


@dataclass(frozen=True)
class StiffnessSlice:
    """Posterior of the stiffness error ``g_1(x)`` and its derivatives in ``x``.

    Attributes:
        mean: ``m(x)`` [N/m] and its first two derivatives, shape (3,).
        var: ``v(x)`` [(N/m)^2] and its first two derivatives, shape (3,).
    """

    mean: np.ndarray
    var: np.ndarray


class VaryingCoefficientGP:
    """GP regression of ``r(s) = x g_1(x) + xdot g_2(s)`` from noisy samples.

    Args:
        length_scales: SE length scales on ``[x, xdot]`` [m, m/s], shape (2,).
        amplitudes: prior standard deviations ``(a_1, a_2)`` of the stiffness error [N/m] and the
            damping error [N s/m].
        noise_std: observation noise of the force samples [N].

    Raises:
        ValueError: a non-positive length scale, amplitude or noise.
    """

    def __init__(self, length_scales: np.ndarray, amplitudes: tuple[float, float],
                 noise_std: float) -> None:
        self.length_scales = np.asarray(length_scales, dtype=float).reshape(2)
        if np.any(~(self.length_scales > 0.0)) or not noise_std > 0.0:
            raise ValueError("length scales and noise_std must be positive")
        self.noise_std = float(noise_std)
        self.S = np.zeros((0, 2))
        self.Z = np.zeros(0)
        self._noise_var = np.zeros(0)
        self._L = np.zeros((0, 0))
        self._alpha = np.zeros(0)
        self._Kinv_cache: np.ndarray | None = None
        self._query_cache: tuple[Any, ...] | None = None
        self._lowrank: ProjectedPosterior | None = None
        #: while :meth:`fit` runs: ``(l_x, x x', xdot xdot', rho_v, rho_x)`` over the data, the
        #: factors of the data's covariance that its grid leaves unchanged (at the grid's l_x)
        self._fit_terms: tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self.set_amplitudes(amplitudes)

    # -- hyper-parameters and data --------------------------------------------------------
    def set_amplitudes(self, amplitudes: tuple[float, float]) -> None:
        """Set ``(a_1, a_2)`` and refactor the data, if any."""
        a1, a2 = float(amplitudes[0]), float(amplitudes[1])
        if not (a1 > 0.0 and a2 >= 0.0):
            raise ValueError(f"amplitudes must be a_1 > 0, a_2 >= 0, got {amplitudes}")
        self.amplitudes = (a1, a2)
        self._refactor()

    @property
    def n_points(self) -> int:
        """Number of data points."""
        return len(self.Z)

    def correlation(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """``g_2``'s correlation ``rho_x rho_v`` between rows of ``A`` (n, 2) and ``B`` (p, 2)."""
        return self.x_correlation(A, B) * self._rate_correlation(A, B)

    def x_correlation(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """``rho_x`` between the penetrations of rows of ``A`` (n, 2) and ``B`` (p, 2)."""
        return se_correlation(((A[:, 0:1] - B[None, :, 0]) / self.length_scales[0]) ** 2)

    def _rate_correlation(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        return se_correlation(((A[:, 1:2] - B[None, :, 1]) / self.length_scales[1]) ** 2)

    def covariance(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """Prior covariance of ``r`` between rows of ``A`` (n, 2) and ``B`` (p, 2)."""
        a1, a2 = self.amplitudes
        rate = a2 * a2 * np.outer(A[:, 1], B[:, 1]) * self._rate_correlation(A, B)
        return (a1 * a1 * np.outer(A[:, 0], B[:, 0]) + rate) * self.x_correlation(A, B)

    def set_data(self, S: np.ndarray, Z: np.ndarray, extra_noise_var: np.ndarray | None = None,
                 ) -> None:
        """Replace the data: states ``S`` (N, 2) and residual samples ``Z`` (N,) [N].

        ``extra_noise_var`` (N,) [N^2] adds per-sample noise to ``noise_std^2``: the effect of
        noise on the measured state, ``(df/dx)^2 sigma_x^2 + (df/dxdot)^2 sigma_xdot^2``
        (a noisy-input GP, McHutchon & Rasmussen 2011, with the slopes of the current mean).
        """
        S = np.asarray(S, dtype=float).reshape(-1, 2)
        Z = np.asarray(Z, dtype=float).reshape(-1)
        if len(S) != len(Z):
            raise ValueError("S and Z must have the same number of rows")
        extra = np.zeros(len(Z)) if extra_noise_var is None else np.asarray(
            extra_noise_var, dtype=float).reshape(-1)
        if len(extra) != len(Z) or np.any(~(extra >= 0.0)):
            raise ValueError("extra_noise_var must be (N,) and non-negative")
        self.S, self.Z, self._noise_var = S, Z, self.noise_std**2 + extra
        self._refactor()

    def set_targets(self, Z: np.ndarray) -> None:
        """Replace the targets only (the factor depends on the inputs alone)."""
        Z = np.asarray(Z, dtype=float).reshape(-1)
        if len(Z) != self.n_points:
            raise ValueError(f"expected {self.n_points} targets, got {len(Z)}")
        self.Z = Z
        self._alpha = cho_solve((self._L, True), Z) if len(Z) else np.zeros(0)
        self._query_cache = None

    def _refactor(self) -> None:
        n = self.n_points
        self._query_cache, self._lowrank = None, None
        if n == 0:
            self._L, self._alpha, self._Kinv_cache = np.zeros((0, 0)), np.zeros(0), None
            return
        terms = self._fit_terms
        if terms is not None and terms[0] == float(self.length_scales[0]):
            # covariance(S, S) from the grid's kept factors: the same operations, in order
            _, O1, O2, R_v, R_x = terms
            a1, a2 = self.amplitudes
            K = (a1 * a1 * O1 + a2 * a2 * O2 * R_v) * R_x + np.diag(self._noise_var)
        else:
            K = self.covariance(self.S, self.S) + np.diag(self._noise_var)
        self._L = robust_cholesky(K)
        self._alpha = cho_solve((self._L, True), self.Z)
        self._Kinv_cache = None

    def whiten(self, M: np.ndarray) -> np.ndarray:
        """``L^-1 M`` with ``L L^T = K + sigma_n^2 I`` (rows of ``M`` follow the data)."""
        return solve_triangular(self._L, M, lower=True, check_finite=False)

    @property
    def _Kinv(self) -> np.ndarray:
        """``(K + sigma_n^2 I)^-1``, formed once per factor (only queries need it)."""
        if self._Kinv_cache is None:
            n = self.n_points
            self._Kinv_cache = cho_solve((self._L, True), np.eye(n)) if n else np.zeros((0, 0))
        return self._Kinv_cache

    # -- inference ------------------------------------------------------------------------
    def predict_batch(self, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and standard deviation of ``r`` at rows of ``S`` (M, 2) [N]."""
        S = np.asarray(S, dtype=float).reshape(-1, 2)
        a1, a2 = self.amplitudes
        prior = (a1 * S[:, 0]) ** 2 + (a2 * S[:, 1]) ** 2
        if self.n_points == 0:
            return np.zeros(len(S)), np.sqrt(prior)
        Kq = self.covariance(self.S, S)  # (N, M)
        mean = Kq.T @ self._alpha
        var = prior - np.einsum("im,im->m", Kq, self._Kinv @ Kq)
        return mean, np.sqrt(np.maximum(var, 0.0))

    def slice_mean_var(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and variance of ``g_1`` at ``x_j`` for many ``x`` (M,), exactly.

        :meth:`stiffness_slice`'s ``mean[0]`` and ``var[0]``, for all of ``x`` at once.
        """
        x = np.asarray(x, dtype=float).reshape(-1)
        a1 = self.amplitudes[0]
        if self.n_points == 0:
            return np.zeros(len(x)), np.full(len(x), a1 * a1)
        dx = x[:, None] - self.S[None, :, 0]
        C = (a1 * a1 * self.S[:, 0]) * se_correlation((dx / self.length_scales[0]) ** 2)
        var = a1 * a1 - np.einsum("mi,mi->m", C @ self._Kinv, C)
        return C @ self._alpha, np.maximum(var, 0.0)

    def damping_mean_var(self, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and variance of the damping error ``g_2`` at states ``S`` (M, 2).

        ``cov(g_2(s), r(s_i)) = a_2^2 xdot_i rho_x(x, x_i) rho_v(xdot, xdot_i)``, so ``m = c^T
        alpha`` and ``v = a_2^2 - c^T K^-1 c``: what the data say about the damping, with its
        uncertainty where they cannot tell it from the stiffness (a press at constant speed).
        It is also the posterior of the rate's secant ``(r(x, xdot) - r(x, 0)) / xdot``, the
        stiffness error being the same at both rates.
        """
        S = np.asarray(S, dtype=float).reshape(-1, 2)
        a2 = self.amplitudes[1]
        if self.n_points == 0:
            return np.zeros(len(S)), np.full(len(S), a2 * a2)
        C = (a2 * a2 * self.S[:, 1])[None, :] * self.correlation(S, self.S)
        var = a2 * a2 - np.einsum("mi,mi->m", C @ self._Kinv, C)
        return C @ self._alpha, np.maximum(var, 0.0)

    def stiffness_slice(self, x: float) -> StiffnessSlice:
        """Posterior of ``g_1`` at ``x`` with its first two ``x``-derivatives.

        With ``c_i = a_1^2 rho_i x_i`` (the covariance of ``g_1(x)`` with the sample ``i``)::

            m = c^T alpha,   v = a_1^2 - c^T K^-1 c,
            v' = -2 c'^T K^-1 c,   v'' = -2 (c''^T K^-1 c + c'^T K^-1 c')

        and ``rho_i' = -rho_i (x - x_i) / l_x^2``, ``rho_i'' = rho_i ((x - x_i)^2 / l_x^4 - 1 /
        l_x^2)``.
        """
        a1 = self.amplitudes[0]
        if self.n_points == 0:
            return StiffnessSlice(np.zeros(3), np.array([a1 * a1, 0.0, 0.0]))
        lx = float(self.length_scales[0])
        dx = x - self.S[:, 0]
        rho = se_correlation((dx / lx) ** 2)
        w = a1 * a1 * self.S[:, 0]
        c0 = w * rho
        c1 = c0 * (-dx / lx**2)
        c2 = c0 * (dx * dx / lx**4 - 1.0 / lx**2)
        C = np.column_stack([c0, c1, c2])  # (N, 3)
        mean = C.T @ self._alpha
        KC = self._Kinv @ C[:, :2]
        v0 = a1 * a1 - float(c0 @ KC[:, 0])
        v1 = -2.0 * float(c1 @ KC[:, 0])
        v2 = -2.0 * (float(c2 @ KC[:, 0]) + float(c1 @ KC[:, 1]))
        return StiffnessSlice(mean, np.array([max(v0, 0.0), v1, v2]))

    @property
    def lowrank(self) -> ProjectedPosterior:
        """The projected posterior of the current data (:mod:`robot_safety.gp.lowrank`)."""
        if self._lowrank is None:
            self._lowrank = ProjectedPosterior(self.covariance(self.S, self.S), self._noise_var)
        return self._lowrank

    def _query_constants(self) -> tuple[Any, ...]:
        """Per-data constants and buffers of :meth:`query_values` (built after a data change).

        The covariance rows a query needs, ``c_0, c_1, c_2`` (the stiffness slice at ``x_s =
        max(x, 0)`` and its ``x``-derivatives) and ``k`` (the full state ``(x, xdot)``), are
        correlations times polynomials. The three correlations' exponents (``rho_x`` at ``x_s``
        and at ``x``, ``rho_v`` at ``xdot``) are ``phi Me`` with ``Me = [-x_i^2 / 2 l_x^2, x_i /
        l_x^2, -xdot_i^2 / 2 l_v^2, xdot_i / l_v^2, 1]`` and ``phi``'s rows ``[1, x_s, 0, 0,
        -x_s^2 / 2 l_x^2]``, ``[1, x, 0, 0, -x^2 / 2 l_x^2]`` and ``[0, 0, 1, xdot, -xdot^2 / 2
        l_v^2]``. With ``w_i = a_1^2 x_i``, ``X_l = x_i / l_x^2`` and ``t = x_s / l_x^2`` the
        slice's polynomials are ``T Wm`` with ``Wm = [w, w X_l, w X_l^2]`` and ``T``'s rows
        ``[1, 0, 0]``, ``[-t, 1, 0]``, ``[t^2 - 1 / l_x^2, -2 t, 1]``: so ``c_0 = w rho_0``,
        ``c_1 = w (X_l - t) rho_0``, ``c_2 = w ((X_l - t)^2 - 1 / l_x^2) rho_0``; and ``k = (x
        w + xdot a_2^2 xdot_i rho_v) rho_x``. ``FA`` is the projected posterior's factor with
        the weights ``alpha`` as one more column.
        """
        if self._query_cache is None:
            n = self.n_points
            a1, a2 = self.amplitudes
            lx, lv = (float(v) for v in self.length_scales)
            X, V = self.S[:, 0], self.S[:, 1]
            Xl = X / lx**2
            Me = np.ascontiguousarray(np.vstack([-0.5 * (X / lx) ** 2, Xl, -0.5 * (V / lv) ** 2,
                                                 V / lv**2, np.ones(n)]))
            w = a1 * a1 * X
            Wm = np.ascontiguousarray(np.vstack([w, w * Xl, w * Xl * Xl]))
            wv = a2 * a2 * V
            FA = np.hstack([self.lowrank.factor, self._alpha[:, None]])  # projections | mean
            phi = np.zeros((3, 5))
            phi[:2, 0] = 1.0
            phi[2, 2] = 1.0
            T = np.zeros((3, 3))
            T[0, 0] = T[1, 1] = T[2, 2] = 1.0
            E, Pb = np.empty((3, n)), np.empty((4, n))
            self._query_cache = (Me, Wm, w, wv, FA, 1.0 / lx**2, 1.0 / lv**2, a1 * a1, a2 * a2,
                                 phi, phi.reshape(-1), T, T.reshape(-1), E, E[0], E[1], E[2],
                                 Pb, Pb[:3], Pb[3])
        return self._query_cache

    def query(self, x: float, xdot: float, exact: bool = False,
              ) -> tuple[StiffnessSlice, float, float]:
        """One control step's posterior: :meth:`query_values` as a slice and two floats.

        Returns :meth:`stiffness_slice` at ``max(x, 0)`` and the residual's mean and standard
        deviation at ``(x, xdot)``. The means are exact. By default the variances are the
        projected posterior's (:mod:`robot_safety.gp.lowrank`: never below the exact ones,
        above them by a bounded, negligible amount), the variance's derivatives from the same
        matrix so that they are those of one smooth function; ``exact=True`` uses the full
        inverse (the reference of the tests).
        """
        m0, m1, m2, v0, v1, v2, mu, sd = self.query_values(x, xdot, exact)
        return StiffnessSlice(np.array([m0, m1, m2]), np.array([v0, v1, v2])), mu, sd

    def query_values(self, x: float, xdot: float, exact: bool = False,
                     ) -> tuple[float, float, float, float, float, float, float, float]:
        """:meth:`query` in plain floats (the filter's hot path).

        Returns ``(m, m', m'', v, v', v'')`` of the stiffness slice at ``max(x, 0)`` and the
        residual's mean and standard deviation at ``(x, xdot)``. Three exponents per point
        (one (3, 5) x (5, N) product), the slice's polynomials (one (3, 3) x (3, N) product),
        their products, and one (4, N) x (N, r + 1) product with the factor for the projections
        and the exact means; see :meth:`_query_constants`.
        """
        if self.n_points == 0:
            a1, a2 = self.amplitudes
            return (0.0, 0.0, 0.0, a1 * a1, 0.0, 0.0, 0.0,
                    math.sqrt((a1 * x) ** 2 + (a2 * xdot) ** 2))
        (Me, Wm, w, wv, FA, il2, iv2, a1s, a2s, phi, a, T, b, E, E0, E1, E2, Pb, P3, Pk,
         ) = self._query_constants()
        xs = x if x > 0.0 else 0.0
        t = xs * il2
        a[1], a[4] = xs, -0.5 * xs * xs * il2  # phi: rho_x at the slice ...
        a[6], a[9] = x, -0.5 * x * x * il2  # ... rho_x at the state ...
        a[13], a[14] = xdot, -0.5 * xdot * xdot * iv2  # ... rho_v at the rate
        b[3], b[6], b[7] = -t, t * t - il2, -2.0 * t  # T: the slice's polynomials
        np.dot(phi, Me, out=E)
        np.maximum(E, -0.5 * _D2_CUTOFF, out=E)  # far points: 1e-30, not subnormal
        np.exp(E, out=E)
        np.dot(T, Wm, out=P3)
        np.multiply(P3, E0, out=P3)
        np.multiply(wv, E2, out=Pk)
        Pk *= xdot
        Pk += x * w
        Pk *= E1  # Pb: the rows c_0, c_1, c_2 and k
        if exact:
            m = (Pb @ self._alpha).tolist()  # exact means: c_0, c_1, c_2, k . alpha
            g = (Pb @ (self._Kinv @ Pb.T)).ravel().tolist()
        else:
            PA = Pb.dot(FA)  # (4, r + 1): the projections, and the exact means in the last column
            m = PA[:, -1].tolist()
            P = PA[:, :-1]
            g = P.dot(P.T).ravel().tolist()
        v0 = a1s - g[0]  # g: the 4x4 Gram matrix, row-major
        var = a1s * x * x + a2s * xdot * xdot - g[15]
        return (m[0], m[1], m[2], v0 if v0 > 0.0 else 0.0, -2.0 * g[4], -2.0 * (g[8] + g[5]),
                m[3], math.sqrt(var) if var > 0.0 else 0.0)

    # -- hyper-parameter fitting ----------------------------------------------------------
    def log_marginal_likelihood(self) -> float:
        """``log p(z | S)`` of the current data and hyper-parameters."""
        return gaussian_log_likelihood(self.Z, self._alpha, self._L)

    def fit(self, F: np.ndarray, base_amplitudes: tuple[float, float],
            base_length_scales: np.ndarray, grid: FitGrid, theta: np.ndarray,
            box: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """Maximise the marginal likelihood over a grid of hyper-parameters (and the trend).

        The data are forces ``F`` (N,) at the GP's states; the residual is ``F + S theta``.
        Over every amplitude pair ``base_amplitudes * (f_1, f_2)`` and ``x`` length scale
        ``base_length_scales[0] * f_l`` of ``grid`` the likelihood is evaluated; with a ``box``
        the trend is, for each, its generalised least-squares value within the box
        (``min |L^-1 (F + S theta)|``: the maximum-likelihood trend for that covariance, the GP
        with explicit basis functions of Rasmussen & Williams §2.7), otherwise ``theta`` stays.
        The best setting is kept.

        Returns:
            The trend ``theta`` (2,) of the best setting.
        """
        F = np.asarray(F, dtype=float).reshape(-1)
        theta = np.asarray(theta, dtype=float).copy()
        base_ls = np.asarray(base_length_scales, dtype=float)
        if self.n_points == 0:
            self.length_scales = base_ls.copy()
            self.set_amplitudes(base_amplitudes)
            return theta
        best = (base_amplitudes, base_ls, theta)
        best_lml = -math.inf
        S = self.S
        # the products and the rate's correlation are the same over the grid, rho_x over each
        # length scale: kept, the grid's covariances are the same floats in a third of the time
        O1, O2 = np.outer(S[:, 0], S[:, 0]), np.outer(S[:, 1], S[:, 1])
        R_v: np.ndarray | None = None  # at the grid's rate length scale, base_ls[1]
        try:
            for fl in grid.length_x:
                self.length_scales = np.array([base_ls[0] * fl, base_ls[1]])
                if R_v is None:
                    R_v = self._rate_correlation(S, S)
                self._fit_terms = (float(self.length_scales[0]), O1, O2, R_v,
                                   self.x_correlation(S, S))
                for f1 in grid.amplitude_1:
                    for f2 in grid.amplitude_2:
                        self.set_amplitudes((base_amplitudes[0] * f1, base_amplitudes[1] * f2))
                        th = theta
                        if box is not None:
                            th = box_least_squares(self.whiten(self.S), -self.whiten(F),
                                                   box[0], box[1])
                        self.set_targets(F + self.S @ th)
                        lml = self.log_marginal_likelihood()
                        if lml > best_lml:
                            best, best_lml = (self.amplitudes, self.length_scales.copy(), th), lml
        finally:
            self._fit_terms = None
        self.length_scales = best[1]
        self.set_amplitudes(best[0])
        self.set_targets(F + self.S @ best[2])
        return best[2]

    def greedy_select(self, S: np.ndarray, budget: int) -> list[int]:
        """Indices of up to ``budget`` rows of ``S`` (M, 2), each of largest posterior variance.

        Greedy maximum-variance design (:mod:`robot_safety.gp.greedy`): each pick sees the data
        and the earlier picks.
        """
        S = np.asarray(S, dtype=float).reshape(-1, 2)
        if budget <= 0 or len(S) == 0:
            return []
        a1, a2 = self.amplitudes
        var = (a1 * S[:, 0]) ** 2 + (a2 * S[:, 1]) ** 2
        Kq: np.ndarray | None = None
        W = np.zeros((0, 0))
        if self.n_points:
            Kq = self.covariance(self.S, S)
            W = self._Kinv @ Kq
            var = var - np.einsum("im,im->m", Kq, W)

        def column(j: int) -> np.ndarray:
            col = self.covariance(S, S[j:j + 1])[:, 0]
            return col if Kq is None else col - Kq.T @ W[:, j]

        noise2 = self.noise_std**2
        return greedy_max_variance(var, column, noise2, budget, 1e-6 * noise2)
