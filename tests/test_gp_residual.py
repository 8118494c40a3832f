"""The GP's training targets are the barrier-rate error of the model (eq. 14 / Delta of (24))."""

import numpy as np
import pytest

from robot_safety.barrier import ContactForceBarrier
from robot_safety.config import build_config
from robot_safety.filters import StepRecord
from robot_safety.filters.gp_residual import GPResidual
from robot_safety.plants.point_mass import PointMassPlant


def rollout(noise=0.0, steps=1500):
    cfg = build_config({"plant": "point_mass", "point_mass": {"force_noise_std": noise,
                                                               "x0": 0.004}})
    plant = PointMassPlant(cfg)
    plant.reset(np.random.default_rng(0))
    recs = []
    for k in range(steps):
        u = 6.0 + 3.0 * np.sin(2 * np.pi * 1.3 * k * cfg.sim.dt) + (2.0 if (k // 37) % 2 else 0)
        m, t = plant.measured(), plant.true_state()
        recs.append(StepRecord(np.array([m.x, m.xdot]), m.f, u, np.array([t.x, t.xdot]), t.f))
        plant.step(u)
    return cfg, recs


@pytest.mark.parametrize("data", ["measured", "oracle"])
def test_targets_are_the_parametric_error_under_kelvin_voigt(data):
    """TRUE KV theta* = [1000, 10]: Delta vs theta_ref is (b_ref/m)(theta* - theta_ref)^T phi,
    and vanishes for theta_ref = theta*, whatever the input does (it jumps every 37 steps)."""
    cfg, recs = rollout()
    cfg = build_config({"plant": "point_mass", "gp": {"data": data, "noise_std": 1e-6,
                                                      "fit_amplitude": False}})
    bar = ContactForceBarrier(-8.0, 1.0, "model")
    theta_star = np.array([1000.0, 10.0])
    for theta_ref in (theta_star, np.array([1080.0, 20.0])):
        res = GPResidual(cfg.gp, cfg.learning, bar)
        res.learn(recs, cfg.sim.dt, theta_ref, np.random.default_rng(1))
        z = res.gp.Z - res._eps
        expected = (theta_ref[1] / 1.0) * (res._S @ (theta_star - theta_ref))
        hdot_scale = np.abs(theta_ref[0] * res._S[:, 1]).max()  # |k xdot| ~ 50 N/s here
        # what is left is the discretisation of a 1 kHz window against the plant's 10 kHz
        # sub-steps (second order with the trapezoidal state mean): below 1 % of the rate
        assert np.max(np.abs(z - expected)) < 0.01 * hdot_scale, data
        if theta_ref[0] != theta_star[0]:
            assert np.corrcoef(z, expected)[0, 1] > 0.999
    assert res.n_points > 10


def test_measured_targets_average_out_sensor_noise():
    cfg, recs = rollout(noise=0.02)
    cfgm = build_config({"plant": "point_mass", "gp": {"fit_amplitude": False},
                         "filter": {"barrier": "measured"}})
    bar = ContactForceBarrier(-8.0, 1.0, "measured")
    res = GPResidual(cfgm.gp, cfgm.learning, bar)
    theta_star = np.array([1000.0, 10.0])
    res.learn(recs, cfgm.sim.dt, theta_star, np.random.default_rng(1))
    # with the true parameters the residual is pure noise: 0.02 N * sqrt(2) / (20 ms) ~ 1.4 N/s
    z = res.gp.Z
    assert abs(np.mean(z)) < 1.0 and np.std(z) < 3.0
