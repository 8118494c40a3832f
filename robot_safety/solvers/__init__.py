"""Solver backends for the scalar safety problem; one module per backend.

``make_solver(name, is_socp)`` returns a callable ``problem -> Solution``. ``auto`` picks
proxsuite for the QP filters and the exact closed form for the SOCP filters (cross-checked
against Clarabel and cvxpy in the tests).
"""

from __future__ import annotations

from collections.abc import Callable

from robot_safety.solvers.exact import solve_exact
from robot_safety.solvers.problem import ScalarSafetyProblem, Solution, fallback_input

SolverFn = Callable[[ScalarSafetyProblem], Solution]
SOLVER_NAMES = ("auto", "exact", "proxsuite", "clarabel", "cvxpy")


def make_solver(name: str, is_socp: bool) -> SolverFn:
    """A solve function for backend ``name``.

    Raises:
        ValueError: unknown name, or ``proxsuite`` asked to solve an SOCP filter.
    """
    if name == "auto":
        name = "exact" if is_socp else "proxsuite"
    if name == "exact":
        return solve_exact
    if name == "proxsuite":
        if is_socp:
            raise ValueError("filter.solver = 'proxsuite' cannot solve the SOCP of a GP filter "
                             "(use 'auto', 'exact', 'clarabel' or 'cvxpy')")
        from robot_safety.solvers.qp_proxsuite import ProxsuiteQP

        return ProxsuiteQP().solve
    if name == "clarabel":
        from robot_safety.solvers.socp_clarabel import ClarabelSOCP

        return ClarabelSOCP().solve
    if name == "cvxpy":
        from robot_safety.solvers.socp_cvxpy import CvxpyParametric

        return CvxpyParametric().solve
    raise ValueError(f"unknown solver '{name}' (allowed: {', '.join(SOLVER_NAMES)})")


__all__ = ["ScalarSafetyProblem", "Solution", "fallback_input", "make_solver", "solve_exact",
           "SOLVER_NAMES"]
