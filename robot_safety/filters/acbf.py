"""Adaptive CBF (Taylor & Ames 2020): ``lambda`` (eq. 12) and update law (26), as a QP."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robot_safety.adaptation import ParameterEstimator
from robot_safety.barrier import BarrierTerms, ContactForceBarrier
from robot_safety.filters.base import BarrierFilter, FilterOutput
from robot_safety.filters.registry import FilterContext, register_filter
from robot_safety.plants.base import AxisState


@dataclass(frozen=True)
class SMIDSettings:
    """Set-membership identification: tolerance [N] and period [control steps]."""

    tolerance: float
    period: int


class ACBF(BarrierFilter):
    """``dh/ds (f + F lambda + g u) + alpha_a h >= 0`` with ``theta_hat`` adapted by (26).

    Taylor & Ames' aCBF condition has no class-K term (``alpha_a = 0``, ``filter.acbf_alpha``):
    without a bound on the parameter error the composite barrier ``h - 0.5 theta~^T Gamma^-1
    theta~`` can only be kept non-decreasing. A positive ``acbf_alpha`` is offered as the
    common heuristic variant (no guarantee).
    """

    name = "acbf"
    adaptive = True

    def __init__(self, barrier: ContactForceBarrier, estimator: ParameterEstimator,
                 alpha: float, u_min: float, u_max: float, solver: str = "auto",
                 smid: SMIDSettings | None = None) -> None:
        super().__init__(barrier, estimator.theta0, alpha, u_min, u_max, solver)
        self.estimator = estimator
        self.smid = smid
        self._smid_phi: list[tuple[float, float]] = []
        self._smid_f: list[float] = []
        self.smid_updates = 0
        self.smid_rejected = 0

    @property
    def theta_hat(self) -> np.ndarray:
        """The adapted estimate."""
        return self.estimator.theta

    def lam(self, terms: BarrierTerms) -> np.ndarray:
        """``theta_hat - P Gamma (dh/dtheta)^T`` (eq. 12 with the projection's ``P``)."""
        return self.estimator.lam(terms.dh_dtheta, terms.lF)

    def solve(self, meas: AxisState, u_nom: float) -> FilterOutput:
        """Solve the QP; collect contact samples for set-membership identification."""
        if self.smid is not None and meas.x > 0.0:
            self._smid_phi.append((meas.x, meas.xdot))
            self._smid_f.append(meas.f)
        return super().solve(meas, u_nom)

    def after_step(self, dt: float) -> None:
        """Update law (26) at the state of the step just taken, then projection; SMID."""
        if self._terms is not None:
            self.estimator.update(self._terms.lF, dt)
        if self.smid is not None and len(self._smid_f) >= self.smid.period:
            ok = self.estimator.identify(np.array(self._smid_phi), np.array(self._smid_f),
                                         self.smid.tolerance)
            self.smid_updates += ok
            self.smid_rejected += not ok
            self._smid_phi.clear()
            self._smid_f.clear()

    def stats(self) -> dict[str, object]:
        """Final estimate and the parameter box."""
        out: dict[str, object] = {"theta_hat_final": self.estimator.theta.tolist(),
                                  "vartheta": self.estimator.vartheta.tolist()}
        if self.smid is not None:
            out.update({"smid_updates": self.smid_updates,
                        "smid_rejected_batches": self.smid_rejected,
                        "theta_box_final": [self.estimator.theta_min.tolist(),
                                            self.estimator.theta_max.tolist()]})
        return out


def smid_settings(ctx: FilterContext) -> SMIDSettings | None:
    """The scenario's set-membership identification, if ``adaptation.smid``."""
    ad = ctx.cfg.adaptation
    return SMIDSettings(ad.smid_tolerance, ad.smid_period) if ad.smid else None


@register_filter("acbf", "adaptive CBF (Taylor & Ames), model adapted by (26)")
def _build(ctx: FilterContext) -> ACBF:
    fc = ctx.cfg.filter
    return ACBF(ctx.barrier, ctx.estimator(), fc.acbf_alpha, u_min=fc.u_min, u_max=fc.u_max,
                solver=fc.solver, smid=smid_settings(ctx))
