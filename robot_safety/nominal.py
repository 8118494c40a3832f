"""Nominal force-tracking controller on the contact axis (the paper's 'nominal P' with I and D)."""

from __future__ import annotations

from robot_safety.config import NominalConfig
from robot_safety.plants.base import AxisState


class NominalForceController:
    """``u = -f_d + kp (f_meas - f_d) + ki int (f_meas - f_d) dt - kd xdot``.

    At equilibrium ``u = -f_c`` (the commanded force balances the surface), so the feed-forward
    ``-f_d`` and the PI terms drive the measured force to ``f_d``; ``kd`` damps the axis.
    The integrator is frozen while the filter overrides the command (anti-windup).
    """

    def __init__(self, cfg: NominalConfig, dt: float) -> None:
        self._kp, self._ki, self._kd, self._dt = cfg.kp, cfg.ki, cfg.kd, dt
        self._integral = 0.0

    def reset(self) -> None:
        """Clear the integrator."""
        self._integral = 0.0

    def command(self, meas: AxisState, f_des: float) -> float:
        """Nominal commanded normal force [N] (positive pushes into the surface)."""
        err = meas.f - f_des
        return -f_des + self._kp * err + self._ki * self._integral - self._kd * meas.xdot

    def update(self, meas: AxisState, f_des: float, overridden: bool) -> None:
        """Advance the integrator by one step unless the safety filter overrode the command."""
        if not overridden:
            self._integral += (meas.f - f_des) * self._dt
