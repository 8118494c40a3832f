"""The contact-axis plant interface shared by the 1-D point mass and the 7-DoF arm.

Every safety filter works on one axis: the penetration ``x`` along the surface's inward normal,
its rate ``xdot`` and the normal contact force ``f_c`` (docs/method.md §1). A plant turns the outer
loop's commanded normal force ``u`` [N] into motion along that axis (eq. 40 / 44) and reports
both what the controller measures and the TRUE state used for every reported metric.
"""

from __future__ import annotations

import math
import numbers
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from robot_safety.faults import SensorFaults

#: Largest |penetration| [m] and |penetration rate| [m/s] of a run that has not blown up.
MAX_ABS_PENETRATION: float = 100.0
MAX_ABS_RATE: float = 10.0


@dataclass(frozen=True)
class AxisState:
    """Contact-axis state.

    Attributes:
        x: penetration along the inward normal [m] (``> 0`` is contact).
        xdot: penetration rate [m/s].
        f: normal contact force [N] (negative when pressing).
        projection: 1 when the reading measures the axis's contact law at ``x``; below 1 the
            reading is the force along the axis divided by it, an upper bound on several
            contacts' summed force (a ball in a concave corner: its noise is ``1 /
            projection`` times the sensor's, and a learning filter does not learn from it).
        off_model: the step is no sample of the axis's models: the force and the axis's
            acceleration are not functions of ``(x, xdot, u)`` there. The MuJoCo plant sets
            it where another part of the workpiece lies within the controller's guards'
            reach (the guards and the feed hold act on the tool, and the axis may switch to
            that part within a step). Filtered as any other step; a learning filter does not
            learn from it.
    """

    x: float
    xdot: float
    f: float
    projection: float = 1.0
    off_model: bool = False

    @property
    def law_sample(self) -> bool:
        """The step is a sample of the axis's models.

        The contact law read along one part's axis (``projection == 1``), on the axis's
        models (``off_model`` False).
        """
        return self.projection == 1.0 and not self.off_model

    def __post_init__(self) -> None:
        """Refuse what is not a real number (NaN and infinities are states a guard flags)."""
        if type(self.x) is float and type(self.xdot) is float and type(self.f) is float:
            return  # the usual case, in one test
        for name in ("x", "xdot", "f"):
            value = getattr(self, name)
            if type(value) is not float:
                if isinstance(value, bool) or not isinstance(value, numbers.Real):
                    raise TypeError(f"AxisState.{name}: expected a number, got "
                                    f"{type(value).__name__} {value!r:.40}")
                object.__setattr__(self, name, float(value))


def axis_problem(s: AxisState, prefix: str, max_force: float = math.inf) -> str | None:
    """Which of ``s``'s signals is non-finite or beyond a physical value, or None.

    Args:
        s: an axis state (true or measured).
        prefix: word before each signal's name in the message (e.g. ``"measured "``).
        max_force: largest plausible |force| [N].
    """
    if (abs(s.x) <= MAX_ABS_PENETRATION and abs(s.xdot) <= MAX_ABS_RATE
            and abs(s.f) <= max_force):  # the usual case: one comparison each (NaN fails)
        return None
    for name, value, bound in (("penetration x", s.x, MAX_ABS_PENETRATION),
                               ("penetration rate xdot", s.xdot, MAX_ABS_RATE),
                               ("contact force f_c", s.f, max_force)):
        if not math.isfinite(value):
            return f"{prefix}{name} is non-finite ({value})"
        if abs(value) > bound:
            return f"{prefix}{name} = {value:.3g} is beyond {bound:g} (diverging)"
    return None


class AxisPlant(ABC):
    """A plant driven along the contact normal by a commanded force ``u`` [N].

    Attributes:
        dt: control period [s].
        mass: the axis mass ``m`` the outer loop and the filters assume (eq. 40/44) [kg].
        force_noise_std: standard deviation of the force sensor's noise [N] (the sensor's
            specification; the learning loop's stop rules scale with it).
        axis_noise_std: standard deviations of the measured penetration [m] and its rate
            [m/s] (what a certified filter must be robust to).
    """

    dt: float
    mass: float
    force_noise_std: float
    axis_noise_std: tuple[float, float] = (0.0, 0.0)
    #: Its trajectories carry an arm's joints and identity (``q``, ``robot``, ...): a replay can
    #: be drawn from them.
    arm_joints: ClassVar[bool] = False
    _faults: SensorFaults  # the sensor guard: every plant reads its sensors through one

    @abstractmethod
    def reset(self, rng: np.random.Generator) -> None:
        """Return to the start state; ``rng`` drives all measurement noise of the episode."""

    @abstractmethod
    def measured(self) -> AxisState:
        """What the controller sees now (noisy sensors)."""

    @abstractmethod
    def true_state(self) -> AxisState:
        """The TRUE simulated state now (for metrics and the GP oracle only)."""

    @abstractmethod
    def step(self, u: float) -> None:
        """Apply the commanded normal force ``u`` [N] over one control period."""

    def divergence(self) -> str | None:
        """What makes the TRUE state unusable now (non-finite or diverging), or None.

        The axis state must be finite, the penetration within 100 m and its rate within 10 m/s
        (a contact scenario leaves those only when the simulation has blown up).
        """
        return axis_problem(self.true_state(), "")

    def measurement_fault(self) -> str | None:
        """What makes the current measurement beyond any physical reading, or None.

        The axis signals are checked by the simulation loop; a plant adds its own sensors. A
        sensor guard that has rejected too many readings in a row reports a failed sensor.
        """
        return self._faults.failure()

    def hold_task(self, holding: bool) -> None:
        """The safety filter's fallback acts (``holding``) or not, for the coming step.

        A plant with a task of its own along the part (a path) pauses it while the filter
        holds: a feed hold, as a cell stops its path when the safety layer takes over.
        """
        del holding  # a plant without a task of its own has nothing to pause

    def extras(self) -> dict[str, np.ndarray]:
        """TRUE state beyond the axis now, before the step (e.g. ``q, v, p_tcp`` on the arm)."""
        return {}

    def applied(self) -> dict[str, np.ndarray]:
        """Signals of the step just taken (e.g. the clipped torque ``tau`` on the arm)."""
        return {}

    def constants(self) -> dict[str, np.ndarray]:
        """Per-run constants to store in the trajectory (e.g. the plane ``normal``)."""
        return {}

    def counters(self) -> dict[str, int]:
        """Event counters of the current episode (e.g. ``torque_saturated_steps``)."""
        return {}
