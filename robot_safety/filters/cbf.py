"""CBF with the model parameters held fixed (paper eq. 3 with ``theta_hat = theta_0``), as a QP."""

from __future__ import annotations

from robot_safety.filters.base import BarrierFilter


class CBF(BarrierFilter):
    """``dh/ds (f + F theta_0 + g u) + alpha h >= 0``."""

    name = "cbf"
