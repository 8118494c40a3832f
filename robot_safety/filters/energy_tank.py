"""Energy tank, a practitioner baseline: the controller may inject at most the energy of a tank.

Passivity-based force limiting after Ferraguti, Secchi & Fantuzzi ("A tank-based approach to
impedance control with variable stiffness", ICRA 2013) and Ferraguti, Preda et al. (IEEE T-RO
2015), with the CBF on the tank's energy of Ferraguti et al. (IEEE RA-L 2020), sized as they and
Benzi, Ferraguti & Secchi (arXiv:2304.14059, 2023) size it for ISO/TS 15066: the energy a spring
of stiffness ``k`` stores at the permissible force ``F``, ``E = F^2 / (2 k)``. Not from the paper
this package implements (docs/method.md §14).
"""

from __future__ import annotations

import math
from array import array

import numpy as np

from robot_safety.barrier import ContactForceBarrier
from robot_safety.errors import ConfigError
from robot_safety.filters.base import FilterOutput, SafetyFilter
from robot_safety.filters.registry import FilterContext, register_filter
from robot_safety.plants.base import AxisState

#: The tank's floor ``epsilon`` as a fraction of its capacity: below it the tank pays for no
#: command, and the reserve takes up what a step does beyond its prediction.
FLOOR: float = 0.01


def _sublevel(a: float, b: float, c: float) -> tuple[float, float]:
    """``{u : a u^2 + b u <= c}`` for ``a > 0`` as ``(lo, hi)`` (empty: ``lo > hi``).

    The roots in the form without cancellation; for ``c >= 0`` the interval holds ``u = 0``.
    """
    disc = b * b + 4.0 * a * c
    if disc < 0.0:
        return math.inf, -math.inf
    q = -0.5 * (b + math.copysign(math.sqrt(disc), b))
    if q == 0.0:  # b = 0 = c: only u = 0
        return 0.0, 0.0
    r1, r2 = q / a, -c / q
    return min(r1, r2), max(r1, r2)


