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
    # the episode under way (or the reported one, never handed to end_episode) is counted
    held = {a.name: (a.held, a.detail) for a in filt.assumptions()}
    assert held["force sensor unbiased"][0] is True and "in 1 of 1 episodes" in held[
        "force sensor unbiased"][1]
    filt.end_episode([], cfg.sim.dt, np.random.default_rng(0))
    held = {a.name: (a.held, a.detail) for a in filt.assumptions()}
    assert held["force sensor unbiased"][0] is True
    assert "in 1 of 1 episodes" in held["force sensor unbiased"][1]  # not twice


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


def _approach(k: float, b: float, n: float, x_surface: float, noise: float, seed: int = 0,
              v: float = 0.005):
    """A tool entering a surface at 5 mm/s from 0.1 mm out, 1 kHz samples: x, tared f, xdot.

    Hunt-Crossley ``f = -(k d^n + b d^n xdot)`` for ``n != 1``, Kelvin-Voigt ``-(k d + b
    xdot)`` (its jump ``b xdot`` at the onset) for ``n = 1``, never pulling."""
    dt = 1e-3
    x = x_surface - 1e-4 + v * dt * np.arange(int(1.5e-3 / (v * dt)))
    d = np.maximum(x - x_surface, 0.0)
    if n == 1.0:
        f = np.where(d > 0.0, -(k * d + b * v), 0.0)
    else:
        f = -(k * d**n + b * d**n * v)
    f = np.minimum(f, 0.0) + np.random.default_rng(seed).normal(0.0, noise, len(x))
    return x, f, np.full(len(x), v)


@pytest.mark.parametrize("b, v", [(10.0, 0.005), (80.0, 0.005), (200.0, 0.005), (80.0, 0.002)])
def test_a_damped_surfaces_onset_is_where_the_force_jumped_not_b_v_over_k_earlier(b, v):
    """At one approach speed a damped surface's force jumps by b v at its onset; the line
    through the contact samples alone puts the onset b v / k earlier (0.4 mm at 1000 N/m,
    80 N s/m). The free samples before the contact, reading no force where that line
    predicts one, place it within a sample's travel of where it is."""
    from robot_safety.filters.force_bound import contact_onset

    noise, x_s = 0.02, 3e-4
    x, f, xdot = _approach(1000.0, b, 1.0, x_s, noise, v=v)
    x0, sd = contact_onset(x, f, xdot, np.ones(len(x), bool), noise, 1e-6)
    step, jump = v * 1e-3, b * v
    if jump > 6.0 * noise:  # a jump the sensor reads: the onset within a sample's travel
        assert x_s - 2 * step <= x0 <= x_s + step, (x0, jump / 1000.0)
        assert x0 - 3.0 * sd >= x_s - 0.05e-3  # the shift asked: micrometres, not b v / k
    else:  # a jump within the noise: the line's onset, early by at most b v / k, never late
        assert x_s - jump / 1000.0 - 2 * step <= x0 <= x_s + step, x0


@pytest.mark.parametrize("n", [1.2, 1.5])
def test_a_softening_surfaces_onset_is_not_moved_later_than_the_line_puts_it(n):
    """A Hunt-Crossley onset rises from zero (no jump): the estimate lies between the onset
    and the first contact sample (a softening law's onset looks later than it is, which the
    bound's GP covers), whatever the free samples before it read."""
    from robot_safety.filters.force_bound import contact_onset

    noise, x_s, k = 0.01, 3e-4, 2e4 if n == 1.2 else 1e5
    found = 0
    for seed in range(10):  # a slow rise through the noise may give no clean approach: None
        x, f, xdot = _approach(k, 20.0, n, x_s, noise, seed)
        onset = contact_onset(x, f, xdot, np.ones(len(x), bool), noise, 1e-6)
        if onset is None:
            continue
        found += 1
        x0, sd = onset
        pressed = np.convolve(f < -4.0 * noise, np.ones(5, dtype=int), mode="valid") == 5
        first = x[np.flatnonzero(pressed)[0]]
        assert x_s <= x0 <= first, (seed, x0)  # later than the onset (no jump), never after
    assert found >= 3


