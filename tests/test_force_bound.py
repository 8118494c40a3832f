"""The certified force bound: GP posterior and derivatives, the exponential CBF, learning."""

import math

import numpy as np
import pytest
from _numerics import U, form_tolerance, gamma, mean_tolerance, vc_rows

from robot_safety.config import build_config
from robot_safety.filters import make_filter
from robot_safety.filters.base import FilterOutput, StepRecord
from robot_safety.filters.force_bound import JITTER_SIGMAS, JITTER_WINDOW
from robot_safety.filters.safeguard import Safeguard
from robot_safety.force_bound import ForceLowerBound, hocbf_terms
from robot_safety.gp.varying import FitGrid, VaryingCoefficientGP
from robot_safety.plants.base import AxisState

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

    def cov(A, B):  # g_1 on x alone, g_2 on [x, xdot]
        d = (A[:, None, :] - B[None, :, :]) / LS
        rho_x, rho_v = np.exp(-0.5 * d[..., 0] ** 2), np.exp(-0.5 * d[..., 1] ** 2)
        return (a1**2 * np.outer(A[:, 0], B[:, 0])
                + a2**2 * np.outer(A[:, 1], B[:, 1]) * rho_v) * rho_x

    K = cov(S, S) + 0.02**2 * np.eye(len(S))
    Q = np.column_stack([rng.uniform(0, 0.02, 8), rng.normal(0, 0.02, 8)])
    mu, sd = gp.predict_batch(Q)
    Kq = cov(S, Q)
    Y, alpha = np.linalg.solve(K, Kq), np.linalg.solve(K, gp.Z)
    # two backward-stable solves, (K + dK) y = b with |dK| ~ u |K| (LU here, Cholesky in the
    # GP; cond(K) ~ 7e6): k^T y is off by about |K^-1 k|^T |K| |y| + |k|^T |y| times the
    # statistical 4 sqrt(3N) u each (tests/_numerics.py); ~4e-9 of the means
    s3 = 4.0 * math.sqrt(3 * len(S)) * U
    tol = 2.0 * s3 * (np.abs(Y).T @ np.abs(K) @ np.abs(alpha) + np.abs(Kq).T @ np.abs(alpha))
    assert np.all(np.abs(mu - Kq.T @ alpha) <= tol)
    var = np.diag(cov(Q, Q)) - np.einsum("ij,ij->j", Kq, Y)
    # the variance: the same for the form k^T K^-1 k, plus the GP's explicit inverse in its
    # own form (terms up to 1e7 times the variance: up to 8 % of it here)
    tol = 2.0 * s3 * (np.einsum("im,ij,jm->m", np.abs(Y), np.abs(K), np.abs(Y))
                      + np.einsum("im,im->m", np.abs(Kq), np.abs(Y))) + 4.0 * math.sqrt(
        2 * len(S)) * U * np.einsum("im,ij,jm->m", np.abs(Kq), np.abs(gp._Kinv), np.abs(Kq))
    assert np.all(np.abs(sd**2 - var) <= tol)


def test_gram_symmetric_psd_and_zero_at_contact_point(rng):
    gp, S, _ = fitted_gp(rng)
    K = gp.covariance(S, S)
    # entries (i, j) and (j, i) are the same products summed in the same order: equal
    np.testing.assert_array_equal(K, K.T)
    # a PSD matrix's computed eigenvalues are within ~N u |K| of the true ones (>= 0)
    assert np.linalg.eigvalsh(K).min() > -4.0 * len(S) * U * np.abs(K).max()
    mu, sd = gp.predict_batch(np.array([[0.0, 0.0]]))
    assert mu[0] == 0.0 and sd[0] == 0.0  # no force at the contact point, surely


def test_stiffness_slice_matches_predict_and_finite_differences(rng):
    gp, _, _ = fitted_gp(rng)
    h = 1e-6
    for x in (0.001, 0.004, 0.009, 0.02):
        sl = gp.stiffness_slice(x)
        mu, sd = gp.predict_batch(np.array([[x, 0.0]]))
        # r = x g_1 on the slice: the batch's row k is x c_0, its mean and variance are the
        # slice's times x and x^2, up to the rows' round-off and the order of the sums
        # (tests/_numerics.py: rigorous for the mean, statistical for the form in K^-1)
        C, M, E = vc_rows(gp, x, 0.0)
        assert abs(x * sl.mean[0] - mu[0]) <= x * mean_tolerance(gp, M, E)[0] + 2 * U * abs(mu[0])
        a1 = gp.amplitudes[0]
        tol = x * x * form_tolerance(gp._Kinv, C, M, E, 0, 0) + 8 * U * (a1 * x) ** 2
        assert abs(x * x * sl.var[0] - sd[0] ** 2) <= tol
        # central differences: truncation ~h^2 / l_x^2 relative (1e-8 at h = 1e-6), plus the
        # means' round-off at x -+ h (rigorous, tests/_numerics.py) over 2h
        lo, hi = gp.stiffness_slice(x - h), gp.stiffness_slice(x + h)
        m_tol = np.maximum(*(mean_tolerance(gp, *vc_rows(gp, xx, 0.0)[1:])
                             for xx in (x - h, x + h)))
        np.testing.assert_allclose(sl.mean[1], (hi.mean[0] - lo.mean[0]) / (2 * h), rtol=1e-5,
                                   atol=m_tol[0] / h)
        np.testing.assert_allclose(sl.mean[2], (hi.mean[1] - lo.mean[1]) / (2 * h), rtol=1e-5,
                                   atol=m_tol[1] / h)
        # the variance's round-off needs a larger step for its differences: h = 1e-4 m (1 % of
        # the length scale), truncation below 0.3 %; the round-off of v and v' at x -+ h (the
        # statistical bound of their forms, tests/_numerics.py) over 2h
        hv = 1e-4
        lo, hi = gp.stiffness_slice(x - hv), gp.stiffness_slice(x + hv)
        rows = [vc_rows(gp, xx, 0.0) for xx in (x - hv, x + hv)]
        v_tol = max(form_tolerance(gp._Kinv, *r, 0, 0) for r in rows)
        dv_tol = max(2.0 * form_tolerance(gp._Kinv, *r, 1, 0) for r in rows)
        np.testing.assert_allclose(sl.var[1], (hi.var[0] - lo.var[0]) / (2 * hv), rtol=3e-3,
                                   atol=v_tol / hv)
        np.testing.assert_allclose(sl.var[2], (hi.var[1] - lo.var[1]) / (2 * hv), rtol=3e-3,
                                   atol=dv_tol / hv)


