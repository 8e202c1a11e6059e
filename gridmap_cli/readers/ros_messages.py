"""Decoded ROS messages to gridmap records, and the one entry point for every message type.

The container readers decode messages with rosbags' typestore (ROS 1 and ROS 2 CDR) or
``json`` (Foxglove JSON channels) and hand them to :func:`convert` with
their topic and a ``where`` string. The converters read only attributes (or keys), so any
object with the ROS field names works. Foxglove messages: :mod:`.foxglove_messages`.

* ``sensor_msgs/LaserScan`` -> one :class:`Scan`; beam ``i`` is at
  ``angle_min + i * angle_increment`` (beam count and ``angle_min`` may vary per message);
  ``range_min``/``range_max`` come from the message; the stamp is ``header.stamp``.
* ``nav_msgs/Odometry`` -> :class:`PoseStamped` (``header.frame_id`` -> ``child_frame_id``);
  ``geometry_msgs/PoseStamped`` and ``PoseWithCovarianceStamped`` -> :class:`PoseStamped`
  with ``child_frame=''``.
* ``tf2_msgs/TFMessage`` (and ROS 1 ``tf/tfMessage``) -> one :class:`TransformStamped` per
  transform, ``static`` when the topic is a ``tf_static`` topic. Frame names are kept as
  recorded (leading ``/`` included).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.records import LogEvent, PoseStamped, Scan, Transform3D, TransformStamped
from gridmap_cli.errors import InputError
from gridmap_cli.readers import foxglove_messages as fox
from gridmap_cli.readers import message_types as mt

_CONVERSION_ERRORS = (AttributeError, KeyError, TypeError, ValueError, IndexError)


def _stamp_ns(stamp: Any) -> int:
    """Return a ``builtin_interfaces/Time`` (``sec``, ``nanosec``) as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _transform3d(translation: Any, rotation: Any) -> Transform3D:
    return Transform3D(
        (float(translation.x), float(translation.y), float(translation.z)),
        (float(rotation.x), float(rotation.y), float(rotation.z), float(rotation.w)),
    )


@functools.lru_cache(maxsize=64)
def beam_angles(angle_min: float, angle_increment: float, count: int) -> NDArray[np.float64]:
    """Bearings ``angle_min + i * angle_increment``, shared read-only by scans alike."""
    angles = angle_min + np.arange(count, dtype=np.float64) * angle_increment
    angles.flags.writeable = False
    return angles


def laser_scan_to_scan(msg: Any, topic: str, where: str) -> list[LogEvent]:
    """Convert a ``sensor_msgs/LaserScan`` to a :class:`Scan`."""
    ranges = np.array(msg.ranges, dtype=np.float64)
    angle_min, increment = float(msg.angle_min), float(msg.angle_increment)
    if not math.isfinite(angle_min + increment):  # a damaged message: no bearing is known
        raise ValueError(f"beam angles not finite (angle_min {angle_min}, "
                         f"angle_increment {increment})")
    angles = beam_angles(angle_min, increment, ranges.size)
    return [
        Scan(
            stamp_ns=_stamp_ns(msg.header.stamp),
            angles=angles,
            ranges=ranges,
            range_min=float(msg.range_min),
            range_max=float(msg.range_max),
            frame_id=str(msg.header.frame_id),
            topic=topic,
            where=where,
        )
    ]


def _pose_event(msg: Any, pose: Any, child_frame: str, topic: str, where: str) -> list[LogEvent]:
    """A :class:`PoseStamped` of a stamped message's ``pose`` (position + orientation)."""
    return [
        PoseStamped(
            stamp_ns=_stamp_ns(msg.header.stamp),
            frame_id=str(msg.header.frame_id),
            child_frame=child_frame,
            transform=_transform3d(pose.position, pose.orientation),
            topic=topic,
            where=where,
        )
    ]


def odometry_to_pose(msg: Any, topic: str, where: str) -> list[LogEvent]:
    """Convert a ``nav_msgs/Odometry`` to a :class:`PoseStamped` (frame -> child_frame_id)."""
    return _pose_event(msg, msg.pose.pose, str(msg.child_frame_id), topic, where)


def pose_stamped_to_pose(msg: Any, topic: str, where: str) -> list[LogEvent]:
    """Convert a ``geometry_msgs/PoseStamped`` to a :class:`PoseStamped` (child '')."""
    return _pose_event(msg, msg.pose, "", topic, where)


