import math

import numpy as np
import pytest

from robot_safety.config import build_config
from robot_safety.errors import GammaConditionError
from robot_safety.filters import filter_names, make_filter
from robot_safety.plants.base import AxisState
from robot_safety.sim import run_filter


def cfg(**extra):
    data = {"scenario": "t", "plant": "point_mass", "sim": {"duration": 1.5}}
    data.update(extra)
    return build_config(data)


@pytest.mark.parametrize("name", filter_names())
def test_contract_finite_output_and_constraint(name, rng):
    c = cfg()
    f = make_filter(name, c, 1.0)
    for _ in range(50):
        meas = AxisState(rng.uniform(-0.002, 0.012), rng.normal(0, 0.05), rng.uniform(-12, 0))
        f.reference(float(rng.uniform(-12, 0)))  # the loop asks for the reference every step
        out = f.filter(meas, float(rng.normal(8, 5)))
        assert math.isfinite(out.u) and math.isfinite(out.h) and math.isfinite(out.gp_sigma)
        assert c.filter.u_min <= out.u <= c.filter.u_max or name == "none"
        if out.feasible and name != "none":  # pass-through has no constraint
            assert out.constraint >= -1e-6
        f.after_step(c.sim.dt)


def test_built_constraint_coefficients_by_hand():
    c = cfg()
    m = 1.0
    theta0 = np.array([1080.0, 20.0])
    meas = AxisState(0.006, 0.01, -6.0)
    x, xd = meas.x, meas.xdot
    h = -theta0 @ [x, xd] + 8.0
    cbf = make_filter("cbf", c, m)
    p = cbf.build(meas, 10.0)
    assert p.a == pytest.approx(-1080 * xd + (20 / m) * (theta0 @ [x, xd]) + 50.0 * h)
    assert p.b == pytest.approx(-20 / m)
    assert p.is_qp
    rac = make_filter("racbf", c, m)
    p2 = rac.build(meas, 10.0)
    gamma = np.array(c.adaptation.gamma)
    lam = theta0 + gamma * np.array([x, xd])  # theta - Gamma dh/dtheta, dh/dtheta = -phi
    v = np.array(c.adaptation.theta_max) - np.array(c.adaptation.theta_min)
    tight = 0.5 * np.sum(v * v / gamma)
    assert p2.a == pytest.approx(-1080 * xd + (20 / m) * (lam @ [x, xd]) + 50.0 * (h - tight))
    ac = make_filter("acbf", c, m)
    p3 = ac.build(meas, 10.0)
    assert p3.a == pytest.approx(-1080 * xd + (20 / m) * (lam @ [x, xd]))  # Taylor & Ames: no alpha
    gp = make_filter("gpracbf", c, m)
    p4 = gp.build(meas, 10.0)
    assert not p4.is_qp and p4.beta == c.gp.beta
    # prior GP (no data): mean 0, variance diag(s1^2, s2^2); R is the square root of a diagonal,
    # R^T R its square: within 2 u of each entry (rtol 1e-12 is 4500 u)
    np.testing.assert_allclose(p4.R.T @ p4.R, np.diag(np.square(c.gp.amplitude)), rtol=1e-12)


def test_racbf_rejects_small_gamma():
    with pytest.raises(GammaConditionError, match=r"tightening"):
        make_filter("racbf", cfg(adaptation={"gamma": [100.0, 100.0]}), 1.0)
    with pytest.raises(GammaConditionError):
        make_filter("gpracbf", cfg(adaptation={"gamma": [100.0, 100.0]}), 1.0)


def test_cbf_with_exact_model_keeps_barrier_nonnegative():
    """Theory: with the model equal to the plant (KV 1080/20, no noise) the CBF-QP keeps
    h = f_model - f_limit >= 0, i.e. the TRUE force above the limit, along the whole rollout,
    while the nominal controller crosses it."""
    c = cfg(sim={"duration": 4.0}, contact={"true": {"k": 1080.0, "b": 20.0}},
            point_mass={"force_noise_std": 0.0})
    run = run_filter(c, "cbf")
    tr = run.final.trajectory
    assert np.min(tr.h) >= -1e-6
    assert np.min(tr.margin) >= -1e-6
    assert np.max(tr.f_des < c.f_limit)  # the profile does ask for more
    nominal = run_filter(c, "none").final.trajectory
    assert np.min(nominal.margin) < -1.0


def test_backend_exception_falls_back_instead_of_crashing():
    c = cfg()
    f = make_filter("racbf", c, 1.0)

    def broken(problem):
        raise RuntimeError("backend exploded")

    f._solve = broken
    out = f.filter(AxisState(0.012, 0.05, -12.0), 30.0)
    assert math.isfinite(out.u)
    assert "solver error: RuntimeError" in out.status
    prob = f.build(AxisState(0.012, 0.05, -12.0), 30.0)
    assert out.u == pytest.approx(prob.u_min if prob.b < 0 else prob.u_max)  # most-safe input
