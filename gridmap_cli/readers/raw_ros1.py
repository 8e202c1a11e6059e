"""gridmap's own decoding of the three hot ROS 1 message types, straight to records.

A build spends most of its reading time in the generic deserialiser (rosbags builds a
Python object per message and per nested field, which :mod:`.ros_messages` then reads back
field by field). For ``sensor_msgs/LaserScan``, ``tf2_msgs/TFMessage`` (and ROS 1's
``tf/tfMessage``) and ``nav_msgs/Odometry`` the ROS 1 wire layout is fixed, little-endian
and unpadded, so the records are read from the raw bytes with :mod:`struct` and one
``np.frombuffer`` per scan, giving exactly what
``ros_messages.convert(msgtype, typestore.deserialize_ros1(raw, msgtype), topic, where)``
gives (``tests/readers/test_raw_ros1.py`` checks it field by field, on generated messages
and on every real bag).

Only standard definitions are decoded here: :func:`converter_for` returns a converter when
both the connection's md5sum and the md5 of the definition rosbags would use are the
standard ones, else None (the library decodes). A converter raises (``struct.error``,
``ValueError``, ``UnicodeDecodeError``) on any message it cannot read exactly as rosbags
would (wrong length, bad UTF-8, non-finite angles); the caller then decodes that message
with the library, so a malformed message gets the library's error, word for word.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from gridmap_cli.core.records import LogEvent, PoseStamped, Scan, Transform3D, TransformStamped
from gridmap_cli.readers import message_types as mt
from gridmap_cli.readers.container import RawConverter
from gridmap_cli.readers.ros_messages import beam_angles, refused_pose

#: ROS 1 md5sums of the standard definitions (rosbags' ROS1_NOETIC store generates them;
#: ``tf/tfMessage`` has the same fields as ``tf2_msgs/TFMessage``).
STANDARD_MD5 = {
    mt.LASER_SCAN: "90c7ef2dc6895d81024acba2ac42f369",
    mt.ODOMETRY: "cd5e73d190d741a2f92e81eda573aca7",
    mt.TF_MESSAGE: "94810edda583a504dfda3829e70d7eec",
    mt.TF1_MESSAGE: "94810edda583a504dfda3829e70d7eec",
}

# std_msgs/Header: seq uint32, stamp (sec int32 as rosbags reads ROS 1 time, nsec uint32),
# then frame_id's length; a string's length alone.
_HEADER = struct.Struct("<IiII")
_LENGTH = struct.Struct("<I")
# LaserScan after its header: angle_min, angle_max, angle_increment, time_increment,
# scan_time, range_min, range_max (float32), then the count of ranges.
_SCAN_FIELDS = struct.Struct("<7fI")
# geometry_msgs Point/Vector3 then Quaternion: 7 float64.
_POSE = struct.Struct("<7d")
# nav_msgs/Odometry after child_frame_id: pose (7 d), its covariance (36 d), twist (6 d),
# its covariance (36 d).
_ODOM_TAIL = (7 + 36 + 6 + 36) * 8
_F32 = np.dtype("<f4")


def _string(data: bytes, pos: int) -> tuple[str, int]:
    """A ROS 1 string at ``pos`` (uint32 length, UTF-8 bytes) and the position after it."""
    (length,) = _LENGTH.unpack_from(data, pos)
    end = pos + 4 + length
    if end > len(data):
        raise ValueError(f"string of {length} bytes at offset {pos} runs past the message")
    return data[pos + 4:end].decode(), end


def _header(data: bytes, pos: int) -> tuple[int, str, int]:
    """A std_msgs/Header at ``pos``: stamp in ns, frame_id, position after it."""
    _seq, sec, nsec, length = _HEADER.unpack_from(data, pos)
    start = pos + 16
    end = start + length
    if end > len(data):
        raise ValueError(f"frame_id of {length} bytes at offset {pos + 12} runs past the message")
    return sec * 1_000_000_000 + nsec, data[start:end].decode(), end


def _exact(end: int, data: bytes) -> None:
    """Refuse bytes left over after the message, as rosbags does."""
    if end != len(data):
        raise ValueError(f"message size mismatch ({end} of {len(data)} bytes read)")


def laser_scan(data: bytes, topic: str, where: str) -> list[LogEvent]:
    """A ROS 1 ``sensor_msgs/LaserScan`` to one :class:`Scan`."""
    stamp, frame, pos = _header(data, 0)
    angle_min, _amax, increment, _tinc, _stime, range_min, range_max, count = (
        _SCAN_FIELDS.unpack_from(data, pos))
    pos += 32
    ranges_end = pos + 4 * count
    (intensities,) = _LENGTH.unpack_from(data, ranges_end)
    _exact(ranges_end + 4 + 4 * intensities, data)
    if not math.isfinite(angle_min + increment):
        raise ValueError("beam angles not finite")  # the library path words the error
    ranges = np.frombuffer(data, _F32, count, pos).astype(np.float64)
    return [Scan(stamp, beam_angles(angle_min, increment, count), ranges, range_min,
                 range_max, frame, None, topic, where)]


def tf_message(data: bytes, topic: str, where: str) -> list[LogEvent]:
    """A ROS 1 ``tf2_msgs/TFMessage`` (or ``tf/tfMessage``) to its transforms."""
    static = mt.is_static_topic(topic)
    (count,) = _LENGTH.unpack_from(data, 0)
    if count == 1:  # the usual message, read without the loop and its calls
        _seq, sec, nsec, length = _HEADER.unpack_from(data, 4)
        end = 20 + length
        (size,) = _LENGTH.unpack_from(data, end)
        pos = end + 4 + size
        if pos + 56 != len(data):
            raise ValueError(f"message size mismatch ({pos + 56} of {len(data)} bytes)")
        values = _POSE.unpack_from(data, pos)
        if refused_pose(values):
            raise ValueError("a transform that convert() refuses")
        return [TransformStamped(sec * 1_000_000_000 + nsec, data[20:end].decode(),
                                 data[end + 4:pos].decode(),
                                 Transform3D(values[:3], values[3:]), static, where)]
    pos = 4
    out: list[LogEvent] = []
    for index in range(1, count + 1):
        stamp, parent, pos = _header(data, pos)
        child, pos = _string(data, pos)
        values = _POSE.unpack_from(data, pos)
        if refused_pose(values):
            raise ValueError("a transform that convert() refuses")
        pos += 56
        out.append(TransformStamped(
            stamp, parent, child, Transform3D(values[:3], values[3:]), static,
            f"{where} transform {index}" if count > 1 else where))
    _exact(pos, data)
    return out


def odometry(data: bytes, topic: str, where: str) -> list[LogEvent]:
    """A ROS 1 ``nav_msgs/Odometry`` to a :class:`PoseStamped` (frame -> child_frame_id)."""
    stamp, frame, pos = _header(data, 0)
    child, pos = _string(data, pos)
    values = _POSE.unpack_from(data, pos)
    _exact(pos + _ODOM_TAIL, data)
    if refused_pose(values):
        raise ValueError("a pose that convert() refuses")
    return [PoseStamped(stamp, frame, child, Transform3D(values[:3], values[3:]), topic,
                        where)]


CONVERTERS: dict[str, RawConverter] = {
    mt.LASER_SCAN: laser_scan,
    mt.TF_MESSAGE: tf_message,
    mt.TF1_MESSAGE: tf_message,
    mt.ODOMETRY: odometry,
}


def converter_for(msgtype: str, md5sum: str, used_md5: str | None) -> RawConverter | None:
    """The raw converter of a ROS 1 connection, or None when the library must decode it.

    ``msgtype`` normalized; ``md5sum`` the connection record's; ``used_md5`` the md5 of the
    definition the library would decode with (None when unknown). Both must be the
    standard type's: a bag whose definition differs is decoded by the library.
    """
    standard = STANDARD_MD5.get(msgtype)
    if standard is None or md5sum != standard or used_md5 != standard:
        return None
    return CONVERTERS[msgtype]