def test_step_query_equals_the_separate_queries(rng):
    """The step's fused query, with the full inverse, is the separate exact queries."""
    gp, _, _ = fitted_gp(rng)
    for x, v in ((0.004, 0.01), (0.012, -0.03), (-0.002, 0.02), (0.0, 0.0)):
        sl, mu, sd = gp.query(x, v, exact=True)
        ref = gp.stiffness_slice(max(x, 0.0))
        # the two paths compute the rows differently (tests/_numerics.py: the rows' errors,
        # then two orders of the sums): rigorous for the means ...
        C, M, E = vc_rows(gp, x, v)
        m_tol = mean_tolerance(gp, M, E)
        assert np.all(np.abs(sl.mean - ref.mean) <= m_tol[:3])
        # ... statistical for the variance and its derivatives, forms in K^-1 (cond(K) ~ 7e6:
        # terms up to 1e7 times the result, and up to 16 % of v'' where it is small)
        Kinv = gp._Kinv
        v_tol = [form_tolerance(Kinv, C, M, E, 0, 0), 2.0 * form_tolerance(Kinv, C, M, E, 1, 0),
                 2.0 * (form_tolerance(Kinv, C, M, E, 2, 0) + form_tolerance(Kinv, C, M, E, 1, 1))]
        assert np.all(np.abs(sl.var - ref.var) <= v_tol)
        m2, s2 = gp.predict_batch(np.array([[x, v]]))
        assert abs(mu - m2[0]) <= m_tol[3]
        assert abs(sd**2 - s2[0] ** 2) <= form_tolerance(Kinv, C, M, E, 3, 3)


def bound_round_off(gp, x, beta, floor2):
    """Bounds of the round-off of ``l(x)`` and ``l'(x)`` of :class:`ForceLowerBound`.

    ``l = -x kappa``, ``kappa = k_0 - m + beta sqrt(v + f^2)``, ``l' = -(kappa + x kappa')``,
    ``kappa' = -m' + beta v' / 2 sqrt(v + f^2)``: the slice's errors (tests/_numerics.py;
    rigorous for the means, statistical for the forms in K^-1) through those formulas to first
    order, plus a few roundings of each sum.
    """
    C, M, E = vc_rows(gp, x, 0.0)
    m_tol = mean_tolerance(gp, M, E)
    v_tol = [form_tolerance(gp._Kinv, C, M, E, 0, 0), 2.0 * form_tolerance(gp._Kinv, C, M, E,
                                                                           1, 0)]
    sl = gp.stiffness_slice(x)
    root = math.sqrt(sl.var[0] + floor2)
    kappa_tol = m_tol[0] + beta * v_tol[0] / (2.0 * root)
    dkappa_tol = (m_tol[1] + beta * v_tol[1] / (2.0 * root)
                  + beta * abs(sl.var[1]) * v_tol[0] / (4.0 * root**3))
    kappa = 1080.0 + abs(sl.mean[0]) + beta * root
    dkappa = abs(sl.mean[1]) + beta * abs(sl.var[1]) / (2.0 * root)
    return (abs(x) * kappa_tol + 8 * U * abs(x) * kappa,
            kappa_tol + abs(x) * dkappa_tol + 8 * U * (kappa + abs(x) * dkappa))


def test_static_bound_derivatives_and_c1_at_contact(rng):
    gp, _, _ = fitted_gp(rng)
    bound = ForceLowerBound(np.array([1080.0, 20.0]), gp, beta=2.0, stiffness_floor=5.0)
    # central differences: the truncation, below 1e-5 relative at h = 1e-5 m (1e-3 of the
    # length scale) for l', below 1e-3 at h = 1e-4 m for l'' (whose round-off, l' carrying
    # v', a form in K^-1, needs the larger step), plus the round-off of l and l' at x -+ h
    # over 2h (bound_round_off)
    h, hd = 1e-5, 1e-4
    for x in (0.0005, 0.003, 0.008, 0.018):
        b0 = bound.static(x)
        lo, hi = bound.static(x - h), bound.static(x + h)
        l_tol = max(bound_round_off(gp, xx, 2.0, 25.0)[0] for xx in (x - h, x + h))
        assert b0.dl == pytest.approx((hi.value - lo.value) / (2 * h), rel=1e-4, abs=l_tol / h)
        lo, hi = bound.static(x - hd), bound.static(x + hd)
        dl_tol = max(bound_round_off(gp, xx, 2.0, 25.0)[1] for xx in (x - hd, x + hd))
        assert b0.ddl == pytest.approx((hi.dl - lo.dl) / (2 * hd), rel=3e-3, abs=dl_tol / hd)
        assert b0.value == pytest.approx(-x * b0.kappa)
    # C^1 at the contact point, linear outside: l(-+1e-9) = -+1e-9 kappa(0) + O(1e-18)
    kappa0 = bound.static(0.0).kappa
    assert bound.static(-1e-9).value == pytest.approx(bound.static(1e-9).value,
                                                      abs=2.5e-9 * kappa0)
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


