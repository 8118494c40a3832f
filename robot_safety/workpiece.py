"""Workpiece geometry: planes, boxes, cylinders and spheres with exact signed distances.

The same shapes describe what the controller BELIEVES (its model of the part, from which it
computes the penetration and the contact normal) and what the true world IS (the MuJoCo scene of
:mod:`robot_safety.mujoco_world`). Every shape is a frozen dataclass in the world frame, in
metres, with

- ``signed_distance(p)``: the distance from ``p`` to the closest surface point, positive
  outside and negative inside, and the outward unit normal, which is the gradient of the
  distance wherever it is differentiable (off the medial axis);
- ``closest_point(p) = p - distance * normal``, the closest surface point;
- ``shifted(offset)``: the same shape with its surface moved ``offset`` metres outward (a plane
  along its normal; the other shapes grow their sizes by ``offset``).

A sphere tool of radius ``r`` with centre ``c`` penetrates the part by ``x = r - d(c)`` along the
normal ``n(c)`` (:func:`sphere_penetration`): on a plane this is ``x = (p_surface - p_tcp) . n``
of :mod:`robot_safety.plants.arm` with ``p_tcp = c - r n`` the sphere's lowest point.

:data:`WORKPIECES` maps a shape name to its class; :func:`make_workpiece` builds one from a small
config-like mapping (``{"shape": "box", "center": [...], "half_sizes": [...], "rpy": [...]}``).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, NamedTuple

import numpy as np

from robot_safety.errors import ConfigError, did_you_mean

#: Tolerance on a rotation matrix's orthonormality and determinant [-].
ROTATION_TOLERANCE: float = 1e-6


class SurfaceDistance(NamedTuple):
    """Signed distance to a surface and the outward unit normal at the closest point.

    Attributes:
        distance: signed distance [m], ``> 0`` outside the part, ``< 0`` inside.
        normal_in_world: outward unit normal of shape (3,), the gradient of ``distance``.
    """

    distance: float
    normal_in_world: np.ndarray


class Penetration(NamedTuple):
    """Penetration of a tool into a part along the contact normal.

    Attributes:
        x: penetration [m], ``> 0`` in contact (the sign of :mod:`robot_safety.contact`).
        normal_in_world: the part's outward unit normal of shape (3,) at the closest point.
    """

    x: float
    normal_in_world: np.ndarray


def _vector(value: Any, key: str, length: int = 3) -> tuple[float, ...]:
    """``value`` as a tuple of ``length`` finite floats; raises :class:`ConfigError`."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{key}: expected {length} numbers, got {value!r}") from None
    if arr.shape != (length,) or not np.all(np.isfinite(arr)):
        raise ConfigError(f"{key}: expected {length} finite numbers, got {value!r}")
    return tuple(float(c) for c in arr)


def _unit(value: Any, key: str) -> tuple[float, ...]:
    """``value`` normalised to unit length; raises :class:`ConfigError` for a zero vector."""
    v = np.array(_vector(value, key))
    norm = float(np.linalg.norm(v))
    if norm < 1e-12:
        raise ConfigError(f"{key}: a direction must have non-zero length, got {value!r}")
    return tuple(float(c) for c in v / norm)


def _positive(value: Any, key: str) -> float:
    """``value`` as a float > 0; raises :class:`ConfigError`."""
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{key}: expected a number, got {value!r}") from None
    if not (math.isfinite(out) and out > 0.0):
        raise ConfigError(f"{key}: must be a finite length > 0 m, got {value!r}")
    return out


def _rotation(value: Any, key: str) -> tuple[tuple[float, ...], ...]:
    """``value`` as a proper rotation matrix (3x3 nested tuples); raises :class:`ConfigError`."""
    try:
        R = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{key}: expected a 3x3 rotation matrix, got {value!r}") from None
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ConfigError(f"{key}: expected a 3x3 rotation matrix, got {value!r}")
    if (np.abs(R.T @ R - np.eye(3)).max() > ROTATION_TOLERANCE
            or abs(np.linalg.det(R) - 1.0) > ROTATION_TOLERANCE):
        raise ConfigError(f"{key}: not a rotation matrix (R^T R = I and det R = +1 within "
                          f"{ROTATION_TOLERANCE:g}): {R.tolist()}")
    return tuple(tuple(float(c) for c in row) for row in R)


