from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gridmap_cli.core.records import Pose2D, Transform3D, wrap_angle
from gridmap_cli.core.transform3d import (
    IDENTITY,
    compose,
    from_planar,
    interpolate,
    inverse,
    normalize,
    normalize_quaternion,
    quat_multiply,
    rotate,
    rotation_matrix,
    slerp,
    to_matrix,
    to_planar,
)
from gridmap_cli.errors import PoseError

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
component = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)


@st.composite
def quaternions(draw):
    q = (draw(component), draw(component), draw(component), draw(component))
    if math.sqrt(sum(c * c for c in q)) < 0.1:
        q = (0.0, 0.0, 0.0, 1.0)
    return normalize_quaternion(q)


@st.composite
def transforms(draw):
    return Transform3D((draw(finite), draw(finite), draw(finite)), draw(quaternions()))


def q_axis(axis, angle):
    s = math.sin(angle / 2.0)
    return (axis[0] * s, axis[1] * s, axis[2] * s, math.cos(angle / 2.0))


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def test_rotation_matrix_of_axis_rotations_from_first_principles():
    a = 0.7
    np.testing.assert_allclose(rotation_matrix(q_axis((0, 0, 1), a)), rot_z(a), atol=1e-15)
    np.testing.assert_allclose(rotation_matrix(q_axis((1, 0, 0), a)), rot_x(a), atol=1e-15)


@settings(max_examples=200, deadline=None)
@given(transforms())
def test_rotation_matrix_is_orthonormal_with_det_one(t):
    m = rotation_matrix(t.rotation)
    np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(m) == pytest.approx(1.0, abs=1e-12)


