"""The safety layer's own monitor and fallback: what a learning filter does when it is wrong.

A learning filter's guarantee rests on what it has learned. Every step, the safeguard of the
filter (not the simulator: a user's own loop that only calls ``filter()`` gets it too) tests
its sensor against that knowledge, on the mean of the last ``W = fallback.window`` samples
with a threshold of ``fallback.sigmas`` noise std-devs of that mean (``sigma_f / sqrt(W)``):

* **guard**: the measured margin ``f_meas - f_limit`` below ``fallback.guard_margin`` plus the
  threshold (the paper's filters: before the force reaches the limit) or minus it (a
  certified filter, which rides its bound a few noise levels inside the limit: a crossing
  beyond the noise);
* **contradiction** (certified filters): the sensor reads below the certified lower bound by
  more than the threshold, the bound passed through the sensor's own low-pass and delay
  (:class:`~robot_safety.sensors.SensorModel`) so that both have the same dynamics;
* both also on a single reading beyond ``fallback.instant_sigmas`` noise std-devs (no window:
  a fast rise is caught the step it shows);
* **assumption**: one of the filter's online checks fails (its ``check_assumptions``).

On any of them the filter leaves its safety problem for a command whose safety does not
depend on what it learned (docs/method.md §14 derives what that needs):

1. ``retract``: ``u = fallback.retract_authority * filter.u_min`` — pull away along the
   normal with the authority the input has — until the window mean of the measured force is
   above ``fallback.release_fraction * f_limit`` and the tool moves out (``xdot <= 0``);
2. ``hold``: a force regulator at the force the retraction left, ``f_h`` (the window mean
   then), on the reading ``f`` and needing no model::

       u = min(u_nom, -f_h + k_p (f - f_h) + k_i int (f - f_h) dt - m k_h xdot,
               -f + m k_h (v_h - xdot))

   (the nominal command where the task asks for less; never the filter's own command, which
   is the wrong bound's; the last term lets the axis move in at no more than ``v_h =
   fallback.hold_speed``, so that a hold that left contact comes back slowly),

   with ``fallback.hold_kp``, ``hold_ki``, ``hold_gain``: the axis comes to rest at ``f_h``,
   whatever the inner loop's errors push it with. A guard trigger in ``hold`` retracts again.

The hold lasts until the filter's knowledge is renewed. A filter that learns online
(``relearn_online``: the certified filters) re-fits its bound on the episode's data after
``fallback.relearn_after`` in the hold, and takes over again when the re-fitted bound agrees
with the sensor (at most ``fallback.max_resumes`` times an episode); any filter takes over
again at ``reset_episode()``, which the episodic protocol calls after ``end_episode()`` has
learned from the data that contradicted it. No episode is cut off.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from enum import IntEnum

from robot_safety.config import FallbackConfig
from robot_safety.sensors import SensorModel


class Mode(IntEnum):
    """The safeguard's state (recorded per step as ``fallback``)."""

    NORMAL = 0
    RETRACT = 1
    HOLD = 2


@dataclass(frozen=True)
class Trigger:
    """Why the safeguard acts this step.

    Attributes:
        kind: ``"guard"`` (the measured margin), ``"contradiction"`` (the certified bound) or
            ``"assumption"`` (a failed online check).
        reason: one line saying what was seen.
    """

    kind: str
    reason: str


@dataclass(frozen=True)
class FallbackEvent:
    """One switch into the retraction.

    Attributes:
        step: the filter's step count within the episode when it happened.
        reason: what triggered it.
    """

    step: int
    reason: str


@dataclass
class SafeguardCounts:
    """What the safeguard did in one episode.

    Attributes:
        events: switches into the retraction, in order (the steps the fallback acted are
            the loop's: the trajectory's ``fallback`` column).
        bound_checks: steps of the filter's own command, in contact, whose window of readings
            tested the certified bound.
        bound_misses: those whose window mean fell below the bound: the bound's coverage, on
            the sensor's noise averaged over the window (no threshold).
    """

    events: list[FallbackEvent] = field(default_factory=list)
    bound_checks: int = 0
    bound_misses: int = 0


