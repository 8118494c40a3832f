"""Contact laws along the penetration axis: Kelvin-Voigt (eq. 43), Hunt-Crossley (eq. 46), layered.

:data:`CONTACT_LAWS` (:data:`robot_safety.registry.CONTACT_LAWS`) maps ``contact.true.law`` to a
builder; :func:`register_contact_law` adds one (a :class:`ContactModel` subclass and its builder,
in one module), with a config section of its own if it has keys beyond ``contact.true``.

Sign convention (docs/method.md §1): penetration ``x > 0`` is contact; the force ``f_c`` of the
surface on the robot is negative when pressing, zero out of contact, and never positive (a
surface cannot pull).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from robot_safety.config import ContactTrueConfig, ScenarioConfig
from robot_safety.errors import ConfigError, ScenarioError
from robot_safety.registry import CONTACT_LAWS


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
        try:
            xn = float(x) ** self.exponent  # libm's pow: np.power on a scalar costs 20x more
        except OverflowError:  # a blown-up state: the force is beyond any number
            return -math.inf
        return min(0.0, -self.stiffness * xn - self.damping * xdot * xn)


@dataclass(frozen=True)
class Layered(ContactModel):
    """A soft layer on a stiff substrate: Kelvin-Voigt whose stiffness steps up at a depth.

    ``f_c = -k x - b xdot`` down to ``x = depth``, then ``f_c = -k depth - k_deep (x - depth) -
    b xdot`` (continuous force, the stiffness jumping from ``k`` to ``k_deep``), clamped to
    ``f_c <= 0``: a coating, a rubber pad on a steel plate, a thin part on its fixture.

    Attributes:
        stiffness: k of the layer [N/m].
        damping: b [N s/m].
        depth: layer thickness [m].
        deep_stiffness: k_deep of the substrate [N/m].
    """

    stiffness: float
    damping: float
    depth: float
    deep_stiffness: float

    def force(self, x: float, xdot: float) -> float:
        """Contact force [N]."""
        if x <= 0.0:
            return 0.0
        if x <= self.depth:
            static = -self.stiffness * x
        else:
            static = -self.stiffness * self.depth - self.deep_stiffness * (x - self.depth)
        return min(0.0, static - self.damping * xdot)


#: Largest ``omega dt`` of the contact oscillation an integration step may take: semi-implicit
#: Euler is stable below 2 and its frequency error at 0.3 is below 1 %.
MAX_OMEGA_DT: float = 0.3


def contact_stiffness_at(law: ContactModel, f: float) -> tuple[float, float]:
    """Local stiffness ``|df/dx|`` [N/m] and damping ``|df/dxdot|`` [N s/m] at static force ``f``.

    Evaluated at the static penetration of ``f`` (the deepest the scenario is meant to go) by a
    central difference of the law.
    """
    x = law.equilibrium_penetration(f)
    h = 1e-3 * x if x > 0.0 else 1e-9
    k = abs(law.force(x + h, 0.0) - law.force(max(x - h, 0.0), 0.0)) / (x + h - max(x - h, 0.0))
    dv = 1e-4
    b = abs(law.force(x, dv) - law.force(x, -dv)) / (2.0 * dv) if x > 0.0 else 0.0
    return k, b


def check_integrable(law: ContactModel, f_limit: float, mass: float, dt_sub: float,
                     remedy: str) -> None:
    """Raise :class:`ScenarioError` when a step of ``dt_sub`` cannot resolve the contact.

    The contact oscillation at twice the limit force, ``omega = sqrt(k / mass)``, must satisfy
    ``omega dt_sub <= MAX_OMEGA_DT``, and the damping ``b dt_sub / mass <= MAX_OMEGA_DT``.

    Args:
        law: the TRUE contact law.
        f_limit: force limit [N].
        mass: the mass the contact acts on [kg].
        dt_sub: integration step [s].
        remedy: what to change, with ``{factor}`` (the step's reduction factor) and ``{mass}``
            (the smallest mass that passes, [kg]) filled in.
    """
    k, b = contact_stiffness_at(law, 2.0 * f_limit)
    omega_dt = math.sqrt(k / mass) * dt_sub
    damp_dt = b * dt_sub / mass
    if omega_dt > MAX_OMEGA_DT or damp_dt > MAX_OMEGA_DT:
        factor = math.ceil(min(max(omega_dt, damp_dt) / MAX_OMEGA_DT, 1e300))
        mass_needed = max(k * (dt_sub / MAX_OMEGA_DT) ** 2, b * dt_sub / MAX_OMEGA_DT)
        stiff = omega_dt > MAX_OMEGA_DT
        ratio = (f"omega dt = {omega_dt:.3g}" if stiff else f"damping b dt / m = {damp_dt:.3g}")
        key = "contact.true.k" if stiff else "contact.true.b"
        raise ScenarioError(
            f"the contact (stiffness {k:.3g} N/m, damping {b:.3g} N s/m at {2 * f_limit:.3g} N, "
            f"on {mass:.3g} kg) is too {'stiff' if stiff else 'damped'} for an integration step "
            f"of {dt_sub * 1e3:.3g} ms ({ratio}, at most {MAX_OMEGA_DT}): lower {key}, or "
            + remedy.format(factor=f"{factor:.3g}", mass=f"{mass_needed:.3g}"))


#: What a registered law is: ``build(cfg.contact.true)``, or ``build(cfg.contact.true, section)``
#: for a law that owns a config section.
ContactLawBuilder = Callable[..., ContactModel]


def register_contact_law(name: str, build: ContactLawBuilder | None = None, *,
                         description: str = "", section: str = "",
                         config: type | None = None) -> Any:
    """Make ``contact.true.law = name`` build its law with ``build(cfg.contact.true)``.

    Without ``build`` it returns a decorator that registers the function.

    Args:
        name: the ``contact.true.law`` name.
        build: the builder.
        description: one line for ``robot-safety list``.
        section: the config section it owns (default: ``name`` when ``config`` is given).
        config: that section's frozen dataclass (fields made with
            :func:`robot_safety.config.setting`): the law is built as
            ``build(cfg.contact.true, cfg.section(section))``.
    """
    return CONTACT_LAWS.register(name, build, description=description, section=section,
                                 config=config)


register_contact_law("kelvin_voigt", lambda c: KelvinVoigt(stiffness=c.k, damping=c.b),
                     description="linear spring-damper (eq. 43): contact.true.k, b")
register_contact_law("hunt_crossley",
                     lambda c: HuntCrossley(stiffness=c.k, damping=c.b, exponent=c.n),
                     description="Hunt-Crossley (eq. 46): contact.true.k, b, n")
register_contact_law("layered", lambda c: Layered(stiffness=c.k, damping=c.b,
                                                  depth=c.layer_depth,
                                                  deep_stiffness=c.k_deep),
                     description="a soft layer on a stiff substrate: contact.true.k, b, "
                                 "layer_depth, k_deep")


def make_contact_law(cfg: ScenarioConfig | ContactTrueConfig) -> ContactModel:
    """The TRUE contact law named by ``contact.true`` (shared by every plant).

    Args:
        cfg: the scenario (a law that owns a section reads it from there), or its
            ``contact.true`` section alone.

    Raises:
        ConfigError: an unregistered law, or a law that owns a section given
            ``contact.true`` alone.
    """
    true = cfg.contact.true if isinstance(cfg, ScenarioConfig) else cfg
    entry = CONTACT_LAWS.entry(true.law)
    build = CONTACT_LAWS[true.law]
    if not entry.section:
        return build(true)
    if not isinstance(cfg, ScenarioConfig):
        raise ConfigError(f"contact.true.law = '{true.law}' reads its section "
                          f"[{entry.section}]: build it with make_contact_law(cfg), cfg the "
                          f"scenario")
    return build(true, cfg.section(entry.section))
