"""The contact-axis plant interface shared by the 1-D point mass and the 7-DoF arm.

Every safety filter works on one axis: the penetration ``x`` along the surface's inward normal,
its rate ``xdot`` and the normal contact force ``f_c`` (DESIGN §2). A plant turns the outer
loop's commanded normal force ``u`` [N] into motion along that axis (eq. 40 / 44) and reports
both what the controller measures and the TRUE state used for every reported metric.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AxisState:
    """Contact-axis state.

    Attributes:
        x: penetration along the inward normal [m] (``> 0`` is contact).
        xdot: penetration rate [m/s].
        f: normal contact force [N] (negative when pressing).
    """

    x: float
    xdot: float
    f: float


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
