"""Decoded ROS and Foxglove messages to gridmap records, shared by the bag and MCAP readers.

The readers decode messages with rosbags' typestore (ROS 1 and ROS 2 CDR) or ``json``
(Foxglove JSON channels) and hand them here with their topic and a ``where`` string. The
converters read only attributes (or keys), so any object with the ROS field names works.

Conventions:

* ``sensor_msgs/LaserScan`` -> one :class:`Scan`; beam ``i`` is at
  ``angle_min + i * angle_increment`` (beam count and ``angle_min`` may vary per message);
  ``range_min``/``range_max`` come from the message; the stamp is ``header.stamp``.
* ``nav_msgs/Odometry`` -> :class:`PoseStamped` (``header.frame_id`` -> ``child_frame_id``);
  ``geometry_msgs/PoseStamped`` and ``PoseWithCovarianceStamped`` -> :class:`PoseStamped`
  with ``child_frame=''``.
* ``tf2_msgs/TFMessage`` (and ROS 1 ``tf/tfMessage``) -> one :class:`TransformStamped` per
  transform, ``static`` when the topic is a ``tf_static`` topic. Frame names are kept as
  recorded (leading ``/`` included).
* ``foxglove.LaserScan`` carries the pose of the scan origin *in its* ``frame_id``. When that
  pose is the identity the Scan is simply measured in ``frame_id``. Otherwise the converter
  emits, just before the Scan, a non-static :class:`TransformStamped` at the scan's stamp from
  ``frame_id`` to a synthetic frame ``"<frame_id>/scan_origin:<topic>"`` and the Scan names
  that synthetic frame. This works whatever ``frame_id`` is: a sensor frame (the chain goes on
  through TF) or the fixed frame itself (the transform *is* the sensor pose). ``Scan.pose``
  stays ``None``: the reader cannot know which frame is the fixed one. Beams are spread evenly
  from ``start_angle`` to ``end_angle`` inclusive; range limits are unknown (0, inf).
* ``foxglove.FrameTransform(s)`` -> :class:`TransformStamped` (static on ``tf_static``
  topics); ``foxglove.PoseInFrame`` -> :class:`PoseStamped`; ``foxglove.PosesInFrame`` is a
  path, not a pose sample: only a one-pose message is converted, others raise.

This module also holds the topic choice shared by the readers (:func:`select_topics`) and
the rosbags typestore helper (:func:`build_typestore`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.records import LogEvent, PoseStamped, Scan, Transform3D, TransformStamped
from gridmap_cli.errors import InputError
from gridmap_cli.readers.base import ReaderBase, ReadOptions

LASER_SCAN = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
TF1_MESSAGE = "tf/msg/tfMessage"
FOX_SCAN = "foxglove.LaserScan"
FOX_TRANSFORM = "foxglove.FrameTransform"
FOX_TRANSFORMS = "foxglove.FrameTransforms"
FOX_POSE = "foxglove.PoseInFrame"
FOX_POSES = "foxglove.PosesInFrame"

SCAN_TYPES = frozenset({LASER_SCAN, FOX_SCAN})
ODOM_TYPES = frozenset({ODOMETRY})
POSE_TYPES = frozenset({ODOMETRY, POSE_STAMPED, POSE_COV_STAMPED, FOX_POSE, FOX_POSES})
TF_TYPES = frozenset({TF_MESSAGE, TF1_MESSAGE, FOX_TRANSFORM, FOX_TRANSFORMS})

#: Message types whose definitions the readers must be able to decode (all ROS ones).
ROS_TYPES = frozenset({LASER_SCAN, ODOMETRY, POSE_STAMPED, POSE_COV_STAMPED, TF_MESSAGE,
                       TF1_MESSAGE})

#: What ``describe()`` says when a log holds no TF and no odometry.
NO_POSE_HINT = "none in the log (use a trajectory or --pose-source fixed)"

_CONVERSION_ERRORS = (AttributeError, KeyError, TypeError, ValueError, IndexError)


def normalize_msgtype(name: str) -> str:
    """Return a ROS type name in ROS 2 form (``pkg/msg/Name``); other names unchanged."""
    if "/" in name:
        parts = name.split("/")
        if len(parts) == 2:
            return f"{parts[0]}/msg/{parts[1]}"
    return name


def is_static_topic(topic: str) -> bool:
    """Whether transforms on ``topic`` are static (``/tf_static`` and namespaced variants)."""
    return topic.rstrip("/").endswith("tf_static")


# --------------------------------------------------------------------------------------------
# ROS messages (rosbags-decoded objects)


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
    angles = beam_angles(float(msg.angle_min), float(msg.angle_increment), ranges.size)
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
    static = is_static_topic(topic)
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


# --------------------------------------------------------------------------------------------
# Foxglove JSON messages (dicts)


def _fox_stamp_ns(value: Any) -> int:
    """Return a Foxglove ``timestamp`` (``{"sec", "nsec"}``) as integer nanoseconds."""
    if isinstance(value, dict):
        return int(value["sec"]) * 1_000_000_000 + int(value.get("nsec", 0))
    raise TypeError(f"timestamp must be an object with sec and nsec, got {value!r}")


def _fox_vec(value: Any) -> tuple[float, float, float]:
    value = value or {}
    return (float(value.get("x", 0.0)), float(value.get("y", 0.0)), float(value.get("z", 0.0)))


def _fox_quat(value: Any) -> tuple[float, float, float, float]:
    if value is None:
        return (0.0, 0.0, 0.0, 1.0)
    return (
        float(value.get("x", 0.0)),
        float(value.get("y", 0.0)),
        float(value.get("z", 0.0)),
        float(value.get("w", 1.0)),
    )


def _fox_pose(value: Any) -> Transform3D:
    value = value or {}
    return Transform3D(_fox_vec(value.get("position")), _fox_quat(value.get("orientation")))


def _is_identity(transform: Transform3D) -> bool:
    x, y, z, w = transform.rotation
    return transform.translation == (0.0, 0.0, 0.0) and x == y == z == 0.0 and abs(w) == 1.0


def scan_origin_frame(frame_id: str, topic: str) -> str:
    """The synthetic frame a Foxglove LaserScan with a non-identity pose is measured in."""
    return f"{frame_id}/scan_origin:{topic.lstrip('/')}"


def fox_laser_scan(msg: Any, topic: str, where: str) -> list[LogEvent]:
    """Convert a ``foxglove.LaserScan`` (see the module docstring for its pose)."""
    stamp = _fox_stamp_ns(msg["timestamp"])
    frame_id = str(msg["frame_id"])
    ranges = np.array(msg["ranges"], dtype=np.float64).reshape(-1)
    start, end = float(msg["start_angle"]), float(msg["end_angle"])
    count = ranges.size
    step = (end - start) / (count - 1) if count > 1 else 0.0
    angles = start + np.arange(count, dtype=np.float64) * step
    origin = _fox_pose(msg.get("pose"))
    events: list[LogEvent] = []
    scan_frame = frame_id
    if not _is_identity(origin):
        scan_frame = scan_origin_frame(frame_id, topic)
        events.append(TransformStamped(stamp, frame_id, scan_frame, origin, False, where))
    events.append(
        Scan(stamp_ns=stamp, angles=angles, ranges=ranges, frame_id=scan_frame, topic=topic,
             where=where)
    )
    return events


def _fox_one_transform(item: Any, static: bool, where: str) -> TransformStamped:
    return TransformStamped(
        stamp_ns=_fox_stamp_ns(item["timestamp"]),
        parent=str(item["parent_frame_id"]),
        child=str(item["child_frame_id"]),
        transform=Transform3D(_fox_vec(item.get("translation")), _fox_quat(item.get("rotation"))),
        static=static,
        where=where,
    )


def fox_frame_transform(msg: Any, topic: str, where: str) -> list[LogEvent]:
    """Convert a ``foxglove.FrameTransform``."""
    return [_fox_one_transform(msg, is_static_topic(topic), where)]


def fox_frame_transforms(msg: Any, topic: str, where: str) -> list[LogEvent]:
    """Convert a ``foxglove.FrameTransforms`` (one record per transform)."""
    static = is_static_topic(topic)
    items = msg["transforms"]
    return [
        _fox_one_transform(item, static, f"{where} transform {i}" if len(items) > 1 else where)
        for i, item in enumerate(items, start=1)
    ]


def fox_pose_in_frame(msg: Any, topic: str, where: str) -> list[LogEvent]:
    """Convert a ``foxglove.PoseInFrame`` to a :class:`PoseStamped` (child '')."""
    return [
        PoseStamped(_fox_stamp_ns(msg["timestamp"]), str(msg["frame_id"]), "",
                    _fox_pose(msg["pose"]), topic, where)
    ]


def fox_poses_in_frame(msg: Any, topic: str, where: str) -> list[LogEvent]:
    """Convert a one-pose ``foxglove.PosesInFrame``; a multi-pose one is a path: refused."""
    poses = msg["poses"]
    if len(poses) != 1:
        raise ValueError(
            f"foxglove.PosesInFrame holds {len(poses)} poses (a path); only one-pose messages "
            "can serve as pose samples"
        )
    return [
        PoseStamped(_fox_stamp_ns(msg["timestamp"]), str(msg["frame_id"]), "",
                    _fox_pose(poses[0]), topic, where)
    ]


Converter = Callable[[Any, str, str], list[LogEvent]]

CONVERTERS: dict[str, Converter] = {
    LASER_SCAN: laser_scan_to_scan,
    ODOMETRY: odometry_to_pose,
    POSE_STAMPED: pose_stamped_to_pose,
    POSE_COV_STAMPED: pose_cov_stamped_to_pose,
    TF_MESSAGE: tf_message_to_transforms,
    TF1_MESSAGE: tf_message_to_transforms,
    FOX_SCAN: fox_laser_scan,
    FOX_TRANSFORM: fox_frame_transform,
    FOX_TRANSFORMS: fox_frame_transforms,
    FOX_POSE: fox_pose_in_frame,
    FOX_POSES: fox_poses_in_frame,
}


def convert(msgtype: str, msg: Any, topic: str, where: str) -> list[LogEvent]:
    """Convert one decoded message of (normalized) ``msgtype`` to records.

    Raises:
        InputError: the message lacks a field or holds a value of the wrong kind.
    """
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


def records(
    reader: ReaderBase, messages: Iterable[tuple[str, str, Any, str]]
) -> Iterator[LogEvent]:
    """Convert decoded ``(topic, msgtype, msg, where)`` to records, in order.

    A message that does not convert is a bad record: raised, or counted with
    ``--skip-bad`` (:meth:`~gridmap_cli.readers.base.ReaderBase.skip_or_raise`).
    """
    for topic, msgtype, msg, where in messages:
        try:
            converted = convert(msgtype, msg, topic, where)
        except InputError as err:
            reader.skip_or_raise(err)
            continue
        reader.stats.records += len(converted)
        yield from converted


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


# --------------------------------------------------------------------------------------------
# Topic choice


@dataclass
class TopicPlan:
    """Which topics a reader decodes, and what it noted while choosing them."""

    scan_topics: list[str]
    tf_topics: list[str]
    pose_topics: list[str]
    notes: list[str] = field(default_factory=list)

    @property
    def all_topics(self) -> list[str]:
        """Every topic to decode."""
        return [*self.scan_topics, *self.tf_topics, *self.pose_topics]


def _listing(topics: Iterable[str]) -> str:
    names = sorted(topics)
    return ", ".join(names) if names else "none"


def scan_topics_of(types: dict[str, str]) -> list[str]:
    """The topics (sorted) of a ``topic -> normalized type`` map that carry laser scans."""
    return sorted(t for t, m in types.items() if m in SCAN_TYPES)


def odom_topics_of(types: dict[str, str]) -> list[str]:
    """The odometry topics (sorted)."""
    return sorted(t for t, m in types.items() if m in ODOM_TYPES)


def pose_topics_of(types: dict[str, str]) -> list[str]:
    """The odometry and pose topics (sorted)."""
    return sorted(t for t, m in types.items() if m in POSE_TYPES)


def auto_pose_topic(types: dict[str, str]) -> str | None:
    """The pose topic used when none is asked for: the only Odometry topic, else none."""
    odoms = odom_topics_of(types)
    return odoms[0] if len(odoms) == 1 else None


def select_topics(label: str, types: dict[str, str], options: ReadOptions) -> TopicPlan:
    """Choose the topics to decode from ``types`` (topic -> normalized message type).

    Scans: the topics given in ``options.scan_topics``, else the only scan topic. TF topics
    always. Pose topics: ``options.odom_topic``, else the only Odometry topic, and only when
    the pose source may use them (``auto``/``odom``, or a topic was asked for).

    Raises:
        InputError: no scan topic, several without a choice, or a requested topic missing
            or of the wrong type.
    """
    present_scans = scan_topics_of(types)
    if options.scan_topics:
        scans = []
        for topic in options.scan_topics:
            if topic not in types:
                raise InputError(
                    f"{label}: scan topic {topic} is not in the log; "
                    f"scan topics present: {_listing(present_scans)}"
                )
            if types[topic] not in SCAN_TYPES:
                raise InputError(
                    f"{label}: topic {topic} is {types[topic]}, not a laser scan; "
                    f"scan topics present: {_listing(present_scans)}"
                )
            if topic not in scans:
                scans.append(topic)
    elif not present_scans:
        raise InputError(
            f"{label}: no LaserScan topic in the log; topics: "
            f"{_listing(f'{t} ({m})' for t, m in types.items())}"
        )
    elif len(present_scans) > 1:
        raise InputError(
            f"{label}: several laser scan topics ({_listing(present_scans)}); "
            "choose with --scan-topic (it may be given several times)"
        )
    else:
        scans = present_scans

    tf_topics = sorted(t for t, m in types.items() if m in TF_TYPES)
    notes: list[str] = []
    pose_topics: list[str] = []
    if options.odom_topic:
        topic = options.odom_topic
        if topic not in types:
            raise InputError(
                f"{label}: pose topic {topic} is not in the log; odometry/pose topics "
                f"present: {_listing(pose_topics_of(types))}"
            )
        if types[topic] not in POSE_TYPES:
            raise InputError(
                f"{label}: topic {topic} is {types[topic]}, not an odometry or pose message; "
                f"odometry/pose topics present: {_listing(pose_topics_of(types))}"
            )
        pose_topics = [topic]
    elif options.pose_source in ("auto", "odom"):
        auto = auto_pose_topic(types)
        if auto is not None:
            pose_topics = [auto]
        elif len(odoms := odom_topics_of(types)) > 1:
            notes.append(
                f"several odometry topics ({_listing(odoms)}); none used, choose with "
                "--odom-topic"
            )
    return TopicPlan(scans, tf_topics, pose_topics, notes)


# --------------------------------------------------------------------------------------------
# rosbags typestore


def default_store_name(ros_distro: str | None) -> str:
    """The rosbags ``Stores`` member name for a ROS 2 distro (Humble when unknown)."""
    distro = (ros_distro or "").strip().lower()
    known = {"foxy", "galactic", "humble", "iron", "jazzy", "kilted", "dashing", "eloquent"}
    return f"ROS2_{distro.upper()}" if distro in known else "ROS2_HUMBLE"


def build_typestore(
    label: str,
    definitions: Sequence[tuple[str, str, str]],
    needed: Iterable[str],
    ros_distro: str | None = None,
) -> Any:
    """Return a rosbags typestore able to decode the ``needed`` message types.

    Args:
        label: file name for error messages.
        definitions: ``(msgtype, format, text)`` of the embedded definitions, format ``"msg"``
            or ``"idl"`` (ROS 1 connection definitions are ``"msg"``).
        needed: normalized message types that will be decoded; those without an embedded
            definition come from rosbags' built-in store of ``ros_distro`` (Humble default).
        ros_distro: the distro the log names, if any.

    Raises:
        InputError: an embedded definition cannot be parsed, or a needed type is unknown.
    """
    key = (tuple(definitions), frozenset(needed), ros_distro)
    store = _TYPESTORES.get(key)
    if store is None:
        # Registering types generates code (about 0.1 s a type set): do it once a process.
        store = _TYPESTORES[key] = _build_typestore(label, definitions, needed, ros_distro)
    return store


_TYPESTORES: dict[tuple[Any, ...], Any] = {}


def _build_typestore(
    label: str,
    definitions: Sequence[tuple[str, str, str]],
    needed: Iterable[str],
    ros_distro: str | None,
) -> Any:
    from rosbags.typesys import (
        Stores,
        TypesysError,
        get_types_from_idl,
        get_types_from_msg,
        get_typestore,
    )

    needed_set = set(needed)
    typs: dict[str, Any] = {}
    embedded: set[str] = set()
    for msgtype, fmt, text in definitions:
        if msgtype not in needed_set or msgtype in embedded or not text.strip():
            continue
        try:
            if fmt == "idl":
                sep = "=" * 80 + "\n"
                if text.startswith(f"{sep}IDL: "):
                    for part in text.split(sep)[1:]:
                        _, idl = part.split("\n", 1)
                        typs.update(get_types_from_idl(idl))
                else:
                    typs.update(get_types_from_idl(text))
            else:
                typs.update(get_types_from_msg(text, msgtype))
        except (TypesysError, ValueError, KeyError, AssertionError) as err:
            raise InputError(
                f"{label}: the embedded message definition of {msgtype} cannot be parsed: {err}"
            ) from err
        embedded.add(msgtype)
    if "roslib/msg/Header" in typs:
        # ROS 1 bags from before Diamondback define ``Header`` as roslib/Header.
        typs.setdefault("std_msgs/msg/Header", typs["roslib/msg/Header"])
    missing = needed_set - embedded
    if missing:
        # Loading a built-in store costs 0.1-0.2 s (it imports every older distro's
        # store), so it is done only when the log does not define what is needed.
        builtin = get_typestore(getattr(Stores, default_store_name(ros_distro)))
        unknown = sorted(m for m in missing if m not in builtin.fielddefs)
        if unknown:
            raise InputError(
                f"{label}: no message definition for {', '.join(unknown)} in the log, and "
                "rosbags does not know the type"
            )
        if not embedded:
            return builtin
        # The built-in definitions fill whatever the embedded ones did not define.
        for name, fielddef in builtin.fielddefs.items():
            typs.setdefault(name, fielddef)
    store = get_typestore(Stores.EMPTY)
    try:
        store.register(typs)
    except TypesysError as err:
        raise InputError(f"{label}: conflicting message definitions: {err}") from err
    return store

