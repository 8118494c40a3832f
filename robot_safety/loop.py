"""The closed loop of one filter on one plant, with episodic safe learning (Remark 4.1).

:class:`ClosedLoop` is the one loop of the package: the simulator (:func:`robot_safety.sim.
run_filter`), the benchmark, the sweeps and the Python API all drive it, and a plant of the
user's own (an :class:`~robot_safety.plants.base.AxisPlant`) plugs into it. Each control step
it reads the plant's sensors, asks the nominal force controller for ``u_nom``, passes it
through the safety filter (whose own safeguard may take over with its fallback:
:mod:`robot_safety.filters.safeguard`), applies the result and records the step.

An episode always runs the whole horizon: nothing is cut off to hide what follows a
detection. Only a run that is no longer valid ends early (a non-finite or implausible
measurement, command or state: :data:`DIVERGED`). A learning filter hands each episode's
records to ``end_episode`` and learning goes on until an episode is complete — the whole
horizon, every step feasible, no fallback — with the data settled (``learning_converged``,
after at least ``learning.min_episodes``), or ``learning.max_episodes`` is reached. The last
episode is the one reported. A filter that does not learn runs one episode.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from robot_safety.config import LearningConfig
from robot_safety.filters import FilterOutput, SafetyFilter, StepRecord
from robot_safety.filters.safeguard import FallbackEvent
from robot_safety.nominal import NominalForceController
from robot_safety.plants.base import AxisPlant, AxisState, axis_problem
from robot_safety.profiles import ForceProfile
from robot_safety.trajectory import Trajectory

log = logging.getLogger(__name__)

ProgressFn = Callable[[str], None]

#: Stop-reason prefix of an episode whose state or command became unusable.
DIVERGED = "diverged"

#: Largest |measured force| [N] a contact-force sensor can report (beyond: a blown-up run).
MAX_ABS_MEASURED_FORCE: float = 1e6

@dataclass
class EpisodeResult:
    """One episode's trajectory and bookkeeping.

    Attributes:
        index: 0-based episode number.
        steps: control steps run.
        stop_reason: ``"horizon"``, or why the run stopped being valid (``diverged ...``).
        trajectory: the episode's per-step signals (:class:`~robot_safety.trajectory.Trajectory`).
        learning: what the filter learned after the episode (learning filters).
        counters: the plant's event counters (torque saturation, sensor faults, ...).
        fallback_events: the filter's switches into its fallback, in order.
    """

    index: int
    steps: int
    stop_reason: str
    trajectory: Trajectory
    learning: dict[str, object] = field(default_factory=dict)
    counters: dict[str, int] = field(default_factory=dict)
    fallback_events: list[FallbackEvent] = field(default_factory=list)

    @property
    def diverged(self) -> bool:
        """The episode ended because the state or a command became unusable."""
        return self.stop_reason.startswith(DIVERGED)

    @property
    def fallback_steps(self) -> int:
        """Steps the filter's fallback acted (retract or hold)."""
        return int(np.count_nonzero(self.trajectory.fallback))

    @property
    def complete(self) -> bool:
        """The whole horizon ran, every step feasible, the fallback never needed."""
        return (self.stop_reason == "horizon" and bool(np.all(self.trajectory.feasible))
                and not self.fallback_events)


@dataclass
class RunResult:
    """A filter's run: every episode, the final one reported."""

    filter_name: str
    episodes: list[EpisodeResult]
    filter_stats: dict[str, object]
    constants: dict[str, np.ndarray]
    adaptive: bool = False
    uses_gp: bool = False
    barrier: str = "model"
    learns: bool = False

    @property
    def completed(self) -> bool:
        """The reported episode ran the horizon; a learning filter's was complete, too."""
        final = self.final
        return final.complete if self.learns else final.stop_reason == "horizon"

    @property
    def final(self) -> EpisodeResult:
        """The reported (last) episode."""
        return self.episodes[-1]

    @property
    def diverged(self) -> EpisodeResult | None:
        """The episode whose state or command became unusable, if any (it ended the run)."""
        return next((ep for ep in self.episodes if ep.diverged), None)


