"""The fast GP queries (projected posterior) against the exact ones, on random instances.

The projected posterior keeps the data's whitened directions with eigenvalue above tau; its
variance is never below the exact one and above it by at most the query's energy outside the
kept directions. The means stay exact. Checked for the acceleration GP (ADP kernel) and the
force GP (varying-coefficient kernel, with the variance's x-derivatives), at 300 points.
"""

from __future__ import annotations

import numpy as np
import pytest

from robot_safety.gp import ADPGaussianProcess
from robot_safety.gp.lowrank import LOWRANK_TAU, ProjectedPosterior
from robot_safety.gp.varying import VaryingCoefficientGP


def se_gram(A, B, ls):
    d = (A[:, None, :] - B[None, :, :]) / ls
    return np.exp(-0.5 * np.sum(d * d, axis=2))


@pytest.mark.parametrize("n, noise", [(40, 0.05), (300, 0.02), (300, 0.3)])
def test_projected_forms_are_below_the_exact_ones(rng, n, noise):
    X = rng.uniform(0.0, 1.0, (n, 2))
    K_c = 2.0 * se_gram(X, X, np.array([0.4, 0.6]))
    noise_var = noise**2 * rng.uniform(0.5, 2.0, n)  # heteroscedastic too
    pp = ProjectedPosterior(K_c, noise_var)
    assert 0 < pp.rank < n
    K = K_c + np.diag(noise_var)
    Kinv = np.linalg.inv(K)
    Q = rng.uniform(-0.2, 1.2, (200, 2))
    C = 2.0 * se_gram(Q, X, np.array([0.4, 0.6]))  # (200, N): the queries' covariances
    exact = np.einsum("mi,ij,mj->m", C, Kinv, C)
    fast = np.diag(pp.gram(C))
    excess = exact - fast
    bound = np.array([pp.excess_bound(c) for c in C])
    tol = 1e-9 * np.maximum(exact, 1.0)
    assert np.all(excess >= -tol)  # the projected variance is never below the exact one
    assert np.all(excess <= bound + tol)
    # and A_r <= K^-1 as matrices: every query's form, and every pair's
    G_exact, G_fast = C[:8] @ Kinv @ C[:8].T, pp.gram(C[:8])
    assert np.linalg.eigvalsh(G_exact - G_fast).min() >= -1e-9 * np.abs(G_exact).max()


def adp_gp(rng, n=300):
    S = np.column_stack([rng.uniform(0.0, 0.014, n), rng.normal(0.0, 0.02, n)])
    U = rng.uniform(0.0, 14.0, n)
    gp = ADPGaussianProcess(np.array([0.004, 0.05]), (0.5, 0.01), 0.05)
    gp.set_data(S, U, rng.normal(0.0, 0.05, n))
    return gp


def test_adp_fast_prediction_against_exact(rng):
    gp = adp_gp(rng)
    lr = gp.lowrank
    worst = 0.0
    for _ in range(200):
        s = np.array([rng.uniform(-0.002, 0.02), rng.normal(0.0, 0.03)])
        fast, ref = gp.predict(s), gp.predict(s, exact=True)
        np.testing.assert_allclose(fast.mean, ref.mean, rtol=1e-9, atol=1e-15)  # summed apart
        S_fast, S_ref = fast.chol.T @ fast.chol, ref.chol.T @ ref.chol
        D = S_fast - S_ref
        # never over-confident: S_fast - S_exact is PSD (up to the round-off of the
        # posterior = prior - data term, relative to the prior a_1^2)
        prior = gp.amplitudes[0] ** 2
        assert np.linalg.eigvalsh(D).min() >= -1e-10 * prior
        # within the bound, for sigma(u) at any u: y^T D y <= excess of the query y^T k_*Y
        r = np.exp(-0.5 * np.sum(((gp.S - s) / gp.length_scales) ** 2, axis=1))
        W = np.vstack([np.full(gp.n_points, gp.amplitudes[0] ** 2), gp.amplitudes[1] ** 2 * gp.U])
        for u in (0.0, 5.0, 14.0):
            y = np.array([1.0, u])
            ky = (W * r).T @ y
            assert y @ D @ y <= lr.excess_bound(ky) + 1e-10 * prior * (1.0 + u * u)
            worst = max(worst, fast.sigma(u) / ref.sigma(u) - 1.0)
    assert worst < 0.01  # and small here: sigma at most 1 % wider


def force_gp(rng, n=300):
    S = np.column_stack([rng.uniform(0.0005, 0.015, n), rng.normal(0.0, 0.02, n)])
    F = -1080.0 * S[:, 0] ** 1.2 - 20.0 * S[:, 1] * S[:, 0] ** 1.2 + 0.02 * rng.standard_normal(n)
    gp = VaryingCoefficientGP(np.array([0.01, 0.05]), (50.0, 5.0), 0.02)
    gp.set_data(S, F + S @ np.array([1080.0, 20.0]))
    return gp


def test_force_fast_query_against_exact(rng):
    gp = force_gp(rng)
    a1 = gp.amplitudes[0]
    for _ in range(200):
        x, v = rng.uniform(-0.002, 0.02), rng.normal(0.0, 0.03)
        (sl, mu, sd), (ref, mu_r, sd_r) = gp.query(x, v), gp.query(x, v, exact=True)
        np.testing.assert_allclose(sl.mean, ref.mean, rtol=1e-12, atol=1e-12)
        assert mu == pytest.approx(mu_r, rel=1e-12, abs=1e-15)
        tol = 1e-9 * a1**2
        assert sl.var[0] >= ref.var[0] - tol  # never narrower
        assert sd >= sd_r - 1e-9 * (a1 * 0.02)
        assert sl.var[0] - ref.var[0] <= 1e-6 * a1**2  # and negligible


def test_force_fast_variance_derivatives_are_its_own(rng):
    """v' and v'' of the fast query are the derivatives of the fast v (central differences),
    so the barrier and its derivatives are one smooth function."""
    gp = force_gp(rng)
    a1 = gp.amplitudes[0]
    h = 1e-5  # 0.1 % of the length scale: truncation ~1e-4 relative
    for x in (0.001, 0.004, 0.009, 0.014, 0.019):
        sl = gp.query(x, 0.0)[0]
        lo, hi = gp.query(x - h, 0.0)[0], gp.query(x + h, 0.0)[0]
        # round-off of v (~1e-10 a_1^2) over 2h
        np.testing.assert_allclose(sl.var[1], (hi.var[0] - lo.var[0]) / (2 * h), rtol=1e-3,
                                   atol=1e-9 * a1**2 / h)
        np.testing.assert_allclose(sl.var[2], (hi.var[1] - lo.var[1]) / (2 * h), rtol=1e-3)


def test_a_larger_threshold_keeps_fewer_directions_and_stays_conservative(rng):
    gp = force_gp(rng)
    K_c = gp.covariance(gp.S, gp.S)
    ranks = [ProjectedPosterior(K_c, gp._noise_var, tau).rank for tau in (1e-8, LOWRANK_TAU, 1.0)]
    assert ranks[0] > ranks[1] > ranks[2] > 0
    coarse = ProjectedPosterior(K_c, gp._noise_var, 1.0)
    C = gp.covariance(np.column_stack([np.linspace(0.0, 0.02, 50), np.zeros(50)]), gp.S)
    exact = np.einsum("mi,mi->m", C, np.linalg.solve(K_c + np.diag(gp._noise_var), C.T).T)
    assert np.all(np.diag(coarse.gram(C)) <= exact + 1e-9 * np.abs(exact).max())