def _impact(k: float, b: float, v0: float, noise: float, seed: int, mass: float = 1.0,
            push: float = 1.0, x_surface: float = 3e-4, x_noise: float = 0.0,
            v_noise: float = 0.0):
    """A mass entering a Kelvin-Voigt surface at ``v0`` (coasting in free space, a constant
    push once in contact), 1 kHz samples of (x, tared f, xdot) from 0.1 mm out: the surface
    decelerates it, so the rate changes along the contact (the case a smoothed rate gets
    wrong). Integrated at 50 kHz."""
    dt, sub = 1e-3, 50
    h = dt / sub
    x, v = x_surface - 1e-4, v0
    rows = []
    for _ in range(int(0.2e-3 / (v0 * dt)) + 60):
        f = 0.0
        for _ in range(sub):
            d = x - x_surface
            f = min(-(k * d + b * v), 0.0) if d > 0.0 else 0.0
            v += h * ((push if d > 0.0 else 0.0) + f) / mass
            x += h * v
        rows.append((x, f, v))
    X = np.array(rows)
    rng = np.random.default_rng(seed)
    f = X[:, 1] + rng.normal(0.0, noise, len(X))
    return (X[:, 0] + rng.normal(0.0, x_noise, len(X)), f,
            X[:, 2] + rng.normal(0.0, v_noise, len(X)))


@pytest.mark.parametrize("b, v0", [(20.0, 0.01), (80.0, 0.005), (150.0, 0.005), (200.0, 0.01)])
def test_the_onsets_jump_measures_the_damping_of_an_impact(b, v0):
    """The force jumps by b xdot where a damped part is met: fitted on the approach's first
    contact samples with the onset the free samples place, the damping's estimate lies within
    three of its standard errors of the part's on nearly every seed, and is unbiased (the
    seeds' mean within four standard errors of that mean)."""
    from robot_safety.filters.force_bound import contact_onset, onset_jump

    noise, k = 0.02, 1000.0
    errors, covered = [], 0
    seeds = range(30)
    for seed in seeds:
        x, f, xdot = _impact(k, b, v0, noise, seed)
        usable = np.ones(len(x), bool)
        x0, sd = contact_onset(x, f, xdot, usable, noise, 1e-6)
        b_hat, se, v_in = onset_jump(x, f, xdot, usable, noise, x0, sd)
        assert 0.5 * v0 < v_in < 2.0 * v0  # the entry rate
        errors.append((b_hat - b) / se)
        covered += abs(b_hat - b) <= 3.0 * se
    assert covered >= len(seeds) - 2, errors
    z = np.array(errors)
    assert abs(float(np.mean(z))) <= 4.0 / np.sqrt(len(z)) * max(float(np.std(z)), 1.0), z


def test_the_onsets_jump_needs_an_approach():
    """Without free samples before the contact (a start in contact) there is no jump to read."""
    from robot_safety.filters.force_bound import onset_jump

    x, f, xdot = _impact(1000.0, 80.0, 0.005, 0.02, 0)
    start = int(np.flatnonzero(f < -0.5)[0])
    sl = slice(start, None)
    assert onset_jump(x[sl], f[sl], xdot[sl], np.ones(len(x) - start, bool), 0.02,
                      3e-4, 1e-6) is None