def rotation_from_rpy(rpy: Sequence[float]) -> np.ndarray:
    """Rotation matrix of roll-pitch-yaw angles (URDF convention ``Rz(y) Ry(p) Rx(r)``).

    Args:
        rpy: roll, pitch, yaw [rad] about the fixed x, y, z axes.

    Returns:
        The rotation matrix of shape (3, 3).
    """
    r, p, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), \
        math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _any_perpendicular(a: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to the unit vector ``a``."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    v = np.cross(a, helper)
    return v / np.linalg.norm(v)


class Workpiece(ABC):
    """A rigid part in the world frame with an exact signed distance function."""

    #: The name :func:`make_workpiece` knows the shape by.
    shape: ClassVar[str]

    @abstractmethod
    def signed_distance(self, p_in_world: np.ndarray) -> SurfaceDistance:
        """Signed distance of ``p_in_world`` (3,) [m] and the outward normal there."""

    @abstractmethod
    def shifted(self, offset: float) -> Workpiece:
        """The same shape with its surface moved ``offset`` [m] outward (``< 0``: inward)."""

    def closest_point(self, p_in_world: np.ndarray) -> np.ndarray:
        """The surface point closest to ``p_in_world``, of shape (3,) [m]."""
        d, n = self.signed_distance(p_in_world)
        return np.asarray(p_in_world, dtype=float) - d * n


def sphere_penetration(workpiece: Workpiece, centre_in_world: np.ndarray,
                       radius: float) -> Penetration:
    """Penetration ``x = r - d(c)`` of a sphere of radius ``r`` [m] centred at ``c`` (3,) [m]."""
    d, n = workpiece.signed_distance(centre_in_world)
    return Penetration(radius - d, n)


@dataclass(frozen=True)
class Plane(Workpiece):
    """The half-space ``(p - point) . normal <= 0`` (a table): ``d(p) = (p - point) . n``.

    Attributes:
        point: a point of the surface [m] (3,).
        normal: outward normal (3,), normalised on construction.
    """

    shape: ClassVar[str] = "plane"
    point: tuple[float, ...]
    normal: tuple[float, ...] = (0.0, 0.0, 1.0)
    _p: np.ndarray = field(init=False, repr=False, compare=False)
    _n: np.ndarray = field(init=False, repr=False, compare=False)
    _n_dot_p: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", _vector(self.point, "plane.point"))
        object.__setattr__(self, "normal", _unit(self.normal, "plane.normal"))
        object.__setattr__(self, "_p", np.array(self.point))
        object.__setattr__(self, "_n", np.array(self.normal))
        object.__setattr__(self, "_n_dot_p", float(self._p @ self._n))

    def signed_distance(self, p_in_world: np.ndarray) -> SurfaceDistance:
        """``(p - point) . n`` and ``n``."""
        # ndarray.dot: the BLAS dot of ``@``, at half its cost on a 3-vector
        return SurfaceDistance(float(self._n.dot(p_in_world)) - self._n_dot_p, self._n.copy())

    def shifted(self, offset: float) -> Plane:
        """The plane moved ``offset`` [m] along its normal."""
        return Plane(tuple(self._p + float(offset) * self._n), self.normal)


@dataclass(frozen=True)
class Sphere(Workpiece):
    """A solid ball: ``d(p) = |p - c| - R``, normal ``(p - c) / |p - c|``.

    At the centre itself the normal is undefined; +z is returned.

    Attributes:
        center: centre [m] (3,).
        radius: radius R [m].
    """

    shape: ClassVar[str] = "sphere"
    center: tuple[float, ...]
    radius: float
    _c: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vector(self.center, "sphere.center"))
        object.__setattr__(self, "radius", _positive(self.radius, "sphere.radius"))
        object.__setattr__(self, "_c", np.array(self.center))

    def signed_distance(self, p_in_world: np.ndarray) -> SurfaceDistance:
        """``|p - c| - R`` and the radial direction."""
        v = np.asarray(p_in_world, dtype=float) - self._c
        r = float(np.linalg.norm(v))
        n = v / r if r > 0.0 else np.array([0.0, 0.0, 1.0])
        return SurfaceDistance(r - self.radius, n)

    def shifted(self, offset: float) -> Sphere:
        """The ball with radius ``R + offset``."""
        return Sphere(self.center, _positive(self.radius + float(offset), "sphere.radius "
                                             "+ offset"))


