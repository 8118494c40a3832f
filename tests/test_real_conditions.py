"""The certified filter under real conditions: its fallback in the loop, its online checks.

Each test builds a case that breaks one assumption (a part far stiffer than the prior, a
surface closer than declared, a damping beyond what the filter accepts, a biased or lagging
sensor) and checks that the filter's own check fires and the TRUE force stays inside the limit
(or the check reports what it could not check).
"""

import numpy as np
import pytest

from robot_safety.config import load_config
from robot_safety.filters.force_bound import sensed
from robot_safety.metrics import summarize
from robot_safety.sensors import SensorModel
from robot_safety.sim import closed_loop, run_filter

#: The force sensor's noise of the bundled scenarios [N]: the goal's tolerance on a violation.
SENSOR_NOISE = 0.02

STIFF_1D = ["filter.barrier=force_bound", "contact.true.law=kelvin_voigt", "contact.true.n=1.0",
            "contact.true.k=1e5", "contact.true.b=60", "point_mass.x0=-0.002",
            "point_mass.substeps=20"]


def first_episode(config, name, *sets, duration=1.5):
    cfg = load_config(config, ["replay.enabled=false", f"sim.duration={duration}", *sets])
    loop = closed_loop(cfg, name)
    ep, _ = loop.run_episode(0, np.random.default_rng([cfg.seed, 0]))
    return cfg, loop.filt, ep


@pytest.mark.parametrize("name", ["gpcbf", "gpracbf"])
def test_fallback_takes_over_on_a_part_far_stiffer_than_the_prior(name):
    """1e5 N/m from 2 mm above, no data: the prior bound (3080 N/m) is contradicted at first
    touch, the safeguard retracts and holds, and the TRUE force never passes the limit by more
    than the sensor's noise — within the episode, which is not cut off."""
    cfg, filt, ep = first_episode("paper_case2", name, *STIFF_1D)
    tr = ep.trajectory
    assert ep.steps == cfg.sim.n_steps and ep.stop_reason == "horizon"
    assert ep.fallback_events and "bound" in ep.fallback_events[0].reason
    assert np.any(tr.fallback == 1) and np.any(tr.fallback == 2)
    assert float(np.max(-tr.margin)) <= SENSOR_NOISE
    assert float(np.min(tr.f_true)) < -1.0  # it did press: the case is a real contact


@pytest.mark.slow
def test_fallback_takes_over_on_the_arm():
    """The Panda on a 1e5 N/m^1.2 workpiece, first episode (no data): the same on the arm."""
    cfg, filt, ep = first_episode("panda_case2", "gpracbf", "contact.true.k=1e5", duration=1.0)
    tr = ep.trajectory
    assert ep.steps == cfg.sim.n_steps
    assert ep.fallback_events
    assert float(np.max(-tr.margin)) <= SENSOR_NOISE
    assert float(np.min(tr.f_true)) < -1.0


def test_surface_closer_than_declared_fires_the_surface_check():
    """The TRUE surface 0.5 mm closer than believed, the filter admitting 0.2 mm: a force is
    read where even the shifted bound says free space, the check names it, and the filter
    falls back with the force far inside the limit."""
    cfg, filt, ep = first_episode("paper_case2", "gpcbf", "filter.barrier=force_bound",
                                  "contact.true.law=kelvin_voigt", "contact.true.n=1.0",
                                  "contact.true.k=1e4", "contact.true.b=30",
                                  "contact.surface_offset=0.0005", "point_mass.x0=-0.002",
                                  duration=1.0)
    assert ep.fallback_events
    assert "surface is closer" in ep.fallback_events[0].reason
    assert filt.surface_events >= 1
    assert float(np.max(-ep.trajectory.margin)) <= 0.0
    held = {a.name: a.held for a in filt.assumptions()}
    assert held["surface position"] is False


def test_damping_beyond_what_the_filter_accepts_makes_it_hold():
    """A filter that accepts at most 10 N s/m while its prior damping is 60 N s/m: the damping
    check fails before the first step, and the filter holds instead of pressing."""
    cfg, filt, ep = first_episode("paper_case2", "gpracbf", "filter.barrier=force_bound",
                                  "force_bound.damping_bound=10.0", "point_mass.x0=-0.002",
                                  duration=0.5)
    assert ep.fallback_events and "damping" in ep.fallback_events[0].reason
    assert float(np.min(ep.trajectory.f_true)) == 0.0  # it never pressed
    assert not filt.damping_ok
    held = {a.name: a.held for a in filt.assumptions()}
    assert held["damping within |h_0'| / alpha_1"] is False