def _implausible(meas: AxisState) -> str | None:
    """Which measured signal is non-finite or beyond any physical reading, or None."""
    return axis_problem(meas, "measured ", MAX_ABS_MEASURED_FORCE)


def _nonfinite(u_nom: float, u: float) -> str | None:
    """Which command is non-finite, or None."""
    for name, value in (("nominal command u_nom", u_nom), ("filtered command u_safe", u)):
        if not math.isfinite(value):
            return f"{name} is non-finite ({value})"
    return None


def step_progress(name: str, index: int, done: int, n_steps: int, elapsed: float) -> str:
    """``"<filter>: episode i, step k/n, R steps/s, ~S s left in the episode"``."""
    rate = done / elapsed if elapsed > 0 else math.inf
    left = (n_steps - done) / rate if math.isfinite(rate) else 0.0
    return (f"{name}: episode {index + 1}, step {done}/{n_steps}, {rate:,.0f} steps/s, "
            f"~{left:.1f} s left in the episode")


class ClosedLoop:
    """A safety filter closing the loop of a nominal force controller on a plant.

    Args:
        plant: the plant (its sensors, its TRUE state, its dynamics).
        filt: the safety filter (its safeguard included).
        nominal: the nominal force controller.
        profile: the desired force ``f_d(t)``.
        f_limit: force limit [N] (for the recorded margin).
        dt: control period [s].
        n_steps: control steps of an episode.
        learning: the episodic learning settings (``None``: one episode, no learning).
    """

    def __init__(self, plant: AxisPlant, filt: SafetyFilter, nominal: NominalForceController,
                 profile: ForceProfile, *, f_limit: float, dt: float, n_steps: int,
                 learning: LearningConfig | None = None) -> None:
        if not (dt > 0.0 and n_steps >= 1):
            raise ValueError(f"need dt > 0 and n_steps >= 1, got {dt}, {n_steps}")
        self.plant, self.filt, self.nominal, self.profile = plant, filt, nominal, profile
        self.f_limit, self.dt, self.n_steps = float(f_limit), float(dt), int(n_steps)
        self.learning = learning

    def run_episode(self, index: int, rng: np.random.Generator,
                    progress: ProgressFn | None = None,
                    ) -> tuple[EpisodeResult, list[StepRecord]]:
        """Run one episode of the whole horizon (unless the run stops being valid).

        ``rng`` draws every noise sample of the episode. Returns the episode and what the
        filter learns from (:class:`~robot_safety.filters.StepRecord` per step).
        """
        plant, filt, nominal, profile = self.plant, self.filt, self.nominal, self.profile
        n_steps, dt, f_limit = self.n_steps, self.dt, self.f_limit
        plant.reset(rng)
        nominal.reset()
        filt.reset_episode()
        rows: list[tuple[Any, ...]] = []  # one tuple a step, in the order of trajectory.COLUMNS
        extras: dict[str, list[Any]] = {}
        records: list[StepRecord] = []
        stop = "horizon"
        report_every = max(1, n_steps // 10)
        t_episode = time.perf_counter()
        for k in range(n_steps):
            t_step = time.perf_counter()
            t = k * dt
            meas = plant.measured()
            true = plant.true_state()
            f_des = profile(t)
            f_ref = filt.reference(f_des)  # what the nominal tracks (f_des unless shaped)
            bad = _implausible(meas) or plant.measurement_fault()
            if bad is None:
                u_nom = nominal.command(meas, f_ref)
                out = filt.filter(meas, u_nom)
            else:  # nothing sensible can be computed from this measurement
                u_nom, out = math.nan, FilterOutput(u=math.nan, feasible=False, h=math.nan,
                                                    constraint=math.nan)
            u = out.u
            t_filter = time.perf_counter() - t_step
            theta = filt.theta_hat.copy()
            for key, val in plant.extras().items():  # state at the start of the step
                extras.setdefault(key, []).append(val)
            bad = bad or _nonfinite(u_nom, u)
            if bad is None:  # a non-finite command is never applied: the episode ends here
                plant.hold_task(out.mode != 0)
                plant.step(u)
                bad = plant.divergence()
            for key, val in plant.applied().items():  # what acted over the step
                extras.setdefault(key, []).append(val)
            filt.after_step(dt)
            nominal.update(meas, f_ref, overridden=abs(u - u_nom) > 1e-9)
            records.append(StepRecord(np.array([meas.x, meas.xdot]), meas.f, u,
                                      np.array([true.x, true.xdot]), true.f, out.mode,
                                      meas.law_sample))
            rows.append((t, true.f, meas.f, f_des, u_nom, u, true.f - f_limit, out.feasible,
                         out.h, true.x, true.xdot, meas.x, meas.xdot, theta, out.gp_mu,
                         out.gp_sigma, out.f_bound, out.mode, 1e6 * t_filter,
                         1e6 * (time.perf_counter() - t_step)))
            if bad is not None:
                stop = f"{DIVERGED} at step {k} (t={t:.3f}s): {bad}"
                break
            if progress is not None and (k + 1) % report_every == 0:
                progress(step_progress(filt.name, index, k + 1, n_steps,
                                       time.perf_counter() - t_episode))
        traj = Trajectory.from_rows(rows, extras)
        counters = plant.counters()
        events: list[FallbackEvent] = []
        guard = filt.safeguard
        if guard is not None:
            events = list(guard.counts.events)
            if guard.certified:
                counters.update(bound_checks=guard.counts.bound_checks,
                                bound_misses=guard.counts.bound_misses)
        return EpisodeResult(index, len(records), stop, traj, counters=counters,
                             fallback_events=events), records

    def run(self, seed: int, progress: ProgressFn | None = None) -> RunResult:
        """Every episode of the run; episode ``i`` draws its noise from ``(seed, i)``."""
        filt, lc = self.filt, self.learning
        learns = filt.learns and lc is not None
        max_ep = lc.max_episodes if (learns and lc is not None) else 1
        episodes: list[EpisodeResult] = []
        if progress is not None and learns and lc is not None:
            progress(f"{filt.name}: learning over {lc.min_episodes}-{max_ep} episodes of up to "
                     f"{self.n_steps * self.dt:g} s")
        # why learning ended: converged, no contact, data cap, episode cap, diverged
        stop = "episode cap"
        for i in range(max_ep):
            final = learns and filt.learning_exhausted()  # no data can be added: last episode
            ep, records = self.run_episode(i, np.random.default_rng([seed, i]), progress)
            episodes.append(ep)
            log.info("%s episode %d: %d steps, %s, %d fallback events", filt.name, i + 1,
                     ep.steps, ep.stop_reason, len(ep.fallback_events))
            if not learns or final or ep.diverged or lc is None:
                stop = "diverged" if ep.diverged else "data cap"
                break
            if (ep.complete and i + 1 >= lc.min_episodes
                    and filt.learning_converged(records)):
                stop = filt.convergence  # "converged", or "no contact"
                break
            if i == max_ep - 1:
                break
            ep.learning = filt.end_episode(records, self.dt,
                                           np.random.default_rng([seed, i, 99]))
            if progress is not None:
                progress(f"{filt.name}: episode {i + 1} {episode_outcome(ep)}; GP points "
                         f"{filt.stats().get('gp_points', 0)}")
        stats = filt.stats()
        if learns:  # how learning ended, not the filter's state after its last update
            stats["learning_status"] = stop
        return RunResult(filt.name, episodes, stats, {**self.plant.constants(), **filt.arrays()},
                         adaptive=filt.adaptive, uses_gp=filt.has_gp, barrier=filt.barrier_name,
                         learns=learns)


def episode_outcome(ep: EpisodeResult) -> str:
    """One phrase on how an episode went: complete, or its first fallback and how many."""
    if ep.diverged:
        return ep.stop_reason
    if ep.fallback_events:
        first = ep.fallback_events[0]
        more = f" (+{len(ep.fallback_events) - 1} more)" if len(ep.fallback_events) > 1 else ""
        return f"fell back at step {first.step}: {first.reason}{more}"
    infeasible = int(np.count_nonzero(~ep.trajectory.feasible))
    return "complete" if infeasible == 0 else f"{infeasible} infeasible steps"
