import dataclasses
import math

import numpy as np
import pytest

from robot_safety.solvers import ScalarSafetyProblem, fallback_input, make_solver, solve_exact
from robot_safety.solvers.qp_proxsuite import ProxsuiteQP
from robot_safety.solvers.socp_clarabel import ClarabelSOCP
from robot_safety.solvers.socp_cvxpy import CvxpyParametric, solve_cvxpy_rebuilt


def random_socp(rng):
    R = np.triu(rng.normal(size=(2, 2)))
    return ScalarSafetyProblem(u_nom=rng.normal() * 8, a=rng.normal() * 4, b=rng.normal() * 2,
                               u_min=-10.0, u_max=10.0, beta=abs(rng.normal()) * 2, R=R)


def test_exact_matches_clarabel_and_cvxpy_on_random_socps(rng):
    cl, cv = ClarabelSOCP(), CvxpyParametric()
    n_feasible = n_active = 0
    for _ in range(300):
        p = random_socp(rng)
        ex, c, v = solve_exact(p), cl.solve(p), cv.solve(p)
        assert ex.feasible == c.feasible
        if ex.feasible:
            n_feasible += 1
            n_active += abs(ex.u - p.u_nom) > 1e-6
            assert ex.u == pytest.approx(c.u, abs=1e-5)
            assert ex.u == pytest.approx(v.u, abs=1e-4)
            assert ex.constraint >= -1e-7 * p.scale()
    assert n_feasible > 100 and n_active > 50  # the test exercised the cone


def test_exact_matches_rebuilt_cvxpy(rng):
    for _ in range(20):
        p = random_socp(rng)
        ex, rb = solve_exact(p), solve_cvxpy_rebuilt(p)
        if ex.feasible:
            assert ex.u == pytest.approx(rb.u, abs=1e-4)


def test_exact_matches_proxsuite_on_random_qps(rng):
    qp = ProxsuiteQP()
    for _ in range(300):
        p = ScalarSafetyProblem(u_nom=rng.normal() * 8, a=rng.normal() * 4, b=rng.normal() * 2,
                                u_min=-10.0, u_max=10.0)
        ex, px = solve_exact(p), qp.solve(p)
        assert ex.feasible == px.feasible
        assert ex.u == pytest.approx(px.u, abs=1e-6)


def test_exact_is_kkt_optimal(rng):
    """Stationarity: at an active cone the objective gradient is a non-negative multiple of the
    constraint gradient; no feasible point nearer u_nom exists on a fine grid."""
    for _ in range(100):
        p = random_socp(rng)
        sol = solve_exact(p)
        if not sol.feasible:
            continue
        grid = np.linspace(p.u_min, p.u_max, 20001)
        g = np.array([p.constraint(u) for u in grid])
        feas = grid[g >= 0]
        if len(feas):
            best = feas[np.argmin(np.abs(feas - p.u_nom))]
            assert abs(sol.u - p.u_nom) <= abs(best - p.u_nom) + 1e-3


def test_infeasible_uses_fallback_and_never_nan():
    R = np.array([[1.0, 0.0], [0.0, 3.0]])
    p = ScalarSafetyProblem(u_nom=5.0, a=-50.0, b=1.0, u_min=-10, u_max=10, beta=2.0, R=R)
    for solve in (solve_exact, ClarabelSOCP().solve, CvxpyParametric().solve):
        sol = solve(p)
        assert not sol.feasible
        assert math.isfinite(sol.u) and p.u_min <= sol.u <= p.u_max
        u_star = fallback_input(p)
        assert sol.u == pytest.approx(u_star, abs=1e-6)
        grid = np.linspace(-10, 10, 2001)
        assert p.constraint(u_star) >= max(p.constraint(u) for u in grid) - 1e-6


def test_make_solver_rejects_proxsuite_for_socp():
    with pytest.raises(ValueError, match="proxsuite"):
        make_solver("proxsuite", is_socp=True)


def test_missing_backend_names_the_install_command():
    from robot_safety.errors import SolverUnavailableError, require_backend

    with pytest.raises(SolverUnavailableError, match="pip install clarabel"):
        require_backend(None, "clarabel")
    require_backend(object(), "clarabel")  # present: no error


def test_closed_form_fallback_maximises_the_constraint(rng):
    """The most-safe input (closed form) against a dense grid, full-rank and rank-one cones."""
    for i in range(400):
        R = rng.normal(size=(2, 2)) * rng.uniform(0.0, 3.0)
        if i % 4 == 0:
            R[1] = 0.0  # rank one: sigma(u) has a kink, the maximiser may sit on it
        p = ScalarSafetyProblem(u_nom=rng.normal() * 8, a=rng.normal() * 20, b=rng.normal() * 3,
                                u_min=-10.0, u_max=10.0, beta=rng.uniform(0.1, 3.0), R=R)
        u = fallback_input(p)
        assert p.u_min <= u <= p.u_max
        grid = np.linspace(p.u_min, p.u_max, 4001)
        best = max(p.constraint(float(x)) for x in grid)
        assert p.constraint(u) >= best - 1e-7 * p.scale()


def test_the_hot_path_constructor_builds_the_same_problem(rng):
    """``ScalarSafetyProblem.cone`` (the filters' per-step constructor) builds the problem the
    dataclass's constructor builds: every field, the derived forms and the exact solution."""
    for _ in range(200):
        r00, r01, r11 = rng.normal(size=3) * (rng.random() < 0.8)
        r10 = float(rng.normal()) * (rng.random() < 0.3)  # upper triangular (a GP's) or not
        beta = float(abs(rng.normal())) * (rng.random() < 0.9)
        args = dict(u_nom=rng.normal() * 8, a=rng.normal() * 4, b=rng.normal() * 2,
                    u_min=-10.0, u_max=10.0, beta=beta)
        fast = ScalarSafetyProblem.cone(*args.values(), r00, r01, r10, r11)
        ref = ScalarSafetyProblem(**args, R=np.array([[r00, r01], [r10, r11]]))
        for f in dataclasses.fields(ScalarSafetyProblem):
            np.testing.assert_array_equal(getattr(fast, f.name), getattr(ref, f.name))
        assert fast.is_qp == ref.is_qp and fast.cone_form() == ref.cone_form()
        assert fast.scale() == ref.scale() and fast.constraint(1.3) == ref.constraint(1.3)
        assert fast.sigma(1.3) == pytest.approx(float(np.linalg.norm(ref.R @ [1.0, 1.3])))
        got = solve_exact(fast)
        assert got == dataclasses.replace(solve_exact(ref), solve_time_s=got.solve_time_s)