def test_the_damping_error_takes_up_the_rate_effect_of_a_softening_part(rng):
    """On a softening part (HC ``f = -(k + b xdot) x^1.5``) the rate effect at a penetration,
    ``(r(x, xdot) - r(x, 0)) / xdot``, is the damping error ``g_2`` alone: a stiffness error
    that varied over the rate too (with its fifty times larger amplitude) took it up, and
    ``g_2``'s posterior stayed at its prior (std-dev 19.9 of 20 N s/m after 400 samples).
    Here 300 samples at rates of +-40 mm/s learn the damping the part has at 2-8 mm, ``b
    x^1.5`` = 2-14 mN s/m against the trend's 20 N s/m: within two of its std-devs, which fall
    below a quarter of the prior's; and the exact secant of the residual's posterior is it."""
    k, b, n = 1080.0, 20.0, 1.5
    S = np.column_stack([rng.uniform(0.001, 0.01, 300), rng.uniform(-0.04, 0.04, 300)])
    F = hc_force(S, k, b, n) + 0.02 * rng.standard_normal(300)
    theta = np.array([1080.0 * 0.01**0.5, 20.0])  # a KV trend: the law's secant at 10 mm
    gp = VaryingCoefficientGP(LS, (1000.0, 20.0), 0.02)
    gp.set_data(S, F + S @ theta)
    Q = np.column_stack([np.linspace(0.002, 0.008, 7), np.full(7, 0.005)])
    m2, v2 = gp.damping_mean_var(Q)
    truth = theta[1] - b * Q[:, 0] ** n  # the damping error: the trend's minus the part's
    sd = np.sqrt(v2)
    assert np.all(sd < 0.25 * 20.0)
    assert np.all(np.abs(m2 - truth) <= 2.0 * sd)
    # the secant of the residual's posterior mean between xdot and rest, from predict_batch:
    # three sums against the same weights (tests/_numerics.py: within 2 gamma_N of the terms'
    # magnitude each, rigorous), their rows' entries within a few roundings (8 u)
    Q0 = np.column_stack([Q[:, 0], np.zeros(7)])
    mu_v, _ = gp.predict_batch(Q)
    mu_0, _ = gp.predict_batch(Q0)
    rows = np.vstack([gp.covariance(Q, S), gp.covariance(Q0, S),
                      Q[:, 1:2] * 20.0**2 * S[:, 1] * gp.correlation(Q, S)])
    terms = (np.abs(rows) @ np.abs(gp._alpha)).reshape(3, 7)
    tol = (2.0 * gamma(300) + 8.0 * U) * terms.sum(axis=0) / Q[:, 1]
    assert np.all(np.abs((mu_v - mu_0) / Q[:, 1] - m2) <= tol)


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
    # a box that excludes the truth: the trend is the generalised least-squares value within
    # it (no point of a grid over the box fits the whitened residual better). Where it lies in
    # the box is the data's draw: with the stiffness error's prior at 800 N/m the GP takes up
    # a constant stiffness offset cheaply, and the estimate's standard error is ~500 N/m
    lo, hi = np.array([1100.0, 5.0]), np.array([1200.0, 30.0])
    theta = gp.fit(F, (800.0, 15.0), LS, FitGrid((1.0,), (1.0,), (1.0,)),
                   np.array([1080.0, 20.0]), (lo, hi))
    assert np.all(theta >= lo) and np.all(theta <= hi)
    A, b = gp.whiten(S), -gp.whiten(F)
    grid = np.stack(np.meshgrid(np.linspace(lo[0], hi[0], 41), np.linspace(lo[1], hi[1], 41)),
                    -1).reshape(-1, 2)
    best = float(np.sum((A @ theta - b) ** 2))
    costs = np.sum((grid @ A.T - b) ** 2, axis=1)
    assert best <= costs.min() * (1.0 + 1e-9)


def test_the_grid_fit_is_the_same_floats_as_each_settings_own_factor(rng):
    """The fit keeps the data's products and correlations over its grid; each setting's
    likelihood and trend are still those of its own covariance built from scratch, bit for
    bit, so the grid picks the same setting (here a softening law, 150 samples)."""
    from robot_safety.gp.model import robust_cholesky

    S = np.column_stack([rng.uniform(0.0005, 0.01, 150), rng.normal(0, 0.02, 150)])
    F = -1000.0 * S[:, 0] * (1.0 + 30.0 * S[:, 0]) - 10.0 * S[:, 1] \
        + 0.02 * rng.standard_normal(150)
    box = (np.array([900.0, 5.0]), np.array([1200.0, 30.0]))
    grid = FitGrid((0.1, 1.0, 10.0), (0.3, 3.0), (0.3, 1.0))
    gp = VaryingCoefficientGP(LS, (800.0, 15.0), 0.02)
    gp.set_data(S, F)
    theta = gp.fit(F, (800.0, 15.0), LS, grid, np.array([1080.0, 20.0]), box)
    best, best_lml = None, -np.inf
    for fl in grid.length_x:
        for f1 in grid.amplitude_1:
            for f2 in grid.amplitude_2:
                ref = VaryingCoefficientGP(np.array([LS[0] * fl, LS[1]]),
                                           (800.0 * f1, 15.0 * f2), 0.02)
                ref.set_data(S, F)
                L = robust_cholesky(ref.covariance(S, S) + np.diag(ref._noise_var))
                np.testing.assert_array_equal(ref._L, L)
                th = box_least_squares_of(ref, S, F, box)
                ref.set_targets(F + S @ th)
                lml = ref.log_marginal_likelihood()
                if lml > best_lml:
                    best, best_lml = (ref.amplitudes, ref.length_scales.copy(), th), lml
    assert best is not None
    assert gp.amplitudes == best[0]
    np.testing.assert_array_equal(gp.length_scales, best[1])
    np.testing.assert_array_equal(theta, best[2])
    assert gp.log_marginal_likelihood() == best_lml
    assert gp._fit_terms is None  # nothing kept beyond the fit


def box_least_squares_of(gp, S, F, box):
    from robot_safety.gp.varying import box_least_squares

    return box_least_squares(gp.whiten(S), -gp.whiten(F), box[0], box[1])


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
        # the exact box minimum costs at most what lsq_linear's iterate does, up to the
        # round-off of two sums of 30 squares (within gamma_30 ~ 3e-15 of each)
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
    filt.reset_episode()
    a1, a2, shift = filt.alpha1, cfg.force_bound.alpha2, filt.shift
    for x, v, f, u in ((0.004, 0.01, -3.0, 5.0), (0.008, -0.02, -7.0, 2.0), (-0.001, 0.03, 0.0,
                                                                             1.0)):
        prob, t = filt.build(AxisState(x, v, f), u)

        def psi(x_, v_):  # the bound lives on x' = x + shift
            return hocbf_terms(filt.bound.static(x_ + shift), v_, cfg.f_limit, a1).psi

        dt = 1e-5  # see test_static_bound_derivatives_and_c1_at_contact for the step
        acc = (u + f) / 1.0
        psi_dot = (psi(x + v * dt, v + acc * dt) - psi(x - v * dt, v - acc * dt)) / (2 * dt)
        assert prob.a + prob.b * u - a2 * t.psi == pytest.approx(psi_dot, rel=5e-4, abs=1e-6)
        assert prob.b < 0.0  # pressing harder lowers psi: the input has authority
        assert prob.beta > 0.0 and np.any(prob.R)  # one cone: the acceleration residual


def test_safeguard_contradiction_and_noise():
    cfg = fb_cfg()

    def guard(certified=True):
        return Safeguard(cfg.f_limit, 0.02, cfg.fallback, cfg.filter.u_min, 1.0, certified)

    rng = np.random.default_rng(0)
    # the sensor agrees with a bound 0.1 N below the truth: 5000 noisy samples never trigger
    g = guard()
    for _ in range(5000):
        assert g.trigger(-6.0 + 0.02 * rng.standard_normal(), -6.1, None) is None
    # the sensor reads 0.1 N below the claimed bound: triggered within the window
    g = guard()
    hits = [g.trigger(-6.0 + 0.02 * rng.standard_normal(), -5.9, None) for _ in range(12)]
    assert hits[-1] is not None and hits[-1].kind == "contradiction"
    # an uncertified filter's guard acts while the measured margin is still positive
    g = guard(certified=False)
    hits = [g.trigger(cfg.f_limit + 0.01, float("nan"), None) for _ in range(12)]
    assert hits[-1] is not None and hits[-1].kind == "guard"


