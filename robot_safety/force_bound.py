"""A high-probability lower bound of the TRUE contact force and its higher-order barrier.

The certified formulation (``filter.barrier = "force_bound"``; beyond the paper, which puts its
barrier on the model force). The contact force is a Kelvin-Voigt trend plus a GP residual
(:mod:`robot_safety.gp.varying`)::

    f_c(x, xdot) = -theta^T [x, xdot] + x g_1(s) + xdot g_2(s)

On the static slice ``xdot = 0`` the posterior gives, with probability ``1 - delta`` for the
``beta`` of that level, the upper confidence bound of the secant stiffness and the lower bound
of the static force::

    kappa(x) = k - m_1(x) + beta sqrt(v_1(x) + floor^2),     l(x) = -x kappa(x)   (x > 0)

extended linearly (``C^1``) for ``x <= 0``. The barrier ``h_0(x) = l(x) - f_limit`` has relative
degree two in the commanded force, so the filter enforces the exponential CBF

    psi = h_0 + h_0'(x) xdot / alpha_1,        psi_dot + alpha_2 psi >= 0,

which keeps ``psi >= 0`` and hence ``h_0 >= 0`` (``h_0(t) >= 0`` by comparison with
``h_0_dot >= -alpha_1 h_0``). The TRUE force then satisfies ``f_c >= f_limit`` whenever the bound
holds on the static slice and the surface's damping is passive and no larger than
``|h_0'(x)| / alpha_1`` (for ``xdot > 0``: ``f_c >= l(x) - b(x) xdot >= f_limit + (|h_0'| /
alpha_1 - b) xdot``; for ``xdot <= 0`` damping only helps). ``docs/method.md`` §10 derives it and
names the assumptions a scenario may break.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robot_safety.gp.varying import StiffnessSlice, VaryingCoefficientGP


@dataclass(frozen=True)
class StaticBound:
    """Lower bound of the static force and its derivatives at one penetration.

    Attributes:
        value: ``l(x)`` [N] (``<= 0`` in contact).
        dl: ``l'(x)`` [N/m].
        ddl: ``l''(x)`` [N/m^2].
        kappa: the stiffness upper bound ``kappa(x)`` [N/m] (``-l / x`` in contact).
    """

    value: float
    dl: float
    ddl: float
    kappa: float


class ForceLowerBound:
    """``l(x) = -x kappa(x)``: a Kelvin-Voigt trend plus the GP residual's confidence bound.

    Args:
        theta: trend parameters ``[k, b]`` [N/m, N s/m], shape (2,).
        gp: the residual GP (data are residuals against ``theta``).
        beta: confidence scale of the bound.
        stiffness_floor: floor of the stiffness error's posterior std [N/m] (keeps the bound's
            width from collapsing to the noise level between samples: the posterior is only as
            right as the GP's model of the residual).

    Raises:
        ValueError: a negative ``beta`` or floor.
    """

    def __init__(self, theta: np.ndarray, gp: VaryingCoefficientGP, beta: float,
                 stiffness_floor: float) -> None:
        if beta < 0.0 or stiffness_floor < 0.0:
            raise ValueError(f"beta and stiffness_floor must be >= 0, got {beta}, "
                             f"{stiffness_floor}")
        self.theta = np.asarray(theta, dtype=float).copy()
        self.gp, self.beta, self.floor2 = gp, float(beta), float(stiffness_floor) ** 2

    def residual_targets(self, S: np.ndarray, F: np.ndarray) -> np.ndarray:
        """Residual samples ``f + theta^T [x, xdot]`` of forces ``F`` (N,) at states ``S``."""
        return np.asarray(F, float) + np.asarray(S, float).reshape(-1, 2) @ self.theta

    def kappa_terms(self, x: float, sl: StiffnessSlice | None = None,
                    ) -> tuple[float, float, float]:
        """``kappa(x)`` and its first two derivatives (evaluated at ``max(x, 0)``).

        ``sl``: the GP's stiffness slice at ``max(x, 0)`` if already computed.
        """
        if sl is None:
            sl = self.gp.stiffness_slice(max(x, 0.0))
        m, v = sl.mean.tolist(), sl.var.tolist()
        return self.kappa_values(m[0], m[1], m[2], v[0], v[1], v[2])

    def kappa_values(self, m0: float, m1: float, m2: float, v0: float, v1: float, v2: float,
                     ) -> tuple[float, float, float]:
        """``kappa`` and its derivatives from the slice's mean and variance terms (floats)."""
        sd = math.sqrt(v0 + self.floor2)
        dsd = v1 / (2.0 * sd)
        ddsd = (0.5 * v2 - dsd * dsd) / sd
        b = self.beta
        return float(self.theta[0]) - m0 + b * sd, -m1 + b * dsd, -m2 + b * ddsd

    def static_value_at(self, x: np.ndarray) -> np.ndarray:
        """``l(x)`` at many penetrations ``x`` (M,) at once: :meth:`static`'s ``value``."""
        x = np.asarray(x, dtype=float).reshape(-1)
        m0, v0 = self.gp.slice_mean_var(np.maximum(x, 0.0))
        kappa = float(self.theta[0]) - m0 + self.beta * np.sqrt(v0 + self.floor2)
        return -x * kappa

    def static(self, x: float, sl: StiffnessSlice | None = None) -> StaticBound:
        """``l``, ``l'``, ``l''`` at penetration ``x``; linear for ``x <= 0`` (``C^1`` at 0)."""
        return StaticBound(*static_values(x, *self.kappa_terms(x, sl)))

    def at_state(self, x: float, xdot: float, mu: float, sd: float) -> float:
        """:meth:`at_states` at one state ``(x, xdot)`` from the residual's ``mu`` and ``sd``."""
        if not x > 0.0:
            return 0.0
        th = self.theta
        out = (-(float(th[0]) * x + float(th[1]) * xdot) + mu
               - self.beta * math.sqrt(sd * sd + self.floor2 * x * x))
        return out if out < 0.0 else 0.0

    def at_states(self, S: np.ndarray, posterior: tuple[np.ndarray, np.ndarray] | None = None,
                  ) -> np.ndarray:
        """Lower bound of the force at full states ``S`` (M, 2) [N]; 0 out of contact.

        ``posterior``: the residual GP's ``(mean, std)`` at ``S`` if already computed.
        """
        S = np.asarray(S, dtype=float).reshape(-1, 2)
        mu, sd = self.gp.predict_batch(S) if posterior is None else posterior
        sd = np.sqrt(sd * sd + self.floor2 * S[:, 0] ** 2)
        out = -(S @ self.theta) + mu - self.beta * sd
        return np.where(S[:, 0] > 0.0, np.minimum(out, 0.0), 0.0)


