"""The episode protocol of the closed loop: an episode is never cut off."""

from __future__ import annotations

import dataclasses

import numpy as np
from _trajectories import synthetic

from robot_safety.config import load_config
from robot_safety.filters.safeguard import FallbackEvent
from robot_safety.loop import EpisodeResult, episode_outcome
from robot_safety.sim import closed_loop


def _episode(feasible: np.ndarray, stop: str = "horizon",
             events: list[FallbackEvent] | None = None) -> EpisodeResult:
    n = len(feasible)
    return EpisodeResult(0, n, stop, synthetic(n, feasible=feasible),
                         fallback_events=events or [])


def test_a_complete_episode_ran_the_horizon_every_step_feasible_without_fallback():
    ok = np.ones(100, dtype=bool)
    assert _episode(ok).complete
    one = ok.copy()
    one[37] = False
    assert not _episode(one).complete  # one infeasible step
    assert not _episode(ok, stop="diverged at step 99 (t=0.099s): x").complete
    event = FallbackEvent(step=12, reason="the sensor reads below the bound")
    assert not _episode(ok, events=[event]).complete  # the fallback acted


def test_an_infeasible_step_never_ends_a_learning_episode():
    """A learning filter on the 1-D plant, with steps 50-55 of its first episode made
    infeasible: every episode still runs all its steps, the first is not complete (so it
    cannot end learning), and the run goes on to the next episodes."""
    cfg = load_config("paper_case2", ["sim.duration=0.3", "learning.min_episodes=2",
                                      "learning.max_episodes=3"])
    loop = closed_loop(cfg, "gpracbf")
    solve = loop.filt.filter
    calls = {"n": 0}

    def filter_with_infeasible_steps(meas, u_nom):
        out = solve(meas, u_nom)
        calls["n"] += 1
        if 50 <= calls["n"] <= 55:  # the first episode's steps 50-55
            out = dataclasses.replace(out, feasible=False)
        return out

    loop.filt.filter = filter_with_infeasible_steps  # type: ignore[method-assign]
    run = loop.run(seed=0)
    assert len(run.episodes) >= 2
    for ep in run.episodes:
        assert ep.steps == cfg.sim.n_steps == len(ep.trajectory.t) == 300, ep.index
        assert ep.stop_reason == "horizon", ep.index
    first = run.episodes[0]
    assert np.flatnonzero(~first.trajectory.feasible).tolist() == list(range(49, 55))
    assert not first.complete and episode_outcome(first) == "6 infeasible steps"
    assert all(ep.trajectory.feasible.all() for ep in run.episodes[1:])