def test_readings_that_only_bound_several_contacts_are_not_learned():
    """``law_sample`` False (a ball in a corner: the reading bounds the summed force of two
    contacts): neither force nor acceleration samples are taken from those steps; the same
    records as law samples are learned."""
    cfg = fb_cfg(force_bound={"points_per_episode": 20})
    rng = np.random.default_rng(3)
    S, F = samples(rng, 400)
    S[:, 1] = 0.0
    for law, added in [(False, 0), (True, 20)]:
        filt = make_filter("gpcbf", cfg, mass=1.0)
        recs = [StepRecord(S[i], float(F[i]), 5.0, S[i], float(F[i]), law_sample=law)
                for i in range(len(F))]
        out = filt.end_episode(recs, 1e-3, rng)
        assert out["gp_points_added"] == added
        assert (out["accel_points_added"] == 0) == (not law)


def test_steps_off_the_axis_models_are_not_learned_nor_windows_across_them():
    """``off_model`` (on MuJoCo: another part within the guards' reach): the step is no
    sample; one such step in every acceleration window leaves no window to learn, while the
    force samples of the other steps are still taken. The flag passes the tare's correction of
    the reading."""
    cfg = fb_cfg(force_bound={"points_per_episode": 20})
    W = cfg.force_bound.accel_window
    rng = np.random.default_rng(3)
    S, F = samples(rng, 400)
    S[:, 1] = 0.0
    for every, accel in [(None, True), (W, False)]:
        filt = make_filter("gpcbf", cfg, mass=1.0)
        recs = [StepRecord.measured(AxisState(float(S[i, 0]), 0.0, float(F[i]),
                                              off_model=every is not None and i % every == 0),
                                    5.0) for i in range(len(F))]
        assert all(r.law_sample == (every is None or i % every != 0) for i, r in enumerate(recs))
        out = filt.end_episode(recs, 1e-3, rng)
        assert out["gp_points_added"] == 20
        assert (out["accel_points_added"] > 0) == accel
    filt = make_filter("gpcbf", cfg, mass=1.0)
    for _ in range(filt.tare_steps):  # free space: the tare, then a corrected reading
        filt.filter(AxisState(-0.002, 0.0, 0.3), u_nom=0.0)
    assert filt.bias == pytest.approx(0.3)
    filt.filter(AxisState(0.001, 0.0, -3.0, off_model=True), u_nom=2.0)
    filt.filter(AxisState(0.001, 0.0, -3.0), u_nom=2.0)
    near = {a.name: a for a in filt.assumptions()}["the axis's models are the axis's alone"]
    assert near.held is None and near.detail.startswith("1 steps")


def test_readings_of_several_contacts_and_the_rate_cap_are_reported_as_assumptions():
    """The summary's assumptions: the force slope within the rate cap's kappa (not checked,
    with the steps it set the speed) always; one contact on the axis (failed, with the count
    and the smallest projection) once a reading only bounded several contacts."""
    cfg = fb_cfg()
    filt = make_filter("gpcbf", cfg, mass=1.0)
    names = {a.name: a for a in filt.assumptions()}
    slope = names["force slope within the rate cap's kappa"]
    assert slope.held is None and "0 steps" in slope.action
    assert "one contact on the axis" not in names
    for projection in (1.0, 0.6, 0.53):
        filt.filter(AxisState(0.001, 0.0, -3.0, projection), u_nom=2.0)
    corner = {a.name: a for a in filt.assumptions()}["one contact on the axis"]
    assert corner.held is False and "2 readings" in corner.detail and "0.530" in corner.detail


@pytest.mark.parametrize("factor, held", [(1.0, True), (3.0, False)])
def test_the_tare_checks_the_sensors_noise_against_what_was_declared(factor, held):
    """At rest in free space the tare's readings test the declared noise (the median absolute
    deviation of their residuals from a robust line, beyond twice it): a sensor three times
    noisier than declared fails it, and from then on the filter and its safeguard count the
    measured std-dev; one as declared passes and changes nothing, also with a drift and a
    spike."""
    cfg = fb_cfg()
    sigma = 0.02
    filt = make_filter("gpcbf", cfg, mass=1.0, force_noise_std=sigma)
    assert filt.tare_steps == 50
    level = filt.safeguard.guard_level
    rng = np.random.default_rng(11)
    readings = factor * sigma * rng.standard_normal(60) + 0.3  # a 0.3 N offset, tared away
    readings += np.linspace(0.0, 0.1, 60)  # settling: 0.1 N of drift over the tare
    readings[20] += 3.0  # one spike
    for f in readings:
        filt.filter(AxisState(-0.004, 0.0, float(f)), u_nom=0.0)
    entry = {a.name: a for a in filt.assumptions()}["force sensor noise as declared"]
    assert entry.held is held and filt.tared
    # the estimate's relative std-dev from 50 readings is 0.16: within three of them
    assert filt.tare_noise_std == pytest.approx(factor * sigma, rel=0.5)
    if held:
        assert filt.force_noise_std == sigma and filt.safeguard.guard_level == level
    else:
        assert filt.force_noise_std == pytest.approx(filt.tare_noise_std)
        assert filt.safeguard.noise_std == filt.force_noise_std
        assert filt.safeguard.guard_level < level  # a certified filter's guard: further out
    filt.reset_episode()  # kept over the episodes
    assert filt.force_noise_std == (sigma if held else pytest.approx(filt.tare_noise_std))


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


def test_an_episode_that_never_touched_ends_learning_as_no_contact_not_converged():
    """A complete episode without one contact state moves the bound nowhere it was asked:
    learning ends (more of the same adds nothing), and the run says "no contact", not
    "converged"."""
    from robot_safety.metrics import summarize
    from robot_safety.report import safety_status
    from robot_safety.sim import run_filter

    cfg = build_config({"scenario": "t", "plant": "point_mass", "sim": {"duration": 1.0},
                        "filter": {"barrier": "force_bound"}, "point_mass": {"x0": -0.01},
                        "profile": {"forces": [0.0, 0.0, 0.0, 0.0, 0.0], "sine_amplitude": 0.0},
                        "learning": {"min_episodes": 1, "max_episodes": 6}})
    run = run_filter(cfg, "gpcbf")
    assert len(run.episodes) == 2 and all(ep.complete for ep in run.episodes)
    assert run.filter_stats["learning_status"] == "no contact"
    assert safety_status(summarize(run, cfg.f_limit).__dict__) == "no-contact"


