"""Contact laws along the penetration axis: Kelvin-Voigt (eqs. 42, 43) and Hunt-Crossley (eq. 46).

Sign convention (DESIGN §2): penetration ``x > 0`` is contact; the force ``f_c`` of the surface
on the robot is negative when pressing, zero out of contact, and never positive (a surface
cannot pull).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from robot_safety.config import ContactTrueConfig


class ContactModel(ABC):
    """A normal contact law ``f_c(x, xdot)`` [N]."""

    @abstractmethod
    def force(self, x: float, xdot: float) -> float:
        """Contact force [N] at penetration ``x`` [m] and rate ``xdot`` [m/s]; ``<= 0``."""

    def equilibrium_penetration(self, f: float) -> float:
        """Static penetration [m] at which the law gives force ``f`` [N] (``f <= 0``)."""
        if f > 0.0:
            raise ValueError(f"a surface cannot pull: force {f} N > 0")
        lo, hi = 0.0, 1.0
        for _ in range(200):  # bisection: monotone static law
            mid = 0.5 * (lo + hi)
            if self.force(mid, 0.0) > f:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)


@dataclass(frozen=True)
class KelvinVoigt(ContactModel):
    """Linear spring-damper ``f_c = -k x - b xdot`` (eq. 43), clamped to ``f_c <= 0``.

    Attributes:
        stiffness: k [N/m].
        damping: b [N s/m].
    """

    stiffness: float
    damping: float

    def force(self, x: float, xdot: float) -> float:
        """Contact force [N]."""
        if x <= 0.0:
            return 0.0
        return min(0.0, -self.stiffness * x - self.damping * xdot)


@dataclass(frozen=True)
class HuntCrossley(ContactModel):
    """Hunt-Crossley law ``f_c = -k_hc x^n - b_hc xdot x^n`` (eq. 46), clamped to ``f_c <= 0``.

    Attributes:
        stiffness: k_hc [N/m^n].
        damping: b_hc [N s/m^(n+1)].
        exponent: n [-].
    """

    stiffness: float
    damping: float
    exponent: float

    def force(self, x: float, xdot: float) -> float:
        """Contact force [N]."""
        if x <= 0.0:
            return 0.0
        xn = float(np.power(x, self.exponent))
        return min(0.0, -self.stiffness * xn - self.damping * xdot * xn)


def make_contact_law(cfg: ContactTrueConfig) -> ContactModel:
    """The TRUE contact law named by ``contact.true`` (shared by every plant)."""
    if cfg.law == "kelvin_voigt":
        return KelvinVoigt(stiffness=cfg.k, damping=cfg.b)
    return HuntCrossley(stiffness=cfg.k, damping=cfg.b, exponent=cfg.n)