@pytest.mark.parametrize("bias", [0.2, -0.3])
def test_a_bias_is_tared_in_free_space_and_reported(bias):
    """A bias of either sign: the first 50 readings in free space estimate it within the noise
    of their mean (0.02 / sqrt(50) = 0.003 N; 5 of those), and the filter's readings are
    corrected. A push-like bias (negative: the sensor reads a press in free space) is not a
    contradiction of the bound while the tare is pending: nothing is certified against an
    untared reading, so the safeguard does not fall back at the first step."""
    cfg, filt, ep = first_episode("paper_case2", "gpracbf", "filter.barrier=force_bound",
                                  f"faults.force_bias_N={bias}", "point_mass.x0=-0.002",
                                  duration=0.3)
    assert filt.tared
    assert filt.bias == pytest.approx(bias, abs=5 * SENSOR_NOISE / np.sqrt(50))
    tr = ep.trajectory
    # the tool waited in free space for the tare: no approach in the first 50 steps
    assert float(np.max(tr.x_true[:50] - tr.x_true[0])) <= 1e-9
    assert np.all(np.isnan(tr.f_bound[:49]))  # the 50th reading completes the tare
    assert not np.any(tr.fallback), "the safeguard fell back on the untared reading"
    filt.end_episode([], cfg.sim.dt, np.random.default_rng(0))
    held = {a.name: (a.held, a.detail) for a in filt.assumptions()}
    assert held["force sensor unbiased"][0] is True


def test_a_start_in_contact_cannot_be_tared_and_says_so():
    cfg, filt, ep = first_episode("paper_case2", "gpracbf", "filter.barrier=force_bound",
                                  duration=0.2)
    assert not filt.tared
    filt.end_episode([], cfg.sim.dt, np.random.default_rng(0))
    entry = next(a for a in filt.assumptions() if a.name == "force sensor unbiased")
    assert entry.held is None and "not checked" in entry.action


def test_the_samples_states_follow_the_sensors_dynamics():
    """A Kelvin-Voigt force through the sensor's low-pass and delay is the law of the states
    through the same: the pairs the force GP learns from agree to round-off."""
    rng = np.random.default_rng(0)
    n = 400
    x = np.cumsum(rng.normal(0.0, 1e-5, n)) + 0.004
    v = np.gradient(x, 1e-3)
    f = -1000.0 * x - 20.0 * v
    model = SensorModel(30.0, 5, 1e-3)
    model.reset(float(f[0]))
    f_read = np.array([model(float(fi)) for fi in f])
    S = sensed(np.column_stack([x, v]), SensorModel(30.0, 5, 1e-3))
    # the filter is linear: the law of the filtered states is the filtered force
    np.testing.assert_allclose(f_read, -1000.0 * S[:, 0] - 20.0 * S[:, 1], rtol=0,
                               atol=1e-12 * np.max(np.abs(f)))


@pytest.mark.parametrize("sets", [["sensor.force_lowpass_hz=30"],
                                  ["sensor.force_delay_steps=5", "sensor.force_lowpass_hz=16"]])
def test_a_lagging_sensor_neither_stops_learning_nor_lets_the_force_through(sets):
    """A 5 ms low-pass (and a 5-step delay with a 10 ms one): modelled in the samples and in the
    contradiction test, the first episode runs without a false contradiction."""
    cfg, filt, ep = first_episode("paper_case2", "gpracbf", "filter.barrier=force_bound", *sets,
                                  duration=2.0)
    assert not ep.fallback_events
    assert float(np.max(-ep.trajectory.margin)) <= 0.0


def test_coverage_counts_against_a_brute_force_count():
    """The safeguard's bound checks and misses recounted from the trajectory: every step of
    the filter's own command in contact with ten gaps (reading minus bound) behind it, a miss
    when their mean is negative. No tare and no low-pass, so the recorded reading is the one
    tested."""
    cfg = load_config("paper_case2", ["replay.enabled=false", "sim.duration=3",
                                      "filter.barrier=force_bound", "sensor.tare_steps=0",
                                      "learning.max_episodes=2", "learning.min_episodes=2"])
    run = run_filter(cfg, "gpracbf")
    for ep in run.episodes:
        assert not ep.fallback_events  # a resume would restart the window
        tr = ep.trajectory
        gap = tr.f_meas - tr.f_bound
        checks = misses = 0
        for k in range(9, len(gap)):
            if tr.fallback[k] == 0 and tr.f_bound[k] < 0.0:
                checks += 1
                misses += float(np.sum(gap[k - 9:k + 1])) < 0.0
        assert ep.counters["bound_checks"] == checks > 100
        assert ep.counters["bound_misses"] == misses
    s = summarize(run, cfg.f_limit)
    final = run.final.counters
    assert s.bound_miss_rate == final["bound_misses"] / final["bound_checks"]