@dataclass(frozen=True)
class Box(Workpiece):
    """A solid box with centre ``c``, half sizes ``h`` and orientation ``R`` (box axes in world).

    In box coordinates ``q = R^T (p - c)`` and ``a_i = |q_i| - h_i``:

    - outside (some ``a_i > 0``): the closest point is ``clip(q, -h, h)``,
      ``d = |q - clip(q)|`` and the normal ``(q - clip(q)) / d`` (along a face normal over a
      face, turning in the plane normal to an edge around it, radial from a corner);
    - inside (every ``a_i <= 0``): ``d = max_i a_i`` (the nearest face) with that face's
      normal ``sign(q_i) e_i``.

    Attributes:
        center: centre [m] (3,).
        half_sizes: half extents along the box axes [m] (3,), each > 0.
        rotation: the box axes in world (columns), a rotation matrix (3x3, nested tuples).
    """

    shape: ClassVar[str] = "box"
    center: tuple[float, ...]
    half_sizes: tuple[float, ...]
    rotation: tuple[tuple[float, ...], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0),
                                               (0.0, 0.0, 1.0))
    _c: np.ndarray = field(init=False, repr=False, compare=False)
    _h: np.ndarray = field(init=False, repr=False, compare=False)
    _R: np.ndarray = field(init=False, repr=False, compare=False)
    _aligned: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vector(self.center, "box.center"))
        h = _vector(self.half_sizes, "box.half_sizes")
        for i, hi in enumerate(h):
            _positive(hi, f"box.half_sizes[{i}]")
        object.__setattr__(self, "half_sizes", h)
        object.__setattr__(self, "rotation", _rotation(self.rotation, "box.rotation"))
        object.__setattr__(self, "_c", np.array(self.center))
        object.__setattr__(self, "_h", np.array(self.half_sizes))
        object.__setattr__(self, "_R", np.array(self.rotation))
        object.__setattr__(self, "_aligned", self.rotation == ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0),
                                                               (0.0, 0.0, 1.0)))

    def signed_distance(self, p_in_world: np.ndarray) -> SurfaceDistance:
        """The box's exact signed distance and outward normal (see the class docstring).

        In plain floats (numpy's calls on 3-vectors cost ten times more here). A box along the
        world axes skips the rotation, whose products with the identity give the same floats;
        a non-finite point still goes through it (its zeros turn an infinity into NaN).
        """
        R = self._R
        p = np.asarray(p_in_world, dtype=float)
        aligned = False
        if self._aligned:
            p0, p1, p2 = p.tolist()
            c0, c1, c2 = self.center
            q0, q1, q2 = p0 - c0, p1 - c1, p2 - c2
            aligned = math.isfinite(q0 + q1 + q2)
        if not aligned:
            q0, q1, q2 = (R.T @ (p - self._c)).tolist()
        h0, h1, h2 = self.half_sizes
        a0, a1, a2 = abs(q0) - h0, abs(q1) - h1, abs(q2) - h2
        if a0 > 0.0 or a1 > 0.0 or a2 > 0.0:
            e0 = q0 - min(max(q0, -h0), h0)
            e1 = q1 - min(max(q1, -h1), h1)
            e2 = q2 - min(max(q2, -h2), h2)
            d = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            n = np.array([e0 / d, e1 / d, e2 / d])
            return SurfaceDistance(d, n if aligned else R @ n)
        # inside: the nearest face (the first of equals, as argmax)
        if a0 >= a1 and a0 >= a2:
            i, a, qi = 0, a0, q0
        elif a1 >= a2:
            i, a, qi = 1, a1, q1
        else:
            i, a, qi = 2, a2, q2
        return SurfaceDistance(a, R[:, i] * (1.0 if qi >= 0.0 else -1.0))

    def shifted(self, offset: float) -> Box:
        """The box with half sizes ``h + offset`` (edges stay sharp)."""
        h = tuple(_positive(hi + float(offset), f"box.half_sizes[{i}] + offset")
                  for i, hi in enumerate(self.half_sizes))
        return Box(self.center, h, self.rotation)


