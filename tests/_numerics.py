"""Round-off bounds the numerical tests compare two computations against.

A tolerance read off the last run's digits holds on one CPU and one BLAS; these hold on any.
They are the classical bounds of Higham, *Accuracy and Stability of Numerical Algorithms* (2nd
ed., SIAM 2002), with the unit round-off ``u = 2^-53``:

- a sum of ``n`` products, in any order (a BLAS kernel's blocking, a fused matrix product, a
  different thread count), is within ``gamma_n |a|^T |b|`` of the exact sum, ``gamma_n = n u /
  (1 - n u)`` (his eq. 3.5): two evaluations in two orders differ by at most twice that. The
  scale is ``|a|^T |b|``, the magnitude of the terms summed, not the size of the sum.
- a GP variance ``k** - c^T K^-1 c`` sums terms whose magnitude ``|c|^T |K^-1| |c|`` exceeds
  the result by about the condition number of ``K`` (1e5-1e7 in these tests): the rigorous
  ``gamma_n`` bound then approaches the variance itself. Rounding errors of independent signs
  grow like ``sqrt(n) u`` instead (Higham §3.1, his rule of thumb; observed here 100-1000x
  below it), so such forms are compared at ``4 sqrt(2 n) u |c|^T |K^-1| |c|`` (two nested sums,
  two paths), a statistical bound, and named so where it is used.

The helpers for :class:`~robot_safety.gp.varying.VaryingCoefficientGP` give the covariance rows
a step query sums against the data, their magnitudes and a bound of the difference between two
code paths' values of them (the fused step query and the direct slice or batch formulas compute
the correlations' exponents, sums of a few terms of total size ``T_i``, in different
arrangements).
"""

from __future__ import annotations

import math

import numpy as np

#: Unit round-off of IEEE double precision.
U = 2.0**-53


def gamma(n: int) -> float:
    """Higham's ``gamma_n = n u / (1 - n u)``."""
    return n * U / (1.0 - n * U)


def two_orders(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Largest difference of two evaluation orders of ``A @ b``: ``2 gamma_n |A| |b|``."""
    A, b = np.asarray(A, dtype=float), np.asarray(b, dtype=float)
    return 2.0 * gamma(b.shape[0]) * (np.abs(A) @ np.abs(b))


def vc_rows(gp, x: float, xdot: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rows a step query of ``gp`` sums against the data, with magnitudes and errors.

    The rows are ``c_0, c_1, c_2`` (the stiffness slice at ``x_s = max(x, 0)`` and its
    ``x``-derivatives) and ``k`` (the state ``(x, xdot)``), as in
    :meth:`VaryingCoefficientGP._query_constants`.

    Returns:
        ``C`` (4, N) the rows; ``M`` (4, N) bounds of their entries by the magnitudes of the
        terms they are built from (``|c_1| <= |c_0| (|x_i| + x_s) / l_x^2``, ...); ``E`` (4, N)
        a bound of the difference of two paths' values of each entry: each path computes an
        exponent, a sum of terms of total size ``T_i``, with absolute error at most
        ``(gamma_4 + 3 u) T_i``, and the polynomial factor within ``6 u`` of its magnitude; the
        fused path clips exponents below ``log 1e-30`` where the direct one sets the correlation
        to 0 (``1e-30`` of the magnitude).
    """
    a1, a2 = gp.amplitudes
    lx, lv = (float(v) for v in gp.length_scales)
    X, V = gp.S[:, 0], gp.S[:, 1]
    xs = max(x, 0.0)
    il2 = 1.0 / lx**2
    t, Xl = xs * il2, X * il2
    rho0 = np.exp(-0.5 * ((xs - X) / lx) ** 2)
    rho_x = np.exp(-0.5 * ((x - X) / lx) ** 2)
    rho_v = np.exp(-0.5 * ((xdot - V) / lv) ** 2)
    w = a1 * a1 * X
    c0 = w * rho0
    C = np.vstack([c0, c0 * (Xl - t), c0 * ((Xl - t) ** 2 - il2),
                   (a1 * a1 * x * X + a2 * a2 * xdot * V * rho_v) * rho_x])
    poly = np.vstack([np.abs(w), np.abs(w) * (np.abs(Xl) + t),
                      np.abs(w) * ((np.abs(Xl) + t) ** 2 + il2),
                      (np.abs(a1 * a1 * x * X) + np.abs(a2 * a2 * xdot * V) * rho_v)])
    M = poly * np.vstack([rho0, rho0, rho0, rho_x])
    half_x = 0.5 * (X / lx) ** 2
    T0 = half_x + np.abs(xs * Xl) + 0.5 * xs * xs * il2
    Tx = half_x + np.abs(x * Xl) + 0.5 * x * x * il2
    Tv = 0.5 * (V / lv) ** 2 + np.abs(xdot * V / lv**2) + 0.5 * (xdot / lv) ** 2
    # k's second term carries the errors of both exponents
    rel = 2.0 * (gamma(4) + 3.0 * U) * np.vstack([T0, T0, T0, Tx + Tv]) + 12.0 * U
    return C, M, rel * M + 1e-30 * poly


def mean_tolerance(gp, M: np.ndarray, E: np.ndarray) -> np.ndarray:
    """Rigorous bound of the difference of two paths' means ``rows @ alpha``."""
    alpha = np.abs(gp._alpha)
    return E @ alpha + two_orders(M, alpha)


def form_tolerance(Kinv: np.ndarray, C: np.ndarray, M: np.ndarray, E: np.ndarray,
                   a: int, b: int) -> float:
    """Bound of the difference of two paths' ``row_a^T K^-1 row_b`` with the same ``K^-1``.

    The rows' differences to first order, ``|E_a|^T |K^-1 c_b| + |K^-1 c_a|^T |E_b|``
    (rigorous), plus the statistical ``4 sqrt(2 n) u |c_a|^T |K^-1| |c_b|`` of the sums.
    """
    n = Kinv.shape[0]
    first = E[a] @ np.abs(Kinv @ C[b]) + np.abs(Kinv @ C[a]) @ E[b]
    return float(first + 4.0 * math.sqrt(2 * n) * U * (M[a] @ np.abs(Kinv) @ M[b]))
