"""The safety filter's optimisation problem (RaCBF-QP, GPCBF-SOCP, GPRaCBF-SOCP) for a scalar input.

Every filter of this package reduces, at one control step, to::

    minimise    0.5 (u - u_nom)^2
    subject to  a + b u - beta |R [1, u]|_2 >= 0    (one second-order cone; a QP if beta R = 0)
                u_min <= u <= u_max

"Build, then solve": :class:`ScalarSafetyProblem` holds the data (testable on its own), the
backends in this package solve it and return a :class:`Solution`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class ScalarSafetyProblem:
    """One step's safety problem.

    Attributes:
        u_nom: nominal input [N].
        a: constant part of the constraint.
        b: input coefficient of the constraint.
        beta: confidence scale of the cone term (0 for a QP).
        R: 2x2 factor with ``sigma(u) = |R [1, u]|`` (zeros for a QP).
        u_min: lower input bound.
        u_max: upper input bound.
    """

    u_nom: float
    a: float
    b: float
    u_min: float
    u_max: float
    beta: float = 0.0
    R: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))

    def __post_init__(self) -> None:
        R = np.asarray(self.R, dtype=float)
        object.__setattr__(self, "R", R)
        r = R.ravel().tolist()
        object.__setattr__(self, "_r", r)
        object.__setattr__(self, "_qp", self.beta == 0.0 or not any(r))

    @classmethod
    def cone(cls, u_nom: float, a: float, b: float, u_min: float, u_max: float, beta: float,
             r00: float, r01: float, r10: float, r11: float) -> ScalarSafetyProblem:
        """The problem with ``R = [[r00, r01], [r10, r11]]`` from plain floats (the hot path).

        A filter's per-step constructor: the same object as the dataclass's constructor builds,
        in a third of the time (the fields are stored at once, not one frozen assignment each).
        """
        p = object.__new__(cls)
        p.__dict__.update(u_nom=u_nom, a=a, b=b, u_min=u_min, u_max=u_max, beta=beta,
                          R=np.array([[r00, r01], [r10, r11]]), _r=[r00, r01, r10, r11],
                          _qp=beta == 0.0 or not (r00 or r01 or r10 or r11))
        return p

    @property
    def is_qp(self) -> bool:
        """True when the cone term vanishes."""
        return self._qp  # type: ignore[attr-defined, no-any-return]

    def sigma(self, u: float) -> float:
        """``|R [1, u]|``: the cone term's standard deviation at ``u`` (0 for a QP's zero ``R``)."""
        r00, r01, r10, r11 = self._r  # type: ignore[attr-defined]
        return math.hypot(r00 + r01 * u, r10 + r11 * u)

    def constraint(self, u: float) -> float:
        """Left side ``a + b u - beta |R [1, u]|`` (>= 0 is feasible)."""
        if self._qp:  # type: ignore[attr-defined]
            return self.a + self.b * u
        r00, r01, r10, r11 = self._r  # type: ignore[attr-defined]  # sigma(u), inline: hot path
        return self.a + self.b * u - self.beta * math.hypot(r00 + r01 * u, r10 + r11 * u)

    def cone_form(self) -> tuple[float, float, float]:
        """``(q00, q01, q11)`` of ``beta^2 R^T R`` in plain floats (the exact solver's hot path).

        ``(beta sigma(u))^2 = q00 + 2 q01 u + q11 u^2``.
        """
        r00, r01, r10, r11 = self._r  # type: ignore[attr-defined]
        b2 = self.beta * self.beta
        return (b2 * (r00 * r00 + r10 * r10), b2 * (r00 * r01 + r10 * r11),
                b2 * (r01 * r01 + r11 * r11))

    def scale(self) -> float:
        """A magnitude for relative feasibility tolerances."""
        umax = max(1.0, abs(self.u_min), abs(self.u_max))
        cone = 0.0 if self._qp else self.beta * sum(map(abs, self._r))  # type: ignore[attr-defined]
        return 1.0 + abs(self.a) + (abs(self.b) + cone) * umax


@dataclass(slots=True)
class Solution:
    """Result of one solve.

    Attributes:
        u: the input to apply (the fallback input when infeasible); always finite.
        feasible: whether the constraint holds at ``u`` (within tolerance).
        constraint: ``a + b u - beta sigma`` at ``u``.
        status: backend status text.
        solver: backend name.
        solve_time_s: wall time of the backend call [s].
    """

    u: float
    feasible: bool
    constraint: float
    status: str
    solver: str
    solve_time_s: float = 0.0


FEAS_TOL = 1e-7


def fallback_input(p: ScalarSafetyProblem) -> float:
    """The documented fallback for an infeasible step: the most-safe input.

    It is the input in ``[u_min, u_max]`` that maximises the constraint's left side
    ``g(u) = a + b u - beta |R [1, u]|`` (concave, so the maximiser is unique), in closed form.
    For a QP it is a bound. For the cone write ``beta^2 R^T R = [[q00, q01], [q01, q11]]``,
    ``w = q11 u + q01`` and ``D = q00 - q01^2 / q11 >= 0``, so ``beta sigma(u) = (D + w^2 /
    q11)^1/2``; ``g'(u) = 0`` at ``w = b (D / (1 - b^2 / q11))^1/2`` when ``b^2 < q11``
    (otherwise ``g`` is monotone and the maximiser is a bound), clipped into the bounds.
    """
    if p.is_qp:
        return p.u_max if p.b > 0.0 else p.u_min
    q00, q01, q11 = p.cone_form()
    b = p.b
    candidates = [p.u_min, p.u_max]
    if q11 > 0.0 and b * b < q11:
        D = max(q00 - q01 * q01 / q11, 0.0)
        w = b * math.sqrt(D / (1.0 - b * b / q11))
        candidates.append(min(max((w - q01) / q11, p.u_min), p.u_max))
    return max(candidates, key=p.constraint)  # the endpoints guard the round-off


def finalize(p: ScalarSafetyProblem, u: float | None, status: str, solver: str,
             solve_time_s: float) -> Solution:
    """Check a backend's answer; replace a missing/non-finite/infeasible one by the fallback."""
    tol = FEAS_TOL * p.scale()
    if u is not None and math.isfinite(u):
        u = min(max(u, p.u_min), p.u_max)
        g = p.constraint(u)
        if g >= -tol:
            return Solution(u, True, g, status, solver, solve_time_s)
    u_fb = fallback_input(p)
    g_fb = p.constraint(u_fb)
    feasible = g_fb >= -tol
    return Solution(u_fb, feasible, g_fb, status if feasible else f"infeasible ({status})",
                    solver, solve_time_s)