@dataclass(frozen=True)
class Cylinder(Workpiece):
    """A solid capped cylinder: centre ``c``, unit axis ``a``, radius ``R``, half length ``h``.

    With ``s = (p - c) . a`` and the radial vector ``rho = (p - c) - s a`` of length ``r``,
    ``dr = r - R`` and ``ds = |s| - h``:

    - outside (``dr > 0`` or ``ds > 0``): ``d = sqrt(max(dr, 0)^2 + max(ds, 0)^2)`` with the
      normal ``(max(dr, 0) rho / r + max(ds, 0) sign(s) a) / d`` (turning around the rim);
    - inside: ``d = max(dr, ds)`` with the normal ``rho / r`` (the curved side) or
      ``sign(s) a`` (a cap), whichever is nearer.

    On the axis itself the radial direction is undefined; a fixed perpendicular is used.

    Attributes:
        center: centre [m] (3,).
        axis: the axis direction (3,), normalised on construction.
        radius: radius R [m].
        half_length: half the length along the axis h [m].
    """

    shape: ClassVar[str] = "cylinder"
    center: tuple[float, ...]
    axis: tuple[float, ...]
    radius: float
    half_length: float
    _c: np.ndarray = field(init=False, repr=False, compare=False)
    _a: np.ndarray = field(init=False, repr=False, compare=False)
    _perp: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vector(self.center, "cylinder.center"))
        object.__setattr__(self, "axis", _unit(self.axis, "cylinder.axis"))
        object.__setattr__(self, "radius", _positive(self.radius, "cylinder.radius"))
        object.__setattr__(self, "half_length", _positive(self.half_length,
                                                          "cylinder.half_length"))
        object.__setattr__(self, "_c", np.array(self.center))
        object.__setattr__(self, "_a", np.array(self.axis))
        object.__setattr__(self, "_perp", _any_perpendicular(self._a))

    def signed_distance(self, p_in_world: np.ndarray) -> SurfaceDistance:
        """The capped cylinder's exact signed distance and outward normal."""
        a = self._a
        v = np.asarray(p_in_world, dtype=float) - self._c
        s = float(v @ a)
        rho = v - s * a
        r = float(np.linalg.norm(rho))
        e_r = rho / r if r > 1e-15 else self._perp
        e_s = a if s >= 0.0 else -a
        dr, ds = r - self.radius, abs(s) - self.half_length
        if dr > 0.0 or ds > 0.0:
            ur, us = max(dr, 0.0), max(ds, 0.0)
            d = math.hypot(ur, us)
            return SurfaceDistance(d, (ur * e_r + us * e_s) / d)
        if dr >= ds:
            return SurfaceDistance(dr, e_r)
        return SurfaceDistance(ds, e_s.copy())

    def shifted(self, offset: float) -> Cylinder:
        """The cylinder with radius ``R + offset`` and half length ``h + offset``."""
        return Cylinder(self.center, self.axis,
                        _positive(self.radius + float(offset), "cylinder.radius + offset"),
                        _positive(self.half_length + float(offset),
                                  "cylinder.half_length + offset"))


