"""Decoded Foxglove JSON messages (dicts) to gridmap records.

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
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gridmap_cli.core.records import LogEvent, PoseStamped, Scan, Transform3D, TransformStamped
from gridmap_cli.readers.message_types import is_static_topic

#: What marks the synthetic frame of a Foxglove LaserScan with a pose (see above).
SCAN_ORIGIN_TAG = "/scan_origin:"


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
    return f"{frame_id}{SCAN_ORIGIN_TAG}{topic.lstrip('/')}"


def fox_laser_scan(msg: Any, topic: str, where: str) -> list[LogEvent]:
    """Convert a ``foxglove.LaserScan`` (see the module docstring for its pose)."""
    stamp = _fox_stamp_ns(msg["timestamp"])
    frame_id = str(msg["frame_id"])
    ranges = np.array(msg["ranges"], dtype=np.float64).reshape(-1)
    start, end = float(msg["start_angle"]), float(msg["end_angle"])
    if not math.isfinite(start + end):  # a damaged message: no bearing is known
        raise ValueError(f"beam angles not finite (start_angle {start}, end_angle {end})")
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
