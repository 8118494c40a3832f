"""Safety filters, by registry name: ``none``, ``cbf``, ``acbf``, ``racbf``, ``gpcbf``, ``gpracbf``.

Each module registers its builder with :func:`~robot_safety.filters.registry.register_filter`
when imported below (this package is :data:`~robot_safety.registry.FILTERS`' provider). The
registry lists the paper's six first, in the paper's order, then the practitioner baselines
``clip``, ``saturate`` and ``energy_tank`` (docs/method.md §14), then any others in the order
they registered.
"""

from __future__ import annotations

from robot_safety.checks import filter_arguments
from robot_safety.config import ScenarioConfig
from robot_safety.filters.acbf import ACBF, SMIDSettings
from robot_safety.filters.base import BarrierFilter, FilterOutput, SafetyFilter, StepRecord
from robot_safety.filters.cbf import CBF
from robot_safety.filters.clip import ReferenceClip
from robot_safety.filters.energy_tank import EnergyTank
from robot_safety.filters.force_bound import ForceBoundFilter, ForceBoundGPCBF, ForceBoundGPRaCBF
from robot_safety.filters.gp_residual import GPResidual
from robot_safety.filters.gpcbf import GPCBF
from robot_safety.filters.gpracbf import GPRaCBF
from robot_safety.filters.racbf import RaCBF
from robot_safety.filters.registry import (
    FILTERS,
    FilterContext,
    check_filter_name,
    filter_names,
    register_filter,
)
from robot_safety.filters.safeguard import Mode, Safeguard
from robot_safety.filters.saturate import CommandSaturation
from robot_safety.sensors import SensorModel


def make_filter(name: str, cfg: ScenarioConfig, mass: float,
                axis_noise_std: tuple[float, float] = (0.0, 0.0),
                force_noise_std: float = 0.0) -> SafetyFilter:
    """Build the registered filter ``name`` for a scenario whose axis mass is ``mass`` [kg].

    ``axis_noise_std`` is the plant's penetration and rate noise [m, m/s] and
    ``force_noise_std`` its force sensor's [N] (the certified barrier is made robust to them).

    Raises:
        ConfigError: unknown name.
        GammaConditionError: RaCBF/GPRaCBF with a tightening above ``h_r0``.
        TypeError, InputError: a ``cfg`` that is not a config, or a mass or noise that is not a
            finite number of the right sign (named).
    """
    check_filter_name(name, "filter")
    mass, axis_noise_std, force_noise_std = filter_arguments(cfg, mass, axis_noise_std,
                                                             force_noise_std)
    filt = FILTERS[name](FilterContext(cfg, mass, axis_noise_std, force_noise_std))
    if filt.learns and cfg.fallback.enabled:
        filt.safeguard = make_safeguard(cfg, mass, force_noise_std,
                                        certified=filt.barrier_name == "force_bound")
    return filt


def make_safeguard(cfg: ScenarioConfig, mass: float, force_noise_std: float,
                   certified: bool) -> Safeguard:
    """The monitor and fallback of a learning filter (``fallback`` and ``sensor`` sections).

    A certified filter's bound is compared with the sensor through the sensor's own low-pass
    and delay (``sensor.force_lowpass_hz``, ``sensor.force_delay_steps``).
    """
    sensor = SensorModel(cfg.sensor.force_lowpass_hz, cfg.sensor.force_delay_steps,
                         cfg.sim.dt) if certified else None
    return Safeguard(cfg.f_limit, force_noise_std, cfg.fallback, cfg.filter.u_min, mass,
                     certified, sensor, cfg.sim.dt)


__all__ = ["ACBF", "CBF", "GPCBF", "GPRaCBF", "RaCBF", "BarrierFilter", "CommandSaturation",
           "EnergyTank", "FilterOutput", "FilterContext", "ForceBoundFilter", "ForceBoundGPCBF",
           "ForceBoundGPRaCBF", "GPResidual", "Mode", "ReferenceClip", "SMIDSettings",
           "Safeguard", "SafetyFilter", "StepRecord", "FILTERS", "check_filter_name",
           "filter_names", "make_filter", "make_safeguard",
           "register_filter"]