@dataclass(frozen=True)
class Assembly(Workpiece):
    """Several parts as one (a plate on a table): ``d(p) = min_i d_i(p)``, the nearest's normal.

    The minimum is the union's exact signed distance outside every part (and where parts do not
    overlap); inside overlapping parts it is the nearest part's. Where two parts are equally
    near (a concave corner between them) the normal jumps from one to the other.

    Attributes:
        parts: the parts, at least one.
    """

    shape: ClassVar[str] = "assembly"
    parts: tuple[Workpiece, ...]

    def __post_init__(self) -> None:
        parts = tuple(self.parts)
        if not parts or not all(isinstance(w, Workpiece) for w in parts):
            raise ConfigError(f"workpieces: an assembly needs at least one part, got {parts!r}")
        object.__setattr__(self, "parts", parts)

    def signed_distance(self, p_in_world: np.ndarray) -> SurfaceDistance:
        """The nearest part's signed distance and normal."""
        parts = self.parts
        best = parts[0].signed_distance(p_in_world)
        for w in parts[1:]:
            d = w.signed_distance(p_in_world)
            if d.distance < best.distance:
                best = d
        return best

    def shifted(self, offset: float) -> Assembly:
        """Every part shifted by ``offset`` [m]."""
        return Assembly(tuple(w.shifted(offset) for w in self.parts))


#: Below this length of the summed normals ``|sum_i n_i|`` (normals more than 151 deg apart: a
#: ball pinched between two faces) the parts in contact give no force axis; the deepest part's
#: normal is taken alone.
MIN_AXIS_GAIN: float = 0.5

#: The smallest projection ``n_i . u`` a part counts with in the reading's bound: a part whose
#: normal lies at more than 78 deg from the axis (a wall beside a table) makes the bound five
#: times the reading.
MIN_PROJECTION: float = 0.2


class ContactAxis(NamedTuple):
    """The one force axis of a ball tool on several parts (:func:`contact_axis`).

    Attributes:
        x: the summed penetration ``sum_i x_i`` of the parts in contact [m]; out of contact
            the nearest part's ``x = r - d`` (``< 0``).
        normal_in_world: the axis ``u`` (3,): the unit gradient of ``-x``, ``sum_i n_i /
            |sum_i n_i|`` (one part: its normal).
        gain: ``G = |sum_i n_i|`` (1 with one part): moving the tool by ``s`` along ``-u``
            changes ``x`` by ``G s``.
        projection: ``gamma`` (:func:`contact_axis`) over the parts in contact (at least
            :data:`MIN_PROJECTION`; 1 with one part): the reading along ``u`` divided by it
            bounds their summed normal force from above.
        clear: ``(gap, normal)`` of every other part within ``lookahead`` of the tool (``gap =
            d - r > 0`` [m]), the parts the tool may run into along the path.
        ahead: for the nearest such part within ``ramp`` of a tool in contact, the axis ``u_j``
            (3,) and projection ``gamma_j`` the corner will have and the weight ``w = 1 - gap /
            ramp`` (None: no corner ahead). The reading along ``u_j`` divided by ``gamma_j``
            bounds the force now as well; blended with the reading along ``u`` by ``w`` it
            meets the corner's bound without a jump.
        normals: where several parts may share the force (a corner, or a corner ahead), the
            normals of the parts in contact and of the corner ahead's part; otherwise empty.
        depths: their penetrations ``x_i`` [m] (the corner ahead's negative: its gap).
    """

    x: float
    normal_in_world: np.ndarray
    gain: float
    projection: float
    clear: tuple[tuple[float, np.ndarray], ...]
    ahead: tuple[np.ndarray, float, float] | None = None
    normals: tuple[np.ndarray, ...] = ()
    depths: tuple[float, ...] = ()


def _corner_axis(normals: list[np.ndarray], friction: float,
                 ) -> tuple[np.ndarray, float, float] | None:
    """The axis, gain and projection ``(u, G, gamma)`` of several parts' normals.

    As in :func:`contact_axis`; None where ``G`` is below :data:`MIN_AXIS_GAIN`. In plain
    floats: the sums, products and quotients of the arrays' own arithmetic.
    """
    rows = [m.tolist() for m in normals]
    g0, g1, g2 = rows[0]
    for m0, m1, m2 in rows[1:]:
        g0, g1, g2 = g0 + m0, g1 + m1, g2 + m2
    norm = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
    if norm < MIN_AXIS_GAIN:
        return None
    u0, u1, u2 = g0 / norm, g1 / norm, g2 / norm
    gamma = 1.0
    for m0, m1, m2 in rows:
        c = m0 * u0 + m1 * u1 + m2 * u2
        c -= friction * math.sqrt(max(1.0 - c * c, 0.0))
        gamma = min(gamma, max(c, MIN_PROJECTION))
    return np.array([u0, u1, u2]), norm, gamma


