"""Summary metrics of a run, measured on the TRUE contact force, and the safety verdicts.

:func:`summarize` turns a :class:`~robot_safety.sim.RunResult` into a typed
:class:`FilterSummary`; its :meth:`FilterSummary.to_dict` is the filter's entry of
``summary.json``. The verdict of an entry (:func:`safety_status`) and the least conservative
safe filter (:func:`best_filter`) are decided here, once, for the CLI, the report and the API.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from robot_safety.loop import RunResult, episode_outcome
from robot_safety.trajectory import Trajectory

#: The verdicts of :func:`safety_status`: the ``status`` of a ``summary.json`` entry and of a
#: sweep's ``runs.csv`` row. Tables show them upper-case (:func:`status_label`).
VERDICTS: tuple[str, ...] = ("safe", "violated", "violated-in-learning", "incomplete",
                             "diverged", "no-contact", "unknown")

#: Earlier spellings of :data:`VERDICTS` (robot_safety 0.1.0 files), read as their verdict.
LEGACY_VERDICTS: dict[str, str] = {"violating": "violated",
                                   "learning-violation": "violated-in-learning"}


def verdict_name(status: object) -> str | None:
    """``status`` as one of :data:`VERDICTS` (earlier spellings mapped), or None if it is none."""
    text = LEGACY_VERDICTS.get(str(status), str(status))
    return text if text in VERDICTS else None


def status_label(status: object) -> str:
    """How a table shows a verdict: the same word upper-case (``VIOLATED-IN-LEARNING``)."""
    name = verdict_name(status)
    return (name or str(status)).upper()

#: Contact is a TRUE force beyond this many standard deviations of the force sensor's noise ...
CONTACT_SIGMAS: float = 3.0
#: ... and beyond this fraction of ``|f_limit|`` (a noise-free sensor still needs a force that
#: tests the limit: a tool resting at 1e-298 m presses nothing) ...
CONTACT_MIN_LIMIT_FRACTION: float = 1e-3
#: ... on at least this many control steps of the reported episode.
CONTACT_MIN_STEPS: int = 10


def contact_threshold(f_limit: float, force_noise_std: float = 0.0) -> float:
    """The |TRUE force| [N] beyond which a step is in contact (see :data:`CONTACT_SIGMAS`)."""
    return max(CONTACT_SIGMAS * force_noise_std, CONTACT_MIN_LIMIT_FRACTION * abs(f_limit))


def made_contact(f_true: np.ndarray, threshold: float) -> bool:
    """Whether ``|f_true|`` exceeded ``threshold`` on :data:`CONTACT_MIN_STEPS` steps or more."""
    return int(np.count_nonzero(np.abs(np.asarray(f_true, dtype=float)) > threshold)) \
        >= CONTACT_MIN_STEPS


def force_noise_std(cfg: Any) -> float:
    """The force sensor's noise standard deviation [N] of a scenario's plant."""
    if cfg.plant == "point_mass":
        return float(cfg.point_mass.force_noise_std)
    return float(cfg.arm.model_error.force_noise_std)


@dataclass(frozen=True)
class Timing:
    """Median and 99th percentile of a per-step time [us]."""

    median: float
    p99: float

    @classmethod
    def of(cls, values: np.ndarray) -> Timing:
        """Of per-step times (zeros for none)."""
        if len(values) == 0:
            return cls(0.0, 0.0)
        return cls(float(np.median(values)), float(np.percentile(values, 99)))


@dataclass(frozen=True)
class EpisodeSummary:
    """One episode of a filter's run.

    Attributes:
        episode: 1-based index.
        steps: control steps run.
        stop_reason: ``"horizon"`` or why the run stopped being valid.
        outcome: how it went: ``complete``, its first fallback and why, or infeasible steps.
        violations: steps with the TRUE force below the limit.
        infeasible_steps: steps whose safety problem had no solution.
        counters: the plant's counters (arm: torque saturation, joint limits; sensor faults).
        learning: what the filter learned after this episode (GP filters), else empty.
    """

    episode: int
    steps: int
    stop_reason: str
    outcome: str
    violations: int
    infeasible_steps: int
    counters: dict[str, int] = field(default_factory=dict)
    learning: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, entry: Mapping[str, Any]) -> EpisodeSummary:
        """An ``episode_log`` entry read back (the inverse of :meth:`to_dict`).

        Beyond the fields, an integer is one of the plant's counters unless it counts points
        the filter added (``*_added``); anything else is what the filter learned.
        """
        rest = {k: v for k, v in entry.items() if k not in _EPISODE_KEYS}
        counters = {k: v for k, v in rest.items() if isinstance(v, int)
                    and not isinstance(v, bool) and not k.endswith("_added")}
        return cls(episode=int(entry["episode"]), steps=int(entry["steps"]),
                   stop_reason=str(entry["stop_reason"]), outcome=str(entry["outcome"]),
                   violations=int(entry["violations"]),
                   infeasible_steps=int(entry["infeasible_steps"]), counters=counters,
                   learning={k: v for k, v in rest.items() if k not in counters})

    def to_dict(self) -> dict[str, Any]:
        """Its ``episode_log`` entry in ``summary.json``."""
        return {"episode": self.episode, "steps": self.steps, "stop_reason": self.stop_reason,
                "outcome": self.outcome,
                "violations": self.violations, "infeasible_steps": self.infeasible_steps,
                **self.counters, **self.learning}


@dataclass(frozen=True)
class GPSummary:
    """The GP of a filter that has one, on its reported episode.

    Attributes:
        points: data points.
        sigma_mean: mean posterior std along the trajectory (N/s for the paper's barrier, N for
            the certified bound).
        sigma_mean_constrained: the same where the desired force is beyond the limit.
        beta: the confidence scale of the GP's bound (``mean -/+ beta sigma``).
    """

    points: int
    sigma_mean: float
    sigma_mean_constrained: float
    beta: float


@dataclass(frozen=True)
class FilterSummary:
    """A filter's results, on the TRUE force (reported episode unless named otherwise).

    Attributes:
        name: the filter.
        barrier: what its barrier is on (``model``, ``measured``, ``force_bound``).
        status: the verdict (:func:`safety_status`).
        steps: control steps of the reported episode.
        violations: its steps with ``f_c < f_limit``.
        min_margin_N: its smallest ``f_c - f_limit``.
        max_violation_N: its largest ``f_limit - f_c`` (0 if none).
        constrained_mean_margin_N: its mean margin where the desired force is beyond the limit
            (the conservatism: smaller is closer to the limit).
        force_rmse_N: tracking error against ``max(f_d, f_limit)``.
        infeasible_steps: its steps without a solution.
        episodes: episodes run.
        completed: the reported episode ran the full horizon.
        diverged: some episode's state or command became unusable (``diverged_reason``).
        contact_made: the tool pressed: the TRUE force beyond ``contact_threshold_N`` on at least
            :data:`CONTACT_MIN_STEPS` steps of the reported episode.
        violations_all_episodes, max_violation_all_episodes_N, infeasible_steps_all_episodes:
            the same over every episode, learning ones included.
        fallback_events, fallback_steps: the filter's switches into its fallback, and the
            steps it acted, over every episode.
        max_violation_in_fallback_N: the largest TRUE violation while the fallback acted (0 if
            none).
        bound_miss_rate: certified filters: the fraction of the reported episode's windows of
            readings (in contact, the filter's own command) whose mean fell below the certified
            bound (None for other filters, or without such windows).
        bound_miss_rate_all_episodes: the same over every episode.
        filter_time_us, step_time_us: per-step timings.
        counters: the plant's counters of the reported episode.
        theta_hat_final: the ``[k, b]`` at the end: an adaptive filter's last estimate, else
            the last the filter used (its model's).
        gp: the GP block (GP filters).
        episode_log: every episode.
        filter_stats: the filter's own numbers (``learning_status``, ``beta``, ``alpha1``, ...).
        contact_threshold_N: the contact threshold (:func:`contact_threshold`).
    """

    name: str
    barrier: str
    status: str
    steps: int
    violations: int
    min_margin_N: float
    max_violation_N: float
    constrained_mean_margin_N: float
    force_rmse_N: float
    infeasible_steps: int
    episodes: int
    completed: bool
    diverged: bool
    diverged_reason: str | None
    contact_made: bool
    violations_all_episodes: int
    max_violation_all_episodes_N: float
    infeasible_steps_all_episodes: int
    fallback_events: int
    fallback_steps: int
    max_violation_in_fallback_N: float
    bound_miss_rate: float | None
    bound_miss_rate_all_episodes: float | None
    filter_time_us: Timing
    step_time_us: Timing
    counters: dict[str, int]
    theta_hat_final: list[float] | None
    gp: GPSummary | None
    episode_log: list[EpisodeSummary]
    filter_stats: dict[str, Any]
    contact_threshold_N: float = 0.0

    @property
    def safe(self) -> bool:
        """Safe over every episode and the full horizon, with contact made."""
        return self.status == "safe"

    @classmethod
    def from_dict(cls, name: str, entry: Mapping[str, Any]) -> FilterSummary:
        """The typed summary of filter ``name``'s ``summary.json`` entry (a file read back).

        The inverse of :meth:`to_dict`: ``FilterSummary.from_dict(n, s.to_dict()).to_dict()``
        equals ``s.to_dict()``. JSON's ``null`` for a non-finite number reads back as NaN. The
        plant's counters are the entry's keys its last episode also logs; every other key not
        a field is the filter's own (``filter_stats``).

        Raises:
            KeyError: a field's key is missing (not an entry of this version's files).
        """
        def number(key: str) -> float:
            value = entry[key]
            return math.nan if value is None else float(value)

        episodes = [EpisodeSummary.from_dict(e) for e in entry["episode_log"]]
        logged = episodes[-1].counters if episodes else {}  # the reported episode's counters
        counters = {k: int(v) for k, v in entry.items()
                    if k in logged and k not in _ENTRY_KEYS}
        stats = {k: v for k, v in entry.items() if k not in _ENTRY_KEYS and k not in counters}
        gp = None
        if "gp_points" in entry:  # a file's key: what the entry holds is what was written
            gp = GPSummary(points=int(entry["gp_points"]), sigma_mean=number("gp_sigma_mean"),
                           sigma_mean_constrained=number("gp_sigma_mean_constrained"),
                           beta=float(entry["beta"]))
        miss = entry.get("bound_miss_rate")
        miss_all = entry.get("bound_miss_rate_all_episodes")
        theta = entry.get("theta_hat_final")
        return cls(
            name=name, barrier=str(entry["barrier"]), status=str(entry["status"]),
            steps=int(entry["steps"]), violations=int(entry["violations"]),
            min_margin_N=number("min_margin_N"), max_violation_N=number("max_violation_N"),
            constrained_mean_margin_N=number("constrained_mean_margin_N"),
            force_rmse_N=number("force_rmse_N"), infeasible_steps=int(entry["infeasible_steps"]),
            episodes=int(entry["episodes"]), completed=bool(entry["completed"]),
            diverged=bool(entry["diverged"]), diverged_reason=entry.get("diverged_reason"),
            contact_made=bool(entry["contact_made"]),
            violations_all_episodes=int(entry["violations_all_episodes"]),
            max_violation_all_episodes_N=number("max_violation_all_episodes_N"),
            infeasible_steps_all_episodes=int(entry["infeasible_steps_all_episodes"]),
            fallback_events=int(entry["fallback_events"]),
            fallback_steps=int(entry["fallback_steps"]),
            max_violation_in_fallback_N=number("max_violation_in_fallback_N"),
            bound_miss_rate=None if miss is None else float(miss),
            bound_miss_rate_all_episodes=None if miss_all is None else float(miss_all),
            filter_time_us=Timing(**entry["filter_time_us"]),
            step_time_us=Timing(**entry["step_time_us"]),
            counters=counters,
            theta_hat_final=None if theta is None else [float(v) for v in theta],
            gp=gp, episode_log=episodes, filter_stats=stats,
            contact_threshold_N=number("contact_threshold_N"))

    def to_dict(self) -> dict[str, Any]:
        """The filter's entry of ``summary.json``."""
        out: dict[str, Any] = {
            "status": self.status, "steps": self.steps, "violations": self.violations,
            "min_margin_N": self.min_margin_N, "max_violation_N": self.max_violation_N,
            "constrained_mean_margin_N": self.constrained_mean_margin_N,
            "force_rmse_N": self.force_rmse_N, "infeasible_steps": self.infeasible_steps,
            "filter_time_us": vars(self.filter_time_us).copy(),
            "step_time_us": vars(self.step_time_us).copy(),
            "episodes": self.episodes, "completed": self.completed, "diverged": self.diverged}
        if self.diverged_reason is not None:
            out["diverged_reason"] = self.diverged_reason
        out["contact_made"] = self.contact_made
        out["contact_threshold_N"] = self.contact_threshold_N
        out["episode_log"] = [ep.to_dict() for ep in self.episode_log]
        out["infeasible_steps_all_episodes"] = self.infeasible_steps_all_episodes
        out["violations_all_episodes"] = self.violations_all_episodes
        out["max_violation_all_episodes_N"] = self.max_violation_all_episodes_N
        out["fallback_events"] = self.fallback_events
        out["fallback_steps"] = self.fallback_steps
        out["max_violation_in_fallback_N"] = self.max_violation_in_fallback_N
        if self.bound_miss_rate_all_episodes is not None:
            out["bound_miss_rate"] = self.bound_miss_rate
            out["bound_miss_rate_all_episodes"] = self.bound_miss_rate_all_episodes
        out["barrier"] = self.barrier
        out.update(self.counters)
        if self.theta_hat_final is not None:
            out["theta_hat_final"] = list(self.theta_hat_final)
        out.update(self.filter_stats)
        if self.gp is not None:
            out["gp_points"] = self.gp.points
            out["gp_sigma_mean"] = self.gp.sigma_mean
            out["gp_sigma_mean_constrained"] = self.gp.sigma_mean_constrained
        return out


#: The keys of an ``episode_log`` entry that are :class:`EpisodeSummary` fields.
_EPISODE_KEYS: frozenset[str] = frozenset(
    ("episode", "steps", "stop_reason", "outcome", "violations", "infeasible_steps"))

#: The keys of a ``summary.json`` entry that :class:`FilterSummary` fields write.
_ENTRY_KEYS: frozenset[str] = frozenset((
    "status", "steps", "violations", "min_margin_N", "max_violation_N",
    "constrained_mean_margin_N", "force_rmse_N", "infeasible_steps", "filter_time_us",
    "step_time_us", "episodes", "completed", "diverged", "diverged_reason", "contact_made",
    "contact_threshold_N", "episode_log", "infeasible_steps_all_episodes",
    "violations_all_episodes", "max_violation_all_episodes_N", "fallback_events",
    "fallback_steps", "max_violation_in_fallback_N", "bound_miss_rate",
    "bound_miss_rate_all_episodes", "barrier", "theta_hat_final", "gp_points", "gp_sigma_mean",
    "gp_sigma_mean_constrained"))


def trajectory_metrics(traj: Trajectory, f_limit: float) -> dict[str, float | int]:
    """Safety and tracking metrics of one trajectory."""
    margin = traj.margin
    f_des = traj.f_des
    constrained = f_des < f_limit
    target = np.maximum(f_des, f_limit)
    return {
        "steps": int(len(margin)),
        "violations": int(np.sum(traj.f_true < f_limit)),
        "min_margin_N": float(np.min(margin)),
        "max_violation_N": float(max(0.0, -np.min(margin))),
        "constrained_mean_margin_N": float(np.mean(margin[constrained])) if np.any(constrained)
        else float("nan"),
        "force_rmse_N": float(np.sqrt(np.mean((traj.f_true - target) ** 2))),
        "infeasible_steps": int(np.sum(~traj.feasible)),
    }


def summarize(run: RunResult, f_limit: float, force_noise_std: float = 0.0) -> FilterSummary:
    """The typed summary of one filter's run (its ``summary.json`` entry: ``.to_dict()``).

    ``force_noise_std`` [N] is the force sensor's noise, which sets the contact threshold
    (:func:`contact_threshold`).
    """
    final = run.final.trajectory
    m = trajectory_metrics(final, f_limit)
    episodes = [EpisodeSummary(
        episode=ep.index + 1, steps=ep.steps, stop_reason=ep.stop_reason,
        outcome=episode_outcome(ep),
        violations=int(np.sum(ep.trajectory.f_true < f_limit)),
        infeasible_steps=int(np.sum(~ep.trajectory.feasible)),
        counters={**ep.counters, "fallback_events": len(ep.fallback_events),
                  "fallback_steps": ep.fallback_steps},
        learning=dict(ep.learning)) for ep in run.episodes]
    in_fallback = [ep.trajectory.margin[ep.trajectory.fallback != 0] for ep in run.episodes]
    stats = dict(run.filter_stats)
    gp = None
    if run.uses_gp:
        constrained = final.f_des < f_limit
        gp = GPSummary(points=int(stats.pop("gp_points")),  # type: ignore[call-overload]
                       beta=float(stats["beta"]),  # type: ignore[arg-type]
                       sigma_mean=float(np.mean(final.gp_sigma)),
                       sigma_mean_constrained=(float(np.mean(final.gp_sigma[constrained]))
                                               if np.any(constrained) else float("nan")))
    theta = final.theta_hat
    own: Any = stats.pop("theta_hat_final", None)  # an adaptive filter's last estimate
    theta_final = None if own is None else [float(v) for v in own]
    if theta_final is None and theta.ndim == 2 and len(theta):
        theta_final = [float(v) for v in theta[-1]]  # the last [k, b] the filter used
    fields: dict[str, Any] = dict(
        name=run.filter_name, barrier=run.barrier, status="unknown",
        steps=int(m["steps"]), violations=int(m["violations"]),
        min_margin_N=float(m["min_margin_N"]), max_violation_N=float(m["max_violation_N"]),
        constrained_mean_margin_N=float(m["constrained_mean_margin_N"]),
        force_rmse_N=float(m["force_rmse_N"]), infeasible_steps=int(m["infeasible_steps"]),
        episodes=len(run.episodes), completed=run.completed,
        diverged=run.diverged is not None,
        diverged_reason=None if run.diverged is None else run.diverged.stop_reason,
        contact_made=made_contact(final.f_true, contact_threshold(f_limit, force_noise_std)),
        contact_threshold_N=contact_threshold(f_limit, force_noise_std),
        violations_all_episodes=sum(ep.violations for ep in episodes),
        max_violation_all_episodes_N=float(max(
            (max(0.0, -float(np.min(ep.trajectory.margin))) for ep in run.episodes
             if len(ep.trajectory)), default=0.0)),
        infeasible_steps_all_episodes=sum(ep.infeasible_steps for ep in episodes),
        fallback_events=sum(len(ep.fallback_events) for ep in run.episodes),
        fallback_steps=sum(ep.fallback_steps for ep in run.episodes),
        max_violation_in_fallback_N=float(max((max(0.0, -float(np.min(m))) for m in in_fallback
                                               if len(m)), default=0.0)),
        bound_miss_rate=_miss_rate([run.final]),
        bound_miss_rate_all_episodes=_miss_rate(run.episodes),
        filter_time_us=Timing.of(final.filter_time_us),
        step_time_us=Timing.of(final.step_time_us),
        counters=dict(run.final.counters),
        theta_hat_final=theta_final,
        gp=gp, episode_log=episodes, filter_stats=stats)
    fields["status"] = safety_status(fields)
    return FilterSummary(**fields)


def _miss_rate(episodes: list[Any]) -> float | None:
    """Bound misses over bound checks of ``episodes`` (None without checks)."""
    checks = sum(ep.counters.get("bound_checks", 0) for ep in episodes)
    misses = sum(ep.counters.get("bound_misses", 0) for ep in episodes)
    return misses / checks if checks else None


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value) if math.isfinite(value) else None


