"""Command saturation, a practitioner baseline: the commanded normal force has a ceiling.

Not from the paper: the force limit a drive or a robot controller offers (docs/method.md §14).
"""

from __future__ import annotations

import numpy as np

from robot_safety.barrier import ContactForceBarrier
from robot_safety.errors import ConfigError
from robot_safety.filters.base import FilterOutput, SafetyFilter
from robot_safety.filters.registry import FilterContext, register_filter
from robot_safety.plants.base import AxisState


class CommandSaturation(SafetyFilter):
    """``u = min(max(min(u_nom, u_bar), u_min), u_max)`` with ``u_bar = |f_limit| - margin``.

    At rest the commanded force balances the surface (``u = -f_c``), so a ceiling on ``u`` is a
    ceiling on the static force; in motion the axis' inertia and the surface's damping let the
    force pass it (an impact, a fast approach). The nominal controller's integrator is frozen
    while the ceiling acts (the loop's anti-windup).

    The step's ``constraint`` is ``u_bar - u >= 0`` [N]; ``h`` is the paper's model barrier at
    the measured state, as for ``none``.

    Args:
        barrier: the paper's barrier (for the recorded ``h`` only).
        theta0: model parameters ``[k, b]``.
        f_limit: force limit [N] (negative).
        margin: how far below ``|f_limit|`` the ceiling sits [N], ``0 <= margin < |f_limit|``.
        u_min: input lower bound [N], below the ceiling.
        u_max: input upper bound [N].

    Raises:
        ValueError: ``f_limit >= 0``, a margin outside ``[0, |f_limit|)`` or ``u_min`` not
            below the ceiling.
    """

    name = "saturate"

    def __init__(self, barrier: ContactForceBarrier | None, theta0: np.ndarray, f_limit: float,
                 margin: float, u_min: float, u_max: float) -> None:
        if not f_limit < 0.0:
            raise ValueError(f"f_limit must be negative (pressing), got {f_limit}")
        if not 0.0 <= margin < -f_limit:
            raise ValueError(f"saturate margin must be in [0, |f_limit|) = [0, {-f_limit:g}) N, "
                             f"got {margin}")
        u_bar = -f_limit - margin
        if not u_min < min(u_bar, u_max):
            raise ValueError(f"u_min ({u_min} N) must be below the ceiling |f_limit| - margin "
                             f"({u_bar:g} N) and u_max ({u_max} N)")
        super().__init__(barrier, theta0)
        self.f_limit, self.margin, self.u_min, self.u_max = f_limit, margin, u_min, u_max
        self.u_bar = u_bar  # [N], the ceiling of the commanded force
        self._saturated = 0  # this episode's steps at the ceiling

    def reset_episode(self) -> None:
        """Start the episode's count of saturated steps."""
        self._saturated = 0

    def solve(self, meas: AxisState, u_nom: float) -> FilterOutput:
        """The nominal command under the ceiling, inside ``[u_min, u_max]``."""
        u = min(max(min(u_nom, self.u_bar), self.u_min), self.u_max)
        self._saturated += int(u_nom > self.u_bar)
        out = super().solve(meas, u)
        out.constraint = self.u_bar - u
        out.status = "saturated" if u_nom > self.u_bar else "pass-through"
        return out

    def stats(self) -> dict[str, object]:
        """The ceiling and the last episode's steps at it."""
        return {"saturate_ceiling_N": self.u_bar, "saturated_steps": self._saturated}


@register_filter("saturate", "baseline: the commanded force limited to |f_limit| - "
                 "baselines.saturate_margin")
def _build(ctx: FilterContext) -> CommandSaturation:
    fc, ceiling = ctx.cfg.filter, -ctx.cfg.f_limit - ctx.cfg.baselines.saturate_margin
    if not fc.u_min < min(ceiling, fc.u_max):
        raise ConfigError(f"saturate: filter.u_min = {fc.u_min:g} N must be below the ceiling "
                          f"|f_limit| - baselines.saturate_margin = {ceiling:g} N")
    return CommandSaturation(ctx.barrier, ctx.theta0, ctx.cfg.f_limit,
                             ctx.cfg.baselines.saturate_margin, u_min=fc.u_min, u_max=fc.u_max)
