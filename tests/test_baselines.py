"""The practitioner baselines clip, saturate and energy_tank: each one's defining property."""

import math

import numpy as np
import pytest

import robot_safety as rs
from robot_safety.config import PAPER_FILTERS, ScenarioConfig, load_config
from robot_safety.errors import ConfigError
from robot_safety.filters import CommandSaturation, EnergyTank, ReferenceClip, filter_names
from robot_safety.plants.base import AxisState
from robot_safety.sim import run_filter

BASELINES = ("clip", "saturate", "energy_tank")

#: A Kelvin-Voigt surface 100 times stiffer than the paper's, approached from 2 mm, and a model
#: that knows it (so the tank is sized for it and empties).
STIFF = ["contact.true.law=kelvin_voigt", "contact.true.n=1.0", "contact.true.k=1e5",
         "contact.true.b=60", "point_mass.x0=-0.002", "contact.model.k=1e5", "contact.model.b=60",
         "adaptation.theta_min=[9e4, 5]", "adaptation.theta_max=[1.2e5, 100]"]


def case2(*overrides: str, duration: float = 2.0) -> ScenarioConfig:
    """The paper's case 2 for ``duration`` s (its reference passes the limit at 0.64 s)."""
    return load_config("paper_case2", [f"sim.duration={duration}", *overrides])


def test_registered_after_the_paper_six_which_stay_the_default():
    assert filter_names()[:6] == PAPER_FILTERS
    assert filter_names()[6:9] == BASELINES
    assert ScenarioConfig().filters == list(PAPER_FILTERS)
    assert load_config("paper_case2").filters == list(PAPER_FILTERS)


@pytest.mark.parametrize("key", ["clip_margin", "saturate_margin", "tank_margin"])
def test_a_margin_must_lie_inside_the_limit(key):
    with pytest.raises(ConfigError, match=f"baselines.{key} = 8 N must be below"):
        load_config("paper_case2", [f"baselines.{key}=8.0"])
    with pytest.raises(ConfigError, match=f"baselines.{key}"):
        load_config("paper_case2", [f"baselines.{key}=-0.1"])


def test_constructors_refuse_what_their_guarantee_excludes():
    theta0 = np.array([1080.0, 20.0])
    with pytest.raises(ValueError, match="margin"):
        ReferenceClip(None, theta0, -8.0, 8.0)
    with pytest.raises(ValueError, match="u_min"):
        CommandSaturation(None, theta0, -8.0, 0.5, u_min=8.0, u_max=50.0)
    with pytest.raises(ValueError, match="must contain 0"):
        EnergyTank(None, theta0, -8.0, 0.5, 1080.0, 1.0, 1e-3, 50.0, u_min=1.0, u_max=50.0)
    with pytest.raises(ValueError, match="stiffness"):
        EnergyTank(None, theta0, -8.0, 0.5, 0.0, 1.0, 1e-3, 50.0, u_min=-50.0, u_max=50.0)
    with pytest.raises(ConfigError, match="filter.u_min"):
        rs.make_filter("saturate", case2("filter.u_min=9.0"), mass=1.0)


@pytest.mark.parametrize("margin", [0.1, 0.5, 1.0])
def test_clip_never_asks_beyond_its_bound_and_the_nominal_tracks_the_clipped_reference(margin):
    cfg = case2(f"baselines.clip_margin={margin}")
    filt = rs.make_filter("clip", cfg, mass=1.0)
    bound = cfg.f_limit + margin
    for f_des in np.linspace(-30.0, 0.0, 301):
        f_ref = filt.reference(float(f_des))
        assert f_ref >= bound
        assert f_ref == (f_des if f_des >= bound else bound)
    run = run_filter(cfg, "clip")
    tr = run.final.trajectory
    f_ref = np.maximum(tr.f_des, bound)
    assert np.any(tr.f_des < bound)  # the reference was clipped: the test says something
    assert np.any(tr.f_des != f_ref)
    np.testing.assert_array_equal(tr.u_safe, tr.u_nom)  # clip never overrides
    # the recorded nominal command is the controller's on the CLIPPED reference, its
    # integrator included (anti-windup never triggers: the command is never overridden)
    n = cfg.nominal
    err = tr.f_meas - f_ref
    integral = np.concatenate([[0.0], np.cumsum(err)[:-1]]) * cfg.sim.dt
    expected = -f_ref + n.kp * err + n.ki * integral - n.kd * tr.xdot_meas
    np.testing.assert_allclose(tr.u_nom, expected, rtol=0, atol=1e-9)
    assert run.filter_stats["clipped_steps"] == int(np.sum(tr.f_des < bound))


