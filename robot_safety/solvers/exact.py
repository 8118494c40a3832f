"""Exact closed-form solver of the scalar safety problem (QP or single-cone SOCP).

The constraint ``g(u) = a + b u - beta |R [1, u]|`` is concave, so its feasible set within the
bounds is an interval; the minimiser of ``(u - u_nom)^2`` is ``u_nom`` clipped into it. The
interval's ends are bounds or roots of ``(a + b u)^2 = beta^2 [1, u] R^T R [1, u]^T`` with
``a + b u >= 0`` — a quadratic equation.
"""

from __future__ import annotations

import math
import time

from robot_safety.solvers.problem import FEAS_TOL, ScalarSafetyProblem, Solution, finalize


def _roots(p: ScalarSafetyProblem) -> list[float]:
    if p.is_qp:
        return [-p.a / p.b] if p.b != 0.0 else []
    q00, q01, q11 = p.cone_form()  # beta^2 R^T R in plain floats (hot path)
    A2 = p.b * p.b - q11
    A1 = 2.0 * (p.a * p.b - q01)
    A0 = p.a * p.a - q00
    scale = abs(A2) + abs(A1) + abs(A0)
    if scale == 0.0:
        return []
    if abs(A2) <= 1e-14 * scale:
        return [-A0 / A1] if A1 != 0.0 else []
    disc = A1 * A1 - 4.0 * A2 * A0
    if disc < 0.0:
        return []
    sq = math.sqrt(disc)
    # numerically stable pair
    qq = -0.5 * (A1 + math.copysign(sq, A1))
    out = [qq / A2]
    if qq != 0.0:
        out.append(A0 / qq)
    return out


def solve_exact(p: ScalarSafetyProblem) -> Solution:
    """Solve ``p`` in closed form (feasibility checked; fallback when infeasible)."""
    t0 = time.perf_counter()
    u_clip = min(max(p.u_nom, p.u_min), p.u_max)
    g = p.constraint(u_clip)
    tol = 0.0 if g >= 0.0 else FEAS_TOL * p.scale()  # the tolerance only when it matters
    if g >= -tol:
        return Solution(u_clip, True, g, "optimal", "exact", time.perf_counter() - t0)
    best: float | None = None
    for r in [*_roots(p), p.u_min, p.u_max]:
        if not (p.u_min <= r <= p.u_max) or not math.isfinite(r):
            continue
        if p.constraint(r) < -tol:
            continue
        if best is None or abs(r - p.u_nom) < abs(best - p.u_nom):
            best = r
    return finalize(p, best, "optimal" if best is not None else "infeasible", "exact",
                    time.perf_counter() - t0)
