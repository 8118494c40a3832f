"""The summary metrics: the violation count is the TRUE force strictly below the limit."""

from __future__ import annotations

import numpy as np
import pytest

from robot_safety.loop import EpisodeResult, RunResult
from robot_safety.metrics import safety_status, summarize, trajectory_metrics

F_LIMIT = -8.0

#: TRUE force: above, exactly at, and below the limit; the sensor disagrees on both sides
#: (it reads below the limit where the true force is above it, and above where it is below).
#: Twice over: contact needs CONTACT_MIN_STEPS (10) steps pressing.
F_TRUE = np.tile([-7.0, -8.0, -8.5, -9.0, -7.9, -8.0], 2)
F_MEAS = np.tile([-8.2, -8.1, -7.5, -7.0, -8.3, -7.9], 2)
TRUE_VIOLATIONS = 4  # -8.5 and -9.0, twice: f_c < f_limit; -8.0 is at the limit, not past it


def _trajectory(f_true: np.ndarray, f_meas: np.ndarray) -> dict[str, np.ndarray]:
    n = len(f_true)
    return {"t": np.arange(n) * 1e-3, "f_true": f_true, "f_meas": f_meas,
            "f_des": np.full(n, -10.0), "margin": f_true - F_LIMIT,
            "feasible": np.ones(n, dtype=bool), "fallback": np.zeros(n, dtype=np.int8),
            "filter_time_us": np.ones(n), "step_time_us": np.ones(n)}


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