def contact_axis(workpiece: Workpiece, centre_in_world: np.ndarray, radius: float,
                 lookahead: float = 0.0, friction: float = 0.0, ramp: float = 0.0
                 ) -> ContactAxis:
    """The force axis of a ball of radius ``r`` centred at ``c`` on every part it touches.

    With the parts ``i`` in contact (``x_i = r - d_i(c) > 0``) the summed normal force of
    Kelvin-Voigt contacts of one stiffness is ``k sum_i x_i``: ONE law in ``x = sum_i x_i``,
    whose gradient is ``-sum_i n_i = -G u``. A reading of the contact force along
    ``u`` is ``sum_i f_i (n_i . u) + t_i . u`` with the friction ``|t_i| <= mu f_i`` normal to
    ``n_i``, so ``|t_i . u| <= mu f_i sqrt(1 - (n_i . u)^2)`` and the reading is at least
    ``gamma sum_i f_i`` with ``gamma = min_i (n_i . u - mu sqrt(1 - (n_i . u)^2))``: ``reading /
    gamma`` is never below the summed force (exact at one part; frictionless, exact at two
    parts, where ``u`` bisects their normals). Tangential motion (normal to ``u``) leaves ``x``
    unchanged to first order at two parts. With no part, or one part in contact, this is
    :func:`sphere_penetration` of the nearest part (bit for bit).

    Args:
        workpiece: one part or an :class:`Assembly`.
        centre_in_world: the ball's centre (3,) [m].
        radius: its radius [m].
        lookahead: parts not in contact within this gap [m] are listed in ``clear``.
        friction: the largest friction coefficient ``mu`` the contacts may have [-].
        ramp: a part not touched yet within this gap [m] is a corner ahead (``ahead``).
    """
    if not isinstance(workpiece, Assembly):
        pen = sphere_penetration(workpiece, centre_in_world, radius)
        return ContactAxis(pen.x, pen.normal_in_world, 1.0, 1.0, ())
    found: list[SurfaceDistance] = []
    xs: list[float] = []
    deepest, n_touching, deepest_x = 0, 0, -math.inf
    for part in workpiece.parts:  # the first deepest part is the assembly's nearest
        sd = part.signed_distance(centre_in_world)
        xi = radius - sd.distance
        if xi > deepest_x:
            deepest, deepest_x = len(xs), xi
        if xi > 0.0:
            n_touching += 1
        found.append(sd)
        xs.append(xi)
    if n_touching <= 1 and lookahead <= 0.0:
        return ContactAxis(deepest_x, found[deepest].normal_in_world, 1.0, 1.0, ())
    touching = [deepest]
    u, x, gain, gamma = found[deepest].normal_in_world, deepest_x, 1.0, 1.0
    if n_touching > 1:
        several = [i for i, xi in enumerate(xs) if xi > 0.0]
        corner = _corner_axis([found[i].normal_in_world for i in several], friction)
        if corner is not None:
            touching = several
            u, gain, gamma = corner
            x = float(sum(xs[i] for i in several))
    in_contact = tuple(found[t].normal_in_world for t in touching)
    depths = tuple(xs[t] for t in touching)
    if lookahead <= 0.0:
        shared = len(touching) > 1
        return ContactAxis(x, u, gain, gamma, (), None, in_contact if shared else (),
                           depths if shared else ())
    clear = []
    ahead: tuple[np.ndarray, float, float] | None = None
    ahead_normal: np.ndarray | None = None
    ahead_depth = 0.0
    for i, (sd, xi) in enumerate(zip(found, xs, strict=True)):
        if i in touching or not -xi < lookahead:
            continue
        clear.append((-xi, sd.normal_in_world))
        w = 1.0 + xi / ramp if ramp > 0.0 else 0.0
        if w > 0.0 and deepest_x > 0.0 and (ahead is None or w > ahead[2]):
            # a corner ahead of a tool in contact: the axis and projection it will have
            corner = _corner_axis([*in_contact, sd.normal_in_world], friction)
            if corner is not None:
                ahead, ahead_normal, ahead_depth = ((corner[0], corner[2], w),
                                                    sd.normal_in_world, xi)
    if ahead_normal is not None:
        in_contact, depths = (*in_contact, ahead_normal), (*depths, ahead_depth)
    shared = len(in_contact) > 1
    return ContactAxis(x, u, gain, gamma, tuple(clear), ahead, in_contact if shared else (),
                       depths if shared else ())


