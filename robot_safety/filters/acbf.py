"""Adaptive CBF (Taylor & Ames 2020): ``lambda`` (eq. 12) and update law (26), as a QP."""

from __future__ import annotations

import numpy as np

from robot_safety.adaptation import ParameterEstimator
from robot_safety.barrier import BarrierTerms, ContactForceBarrier
from robot_safety.filters.base import BarrierFilter


class ACBF(BarrierFilter):
    """``dh/ds (f + F lambda + g u) + alpha_a h >= 0`` with ``theta_hat`` adapted by (26).

    Taylor & Ames' aCBF condition has no class-K term (``alpha_a = 0``, ``filter.acbf_alpha``):
    without a bound on the parameter error the composite barrier ``h - 0.5 theta~^T Gamma^-1
    theta~`` can only be kept non-decreasing. A positive ``acbf_alpha`` is offered as the
    common heuristic variant (no guarantee).
    """

    name = "acbf"

    def __init__(self, barrier: ContactForceBarrier, estimator: ParameterEstimator,
                 alpha: float, u_min: float, u_max: float, solver: str = "auto") -> None:
        super().__init__(barrier, estimator.theta0, alpha, u_min, u_max, solver)
        self.estimator = estimator

    @property
    def theta_hat(self) -> np.ndarray:
        """The adapted estimate."""
        return self.estimator.theta

    def lam(self, terms: BarrierTerms) -> np.ndarray:
        """``theta_hat - Gamma (dh/dtheta)^T`` (eq. 12)."""
        return self.estimator.lam(terms.dh_dtheta)

    def after_step(self, dt: float) -> None:
        """Update law (26) at the state of the step just taken, then projection."""
        if self._terms is not None:
            self.estimator.update(self._terms.lF, dt)

    def stats(self) -> dict[str, object]:
        """Final estimate and the parameter box."""
        return {"theta_hat_final": self.estimator.theta.tolist(),
                "vartheta": self.estimator.vartheta.tolist()}
