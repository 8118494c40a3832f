"""The wrench's bound on a ball's summed normal force: against an SOCP, and by brute force."""

from __future__ import annotations

import numpy as np
import pytest

from robot_safety.wrench_bound import _tangent_basis, summed_normal_bound

R = 0.01  # the ball's radius [m]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _two_normals(rng: np.random.Generator) -> list[np.ndarray]:
    """Two outward normals 0.2-2.0 rad apart (a ball between a table and a plate's edge)."""
    n1 = _unit(rng.normal(size=3))
    angle = rng.uniform(0.2, 2.0)
    side = _unit(np.cross(n1, rng.normal(size=3)))
    return [n1, np.cos(angle) * n1 + np.sin(angle) * side]


def _wrench(rng: np.random.Generator, normals: list[np.ndarray], forces: np.ndarray,
            mu: float) -> tuple[np.ndarray, np.ndarray]:
    """The contact force and the torque about the centre of contacts with friction in the cone."""
    F, tau = np.zeros(3), np.zeros(3)
    for f, n in zip(forces, normals, strict=True):
        e1, e2 = _tangent_basis(n)
        angle = rng.uniform(0.0, 2.0 * np.pi)
        t = mu * f * rng.uniform(0.0, 1.0) * (np.cos(angle) * e1 + np.sin(angle) * e2)
        F += f * n + t
        tau -= R * np.cross(n, t)
    return F, tau


def _socp(F: np.ndarray, tau: np.ndarray, normals: list[np.ndarray], mu: float,
          slack: float = 0.0) -> float | None:
    """max sum f_i over every split of the wrench within the cones, by Clarabel."""
    cp = pytest.importorskip("cvxpy")
    f = cp.Variable(2)
    t = cp.Variable((2, 2))
    force, torque = 0, 0
    cons = []
    for i, n in enumerate(normals):
        e1, e2 = _tangent_basis(n)
        force = force + f[i] * n + t[i, 0] * e1 + t[i, 1] * e2
        torque = torque - R * (t[i, 0] * np.cross(n, e1) + t[i, 1] * np.cross(n, e2))
        cons.append(cp.norm(t[i]) <= mu * f[i] + slack)
    cons += [force == F, torque == tau]
    problem = cp.Problem(cp.Maximize(cp.sum(f)), cons)
    problem.solve(solver=cp.CLARABEL)
    if problem.status == "unbounded":
        return np.inf
    return float(problem.value) if problem.status in ("optimal", "optimal_inaccurate") else None


def _consistent(F: np.ndarray, tau: np.ndarray, normals: list[np.ndarray],
                ) -> tuple[np.ndarray, np.ndarray]:
    """The wrench's projection on what splits into the parts' forces and friction."""
    cols = []
    for n in normals:
        cols.append(np.concatenate([n, np.zeros(3)]))
        for e in _tangent_basis(n):
            cols.append(np.concatenate([e, -R * np.cross(n, e)]))
    M = np.column_stack(cols)
    M[3:] /= R  # a newton of friction is r N m: the rows weigh alike (as the closed form's)
    b = np.concatenate([F, tau / R])
    x = np.linalg.lstsq(M, b, rcond=1e-9)[0]
    w = M @ x
    return w[:3], R * w[3:]


def test_the_closed_form_is_the_socps_maximum_and_never_below_the_sum() -> None:
    """Random corners, forces and friction within the cones (a third with the second part
    unloaded): where the closed form gives a bound, Clarabel's SOCP over every split of the
    wrench finds the same maximum (within its 1e-8 tolerances), and it is never below the
    TRUE sum; where it gives none, the SOCP is unbounded (a squeeze the cones do not limit)."""
    rng = np.random.default_rng(11)
    bounded = 0
    for k in range(120):
        normals = _two_normals(rng)
        mu = rng.uniform(0.0, 1.2)
        forces = rng.uniform(0.0, 10.0, 2)
        if k % 3 == 0:
            forces[1] = 0.0
        F, tau = _wrench(rng, normals, forces, mu)
        ours = summed_normal_bound(F, tau, normals, R, mu)
        ref = _socp(F, tau, normals, mu)
        if ours is None:
            assert ref == np.inf
            continue
        bounded += 1
        assert ours >= forces.sum() - 1e-9 * (1.0 + forces.sum())
        assert ours == pytest.approx(ref, rel=1e-6, abs=1e-6)
    assert bounded > 90


def test_with_one_of_two_parts_unloaded_the_bound_is_its_force() -> None:
    """A ball on a table beside a plate's edge (the second part within reach, unloaded): the
    torque tells friction from a second contact, and the bound is the table's force exactly,
    where the force alone bounds it only by the projection's 1 / gamma (2.4 times here)."""
    rng = np.random.default_rng(5)
    table = np.array([0.0, 0.0, 1.0])
    edge = np.array([0.0, -0.79, 0.61]) / np.linalg.norm([0.0, -0.79, 0.61])
    for _ in range(50):
        f = rng.uniform(1.0, 10.0)
        t = 0.5 * f * _unit(np.array([rng.normal(), rng.normal(), 0.0]))
        F, tau = f * table + t, -R * np.cross(table, t)
        bound = summed_normal_bound(F, tau, [table, edge], R, 1.0)
        assert bound == pytest.approx(f, rel=1e-7)  # the apex within 1e-9 of the wrench


def test_the_slack_widens_the_cones_so_a_noisy_wrench_keeps_its_bound() -> None:
    """A wrench 0.02 N off (the compensation's noise): without slack no split within the cones
    explains it about half the time; with 0.1 N the bound exists, is the SOCP's with the
    widened cones, and lies within a fraction of a newton above the TRUE force."""
    rng = np.random.default_rng(8)
    table = np.array([0.0, 0.0, 1.0])
    edge = np.array([0.0, -0.79, 0.61]) / np.linalg.norm([0.0, -0.79, 0.61])
    plain = widened = 0
    for _ in range(60):
        f = rng.uniform(2.0, 8.0)
        t = 0.5 * f * _unit(np.array([rng.normal(), rng.normal(), 0.0]))
        F = f * table + t + 0.02 * rng.standard_normal(3)
        tau = -R * np.cross(table, t)
        plain += summed_normal_bound(F, tau, [table, edge], R, 1.0) is not None
        bound = summed_normal_bound(F, tau, [table, edge], R, 1.0, slacks=(0.1,))
        if bound is None:
            continue
        widened += 1
        # the SOCP of the wrench's part a split can explain (the closed form's least squares
        # drop the rest: six equations of rank five)
        Fp, taup = _consistent(F, tau, [table, edge])
        assert bound == pytest.approx(_socp(Fp, taup, [table, edge], 1.0, 0.1), rel=1e-6,
                                      abs=1e-6)
        assert -0.05 < bound - f < 1.0
    assert plain < 45 and widened >= 58


def test_one_part_is_its_normal_force_and_what_gives_no_bound() -> None:
    F = np.array([0.3, -0.2, 5.0])
    n = np.array([0.0, 0.0, 1.0])
    assert summed_normal_bound(F, np.zeros(3), [n], R, 1.0) == pytest.approx(5.0)
    assert summed_normal_bound(F, np.zeros(3), [n, n, n], R, 1.0) is None  # three parts
    assert summed_normal_bound(F, np.zeros(3), [n, n], R, 1.0) is None  # parallel normals
    assert summed_normal_bound(F, np.zeros(3), [n, -n], R, 1.0) is None  # a pinch
