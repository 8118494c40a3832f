"""GPRaCBF (the paper's method): RaCBF plus a GP on the residual ``Delta``, eqs. (24)-(25), SOCP."""

from __future__ import annotations

import numpy as np

from robot_safety.adaptation import ParameterEstimator
from robot_safety.barrier import ContactForceBarrier
from robot_safety.filters.acbf import SMIDSettings, smid_settings
from robot_safety.filters.force_bound import ForceBoundFilter
from robot_safety.filters.gp_residual import GPResidual
from robot_safety.filters.gpcbf import GPTermsMixin, force_bound_filter
from robot_safety.filters.racbf import RaCBF
from robot_safety.filters.registry import FilterContext, register_filter


class GPRaCBF(GPTermsMixin, RaCBF):
    """``dh/ds (f + F lambda + g u) + mu - beta sigma + alpha (h - c) >= 0`` (GPRaCBF-SOCP).

    The GP learns the residual against the adapted ``theta_hat`` (Remark 4.1: the estimate is
    carried from episode to episode), so it holds only what the parametric model cannot.
    """

    name = "gpracbf"

    def __init__(self, barrier: ContactForceBarrier, estimator: ParameterEstimator, *,
                 alpha: float, h_r0: float, residual: GPResidual, u_min: float, u_max: float,
                 solver: str = "auto", smid: SMIDSettings | None = None) -> None:
        """Args: as :class:`~robot_safety.filters.racbf.RaCBF`, plus the GP ``residual``."""
        super().__init__(barrier, estimator, alpha, u_min, u_max, h_r0, solver, smid)
        self.residual = residual

    def theta_ref(self) -> np.ndarray:
        """The current estimate."""
        return self.estimator.theta

    def reset_episode(self) -> None:
        """Targets follow the estimate carried into the new episode."""
        super().reset_episode()
        self.residual.retarget(self.estimator.theta)

    def stats(self) -> dict[str, object]:
        """RaCBF and GP numbers."""
        return {**super().stats(), **self.gp_stats()}


@register_filter("gpracbf", "the paper's GPRaCBF, SOCP; with filter.barrier=force_bound: "
                            "certified bound on the true force, trend adapted within Theta",
                 learns=True, is_socp=True, certified=True)
def _build(ctx: FilterContext) -> GPRaCBF | ForceBoundFilter:
    if ctx.cfg.filter.barrier == "force_bound":
        return force_bound_filter(ctx, adapt_trend=True)
    fc = ctx.cfg.filter
    return GPRaCBF(ctx.barrier, ctx.estimator(), alpha=fc.alpha, h_r0=ctx.cfg.adaptation.h_r0,
                   residual=GPResidual(ctx.cfg.gp, ctx.cfg.learning, ctx.barrier),
                   u_min=fc.u_min, u_max=fc.u_max, solver=fc.solver, smid=smid_settings(ctx))
