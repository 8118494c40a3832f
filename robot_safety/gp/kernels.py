"""Squared-exponential kernel and the affine-dot-product (ADP) compound kernel (paper eq. 16)."""

from __future__ import annotations

import numpy as np

_D2_CUTOFF = -2.0 * np.log(1e-30)  # exp(-d2 / 2) < 1e-30 beyond this


def se_correlation(d2: np.ndarray) -> np.ndarray:
    """``exp(-d2 / 2)`` of scaled squared distances, with correlations below 1e-30 set to 0.

    Those change nothing numerically, but left in they seed subnormal floats in the Cholesky
    factor and its triangular solves, which the FPU handles ~100x slower.
    """
    r = np.exp(-0.5 * np.clip(d2, 0.0, None))
    r[d2 > _D2_CUTOFF] = 0.0
    return r


class SquaredExponential:
    """``k(s, s') = sigma_f^2 exp(-0.5 |(s - s') / l|^2)``.

    Args:
        length_scales: per-dimension length scales ``l``, shape (d,).
        amplitude: standard deviation ``sigma_f``.
    """

    def __init__(self, length_scales: np.ndarray, amplitude: float) -> None:
        self.length_scales = np.asarray(length_scales, dtype=float)
        if np.any(self.length_scales <= 0.0) or amplitude <= 0.0:
            raise ValueError("length scales and amplitude must be positive")
        self.amplitude = float(amplitude)

    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Kernel matrix between rows of ``a`` (n, d) and ``b`` (p, d), shape (n, p)."""
        sa = np.atleast_2d(a) / self.length_scales
        sb = np.atleast_2d(b) / self.length_scales
        d2 = (np.sum(sa * sa, 1)[:, None] + np.sum(sb * sb, 1)[None, :] - 2.0 * sa @ sb.T)
        return self.amplitude**2 * se_correlation(d2)

    def diag_value(self) -> float:
        """``k(s, s)`` (stationary)."""
        return self.amplitude**2


class ADPKernel:
    """ADP compound kernel for a scalar input (``m = 1``), eq. (16).

    ::

        k_c((s, u), (s', u')) = y^T diag(k_1(s, s'), k_2(s, s')) y' = k_1(s, s') + u u' k_2(s, s')

    with ``y = [1, u]``. A function ``Delta(s, u) = phi_1(s) + phi_2(s) u`` with ``phi_i`` in the
    RKHS of ``k_i`` lies in the RKHS of ``k_c``.
    """

    def __init__(self, k1: SquaredExponential, k2: SquaredExponential) -> None:
        self.k1, self.k2 = k1, k2

    def gram(self, s: np.ndarray, u: np.ndarray, s2: np.ndarray | None = None,
             u2: np.ndarray | None = None) -> np.ndarray:
        """Compound Gram matrix ``K_c``, shape (n, p); (n, n) without a second set."""
        if s2 is None:
            s2, u2 = s, u
        elif u2 is None:
            raise ValueError("gram: give the second set's inputs u2 together with s2")
        return self.k1(s, s2) + np.outer(u, u2) * self.k2(s, s2)
