"""The certified force bound: GP posterior and derivatives, the exponential CBF, learning."""

import numpy as np
import pytest

from robot_safety.config import build_config
from robot_safety.filters import make_filter
from robot_safety.filters.base import StepRecord
from robot_safety.force_bound import ForceLowerBound, hocbf_terms
from robot_safety.gp.varying import FitGrid, VaryingCoefficientGP
from robot_safety.plants.base import AxisState
from robot_safety.sim import StopRule

LS = np.array([0.01, 0.05])


def hc_force(S, k=1080.0, b=20.0, n=1.2):
    x, v = S[:, 0], S[:, 1]
    return -k * x**n - b * v * x**n


def samples(rng, m=60):
    S = np.column_stack([rng.uniform(0.0005, 0.015, m), rng.normal(0.0, 0.02, m)])
    return S, hc_force(S) + 0.02 * rng.standard_normal(m)


def fitted_gp(rng, theta=(1080.0, 20.0)):
    S, F = samples(rng)
    gp = VaryingCoefficientGP(LS, (800.0, 15.0), 0.02)
    gp.set_data(S, F + S @ np.array(theta))
    return gp, S, F


def test_posterior_matches_dense_bruteforce(rng):
    gp, S, _ = fitted_gp(rng)
    a1, a2 = gp.amplitudes

    def cov(A, B):
        d = (A[:, None, :] - B[None, :, :]) / LS
        rho = np.exp(-0.5 * np.sum(d * d, axis=2))
        return (a1**2 * np.outer(A[:, 0], B[:, 0]) + a2**2 * np.outer(A[:, 1], B[:, 1])) * rho

    K = cov(S, S) + 0.02**2 * np.eye(len(S))
    Q = np.column_stack([rng.uniform(0, 0.02, 8), rng.normal(0, 0.02, 8)])
    mu, sd = gp.predict_batch(Q)
    Kq = cov(S, Q)
    np.testing.assert_allclose(mu, Kq.T @ np.linalg.solve(K, gp.Z), rtol=1e-8, atol=1e-10)
    var = np.diag(cov(Q, Q)) - np.einsum("ij,ij->j", Kq, np.linalg.solve(K, Kq))
    # the variance is a difference of O(0.1 N^2) terms: round-off ~1e-8 absolute
    np.testing.assert_allclose(sd**2, var, rtol=1e-6, atol=1e-7)


def test_gram_symmetric_psd_and_zero_at_contact_point(rng):
    gp, S, _ = fitted_gp(rng)
    K = gp.covariance(S, S)
    np.testing.assert_allclose(K, K.T, atol=1e-9)
    assert np.linalg.eigvalsh(K).min() > -1e-9 * np.abs(K).max()
    mu, sd = gp.predict_batch(np.array([[0.0, 0.0]]))
    assert mu[0] == 0.0 and sd[0] == 0.0  # no force at the contact point, surely


def test_stiffness_slice_matches_predict_and_finite_differences(rng):
    gp, _, _ = fitted_gp(rng)
    h = 1e-6
    for x in (0.001, 0.004, 0.009, 0.02):
        sl = gp.stiffness_slice(x)
        mu, sd = gp.predict_batch(np.array([[x, 0.0]]))
        assert x * sl.mean[0] == pytest.approx(mu[0], rel=1e-9, abs=1e-12)  # r = x g_1
        # variances are differences of O(a_1^2) terms: compare them at that round-off
        a1 = gp.amplitudes[0]
        assert x * x * sl.var[0] == pytest.approx(sd[0] ** 2, abs=1e-9 * (a1 * x) ** 2)
        lo, hi = gp.stiffness_slice(x - h), gp.stiffness_slice(x + h)
        np.testing.assert_allclose(sl.mean[1], (hi.mean[0] - lo.mean[0]) / (2 * h), rtol=1e-5)
        np.testing.assert_allclose(sl.mean[2], (hi.mean[1] - lo.mean[1]) / (2 * h), rtol=1e-5)
        # the variance's round-off (~3e-10 a_1^2) needs a larger step for its differences:
        # h = 1e-4 m (1 % of the length scale), truncation below 0.3 %
        hv = 1e-4
        lo, hi = gp.stiffness_slice(x - hv), gp.stiffness_slice(x + hv)
        tol = 1e-9 * a1**2 / hv
        np.testing.assert_allclose(sl.var[1], (hi.var[0] - lo.var[0]) / (2 * hv), rtol=3e-3,
                                   atol=tol)
        np.testing.assert_allclose(sl.var[2], (hi.var[1] - lo.var[1]) / (2 * hv), rtol=3e-3,
                                   atol=tol / hv)