def static_values(x: float, kap: float, dkap: float, ddkap: float,
                  ) -> tuple[float, float, float, float]:
    """``(l, l', l'', kappa)`` at ``x`` from ``kappa`` and its derivatives (at ``max(x, 0)``)."""
    if x <= 0.0:
        return -x * kap, -kap, 0.0, kap
    return -x * kap, -kap - x * dkap, -2.0 * dkap - x * ddkap, kap


@dataclass(frozen=True)
class HOCBFTerms:
    """Exponential-CBF terms of ``h_0 = l(x) - f_limit`` at one state.

    Attributes:
        h0: ``h_0`` [N].
        dh0: ``h_0'(x)`` [N/m].
        ddh0: ``h_0''(x)`` [N/m^2].
        psi: ``h_0 + h_0' xdot / alpha_1`` [N].
    """

    h0: float
    dh0: float
    ddh0: float
    psi: float


def hocbf_terms(bound: StaticBound, xdot: float, f_limit: float, alpha1: float) -> HOCBFTerms:
    """The barrier ``h_0 = l - f_limit`` and ``psi`` at rate ``xdot`` [m/s]."""
    h0 = bound.value - f_limit
    return HOCBFTerms(h0, bound.dl, bound.ddl, h0 + bound.dl * xdot / alpha1)
