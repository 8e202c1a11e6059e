"""The three hot ROS 2 message types decoded straight from their CDR bytes to records.

A build reads thousands of ``sensor_msgs/msg/LaserScan``, ``tf2_msgs/msg/TFMessage`` and
``nav_msgs/msg/Odometry`` messages; rosbags' generic deserialiser builds a message object
per message, which :func:`~gridmap_cli.readers.ros_messages.convert` then takes apart. Here
the fields a record needs are read with :mod:`struct` and :func:`numpy.frombuffer` from the
raw bytes, and the record is made at once (the same records ``convert`` makes).

Little-endian CDR only (encapsulation ``00 01``): a 4-byte header, then every primitive
aligned to its size counted from the end of the header; a string is a ``uint32`` length
(its NUL terminator included), the bytes and the NUL; a sequence a ``uint32`` count and the
elements. :func:`raw_converter` gives a converter only when the channel's definition
(as rosbags parsed it) is the standard one, field for field. Each converter checks what
rosbags' deserialiser checks (string lengths and terminators, that every field fits,
at most 3 bytes of padding after the message) and raises :class:`CdrFallback` otherwise
(a big-endian message too): the container's hook then decodes that message with rosbags,
so an odd or malformed message gets exactly the library's result or error.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Collection, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from gridmap_cli.core.records import LogEvent, PoseStamped, Scan, Transform3D, TransformStamped
from gridmap_cli.readers import message_types as mt
from gridmap_cli.readers.container import RawConverter
from gridmap_cli.readers.ros_messages import beam_angles, refused_pose
from gridmap_cli.readers.typestore import BuiltinTypes, build_typestore, defines_none

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore


class CdrFallback(Exception):
    """This message is not one the raw decoder reads: decode it with the library."""


#: The standard definitions, as rosbags' fielddefs spell them (``_spec`` form), of the types
#: the raw converters read, and of every type inside them.
STANDARD_FIELDS: dict[str, tuple[tuple[str, str], ...]] = {
    "builtin_interfaces/msg/Time": (("sec", "int32"), ("nanosec", "uint32")),
    "std_msgs/msg/Header": (("stamp", "builtin_interfaces/msg/Time"), ("frame_id", "string")),
    mt.LASER_SCAN: (
        ("header", "std_msgs/msg/Header"), ("angle_min", "float32"), ("angle_max", "float32"),
        ("angle_increment", "float32"), ("time_increment", "float32"),
        ("scan_time", "float32"), ("range_min", "float32"), ("range_max", "float32"),
        ("ranges", "float32[]"), ("intensities", "float32[]"),
    ),
    "geometry_msgs/msg/Vector3": (("x", "float64"), ("y", "float64"), ("z", "float64")),
    "geometry_msgs/msg/Point": (("x", "float64"), ("y", "float64"), ("z", "float64")),
    "geometry_msgs/msg/Quaternion": (
        ("x", "float64"), ("y", "float64"), ("z", "float64"), ("w", "float64"),
    ),
    "geometry_msgs/msg/Transform": (
        ("translation", "geometry_msgs/msg/Vector3"),
        ("rotation", "geometry_msgs/msg/Quaternion"),
    ),
    "geometry_msgs/msg/TransformStamped": (
        ("header", "std_msgs/msg/Header"), ("child_frame_id", "string"),
        ("transform", "geometry_msgs/msg/Transform"),
    ),
    mt.TF_MESSAGE: (("transforms", "geometry_msgs/msg/TransformStamped[]"),),
    "geometry_msgs/msg/Pose": (
        ("position", "geometry_msgs/msg/Point"), ("orientation", "geometry_msgs/msg/Quaternion"),
    ),
    "geometry_msgs/msg/PoseWithCovariance": (
        ("pose", "geometry_msgs/msg/Pose"), ("covariance", "float64[36]"),
    ),
    "geometry_msgs/msg/Twist": (
        ("linear", "geometry_msgs/msg/Vector3"), ("angular", "geometry_msgs/msg/Vector3"),
    ),
    "geometry_msgs/msg/TwistWithCovariance": (
        ("twist", "geometry_msgs/msg/Twist"), ("covariance", "float64[36]"),
    ),
    mt.ODOMETRY: (
        ("header", "std_msgs/msg/Header"), ("child_frame_id", "string"),
        ("pose", "geometry_msgs/msg/PoseWithCovariance"),
        ("twist", "geometry_msgs/msg/TwistWithCovariance"),
    ),
}


def _spec(desc: Any) -> str:
    """A rosbags field description as ``STANDARD_FIELDS`` spells it (``?`` if unknown)."""
    kind, detail = desc
    name = getattr(kind, "name", "")
    if name == "BASE":
        base, bound = detail
        return str(base) if not bound else f"{base}<={bound}"
    if name == "NAME":
        return str(detail)
    if name in ("ARRAY", "SEQUENCE"):
        sub, size = detail
        inner = _spec(sub)
        if name == "ARRAY":
            return f"{inner}[{size}]"
        return f"{inner}[]" if not size else f"{inner}[<={size}]"
    return "?"


def is_standard(fielddefs: Any, msgtype: str) -> bool:
    """Whether ``msgtype`` and every type inside it are standard in ``fielddefs``.

    ``fielddefs`` is a rosbags typestore's; standard is exactly as :data:`STANDARD_FIELDS`
    says, field names and types in order (constants aside).
    """
    todo, seen = [msgtype], set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        expected = STANDARD_FIELDS.get(name)
        entry = fielddefs.get(name)
        if expected is None or entry is None:
            return False
        try:
            fields = tuple((field, _spec(desc)) for field, desc in entry[1])
        except (TypeError, ValueError):
            return False
        if fields != expected:
            return False
        todo.extend(spec.split("[")[0] for _, spec in fields if "/" in spec)
    return True


def raw_converter(fielddefs: Any, msgtype: str) -> RawConverter | None:
    """The raw converter of ``msgtype`` when its definition in ``fielddefs`` is standard."""
    converter = CONVERTERS.get(msgtype)
    if converter is None or not is_standard(fielddefs, msgtype):
        return None
    return converter


def cdr_types(label: str, definitions: Sequence[tuple[str, str, str]], needed: Collection[str],
              ros_distro: str | None) -> Typestore | BuiltinTypes:
    """The types a ROS 2 log's CDR messages decode with (:func:`.build_typestore`'s arguments).

    A log that defines none of ``needed``, all of them types the raw converters read, gets
    rosbags' built-in store deferred (:class:`.BuiltinTypes`): every built-in ROS 2 store
    holds their standard definitions (the tests check each), so their messages are read
    raw and the store is loaded only if one falls back to the library.
    """
    if defines_none(definitions, needed) and set(needed) <= CONVERTERS.keys():
        return BuiltinTypes(label, needed, ros_distro)
    return build_typestore(label, definitions, needed, ros_distro)


def cdr_converter(types: Typestore | BuiltinTypes, msgtype: str) -> RawConverter | None:
    """:func:`raw_converter` of ``msgtype`` in ``types`` (standard in every built-in store)."""
    if isinstance(types, BuiltinTypes):
        return CONVERTERS.get(msgtype)
    return raw_converter(types.fielddefs, msgtype)


# -- the decoding ---------------------------------------------------------------------------

_U32 = struct.Struct("<I")
_TF_HEAD = struct.Struct("<IiII")  # transforms' count; the first one's stamp, frame_id's length
_F4, _F8 = np.dtype("<f4"), np.dtype(np.float64)  # made once: a dtype string is parsed a call
_STAMP_LEN = struct.Struct("<iII")  # header.stamp.sec, .nanosec, frame_id's length
_SCAN_FIELDS = struct.Struct("<7fI")  # angle_min ... range_max, ranges' count
_POSE = struct.Struct("<7d")  # translation/position x y z, rotation x y z w
_TWO_POSES = 2 * 36 * 8 + 6 * 8  # pose covariance, twist, twist covariance (after the pose)


def _check_head(data: bytes) -> None:
    if data[:2] != b"\x00\x01" or len(data) < 8:
        raise CdrFallback("not little-endian CDR")


def _string(data: bytes, pos: int) -> tuple[str, int]:
    """The CDR string at ``pos`` (aligned) and the position after it."""
    (size,) = _U32.unpack_from(data, pos)
    end = pos + 4 + size
    if size < 1 or end > len(data) or data[end - 1] != 0:
        raise CdrFallback("bad string")
    return data[pos + 4:end - 1].decode(), end


def _header(data: bytes, pos: int) -> tuple[int, str, int]:
    """A ``std_msgs/Header`` at ``pos`` (4-aligned): stamp in ns, frame_id, position after."""
    sec, nanosec, size = _STAMP_LEN.unpack_from(data, pos)
    start = pos + 12
    end = start + size
    if size < 1 or end > len(data) or data[end - 1] != 0:
        raise CdrFallback("bad string")
    return sec * 1_000_000_000 + nanosec, data[start:end - 1].decode(), end


def _align8(pos: int) -> int:
    """``pos`` aligned to 8 counted from the end of the 4-byte encapsulation header."""
    return ((pos + 3) & ~7) + 4


def _end(data: bytes, pos: int) -> None:
    """Refuse what rosbags refuses: more than 3 bytes left after the message."""
    if pos + 3 < len(data):
        raise CdrFallback("bytes after the message")


def laser_scan(data: bytes, topic: str, where: str) -> list[LogEvent]:
    """A ``sensor_msgs/msg/LaserScan`` in CDR to its :class:`Scan`."""
    if data[:2] != b"\x00\x01":
        raise CdrFallback("not little-endian CDR")
    sec, nanosec, size = _STAMP_LEN.unpack_from(data, 4)
    end = 16 + size
    if size < 1 or data[end - 1] != 0:
        raise CdrFallback("bad string")
    frame = data[16:end - 1].decode()
    pos = (end + 3) & ~3
    angle_min, _, increment, _, _, range_min, range_max, count = _SCAN_FIELDS.unpack_from(
        data, pos)
    pos += 32
    size = len(data)
    if pos + 4 * count > size:
        raise CdrFallback("ranges do not fit")
    ranges = np.frombuffer(data, _F4, count, pos).astype(_F8)
    pos += 4 * count
    (intensities,) = _U32.unpack_from(data, pos)
    pos += 4 + 4 * intensities
    if pos > size or pos + 3 < size:
        raise CdrFallback("intensities do not fit, or bytes after the message")
    if not math.isfinite(angle_min + increment):
        raise CdrFallback("beam angles not finite")
    return [Scan(sec * 1_000_000_000 + nanosec, beam_angles(angle_min, increment, count),
                 ranges, range_min, range_max, frame, None, topic, where)]


def tf_message(data: bytes, topic: str, where: str) -> list[LogEvent]:
    """A ``tf2_msgs/msg/TFMessage`` in CDR to one :class:`TransformStamped` per transform."""
    if data[:2] == b"\x00\x01" and len(data) >= 20:
        count, sec, nanosec, size = _TF_HEAD.unpack_from(data, 4)
        if count == 1:  # the usual message, read without the loop (and in one unpack)
            end = 20 + size
            if size < 1 or data[end - 1] != 0:
                raise CdrFallback("bad string")
            parent = data[20:end - 1].decode()
            pos = (end + 3) & ~3
            (size,) = _U32.unpack_from(data, pos)
            end = pos + 4 + size
            if size < 1 or data[end - 1] != 0:
                raise CdrFallback("bad string")
            child = data[pos + 4:end - 1].decode()
            pos = ((end + 3) & ~7) + 4
            values = _POSE.unpack_from(data, pos)
            if pos + 59 < len(data):
                raise CdrFallback("bytes after the message")
            if refused_pose(values):
                raise CdrFallback("a transform that convert() refuses")
            return [TransformStamped(sec * 1_000_000_000 + nanosec, parent, child,
                                     Transform3D(values[:3], values[3:]), _static_topic(topic),
                                     where)]
    return _transforms(data, topic, where)


def _transforms(data: bytes, topic: str, where: str) -> list[LogEvent]:
    """:func:`tf_message` of any other message: every count, every check."""
    _check_head(data)
    (count,) = _U32.unpack_from(data, 4)
    if 8 + 12 * count > len(data):  # a transform holds at least 12 bytes before its pose
        raise CdrFallback("sequence does not fit")
    static = _static_topic(topic)
    pos = 8
    out: list[LogEvent] = []
    for index in range(1, count + 1):
        stamp, parent, pos = _header(data, pos)
        child, pos = _string(data, (pos + 3) & ~3)
        pos = _align8(pos)
        values = _POSE.unpack_from(data, pos)
        if refused_pose(values):
            raise CdrFallback("a transform that convert() refuses")
        pos += 56
        out.append(TransformStamped(
            stamp, parent, child, Transform3D(values[:3], values[3:]), static,
            f"{where} transform {index}" if count > 1 else where,
        ))
    _end(data, pos)
    return out


_STATIC_TOPICS: dict[str, bool] = {}


def _static_topic(topic: str) -> bool:
    """:func:`~.message_types.is_static_topic`, remembered per topic (asked per message)."""
    static = _STATIC_TOPICS.get(topic)
    if static is None:
        static = _STATIC_TOPICS[topic] = mt.is_static_topic(topic)
    return static


def odometry(data: bytes, topic: str, where: str) -> list[LogEvent]:
    """A ``nav_msgs/msg/Odometry`` in CDR to its :class:`PoseStamped`."""
    _check_head(data)
    stamp, frame, pos = _header(data, 4)
    child, pos = _string(data, (pos + 3) & ~3)
    pos = _align8(pos)
    values = _POSE.unpack_from(data, pos)
    pos += 56 + _TWO_POSES
    if pos > len(data):
        raise CdrFallback("message too short")
    _end(data, pos)
    if refused_pose(values):
        raise CdrFallback("a pose that convert() refuses")
    return [PoseStamped(stamp, frame, child, Transform3D(values[:3], values[3:]), topic, where)]


CONVERTERS: dict[str, RawConverter] = {
    mt.LASER_SCAN: laser_scan,
    mt.TF_MESSAGE: tf_message,
    mt.ODOMETRY: odometry,
}