def test_step_query_equals_the_separate_queries(rng):
    """The step's fused query, with the full inverse, is the separate exact queries."""
    gp, _, _ = fitted_gp(rng)
    for x, v in ((0.004, 0.01), (0.012, -0.03), (-0.002, 0.02), (0.0, 0.0)):
        sl, mu, sd = gp.query(x, v, exact=True)
        ref = gp.stiffness_slice(max(x, 0.0))
        np.testing.assert_allclose(sl.mean, ref.mean, rtol=1e-10, atol=1e-9)
        # the variance's derivatives are forms in K^-1 (condition ~1e10 here): two correct
        # evaluations that compute the correlations differently agree to ~1e-6 relative
        np.testing.assert_allclose(sl.var, ref.var, rtol=1e-5, atol=1e-9 * gp.amplitudes[0] ** 2)
        m2, s2 = gp.predict_batch(np.array([[x, v]]))
        assert mu == pytest.approx(m2[0], rel=1e-10, abs=1e-12)
        assert sd**2 == pytest.approx(s2[0] ** 2, abs=1e-9 * (gp.amplitudes[0] * 0.01) ** 2)


def test_static_bound_derivatives_and_c1_at_contact(rng):
    gp, _, _ = fitted_gp(rng)
    bound = ForceLowerBound(np.array([1080.0, 20.0]), gp, beta=2.0, stiffness_floor=5.0)
    # the posterior variance is a difference of O(a_1^2) terms; its round-off (~1e-10 a_1^2)
    # sets the step: h = 1e-5 m (1e-3 of the length scale) keeps both errors below 1e-4
    h = 1e-5
    for x in (0.0005, 0.003, 0.008, 0.018):
        b0 = bound.static(x)
        lo, hi = bound.static(x - h), bound.static(x + h)
        assert b0.dl == pytest.approx((hi.value - lo.value) / (2 * h), rel=1e-4)
        assert b0.ddl == pytest.approx((hi.dl - lo.dl) / (2 * h), rel=1e-3)
        assert b0.value == pytest.approx(-x * b0.kappa)
    # C^1 at the contact point, linear outside
    assert bound.static(-1e-9).value == pytest.approx(bound.static(1e-9).value, abs=1e-6)
    assert bound.static(-1e-9).dl == pytest.approx(bound.static(1e-9).dl, rel=1e-4)
    assert bound.static(-0.002).ddl == 0.0


def test_bound_covers_truth_where_learned(rng):
    """With beta = 3 the lower bound lies below the TRUE static force over the sampled range.

    60 samples with 0.02 N noise and a smooth HC residual: the posterior is well inside its
    3-sigma band (pointwise miss probability 0.13 %), so a failure means a wrong bound.
    """
    gp, _, _ = fitted_gp(rng)
    bound = ForceLowerBound(np.array([1080.0, 20.0]), gp, beta=3.0, stiffness_floor=0.0)
    x = np.linspace(0.001, 0.015, 50)
    true = hc_force(np.column_stack([x, np.zeros_like(x)]))
    lower = np.array([bound.static(xi).value for xi in x])
    assert np.all(lower <= true)
    assert np.max(true - lower) < 0.5  # and it is informative: within 0.5 N of the truth
    S = np.column_stack([x, np.full_like(x, 0.01)])
    assert np.all(bound.at_states(S) <= hc_force(S))