def test_alpha1_is_the_damping_condition_where_damping_can_reach_the_limit(rng):
    """alpha_1 = min |h_0'| / b over the penetrations where b v_max(x') > h_0 (capped).

    Recomputed by brute force over a fine grid of the same range: the chosen gain is the
    grid's (41 points) minimum, never above the fine grid's by more than its spacing allows.
    """
    cfg = fb_cfg()
    filt = make_filter("gpracbf", cfg, mass=1.0)
    fb = cfg.force_bound
    filt.reset_episode()
    kappa0 = filt.bound.static(0.0).kappa
    x = np.linspace(0.0, 3.0 * abs(cfg.f_limit) / kappa0, 2001)
    b = filt.damping_upper_at(x)
    ratios = [abs(filt.bound.static(xi).dl) / bi for xi, bi in zip(x, b, strict=True)
              if 0.0 < filt.bound.static(xi).value - cfg.f_limit < bi * filt.speed_envelope(xi)[0]]
    assert ratios  # near the limit the damping at the admitted speed reaches the margin
    assert filt.alpha1 == pytest.approx(min(min(ratios), fb.alpha1_max), rel=0.05)
    assert filt.damping_ok
    # the prior's damping: the trend's plus beta of the damping error's prior std
    assert b[0] == pytest.approx(cfg.contact.model.b + fb.beta * fb.amplitude[1])
    # a surface 20x stiffer than the model, learned: the gain hits its cap
    S = np.column_stack([rng.uniform(1e-5, 4e-4, 200), np.zeros(200)])
    F = -2e4 * S[:, 0] + 0.02 * rng.standard_normal(200)
    filt.load_data(S, F, S, np.zeros(200), np.zeros(200), shift=0.0)
    filt.reset_episode()
    assert filt.alpha1 == fb.alpha1_max
    # a damping beyond what the filter accepts fails the check (the filter holds)
    strict = make_filter("gpracbf", fb_cfg(force_bound={"damping_bound": 10.0}), mass=1.0,
                         force_noise_std=0.02)
    strict.reset_episode()
    assert not strict.damping_ok
    reason = strict.check_assumptions(AxisState(-0.001, 0.0, 0.0), None)
    assert reason is not None and "damping" in reason


def _one_rate_filter(name, rng):
    """A filter that learned a Kelvin-Voigt part (1000 N/m, 10 N s/m) met at one rate.

    The approach at 6 mm/s to 2 mm, then a hold there, with the bound's coordinates 0.2 mm
    early (the onset's uncertainty): at 6 mm/s the force is ``k (x' - 0.2 mm) + b v``, which
    the damping's GP reads as a smaller damping (the shift's ``k 0.2 mm`` over the rate).
    """
    cfg = fb_cfg()
    filt = make_filter(name, cfg, mass=2.0, force_noise_std=0.02)
    k, b, v0 = 1000.0, 10.0, 0.006
    xa = np.linspace(0.0, 2e-3, 30)
    S = np.vstack([np.column_stack([xa, np.full_like(xa, v0)]),
                   np.column_stack([np.full(10, 2e-3), np.zeros(10)])])
    F = -(k * S[:, 0] + b * S[:, 1]) + 0.02 * rng.standard_normal(len(S))
    filt.load_data(S, F, S, np.zeros(len(S)), np.zeros(len(S)), shift=2e-4)
    grid = FitGrid(tuple(np.geomspace(cfg.force_bound.amplitude_floor, 100.0, 13).tolist()))
    filt.bound.theta = filt.force_gp.fit(filt._force_F, filt.force_amplitudes,
                                         filt._base_length_scales(), grid, filt.bound.theta,
                                         filt.theta_box)
    filt.reset_episode()
    return filt, k, b


@pytest.mark.parametrize("name", ["gpcbf", "gpracbf"])
def test_a_damping_read_at_one_rate_is_not_carried_to_faster_rates(name, rng):
    """The certified force ``l(x') - b(x', xdot) xdot`` stays below the TRUE force at rates the
    data never met (2.5 and 5 times theirs), over the approach's depth; the damping read at
    ``explore_speed`` alone and carried to those rates would have certified more than the
    TRUE force (measured: 0.10-0.11 N), so the case is one that can fail."""
    filt, k, b = _one_rate_filter(name, rng)
    beta, sx, sv = filt.cfg.beta, filt.sigma_x, filt.sigma_v
    over_rate, over_one = -math.inf, -math.inf
    for x in np.linspace(0.2e-3, 1.8e-3, 9):
        xp = x + filt.shift
        sb = filt.bound.static(xp)
        for v in (0.006, 0.015, 0.03):
            true = -(k * x + b * v)
            over_rate = max(over_rate, filt.certified_force(xp, v, sb.value, sb.dl) - true)
            one = (sb.value - beta * sx * abs(sb.dl)
                   - float(filt.damping_upper_at(np.array([xp]))[0]) * (v + beta * sv))
            over_one = max(over_one, min(one, 0.0) - true)
    assert over_rate <= 0.0
    assert over_one > 0.05
    # the table rises with the rate, and at the first rate it is the damping's own upper value
    xs, table = filt._damping_profile
    T = np.asarray(table)
    assert np.all(np.diff(T, axis=1) >= 0.0)
    assert np.all(T[:, 0] >= filt.damping_upper_at(np.asarray(xs)) - 1e-9)


