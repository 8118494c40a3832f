"""The largest summed normal force of a ball's contacts that a wrist's wrench admits.

A ball tool of radius ``r`` touching parts ``i`` at ``p_i = c - r n_i`` (``n_i`` the part's
outward normal, ``c`` the ball's centre; ``r - x_i / 2`` from it for a part pressed in by
``x_i``) receives ``F_i = f_i n_i + t_i`` from each, the
friction ``t_i`` normal to ``n_i`` with ``|t_i| <= mu f_i``. A wrist force/torque sensor, its
tool's weight and inertia compensated, gives the contact wrench about the centre::

    F = sum_i f_i n_i + t_i,        tau = sum_i (p_i - c) x F_i = -r sum_i n_i x t_i

(the normal forces pass through the centre). The force alone cannot tell the summed normal
force ``sum_i f_i`` of two parts better than the projection bound of
:func:`~robot_safety.workpiece.contact_axis` (friction can hide up to ``mu`` of each force);
the torque is friction's alone, and with it:

* one part: ``f = n . F`` exactly (as without it);
* two parts: six equations in six unknowns ``(f_1, t_1, f_2, t_2)`` of rank five. Their
  solutions are a line ``x_0 + s v`` (``v`` a squeeze: both normal forces and opposite
  frictions that cancel in ``F`` and ``tau``), and the friction cones cut it to an interval.
  The largest ``f_1 + f_2`` over it is the bound: exact where one of the two parts carries no
  force (a ball on a table beside a plate's edge), and growing continuously as the second
  contact loads, up to at most the projection's bound.

:func:`summed_normal_bound` computes it in closed form (a singular value decomposition of a
6x6 matrix and one quadratic per part); ``tests/test_wrench_bound.py`` checks it against an
SOCP solved by Clarabel and by brute force over random contacts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

#: Singular values below this fraction of the largest span the solutions' null space.
RANK_TOLERANCE: float = 1e-9

#: The round-off, relative to the wrench's size, within which a split lies on a friction cone.
ROUND_OFF: float = 1e-9



def _tangent_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors normal to ``n`` and to each other."""
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(n, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def _cone_interval(a: np.ndarray, b: np.ndarray, c: float, d: float, mu: float,
                   slack: float, size: float) -> tuple[float, float] | None:
    """``{s : |a + s b| <= mu (c + s d) + slack}``: an interval (convex), or None if empty.

    ``a, b`` (2,) the friction's components along a line, ``c + s d`` the normal force;
    ``size`` [N] the wrench's, of which ``ROUND_OFF`` counts as on the cone (an unloaded part
    is its apex, which the least squares' line meets only to round-off).
    """
    c0, d0 = mu * c + slack, mu * d  # the cone's radius along the line: c0 + s d0
    A = float(b @ b) - d0 * d0
    B = float(a @ b) - c0 * d0
    C = float(a @ a) - c0 * c0
    eps = ROUND_OFF * size
    scale = eps * eps

    def inside(s: float) -> bool:
        r0, r1 = a[0] + s * b[0], a[1] + s * b[1]
        radius = c0 + s * d0
        return radius >= -eps and r0 * r0 + r1 * r1 <= max(radius, 0.0) ** 2 + scale

    points: list[float] = []
    if abs(A) > 1e-300:
        disc = B * B - A * C
        if disc >= -scale * abs(A):  # a double root (an apex) within round-off
            root = math.sqrt(max(disc, 0.0))
            points += [(-B - root) / A, (-B + root) / A]
    elif abs(B) > 1e-300:
        points.append(-C / (2.0 * B))
    if d0 != 0.0:
        points.append(-c0 / d0)
    points = sorted(p for p in points if math.isfinite(p))
    # the interval's ends are among the points: test each segment's middle and the points
    ends: list[float] = []
    edges = [-math.inf, *points, math.inf]
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        if math.isinf(lo) and math.isinf(hi):
            mid = 0.0
        elif math.isinf(lo):
            mid = hi - 1.0 - abs(hi)
        elif math.isinf(hi):
            mid = lo + 1.0 + abs(lo)
        else:
            mid = 0.5 * (lo + hi)
        if inside(mid):
            ends += [lo, hi]
    ends += [p for p in points if inside(p)]
    if not ends:
        return None
    return min(ends), max(ends)


def summed_normal_bound(force: np.ndarray, torque: np.ndarray,
                        normals: Sequence[np.ndarray], radius: float, friction: float,
                        slacks: Sequence[float] = (0.0,),
                        depths: Sequence[float] | None = None) -> float | None:
    """The largest ``sum_i f_i`` of a ball's contacts admitted by its contact wrench [N].

    Args:
        force: the contact force ``F`` on the ball (3,) [N] (pressing: along the normals).
        torque: the contacts' torque about the ball's centre ``tau`` (3,) [N m].
        normals: the outward unit normals ``n_i`` of the parts it may touch (one or two).
        radius: the ball's radius ``r`` [m], > 0.
        friction: the friction bound ``mu`` [-], >= 0.
        slacks: what the wrench's error may add to each friction force [N], each >= 0, in
            the order tried: the cones widened by it (``|t_i| <= mu f_i + slack``), so that a
            wrench a little off the model (its noise, the compensation's error) still has
            splits to bound. The bound is the first slack's that gives one (one
            factorization for all of them).
        depths: each part's penetration ``x_i`` [m] (None: zeros). A part pressed in by
            ``x_i`` takes its contact point half that deeper, at ``r - x_i / 2`` from the
            centre (between the ball's surface and the part's; MuJoCo's point): the friction's
            lever (a millimetre is a tenth of a 1 cm ball's, and of its torque).

    Returns:
        The bound [N]; None where it gives none: more than two parts, a pinch (normals
        parallel), a wrench no split within the cones explains, or no upper end (a squeeze
        the cones do not limit).
    """
    F = np.asarray(force, dtype=float)
    if len(normals) == 1:
        return float(np.asarray(normals[0], dtype=float) @ F)
    if len(normals) != 2 or not radius > 0.0:
        return None
    tau = np.asarray(torque, dtype=float)
    levers = [radius - 0.5 * max(float(x), 0.0) for x in (depths or (0.0, 0.0))]
    if not all(lever > 0.0 for lever in levers):
        return None
    cols = []
    for n, lever in zip(normals, levers, strict=True):
        n = np.asarray(n, dtype=float)
        cols.append(np.concatenate([n, np.zeros(3)]))
        for e in _tangent_basis(n):
            cols.append(np.concatenate([e, -lever * np.cross(n, e)]))
    # scaled so that force and torque rows weigh alike (a newton of friction is r N m)
    M = np.column_stack(cols)
    M[3:] /= radius
    rhs = np.concatenate([F, tau / radius])
    U, sv, Vt = np.linalg.svd(M)
    if not sv[0] > 0.0:
        return None
    null = sv < RANK_TOLERANCE * sv[0]
    if int(np.count_nonzero(null)) != 1:
        return None
    keep = ~null
    x0 = Vt[keep].T @ ((U[:, keep].T @ rhs) / sv[keep])
    v = Vt[null][0]
    size = float(np.linalg.norm(rhs))
    for slack in slacks:
        bound = _largest_on_line(x0, v, friction, slack, size)
        if bound is not None:
            return bound
    return None


def _largest_on_line(x0: np.ndarray, v: np.ndarray, friction: float, slack: float,
                     size: float) -> float | None:
    """The largest ``f_1 + f_2`` on the line ``x0 + s v`` of splits within the cones, or None.

    ``x`` = ``(f_1, t_1, f_2, t_2)`` (6,); None where the cones leave no split or no upper end.
    """
    lo, hi = -math.inf, math.inf
    for i in range(2):
        j = 3 * i
        span = _cone_interval(x0[j + 1:j + 3], v[j + 1:j + 3], float(x0[j]), float(v[j]),
                              friction, slack, size)
        if span is None:
            return None
        lo, hi = max(lo, span[0]), min(hi, span[1])
    if lo > hi + ROUND_OFF * (abs(lo) + abs(hi) + 1.0):
        return None
    hi = max(lo, hi)
    slope = float(v[0] + v[3])
    total0 = float(x0[0] + x0[3])
    if abs(slope) <= 1e-12:
        return total0
    end = hi if slope > 0.0 else lo
    if not math.isfinite(end):
        return None
    return total0 + slope * end
