"""Workpiece signed distances: closed forms, finite-difference gradients, shifts and configs."""

import math

import numpy as np
import pytest

from robot_safety.errors import ConfigError
from robot_safety.workpiece import (
    MIN_PROJECTION,
    WORKPIECES,
    Assembly,
    Box,
    Cylinder,
    Plane,
    Sphere,
    contact_axis,
    make_workpiece,
    rotation_from_rpy,
    sphere_penetration,
)

R_TILT = rotation_from_rpy((0.3, -0.5, 0.9))
SHAPES = {
    "plane": Plane((0.1, -0.2, 0.3), (0.2, -0.1, 1.0)),
    "box": Box((0.4, 0.1, 0.2), (0.15, 0.1, 0.05), R_TILT),
    "cylinder": Cylinder((0.5, 0.0, 0.1), (0.3, 1.0, 0.2), 0.08, 0.2),
    "sphere": Sphere((0.2, 0.3, -0.1), 0.12),
}


def _fd_gradient(shape, p, h=1e-7):
    return np.array([(shape.signed_distance(p + h * e).distance
                      - shape.signed_distance(p - h * e).distance) / (2 * h)
                     for e in np.eye(3)])


def _random_points(shape, rng, n=200):
    """Points around the shape, inside and outside, away from its medial axis."""
    centre = np.array(getattr(shape, "center", getattr(shape, "point", (0, 0, 0))))
    pts = centre + rng.uniform(-0.35, 0.35, size=(n, 3))
    out = []
    for p in pts:
        d, n_ = shape.signed_distance(p)
        # off the medial axis: moving along the normal changes d one for one
        if abs(shape.signed_distance(p + 1e-4 * n_).distance - d - 1e-4) < 1e-9 \
                and abs(shape.signed_distance(p - 1e-4 * n_).distance - d + 1e-4) < 1e-9:
            out.append(p)
    return out


@pytest.mark.parametrize("name", list(SHAPES))
def test_normal_is_the_unit_gradient_of_the_distance(name, rng):
    shape = SHAPES[name]
    pts = _random_points(shape, rng)
    assert len(pts) > 50
    for p in pts:
        d, n = shape.signed_distance(p)
        assert np.linalg.norm(n) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(_fd_gradient(shape, p), n, atol=2e-6)


@pytest.mark.parametrize("name", list(SHAPES))
def test_closest_point_lies_on_the_surface_along_the_normal(name, rng):
    shape = SHAPES[name]
    for p in _random_points(shape, rng, 100):
        d, n = shape.signed_distance(p)
        c = shape.closest_point(p)
        assert shape.signed_distance(c).distance == pytest.approx(0.0, abs=1e-12)
        np.testing.assert_allclose(c + d * n, p, atol=1e-12)


def test_plane_closed_form():
    plane = Plane((0.0, 0.0, 0.5), (0.0, 0.0, 2.0))
    d, n = plane.signed_distance(np.array([1.0, -3.0, 0.2]))
    assert d == pytest.approx(-0.3)
    np.testing.assert_allclose(n, [0, 0, 1])
    assert plane.normal == (0.0, 0.0, 1.0)  # normalised


def test_sphere_closed_form():
    s = Sphere((1.0, 0.0, 0.0), 0.5)
    d, n = s.signed_distance(np.array([1.0, 2.0, 0.0]))
    assert d == pytest.approx(1.5)
    np.testing.assert_allclose(n, [0, 1, 0])
    assert s.signed_distance(np.array([1.0, 0.0, 0.2])).distance == pytest.approx(-0.3)


def test_box_faces_edges_and_corners():
    box = Box((0.0, 0.0, 0.0), (1.0, 2.0, 3.0))
    # over a face: the face normal
    d, n = box.signed_distance(np.array([0.3, 0.5, 3.4]))
    assert d == pytest.approx(0.4)
    np.testing.assert_allclose(n, [0, 0, 1])
    # beside an edge (x = 1, z = 3): the normal turns about the edge
    for angle in np.linspace(0.0, math.pi / 2, 7):
        p = np.array([1.0 + 0.2 * math.cos(angle), 0.7, 3.0 + 0.2 * math.sin(angle)])
        d, n = box.signed_distance(p)
        assert d == pytest.approx(0.2)
        np.testing.assert_allclose(n, [math.cos(angle), 0.0, math.sin(angle)], atol=1e-12)
    # beyond a corner: radial from the corner
    d, n = box.signed_distance(np.array([2.0, 3.0, 4.0]))
    assert d == pytest.approx(math.sqrt(3.0))
    np.testing.assert_allclose(n, np.ones(3) / math.sqrt(3.0))
    # inside: the nearest face
    d, n = box.signed_distance(np.array([0.9, 0.0, 0.0]))
    assert d == pytest.approx(-0.1)
    np.testing.assert_allclose(n, [1, 0, 0])