@pytest.mark.parametrize("name", ["gpcbf", "gpracbf"])
def test_alpha1_keeps_the_damping_force_within_the_margin_at_the_rates_it_admits(name, rng):
    """Wherever the envelope's rate could carry ``b xdot`` past ``h_0``, the chosen gain keeps
    ``alpha_1 b(x', v_a) <= |h_0'|`` with ``v_a = min(v_max, alpha_1 h_0 / |h_0'|)`` the rate
    ``psi >= 0`` admits; the gain is the largest such (5 % more breaks it somewhere), unless
    it is ``alpha1_max``."""
    filt, _, _ = _one_rate_filter(name, rng)

    def holds(a):
        for xi in filt._damping_profile[0]:
            sb = filt.bound.static(xi)
            h0, dl, v_e = sb.value - filt.f_limit, abs(sb.dl), filt.speed_envelope(xi, felt=0.0)[0]
            if h0 > 0.0 and dl > 0.0 and filt.damping_at(xi, v_e) * v_e > h0:
                if a * filt.damping_at(xi, min(v_e, a * h0 / dl)) > dl * (1.0 + 1e-9):
                    return False
        return True

    assert holds(filt.alpha1)
    if filt.alpha1 < filt.cfg.alpha1_max:
        assert not holds(1.05 * filt.alpha1)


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
    value_tol = []
    for xi, m, v in zip(x, m0, v0, strict=True):
        sl = gp.stiffness_slice(max(float(xi), 0.0))
        # the same rows in two orders (rigorous for the mean, statistical for the variance's
        # form in K^-1: tests/_numerics.py)
        C, M, E = vc_rows(gp, max(float(xi), 0.0), 0.0)
        m_tol, v_tol = mean_tolerance(gp, M, E)[0], form_tolerance(gp._Kinv, C, M, E, 0, 0)
        assert abs(m - sl.mean[0]) <= m_tol
        assert abs(v - sl.var[0]) <= v_tol
        # l = -x (k_0 - m + beta sqrt(v + floor^2)): those errors, sqrt's slope 1 / 2 sqrt(.),
        # and a few roundings of the sum
        kappa = 1080.0 + abs(m) + 2.0 * math.sqrt(v + 25.0)
        value_tol.append(abs(xi) * (m_tol + 2.0 * v_tol / (2.0 * math.sqrt(v + 25.0))
                                    + 8 * U * kappa))
    pointwise = np.array([bound.static(float(xi)).value for xi in x])
    assert np.all(np.abs(bound.static_value_at(x) - pointwise) <= np.array(value_tol))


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
        out = filt.solve(meas, u_nom)  # the filter's own step (the safeguard aside)
        sl, mu, sd = filt.force_gp.query(meas.x + filt.shift, meas.xdot)
        prob, terms = filt.build(meas, u_nom, sl)
        ref = solve_exact(prob)
        # the same floats (query() returns query_values()' floats, kappa_terms() hands them to
        # kappa_values()) through the same operations: equal to the last bit on any machine
        assert out.u == ref.u
        assert out.feasible == ref.feasible
        assert out.h == terms.h0
        assert (out.gp_mu, out.gp_sigma) == (mu, sd)


@pytest.mark.parametrize("name", ["gpcbf", "gpracbf"])
def test_position_noise_lowers_the_barrier_by_beta_sigma_times_its_slope(name):
    """On the 1-D point mass, a penetration noise sigma_x evaluates the barrier beta sigma_x
    |h_0'| below the measurement, in h_0 and in psi; a rate noise sigma_v lowers psi by
    beta sigma_v |h_0'| / alpha_1 more. Nothing else of the terms changes. (Without the
    reading's share, ``force_bound.reading_robust = false``: the next test has it.)"""
    cfg = fb_cfg(force_bound={"reading_robust": False})
    beta = cfg.force_bound.beta
    sx, sv = 1e-4, 1e-2
    clean = make_filter(name, cfg, mass=1.0, axis_noise_std=(0.0, 0.0))
    noisy = make_filter(name, cfg, mass=1.0, axis_noise_std=(sx, 0.0))
    both = make_filter(name, cfg, mass=1.0, axis_noise_std=(sx, sv))
    assert clean.alpha1 == noisy.alpha1 == both.alpha1 and clean.shift == noisy.shift
    for x in (-0.001, 0.0005, 0.004, 0.01):  # free space, the contact onset, a press
        meas = AxisState(x, 0.01, -3.0)
        t0, t1, t2 = clean.terms(meas), noisy.terms(meas), both.terms(meas)
        slope = abs(t0.dh0)
        assert slope > 100.0  # the offset is visible: h_0' is the bound's stiffness [N/m]
        assert (t1.dh0, t1.ddh0) == (t0.dh0, t0.ddh0)
        assert t1.h0 - t0.h0 == pytest.approx(-beta * sx * slope, rel=1e-9)
        assert t1.psi - t0.psi == pytest.approx(-beta * sx * slope, rel=1e-9)
        assert t2.h0 == t1.h0
        assert t2.psi - t1.psi == pytest.approx(-beta * sv * slope / clean.alpha1, rel=1e-9)
        # the step solved uses the same barrier value
        assert noisy.filter(meas, 0.0).h == t1.h0


@pytest.mark.parametrize("name", ["gpcbf", "gpracbf"])
def test_where_the_reading_caps_the_rate_the_barrier_carries_the_readings_noise(name):
    """Where the reading caps the rate (in contact, a reading out of the noise, the penetration's
    noise through ``kappa`` beyond the reading's) the barrier is lowered by ``beta sigma_f``
    instead of ``beta sigma_x |h_0'|`` if that is smaller, in ``h_0`` and ``psi``: the cap holds
    the limit on the reading there, whatever the bound's value. Where it does not act (free
    space, a reading in the noise, ``force_bound.measured_cap = false`` or ``reading_robust =
    false``) the penetration's noise counts as before; the step solved uses the same value."""
    cfg = fb_cfg()
    beta, sx, sigma_f = cfg.force_bound.beta, 1e-4, 0.02
    clean = make_filter(name, cfg, mass=1.0, axis_noise_std=(0.0, 0.0), force_noise_std=sigma_f)
    noisy = make_filter(name, cfg, mass=1.0, axis_noise_std=(sx, 0.0), force_noise_std=sigma_f)
    off = [make_filter(name, fb_cfg(force_bound={key: False}), mass=1.0,
                       axis_noise_std=(sx, 0.0), force_noise_std=sigma_f)
           for key in ("measured_cap", "reading_robust")]
    for x, f, caps in ((0.004, -3.0, True), (0.01, -6.0, True), (0.004, -0.5 * sigma_f, False),
                       (-0.001, -3.0, False)):
        meas = AxisState(x, 0.01, f)
        t0, t1 = clean.terms(meas), noisy.terms(meas)
        slope = abs(t0.dh0)
        assert sx * slope > sigma_f  # the joints' noise is the larger here
        assert (noisy.reading_cap(x + noisy.shift, f, t1.dh0) is not None) is caps
        drop = beta * (sigma_f if caps else sx * slope)
        assert t1.h0 - t0.h0 == pytest.approx(-drop, rel=1e-9)
        assert t1.psi - t0.psi == pytest.approx(-drop, rel=1e-9)
        assert noisy.filter(meas, 0.0).h == t1.h0
        for other in off:
            t2 = other.terms(meas)
            assert t2.h0 - t0.h0 == pytest.approx(-beta * sx * slope, rel=1e-9)