class Safeguard:
    """The monitor and fallback of one learning filter.

    Args:
        f_limit: force limit [N] (negative).
        force_noise_std: the force sensor's noise [N] (the tests' threshold scales with it).
        cfg: the ``fallback`` section.
        u_min: the input's lower bound [N] (the retraction's authority).
        mass: the axis mass ``m`` of the hold [kg].
        certified: the filter certifies a lower bound of the force (``FilterOutput.f_bound``):
            its guard acts on a crossing beyond the noise, and it is checked for contradiction.
        sensor: the force sensor's dynamics, applied to the bound before the comparison
            (``None``: a sensor without dynamics).

    Raises:
        ValueError: a non-negative limit, a negative noise, a positive ``u_min`` or a
            non-positive mass.
    """

    def __init__(self, f_limit: float, force_noise_std: float, cfg: FallbackConfig,
                 u_min: float, mass: float, certified: bool,
                 sensor: SensorModel | None = None, dt: float = 1e-3) -> None:
        if not (f_limit < 0.0 and force_noise_std >= 0.0 and u_min < 0.0 and mass > 0.0
                and dt > 0.0):
            raise ValueError(f"need f_limit < 0, force_noise_std >= 0, u_min < 0, mass > 0, "
                             f"dt > 0; got {f_limit}, {force_noise_std}, {u_min}, {mass}, {dt}")
        self.dt = float(dt)
        self.relearn_steps = max(1, int(round(cfg.relearn_after / self.dt)))
        self.cfg = cfg
        self.f_limit, self.mass, self.certified = float(f_limit), float(mass), certified
        self.window = cfg.window
        self.set_noise(force_noise_std)
        self.u_retract = cfg.retract_authority * float(u_min)
        self.f_release = cfg.release_fraction * self.f_limit
        self.sensor = sensor
        self.mode = Mode.NORMAL
        self.counts = SafeguardCounts()
        self.total_events = 0
        self._k = 0
        self._f: deque[float] = deque(maxlen=cfg.window)
        self._gap: deque[float] = deque(maxlen=cfg.window)
        self.f_hold, self._integral, self.hold_steps = 0.0, 0.0, 0
        self.resumes = 0
        self._in_contact = False

    def reset(self) -> None:
        """A new episode: back to the filter's own command, windows and counts cleared."""
        self.mode = Mode.NORMAL
        self.counts = SafeguardCounts()
        self._k = 0
        self._f.clear()
        self._gap.clear()
        self.f_hold, self._integral, self.hold_steps = 0.0, 0.0, 0
        self.resumes = 0
        if self.sensor is not None:
            self.sensor.reset(0.0)

    def set_noise(self, force_noise_std: float) -> None:
        """The force sensor's noise std-dev [N] the tests' thresholds are counted in."""
        cfg = self.cfg
        self.noise_std = float(force_noise_std)
        self.threshold = cfg.sigmas * self.noise_std / math.sqrt(cfg.window)
        # the window mean's guard lies the threshold beyond guard_margin: further out for a
        # certified filter (whose bound acts first), further in for an uncertified one
        self._guard_offset = -self.threshold if self.certified else self.threshold
        self.guard_level = cfg.guard_margin + self._guard_offset

    @property
    def f_mean(self) -> float:
        """The window mean of the measured force [N] (0 before any reading)."""
        return sum(self._f) / len(self._f) if self._f else 0.0

    def wants_relearn(self) -> bool:
        """In the hold long enough for the filter to re-fit (every ``relearn_after``)."""
        return (self.mode == Mode.HOLD and self.resumes < self.cfg.max_resumes
                and self.hold_steps > 0 and self.hold_steps % self.relearn_steps == 0)

    def resume(self) -> None:
        """The filter's re-fitted knowledge agrees with the sensor: its command again."""
        self.mode = Mode.NORMAL
        self.resumes += 1
        self._gap.clear()
        if self.sensor is not None:
            self.sensor.reset(self._f[-1] if self._f else 0.0)

    def trigger(self, f_meas: float, f_bound: float, assumption: str | None,
                bound_noise: float = 0.0, projection: float = 1.0) -> Trigger | None:
        """Update the windows with this step's reading; why to fall back, or None.

        Args:
            f_meas: the measured force [N].
            f_bound: the filter's certified lower bound at the measured state [N] (NaN: none).
            assumption: the filter's failed assumption check, if any.
            bound_noise: the std-dev of ``f_bound`` from the measured state's noise [N]: the
                contradiction tests compare with ``sqrt(sigma_f^2 + bound_noise^2)``.
            projection: ``AxisState.projection``: below 1 the reading only bounds several
                contacts' summed force from above, with ``1 / projection`` times the sensor's
                noise; it cannot contradict the law's bound, and is judged by the guard alone
                (its thresholds widened as its noise).
        """
        self._f.append(f_meas)
        gap = math.inf
        self._in_contact = f_bound < 0.0
        if self.certified and math.isfinite(f_bound):
            sensed = self.sensor(f_bound) if self.sensor is not None else f_bound
            if projection == 1.0:
                gap = f_meas - sensed
                self._gap.append(gap)
            else:
                self._gap.clear()
        # one reading far beyond the noise acts at once: a fast rise (a stiffer layer reached at
        # speed) is not left to the window's delay. The guard first: in the hold only it acts
        instant = self.cfg.instant_sigmas * self.noise_std / projection
        w = self.window
        if f_meas - self.f_limit < self.cfg.guard_margin - instant:
            return Trigger("guard", f"measured margin {f_meas - self.f_limit:.3f} N in one "
                           f"reading, beyond {self.cfg.instant_sigmas:g} noise std-devs")
        if len(self._f) >= w:
            margin = sum(self._f) / w - self.f_limit
            level = self.guard_level
            if projection != 1.0:  # the threshold widened as the reading's noise, its own way
                level = self.cfg.guard_margin + self._guard_offset / projection
            if margin < level:
                return Trigger("guard", f"measured margin {margin:.3f} N (mean of {w}) below "
                               f"the guard {level:+.3f} N")
        if assumption is not None:
            return Trigger("assumption", assumption)
        widen = math.sqrt(1.0 + (bound_noise / self.noise_std) ** 2) if self.noise_std else 1.0
        if gap < -instant * widen:
            return Trigger("contradiction", f"force sensor {-gap:.3f} N below the certified "
                           f"bound in one reading")
        if self.certified and len(self._gap) >= w:
            gap_mean = sum(self._gap) / w
            if gap_mean < -self.threshold * widen:
                return Trigger("contradiction", f"force sensor {-gap_mean:.3f} N below the "
                               f"certified bound (mean of {w})")
        return None

    def command(self, u: float, xdot: float, trigger: Trigger | None,
                u_nom: float | None = None) -> tuple[float, Mode]:
        """The command to apply given the filter's ``u`` [N], the rate and this step's trigger.

        Call :meth:`trigger` first, with the same step's reading. In ``hold`` only the guard
        retracts again: the bound is already known to be wrong, and the hold does not rely on
        it — nor on the filter's command, which is the wrong bound's: the hold's own command
        applies, or the nominal ``u_nom`` [N] where it presses less (the task asking for less
        force). Its integral runs only while its own command applies (no wind-up).
        """
        self._k += 1
        if trigger is not None and (self.mode == Mode.NORMAL
                                    or (self.mode == Mode.HOLD and trigger.kind == "guard")):
            self.mode = Mode.RETRACT
            self.counts.events.append(FallbackEvent(self._k, trigger.reason))
            self.total_events += 1
        f_mean = sum(self._f) / len(self._f) if self._f else 0.0
        if self.mode == Mode.RETRACT and xdot <= 0.0 and f_mean >= self.f_release:
            self.mode = Mode.HOLD
            self.f_hold, self._integral, self.hold_steps = min(f_mean, 0.0), 0.0, 0
        if self.mode == Mode.NORMAL:
            if self._in_contact and len(self._gap) >= self.window:
                self.counts.bound_checks += 1
                self.counts.bound_misses += sum(self._gap) < 0.0
            return u, Mode.NORMAL
        if self.mode == Mode.RETRACT:
            return self.u_retract, Mode.RETRACT
        cfg = self.cfg
        f = self._f[-1]  # the last reading: a window mean would lag the loop
        error = f - self.f_hold
        hold = (-self.f_hold + cfg.hold_kp * error + cfg.hold_ki * self._integral
                - self.mass * cfg.hold_gain * xdot)
        # moving in at most at hold_speed: back into contact slowly, whatever pushes the axis
        cap = -f + self.mass * cfg.hold_gain * (cfg.hold_speed - xdot)
        self.hold_steps += 1
        if u_nom is not None and u_nom < min(hold, cap):
            return u_nom, Mode.HOLD
        if cap < hold:
            return cap, Mode.HOLD
        self._integral += error * self.dt
        return hold, Mode.HOLD