def test_rotated_box_matches_the_axis_aligned_one():
    R = R_TILT
    c = np.array([0.3, -0.2, 0.5])
    aligned = Box((0, 0, 0), (0.1, 0.2, 0.3))
    rotated = Box(tuple(c), (0.1, 0.2, 0.3), R)
    for q in np.random.default_rng(3).uniform(-0.5, 0.5, size=(50, 3)):
        d0, n0 = aligned.signed_distance(q)
        d1, n1 = rotated.signed_distance(c + R @ q)
        assert d1 == pytest.approx(d0, abs=1e-12)
        np.testing.assert_allclose(n1, R @ n0, atol=1e-12)


def test_cylinder_side_caps_and_rim():
    cyl = Cylinder((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 0.5, 1.0)
    d, n = cyl.signed_distance(np.array([0.0, 0.8, 0.3]))  # beside the curved side
    assert d == pytest.approx(0.3)
    np.testing.assert_allclose(n, [0, 1, 0])
    d, n = cyl.signed_distance(np.array([0.1, 0.2, -1.25]))  # below a cap
    assert d == pytest.approx(0.25)
    np.testing.assert_allclose(n, [0, 0, -1])
    d, n = cyl.signed_distance(np.array([0.8, 0.0, 1.4]))  # beyond the rim
    assert d == pytest.approx(0.5)
    np.testing.assert_allclose(n, [0.6, 0.0, 0.8])
    d, n = cyl.signed_distance(np.array([0.0, 0.45, 0.0]))  # inside, nearest the side
    assert d == pytest.approx(-0.05)
    np.testing.assert_allclose(n, [0, 1, 0])
    d, n = cyl.signed_distance(np.array([0.0, 0.1, 0.9]))  # inside, nearest a cap
    assert d == pytest.approx(-0.1)
    np.testing.assert_allclose(n, [0, 0, 1])


def test_sphere_penetration_on_a_plane_is_the_arm_plants_penetration():
    plane = Plane((0.0, 0.0, 0.1))
    r = 0.01
    p_tcp = np.array([0.3, 0.2, 0.097])  # the sphere's lowest point, 3 mm below the surface
    pen = sphere_penetration(plane, p_tcp + r * np.array([0, 0, 1.0]), r)
    assert pen.x == pytest.approx((np.array(plane.point) - p_tcp) @ np.array(plane.normal))
    np.testing.assert_allclose(pen.normal_in_world, [0, 0, 1])


def _on_a_face(shape, n):
    """Whether the normal ``n`` is a face normal (not on an edge, rim or corner)."""
    if isinstance(shape, Box):
        return np.count_nonzero(np.abs(np.array(shape.rotation).T @ n) > 1e-12) == 1
    if isinstance(shape, Cylinder):
        return abs(abs(float(n @ np.array(shape.axis))) - 0.5) > 0.5 - 1e-12
    return True


@pytest.mark.parametrize("name", list(SHAPES))
@pytest.mark.parametrize("offset", [0.01, -0.02])
def test_shifted_moves_the_surface_outward(name, offset, rng):
    shape = SHAPES[name]
    moved = shape.shifted(offset)
    assert type(moved) is type(shape)
    checked = 0
    for p in _random_points(shape, rng, 200):
        d, n = shape.signed_distance(p)
        d_moved, n_moved = moved.signed_distance(p)
        if not (_on_a_face(shape, n) and _on_a_face(moved, n_moved)) or d < offset:
            continue  # a grown box keeps sharp edges: only faces move by exactly the offset
        assert d_moved == pytest.approx(d - offset, abs=1e-12)
        np.testing.assert_allclose(n_moved, n, atol=1e-9)
        checked += 1
    assert checked > 10


def test_shifted_sizes():
    assert Box((0, 0, 0), (1, 2, 3)).shifted(0.5).half_sizes == (1.5, 2.5, 3.5)
    cyl = Cylinder((0, 0, 0), (0, 0, 1), 0.5, 1.0).shifted(-0.1)
    assert (cyl.radius, cyl.half_length) == pytest.approx((0.4, 0.9))
    assert Plane((0, 0, 1)).shifted(0.2).point == pytest.approx((0, 0, 1.2))
    with pytest.raises(ConfigError, match="radius"):
        Sphere((0, 0, 0), 0.1).shifted(-0.2)


def test_make_workpiece_from_mappings():
    assert set(WORKPIECES) == {"plane", "box", "cylinder", "sphere"}
    box = make_workpiece({"shape": "box", "center": [0, 0, 0.1], "half_sizes": [0.1, 0.1, 0.1],
                          "rpy": [0.0, 0.0, math.pi / 2]})
    np.testing.assert_allclose(np.array(box.rotation), [[0, -1, 0], [1, 0, 0], [0, 0, 1]],
                               atol=1e-15)
    assert make_workpiece({"shape": "plane", "point": [0, 0, 0]}) == Plane((0, 0, 0))
    assert make_workpiece(box) is box


@pytest.mark.parametrize("spec, match", [
    ({"shape": "cube"}, "unknown shape 'cube'"),
    ({"shape": "box", "centre": [0, 0, 0], "half_sizes": [1, 1, 1]}, "did you mean 'w.center'"),
    ({"shape": "sphere", "center": [0, 0, 0]}, "needs radius"),
    ({"shape": "sphere", "center": [0, 0], "radius": 1.0}, "sphere.center"),
    ({"shape": "cylinder", "center": [0, 0, 0], "axis": [0, 0, 0], "radius": 1,
      "half_length": 1}, "non-zero length"),
    ({"shape": "box", "center": [0, 0, 0], "half_sizes": [1, -1, 1]}, r"half_sizes\[1\]"),
    ({"shape": "box", "center": [0, 0, 0], "half_sizes": [1, 1, 1],
      "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, -1]]}, "not a rotation"),
])
def test_make_workpiece_rejects_bad_specs(spec, match):
    with pytest.raises(ConfigError, match=match):
        make_workpiece(spec, key="w")


# a 3 mm plate on a table and a 10 mm ball in the corner between them (touching both)
TABLE = Plane((0.0, 0.0, 0.0))
PLATE = Box((0.0, 0.05, 0.0015), (0.1, 0.05, 0.0015))
CORNER = Assembly((TABLE, PLATE))
R_BALL = 0.01
C_CORNER = np.array([0.001, -0.0071, 0.0097])  # 0.3 mm into the table, 0.14 mm into the edge


def _friction_samples(normals, mu, rng, n=4000):
    """Random normal forces f_i >= 0 and friction t_i normal to n_i with |t_i| <= mu f_i."""
    out = []
    for _ in range(n):
        f = rng.uniform(0.0, 10.0, size=len(normals)) * (rng.uniform(size=len(normals)) < 0.8)
        F = np.zeros(3)
        for fi, m in zip(f, normals, strict=True):
            t = rng.normal(size=3)
            t -= (t @ m) * m
            t *= mu * fi * rng.uniform() ** 0.3 / max(np.linalg.norm(t), 1e-12)
            F += fi * m + t
        out.append((f.sum(), F))
    return out


def test_the_contact_axis_of_one_part_is_the_spheres_penetration():
    rng = np.random.default_rng(3)
    for shape in SHAPES.values():
        for p in _random_points(shape, rng, 50):
            pen = sphere_penetration(shape, p, 0.01)
            axis = contact_axis(shape, p, 0.01, lookahead=0.01, friction=1.0, ramp=0.001)
            assert axis.x == pen.x and np.array_equal(axis.normal_in_world, pen.normal_in_world)
            assert (axis.gain, axis.projection, axis.clear, axis.ahead) == (1.0, 1.0, (), None)
    # an assembly touching one part is that part's, bit for bit
    c = np.array([0.0, -0.05, 0.0097])
    axis, pen = contact_axis(CORNER, c, R_BALL), sphere_penetration(TABLE, c, R_BALL)
    assert axis.x == pen.x and np.array_equal(axis.normal_in_world, pen.normal_in_world)
    assert axis.gain == 1.0 and axis.projection == 1.0


def test_in_a_corner_the_penetration_is_the_sum_and_its_gradient_the_gain_times_the_axis():
    axis = contact_axis(CORNER, C_CORNER, R_BALL)
    xs = [R_BALL - w.signed_distance(C_CORNER).distance for w in (TABLE, PLATE)]
    assert min(xs) > 0.0 and axis.x == pytest.approx(sum(xs), abs=1e-15)
    assert 1.5 < axis.gain < 2.0  # two normals 50 deg apart
    h = 1e-8
    grad = np.array([(contact_axis(CORNER, C_CORNER + h * e, R_BALL).x
                      - contact_axis(CORNER, C_CORNER - h * e, R_BALL).x) / (2 * h)
                     for e in np.eye(3)])
    np.testing.assert_allclose(grad, -axis.gain * axis.normal_in_world, atol=1e-6)
    # the axis bisects the two normals: tangential motion leaves the sum unchanged
    n_t, n_e = (w.signed_distance(C_CORNER).normal_in_world for w in (TABLE, PLATE))
    assert n_t @ axis.normal_in_world == pytest.approx(n_e @ axis.normal_in_world, abs=1e-12)


@pytest.mark.parametrize("mu", [0.0, 0.5, 1.0])
def test_the_reading_divided_by_the_projection_bounds_the_summed_force(mu):
    """Brute force: any normal forces and any friction within the cone ``mu``."""
    rng = np.random.default_rng(int(10 * mu))
    axis = contact_axis(CORNER, C_CORNER, R_BALL, friction=mu)
    u, gamma = axis.normal_in_world, axis.projection
    normals = [w.signed_distance(C_CORNER).normal_in_world for w in (TABLE, PLATE)]
    for total, F in _friction_samples(normals, mu, rng):
        assert F @ u / gamma >= total - 1e-9
    if mu == 0.0:  # frictionless at the bisector: exact
        for total, F in _friction_samples(normals, 0.0, rng, 200):
            assert F @ u / gamma == pytest.approx(total, abs=1e-9)
    # the bound is as tight as the cone allows: some sample comes within 15 % of it
    ratios = [F @ u / gamma / total for total, F in _friction_samples(normals, mu, rng)
              if total > 1.0]
    assert min(ratios) < 1.15 and gamma >= MIN_PROJECTION


def test_a_corner_ahead_is_blended_into_the_bound_without_a_jump():
    """On the table 0.5 mm before the plate's edge: the reading along the corner's axis,
    divided by its projection, also bounds the table's force; blended by the gap it meets
    the corner's bound at contact."""
    rng = np.random.default_rng(5)
    c_near = C_CORNER + np.array([0.0, -0.0007, 0.0])
    axis = contact_axis(CORNER, c_near, R_BALL, lookahead=0.005, friction=0.5, ramp=0.001)
    assert axis.gain == 1.0 and axis.projection == 1.0 and len(axis.clear) == 1
    gap, m = axis.clear[0]
    assert gap == pytest.approx(PLATE.signed_distance(c_near).distance - R_BALL)
    u_j, gamma_j, w = axis.ahead
    assert w == pytest.approx(1.0 - gap / 0.001)
    n_t = axis.normal_in_world
    for total, F in _friction_samples([n_t], 0.5, rng):
        blended = (1.0 - w) * (F @ n_t) + w * (F @ u_j) / gamma_j
        assert blended >= total - 1e-9
    # just before and just after the plate is touched: the predicted axis and projection are
    # the corner's (the blend meets its bound)
    lo, hi = c_near.copy(), C_CORNER.copy()
    for _ in range(60):  # bisect for the touch along y
        mid = 0.5 * (lo + hi)
        if contact_axis(CORNER, mid, R_BALL).gain == 1.0:
            lo = mid
        else:
            hi = mid
    before = contact_axis(CORNER, lo, R_BALL, 0.005, 0.5, 0.001)
    after = contact_axis(CORNER, hi + np.array([0.0, 1e-9, 0.0]), R_BALL, 0.005, 0.5, 0.001)
    assert after.gain > 1.5 and before.ahead[2] == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(before.ahead[0], after.normal_in_world, atol=1e-6)
    assert before.ahead[1] == pytest.approx(after.projection, abs=1e-6)
    # nothing ahead out of contact, or beyond the ramp
    assert contact_axis(CORNER, c_near + np.array([0, 0, 0.001]), R_BALL, 0.005, 0.5,
                        0.001).ahead is None
    assert contact_axis(CORNER, c_near, R_BALL, 0.005, 0.5, 0.0001).ahead is None