class EnergyTank(SafetyFilter):
    """Tank energy ``T`` [J]; each command drains it by the work it does on the axis.

    Capacity, start (full at every episode) and floor::

        T_max = (|f_limit| - margin)^2 / (2 k_model),   T_0 = T_max,   epsilon = 0.01 T_max

    ``T_max`` is the energy the model's spring stores at ``|f_limit| - margin``, the form
    ISO/TS 15066 gives the energy transferred at a permissible force (``E = F^2 / (2 k)``).

    Tank dynamics: Ferraguti et al.'s tank ``x_t`` in energy form (``T = x_t^2 / 2``), ``dT/dt
    = -u xdot``, the power the command injects (the nominal controller's damping ``-kd xdot``
    is part of ``u``, so what it dissipates is credited as their tank credits its damping), and
    their ``sigma``: the tank stores nothing beyond its capacity. In sampled time a command
    held over a step at constant acceleration does the work ``u_k (xdot_k + xdot_{k+1}) dt /
    2``, which the filter books from the measured rates::

        T_{k+1} = min(T_max, T_k - u_k (xdot_k + xdot_{k+1}) dt / 2)

    (Booking ``u_k xdot_k dt`` instead misses the work a large command does within the step at
    a small rate: on the paper's case 2 with n = 0.9 such a tank booked its 26 mJ while the
    commands did 50 mJ.)

    The command is the one nearest ``u_nom`` that keeps the tank above its floor, predicted
    with the axis model ``m xddot = u + f_meas`` over the step: the step's work may not empty
    the reserve ``h = T_k - epsilon``, and the power at its end obeys the CBF condition
    ``dh/dt >= -alpha h`` on the tank (Ferraguti et al. 2020), which brings it down to the
    floor smoothly instead of in one step::

        u_k = argmin (u - u_nom)^2   s.t.   W_k(u) <= max(h, 0),   P_{k+1}(u) <= alpha h,
                                            u_min <= u <= u_max
        W_k(u) = u (xdot_k + (u + f_k) dt / (2 m)) dt,   P_{k+1}(u) = u (xdot_k + (u + f_k) dt / m)

    Both are parabolas in ``u``. With ``h >= 0`` both sublevel sets are intervals holding
    ``u = 0``, so with ``u_min <= 0 <= u_max`` the problem is feasible; at the floor only
    commands predicted to do no work pass (their rule: the tank pays for nothing once it is
    down to ``epsilon``). A step that did more work than predicted (the arm's inner loop
    applies a force other than ``u``) leaves a deficit ``h < 0``, which the power condition
    asks back at the rate ``alpha |h|``; when one step cannot return that much the problem is
    infeasible and the filter applies the command of least end power, ``u = -(xdot + f dt /
    m) m / (2 dt)``.

    What it bounds: started at rest, the energy injected is ``m xdot^2 / 2 + V_surface +
    (dissipated) <= T_max``, so a Kelvin-Voigt surface of the model's stiffness stores at most
    ``T_max`` and its spring force stays below ``|f_limit| - margin``. Nothing bounds the
    damping part of the force (an impact), nor a surface stiffer than ``k_model`` at the same
    energy (``F = sqrt(2 k T_max)``); the surface's own dissipation is lost to the tank, and on
    the arm the force the inner loop applies differs from ``u``.

    The step's ``constraint`` is the smaller slack of the two conditions (``max(h, 0) - W_k``,
    ``alpha h - P_{k+1}``); ``h`` is the paper's model barrier at the measured state, as for
    ``none``. :meth:`arrays` gives ``tank_energy``, the tank at the start of every step of the
    episode.

    Args:
        barrier: the paper's barrier (for the recorded ``h`` only).
        theta0: model parameters ``[k, b]``.
        f_limit: force limit [N] (negative).
        margin: how far inside the limit the tank's force sits [N], ``0 <= margin < |f_limit|``.
        stiffness: the model surface's stiffness ``k_model`` [N/m].
        mass: the axis mass ``m`` [kg].
        dt: control period [s].
        alpha: class-K gain of the tank's CBF condition [1/s].
        u_min: input lower bound [N], at most 0.
        u_max: input upper bound [N], at least 0.

    Raises:
        ValueError: ``f_limit >= 0``, a margin outside ``[0, |f_limit|)``, a non-positive
            stiffness, mass, period or gain, or input bounds that exclude ``u = 0``.
    """

    name = "energy_tank"

    def __init__(self, barrier: ContactForceBarrier | None, theta0: np.ndarray, f_limit: float,
                 margin: float, stiffness: float, mass: float, dt: float, alpha: float,
                 u_min: float, u_max: float) -> None:
        if not f_limit < 0.0:
            raise ValueError(f"f_limit must be negative (pressing), got {f_limit}")
        if not 0.0 <= margin < -f_limit:
            raise ValueError(f"tank margin must be in [0, |f_limit|) = [0, {-f_limit:g}) N, "
                             f"got {margin}")
        for what, value in (("model stiffness [N/m]", stiffness), ("axis mass [kg]", mass),
                            ("control period [s]", dt), ("class-K gain [1/s]", alpha)):
            if not (value > 0.0 and math.isfinite(value)):
                raise ValueError(f"the {what} must be positive, got {value}")
        if not u_min <= 0.0 <= u_max:
            raise ValueError(f"the input bounds [{u_min}, {u_max}] N must contain 0 (the "
                             f"command that draws nothing from the tank)")
        super().__init__(barrier, theta0)
        self.f_limit, self.margin, self.stiffness, self.mass = f_limit, margin, stiffness, mass
        self.dt, self.alpha, self.u_min, self.u_max = dt, alpha, u_min, u_max
        self.capacity = (-f_limit - margin) ** 2 / (2.0 * stiffness)  # [J], T_max
        self.floor = FLOOR * self.capacity  # [J], epsilon
        self.energy = self.capacity  # [J], T_k
        self._held: tuple[float, float] | None = None  # last command [N] and the rate it met
        self._trace = array("d")  # this episode's T_k, one per step
        self._limited = 0  # this episode's steps where the tank changed the command

    def reset_episode(self) -> None:
        """Fill the tank and start the episode's trace."""
        self.energy = self.capacity
        self._held = None
        self._trace = array("d")
        self._limited = 0

    @property
    def reserve(self) -> float:
        """``h = T_k - epsilon`` [J]: what the tank may still pay (negative: a deficit)."""
        return self.energy - self.floor

    def predicted_work(self, meas: AxisState, u: float) -> float:
        """``W_k(u)`` [J]: the work command ``u`` [N] is predicted to do over the step."""
        return u * (meas.xdot + (u + meas.f) * self.dt / (2.0 * self.mass)) * self.dt

    def predicted_power(self, meas: AxisState, u: float) -> float:
        """``P_{k+1}(u)`` [W]: the power of command ``u`` [N] at the end of the step."""
        return u * (meas.xdot + (u + meas.f) * self.dt / self.mass)

    def admissible(self, meas: AxisState) -> tuple[float, float]:
        """The commands ``[lo, hi]`` [N] the tank admits this step (empty: ``lo > hi``).

        ``W_k(u) <= max(h, 0)`` and ``P_{k+1}(u) <= alpha h``; empty when a deficit asks more
        back than one step can return.
        """
        dt, m, h = self.dt, self.mass, self.reserve
        lo1, hi1 = _sublevel(dt * dt / (2.0 * m), meas.xdot * dt + meas.f * dt * dt / (2.0 * m),
                             max(h, 0.0))
        lo2, hi2 = _sublevel(dt / m, meas.xdot + meas.f * dt / m, self.alpha * h)
        return max(lo1, lo2), min(hi1, hi2)

    def solve(self, meas: AxisState, u_nom: float) -> FilterOutput:
        """Book the last step's work, then the command nearest ``u_nom`` the tank admits."""
        if self._held is not None:
            u_prev, xdot_prev = self._held
            work = u_prev * (xdot_prev + meas.xdot) * self.dt / 2.0
            self.energy = min(self.capacity, self.energy - work)
        lo, hi = self.admissible(meas)
        lo, hi = max(lo, self.u_min), min(hi, self.u_max)
        feasible = lo <= hi
        if feasible:
            u = min(max(u_nom, lo), hi)
        else:  # a deficit: return what one step can, the command of least end power
            vertex = -(meas.xdot + meas.f * self.dt / self.mass) * self.mass / (2.0 * self.dt)
            u = min(max(vertex, self.u_min), self.u_max)
        limited = u != u_nom
        self._limited += int(limited)
        self._held = (u, meas.xdot)
        out = super().solve(meas, u)
        h = self.reserve
        out.feasible = feasible
        out.constraint = min(max(h, 0.0) - self.predicted_work(meas, u),
                             self.alpha * h - self.predicted_power(meas, u))
        out.status = ("tank-limited" if feasible else "tank-deficit") if limited else \
            "pass-through"
        return out

    def after_step(self, dt: float) -> None:
        """Record the tank as this step's command saw it."""
        self._trace.append(self.energy)

    def stats(self) -> dict[str, object]:
        """The capacity, the lowest level of the last episode and its tank-limited steps."""
        low = min(self._trace) if self._trace else self.energy
        return {"tank_capacity_J": self.capacity, "tank_energy_min_J": low,
                "tank_limited_steps": self._limited}

    def arrays(self) -> dict[str, np.ndarray]:
        """``tank_energy``: the tank at the start of every step of the last episode [J]."""
        return {"tank_energy": np.array(self._trace, dtype=float)}


@register_filter("energy_tank", "baseline: energy tank (Ferraguti et al.) holding the model "
                 "spring's energy at |f_limit| - baselines.tank_margin")
def _build(ctx: FilterContext) -> EnergyTank:
    cfg, fc = ctx.cfg, ctx.cfg.filter
    if not fc.u_min <= 0.0 <= fc.u_max:
        raise ConfigError(f"energy_tank: filter.u_min = {fc.u_min:g} and filter.u_max = "
                          f"{fc.u_max:g} N must bracket 0, the command that draws nothing from "
                          f"the tank")
    return EnergyTank(ctx.barrier, ctx.theta0, cfg.f_limit, cfg.baselines.tank_margin,
                      stiffness=cfg.contact.model.k, mass=ctx.mass, dt=cfg.sim.dt,
                      alpha=fc.alpha, u_min=fc.u_min, u_max=fc.u_max)
