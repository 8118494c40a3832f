"""GPCBF (Castañeda et al. 2021): CBF plus the GP chance constraint (21), as an SOCP."""

from __future__ import annotations

import numpy as np

from robot_safety.barrier import ContactForceBarrier
from robot_safety.filters.base import BarrierFilter, StepRecord
from robot_safety.filters.force_bound import ForceBoundFilter, ForceBoundGPCBF
from robot_safety.filters.gp_residual import GPResidual
from robot_safety.filters.registry import FilterContext, register_filter
from robot_safety.sensors import SensorModel


class GPTermsMixin:
    """GP mean/variance terms and episodic learning for a :class:`BarrierFilter`."""

    is_socp = True
    has_gp = True
    learns = True
    residual: GPResidual
    theta_hat: np.ndarray

    def gp_terms(self, s: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
        """``mu = m^T [1, u]`` and ``beta |R [1, u]|`` of the residual posterior."""
        pred, beta = self.residual.predict(s)
        return pred.mean, beta, pred.chol

    def theta_ref(self) -> np.ndarray:
        """Parameters the residual is defined against."""
        raise NotImplementedError

    def end_episode(self, records: list[StepRecord], dt: float, rng: np.random.Generator,
                    ) -> dict[str, object]:
        """Add the episode's data (Remark 4.1)."""
        return self.residual.learn(records, dt, self.theta_ref(), rng)

    def learning_exhausted(self) -> bool:
        """No data can be added any more (``gp.max_points``)."""
        return self.residual.status != "learning"

    def arrays(self) -> dict[str, np.ndarray]:
        """Posterior slice over penetration (Fig. 3): ``xdot = 0`` and the model's static input.

        ``u = theta_ref^T [x, 0]`` is the input that holds the model at rest at ``x``; the
        slice is ``Delta_hat(x, 0, u)`` with its standard deviation, ``x`` from 0 to 1.2 times
        the largest penetration in the data (at least 15 mm).
        """
        gp = self.residual.gp
        x_max = max(0.015, 1.2 * float(np.max(gp.S[:, 0]))) if gp.n_points else 0.015
        x = np.linspace(0.0, x_max, 121)
        u = float(self.theta_ref()[0]) * x
        mu, sd = gp.predict_batch(np.column_stack([x, np.zeros_like(x)]), u)
        return {"gp_slice_x": x, "gp_slice_u": u, "gp_slice_mu": mu, "gp_slice_sigma": sd}

    def gp_stats(self) -> dict[str, object]:
        """GP numbers for the summary."""
        gp = self.residual.gp
        return {"gp_points": gp.n_points, "beta": self.residual.beta,
                "beta_mode": self.residual.cfg.beta_mode,
                "learning_status": self.residual.status,
                "gp_amplitudes": list(gp.amplitudes),
                "gp_information_gain": gp.information_gain()}


class GPCBF(GPTermsMixin, BarrierFilter):
    """``dh/ds (f + F theta_0 + g u) + mu - beta sigma + alpha h >= 0`` (GPCBF-SOCP)."""

    name = "gpcbf"

    def __init__(self, barrier: ContactForceBarrier, theta0: np.ndarray, *, alpha: float,
                 residual: GPResidual, u_min: float, u_max: float, solver: str = "auto") -> None:
        """Args: as :class:`~robot_safety.filters.base.BarrierFilter`, plus the GP ``residual``."""
        super().__init__(barrier, theta0, alpha, u_min, u_max, solver)
        self.residual = residual

    def theta_ref(self) -> np.ndarray:
        """The fixed model: the residual holds all parametric and structural error (eq. 14)."""
        return self.theta0

    def stats(self) -> dict[str, object]:
        """GP numbers."""
        return self.gp_stats()


def force_bound_filter(ctx: FilterContext, adapt_trend: bool) -> ForceBoundFilter:
    """The certified filter of ``filter.barrier = "force_bound"`` (trend adapted or fixed)."""
    from robot_safety.filters.force_bound import ForceBoundGPRaCBF

    cfg, ad = ctx.cfg, ctx.cfg.adaptation
    box = (np.array(ad.theta_min), np.array(ad.theta_max)) if adapt_trend else None
    cls = ForceBoundGPRaCBF if adapt_trend else ForceBoundGPCBF
    sensor = SensorModel(cfg.sensor.force_lowpass_hz, cfg.sensor.force_delay_steps, cfg.sim.dt)
    return cls(cfg.f_limit, ctx.mass, ctx.theta0, cfg.force_bound, cfg.filter.u_min,
               cfg.filter.u_max, cfg.filter.solver, theta_box=box,
               axis_noise_std=ctx.axis_noise_std, force_noise_std=ctx.force_noise_std,
               sensor=sensor, tare_steps=cfg.sensor.tare_steps, dt=cfg.sim.dt)


@register_filter("gpcbf", "CBF + GP (Castaneda et al.), SOCP; with filter.barrier=force_bound: "
                          "certified bound on the true force, trend fixed",
                 learns=True, is_socp=True, certified=True)
def _build(ctx: FilterContext) -> BarrierFilter | ForceBoundFilter:
    if ctx.cfg.filter.barrier == "force_bound":
        return force_bound_filter(ctx, adapt_trend=False)
    fc = ctx.cfg.filter
    return GPCBF(ctx.barrier, ctx.theta0, alpha=fc.alpha,
                 residual=GPResidual(ctx.cfg.gp, ctx.cfg.learning, ctx.barrier),
                 u_min=fc.u_min, u_max=fc.u_max, solver=fc.solver)
