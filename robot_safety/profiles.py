"""Desired normal-force profile ``f_d(t)`` [N] (negative = pressing)."""

from __future__ import annotations

import bisect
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
        self._tl, self._fl = self._t.tolist(), self._f.tolist()
        self._amp, self._freq, self._t_sine = cfg.sine_amplitude, cfg.sine_frequency, cfg.sine_start

    def _interp(self, t: float) -> float:
        """``np.interp(t, times, forces)`` in plain floats: the same arithmetic, bit for bit."""
        ts, fs = self._tl, self._fl
        if t < ts[0]:
            return fs[0]
        if t > ts[-1]:
            return fs[-1]
        if len(ts) == 1:
            return fs[0]
        if t != t:  # NaN
            return math.nan
        j = bisect.bisect_right(ts, t) - 1  # the last knot at or before t
        if j == len(ts) - 1 or ts[j] == t:
            return fs[j]
        slope = (fs[j + 1] - fs[j]) / (ts[j + 1] - ts[j])
        out = slope * (t - ts[j]) + fs[j]
        if math.isnan(out):  # as np.interp: from the other end
            out = slope * (t - ts[j + 1]) + fs[j + 1]
            if math.isnan(out) and fs[j] == fs[j + 1]:
                out = fs[j]
        return out

    def __call__(self, t: float) -> float:
        """Desired force at time ``t`` [s]; never positive."""
        f = self._interp(t)
        if self._amp > 0.0 and t >= self._t_sine:
            f += self._amp * math.sin(2.0 * math.pi * self._freq * (t - self._t_sine))
        return min(f, 0.0)