def test_trend_fit_recovers_kelvin_voigt_inside_box(rng):
    """Generalised least squares within Theta on 200 KV samples (0.02 N noise).

    The KV residual under the true trend is zero, so the trend carries everything; the
    estimate's standard error is ~1 N/m on k at these penetrations, hence the 2 % tolerance.
    """
    S = np.column_stack([rng.uniform(0.001, 0.01, 200), rng.normal(0, 0.02, 200)])
    F = -1000.0 * S[:, 0] - 10.0 * S[:, 1] + 0.02 * rng.standard_normal(200)
    gp = VaryingCoefficientGP(LS, (800.0, 15.0), 0.02)
    gp.set_data(S, F)
    box = (np.array([900.0, 5.0]), np.array([1200.0, 30.0]))
    theta = gp.fit(F, (800.0, 15.0), LS, FitGrid(), np.array([1080.0, 20.0]), box)
    assert theta[0] == pytest.approx(1000.0, rel=0.02)
    assert theta[1] == pytest.approx(10.0, abs=2.0)
    # without a box the trend is kept
    kept = gp.fit(F, (800.0, 15.0), LS, FitGrid(), np.array([1080.0, 20.0]))
    np.testing.assert_array_equal(kept, [1080.0, 20.0])
    # a box that excludes the truth: the trend stays inside it, pulled towards the truth (the
    # GP carries the rest)
    theta = gp.fit(F, (800.0, 15.0), LS, FitGrid((1.0,), (1.0,), (1.0,)),
                   np.array([1080.0, 20.0]), (np.array([1100.0, 5.0]), np.array([1200.0, 30.0])))
    assert 1100.0 <= theta[0] < 1150.0


def test_box_least_squares_matches_scipy(rng):
    from scipy.optimize import lsq_linear

    from robot_safety.gp.varying import box_least_squares

    lo, hi = np.array([900.0, 5.0]), np.array([1200.0, 30.0])
    inside = 0
    for _ in range(300):
        A = rng.normal(size=(30, 2)) * [0.01, 0.05]
        theta = rng.uniform([600, -10], [1500, 50])
        b = A @ theta + 0.05 * rng.standard_normal(30)
        ours = box_least_squares(A, b, lo, hi)
        ref = lsq_linear(A, b, bounds=(lo, hi), tol=1e-12).x
        assert np.all(ours >= lo) and np.all(ours <= hi)
        ours_cost, ref_cost = np.sum((A @ ours - b) ** 2), np.sum((A @ ref - b) ** 2)
        assert ours_cost <= ref_cost * (1 + 1e-9) + 1e-15
        inside += bool(np.all(theta > lo) and np.all(theta < hi))
    assert 20 < inside < 280  # both interior and boundary optima were exercised


def test_greedy_selection_is_sequential_max_variance(rng):
    gp, _, _ = fitted_gp(rng)
    C = np.column_stack([np.linspace(0.0005, 0.03, 40), np.zeros(40)])
    chosen = gp.greedy_select(C, 5)
    assert len(set(chosen)) == 5
    # each pick is the largest posterior variance given the data and the earlier picks (the
    # variance does not depend on the targets, so the picks are added with dummy ones)
    ref = VaryingCoefficientGP(LS, gp.amplitudes, gp.noise_std)
    S, Z = gp.S.copy(), gp.Z.copy()
    for j in chosen:
        ref.set_data(S, Z)
        _, sd = ref.predict_batch(C)
        assert sd[j] == pytest.approx(np.max(sd), rel=1e-6)
        S, Z = np.vstack([S, C[j]]), np.append(Z, 0.0)


def fb_cfg(**over):
    data = {"scenario": "t", "plant": "point_mass", "filter": {"barrier": "force_bound"}}
    data.update(over)
    return build_config(data)


@pytest.mark.parametrize("name", ["gpcbf", "gpracbf"])
def test_constraint_is_the_exponential_cbf_along_the_model(name, rng):
    """``a + b u - alpha_2 psi`` equals ``psi_dot`` of the axis model (finite difference).

    The accel GP is empty (prior mean zero), so along ``xddot = (u + f) / m`` the step's
    affine constraint is exactly ``psi_dot + alpha_2 psi``.
    """
    cfg = fb_cfg()
    filt = make_filter(name, cfg, mass=1.0)
    gp, _, _ = fitted_gp(rng)
    filt.bound.gp.set_data(gp.S, gp.Z)
    a1, a2 = cfg.force_bound.alpha1, cfg.force_bound.alpha2
    for x, v, f, u in ((0.004, 0.01, -3.0, 5.0), (0.008, -0.02, -7.0, 2.0), (-0.001, 0.03, 0.0,
                                                                             1.0)):
        prob, t = filt.build(AxisState(x, v, f), u)

        def psi(x_, v_):
            return hocbf_terms(filt.bound.static(x_), v_, cfg.f_limit, a1).psi

        dt = 1e-5  # see test_static_bound_derivatives_and_c1_at_contact for the step
        acc = (u + f) / 1.0
        psi_dot = (psi(x + v * dt, v + acc * dt) - psi(x - v * dt, v - acc * dt)) / (2 * dt)
        assert prob.a + prob.b * u - a2 * t.psi == pytest.approx(psi_dot, rel=5e-4, abs=1e-6)
        assert prob.b < 0.0  # pressing harder lowers psi: the input has authority
        assert prob.beta > 0.0 and np.any(prob.R)  # one cone: the acceleration residual