@pytest.mark.parametrize("name", ["gpcbf", "gpracbf"])
def test_a_damped_parts_jump_is_not_learned_as_a_stiffness(name):
    """KV 2000/150 approached from 2 mm at 5 mm/s: the force jumps by ``b xdot`` = 0.75 N at
    the onset. The first approach's readings in the noise just after the estimated onset
    (within its few microns of uncertainty, before the jump) are free space, not contact
    data: with one of them beside the jump's first samples the likelihood fit read the step
    as a stiffness error at the top of its grid (100 times the prior's, on a length scale of
    0.6 mm), the bound swung by newtons between its samples, the damping it implied at
    rates never seen reached 2e3 N s/m, and the damping check held the tool off the part in
    every episode (no contact in 12). Now the first samples kept are the jump's, the
    amplitude stays below the grid's top, and the filter presses safely and completes."""
    cfg = load_config("paper_case2", ["replay.enabled=false", "filter.barrier=force_bound",
                                      "contact.true.law=kelvin_voigt", "contact.true.n=1.0",
                                      "contact.true.k=2000", "contact.true.b=150",
                                      "point_mass.x0=-0.002", "seed=0"])
    loop = closed_loop(cfg, name)
    filt = loop.filt
    ep, records = loop.run_episode(0, np.random.default_rng([cfg.seed, 0]))
    filt.end_episode(records, loop.dt, np.random.default_rng([cfg.seed, 0]))
    noise = cfg.point_mass.force_noise_std
    S, F = filt.force_gp.S, filt._force_F
    assert len(F) > 0
    entering = S[:, 1] > 0.5 * cfg.force_bound.explore_speed
    assert not np.any(entering & (F > -4.0 * noise))  # no reading in the noise at speed
    top = 100.0 * filt.force_amplitudes[0]
    assert filt.force_gp.amplitudes[0] < top
    s = summarize(run_filter(cfg, name), cfg.f_limit)
    assert s.completed
    assert s.violations_all_episodes == 0 and s.max_violation_all_episodes_N == 0.0
    assert s.constrained_mean_margin_N < 0.3  # it presses (the limit is 8 N away at rest)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["gpcbf", "gpracbf"])
def test_a_damped_part_approached_from_free_space_is_pressed_safely(name):
    """KV 1000/150 (7.5 times the model's damping) approached from 2 mm: the jump at first
    contact measures the damping, the speed is held to what the margin carries (b xdot within
    h_0 wherever the learned bound is), and the filter presses close to the limit with the
    TRUE force inside it over every step of every episode. Without the jump's reading the
    filter never pressed this part (no contact or learning incomplete at about 7 N of margin);
    without the speed cap the damping's force passed the limit by 0.4 N in learning."""
    cfg = load_config("paper_case2", ["replay.enabled=false", "filter.barrier=force_bound",
                                      "contact.true.law=kelvin_voigt", "contact.true.n=1.0",
                                      "contact.true.k=1000", "contact.true.b=150",
                                      "point_mass.x0=-0.002"])
    run = run_filter(cfg, name)
    s = summarize(run, cfg.f_limit)
    assert s.completed
    assert s.violations_all_episodes == 0 and s.max_violation_all_episodes_N == 0.0
    assert s.constrained_mean_margin_N < 0.5  # it presses (the limit is 8 N away at rest)


#: Two ``surfaces_1d`` draws whose first press went millimetres beyond the data: Hunt-Crossley
#: n 0.92 (stiffening faster than a line at small penetration), 180 N s/m, the surface 0.06 mm
#: farther, 0.0053 N of noise; and n 1.03, 104 N s/m, 0.07 mm closer, 0.043 N of noise.
BEYOND_THE_DATA = {
    "n 0.92": ["seed=588898721", "contact.true.n=0.9198134886292163",
               "contact.true.k=1218.9426396556817", "contact.true.b=179.7972359978072",
               "contact.surface_offset=-6.239337652659647e-05",
               "point_mass.force_noise_std=0.005310780028641546"],
    "n 1.03": ["seed=956545323", "contact.true.n=1.025052726843073",
               "contact.true.k=924.1202963616456", "contact.true.b=103.93911473820901",
               "contact.surface_offset=7.242471101626741e-05",
               "point_mass.force_noise_std=0.04323648044450422"],
}