@pytest.mark.parametrize("margin", [0.0, 0.5, 2.0])
def test_the_reading_caps_the_rate_beyond_the_bounds_reach(margin, rng):
    """``reach_depth`` is where the static bound reaches ``extrapolation_margin`` of force past
    the most negative sample (the deepest sample's penetration for a zero margin; 0 without
    samples). Beyond it the reading caps the rate wherever it is in contact, on a plant
    whose penetration has no noise too; within it that plant is left to the bound."""
    cfg = fb_cfg(force_bound={"extrapolation_margin": margin})
    filt = make_filter("gpcbf", cfg, mass=1.0, force_noise_std=0.02)
    filt.reset_episode()
    assert filt.x_reach == 0.0  # no samples: nothing is within reach
    assert filt.reading_cap(0.001, -1.0, -1000.0) is not None
    S = np.column_stack([rng.uniform(0.0, 3e-3, 120), np.zeros(120)])
    F = -1500.0 * S[:, 0] + 0.02 * rng.standard_normal(120)
    filt.load_data(S, F, S, np.zeros(120), np.zeros(120), shift=0.0)
    filt.reset_episode()
    x_deep = float(np.max(filt.force_gp.S[:, 0]))
    reach = filt.x_reach
    if margin == 0.0:
        assert reach == x_deep
    else:
        # the bisection ends within 2^-60 of its bracket (1e-21 m, 1e-18 N at this slope); the
        # bound's round-off, forms in K^-1 with cond(K) = 4e5 here, is at most cond(K) eps |l|,
        # 5e-10 N, at the 5 N the bound reads
        value = float(filt.bound.static_value_at(np.array([reach]))[0])
        assert value == pytest.approx(float(np.min(F)) - margin, abs=1e-9)
        assert reach > x_deep
    for x in (0.5 * reach, reach * (1.0 - 1e-9)):
        assert filt.reading_cap(x, -3.0, filt.bound.static(x).dl) is None
    x = reach * 1.01 + 1e-6
    dh0 = filt.bound.static(x).dl
    assert filt.reading_cap(x, -3.0, dh0) == filt.measured_speed(-3.0, dh0, beyond=True)
    assert filt.reading_cap(x, -3.0, dh0) is not None
    assert filt.reading_cap(x, -0.01, dh0) is None  # a reading in the noise: not in contact


@pytest.mark.parametrize("dh0", [50.0, 0.0, -200.0])
def test_the_damping_force_is_kept_within_the_margin_where_the_bound_is_flat_or_rises(dh0):
    """In contact the TRUE force is at least ``l(x') - b(x') xdot``: safe while ``b xdot <=
    h_0``. ``psi >= 0`` gives that only where the bound falls steeply enough (``alpha_1 <=
    |h_0'| / b``); where a learned bound is flat or rises it limits no speed. The admitted
    speed is capped at ``h_0 / b`` there too: at 3 mm/s against a cap of 1.33 mm/s (h_0 = 0.2
    N, b = 150 N s/m) the most the input may ask decelerates the axis onto the cap, at the
    envelope's gain; without the damping (b = 0) the same input bound accelerates it."""
    cfg = fb_cfg()
    filt = make_filter("gpcbf", cfg, mass=1.0)
    filt.reset_episode()
    x, v, f, h0 = 0.004, 0.003, -7.0, 0.2
    meas = AxisState(x - filt.shift, v, f)
    terms = (h0, dh0, 0.0, h0 + dh0 * v / filt.alpha1)
    gain = cfg.force_bound.speed_gain
    filt._damping_profile = ([0.0, 0.02], [[150.0] * len(filt._rates)] * 2)
    capped = filt._problem(meas, x, 50.0, terms)
    accel = (capped.u_max + f) / 1.0  # the accel GP is empty: its mean is zero
    # the velocity barrier on v_cap = h_0(x') / b: gain (v_cap - v) + v_cap' v, v_cap' = h_0' / b
    assert accel == pytest.approx(gain * (h0 / 150.0 - v) + dh0 / 150.0 * v, rel=1e-9, abs=1e-9)
    assert accel < 0.0
    filt._damping_profile = ([0.0, 0.02], [[0.0] * len(filt._rates)] * 2)
    free = filt._problem(meas, x, 50.0, terms)
    assert (free.u_max + f) / 1.0 > 0.0


def test_the_reading_caps_the_rate_near_the_limit_whatever_the_bound_says():
    """In contact the force reading bounds the rate on its own: ``xdot <= a (f - f_limit -
    beta sigma_f - 4 s) / kappa`` with ``a = alpha_1 / (1 + alpha_1 tau)``, ``s`` the TRUE
    force's jitter (the noise's size before any is measured) and ``kappa`` twice the
    bound's slope, as a velocity barrier (slope ``-a``), where the penetration's noise through
    ``kappa`` exceeds the reading's. A bound that claims 2 N of margin while the sensor reads
    0.1 N from the limit: the most the input may ask decelerates the axis onto that rate (0.1
    N is within the cap's offset: it pulls out, as past the limit); 0.2 N from it the cap
    admits a rate in; out of contact (a reading in the noise), with a penetration whose noise
    through ``kappa`` is within the reading's, and with ``force_bound.measured_cap = false``
    it caps nothing."""
    cfg = fb_cfg()
    filt = make_filter("gpcbf", cfg, mass=1.0)
    filt.reset_episode()
    sigma_f, beta, gain = 0.02, cfg.force_bound.beta, cfg.force_bound.speed_gain
    filt.force_noise_std, filt.sigma_x = sigma_f, 7e-6
    x, v, dh0 = 0.004, 0.002, -2.0e4
    terms = (2.0, dh0, 0.0, 2.0 + dh0 * v / filt.alpha1)  # an optimistic bound: 2 N of margin
    a = filt.alpha1  # no sensor lag
    offset = beta * sigma_f + JITTER_SIGMAS * filt.force_jitter()  # no jitter measured yet
    assert filt.force_jitter() == sigma_f
    for f in (-7.9, -8.1):
        cap = filt._problem(AxisState(x - filt.shift, v, f), x, 50.0, terms)
        v_f = a * (f - filt.f_limit - offset) / (2.0 * abs(dh0))
        assert (cap.u_max + f) / 1.0 == pytest.approx(gain * (v_f - v) - a * v, rel=1e-9)
        assert cap.u_max + f < 0.0  # decelerates (and past the limit the target rate is < 0)
    assert filt.measured_speed(-7.8, dh0)[0] > 0.0 > filt.measured_speed(-7.9, dh0)[0]
    assert filt.measured_speed(-0.5 * sigma_f, dh0) is None  # out of contact
    filt.sigma_x = 0.0  # a penetration without noise: the bound has no errors in its variables
    assert filt.measured_speed(-7.9, dh0) is None
    filt.sigma_x = 0.4 * sigma_f / (2.0 * abs(dh0))  # its noise through kappa within sigma_f
    assert filt.measured_speed(-7.9, dh0) is None
    off = make_filter("gpcbf", fb_cfg(force_bound={"measured_cap": False}), mass=1.0)
    off.reset_episode()
    free = off._problem(AxisState(x - off.shift, v, -7.9), x, 50.0, terms)
    assert free.u_max + -7.9 > 0.0