def test_stop_rule_contradiction_and_noise():
    cfg = fb_cfg()
    rule = StopRule(cfg, force_noise_std=0.02)
    rng = np.random.default_rng(0)
    # the sensor agrees with a bound 0.1 N below the truth: 5000 noisy samples never stop
    for k in range(5000):
        f = -6.0 + 0.02 * rng.standard_normal()
        assert rule.check(f, -6.1, k * 1e-3) == "horizon"
    # the sensor reads 0.1 N below the claimed bound: stopped within the window
    rule = StopRule(cfg, force_noise_std=0.02)
    reasons = [rule.check(-6.0 + 0.02 * rng.standard_normal(), -5.9, k * 1e-3)
               for k in range(12)]
    assert "below the certified bound" in reasons[-1]
    # an uncertified filter stops while the measured margin is still positive
    rule = StopRule(cfg, force_noise_std=0.02)
    reasons = [rule.check(cfg.f_limit + 0.01, float("nan"), k * 1e-3) for k in range(12)]
    assert "measured margin" in reasons[-1]


def test_learning_adds_data_and_reports_the_cap():
    cfg = fb_cfg(force_bound={"max_points": 30, "points_per_episode": 20})
    filt = make_filter("gpracbf", cfg, mass=1.0)
    rng = np.random.default_rng(3)
    S, F = samples(rng, 400)
    S[:, 1] = 0.0
    recs = [StepRecord(S[i], float(F[i]), 5.0, S[i], float(F[i])) for i in range(len(F))]
    first = filt.end_episode(recs, 1e-3, rng)
    assert first["gp_points_added"] == 20 and filt.learning_status == "learning"
    assert not filt.learning_exhausted()
    second = filt.end_episode(recs, 1e-3, rng)
    assert second["gp_points_added"] == 10  # the remaining room
    assert "cap" in str(second["learning_status"]) and filt.learning_exhausted()
    third = filt.end_episode(recs, 1e-3, rng)
    assert third["gp_points_added"] == 0
    assert filt.learning_converged(recs)


@pytest.mark.parametrize("barrier, key", [("model", "gp"), ("force_bound", "force_bound")])
def test_full_gp_ends_learning_after_one_more_episode(barrier, key):
    """A GP that cannot take more data ends learning visibly: the episode after the one that
    filled it is the last, and the episode log says why (no silent replays without data)."""
    from robot_safety.sim import run_filter

    cfg = build_config({"scenario": "t", "plant": "point_mass", "sim": {"duration": 1.5},
                        "filter": {"barrier": barrier},
                        key: {"max_points": 40, "points_per_episode": 40} if key == "force_bound"
                        else {"max_points": 40},
                        "learning": {"min_episodes": 5, "max_episodes": 8,
                                     **({"points_per_episode": 40} if key == "gp" else {})}})
    run = run_filter(cfg, "gpcbf")
    assert len(run.episodes) == 2
    assert "cap" in str(run.episodes[0].learning["learning_status"])
    assert "cap" in str(run.filter_stats["learning_status"])


def test_alpha1_follows_the_stiffness_the_damping_bound_allows(rng):
    """alpha_1 = min |h_0'| / damping_bound, clipped: 20 on a soft prior, up to 200 when stiff."""
    cfg = fb_cfg()
    filt = make_filter("gpracbf", cfg, mass=1.0)
    fb = cfg.force_bound
    kappa0 = filt.bound.static(0.0).kappa  # prior: k_0 + beta a_1 = 3080 N/m
    assert kappa0 == pytest.approx(1080.0 + 2.0 * np.hypot(1000.0, 5.0))
    assert filt.choose_alpha1() == pytest.approx(min(kappa0 / fb.damping_bound, fb.alpha1_max),
                                                 rel=1e-6)
    # a surface 20x stiffer than the model, learned: the gain hits its cap
    S = np.column_stack([rng.uniform(1e-5, 4e-4, 200), np.zeros(200)])
    F = -2e4 * S[:, 0] + 0.02 * rng.standard_normal(200)
    filt.load_data(S, F, S, np.zeros(200), np.zeros(200))
    assert filt.choose_alpha1() == fb.alpha1_max
    # a soft one: the floor
    soft = make_filter("gpcbf", fb_cfg(force_bound={"amplitude": [10.0, 20.0]},
                                      contact={"model": {"k": 300.0, "b": 20.0}},
                                      adaptation={"theta_min": [100.0, 5.0]}), mass=1.0)
    assert soft.choose_alpha1() == fb.alpha1


