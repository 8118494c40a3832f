"""The filter registry: a ``filters`` name of the config -> its builder, description, capabilities.

:data:`FILTERS` is :data:`robot_safety.registry.FILTERS`: the paper's six first, in its order,
then the baselines, then any others as they registered. Each filter module registers its own
builder (``@register_filter``), with its capabilities (``learns``, ``is_socp``, ``certified``)
and, for a filter of your own, its config section. A bundled filter's module is imported by
:mod:`robot_safety.filters`; a filter of your own registers from its own module.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np

from robot_safety.adaptation import ParameterEstimator
from robot_safety.barrier import ContactForceBarrier
from robot_safety.config import ScenarioConfig
from robot_safety.registry import FILTERS

if TYPE_CHECKING:
    from robot_safety.filters.base import SafetyFilter


@dataclass(frozen=True)
class FilterContext:
    """What a builder gets: the scenario and the plant's numbers the filter needs.

    Attributes:
        cfg: the scenario.
        mass: the outer loop's axis mass [kg].
        axis_noise_std: the plant's penetration and rate noise [m, m/s].
        force_noise_std: its force sensor's noise [N].
    """

    cfg: ScenarioConfig
    mass: float
    axis_noise_std: tuple[float, float] = (0.0, 0.0)
    force_noise_std: float = 0.0

    @property
    def theta0(self) -> np.ndarray:
        """The model ``[k, b]`` every controller starts from (``contact.model``)."""
        return np.array([self.cfg.contact.model.k, self.cfg.contact.model.b])

    @cached_property
    def barrier(self) -> ContactForceBarrier:
        """The paper's barrier (``filter.barrier`` model or measured; model under force_bound)."""
        mode = "model" if self.cfg.filter.barrier == "force_bound" else self.cfg.filter.barrier
        return ContactForceBarrier(self.cfg.f_limit, self.mass, mode)

    def estimator(self) -> ParameterEstimator:
        """A fresh adaptation law (eq. 26) over the box ``Theta``."""
        a = self.cfg.adaptation
        return ParameterEstimator(self.theta0, np.array(a.gamma), np.array(a.theta_min),
                                  np.array(a.theta_max))


Builder = Callable[[FilterContext], "SafetyFilter"]


def register_filter(name: str, description: str, build: Builder | None = None, *,
                    learns: bool = False, is_socp: bool = False, certified: bool = False,
                    section: str = "", config: type | None = None) -> Any:
    """Register ``build(ctx) -> SafetyFilter`` as filter ``name`` (a decorator without ``build``).

    Args:
        name: the name ``filters`` and ``--filter`` give.
        description: one line for ``robot-safety list``.
        build: the builder; omitted, the call returns a decorator that registers it.
        learns: the filter runs episodic learning (it runs first in ``compare``, gets the
            safeguard).
        is_socp: its safety problem is an SOCP (it needs an SOCP solver).
        certified: with ``filter.barrier = "force_bound"`` it works on the certified bound.
        section: the config section it owns (default: ``name`` when ``config`` is given).
        config: that section's frozen dataclass (fields made with
            :func:`robot_safety.config.setting`); the builder reads it as
            ``ctx.cfg.section(section)``.
    """
    caps = [c for c, on in (("learns", learns), ("is_socp", is_socp), ("certified", certified))
            if on]
    return FILTERS.register(name, build, description=description, capabilities=caps,
                            section=section, config=config)


def filter_names() -> tuple[str, ...]:
    """Every registered filter name, in the registry's order."""
    return FILTERS.names()


def check_filter_name(name: str, where: str) -> None:
    """Raise :class:`ConfigError` for an unregistered name (``where``: the key or flag)."""
    FILTERS.check(name, where)