def test_the_jitter_is_the_readings_spread_beyond_the_noise(rng):
    """``force_jitter`` is ``sqrt(var - sigma_f^2)`` of the last ``JITTER_WINDOW`` readings in
    contact under the filter's own command (the running sums against numpy's variance of the
    window, over a press whose force ramps, then jitters at a known spread); the noise's size
    before the window is full; a reading out of contact or a step of the fallback starts it
    again. Fed a TRUE force jittering at 0.03 N under 0.02 N of noise, it reads 0.03 N.

    The comparison is on the squared jitter, within the running sums' rounding: each reading
    fed adds and removes one term of sums at most ``W f_max^2`` in size, so after ``K``
    readings the variance is off by at most about ``3 K eps f_max^2`` (the mean's square
    included), far above numpy's own pairwise error and far below the 1e-4 N^2 compared."""
    filt = make_filter("gpcbf", fb_cfg(), mass=1.0)
    filt.reset_episode()
    sigma_f = 0.02
    filt.force_noise_std = sigma_f
    own, fallback = FilterOutput(0.0, True, 0.0, 0.0), FilterOutput(0.0, True, 0.0, 0.0, mode=1)
    fed = 0

    def feed(forces, out=own):
        nonlocal fed
        for f in forces:
            filt.observe(AxisState(0.001, 0.0, float(f)), out)
        fed += len(forces)

    def assert_reads(window):
        f_max = float(np.max(np.abs(window)))
        tol = 4.0 * (fed + JITTER_WINDOW) * np.finfo(float).eps * f_max ** 2
        expected = max(np.var(window, ddof=1) - sigma_f ** 2, 0.0)
        assert abs(filt.force_jitter() ** 2 - expected) <= tol

    ramp = np.linspace(-0.5, -7.9, 300) + sigma_f * rng.standard_normal(300)
    feed(ramp[:JITTER_WINDOW - 1])
    assert filt.force_jitter() == sigma_f  # not measured yet
    feed(ramp[JITTER_WINDOW - 1:])
    assert_reads(ramp[-JITTER_WINDOW:])
    assert filt.force_jitter() > 0.05  # a ramp counts: 0.25 N within the window
    spread = -7.9 + 0.03 * rng.standard_normal(20000) + sigma_f * rng.standard_normal(20000)
    estimates = []
    for i in range(0, len(spread), JITTER_WINDOW):
        feed(spread[i:i + JITTER_WINDOW])
        assert_reads(spread[i:i + JITTER_WINDOW])
        estimates.append(filt.force_jitter() ** 2)
    # 400 windows: the mean squared estimate's relative std-dev is about 1.4 %, 0.7 % on its
    # root, so 5 % is seven std-devs
    assert math.sqrt(np.mean(estimates)) == pytest.approx(0.03, rel=0.05)
    feed([-0.5 * sigma_f])  # out of contact: the window starts again
    assert filt.force_jitter() == sigma_f
    feed(spread[:JITTER_WINDOW])
    assert_reads(spread[:JITTER_WINDOW])
    feed([-7.9], fallback)  # the fallback's step: the same
    assert filt.force_jitter() == sigma_f


def test_the_rate_cap_takes_out_what_pushes_the_axis_beyond_its_model():
    """A velocity barrier under an unmodelled acceleration ``d`` settles ``d / speed_gain`` above
    its rate, which on a stiff part at its limit is force. The measured cap subtracts the last
    ``accel_window`` steps' acceleration beyond the model: rows rising at 0.3 m/s^2 with no
    input and no force lower the input bound by exactly ``m 0.3``; a switch of the fallback in
    the window, or an error pulling out, lowers nothing."""
    cfg = fb_cfg()
    filt = make_filter("gpcbf", cfg, mass=2.0)
    filt.reset_episode()
    filt.force_noise_std, filt.sigma_x = 0.02, 7e-6
    x, v, f, dh0 = 0.004, 0.001, -7.9, -2.0e4
    terms = (2.0, dh0, 0.0, 2.0 + dh0 * v / filt.alpha1)
    meas = AxisState(x - filt.shift, v, f)
    base = filt._problem(meas, x, 50.0, terms).u_max
    W, dt = cfg.force_bound.accel_window, cfg.sim.dt
    rows = [(x, 0.3 * k * dt, 0.0, 0.0, 0) for k in range(W + 1)]
    filt._episode[:] = rows
    assert filt.recent_residual(0.0, 0.0) == pytest.approx(0.3, rel=1e-9)
    assert filt._problem(meas, x, 50.0, terms).u_max == pytest.approx(base - 2.0 * 0.3, rel=1e-9)
    filt._episode[:] = [(x, -0.3 * k * dt, 0.0, 0.0, 0) for k in range(W + 1)]
    assert filt._problem(meas, x, 50.0, terms).u_max == pytest.approx(base, rel=1e-12)
    filt._episode[:] = rows[:-1] + [(x, 0.3 * W * dt, 0.0, 0.0, 1)]
    assert filt.recent_residual(0.0, 0.0) == 0.0


def test_a_wide_onset_estimate_does_not_move_the_surface():
    """The onsets of three approaches: two sharp (0 +- 1 um, 2 +- 1.5 um) and one from an
    approach that decelerated through its onset (-34 +- 19 um). The earliest ``x_0 - 3 sd`` of
    the sharp ones is taken; the wide one, which would put the surface 92 um early, is not.
    Two estimates of the same width: the earlier stands (a surface is never taken later)."""
    from robot_safety.filters.force_bound import earliest_onset

    assert earliest_onset([(0.0, 1e-6), (-34e-6, 19e-6), (2e-6, 1.5e-6)]) == (0.0, 1e-6)
    assert earliest_onset([(0.0, 1e-6), (-5e-6, 1.2e-6)]) == (-5e-6, 1.2e-6)
    assert earliest_onset([(-34e-6, 19e-6)]) == (-34e-6, 19e-6)
