"""Safety filters: ``none``, ``cbf``, ``acbf``, ``racbf``, ``gpcbf``, ``gpracbf``."""

from __future__ import annotations

from typing import Any

import numpy as np

from robot_safety.adaptation import ParameterEstimator
from robot_safety.barrier import ContactForceBarrier
from robot_safety.config import FILTER_NAMES, ScenarioConfig
from robot_safety.filters.acbf import ACBF, SMIDSettings
from robot_safety.filters.base import BarrierFilter, FilterOutput, SafetyFilter, StepRecord
from robot_safety.filters.cbf import CBF
from robot_safety.filters.force_bound import ForceBoundFilter, ForceBoundGPCBF, ForceBoundGPRaCBF
from robot_safety.filters.gp_residual import GPResidual
from robot_safety.filters.gpcbf import GPCBF
from robot_safety.filters.gpracbf import GPRaCBF
from robot_safety.filters.racbf import RaCBF


def make_filter(name: str, cfg: ScenarioConfig, mass: float,
                axis_noise_std: tuple[float, float] = (0.0, 0.0),
                force_noise_std: float = 0.0) -> SafetyFilter:
    """Build filter ``name`` for a scenario whose axis mass is ``mass`` [kg].

    ``axis_noise_std`` is the plant's penetration and rate noise [m, m/s] and
    ``force_noise_std`` its force sensor's [N] (the certified barrier is made robust to them).

    Raises:
        ValueError: unknown name.
        GammaConditionError: RaCBF/GPRaCBF with a tightening above ``h_r0``.
    """
    # force_bound certifies the GP filters; the others keep the paper's model barrier
    mode = "model" if cfg.filter.barrier == "force_bound" else cfg.filter.barrier
    barrier = ContactForceBarrier(cfg.f_limit, mass, mode)
    theta0 = np.array([cfg.contact.model.k, cfg.contact.model.b])
    fc = cfg.filter
    common: dict[str, Any] = dict(u_min=fc.u_min, u_max=fc.u_max, solver=fc.solver)
    ad = cfg.adaptation
    smid = SMIDSettings(ad.smid_tolerance, ad.smid_period) if ad.smid else None

    def estimator() -> ParameterEstimator:
        a = cfg.adaptation
        return ParameterEstimator(theta0, np.array(a.gamma), np.array(a.theta_min),
                                  np.array(a.theta_max))

    def residual() -> GPResidual:
        return GPResidual(cfg.gp, cfg.learning, barrier)

    if name == "none":
        return SafetyFilter(barrier, theta0)
    if name == "cbf":
        return CBF(barrier, theta0, fc.alpha, **common)
    if name == "acbf":
        return ACBF(barrier, estimator(), fc.acbf_alpha, smid=smid, **common)
    if name == "racbf":
        return RaCBF(barrier, estimator(), fc.alpha, h_r0=cfg.adaptation.h_r0, smid=smid,
                     **common)
    if fc.barrier == "force_bound" and name in ("gpcbf", "gpracbf"):
        box = (np.array(ad.theta_min), np.array(ad.theta_max)) if name == "gpracbf" else None
        cls = ForceBoundGPRaCBF if name == "gpracbf" else ForceBoundGPCBF
        return cls(cfg.f_limit, mass, theta0, cfg.force_bound, fc.u_min, fc.u_max, fc.solver,
                   theta_box=box, axis_noise_std=axis_noise_std,
                   force_noise_std=force_noise_std)
    if name == "gpcbf":
        return GPCBF(barrier, theta0, fc.alpha, residual=residual(), **common)
    if name == "gpracbf":
        return GPRaCBF(barrier, estimator(), fc.alpha, h_r0=cfg.adaptation.h_r0,
                       residual=residual(), smid=smid, **common)
    raise ValueError(f"unknown filter '{name}' (allowed: {', '.join(FILTER_NAMES)})")


__all__ = ["ACBF", "CBF", "GPCBF", "GPRaCBF", "RaCBF", "BarrierFilter", "FilterOutput",
           "ForceBoundFilter", "ForceBoundGPCBF", "ForceBoundGPRaCBF",
           "SafetyFilter", "StepRecord", "make_filter", "FILTER_NAMES"]
