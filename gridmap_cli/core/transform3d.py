"""Rigid 3-D transform math on :class:`~gridmap_cli.core.records.Transform3D`.

A :class:`Transform3D` ``T`` is the pose of a child frame in a parent frame: a point ``p``
given in the child frame is ``R(q) p + t`` in the parent frame. Quaternions are stored
``(x, y, z, w)`` as in ROS messages. Composition reads like frames chain:
``compose(T_map_odom, T_odom_base)`` is ``T_map_base``.

The planar projection :func:`to_planar` is what turns a 3-D sensor pose into the 2-D pose
the grid uses: the heading is the yaw of the sensor's x axis projected onto the ground
plane, and a sensor whose z axis points down (mounted upside down, 180 degree roll) is
reported as ``mirrored``: its counter-clockwise bearings run clockwise in the map, so the
caller negates them. A sensor yawed by 90 degrees is only rotated, never mirrored.

Pure: numbers in, numbers out (``math`` and ``numpy`` only).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.records import Pose2D, Transform3D, wrap_angle
from gridmap_cli.errors import PoseError

Quaternion = tuple[float, float, float, float]
Vector3 = tuple[float, float, float]

IDENTITY = Transform3D((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))

# Below this the norm of a quaternion is treated as zero (no rotation can be recovered).
_MIN_QUAT_NORM = 1e-9
# A projected yaw within this of a multiple of pi/2 is snapped onto it exactly.
_SNAP = 1e-12


def normalize_quaternion(q: Quaternion, where: str = "") -> Quaternion:
    """Return ``q`` scaled to unit length.

    Args:
        q: quaternion ``(x, y, z, w)``.
        where: where the quaternion came from, for the error message.

    Raises:
        PoseError: a component is NaN or infinite, or the quaternion is (nearly) zero.
    """
    x, y, z, w = q
    # One sum first (this runs for every TF sample): NaN and inf propagate into it.
    if not math.isfinite(x + y + z + w) and not all(math.isfinite(c) for c in q):
        raise PoseError(f"{_prefix(where)}quaternion {tuple(q)} has non-finite components")
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if norm < _MIN_QUAT_NORM:
        raise PoseError(
            f"{_prefix(where)}quaternion {tuple(q)} has zero length: it describes no rotation "
            "(the identity is (0, 0, 0, 1))"
        )
    if norm == 1.0:
        return (float(x), float(y), float(z), float(w))
    return (x / norm, y / norm, z / norm, w / norm)


def _prefix(where: str) -> str:
    return f"{where}: " if where else ""


def normalize(t: Transform3D, where: str = "") -> Transform3D:
    """Return ``t`` with a unit quaternion; reject non-finite values.

    Raises:
        PoseError: non-finite translation, or a non-finite or zero quaternion.
    """
    tx, ty, tz = t.translation
    if not math.isfinite(tx + ty + tz) and not all(math.isfinite(c) for c in t.translation):
        raise PoseError(
            f"{_prefix(where)}translation {tuple(t.translation)} has non-finite components"
        )
    q = normalize_quaternion(t.rotation, where)
    if q == t.rotation:
        return t
    return Transform3D(t.translation, q)


def quat_multiply(a: Quaternion, b: Quaternion) -> Quaternion:
    """Return the Hamilton product ``a * b`` (rotate by ``b`` first, then by ``a``)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def quat_conjugate(q: Quaternion) -> Quaternion:
    """Return the conjugate (the inverse of a unit quaternion)."""
    return (-q[0], -q[1], -q[2], q[3])


def rotate(q: Quaternion, v: Vector3) -> Vector3:
    """Rotate vector ``v`` by unit quaternion ``q``."""
    x, y, z, w = q
    vx, vy, vz = v
    # t = 2 * cross(q.xyz, v); v' = v + w * t + cross(q.xyz, t)
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