def _greedy_by_full_downdates(gp, S, budget):
    """The selection with the candidates' whole posterior covariance downdated per pick."""
    P = gp.covariance(S, S)
    if gp.n_points:
        Kq = gp.covariance(gp.S, S)
        P -= Kq.T @ np.linalg.solve(gp.covariance(gp.S, gp.S) + np.diag(gp._noise_var), Kq)
    chosen, noise2 = [], gp.noise_std**2
    for _ in range(min(budget, len(S))):
        var = np.diag(P).copy()
        var[chosen] = -1.0
        j = int(np.argmax(var))
        if var[j] <= 1e-6 * noise2:
            break
        chosen.append(j)
        col = P[:, j].copy()
        P -= np.outer(col, col) / (col[j] + noise2)
    return chosen


def test_greedy_selection_equals_the_full_covariance_downdates(rng):
    """The pivoted-Cholesky selection (one covariance column per pick) picks what downdating
    the candidates' whole posterior covariance picks, with data and without."""
    gp, _, _ = fitted_gp(rng)
    empty = VaryingCoefficientGP(LS, gp.amplitudes, gp.noise_std)
    for model in (gp, empty):
        for _ in range(5):
            C = np.column_stack([rng.uniform(0.0, 0.03, 300), rng.normal(0.0, 0.03, 300)])
            assert model.greedy_select(C, 40) == _greedy_by_full_downdates(model, C, 40)


def test_the_batch_static_bound_is_the_pointwise_one(rng):
    gp, _, _ = fitted_gp(rng)
    bound = ForceLowerBound(np.array([1080.0, 20.0]), gp, beta=2.0, stiffness_floor=5.0)
    x = np.concatenate([rng.uniform(-0.003, 0.03, 200), [0.0]])
    m0, v0 = gp.slice_mean_var(np.maximum(x, 0.0))
    for xi, m, v in zip(x, m0, v0, strict=True):
        sl = gp.stiffness_slice(max(float(xi), 0.0))
        assert m == pytest.approx(sl.mean[0], rel=1e-10, abs=1e-9)
        assert v == pytest.approx(sl.var[0], rel=1e-6, abs=1e-9 * gp.amplitudes[0] ** 2)
    # the variance is a difference of O(a_1^2) terms in K^-1 (condition ~1e10 here): two
    # summation orders of the same forms agree to ~1e-7 relative in the bound
    pointwise = np.array([bound.static(float(xi)).value for xi in x])
    np.testing.assert_allclose(bound.static_value_at(x), pointwise, rtol=1e-6, atol=1e-9)


def test_the_step_is_the_inspectable_problem_solved(rng):
    """``filter()`` (plain floats, the projected queries) applies what solving ``build()``'s
    problem at the same stiffness slice gives, with learned data in both GPs and sensor noise
    in the barrier."""
    from robot_safety.bench import _force_bound_data
    from robot_safety.solvers import solve_exact

    filt = make_filter("gpracbf", fb_cfg(), mass=1.0, axis_noise_std=(1e-5, 1e-3))
    filt.load_data(*_force_bound_data(120, rng))
    for _ in range(200):
        meas = AxisState(float(rng.uniform(-0.002, 0.014)), float(rng.normal(0.0, 0.03)),
                         float(-rng.uniform(0.0, 15.0)))
        u_nom = float(rng.uniform(0.0, 15.0))
        out = filt.filter(meas, u_nom)
        sl, mu, sd = filt.force_gp.query(meas.x, meas.xdot)
        prob, terms = filt.build(meas, u_nom, sl)
        ref = solve_exact(prob)
        assert out.u == pytest.approx(ref.u, rel=1e-12, abs=1e-12)
        assert out.feasible == ref.feasible
        assert out.h == pytest.approx(terms.h0, rel=1e-12, abs=1e-12)
        assert (out.gp_mu, out.gp_sigma) == (mu, sd)
