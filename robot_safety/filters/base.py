"""The safety-filter interface and the constraint terms every CBF-family filter shares.

A filter maps the nominal command ``u_nom`` to ``u_safe`` by solving the scalar safety problem
(:mod:`robot_safety.solvers.problem`) built from the barrier's Lie derivatives, optionally with
the adaptive ``lambda`` (eq. 12), the RaCBF tightening (eq. 9) and the GP terms (eq. 21/25)::

    dh/ds (f + F lambda + g u) + mu(s, u) - beta sigma(s, u) + alpha (h - c) >= 0

Adding a filter needs a subclass, not a change to the simulation loop.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from robot_safety.barrier import BarrierTerms, ContactForceBarrier
from robot_safety.filters.registry import FilterContext, register_filter
from robot_safety.filters.safeguard import Mode, Safeguard
from robot_safety.plants.base import AxisState
from robot_safety.solvers import ScalarSafetyProblem, SolverFn, make_solver
from robot_safety.solvers.problem import finalize

log = logging.getLogger(__name__)

#: A filter without a GP: mean coefficients, beta and variance factor (read-only).
_NO_GP: tuple[np.ndarray, float, np.ndarray] = (np.zeros(2), 0.0, np.zeros((2, 2)))
_NO_GP[0].flags.writeable = False
_NO_GP[2].flags.writeable = False


@dataclass(slots=True)
class FilterOutput:
    """One step of a safety filter.

    Attributes:
        u: command to apply [N] (finite even when infeasible).
        feasible: the constraint held at ``u``.
        h: barrier value the filter saw [N].
        constraint: constraint left side at ``u``.
        gp_mu: GP mean at ``(s, u)`` (NaN-free; 0 without a GP).
        gp_sigma: GP standard deviation at ``(s, u)`` (0 without a GP).
        status: solver status text.
        f_bound: the filter's certified lower bound of the force at the measured state [N]
            (NaN for filters that certify none); its safeguard checks it against the sensor.
        f_bound_noise: the std-dev of ``f_bound`` that the measured state's noise causes [N]
            (the safeguard's contradiction tests widen by it).
        mode: the safeguard's state (0 the filter's own command, 1 retract, 2 hold; see
            :mod:`robot_safety.filters.safeguard`).
    """

    u: float
    feasible: bool
    h: float
    constraint: float
    gp_mu: float = 0.0
    gp_sigma: float = 0.0
    status: str = "pass-through"
    f_bound: float = math.nan
    f_bound_noise: float = 0.0
    mode: int = 0


def _unusable(meas: AxisState, u_nom: float) -> str | None:
    """Which input of a filter step is not a finite number, or None."""
    try:
        values = (("x", float(meas.x)), ("xdot", float(meas.xdot)), ("f", float(meas.f)),
                  ("u_nom", float(u_nom)))
    except (AttributeError, TypeError, ValueError):
        return f"a state ({type(meas).__name__}) and u_nom must be numbers"
    bad = [f"{name} = {value}" for name, value in values if not math.isfinite(value)]
    return f"non-finite {', '.join(bad)}" if bad else None


@dataclass(frozen=True)
class StepRecord:
    """What an episode keeps of a step for learning.

    Attributes:
        s_meas: measured ``[x, xdot]`` [m, m/s].
        f_meas: measured contact force [N].
        u: the command applied [N].
        s_true, f_true: the TRUE state and force, known only in simulation; used only by the
            paper's oracle data (``gp.data = "oracle"``).
        mode: the filter's safeguard state at the step (``FilterOutput.mode``).
        law_sample: ``AxisState.law_sample`` of the measurement.
    """

    s_meas: np.ndarray
    f_meas: float
    u: float
    s_true: np.ndarray | None = None
    f_true: float | None = None
    mode: int = 0
    law_sample: bool = True

    @classmethod
    def measured(cls, meas: AxisState, u: float, mode: int = 0) -> StepRecord:
        """A record of what a real controller has: the measurement and the applied command."""
        return cls(np.array([meas.x, meas.xdot]), float(meas.f), float(u), mode=int(mode),
                   law_sample=meas.law_sample)


class SafetyFilter:
    """Base class: pass-through (the ``none`` filter) plus the hooks the control loop calls.

    :meth:`filter` is the step a loop calls: it conditions the measurement (:meth:`sense`),
    solves the filter's own safety problem (:meth:`solve`, what a subclass provides) and, for a
    filter with a :class:`~robot_safety.filters.safeguard.Safeguard`, lets the safeguard test
    the reading and the filter's assumptions (:meth:`check_assumptions`) and take over with
    its fallback when they fail.

    Attributes:
        name: registry name.
        is_socp: whether the filter's safety problem is an SOCP (it needs an SOCP solver).
        has_gp: whether the filter has a GP (its trajectory records ``gp_mu``/``gp_sigma``).
        learns: whether the filter runs episodic learning.
        adaptive: whether ``theta_hat`` is adapted (otherwise it is the fixed model).
        convergence: why :meth:`learning_converged` last said done ("converged", or "no
            contact": an episode that never touched the part shows no convergence).
    """

    name = "none"
    is_socp = False
    has_gp = False
    learns = False
    adaptive = False
    barrier_name = "model"
    safeguard: Safeguard | None = None
    convergence = "converged"

    def __init__(self, barrier: ContactForceBarrier | None, theta0: np.ndarray) -> None:
        self.barrier = barrier
        self.theta0 = np.asarray(theta0, dtype=float).copy()
        if barrier is not None:
            self.barrier_name = barrier.mode

    @property
    def theta_hat(self) -> np.ndarray:
        """Current parameter estimate ``[k, b]`` (the fixed model for non-adaptive filters)."""
        return self.theta0

    def reset_episode(self) -> None:
        """Called before every episode (the safeguard hands control back to the filter)."""
        if self.safeguard is not None:
            self.safeguard.reset()

    def reference(self, f_des: float) -> float:
        """The force reference the nominal controller tracks this step [N] (default: ``f_des``).

        Called once per step before the nominal controller; a filter that shapes the reference
        (``clip``) returns its own. The trajectory keeps the scenario's ``f_des``.
        """
        return f_des

    def safest_input(self) -> float:
        """The command a guard applies when nothing can be computed [N]: the least pressing.

        ``u_min`` for a filter with input bounds (pulling away from the surface), 0 N (no
        command) for the pass-through.
        """
        return float(getattr(self, "u_min", 0.0))

    def filter(self, meas: AxisState, u_nom: float) -> FilterOutput:
        """Map ``u_nom`` [N] to the command to apply, the safeguard's fallback included.

        Guarded: a non-finite (or non-numeric) state or ``u_nom``, arithmetic that overflows,
        or a result whose command is non-finite or whose barrier is infinite, returns
        ``feasible=False``, a ``status`` saying why and :meth:`safest_input` — never a silent
        pass, never an exception from the arithmetic of a filter step.
        """
        problem = _unusable(meas, u_nom)
        if problem is None:
            try:
                out = self._step(meas, u_nom)
            except (ArithmeticError, ValueError) as exc:  # overflow of a huge state
                problem = f"arithmetic failed on this state ({type(exc).__name__}: {exc})"
            else:
                if math.isfinite(out.u) and not (math.isinf(out.h)
                                                 or math.isinf(out.constraint)):
                    return out
                problem = (f"the step's result is not finite (u = {out.u:.3g}, h = "
                           f"{out.h:.3g}, constraint = {out.constraint:.3g})")
        return FilterOutput(u=self.safest_input(), feasible=False, h=math.nan,
                            constraint=math.nan, status=f"unusable input: {problem}")

    def _step(self, meas: AxisState, u_nom: float) -> FilterOutput:
        """:meth:`filter` on a usable input: sense, solve, the safeguard's test and fallback."""
        meas = self.sense(meas)
        out = self.solve(meas, u_nom)
        guard = self.safeguard
        if guard is None:
            self.observe(meas, out)
            return out
        trigger = guard.trigger(meas.f, out.f_bound, self.check_assumptions(meas, out),
                                out.f_bound_noise, meas.projection)
        u, mode = guard.command(out.u, meas.xdot, trigger, u_nom)
        if guard.wants_relearn() and self.relearn_online(meas):
            guard.resume()
            out = self.solve(meas, u_nom)
            mode = Mode.NORMAL
        if mode != Mode.NORMAL:
            out.u, out.mode = u, int(mode)
            out.status = f"fallback {mode.name.lower()}"
        self.observe(meas, out)
        return out

    def observe(self, meas: AxisState, out: FilterOutput) -> None:
        """What the step applied (after the safeguard): for a filter that learns online."""

    def relearn_online(self, meas: AxisState) -> bool:
        """Re-fit on this episode's data while the safeguard holds; True to take over again.

        A filter that cannot learn within an episode returns False (the default): it holds
        until the next episode.
        """
        return False

    def sense(self, meas: AxisState) -> AxisState:
        """The measurement the filter works on (e.g. a tared force); as given by default."""
        return meas

    def solve(self, meas: AxisState, u_nom: float) -> FilterOutput:
        """The filter's own command for ``u_nom`` (pass-through here)."""
        if self.barrier is None:
            return FilterOutput(u=u_nom, feasible=True, h=math.nan, constraint=math.nan)
        h = self.barrier.value(meas.x, meas.xdot, meas.f, self.theta_hat)
        return FilterOutput(u=u_nom, feasible=True, h=h, constraint=h)

    def check_assumptions(self, meas: AxisState, out: FilterOutput) -> str | None:
        """A failed online check of the filter's assumptions at this step, or None."""
        return None

    def after_step(self, dt: float) -> None:
        """Called after the plant advanced one step (adaptation)."""

    def learning_converged(self, records: list[StepRecord]) -> bool:
        """Whether the complete episode ``records`` may end learning (a filter may ask more)."""
        return True

    def learning_exhausted(self) -> bool:
        """Whether learning can add nothing more (the next episode is then the last)."""
        return False

    def end_episode(self, records: list[StepRecord], dt: float, rng: np.random.Generator,
                    ) -> dict[str, object]:
        """Called after every episode with its records; returns learning statistics."""
        return {}

    def stats(self) -> dict[str, object]:
        """Filter-specific numbers for ``summary.json``."""
        return {}

    def arrays(self) -> dict[str, np.ndarray]:
        """Filter-specific arrays for ``trajectory.npz`` (e.g. a GP posterior slice)."""
        return {}


class BarrierFilter(SafetyFilter):
    """CBF-family filter: builds the scalar safety problem and solves it.

    Subclasses provide ``lam`` (the parameters in ``F lambda``), ``tightening`` (``c``) and the
    GP prediction; the problem construction is shared.

    Args:
        barrier: the contact-force barrier.
        theta0: model parameters ``[k, b]``.
        alpha: linear class-K gain [1/s].
        u_min: input lower bound [N].
        u_max: input upper bound [N].
        solver: backend name (see :func:`robot_safety.solvers.make_solver`).
    """

    name = "cbf"

    def __init__(self, barrier: ContactForceBarrier, theta0: np.ndarray, alpha: float,
                 u_min: float, u_max: float, solver: str = "auto") -> None:
        super().__init__(barrier, theta0)
        self.barrier: ContactForceBarrier = barrier
        self.alpha, self.u_min, self.u_max = alpha, u_min, u_max
        self._solve: SolverFn = make_solver(solver, self.is_socp)
        self._terms: BarrierTerms | None = None  # of the last filter() step, for after_step

    # -- pieces a subclass may override ---------------------------------------------------
    def lam(self, terms: BarrierTerms) -> np.ndarray:
        """Parameters used in ``F(s) lambda`` (fixed model: ``theta0``)."""
        return self.theta_hat

    def tightening(self) -> float:
        """``c`` in ``alpha (h - c)`` (0 without robustness)."""
        return 0.0

    def gp_terms(self, s: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
        """GP mean coefficients (2,), beta and the 2x2 variance factor (zeros without a GP)."""
        return np.zeros(2), 0.0, np.zeros((2, 2))

    # -- shared construction --------------------------------------------------------------
    def compose(self, meas: AxisState, u_nom: float,
                ) -> tuple[ScalarSafetyProblem, BarrierTerms, np.ndarray]:
        """The step's safety problem, the barrier terms and the GP mean coefficients (2,).

        Pure: nothing is stored (:meth:`filter` keeps the terms for :meth:`after_step`).
        """
        terms = self.barrier.terms(meas.x, meas.xdot, meas.f, self.theta_hat)
        if self.has_gp:
            mean, beta, R = self.gp_terms(np.array([meas.x, meas.xdot]))
        else:
            mean, beta, R = _NO_GP
        lam0, lam1 = self.lam(terms).tolist()
        lF0, lF1 = terms.lF.tolist()
        m0, m1 = mean.tolist()
        a = (terms.lf + lF0 * lam0 + lF1 * lam1 + self.alpha * (terms.h - self.tightening())
             + m0)
        b = terms.lg + m1
        prob = ScalarSafetyProblem.cone(u_nom, a, b, self.u_min, self.u_max, beta,
                                        *R.ravel().tolist())
        return prob, terms, mean

    def build(self, meas: AxisState, u_nom: float) -> ScalarSafetyProblem:
        """The step's safety problem (inspectable before solving; nothing is stored)."""
        return self.compose(meas, u_nom)[0]

    @property
    def last_terms(self) -> BarrierTerms:
        """Barrier terms of the last :meth:`filter` step (the state the adaptation updates at)."""
        if self._terms is None:
            raise RuntimeError(f"{self.name}: no step filtered yet")
        return self._terms

    def solve(self, meas: AxisState, u_nom: float) -> FilterOutput:
        """Build and solve; never raises on solver trouble (fallback, counted by the loop)."""
        prob, terms, mean = self.compose(meas, u_nom)
        self._terms = terms
        try:
            sol = self._solve(prob)
        except Exception as exc:  # a backend failure must not stop the robot: fall back
            log.warning("%s: solver failed (%s); applying the fallback input", self.name, exc)
            sol = finalize(prob, None, f"solver error: {type(exc).__name__}", "error", 0.0)
        m0, m1 = mean.tolist()
        return FilterOutput(u=sol.u, feasible=sol.feasible, h=terms.h,
                            constraint=sol.constraint,
                            gp_mu=m0 + m1 * sol.u, gp_sigma=prob.sigma(sol.u),
                            status=sol.status)


@register_filter("none", "the nominal force controller, unfiltered")
def _build_none(ctx: FilterContext) -> SafetyFilter:
    return SafetyFilter(ctx.barrier, ctx.theta0)
