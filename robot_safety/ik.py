"""Inverse kinematics of a start posture: the tool at a point, its axis along a given direction.

A contact scenario starts with the tool (the z axis of the contact frame) pointing into the
surface, i.e. along the plane's inward normal ``-n``, at a point above it. That is a 5-D task:
three position coordinates and two for the tool axis; the rotation about the axis is left free,
which gives a 6-DoF arm one redundant degree of freedom and a 7-DoF arm two.

Solver: Levenberg-Marquardt (damped least squares) on Pinocchio's configuration manifold,
written on Pinocchio directly (``computeFrameJacobian``, ``integrate``, ``difference``) in about
a hundred lines. An IK library (pink, mink) would bring a QP solver and a task framework as a
dependency for one small solve per scenario; the joint limits here are a clamp (below), so
plain Pinocchio suffices and the dependencies stay as they are.

One iteration at the configuration ``q`` (nq,) with the frame at ``(R, p)`` in the world:

- residual ``e = [p* - p ; x . w ; y . w]`` (5,), where ``w`` is the rotation vector of the
  smallest rotation taking the tool axis ``z = R e_z`` to the target axis ``a*`` and ``x, y``
  are the frame's other two axes (the component of ``w`` along ``z`` is zero);
- task Jacobian ``J = [J_lin ; x^T J_ang ; y^T J_ang]`` (5, nv) from the frame Jacobian in
  LOCAL_WORLD_ALIGNED;
- step ``dq = J_F^T (J_F J_F^T + lambda I)^-1 e + N_F g`` over the free joints ``F``, with the
  Levenberg-Marquardt damping ``lambda = 0.01 |e|^2 + 1e-12``, ``N_F`` the projector onto the
  null space of ``J_F`` and ``g`` a joint-limit-avoidance gradient ``k (m - theta) (r_0 /
  r)^2`` (``k`` = :data:`LIMIT_AVOIDANCE_GAIN`, ``m`` the middle of a bounded joint's range,
  ``r`` its half-width, ``r_0`` the smallest half-width, at most 1; 0 for continuous joints);
- joint limits by clamping: a bounded joint whose step would leave ``[lower + margin, upper -
  margin]`` is fixed at that bound for this step and the others are solved again (at most nv
  rounds); then the step is scaled to at most ``max_step`` [rad or m] per joint and applied
  with ``pin.integrate`` (continuous joints stay on their circle).

The loop first runs with the null-space term until the task error and the null-space motion are
small, then polishes without it to ``tolerance``; an attempt whose error stops falling
(:data:`STALL_ITERATIONS`) is abandoned. An attempt succeeds when the task is met, every bounded
joint is inside its range by the margin and the smallest singular value of the 6 x nv frame
Jacobian (LOCAL_WORLD_ALIGNED; mixed m and rad) is at least ``min_sigma``. The first attempt
starts from the robot's neutral configuration (``pin.neutral``; a joint whose neutral lies
outside its range starts at its middle); failed attempts restart from neutral plus a uniform
perturbation drawn from a seeded generator, so the result is deterministic.

:func:`find_start_posture` poses this for a scenario: the target axis ``-arm.plane.normal``,
the target point ``arm.tcp_start`` or a point chosen from the arm's reach
(:data:`REACH_FRACTIONS`), and a :class:`~robot_safety.errors.ConfigError` naming the keys when
no posture is found.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from robot_safety.errors import ConfigError, RobotSafetyError

if TYPE_CHECKING:
    from robot_safety.robot import Arm

logger = logging.getLogger(__name__)

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

#: Default distance kept from every bounded joint's limits [rad or m] (at most a quarter of
#: a joint's range).
LIMIT_MARGIN: float = 0.1

#: Default smallest singular value accepted of the 6 x nv frame Jacobian [mixed m, rad].
MIN_SIGMA: float = 0.05

#: Gain of the joint-limit-avoidance term per iteration (on the narrowest joint) [-].
LIMIT_AVOIDANCE_GAIN: float = 0.5

#: An attempt whose task error [m + rad] fell by less than 10 % over this many iterations is
#: abandoned (while that error exceeds 1e-4).
STALL_ITERATIONS: int = 20

#: Where the start point is put when ``arm.tcp_start`` is not given: at these fractions of the
#: arm's reach in front of its first joint (world +x), tried in this order.
REACH_FRACTIONS: tuple[float, ...] = (0.5, 0.4, 0.6, 0.3)


@dataclass(frozen=True)
class IKResult:
    """A start posture found by :func:`solve_tool_axis_ik`, with what was measured at it.

    Attributes:
        q: the configuration (nq,) (Pinocchio's vector: cos/sin pairs for continuous joints).
        p_target_in_world: the frame's target position (3,) [m].
        axis_in_world: the tool axis' target direction (3,) (unit).
        position_error: distance of the frame's origin from the target [m].
        axis_error: angle between the frame's z axis and the target axis [rad].
        sigma_min: smallest singular value of the 6 x nv frame Jacobian [mixed m, rad].
        limit_margin: smallest distance of a bounded joint from its limits [rad or m]
            (``inf`` when no joint is bounded).
        iterations: iterations of the attempt that returned ``q``.
        restarts: attempts before it (0: it started from the neutral configuration).
        solve_time: wall time of every attempt together [s].
    """

    q: np.ndarray
    p_target_in_world: np.ndarray
    axis_in_world: np.ndarray
    position_error: float
    axis_error: float
    sigma_min: float
    limit_margin: float
    iterations: int
    restarts: int
    solve_time: float


class NoPostureFoundError(RobotSafetyError, ValueError):
    """Inverse kinematics found no posture that meets its task, the limits and ``min_sigma``.

    Attributes:
        best: the attempt with the smallest task error, or ``None`` when none ran.
    """

    def __init__(self, message: str, best: IKResult | None = None) -> None:
        super().__init__(message)
        self.best = best


def _axis_rotation(z: np.ndarray, target: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, float]:
    """Rotation vector (3,) of the smallest rotation taking unit ``z`` to unit ``target``."""
    cross = np.cross(z, target)
    s, c = float(np.linalg.norm(cross)), float(z @ target)
    angle = math.atan2(s, c)
    if s > 1e-12:
        return cross * (angle / s), angle
    return (np.zeros(3) if c > 0.0 else math.pi * x), angle  # aligned, or opposite: about x


def _bounds(model: pin.Model, limit_margin: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per tangent coordinate: bounded?, lower + margin, upper - margin (nv,) each."""
    bounded = np.array(model.hasConfigurationLimitInTangent(), dtype=bool)
    lo, hi = np.full(model.nv, -np.inf), np.full(model.nv, np.inf)
    for j in range(1, model.njoints):
        joint = model.joints[j]
        if joint.nv == 1 and bounded[joint.idx_v]:
            a = float(model.lowerPositionLimit[joint.idx_q])
            b = float(model.upperPositionLimit[joint.idx_q])
            margin = min(limit_margin, 0.25 * (b - a))
            lo[joint.idx_v], hi[joint.idx_v] = a + margin, b - margin
    return bounded, lo, hi


def _coordinates(model: pin.Model, q: np.ndarray, q_neutral: np.ndarray) -> np.ndarray:
    """One coordinate per joint (nv,): its angle [rad] or position [m].

    ``difference`` from the neutral configuration, where revolute and prismatic joints are 0;
    continuous joints come out in ``(-pi, pi]``.
    """
    return np.array(pin.difference(model, q_neutral, q))


def solve_tool_axis_ik(model: pin.Model, frame_id: int, p_target_in_world: np.ndarray,
                       axis_in_world: np.ndarray, *, limit_margin: float = LIMIT_MARGIN,
                       min_sigma: float = MIN_SIGMA, restarts: int = 24, seed: int = 0,
                       tolerance: float = 1e-9, max_iterations: int = 300,
                       max_step: float = 0.3, q_initial: np.ndarray | None = None) -> IKResult:
    """A configuration with the frame at ``p_target_in_world`` and its z axis along ``axis``.

    Every joint must have one degree of freedom (revolute, prismatic or continuous), as the
    models of :func:`robot_safety.robot.load_arm` have.

    Args:
        model: the arm's Pinocchio model (``nq >= nv``).
        frame_id: the contact frame; its z axis is the tool axis.
        p_target_in_world: the frame's target position (3,) [m].
        axis_in_world: the tool axis' target direction (3,) (normalised here).
        limit_margin: distance kept from every bounded joint's limits [rad or m], at most a
            quarter of the joint's range.
        min_sigma: smallest singular value accepted of the 6 x nv frame Jacobian.
        restarts: attempts from perturbed starts after the one from the neutral configuration.
        seed: seed of the perturbations.
        tolerance: position [m] and axis [rad] error at which an attempt has converged.
        max_iterations: iterations per attempt.
        max_step: largest change of one joint in one iteration [rad or m].
        q_initial: the first attempt's start (nq,) (default: the neutral configuration, a
            joint outside its range at its middle); the restarts perturb it.

    Returns:
        The posture of the first attempt that meets the task, the margins and ``min_sigma``.

    Raises:
        NoPostureFoundError: no attempt succeeded; ``.best`` holds the attempt with the
            smallest task error (``None`` when none ran).
    """
    target = np.asarray(axis_in_world, dtype=float)
    target = target / np.linalg.norm(target)
    p_target = np.asarray(p_target_in_world, dtype=float)
    data = model.createData()
    bounded, lo, hi = _bounds(model, limit_margin)
    lo_raw, hi_raw = _bounds(model, 0.0)[1:]
    mid, half = np.zeros(model.nv), np.full(model.nv, np.inf)
    mid[bounded] = 0.5 * (lo[bounded] + hi[bounded])
    half[bounded] = 0.5 * (hi[bounded] - lo[bounded])
    half_min = float(np.min(half, initial=1.0))  # r_0: the narrowest joint moves at gain k
    q_neutral = pin.neutral(model)
    theta0 = _coordinates(model, q_neutral if q_initial is None else np.asarray(q_initial),
                          q_neutral)
    # a joint whose neutral lies outside its range starts at its middle
    theta0 = np.where((theta0 < lo) | (theta0 > hi), mid, theta0)
    rng = np.random.default_rng(seed)
    started = time.perf_counter()
    best: IKResult | None = None

    def residual(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
        pin.framesForwardKinematics(model, data, q)
        oMf = data.oMf[frame_id]
        R = oMf.rotation
        w, angle = _axis_rotation(R[:, 2], target, R[:, 0])
        e_pos = p_target - oMf.translation
        e = np.concatenate([e_pos, [R[:, 0] @ w, R[:, 1] @ w]])
        return e, R, float(np.linalg.norm(e_pos)), angle

    def step(q: np.ndarray, e: np.ndarray, R: np.ndarray, gain: float) -> np.ndarray:
        J6 = pin.computeFrameJacobian(model, data, q, frame_id, LWA)
        J = np.vstack([J6[:3], R[:, :2].T @ J6[3:]])
        theta = _coordinates(model, q, q_neutral)
        g = gain * np.where(bounded, (mid - theta) * np.square(half_min / half), 0.0)
        damping = 1e-2 * float(e @ e) + 1e-12
        dq, free = np.zeros(model.nv), np.ones(model.nv, dtype=bool)
        for _ in range(model.nv):  # clamp the joints that would leave their range, re-solve
            if not free.any():
                break
            Jf = J[:, free]
            r = e - J[:, ~free] @ dq[~free]
            dq_f = Jf.T @ np.linalg.solve(Jf @ Jf.T + damping * np.eye(5), r)
            if gain:
                _, s, vt = np.linalg.svd(Jf)
                rank = int(np.sum(s > 1e-9 * max(float(s[0]), 1e-300)))
                null = vt[rank:]
                dq_f += null.T @ (null @ g[free])
            dq[free] = dq_f
            out = free & ((theta + dq < lo) | (theta + dq > hi))
            if not out.any():
                break
            dq[out] = np.clip(theta + dq, lo, hi)[out] - theta[out]
            free &= ~out
        largest = float(np.max(np.abs(dq), initial=0.0))
        return dq * min(1.0, max_step / largest) if largest > 0.0 else dq  # inside: convex box

    for attempt in range(restarts + 1):
        theta = theta0.copy()
        if attempt:
            spread = np.where(bounded, np.minimum(half, math.pi), math.pi)
            theta = np.clip(theta0 + rng.uniform(-1.0, 1.0, model.nv) * spread, lo, hi)
        q = pin.integrate(model, q_neutral, theta)
        iterations = 0
        for gain in (LIMIT_AVOIDANCE_GAIN, 0.0):  # limit avoidance, then polishing without it
            window = [math.inf] * STALL_ITERATIONS
            for k in range(max_iterations):
                e, R, pos_err, angle = residual(q)
                if not gain and pos_err < tolerance and angle < tolerance:
                    break
                error = pos_err + angle
                if error > 1e-4 and error > 0.9 * window[k % STALL_ITERATIONS]:
                    break  # stalled: less than 10 % better than STALL_ITERATIONS ago
                window[k % STALL_ITERATIONS] = error
                dq = step(q, e, R, gain)
                size = float(np.linalg.norm(dq))
                if size < 1e-14:  # converged, or stuck against the limits
                    break
                iterations += 1
                q = pin.integrate(model, q, dq)
                if gain and pos_err < 1e-4 and angle < 1e-4 and size < 1e-5:
                    break
        e, R, pos_err, angle = residual(q)
        J6 = pin.computeFrameJacobian(model, data, q, frame_id, LWA)
        sigma = float(np.linalg.svd(J6, compute_uv=False)[min(J6.shape) - 1])
        theta = _coordinates(model, q, q_neutral)
        margin = float(np.min(np.minimum(theta - lo_raw, hi_raw - theta)[bounded],
                              initial=np.inf))
        result = IKResult(q=np.array(q), p_target_in_world=p_target.copy(),
                          axis_in_world=target.copy(), position_error=pos_err, axis_error=angle,
                          sigma_min=sigma, limit_margin=margin, iterations=iterations,
                          restarts=attempt, solve_time=time.perf_counter() - started)
        inside = bool(np.all((theta >= lo - 1e-12) & (theta <= hi + 1e-12)))
        if pos_err < tolerance and angle < tolerance and inside and sigma >= min_sigma:
            return result
        if best is None or pos_err + angle < best.position_error + best.axis_error:
            best = result
    raise NoPostureFoundError(
        f"no posture puts the frame at {np.round(p_target, 4).tolist()} m with its z axis "
        f"along {np.round(target, 4).tolist()} inside the joint limits (margin "
        f"{limit_margin:g}) with sigma_min(J) >= {min_sigma:g} in {restarts + 1} attempts"
        + (f" (best: {best.position_error:.3g} m, {best.axis_error:.3g} rad, sigma_min "
           f"{best.sigma_min:.3g})" if best else ""), best)


def frame_reach(model: pin.Model, frame_id: int) -> tuple[np.ndarray, float]:
    """The arm's first joint and how far the frame can be from it.

    Returns:
        The origin (3,) [m] of the first joint on the frame's chain at the neutral
        configuration, and the reach [m]: the sum of the distances between successive joint
        origins along the chain and from the last one to the frame (the same in every
        configuration).
    """
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    chain = [j for j in model.supports[model.frames[frame_id].parentJoint] if j > 0]
    points = [np.array(data.oMi[j].translation) for j in chain]
    points.append(np.array(data.oMf[frame_id].translation))
    reach = float(sum(np.linalg.norm(b - a) for a, b in zip(points[:-1], points[1:], strict=True)))
    return points[0], reach


def find_start_posture(arm: Arm, frame: str, normal_in_world: Sequence[float],
                       tcp_start: Sequence[float] = (), *, limit_margin: float = LIMIT_MARGIN,
                       min_sigma: float = MIN_SIGMA, seed: int = 0,
                       q_initial: np.ndarray | None = None) -> IKResult:
    """The start posture of a scenario: the tool on ``tcp_start``, along the inward normal.

    Args:
        arm: the reduced arm.
        frame: its contact frame (``arm.frame``); z is the tool axis.
        normal_in_world: the plane's outward normal (3,) (``arm.plane.normal``); the tool axis
            is put along ``-normal``.
        tcp_start: the frame's start position (3,) [m] (``arm.tcp_start``); empty: the first of
            :data:`REACH_FRACTIONS` of the reach (:func:`frame_reach`) in front of the first
            joint, at its height, that :func:`solve_tool_axis_ik` solves.
        limit_margin: distance kept from the joint limits [rad or m].
        min_sigma: smallest singular value accepted of the frame Jacobian.
        seed: seed of the restarts.
        q_initial: where the first attempt starts (nq,) (default: the neutral configuration).

    Returns:
        The posture and its numbers (:class:`IKResult`).

    Raises:
        ConfigError: no posture found, naming ``arm.tcp_start`` and the keys to change.
    """
    fid = arm.frame_id(frame)
    n = np.asarray(normal_in_world, dtype=float)
    axis = -n / np.linalg.norm(n)
    base, reach = frame_reach(arm.model, fid)
    if len(tcp_start):
        targets = [np.asarray(tcp_start, dtype=float)]
    else:
        targets = [base + np.array([f * reach, 0.0, 0.0]) for f in REACH_FRACTIONS]
    best = None
    for target in targets:
        try:
            result = solve_tool_axis_ik(arm.model, fid, target, axis, limit_margin=limit_margin,
                                        min_sigma=min_sigma, seed=seed, q_initial=q_initial)
        except NoPostureFoundError as exc:
            best = exc.best if best is None else best
            continue
        logger.info("start posture of %s by IK: %s at %s m, sigma_min %.3f, limit margin %.3f, "
                    "%d iterations, %d restarts, %.1f ms", arm.robot, frame,
                    np.round(target, 4).tolist(), result.sigma_min, result.limit_margin,
                    result.iterations, result.restarts, 1e3 * result.solve_time)
        return result
    where = (f"at arm.tcp_start {np.round(targets[0], 4).tolist()} m" if len(tcp_start) else
             f"at any of the automatic start points ({', '.join(map(str, REACH_FRACTIONS))} of "
             f"the reach in front of the first joint)")
    detail = "" if best is None else (
        f" (closest: {best.position_error:.3g} m and {best.axis_error:.3g} rad off, sigma_min "
        f"{best.sigma_min:.3g})")
    raise ConfigError(
        f"arm.tcp_start: no start posture of {arm.robot} puts {frame} {where} with its z axis "
        f"along the inward normal -arm.plane.normal = {np.round(axis, 4).tolist()} within the "
        f"joint limits (margin {limit_margin:g}) and sigma_min(J) >= {min_sigma:g}{detail}; "
        f"the arm reaches about {reach:.3f} m from its first joint at "
        f"{np.round(base, 3).tolist()} m: move arm.tcp_start, tilt arm.plane.normal, choose "
        f"another arm.frame or give arm.q0")