def rotation_matrix(q: Quaternion) -> NDArray[np.float64]:
    """Return the 3x3 rotation matrix of unit quaternion ``q``."""
    x, y, z, w = q
    return np.array(
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
            [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
            [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
        ]
    )


def to_matrix(t: Transform3D) -> NDArray[np.float64]:
    """Return the 4x4 homogeneous matrix of ``t`` (quaternion assumed unit)."""
    m = np.eye(4)
    m[:3, :3] = rotation_matrix(t.rotation)
    m[:3, 3] = t.translation
    return m


def compose(a: Transform3D, b: Transform3D) -> Transform3D:
    """Return ``a ∘ b``: with ``a`` = parent->mid and ``b`` = mid->child, parent->child."""
    rx, ry, rz = rotate(a.rotation, b.translation)
    ax, ay, az = a.translation
    return Transform3D((ax + rx, ay + ry, az + rz), quat_multiply(a.rotation, b.rotation))


def inverse(t: Transform3D) -> Transform3D:
    """Return the transform that undoes ``t`` (composed with ``t``, the identity)."""
    qi = quat_conjugate(t.rotation)
    x, y, z = rotate(qi, t.translation)
    return Transform3D((-x, -y, -z), qi)


def slerp(a: Quaternion, b: Quaternion, fraction: float) -> Quaternion:
    """Spherical linear interpolation of unit quaternions along the shortest arc."""
    dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
    if dot < 0.0:  # q and -q are the same rotation: take the shorter way round
        b = (-b[0], -b[1], -b[2], -b[3])
        dot = -dot
    if dot > 0.9995:  # nearly parallel: lerp + normalise is exact enough and stable
        q0, q1, q2, q3 = (a[0] + fraction * (b[0] - a[0]), a[1] + fraction * (b[1] - a[1]),
                          a[2] + fraction * (b[2] - a[2]), a[3] + fraction * (b[3] - a[3]))
        norm = math.sqrt(sum((q0 * q0, q1 * q1, q2 * q2, q3 * q3)))  # sum(): as it always was
        return (q0 / norm, q1 / norm, q2 / norm, q3 / norm)
    theta = math.acos(min(1.0, dot))
    sin_theta = math.sin(theta)
    wa = math.sin((1.0 - fraction) * theta) / sin_theta
    wb = math.sin(fraction * theta) / sin_theta
    return (
        wa * a[0] + wb * b[0],
        wa * a[1] + wb * b[1],
        wa * a[2] + wb * b[2],
        wa * a[3] + wb * b[3],
    )


def interpolate(a: Transform3D, b: Transform3D, fraction: float) -> Transform3D:
    """Interpolate between two transforms: linear translation, slerp rotation (shortest arc).

    ``fraction`` 0 gives ``a``, 1 gives ``b`` (returned as is at the ends).
    """
    if fraction <= 0.0:
        return a
    if fraction >= 1.0:
        return b
    ta, tb = a.translation, b.translation
    translation = (
        ta[0] + fraction * (tb[0] - ta[0]),
        ta[1] + fraction * (tb[1] - ta[1]),
        ta[2] + fraction * (tb[2] - ta[2]),
    )
    return Transform3D(translation, slerp(a.rotation, b.rotation, fraction))


def yaw_quaternion(yaw: float) -> Quaternion:
    """Return the quaternion of a rotation by ``yaw`` about z (exact at right angles)."""
    quarter = round(yaw / (math.pi / 2.0))
    if abs(yaw - quarter * math.pi / 2.0) < _SNAP:
        s2 = math.sqrt(0.5)
        # (sin(yaw/2), cos(yaw/2)) for 0, 90, 180 and 270 (= -90) degrees, with w >= 0
        s, c = ((0.0, 1.0), (s2, s2), (1.0, 0.0), (-s2, s2))[quarter % 4]
        return (0.0, 0.0, s, c)
    half = 0.5 * yaw
    return (0.0, 0.0, math.sin(half), math.cos(half))


def from_planar(pose: Pose2D) -> Transform3D:
    """Return the 3-D transform of a planar pose (z = 0, rotation about z)."""
    return Transform3D((float(pose.x), float(pose.y), 0.0), yaw_quaternion(pose.yaw))


def _snap_yaw(yaw: float) -> float:
    quarter = round(yaw / (math.pi / 2.0))
    if abs(yaw - quarter * math.pi / 2.0) < _SNAP:
        return wrap_angle(quarter * (math.pi / 2.0))
    return wrap_angle(yaw)


def to_planar(t: Transform3D) -> tuple[Pose2D, bool]:
    """Project a 3-D frame pose onto the ground plane.

    Returns:
        ``(pose, mirrored)``: ``pose`` has the frame's x, y and the yaw of its x axis
        projected onto the plane (snapped exactly onto multiples of 90 degrees when within
        1e-12 rad); ``mirrored`` is True when the frame's z axis points down (an upside-down
        sensor: bearings measured counter-clockwise about its z axis run clockwise in the
        plane, so the caller negates them).

    A frame whose x axis is vertical (a sensor pitched straight up or down) has no
    projected heading; the heading then comes from its projected y axis (90 degrees left
    of the heading when upright, right when mirrored) instead of failing.
    """
    # The entries of rotation_matrix() that are needed, computed alike (no array: this
    # runs twice per scan).
    x, y, z, w = t.rotation
    mirrored = 1.0 - 2.0 * (x * x + y * y) < 0.0
    xx, xy = 1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + z * w)
    if math.hypot(xx, xy) > 1e-9:
        yaw = math.atan2(xy, xx)
    else:
        yx, yy = 2.0 * (x * y - z * w), 1.0 - 2.0 * (x * x + z * z)
        # y axis = heading + 90 degrees (upright) or heading - 90 degrees (mirrored)
        yaw = math.atan2(yy, yx) + (math.pi / 2.0 if mirrored else -math.pi / 2.0)
    return Pose2D(float(t.translation[0]), float(t.translation[1]), _snap_yaw(yaw)), mirrored
