"""cvxpy backends: a DPP problem built once with Parameters, and a problem rebuilt every step.

The rebuilt one is the naive baseline of the benchmark; both hand the cone to Clarabel.
"""

from __future__ import annotations

import time

import numpy as np

from robot_safety.errors import require_backend
from robot_safety.solvers.problem import ScalarSafetyProblem, Solution, finalize

try:
    import cvxpy as cp
except ImportError:  # pragma: no cover - dependency of the package
    cp = None  # type: ignore[assignment]


class CvxpyParametric:
    """``min 0.5 (u - u_nom)^2 s.t. beta |R0 + R1 u| <= a + b u`` with cp.Parameters (DPP)."""

    name = "cvxpy"

    def __init__(self) -> None:
        require_backend(cp, "cvxpy")
        self._u = cp.Variable()
        self._unom = cp.Parameter()
        self._a = cp.Parameter()
        self._b = cp.Parameter()
        self._r0 = cp.Parameter(2)  # beta R[:, 0]
        self._r1 = cp.Parameter(2)  # beta R[:, 1]
        self._lo = cp.Parameter()
        self._hi = cp.Parameter()
        cons = [cp.norm(self._r0 + self._r1 * self._u, 2) <= self._a + self._b * self._u,
                self._u >= self._lo, self._u <= self._hi]
        self._prob = cp.Problem(cp.Minimize(0.5 * cp.square(self._u - self._unom)), cons)
        if not self._prob.is_dpp():  # pragma: no cover - structural
            raise RuntimeError("cvxpy safety problem is not DPP")

    def solve(self, p: ScalarSafetyProblem) -> Solution:
        """Solve by updating the Parameters."""
        t0 = time.perf_counter()
        br = p.beta * p.R
        self._unom.value, self._a.value, self._b.value = p.u_nom, p.a, p.b
        self._r0.value, self._r1.value = br[:, 0].copy(), br[:, 1].copy()
        self._lo.value, self._hi.value = p.u_min, p.u_max
        try:
            self._prob.solve(solver=cp.CLARABEL)
            status = str(self._prob.status)
            u = float(self._u.value) if self._u.value is not None else None
        except cp.error.SolverError as exc:
            status, u = f"solver error: {exc}", None
        return finalize(p, u, status, self.name, time.perf_counter() - t0)


def solve_cvxpy_rebuilt(p: ScalarSafetyProblem) -> Solution:
    """Build a fresh cvxpy problem and solve it (naive baseline)."""
    require_backend(cp, "cvxpy")
    t0 = time.perf_counter()
    u = cp.Variable()
    br = p.beta * p.R
    cons = [cp.norm(br[:, 0] + br[:, 1] * u, 2) <= p.a + p.b * u, u >= p.u_min, u <= p.u_max]
    prob = cp.Problem(cp.Minimize(0.5 * cp.square(u - p.u_nom)), cons)
    try:
        prob.solve(solver=cp.CLARABEL)
        val = float(u.value) if u.value is not None else None
        status = str(prob.status)
    except cp.error.SolverError as exc:
        val, status = None, f"solver error: {exc}"
    return finalize(p, val, status, "cvxpy_rebuilt", time.perf_counter() - t0)


__all__ = ["CvxpyParametric", "solve_cvxpy_rebuilt", "np"]
