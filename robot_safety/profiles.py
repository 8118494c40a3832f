"""Desired normal-force profile ``f_d(t)`` [N] (negative = pressing)."""

from __future__ import annotations

import math

import numpy as np

from robot_safety.config import ProfileConfig


class ForceProfile:
    """Piecewise-linear through ``(times, forces)``, held after the last knot, plus a sinusoid.

    Args:
        cfg: the ``profile`` section.
    """

    def __init__(self, cfg: ProfileConfig) -> None:
        self._t = np.asarray(cfg.times, dtype=float)
        self._f = np.asarray(cfg.forces, dtype=float)
        self._amp, self._freq, self._t_sine = cfg.sine_amplitude, cfg.sine_frequency, cfg.sine_start

    def __call__(self, t: float) -> float:
        """Desired force at time ``t`` [s]; never positive."""
        f = float(np.interp(t, self._t, self._f))
        if self._amp > 0.0 and t >= self._t_sine:
            f += self._amp * math.sin(2.0 * math.pi * self._freq * (t - self._t_sine))
        return min(f, 0.0)