#: Shape name -> class (the ``shape`` key of :func:`make_workpiece`).
WORKPIECES: dict[str, type[Workpiece]] = {cls.shape: cls for cls in (Plane, Box, Cylinder,
                                                                       Sphere)}

#: The keys each shape accepts in :func:`make_workpiece` (besides ``shape``).
_KEYS: dict[str, tuple[str, ...]] = {
    "plane": ("point", "normal"),
    "box": ("center", "half_sizes", "rotation", "rpy"),
    "cylinder": ("center", "axis", "radius", "half_length"),
    "sphere": ("center", "radius"),
}
_REQUIRED: dict[str, tuple[str, ...]] = {
    "plane": ("point",),
    "box": ("center", "half_sizes"),
    "cylinder": ("center", "axis", "radius", "half_length"),
    "sphere": ("center", "radius"),
}


def make_workpiece(spec: Mapping[str, Any] | Workpiece, key: str = "workpiece") -> Workpiece:
    """Build a workpiece from a config-like mapping (or return a :class:`Workpiece` as is).

    The mapping has ``shape`` (a :data:`WORKPIECES` name) and that shape's fields:
    ``plane``: ``point``, ``normal`` (default +z); ``box``: ``center``, ``half_sizes`` and
    either ``rotation`` (3x3) or ``rpy`` (roll, pitch, yaw [rad]; default identity);
    ``cylinder``: ``center``, ``axis``, ``radius``, ``half_length``; ``sphere``: ``center``,
    ``radius``. Lengths in metres, world frame.

    Args:
        spec: the mapping, e.g. ``{"shape": "sphere", "center": [0.5, 0, 0], "radius": 0.1}``.
        key: the key path named in error messages.

    Returns:
        The workpiece.

    Raises:
        ConfigError: an unknown shape or key, a missing key, or a non-physical value.
    """
    if isinstance(spec, Workpiece):
        return spec
    if not isinstance(spec, Mapping):
        raise ConfigError(f"{key}: expected a table with 'shape' and its fields, got {spec!r}")
    shape = spec.get("shape")
    if shape not in WORKPIECES:
        raise ConfigError(f"{key}.shape: unknown shape {shape!r}"
                          f"{did_you_mean(str(shape), WORKPIECES)} (known: "
                          f"{', '.join(WORKPIECES)})")
    allowed = _KEYS[shape]
    for name in spec:
        if name != "shape" and name not in allowed:
            raise ConfigError(f"{key}.{name}: unknown key for a {shape}"
                              f"{did_you_mean(name, allowed, prefix=key + '.')} (allowed: "
                              f"{', '.join(allowed)})")
    missing = [name for name in _REQUIRED[shape] if name not in spec]
    if missing:
        raise ConfigError(f"{key}: a {shape} needs {', '.join(missing)}")
    fields = {name: spec[name] for name in allowed if name in spec}
    try:
        if shape == "box":
            if "rotation" in fields and "rpy" in fields:
                raise ConfigError(f"{key}: give either rotation or rpy, not both")
            if "rpy" in fields:
                fields["rotation"] = rotation_from_rpy(_vector(fields.pop("rpy"), f"{key}.rpy"))
        return WORKPIECES[shape](**fields)
    except ConfigError as exc:
        message = str(exc)
        if not message.startswith(key):
            message = f"{key}: {message}"
        raise ConfigError(message) from None