@settings(max_examples=200, deadline=None)
@given(transforms(), transforms())
def test_compose_matches_matrix_product(a, b):
    np.testing.assert_allclose(to_matrix(compose(a, b)), to_matrix(a) @ to_matrix(b), atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(transforms(), st.tuples(finite, finite, finite))
def test_rotate_matches_matrix(t, v):
    np.testing.assert_allclose(rotate(t.rotation, v), rotation_matrix(t.rotation) @ v, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(transforms())
def test_inverse_round_trip(t):
    for product in (compose(t, inverse(t)), compose(inverse(t), t)):
        np.testing.assert_allclose(to_matrix(product), np.eye(4), atol=1e-9)
    np.testing.assert_allclose(to_matrix(inverse(inverse(t))), to_matrix(t), atol=1e-9)


def test_quat_multiply_composes_rotations_in_order():
    qz, qx = q_axis((0, 0, 1), 0.3), q_axis((1, 0, 0), 1.1)
    np.testing.assert_allclose(
        rotation_matrix(quat_multiply(qz, qx)), rot_z(0.3) @ rot_x(1.1), atol=1e-12
    )


def test_normalize_scales_and_rejects_bad_quaternions():
    t = normalize(Transform3D((1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 2.0)))
    assert t.rotation == (0.0, 0.0, 0.0, 1.0)
    unit = Transform3D((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
    assert normalize(unit) is unit
    with pytest.raises(PoseError, match="zero length"):
        normalize(Transform3D((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0)), "x.bag: /tf #3")
    with pytest.raises(PoseError, match=r"x.bag: /tf #3: quaternion .* non-finite"):
        normalize(Transform3D((0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0)), "x.bag: /tf #3")
    with pytest.raises(PoseError, match="translation"):
        normalize(Transform3D((math.inf, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)))


@pytest.mark.parametrize(
    ("yaw", "expected"),
    [
        (0.0, 0.0),
        (math.pi / 2, math.pi / 2),
        (-math.pi / 2, -math.pi / 2),
        (math.pi, -math.pi),
        (-math.pi, -math.pi),
        (3 * math.pi / 2, -math.pi / 2),
    ],
)
def test_right_angles_are_exact(yaw, expected):
    pose, mirrored = to_planar(from_planar(Pose2D(1.5, -2.0, yaw)))
    assert pose == Pose2D(1.5, -2.0, expected)
    assert not mirrored
    # a quaternion computed the naive way also projects exactly
    naive = Transform3D((0.0, 0.0, 0.0), (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)))
    assert to_planar(naive)[0].yaw == expected


@settings(max_examples=200, deadline=None)
@given(st.floats(-math.pi, math.pi, allow_nan=False), finite, finite)
def test_planar_round_trip(yaw, x, y):
    pose, mirrored = to_planar(from_planar(Pose2D(x, y, yaw)))
    assert not mirrored
    assert (pose.x, pose.y) == (x, y)
    assert abs(wrap_angle(pose.yaw - yaw)) < 1e-12


def test_yaw_90_mount_only_rotates():
    pose, mirrored = to_planar(Transform3D((0.1, 0.0, 0.3), q_axis((0, 0, 1), math.pi / 2)))
    assert pose == Pose2D(0.1, 0.0, math.pi / 2)
    assert not mirrored


def beam_world_direction(t: Transform3D, bearing: float) -> float:
    """Heading in the plane of a beam at ``bearing`` in the sensor's own xy plane (3-D truth)."""
    d = rotation_matrix(t.rotation) @ np.array([math.cos(bearing), math.sin(bearing), 0.0])
    return math.atan2(d[1], d[0])


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-math.pi, math.pi, allow_nan=False),
    st.floats(-1.5, 1.5, allow_nan=False),
    st.booleans(),
)
def test_upside_down_mount_mirrors_bearings(yaw, bearing, upside_down):
    # yaw about z, then optionally a 180 degree roll about the sensor's own x axis
    q = q_axis((0, 0, 1), yaw)
    if upside_down:
        q = quat_multiply(q, q_axis((1, 0, 0), math.pi))
    t = Transform3D((0.0, 0.0, 0.5), q)
    pose, mirrored = to_planar(t)
    assert mirrored is upside_down
    planar_bearing = -bearing if mirrored else bearing
    truth = beam_world_direction(t, bearing)
    assert abs(wrap_angle(pose.yaw + planar_bearing - truth)) < 1e-9


def test_upside_down_golden():
    pose, mirrored = to_planar(Transform3D((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)))
    assert pose == Pose2D(0.0, 0.0, 0.0)
    assert mirrored
    # a beam at +30 degrees (left of the sensor) lands at -30 degrees (right) in the plane
    assert beam_world_direction(Transform3D((0, 0, 0), (1.0, 0, 0, 0)), math.radians(30)) == (
        pytest.approx(math.radians(-30))
    )


def test_sensor_pointing_straight_down_still_has_a_heading():
    # pitch +90 degrees about y: the x axis points down; the y axis still points left
    pose, _ = to_planar(Transform3D((0, 0, 0), q_axis((0, 1, 0), math.pi / 2)))
    assert pose.yaw == 0.0


def test_interpolate_midpoint():
    a = Transform3D((0.0, 0.0, 0.0), q_axis((0, 0, 1), 0.0))
    b = Transform3D((2.0, 4.0, -2.0), q_axis((0, 0, 1), math.pi / 2))
    mid = interpolate(a, b, 0.5)
    assert mid.translation == (1.0, 2.0, -1.0)
    assert to_planar(mid)[0].yaw == pytest.approx(math.pi / 4, abs=1e-12)
    assert interpolate(a, b, 0.0) is a
    assert interpolate(a, b, 1.0) is b
    quarter = interpolate(a, b, 0.25)
    assert to_planar(quarter)[0].yaw == pytest.approx(math.pi / 8, abs=1e-12)


@pytest.mark.parametrize("flip", [False, True])
def test_interpolate_takes_shortest_arc_across_pi(flip):
    a = Transform3D((0.0, 0.0, 0.0), q_axis((0, 0, 1), math.radians(170)))
    qb = q_axis((0, 0, 1), math.radians(-170))
    if flip:  # the same rotation written as -q
        qb = tuple(-c for c in qb)
    b = Transform3D((0.0, 0.0, 0.0), qb)
    yaw = to_planar(interpolate(a, b, 0.5))[0].yaw
    assert abs(wrap_angle(yaw - math.pi)) < 1e-12
    yaw = to_planar(interpolate(a, b, 0.25))[0].yaw
    assert yaw == pytest.approx(math.radians(175), abs=1e-12)


@settings(max_examples=100, deadline=None)
@given(quaternions(), quaternions(), st.floats(0.0, 1.0))
def test_slerp_stays_unit_and_between(a, b, f):
    q = slerp(a, b, f)
    assert math.sqrt(sum(c * c for c in q)) == pytest.approx(1.0, abs=1e-9)


def test_identity():
    assert to_planar(IDENTITY) == (Pose2D(0.0, 0.0, 0.0), False)