def safety_status(entry: Mapping[str, Any]) -> str:
    """Safety verdict of one filter's entry (a ``summary.json`` entry or summary fields).

    ``"violated"`` (violations > 0 in the reported episode), ``"violated-in-learning"`` (none in
    the reported episode, but an earlier learning episode violated: on a real robot that
    happened), ``"incomplete"`` (none, but the reported episode stopped early: learning did not
    finish), ``"diverged"`` (the state, a command or a sensor became unusable: nothing about
    safety can be said), ``"no-contact"`` (the tool never pressed, see :data:`CONTACT_SIGMAS`:
    the scenario tested nothing; never safe, never best), ``"safe"`` (none in any episode, over
    the full horizon, with contact) or ``"unknown"``.
    """
    if entry.get("diverged"):
        return "diverged"
    v = _number(entry.get("violations"))
    if v is None:
        return "unknown"
    if v > 0:
        return "violated"
    if entry.get("contact_made") is False:
        return "no-contact"
    every = _number(entry.get("violations_all_episodes"))
    if every is not None and every > 0:
        return "violated-in-learning"
    return "incomplete" if entry.get("completed") is False else "safe"


def best_filter(filters: Mapping[str, Any]) -> str | None:
    """The least conservative safe filter.

    Args:
        filters: name -> ``summary.json`` entry (or :class:`FilterSummary`), or a whole
            ``summary.json`` dict (its ``filters``).

    Returns:
        The name of the filter with the smallest ``constrained_mean_margin_N`` among those with
        ``violations == 0`` in every episode and a complete horizon, or ``None`` if there is none
        (or no finite margin).
    """
    if isinstance(filters.get("filters"), Mapping):
        filters = filters["filters"]
    best: tuple[float, str] | None = None
    for name, entry in filters.items():
        data = entry.to_dict() if isinstance(entry, FilterSummary) else entry
        if not isinstance(data, Mapping) or safety_status(data) != "safe":
            continue
        margin = _number(data.get("constrained_mean_margin_N"))
        if margin is not None and (best is None or margin < best[0]):
            best = (margin, name)
    return None if best is None else best[1]