def _frame_with_z(z: np.ndarray) -> np.ndarray:
    """A rotation whose third column is the unit vector ``z``."""
    x = _any_perpendicular(z)
    return np.column_stack([x, np.cross(z, x), z])


def workpiece_arrays(parts: Sequence[Workpiece]) -> dict[str, np.ndarray]:
    """The parts as arrays for a trajectory file (:func:`workpieces_from_arrays` reads them).

    Each part is a shape name, a centre, a rotation and three sizes: a plane its ``point``, the
    rotation whose z is its normal and no sizes; a box its centre, axes and half sizes; a
    cylinder its centre, the rotation whose z is its axis and ``(radius, half_length, 0)``; a
    sphere its centre, the identity and ``(radius, 0, 0)``.

    Returns:
        ``workpiece_shape`` (W,) strings, ``workpiece_center`` (W, 3) [m],
        ``workpiece_rotation`` (W, 3, 3) and ``workpiece_size`` (W, 3) [m].

    Raises:
        ConfigError: a part of another kind (e.g. an assembly: give its parts).
    """
    shapes, centers, rotations, sizes = [], [], [], []
    size: tuple[float, ...]
    for w in parts:
        if isinstance(w, Plane):
            c, R, size = w.point, _frame_with_z(np.array(w.normal)), (0.0, 0.0, 0.0)
        elif isinstance(w, Box):
            c, R, size = w.center, np.array(w.rotation), w.half_sizes
        elif isinstance(w, Cylinder):
            c, R, size = w.center, _frame_with_z(np.array(w.axis)), (w.radius, w.half_length,
                                                                      0.0)
        elif isinstance(w, Sphere):
            c, R, size = w.center, np.eye(3), (w.radius, 0.0, 0.0)
        else:
            raise ConfigError(f"workpieces: no arrays for a {type(w).__name__}")
        shapes.append(w.shape)
        centers.append(np.array(c, dtype=float))
        rotations.append(np.array(R, dtype=float))
        sizes.append(np.array(size, dtype=float))
    return {"workpiece_shape": np.array(shapes, dtype=str),
            "workpiece_center": np.array(centers).reshape(-1, 3),
            "workpiece_rotation": np.array(rotations).reshape(-1, 3, 3),
            "workpiece_size": np.array(sizes).reshape(-1, 3)}


def workpieces_from_arrays(arrays: Mapping[str, Any]) -> list[Workpiece]:
    """The parts :func:`workpiece_arrays` wrote.

    Raises:
        ConfigError: missing or inconsistent arrays, or an unknown shape.
    """
    try:
        shapes = [str(s) for s in np.asarray(arrays["workpiece_shape"]).reshape(-1)]
        centers = np.asarray(arrays["workpiece_center"], dtype=float).reshape(-1, 3)
        rotations = np.asarray(arrays["workpiece_rotation"], dtype=float).reshape(-1, 3, 3)
        sizes = np.asarray(arrays["workpiece_size"], dtype=float).reshape(-1, 3)
    except (KeyError, ValueError) as exc:
        raise ConfigError(f"workpieces: unreadable workpiece arrays ({exc})") from None
    if not len(shapes) == len(centers) == len(rotations) == len(sizes):
        raise ConfigError(f"workpieces: {len(shapes)} shapes but {len(centers)} centres, "
                          f"{len(rotations)} rotations and {len(sizes)} sizes")
    out: list[Workpiece] = []
    for shape, c, R, size in zip(shapes, centers, rotations, sizes, strict=True):
        if shape == "plane":
            out.append(Plane(tuple(c), tuple(R[:, 2])))
        elif shape == "box":
            out.append(Box(tuple(c), tuple(size), tuple(tuple(r) for r in R)))
        elif shape == "cylinder":
            out.append(Cylinder(tuple(c), tuple(R[:, 2]), float(size[0]), float(size[1])))
        elif shape == "sphere":
            out.append(Sphere(tuple(c), float(size[0])))
        else:
            raise ConfigError(f"workpieces: unknown shape {shape!r}")
    return out
