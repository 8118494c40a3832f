"""The safety layer's monitor and fallback: its triggers, its modes and the hold's regulation."""

import math

import numpy as np
import pytest

from robot_safety.config import FallbackConfig, build_config
from robot_safety.filters import make_filter
from robot_safety.filters.safeguard import Mode, Safeguard
from robot_safety.plants.base import AxisState

F_LIMIT, SIGMA = -8.0, 0.02


def guard(certified=True, **over):
    cfg = FallbackConfig(**over)
    return Safeguard(F_LIMIT, SIGMA, cfg, -50.0, 1.0, certified, dt=1e-3)


def test_window_tests_do_not_fire_on_noise_alone(rng):
    """A sensor 0.05 N inside a correct bound and 2 N inside the limit: 20000 noisy readings.

    The window test's threshold is 4 std-devs of a 10-sample mean and the single-reading
    test's 6 std-devs: a false alarm in 20000 steps would be a 1e-4 event at most.
    """
    g = guard()
    for _ in range(20000):
        f = -6.0 + SIGMA * rng.standard_normal()
        assert g.trigger(f, -6.05, None) is None


def test_contradiction_by_window_and_by_one_reading(rng):
    g = guard()
    hits = [g.trigger(-6.0 + SIGMA * rng.standard_normal(), -5.96, None) for _ in range(12)]
    assert hits[-1] is not None and hits[-1].kind == "contradiction"
    assert "mean of 10" in hits[-1].reason
    g = guard()
    hit = g.trigger(-6.2, -6.0, None)  # 0.2 N below the bound in one reading (10 sigma)
    assert hit is not None and hit.kind == "contradiction" and "one reading" in hit.reason


def test_guard_levels_of_paper_and_certified_filters():
    # a paper filter acts before the limit: the mean margin 0.01 N is below its +threshold
    g = guard(certified=False)
    hits = [g.trigger(F_LIMIT + 0.01, math.nan, None) for _ in range(10)]
    assert hits[-1] is not None and hits[-1].kind == "guard"
    # a certified filter rides its bound inside the limit: 0.01 N of margin is no trigger ...
    g = guard()
    assert all(g.trigger(F_LIMIT + 0.01, F_LIMIT + 0.02, None) is None for _ in range(50))
    # ... a crossing beyond the noise is
    g = guard()
    hits = [g.trigger(F_LIMIT - 0.05, F_LIMIT - 0.06, None) for _ in range(10)]
    assert hits[-1] is not None and hits[-1].kind == "guard"


def test_an_assumption_triggers_and_the_guard_comes_first():
    g = guard()
    hit = g.trigger(-1.0, -2.0, "damping beyond what the filter accepts")
    assert hit is not None and hit.kind == "assumption"
    g = guard()
    for _ in range(9):
        g.trigger(F_LIMIT - 1.0, -9.5, None)
    hit = g.trigger(F_LIMIT - 1.0, -9.5, "an assumption")
    assert hit is not None and hit.kind == "guard"


def test_retract_until_released_then_hold_only_the_guard_retracts_again():
    g = guard()
    for _ in range(10):
        g.trigger(-6.0, -5.0, None)
    u, mode = g.command(3.0, 0.01, g.trigger(-6.0, -5.0, None))
    assert mode == Mode.RETRACT and u == -50.0 and g.total_events == 1
    # still pressing in, or above the release force: keep retracting
    assert g.command(3.0, 0.005, None)[1] == Mode.RETRACT
    for _ in range(10):
        g.trigger(-3.0, -2.0, None)  # the force back above half the limit
    assert g.command(3.0, 0.001, None)[1] == Mode.RETRACT  # still moving in
    u, mode = g.command(3.0, -0.01, None)
    assert mode == Mode.HOLD and g.f_hold == pytest.approx(-3.0)
    # a contradiction in the hold does not retract again (the bound is known wrong) ...
    assert g.command(3.0, 0.0, g.trigger(-3.0, -2.0, None))[1] == Mode.HOLD
    # ... the guard does
    for _ in range(10):
        hit = g.trigger(F_LIMIT - 0.1, -2.0, None)
    assert g.command(3.0, 0.0, hit)[1] == Mode.RETRACT and g.total_events == 2
    g.reset()
    assert g.mode == Mode.NORMAL and g.counts.events == [] and g.total_events == 2


def test_hold_regulates_the_force_whatever_the_push():
    """The hold on a 1e5 N/m surface with an unknown 0.5 m/s^2 push settles at its force.

    A model-free force regulator with integral action: the push's steady effect is removed,
    so the force ends within 0.02 N of the held level and never reaches the limit.
    """
    m, dt, k, b, push = 1.0, 1e-3, 1e5, 60.0, 0.5
    g = guard()
    g.mode, g.f_hold = Mode.HOLD, -3.0
    x, v = 3.0 / k, 0.0
    worst = 0.0
    for _ in range(5000):
        f = min(0.0, -k * x - b * v) if x > 0 else 0.0
        g.trigger(f, math.nan, None)
        u, mode = g.command(20.0, v, None)  # the filter's own command would press hard
        assert mode == Mode.HOLD and u <= 20.0
        for _ in range(10):
            fs = min(0.0, -k * x - b * v) if x > 0 else 0.0
            v += dt / 10 * ((u + fs) / m + push)
            x += dt / 10 * v
        worst = min(worst, f)
    assert worst > F_LIMIT + 1.0
    assert f == pytest.approx(-3.0, abs=0.02)


