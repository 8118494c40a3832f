"""The summary metrics: the violation count is the TRUE force strictly below the limit."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from _trajectories import synthetic

from robot_safety.config import load_config
from robot_safety.loop import EpisodeResult, RunResult
from robot_safety.metrics import (
    _ENTRY_KEYS,
    FilterSummary,
    force_noise_std,
    safety_status,
    summarize,
    trajectory_metrics,
)
from robot_safety.output import _jsonable
from robot_safety.sim import run_filter
from robot_safety.trajectory import Trajectory

F_LIMIT = -8.0

#: TRUE force: above, exactly at, and below the limit; the sensor disagrees on both sides
#: (it reads below the limit where the true force is above it, and above where it is below).
#: Twice over: contact needs CONTACT_MIN_STEPS (10) steps pressing.
F_TRUE = np.tile([-7.0, -8.0, -8.5, -9.0, -7.9, -8.0], 2)
F_MEAS = np.tile([-8.2, -8.1, -7.5, -7.0, -8.3, -7.9], 2)
TRUE_VIOLATIONS = 4  # -8.5 and -9.0, twice: f_c < f_limit; -8.0 is at the limit, not past it


def _trajectory(f_true: np.ndarray, f_meas: np.ndarray) -> Trajectory:
    n = len(f_true)
    return synthetic(n, f_true=f_true, f_meas=f_meas, f_des=np.full(n, -10.0),
                     margin=f_true - F_LIMIT, filter_time_us=np.ones(n), step_time_us=np.ones(n))


def test_the_counts_are_on_the_true_force_strictly_below_the_limit():
    """Neither the measured force nor a step exactly at the limit counts as a violation."""
    assert np.count_nonzero(F_MEAS < F_LIMIT) != TRUE_VIOLATIONS
    assert np.count_nonzero(F_TRUE <= F_LIMIT) != TRUE_VIOLATIONS
    m = trajectory_metrics(_trajectory(F_TRUE, F_MEAS), F_LIMIT)
    assert m["violations"] == TRUE_VIOLATIONS
    assert m["max_violation_N"] == pytest.approx(1.0) and m["min_margin_N"] == -1.0


def test_every_episode_is_counted_the_same_way():
    """The reported episode, each episode's log entry and the all-episode total."""
    n = len(F_TRUE)
    learning = EpisodeResult(0, n, "horizon", _trajectory(F_TRUE, F_MEAS))
    final = EpisodeResult(1, n, "horizon", _trajectory(F_TRUE[::-1], F_MEAS[::-1]))
    clean = EpisodeResult(1, n, "horizon", _trajectory(np.full(n, -8.0), F_MEAS))
    s = summarize(RunResult("f", [learning, final], {}, {}, learns=True), F_LIMIT)
    assert s.violations == TRUE_VIOLATIONS
    assert [ep.violations for ep in s.episode_log] == [TRUE_VIOLATIONS, TRUE_VIOLATIONS]
    assert s.violations_all_episodes == 2 * TRUE_VIOLATIONS
    assert s.status == "violated"
    # at the limit on every step of the reported episode: no violation there, but the
    # learning episode's make it violated-in-learning, never safe
    s = summarize(RunResult("f", [learning, clean], {}, {}, learns=True), F_LIMIT)
    assert (s.violations, s.violations_all_episodes) == (0, TRUE_VIOLATIONS)
    assert s.status == "violated-in-learning" == safety_status(s.to_dict())


def test_a_summary_json_entry_reads_back_to_the_same_typed_summary():
    """``FilterSummary.from_dict`` inverts ``to_dict`` through JSON, counters and GP included:
    a learning GP filter on the certified bound, an adaptive filter, the tank (its own
    statistics) and a filter of an arm (the plant's counters)."""
    cases = [("paper_case2", "gpracbf", ["filter.barrier=force_bound", "sim.duration=1.0",
                                          "learning.max_episodes=2"]),
             ("paper_case2", "racbf", ["sim.duration=0.5"]),
             ("paper_case2", "energy_tank", ["sim.duration=0.5"]),
             ("panda_case2", "cbf", ["sim.duration=0.3"])]
    for scenario, name, over in cases:
        cfg = load_config(scenario, over)
        s = summarize(run_filter(cfg, name), cfg.f_limit, force_noise_std(cfg))
        entry = json.loads(json.dumps(_jsonable(s.to_dict())))  # as summary.json holds it
        back = FilterSummary.from_dict(name, entry)
        assert _jsonable(back.to_dict()) == entry, name
        assert back.counters == s.counters and back.episode_log == s.episode_log, name
        assert back.gp == s.gp and (back.gp is not None) == (name == "gpracbf"), name
        assert back.theta_hat_final == s.theta_hat_final and back.status == s.status, name
        assert _jsonable(back.filter_stats) == _jsonable(s.filter_stats), name
        # every key the typed fields write is known to from_dict (a new field goes there too)
        written = set(dataclasses.replace(s, counters={}, filter_stats={}).to_dict())
        assert written <= _ENTRY_KEYS, (name, written - _ENTRY_KEYS)
    assert s.counters, "the arm's run has counters: the split is tested"


def test_the_trajectory_fields_are_its_columns_and_the_file_holds_them_in_order():
    """A field added to :class:`Trajectory` without its column (or the reverse) fails here;
    the file's arrays are the columns kept, the plant's signals, the constants, then the
    run's identity."""
    import dataclasses

    from robot_safety.trajectory import COLUMNS, TrajectoryFile

    assert tuple(f.name for f in dataclasses.fields(Trajectory))[:-1] == COLUMNS
    rows = [tuple(float(k) for _ in COLUMNS) for k in range(3)]
    traj = Trajectory.from_rows(rows, {"q": [np.zeros(7)] * 3})
    assert traj.feasible.dtype == bool and traj.fallback.dtype == np.int8 and len(traj) == 3
    record = TrajectoryFile(traj, {"normal": np.array([0.0, 0.0, 1.0])}, -8.0, "cbf", "s",
                            "arm", omitted=("gp_mu", "gp_sigma"))
    keys = list(record.arrays())
    assert keys == [c for c in COLUMNS if c not in ("gp_mu", "gp_sigma")] + [
        "q", "normal", "f_limit", "filter", "scenario", "plant"]
    with pytest.raises(ValueError):  # a row without one value per column
        Trajectory.from_rows([row[:-1] for row in rows])
    with pytest.raises(ValueError, match="has 2 values for 3 steps"):
        Trajectory.from_rows(rows, {"q": [np.zeros(7)] * 2})
    with pytest.raises(ValueError, match="name of a column"):
        Trajectory.from_rows(rows, {"margin": [0.0] * 3})
    with pytest.raises(ValueError, match="not columns"):
        TrajectoryFile(traj, {}, -8.0, "cbf", "s", "arm", omitted=("q",))
