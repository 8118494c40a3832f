"""Reference clipping, a practitioner baseline: the force reference never asks beyond the limit.

Not from the paper: the simplest practice a cell engineer tries first (docs/method.md §14).
"""

from __future__ import annotations

import math

import numpy as np

from robot_safety.barrier import ContactForceBarrier
from robot_safety.filters.base import FilterOutput, SafetyFilter
from robot_safety.filters.registry import FilterContext, register_filter
from robot_safety.plants.base import AxisState


class ReferenceClip(SafetyFilter):
    """``f_ref = max(f_d, f_limit + margin)``; the nominal controller tracks ``f_ref``.

    Forces are negative when pressing, so the ``max`` keeps the reference ``margin`` newtons
    inside the limit. The loop asks :meth:`reference` for the reference before the nominal
    controller (its command and its integrator both use ``f_ref``); the command itself passes
    through unchanged. Nothing bounds the force: it overshoots ``f_ref`` by the nominal
    controller's tracking error (a transient, an impact on a stiff surface).

    The step's ``constraint`` is the last reference's distance to its bound,
    ``f_ref - (f_limit + margin) >= 0`` [N] (infinite before any reference), and ``h`` the
    paper's model barrier at the measured state, as for ``none``.

    Args:
        barrier: the paper's barrier (for the recorded ``h`` only).
        theta0: model parameters ``[k, b]``.
        f_limit: force limit [N] (negative).
        margin: how far inside the limit the reference stays [N], ``0 <= margin < |f_limit|``.

    Raises:
        ValueError: ``f_limit >= 0`` or a margin outside ``[0, |f_limit|)``.
    """

    name = "clip"

    def __init__(self, barrier: ContactForceBarrier | None, theta0: np.ndarray, f_limit: float,
                 margin: float) -> None:
        if not f_limit < 0.0:
            raise ValueError(f"f_limit must be negative (pressing), got {f_limit}")
        if not 0.0 <= margin < -f_limit:
            raise ValueError(f"clip margin must be in [0, |f_limit|) = [0, {-f_limit:g}) N, "
                             f"got {margin}")
        super().__init__(barrier, theta0)
        self.f_limit, self.margin = f_limit, margin
        self.f_ref_bound = f_limit + margin  # [N], the deepest reference
        self._slack = math.nan  # no reference shaped yet
        self._clipped = 0  # this episode's steps whose f_des was beyond the bound

    def reset_episode(self) -> None:
        """Start the episode's count of clipped references."""
        self._slack = math.nan  # no reference shaped yet
        self._clipped = 0

    def reference(self, f_des: float) -> float:
        """``max(f_des, f_limit + margin)`` [N]."""
        f_ref = max(f_des, self.f_ref_bound)
        self._clipped += int(f_des < self.f_ref_bound)
        self._slack = f_ref - self.f_ref_bound
        return f_ref

    def solve(self, meas: AxisState, u_nom: float) -> FilterOutput:
        """Pass ``u_nom`` through (the reference carries the limit)."""
        out = super().solve(meas, u_nom)
        out.constraint = self._slack
        return out

    def stats(self) -> dict[str, object]:
        """Steps of the last episode whose reference was clipped, and the bound."""
        return {"clip_reference_bound_N": self.f_ref_bound, "clipped_steps": self._clipped}


@register_filter("clip", "baseline: the force reference clipped at f_limit + baselines.clip_margin")
def _build(ctx: FilterContext) -> ReferenceClip:
    return ReferenceClip(ctx.barrier, ctx.theta0, ctx.cfg.f_limit, ctx.cfg.baselines.clip_margin)
