"""The contact-force sensor every plant reads: its dynamics, its noise, its faults and its guard.

A real force/torque sensor does not report the force: its anti-aliasing filter low-passes it,
its electronics and bus delay it, its reading carries noise and a bias. Each control period
the sensor here takes the TRUE normal force and returns::

    y_k = y_{k-1} + a (f_k - y_{k-1}),   a = 1 - exp(-2 pi f_c dt)    (sensor.force_lowpass_hz)
    f_meas,k = guard(corrupt(y_{k-d} + sigma_f n_k))                   (sensor.force_delay_steps)

with ``corrupt`` the injected faults (bias, NaN, spikes; :mod:`robot_safety.faults`) and
``guard`` the reading's plausibility screen. :class:`SensorModel` is the same filter and delay
applied to any other signal: a certified filter passes its bound through it, so that the bound
and the reading it is checked against have the same dynamics.
"""

from __future__ import annotations

import math
from collections import deque

from robot_safety.config import SensorConfig
from robot_safety.faults import SensorFaults


def lowpass_gain(cutoff_hz: float, dt: float) -> float:
    """The per-step gain ``a`` of a first-order low-pass of cut-off ``cutoff_hz`` (0: none = 1)."""
    if cutoff_hz <= 0.0:
        return 1.0
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt)


class SensorModel:
    """First-order low-pass then a delay of whole control periods, on a scalar signal.

    Args:
        cutoff_hz: low-pass cut-off [Hz] (0: none).
        delay_steps: latency [control periods].
        dt: control period [s].

    Raises:
        ValueError: a negative cut-off or delay, or a cut-off at or above the Nyquist rate.
    """

    def __init__(self, cutoff_hz: float, delay_steps: int, dt: float) -> None:
        if cutoff_hz < 0.0 or delay_steps < 0 or not dt > 0.0:
            raise ValueError(f"need cutoff_hz >= 0, delay_steps >= 0 and dt > 0, got "
                             f"{cutoff_hz}, {delay_steps}, {dt}")
        if cutoff_hz >= 0.5 / dt:
            raise ValueError(f"a low-pass at {cutoff_hz:g} Hz is at or above the Nyquist rate "
                             f"{0.5 / dt:g} Hz of the control period")
        self.gain = lowpass_gain(cutoff_hz, dt)
        self.delay_steps = int(delay_steps)
        self.identity = self.gain == 1.0 and self.delay_steps == 0
        self._y = 0.0
        self._fifo: deque[float] = deque(maxlen=self.delay_steps + 1)
        self.reset(0.0)

    @property
    def lag(self) -> float:
        """Mean lag [control periods]: the delay plus the low-pass's ``(1 - a) / a``."""
        return self.delay_steps + (1.0 - self.gain) / self.gain

    def reset(self, value: float) -> None:
        """Start at rest at ``value`` (the filter's state and every delayed sample)."""
        self._y = float(value)
        self._fifo.clear()
        self._fifo.extend([float(value)] * (self.delay_steps + 1))

    def __call__(self, value: float) -> float:
        """The output this step for input ``value``."""
        if self.identity:
            return value
        self._y += self.gain * (value - self._y)
        self._fifo.append(self._y)
        return self._fifo[0]


class ForceSensor:
    """The contact-force sensor of a plant: dynamics, noise, injected faults and the guard.

    Args:
        cfg: the ``sensor`` section.
        faults: the plant's fault injection and guard.
        noise_std: white noise of the reading [N].
        dt: control period [s].
    """

    def __init__(self, cfg: SensorConfig, faults: SensorFaults, noise_std: float,
                 dt: float) -> None:
        self.dynamics = SensorModel(cfg.force_lowpass_hz, cfg.force_delay_steps, dt)
        self.faults = faults
        self.noise_std = float(noise_std)

    def reset(self, f_true: float) -> None:
        """New episode: the sensor at rest at ``f_true`` [N]."""
        self.dynamics.reset(f_true)

    def read(self, f_true: float, noise: float) -> float:
        """The reading [N] of the TRUE force ``f_true`` with the unit-variance sample ``noise``."""
        faults = self.faults
        f = self.dynamics(f_true) + self.noise_std * noise
        return faults.guard_force(faults.corrupt_force(f) if faults.injects else f)