def test_resume_after_a_refit_hands_control_back():
    g = guard(relearn_after=0.01, max_resumes=1)
    g.mode = Mode.HOLD
    wants = []
    for _ in range(25):
        g.trigger(-3.0, math.nan, None)
        g.command(0.0, 0.0, None)
        wants.append(g.wants_relearn())
    assert wants.index(True) == 9  # after relearn_after = 10 steps in the hold
    g.resume()
    assert g.mode == Mode.NORMAL and g.resumes == 1
    g.mode = Mode.HOLD
    g.hold_steps = 0
    for _ in range(25):
        g.command(0.0, 0.0, None)
        assert not g.wants_relearn()  # max_resumes reached: hold until the episode ends


def test_learning_filters_get_a_safeguard_others_do_not():
    cfg = build_config({"scenario": "t", "plant": "point_mass",
                        "filter": {"barrier": "force_bound"}})
    for name in ("gpcbf", "gpracbf"):
        filt = make_filter(name, cfg, mass=1.0, force_noise_std=SIGMA)
        assert filt.safeguard is not None and filt.safeguard.certified
    for name in ("none", "cbf", "acbf", "racbf", "clip", "saturate", "energy_tank"):
        assert make_filter(name, cfg, mass=1.0).safeguard is None
    off = build_config({"scenario": "t", "plant": "point_mass", "fallback": {"enabled": False},
                        "filter": {"barrier": "force_bound"}})
    assert make_filter("gpracbf", off, mass=1.0).safeguard is None
    paper = build_config({"scenario": "t", "plant": "point_mass"})
    g = make_filter("gpracbf", paper, mass=1.0, force_noise_std=SIGMA).safeguard
    assert g is not None and not g.certified


def test_filter_output_carries_the_fallback(rng):
    """A certified filter whose sensor contradicts its prior bound retracts with u_min."""
    cfg = build_config({"scenario": "t", "plant": "point_mass",
                        "filter": {"barrier": "force_bound"}})
    filt = make_filter("gpracbf", cfg, mass=1.0, force_noise_std=SIGMA)
    filt.reset_episode()
    # 1 mm in, pressing in slowly, the sensor reads -9 N: far below the prior bound there
    outs = [filt.filter(AxisState(0.001, 0.001, -9.0 + SIGMA * rng.standard_normal()), 5.0)
            for _ in range(3)]
    assert outs[0].mode == Mode.RETRACT and outs[0].u == cfg.filter.u_min
    assert outs[0].status.startswith("fallback")
    assert filt.safeguard.total_events == 1
    assert np.isfinite(outs[0].f_bound) and outs[0].f_bound > -9.0


@pytest.mark.parametrize("sets, expected, episodes", [
    (["learning.min_episodes=1"], "converged", 1),
    (["learning.min_episodes=3", "learning.max_episodes=5", "gp.max_points=10",
      "learning.points_per_episode=10"], "data cap", 2),
])
def test_learning_status_says_how_learning_ended(sets, expected, episodes):
    """``learning_status`` names why the loop stopped, not the filter's state after its update.

    Converged: the first complete episode after ``min_episodes`` whose data settled. Data cap:
    10 points fill the GP after one episode, and one more runs on the full GP.
    """
    from robot_safety.config import load_config
    from robot_safety.sim import run_filter

    cfg = load_config("paper_case2", ["sim.duration=1.0", *sets])
    run = run_filter(cfg, "gpracbf", seed=0)
    assert run.filter_stats["learning_status"] == expected
    assert len(run.episodes) == episodes
    if expected == "converged":
        assert run.final.complete


def test_a_reading_that_bounds_several_contacts_contradicts_nothing_but_is_guarded(rng):
    """``projection < 1`` (a ball in a corner: the reading bounds the summed force from above):
    a reading far beyond the law's bound is no contradiction, the guard still acts on it,
    with its single-reading threshold widened as the reading's noise (1 / projection)."""
    hit = guard().trigger(-6.5, -6.0, None, 0.0, 1.0)
    assert hit is not None and hit.kind == "contradiction"
    g = guard()
    assert all(g.trigger(-6.5 + SIGMA * rng.standard_normal(), -6.0, None, 0.0, 0.5) is None
               for _ in range(200))
    # beyond the limit by 0.2 N: 10 sensor std-devs, but within 6 of a 0.1 projection's 10x
    # noise it is not one reading's alarm ...
    assert guard().trigger(F_LIMIT - 0.2, -6.0, None, 0.0, 0.1) is None
    hit = guard().trigger(F_LIMIT - 0.2, -6.0, None, 0.0, 1.0)
    assert hit is not None and hit.kind == "guard"
    # ... while 2 N beyond the limit is, whatever the projection
    hit = guard().trigger(F_LIMIT - 2.0, -6.0, None, 0.0, 0.5)
    assert hit is not None and hit.kind == "guard"
    # the window's guard widens its own way: a certified filter's further beyond the limit, a
    # paper filter's (which acts before the limit) further inside it
    for certified, sign in [(True, -1.0), (False, 1.0)]:
        g = guard(certified)
        at = F_LIMIT + g.cfg.guard_margin + sign * 1.5 * g.threshold  # 1.5 thresholds out
        hits = [g.trigger(at, math.nan, None, 0.0, 0.5) for _ in range(10)]
        assert (hits[-1] is not None) == (not certified)
        g = guard(certified)
        hits = [g.trigger(at, math.nan, None, 0.0, 1.0) for _ in range(10)]
        assert (hits[-1] is not None) == certified
