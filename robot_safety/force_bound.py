"""A high-probability lower bound of the TRUE contact force and its higher-order barrier.

The certified formulation (``filter.barrier = "force_bound"``; beyond the paper, which puts its
barrier on the model force). The contact force is a Kelvin-Voigt trend plus a GP residual
(:mod:`robot_safety.gp.varying`)::

    f_c(x, xdot) = -theta^T [x, xdot] + x g_1(x) + xdot g_2(x, xdot)

On the static slice ``xdot = 0`` the posterior gives, with probability ``1 - delta`` for the
``beta`` of that level, the lower bound of the static force::

    l(x) = -x (k - m_1(x)) - beta s(x),     s(x)^2 = x^2 v_1(x) + floors   (x > 0)

extended linearly (``C^1``) for ``x <= 0`` (:class:`ForceLowerBound`). The barrier
``h_0(x) = l(x) - f_limit`` has relative degree two in the commanded force, so the filter
enforces the exponential CBF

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
        kappa: the secant stiffness of the bound, ``-l / x`` in contact and ``-l'(0)`` at or
            out of contact [N/m].
    """

    value: float
    dl: float
    ddl: float
    kappa: float


class ForceLowerBound:
    """``l(x) = -x (k - m(x)) - beta s(x)``: a Kelvin-Voigt trend plus the GP's confidence bound.

    ``m, v`` are the posterior mean and variance of the stiffness error ``g_1(x, 0)``; the
    bound's width is::

        s(x)^2 = x^2 (v(x) + floor_k^2) + F^2 x^2 / (x^2 + c^2)

    with ``floor_k`` a stiffness floor [N/m] and ``F`` a force floor [N] reached beyond ``c``
    (smoothly: zero at the contact point, where the force surely is): the GP is only as right
    as its model of the residual, so between samples the width does not collapse to the
    posterior's. For ``x <= 0`` the bound is continued linearly (``C^1``).

    Args:
        theta: trend parameters ``[k, b]`` [N/m, N s/m], shape (2,).
        gp: the residual GP (data are residuals against ``theta``).
        beta: confidence scale of the bound.
        stiffness_floor: ``floor_k`` [N/m].
        force_floor: ``F`` [N].
        force_floor_depth: ``c`` [m].

    Raises:
        ValueError: a negative ``beta`` or floor, or a non-positive depth.
    """

    def __init__(self, theta: np.ndarray, gp: VaryingCoefficientGP, beta: float,
                 stiffness_floor: float, force_floor: float = 0.0,
                 force_floor_depth: float = 1e-3) -> None:
        if (beta < 0.0 or stiffness_floor < 0.0 or force_floor < 0.0
                or not force_floor_depth > 0.0):
            raise ValueError(f"beta, stiffness_floor and force_floor must be >= 0 and "
                             f"force_floor_depth > 0, got {beta}, {stiffness_floor}, "
                             f"{force_floor}, {force_floor_depth}")
        self.theta = np.asarray(theta, dtype=float).copy()
        self.gp, self.beta, self.floor2 = gp, float(beta), float(stiffness_floor) ** 2
        self.force_floor2 = float(force_floor) ** 2
        self.c2 = float(force_floor_depth) ** 2

    def set_floor_depth(self, depth: float) -> None:
        """Set ``c`` [m], the penetration over which the force floor sets in."""
        if not depth > 0.0:
            raise ValueError(f"force_floor_depth must be > 0, got {depth}")
        self.c2 = float(depth) ** 2

    def residual_targets(self, S: np.ndarray, F: np.ndarray) -> np.ndarray:
        """Residual samples ``f + theta^T [x, xdot]`` of forces ``F`` (N,) at states ``S``."""
        return np.asarray(F, float) + np.asarray(S, float).reshape(-1, 2) @ self.theta

    def _floor_force2(self, x: float) -> tuple[float, float, float]:
        """``q(x) = F^2 x^2 / (x^2 + c^2)`` and its first two derivatives."""
        F2, c2 = self.force_floor2, self.c2
        if F2 == 0.0:
            return 0.0, 0.0, 0.0
        d = x * x + c2
        return (F2 * x * x / d, 2.0 * F2 * x * c2 / (d * d),
                2.0 * F2 * c2 * (c2 - 3.0 * x * x) / (d * d * d))

    def values(self, x: float, m0: float, m1: float, m2: float, v0: float, v1: float,
               v2: float) -> tuple[float, float, float]:
        """``(l, l', l'')`` at ``x`` from the stiffness slice at ``max(x, 0)`` (floats).

        The mean stiffness ``k - m`` is at least 0: a GP whose mean would make the surface
        pull (beyond a kink it cannot represent) gives a mean force of 0 there, which only
        lowers the bound.

        ``m0, m1, m2`` are the mean of ``g_1`` and its derivatives, ``v0, v1, v2`` its variance
        and derivatives, as :meth:`VaryingCoefficientGP.query_values` returns them. With
        ``a = k - m``, ``w = v + floor_k^2`` and ``s^2 = x^2 w + q``::

            l = -x a - beta s,   l' = -a + x m' - beta s',   l'' = 2 m' + x m'' - beta s''
            s' = (s^2)' / 2s,    s'' = ((s^2)'' / 2 - s'^2) / s
        """
        b, k = self.beta, float(self.theta[0])
        if m0 > k:  # a mean that pulls is no surface's: the mean force is 0 there
            m0, m1, m2 = k, 0.0, 0.0
        w0 = v0 + self.floor2
        if x <= 1e-12:  # the linear continuation, with the slope at the contact point
            slope = -(k - m0) - b * math.sqrt(w0 + self.force_floor2 / self.c2)
            return slope * x, slope, 0.0
        q0, q1, q2 = self._floor_force2(x)
        s = math.sqrt(x * x * w0 + q0)
        ds = (2.0 * x * w0 + x * x * v1 + q1) / (2.0 * s)
        dds = (0.5 * (2.0 * w0 + 4.0 * x * v1 + x * x * v2 + q2) - ds * ds) / s
        return (-x * (k - m0) - b * s, -(k - m0) + x * m1 - b * ds,
                2.0 * m1 + x * m2 - b * dds)

    def static(self, x: float, sl: StiffnessSlice | None = None) -> StaticBound:
        """``l``, ``l'``, ``l''`` at penetration ``x``; linear for ``x <= 0`` (``C^1`` at 0).

        ``sl``: the GP's stiffness slice at ``max(x, 0)`` if already computed.
        """
        if sl is None:
            sl = self.gp.stiffness_slice(max(x, 0.0))
        m, v = sl.mean.tolist(), sl.var.tolist()
        value, dl, ddl = self.values(x, m[0], m[1], m[2], v[0], v[1], v[2])
        return StaticBound(value, dl, ddl, -value / x if x > 1e-12 else -dl)

    def static_value_at(self, x: np.ndarray) -> np.ndarray:
        """``l(x)`` at many penetrations ``x`` (M,) at once: :meth:`static`'s ``value``."""
        x = np.asarray(x, dtype=float).reshape(-1)
        xp = np.maximum(x, 0.0)
        m0, v0 = self.gp.slice_mean_var(xp)
        k, b = float(self.theta[0]), self.beta
        m0 = np.minimum(m0, k)  # a mean that pulls is no surface's (see values())
        w0 = v0 + self.floor2
        q = self.force_floor2 * xp * xp / (xp * xp + self.c2)
        inside = -x * (k - m0) - b * np.sqrt(x * x * w0 + q)
        outside = -x * ((k - m0) + b * np.sqrt(w0 + self.force_floor2 / self.c2))
        return np.where(x > 1e-12, inside, outside)

    def width(self, x: float, sd: float) -> float:
        """The full-state bound's std [N]: the residual's ``sd`` with both floors (``x > 0``)."""
        return math.sqrt(sd * sd + self.floor2 * x * x + self._floor_force2(x)[0])

    def at_state(self, x: float, xdot: float, mu: float, sd: float) -> float:
        """:meth:`at_states` at one state ``(x, xdot)`` from the residual's ``mu`` and ``sd``."""
        if not x > 0.0:
            return 0.0
        th = self.theta
        out = -(float(th[0]) * x + float(th[1]) * xdot) + mu - self.beta * self.width(x, sd)
        return out if out < 0.0 else 0.0

    def at_states(self, S: np.ndarray, posterior: tuple[np.ndarray, np.ndarray] | None = None,
                  ) -> np.ndarray:
        """Lower bound of the force at full states ``S`` (M, 2) [N]; 0 out of contact.

        ``posterior``: the residual GP's ``(mean, std)`` at ``S`` if already computed.
        """
        S = np.asarray(S, dtype=float).reshape(-1, 2)
        mu, sd = self.gp.predict_batch(S) if posterior is None else posterior
        xp = np.maximum(S[:, 0], 0.0)
        q = self.force_floor2 * xp * xp / (xp * xp + self.c2)
        sd = np.sqrt(sd * sd + self.floor2 * S[:, 0] ** 2 + q)
        out = -(S @ self.theta) + mu - self.beta * sd
        return np.where(S[:, 0] > 0.0, np.minimum(out, 0.0), 0.0)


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
