"""Solver backends for the scalar safety problem; one module per backend.

``make_solver(name, is_socp)`` returns a callable ``problem -> Solution``. ``auto`` picks the
exact closed form for every filter: the one-variable QP's minimiser is ``u_nom`` clipped into an
interval, the single-cone SOCP's the same with the interval's ends from a quadratic (cross-checked
against proxsuite, Clarabel and cvxpy in the tests, which stay selectable backends).
"""

from __future__ import annotations

from collections.abc import Callable

from robot_safety.errors import ConfigError
from robot_safety.registry import SOLVERS
from robot_safety.solvers.exact import solve_exact
from robot_safety.solvers.problem import ScalarSafetyProblem, Solution, fallback_input

SolverFn = Callable[[ScalarSafetyProblem], Solution]

#: What a registered backend is: ``make()`` returns a fresh solve function (importing the
#: backend's package on first use).
SolverFactory = Callable[[], SolverFn]


def register_solver(name: str, make: SolverFactory, socp: bool = True, *,
                    description: str = "") -> SolverFactory:
    """Make ``filter.solver = name`` use ``make()``'s solve function.

    ``socp``: it solves the GP filters' SOCP (the ``is_socp`` capability; every backend solves
    the QP).
    """
    return SOLVERS.register(name, make, description=description,
                            capabilities=("is_socp",) if socp else ())


def _proxsuite() -> SolverFn:
    from robot_safety.solvers.qp_proxsuite import ProxsuiteQP

    return ProxsuiteQP().solve


def _clarabel() -> SolverFn:
    from robot_safety.solvers.socp_clarabel import ClarabelSOCP

    return ClarabelSOCP().solve


def _cvxpy() -> SolverFn:
    from robot_safety.solvers.socp_cvxpy import CvxpyParametric

    return CvxpyParametric().solve


register_solver("exact", lambda: solve_exact,
                description="the closed form of the one-variable QP and single-cone SOCP")
register_solver("proxsuite", _proxsuite, socp=False, description="proxsuite's QP solver (QP only)")
register_solver("clarabel", _clarabel, description="Clarabel's interior-point conic solver")
register_solver("cvxpy", _cvxpy, description="a parametrized cvxpy problem (Clarabel under it)")


def solver_names() -> tuple[str, ...]:
    """``auto`` and every registered backend, as registered now."""
    return ("auto", *SOLVERS.names())


def make_solver(name: str, is_socp: bool) -> SolverFn:
    """A solve function for backend ``name`` (``auto``: the exact closed form).

    Raises:
        ConfigError: unknown name, or a QP-only backend asked to solve an SOCP filter (a
            ``ValueError`` naming ``filter.solver``).
    """
    if name == "auto":
        name = "exact"
    if name not in SOLVERS:
        raise ConfigError(f"filter.solver: unknown solver '{name}' (allowed: "
                          f"{', '.join(solver_names())})")
    if is_socp and not SOLVERS.entry(name).has("is_socp"):
        usable = ["auto", *SOLVERS.names("is_socp")]
        raise ConfigError(f"filter.solver = '{name}' cannot solve the SOCP of a GP filter (use "
                          f"{', '.join(repr(n) for n in usable)})")
    return SOLVERS[name]()


__all__ = ["ScalarSafetyProblem", "Solution", "SolverFactory", "SolverFn", "fallback_input",
           "make_solver", "solve_exact", "SOLVERS", "register_solver", "solver_names"]