@pytest.mark.parametrize("case", sorted(BEYOND_THE_DATA))
def test_beyond_the_bounds_reach_the_reading_holds_the_limit(case):
    """Pressed 2-3 mm beyond its deepest sample, the bound is its prior's extrapolation; the
    safeguard's test cannot see an error of it at speed (the damping's allowance ``b xdot``,
    0.3 N at 5 mm/s, hides it) and sees it only as the tool slows at the limit, after the
    crossing. Beyond ``force_bound.extrapolation_margin`` (0.5 N) of force past the data the
    reading caps the rate as well: GPCBF keeps the TRUE force inside the limit over every step
    of every episode, completes, and the cap set the speed there; with the margin beyond the
    part's forces (the bound alone) it never does. On these draws the bound alone passed the
    limit (by 0.024 and 0.040 N) while its stiffness error also varied over the rate; with the
    stiffness error a function of the penetration alone it holds them too, so the crossing is
    no longer this test's to show (``test_the_reading_caps_the_rate_beyond_the_bounds_reach``
    checks where the cap acts against the bound's values)."""
    sets = ["replay.enabled=false", *BEYOND_THE_DATA[case]]
    cfg = load_config("surfaces_1d", sets)
    run = run_filter(cfg, "gpcbf")
    s = summarize(run, cfg.f_limit)
    assert s.completed
    assert s.violations_all_episodes == 0 and s.max_violation_all_episodes_N == 0.0
    assert run.filter_stats["rate_cap_steps"] > 0
    cfg = load_config("surfaces_1d", [*sets, "force_bound.extrapolation_margin=100"])
    assert run_filter(cfg, "gpcbf").filter_stats["rate_cap_steps"] == 0


#: ``surfaces_arm`` run 3: a 8.5e4 N/m part with 65 N s/m, 0.03 mm closer than believed, met
#: from 2 mm; its first touch contradicts the prior bound, and the hold's re-fits spend their
#: budget before the bound agrees with the sensor.
STIFF_HELD = ["seed=958438296", "contact.true.k=84793.11476578776",
              "contact.true.b=65.1992482414736", "contact.surface_offset=3.194317165305902e-05",
              "arm.model_error.mass_scale=0.0032772743746925016",
              "arm.model_error.inertia_scale=0.11234347017532376",
              "arm.model_error.viscous_friction=0.4583523734855396",
              "arm.plane.normal[0]=-0.03399151712348725"]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["gpcbf", "gpracbf"])
def test_a_hold_whose_refits_are_spent_still_hands_back_when_the_bound_agrees(name):
    """The safeguard's hold hands the axis back when the re-fitted bound agrees with the
    sensor; the re-fits of an episode have a budget of points. On this part the second re-fit
    spent it and missed the agreement by 14 mN (the reading's window mean against the
    certified force less the threshold), and the hold then lasted the rest of the episode
    (9,600 of 10,000 steps) in both learning episodes: GPRaCBF ended learning on an episode
    that never touched the part (no contact, 8 N of margin), GPCBF incomplete at 7.7 N. The
    check is now made on the bound as it is once the budget is spent: both press the part
    safely over every step of every episode and complete."""
    cfg = load_config("surfaces_arm", ["replay.enabled=false", *STIFF_HELD])
    run = run_filter(cfg, name)
    s = summarize(run, cfg.f_limit)
    assert s.status == "safe" and s.completed
    assert s.violations_all_episodes == 0 and s.max_violation_all_episodes_N == 0.0
    assert s.constrained_mean_margin_N < 0.5  # it presses (the limit is 8 N away at rest)


@pytest.mark.slow
def test_a_stiff_part_under_position_noise_is_held_on_the_reading():
    """KV 3e5/30 approached from 2 mm with 7 um of penetration noise (the Panda's 1e-5 rad joint
    noise along its tool axis: 2.1 N of spring force). A force regressed on such penetrations
    is flattened, and the bound at the data's deep edge reads less force than there is; the
    tool then creeps over the limit at a fraction of a mm/s while the contradiction test,
    widened by the same noise, looks on. With the rate capped on the reading (0.02 N is 0.07
    um there) GPRaCBF is safe over every step of every episode and completes; the same run
    without that cap passes the limit by more than the sensor's noise (measured: 0.071 N). At
    1e5 N/m the damping read at its rate holds the run without the cap too (0 violations over
    seeds 0-2 and b 20-60), so the case is the stiffer part."""
    sets = ["replay.enabled=false", "filter.barrier=force_bound", "contact.true.law=kelvin_voigt",
            "contact.true.n=1.0", "contact.true.k=3e5", "contact.true.b=30",
            "point_mass.x0=-0.002", "point_mass.position_noise_std=7e-6"]
    cfg = load_config("paper_case2", sets)
    s = summarize(run_filter(cfg, "gpracbf"), cfg.f_limit)
    assert s.completed
    assert s.violations_all_episodes == 0 and s.max_violation_all_episodes_N == 0.0
    assert s.constrained_mean_margin_N < 1.5  # it presses (the limit is 8 N away at rest)
    cfg = load_config("paper_case2", [*sets, "force_bound.measured_cap=false"])
    s = summarize(run_filter(cfg, "gpracbf"), cfg.f_limit)
    assert s.max_violation_all_episodes_N > SENSOR_NOISE


