"""Tool paths along a workpiece: a line or an arc, a speed profile, the reference on the surface.

A task presses the tool at a start point of the part, then moves it along a path while the
normal force is held: a :class:`LinePath` across a table and over a plate's edge, an
:class:`ArcPath` around a cylinder. The distance travelled ``s(t)`` follows a trapezoidal speed
profile (:class:`SpeedProfile`: accelerate at ``accel`` to ``speed``, cruise, decelerate to
rest at the path's end), starting at ``start_time``.

The reference of the tool's centre (:func:`centre_reference`) lies on the BELIEVED surface moved
out by the tool's radius ``r`` (the set ``d(c) = r`` of a ball tip's centre; ``r = 0`` for a
flat tool's face): each path point ``p(s)`` is lifted onto that set along the path's lift
direction (a line: the surface normal at its start, so a plate on a table is a height field
over it; an arc: radial from its axis), :func:`lift_to_offset`. Over a convex edge the
reference rolls around it on a circle of radius ``r``; at a concave corner (a plate's edge seen
from the table) it moves on continuously and its normal jumps. With the reference come its
velocity (central differences) and the normal there.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from robot_safety.errors import ConfigError
from robot_safety.workpiece import Workpiece

#: Newton iterations of the lift onto the offset surface (exact after one on a plane; 1e-12 m
#: after four on the bundled parts).
PROJECTION_ITERATIONS: int = 6


def _vec(value: Sequence[float], key: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ConfigError(f"{key}: expected 3 finite numbers, got {value!r}")
    return arr


@dataclass(frozen=True)
class SpeedProfile:
    """Trapezoidal speed: ``s(t)`` from 0 to ``length`` starting at ``start_time``.

    Accelerates at ``accel`` to ``speed`` (or to the peak a short path allows), cruises,
    decelerates at ``accel`` to rest at ``length``.

    Attributes:
        length: distance [m], >= 0.
        speed: cruise speed [m/s], > 0.
        accel: acceleration and deceleration [m/s^2], > 0.
        start_time: start of the motion [s].
    """

    length: float
    speed: float
    accel: float
    start_time: float = 0.0

    def __post_init__(self) -> None:
        if not (self.length >= 0.0 and self.speed > 0.0 and self.accel > 0.0):
            raise ConfigError(f"path: need length >= 0, speed > 0 and accel > 0, got "
                              f"{self.length}, {self.speed}, {self.accel}")

    @property
    def peak_speed(self) -> float:
        """The largest speed reached [m/s]."""
        return min(self.speed, math.sqrt(self.accel * self.length))

    @property
    def duration(self) -> float:
        """Time from start to rest at the end [s]."""
        if self.length == 0.0:
            return 0.0
        v = self.peak_speed
        return v / self.accel + self.length / v

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """Distance travelled at the times ``t`` [s] (array), in [0, length]."""
        t = np.asarray(t, dtype=float) - self.start_time
        if self.length == 0.0:
            return np.zeros_like(t)
        v, a, L = self.peak_speed, self.accel, self.length
        t_acc = v / a
        t_end = self.duration
        s = np.where(t < t_acc, 0.5 * a * np.square(np.maximum(t, 0.0)),
                     0.5 * v * t_acc + v * (t - t_acc))
        left = np.maximum(t_end - t, 0.0)
        s = np.where(t > t_end - t_acc, L - 0.5 * a * np.square(left), s)
        return np.clip(np.where(t <= 0.0, 0.0, s), 0.0, L)


class ToolPath(ABC):
    """A curve of surface points ``p(s)`` parameterised by the distance ``s`` [m] along it."""

    #: The path's ``mujoco.path.kind``.
    kind: str

    @property
    @abstractmethod
    def length(self) -> float:
        """Its length [m]."""

    @property
    def start(self) -> np.ndarray:
        """``p(0)`` (3,) [m]."""
        return self.points(np.zeros(1))[0]

    @abstractmethod
    def points(self, s: np.ndarray) -> np.ndarray:
        """``p(s)`` (len(s), 3) [m] at the distances ``s`` (N,) [m]."""

    def lift_directions(self, s: np.ndarray, start_normal: np.ndarray) -> np.ndarray:
        """The unit directions (len(s), 3) the tool's centre is lifted along from ``p(s)``.

        The surface normal at the start by default (a line over a table and its plates).
        """
        return np.tile(np.asarray(start_normal, dtype=float), (len(np.atleast_1d(s)), 1))


@dataclass(frozen=True)
class HoldPath(ToolPath):
    """No motion: the tool presses at ``point``."""

    kind = "none"
    point: tuple[float, ...]

    @property
    def length(self) -> float:
        """0."""
        return 0.0

    def points(self, s: np.ndarray) -> np.ndarray:
        """``point`` at every ``s``."""
        return np.tile(np.asarray(self.point, dtype=float), (len(np.atleast_1d(s)), 1))


@dataclass(frozen=True)
class LinePath(ToolPath):
    """The segment from ``start`` to ``end`` (world [m])."""

    kind = "line"
    begin: tuple[float, ...]
    end: tuple[float, ...]

    def __post_init__(self) -> None:
        if np.linalg.norm(np.subtract(self.end, self.begin)) < 1e-9:
            raise ConfigError(f"mujoco.path.end: the line's end {list(self.end)} is its start")

    @property
    def length(self) -> float:
        """``|end - start|`` [m]."""
        return float(np.linalg.norm(np.subtract(self.end, self.begin)))

    def points(self, s: np.ndarray) -> np.ndarray:
        """``start + s (end - start) / length``."""
        a, b = np.asarray(self.begin, dtype=float), np.asarray(self.end, dtype=float)
        return a + np.outer(np.atleast_1d(s) / self.length, b - a)


@dataclass(frozen=True)
class ArcPath(ToolPath):
    """A circular arc from ``begin`` about the axis through ``center`` along ``axis``.

    ``begin`` is rotated by ``s / rho`` rad (right hand about ``axis``), ``rho`` its distance
    from the axis, so ``s`` is the distance along the arc.
    """

    kind = "arc"
    begin: tuple[float, ...]
    center: tuple[float, ...]
    axis: tuple[float, ...]
    arc_length: float

    def __post_init__(self) -> None:
        a = np.asarray(self.axis, dtype=float)
        if np.linalg.norm(a) < 1e-9:
            raise ConfigError("mujoco.path.axis: the arc's axis has zero length")
        if self.radius < 1e-6:
            raise ConfigError(f"mujoco.path.start: {list(self.begin)} lies on the arc's axis "
                              f"(through mujoco.path.center {list(self.center)})")
        if not self.arc_length > 0.0:
            raise ConfigError(f"mujoco.path.length: must be > 0, got {self.arc_length}")

    @property
    def _frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        a = np.asarray(self.axis, dtype=float)
        a = a / np.linalg.norm(a)
        c = np.asarray(self.center, dtype=float)
        v = np.asarray(self.begin, dtype=float) - c
        foot = c + (v @ a) * a
        rho = np.asarray(self.begin, dtype=float) - foot
        return a, foot, rho, np.cross(a, rho)

    @property
    def radius(self) -> float:
        """``rho``: the start's distance from the axis [m]."""
        return float(np.linalg.norm(self._frame[2]))

    @property
    def length(self) -> float:
        """The arc length [m]."""
        return float(self.arc_length)

    def points(self, s: np.ndarray) -> np.ndarray:
        """The start rotated by ``s / rho`` about the axis."""
        _, foot, rho, ortho = self._frame
        phi = np.atleast_1d(s) / self.radius
        return foot + np.outer(np.cos(phi), rho) + np.outer(np.sin(phi), ortho)

    def lift_directions(self, s: np.ndarray, start_normal: np.ndarray) -> np.ndarray:
        """Radial from the arc's axis (towards the start normal's side)."""
        _, foot, rho, ortho = self._frame
        phi = np.atleast_1d(s) / self.radius
        radial = (np.outer(np.cos(phi), rho) + np.outer(np.sin(phi), ortho)) / self.radius
        return radial if float(radial[0] @ start_normal) >= 0.0 else -radial