def pose_cov_stamped_to_pose(msg: Any, topic: str, where: str) -> list[LogEvent]:
    """Convert a ``geometry_msgs/PoseWithCovarianceStamped`` to a :class:`PoseStamped`."""
    return _pose_event(msg, msg.pose.pose, "", topic, where)


def tf_message_to_transforms(msg: Any, topic: str, where: str) -> list[LogEvent]:
    """Convert a ``tf2_msgs/TFMessage`` to one :class:`TransformStamped` per transform."""
    static = mt.is_static_topic(topic)
    return [
        TransformStamped(
            stamp_ns=_stamp_ns(item.header.stamp),
            parent=str(item.header.frame_id),
            child=str(item.child_frame_id),
            transform=_transform3d(item.transform.translation, item.transform.rotation),
            static=static,
            where=f"{where} transform {index}" if len(msg.transforms) > 1 else where,
        )
        for index, item in enumerate(msg.transforms, start=1)
    ]


Converter = Callable[[Any, str, str], list[LogEvent]]

CONVERTERS: dict[str, Converter] = {
    mt.LASER_SCAN: laser_scan_to_scan,
    mt.ODOMETRY: odometry_to_pose,
    mt.POSE_STAMPED: pose_stamped_to_pose,
    mt.POSE_COV_STAMPED: pose_cov_stamped_to_pose,
    mt.TF_MESSAGE: tf_message_to_transforms,
    mt.TF1_MESSAGE: tf_message_to_transforms,
    mt.FOX_SCAN: fox.fox_laser_scan,
    mt.FOX_TRANSFORM: fox.fox_frame_transform,
    mt.FOX_TRANSFORMS: fox.fox_frame_transforms,
    mt.FOX_POSE: fox.fox_pose_in_frame,
    mt.FOX_POSES: fox.fox_poses_in_frame,
}


class Converted(NamedTuple):
    """A message a container's raw converter already turned into records.

    See :data:`~gridmap_cli.readers.container.RawConverter`; :func:`convert` passes them on.
    """

    records: list[LogEvent]


def convert(msgtype: str, msg: Any, topic: str, where: str) -> list[LogEvent]:
    """Convert one decoded message of (normalized) ``msgtype`` to records.

    A :class:`Converted` message's records are taken as they are (their transforms checked).

    Raises:
        InputError: the message lacks a field or holds a value of the wrong kind.
    """
    if type(msg) is Converted:
        records = msg.records
    else:
        try:
            converter = CONVERTERS[msgtype]
        except KeyError:
            raise InputError(f"{where}: no conversion for message type {msgtype}") from None
        try:
            records = converter(msg, topic, where)
        except _CONVERSION_ERRORS as err:
            detail = f"missing field {err}" if isinstance(err, KeyError) else str(err)
            raise InputError(f"{where}: malformed {msgtype} message: {detail}") from err
    for record in records:
        if isinstance(record, (TransformStamped, PoseStamped)):
            _check_transform(record.transform, f"{where}: {msgtype}")
    return records


def refused_pose(values: tuple[float, ...]) -> bool:
    """Whether :func:`convert` refuses a transform ``(tx, ty, tz, qx, qy, qz, qw)``.

    The raw converters ask it of each transform they decode and decline the message when
    it says so (the library then decodes it and :func:`convert` words the error), so
    their records need no second check.
    """
    tx, ty, tz, qx, qy, qz, qw = values
    return not math.isfinite(tx + ty + tz + qx + qy + qz + qw) or (
        qx * qx + qy * qy + qz * qz + qw * qw < 1e-12)


def _check_transform(transform: Transform3D, where: str) -> None:
    """Refuse a non-finite translation or a quaternion that is not a rotation.

    Raised here, at the reader edge, such a message is a bad record like any other:
    ``--skip-bad`` counts and skips it instead of the whole build stopping in the TF tree.
    """
    (tx, ty, tz), (qx, qy, qz, qw) = transform.translation, transform.rotation
    # One sum per message (this runs for every TF sample): NaN and inf propagate into it.
    if not math.isfinite(tx + ty + tz + qx + qy + qz + qw):
        raise InputError(f"{where}: non-finite transform {transform}")
    if qx * qx + qy * qy + qz * qz + qw * qw < 1e-12:
        raise InputError(f"{where}: quaternion {transform.rotation} is zero, not a rotation")
