"""Closed-loop simulation of one filter on one plant, with episodic safe learning (Remark 4.1).

An episode runs the nominal force controller through the safety filter on the plant for the
horizon. Learning filters stop an episode early when the SOCP is infeasible or the measured
barrier falls below ``learning.stop_margin`` (before the system becomes unsafe), hand the
episode's data to the filter, and repeat until an episode runs the whole horizon feasibly (after
at least ``learning.min_episodes``) or ``learning.max_episodes`` is reached. The last episode is
the one reported. Non-learning filters run one episode.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from robot_safety.config import ScenarioConfig
from robot_safety.filters import SafetyFilter, StepRecord, make_filter
from robot_safety.nominal import NominalForceController
from robot_safety.plants.base import AxisPlant
from robot_safety.profiles import ForceProfile

log = logging.getLogger(__name__)

ProgressFn = Callable[[str], None]


def make_plant(cfg: ScenarioConfig) -> AxisPlant:
    """The plant named by ``cfg.plant``."""
    if cfg.plant == "point_mass":
        from robot_safety.plants.point_mass import PointMassPlant

        return PointMassPlant(cfg)
    from robot_safety.plants.panda import PandaPlant

    return PandaPlant(cfg)


@dataclass
class EpisodeResult:
    """One episode's trajectory and bookkeeping."""

    index: int
    steps: int
    stop_reason: str
    trajectory: dict[str, np.ndarray]
    learning: dict[str, float] = field(default_factory=dict)
    counters: dict[str, int] = field(default_factory=dict)


@dataclass
class RunResult:
    """A filter's run: every episode, the final one reported."""

    filter_name: str
    episodes: list[EpisodeResult]
    filter_stats: dict[str, object]
    constants: dict[str, np.ndarray]
    adaptive: bool = False
    uses_gp: bool = False

    @property
    def final(self) -> EpisodeResult:
        """The reported (last) episode."""
        return self.episodes[-1]


def _run_episode(index: int, cfg: ScenarioConfig, plant: AxisPlant, filt: SafetyFilter,
                 nominal: NominalForceController, profile: ForceProfile,
                 rng: np.random.Generator, learning: bool,
                 progress: ProgressFn | None) -> tuple[EpisodeResult, list[StepRecord]]:
    n_steps = cfg.sim.n_steps
    dt = cfg.sim.dt
    plant.reset(rng)
    nominal.reset()
    filt.reset_episode()
    cols: dict[str, list[Any]] = {k: [] for k in (
        "t", "f_true", "f_meas", "f_des", "u_nom", "u_safe", "margin", "feasible", "h",
        "x_true", "xdot_true", "x_meas", "xdot_meas", "theta_hat", "gp_mu", "gp_sigma",
        "filter_time_us", "step_time_us")}
    extras: dict[str, list[Any]] = {}
    records: list[StepRecord] = []
    stop = "horizon"
    report_every = max(1, n_steps // 10)
    for k in range(n_steps):
        t_step = time.perf_counter()
        t = k * dt
        meas = plant.measured()
        true = plant.true_state()
        f_des = profile(t)
        u_nom = nominal.command(meas, f_des)
        out = filt.filter(meas, u_nom)
        u = out.u if math.isfinite(out.u) else 0.0
        t_filter = time.perf_counter() - t_step
        theta = filt.theta_hat.copy()
        for key, val in plant.extras().items():  # state at the start of the step, like x_true
            extras.setdefault(key, []).append(val)
        plant.step(u)
        for key, val in plant.applied().items():  # what acted over the step
            extras.setdefault(key, []).append(val)
        filt.after_step(dt)
        nominal.update(meas, f_des, overridden=abs(u - u_nom) > 1e-9)
        records.append(StepRecord(np.array([meas.x, meas.xdot]), meas.f, u,
                                  np.array([true.x, true.xdot]), true.f))
        row: tuple[tuple[str, Any], ...] = (
                         ("t", t), ("f_true", true.f), ("f_meas", meas.f), ("f_des", f_des),
                         ("u_nom", u_nom), ("u_safe", u), ("margin", true.f - cfg.f_limit),
                         ("feasible", out.feasible), ("h", out.h), ("x_true", true.x),
                         ("xdot_true", true.xdot), ("x_meas", meas.x), ("xdot_meas", meas.xdot),
                         ("theta_hat", theta), ("gp_mu", out.gp_mu), ("gp_sigma", out.gp_sigma),
                         ("filter_time_us", 1e6 * t_filter))
        for key, val in row:
            cols[key].append(val)
        cols["step_time_us"].append(1e6 * (time.perf_counter() - t_step))
        if learning and not out.feasible:
            stop = f"infeasible at t={t:.3f}s"
            break
        if learning and meas.f - cfg.f_limit < cfg.learning.stop_margin:
            stop = f"measured margin below learning.stop_margin at t={t:.3f}s"
            break
        if progress is not None and (k + 1) % report_every == 0:
            progress(f"{filt.name}: episode {index + 1}, step {k + 1}/{n_steps}")
    traj = {k: np.asarray(v) for k, v in cols.items()}
    traj["feasible"] = traj["feasible"].astype(bool)
    traj.update({k: np.asarray(v) for k, v in extras.items()})
    return EpisodeResult(index, len(records), stop, traj, counters=plant.counters()), records


def run_filter(cfg: ScenarioConfig, filter_name: str, seed: int | None = None,
               progress: ProgressFn | None = None) -> RunResult:
    """Run one filter on the scenario's plant (all episodes).

    Args:
        cfg: the scenario.
        filter_name: one of :data:`robot_safety.config.FILTER_NAMES`.
        seed: noise seed (default ``cfg.seed``); episode ``i`` uses ``seed + i``.
        progress: optional callback receiving progress lines.
    """
    seed = cfg.seed if seed is None else seed
    plant = make_plant(cfg)
    filt = make_filter(filter_name, cfg, plant.mass)
    nominal = NominalForceController(cfg.nominal, cfg.sim.dt)
    profile = ForceProfile(cfg.profile)
    n_steps = cfg.sim.n_steps
    episodes: list[EpisodeResult] = []
    max_ep = cfg.learning.max_episodes if filt.learns else 1
    for i in range(max_ep):
        rng = np.random.default_rng([seed, i])
        ep, records = _run_episode(i, cfg, plant, filt, nominal, profile, rng, filt.learns,
                                   progress)
        episodes.append(ep)
        complete = ep.steps == n_steps and bool(np.all(ep.trajectory["feasible"]))
        log.info("%s episode %d: %d steps, %s", filter_name, i + 1, ep.steps, ep.stop_reason)
        if not filt.learns:
            break
        last = i == max_ep - 1
        if complete and i + 1 >= cfg.learning.min_episodes:
            break
        if not last:
            ep.learning = filt.end_episode(records, cfg.sim.dt, np.random.default_rng([seed, i,
                                                                                       99]))
            if progress is not None:
                progress(f"{filter_name}: episode {i + 1} {ep.stop_reason}; GP points "
                         f"{filt.stats().get('gp_points', 0)}")
    return RunResult(filter_name, episodes, filt.stats(), {**plant.constants(), **filt.arrays()},
                     adaptive=filt.adaptive, uses_gp=filt.is_socp)