@pytest.mark.parametrize("margin", [0.1, 1.0])
def test_saturate_never_commands_beyond_its_bound(margin):
    cfg = case2(f"baselines.saturate_margin={margin}")
    run = run_filter(cfg, "saturate")
    tr = run.final.trajectory
    ceiling = -cfg.f_limit - margin
    assert np.all(tr.u_safe <= ceiling)
    assert np.any(tr.u_nom > ceiling)  # the ceiling acted
    np.testing.assert_array_equal(tr.u_safe, np.minimum(tr.u_nom, ceiling))
    assert run.filter_stats["saturated_steps"] == int(np.sum(tr.u_nom > ceiling))


def test_tank_energy_never_negative_on_a_stiff_surface():
    cfg = case2(*STIFF, "baselines.tank_margin=0.5", duration=2.0)
    run = run_filter(cfg, "energy_tank")
    tr, tank = run.final.trajectory, run.constants["tank_energy"]
    capacity = (-cfg.f_limit - 0.5) ** 2 / (2.0 * 1e5)
    assert run.filter_stats["tank_capacity_J"] == pytest.approx(capacity)
    assert tank.shape == tr.t.shape and tank[0] == pytest.approx(capacity)
    assert np.all(tank >= 0.0)
    assert tank.min() < 0.02 * capacity  # drawn down to its floor: the test says something
    assert np.all(tr.feasible)
    assert np.any(tr.u_safe < tr.u_nom)  # the tank limited the command
    # the work the commands did (the exact work of a held command over each step, on the TRUE
    # displacement) stays within the tank; the semi-implicit integrator and the force's change
    # within a step leave a few per cent between the booked and the true work
    work = np.cumsum(tr.u_safe[:-1] * np.diff(tr.x_true))
    assert work.max() <= 1.05 * capacity
    assert np.max(tr.margin) > 0.0 and run.final.steps == cfg.sim.n_steps


def test_tank_admits_the_nearest_command_that_keeps_it_above_its_floor():
    filt = EnergyTank(None, np.array([1080.0, 20.0]), -8.0, 0.5, 1080.0, 1.0, 1e-3, 50.0,
                      u_min=-50.0, u_max=50.0)
    meas = AxisState(x=0.005, xdot=0.01, f=-5.0)
    filt.energy = filt.floor + 1e-5  # a reserve of 10 uJ
    lo, hi = filt.admissible(meas)
    assert lo <= 0.0 <= hi
    h = filt.reserve
    for u in (lo, hi):  # the bounds are where a condition is active
        slack = min(h - filt.predicted_work(meas, u),
                    filt.alpha * h - filt.predicted_power(meas, u))
        assert slack == pytest.approx(0.0, abs=1e-12)
    out = filt.filter(meas, 20.0)
    assert out.u == pytest.approx(hi) and out.feasible and out.constraint >= -1e-12
    assert filt.filter(meas, 0.5 * hi).u == 0.5 * hi  # inside: passed through
    filt.energy = filt.floor - 1e-3  # a deficit a single step cannot return
    out = filt.filter(meas, 5.0)
    assert not out.feasible and out.u < 5.0


@pytest.mark.slow
@pytest.mark.parametrize("name", BASELINES)
def test_closed_loop_smoke_point_mass(name):
    result = rs.simulate("paper_case2", filters=[name], overrides=["sim.duration=1.5"])
    s = result.filters[name]
    assert s.steps == 1500 and s.completed and not s.diverged and s.contact_made
    assert s.violations == 0 and math.isfinite(s.constrained_mean_margin_N)
    arrays = result.trajectory_file(name).arrays()  # what its trajectory.npz holds
    assert np.all(np.isfinite(arrays["u_safe"])) and "f_des" in arrays
    assert ("tank_energy" in arrays) == (name == "energy_tank")


@pytest.mark.slow
@pytest.mark.parametrize("name", BASELINES)
def test_closed_loop_smoke_arm(name):
    result = rs.simulate("panda_case2", filters=[name], overrides=["sim.duration=0.4"])
    s = result.filters[name]
    assert s.steps == 400 and s.completed and not s.diverged and s.contact_made
    assert np.all(np.isfinite(result.trajectory(name).u_safe))