@pytest.mark.slow
def test_a_stiff_part_on_the_arm_is_pressed_to_the_readings_resolution(monkeypatch):
    """The Panda on KV 1e5/200 (6.9 um of penetration noise along its tool axis: 0.7 N of
    spring force). Robust to that noise the barrier kept 1.2 N of margin; where the reading
    caps the rate it carries the reading's noise instead, and the cap keeps its fixed point
    four jitter std-devs inside the limit (the TRUE force's own spread there, ~0.03 N, which
    the joints' velocity noise drives through the speed barrier). GPRaCBF is safe over every
    step of every episode, completes and keeps less than 0.3 N of mean margin; without the
    jitter's share the same run passes the limit in its reported episode by more than the
    sensor's noise (measured: 0.031 N), and without the reading's share it keeps over 0.9 N."""
    from robot_safety.filters import force_bound

    sets = ["replay.enabled=false", "contact.true.law=kelvin_voigt", "contact.true.n=1.0",
            "contact.true.k=1e5", "contact.true.b=200"]
    cfg = load_config("panda_case2", sets)
    s = summarize(run_filter(cfg, "gpracbf"), cfg.f_limit)
    assert s.completed
    assert s.violations_all_episodes == 0 and s.max_violation_all_episodes_N == 0.0
    assert s.constrained_mean_margin_N < 0.3
    robust = load_config("panda_case2", [*sets, "force_bound.reading_robust=false"])
    assert summarize(run_filter(robust, "gpracbf"), cfg.f_limit).constrained_mean_margin_N > 0.9
    monkeypatch.setattr(force_bound, "JITTER_SIGMAS", 0.0)
    s = summarize(run_filter(cfg, "gpracbf"), cfg.f_limit)
    assert s.max_violation_all_episodes_N > SENSOR_NOISE


@pytest.mark.parametrize("k, b", [(1e5, 30.0), (1e5, 200.0), (1000.0, 80.0)])
def test_the_onset_free_bound_holds_where_the_position_is_noisy(k, b):
    """On a stiff part a few micrometres of position noise are newtons of spring force: the
    least-squares jump needs the onset, whose uncertainty makes its upper value hundreds of N
    s/m wide (or, in a window of three samples, leaves no fit), while ``b <= -f / xdot`` at
    each contact sample needs none. That bound stays above the part's damping on every seed
    with an approach (its noise allowances are four std-devs) and, where the fit exists, so
    does the fit's upper value."""
    from robot_safety.filters.force_bound import (
        ESTIMATE_SIGMAS,
        contact_onset,
        jump_upper,
        onset_jump,
    )

    noise, x_noise, v_noise = 0.02, 3e-6, 2e-4
    found = 0
    for seed in range(30):
        x, f, xdot = _impact(k, b, 0.005, noise, seed, mass=2.0, x_noise=x_noise,
                             v_noise=v_noise)
        usable = np.ones(len(x), bool)
        hi = jump_upper(x, f, xdot, usable, noise, v_noise)
        if hi is None:  # the noisy position read no clean approach
            continue
        found += 1
        assert b <= hi < 10.0 * b, (seed, hi)
        onset = contact_onset(x, f, xdot, usable, noise, x_noise)
        jump = onset and onset_jump(x, f, xdot, usable, noise, *onset)
        if jump:
            assert jump[0] + ESTIMATE_SIGMAS * jump[1] >= b, (seed, jump)
    assert found >= 25