def make_path(kind: str, *, start: Sequence[float], end: Sequence[float],
              center: Sequence[float], axis: Sequence[float], length: float) -> ToolPath:
    """A path of ``mujoco.path``'s keys.

    Raises:
        ConfigError: an unknown kind or a degenerate path.
    """
    p0 = tuple(_vec(start, "mujoco.path.start"))
    if kind == "none":
        return HoldPath(p0)
    if kind == "line":
        return LinePath(p0, tuple(_vec(end, "mujoco.path.end")))
    if kind == "arc":
        return ArcPath(p0, tuple(_vec(center, "mujoco.path.center")),
                       tuple(_vec(axis, "mujoco.path.axis")), float(length))
    raise ConfigError(f"mujoco.path.kind: unknown path {kind!r} (known: none, line, arc)")


def lift_to_offset(surface: Workpiece, point_in_world: np.ndarray, radius: float,
                   direction_in_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The point of ``d = radius`` on the line through ``point_in_world`` along ``direction``.

    ``c = p + lambda u`` with ``d(c) = r``, by Newton's method on ``lambda`` (the slope
    ``n(c) . u`` floored at 0.1: the surface seen along ``u`` is a height field). Along a fixed
    direction the result moves continuously with ``p`` also where the normal jumps (a concave
    corner between two parts).

    Args:
        surface: the believed surface.
        point_in_world: a point on (or near) the surface (3,) [m].
        radius: the tool's radius r [m] (0: the surface itself).
        direction_in_world: a unit direction away from the surface (3,).

    Returns:
        The centre ``c`` (3,) [m] and the unit normal ``n(c)`` (3,).
    """
    p = np.asarray(point_in_world, dtype=float)
    u = np.asarray(direction_in_world, dtype=float)
    d, n = surface.signed_distance(p)
    lam = radius - d
    for _ in range(PROJECTION_ITERATIONS):
        d, n = surface.signed_distance(p + lam * u)
        lam -= (d - radius) / max(float(n @ u), 0.1)
    c = p + lam * u
    return c, surface.signed_distance(c).normal_in_world


@dataclass(frozen=True)
class PathReference:
    """The reference of the tool's centre at every control step.

    Attributes:
        t: times (N,) [s].
        centre: reference centre (N, 3) [m] on the believed offset surface.
        velocity: its velocity (N, 3) [m/s].
        normal: the believed surface normal there (N, 3).
        moving: the path is under way (N,) (from its start time to its end).
    """

    t: np.ndarray
    centre: np.ndarray
    velocity: np.ndarray
    normal: np.ndarray
    moving: np.ndarray


def centre_reference(surface: Workpiece, path: ToolPath, profile: SpeedProfile, radius: float,
                     dt: float, n_steps: int) -> PathReference:
    """Sample the tool centre's reference at ``k dt``, ``k = 0 .. n_steps`` (module docstring).

    Args:
        surface: the believed surface.
        path: the path of surface points.
        profile: its speed profile (``profile.length`` should be ``path.length``).
        radius: the tool's radius r [m].
        dt: control period [s].
        n_steps: the episode's control steps.
    """
    t = np.arange(n_steps + 1) * dt
    s = profile(t)
    p = path.points(s)
    lift = path.lift_directions(s, surface.signed_distance(p[0]).normal_in_world)
    n = len(t)
    centre, normal = np.empty((n, 3)), np.empty((n, 3))
    last_s = math.nan
    for k in range(n):
        if s[k] == last_s:  # at rest (before the start, after the end): the same point
            centre[k], normal[k] = centre[k - 1], normal[k - 1]
            continue
        centre[k], normal[k] = lift_to_offset(surface, p[k], radius, lift[k])
        last_s = s[k]
    velocity = np.asarray(np.gradient(centre, dt, axis=0)) if n > 1 else np.zeros((n, 3))
    moving = (t > profile.start_time) & (t <= profile.start_time + profile.duration)
    return PathReference(t, centre, velocity, normal, moving)
