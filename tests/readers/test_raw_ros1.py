"""gridmap's own ROS 1 decoding (raw_ros1, ros1_chunks) against rosbags', field by field.

The reference is always rosbags: its serializer writes the messages, its writer the bags,
its deserialiser and ``Reader.messages`` read them; gridmap's records must be the same in
every field (:func:`tests.raw_records.record_difference`), its errors the library's.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rosbags.rosbag1 import Writer as Writer1
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from gridmap_cli.errors import InputError
from gridmap_cli.readers import dependency_internals as internals
from gridmap_cli.readers import message_types as mt
from gridmap_cli.readers import raw_ros1, ros1_chunks
from gridmap_cli.readers.base import ReadOptions
from gridmap_cli.readers.ros_messages import Converted, convert
from gridmap_cli.readers.rosbag_log import Rosbag1Reader, RosbagsContainer
from tests.raw_records import outcome, record_difference

STORE = get_typestore(Stores.EMPTY)
STORE.register(get_typestore(Stores.ROS1_NOETIC).fielddefs)
STORE.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                  "tf2_msgs/msg/TFMessage"))
T = STORE.types
TYPES = (mt.LASER_SCAN, mt.ODOMETRY, mt.TF_MESSAGE)
HYPO = settings(max_examples=60, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

floats = st.floats(allow_nan=True, allow_infinity=True)
f32 = st.floats(width=32, allow_nan=True, allow_infinity=True)
frames = st.text(max_size=12)
stamps = st.tuples(st.integers(-2**31, 2**31 - 1), st.integers(0, 2**32 - 1))


def _header(stamp: tuple[int, int], frame: str, seq: int = 3):
    return T["std_msgs/msg/Header"](
        seq=seq, stamp=T["builtin_interfaces/msg/Time"](sec=stamp[0], nanosec=stamp[1]),
        frame_id=frame)


def _vec(x: float, y: float, z: float):
    return T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)


def _quat(q):
    return T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])


@st.composite
def laser_scans(draw):
    n = draw(st.integers(0, 40))
    return T[mt.LASER_SCAN](
        header=_header(draw(stamps), draw(frames)),
        angle_min=draw(f32), angle_max=draw(f32), angle_increment=draw(f32),
        time_increment=draw(f32), scan_time=draw(f32), range_min=draw(f32),
        range_max=draw(f32),
        ranges=np.array(draw(st.lists(f32, min_size=n, max_size=n)), dtype=np.float32),
        intensities=np.array(draw(st.lists(f32, max_size=5)), dtype=np.float32),
    )


@st.composite
def odometries(draw):
    pose = T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=draw(floats), y=draw(floats), z=draw(floats)),
        orientation=_quat(draw(st.tuples(floats, floats, floats, floats))))
    cov = np.array(draw(st.lists(floats, min_size=36, max_size=36)), dtype=np.float64)
    return T[mt.ODOMETRY](
        header=_header(draw(stamps), draw(frames)), child_frame_id=draw(frames),
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=_vec(draw(floats), 0.0, 1.0),
                                               angular=_vec(0.0, draw(floats), 0.0)),
            covariance=cov[::-1].copy()))


@st.composite
def tf_messages(draw):
    unit = st.sampled_from([(0.0, 0.0, 0.0, 1.0), (0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5))])
    quat = draw(st.sampled_from([unit, st.tuples(floats, floats, floats, floats)]))
    items = [
        T["geometry_msgs/msg/TransformStamped"](
            header=_header(draw(stamps), draw(frames)), child_frame_id=draw(frames),
            transform=T["geometry_msgs/msg/Transform"](
                translation=_vec(draw(floats), draw(floats), draw(floats)),
                rotation=_quat(draw(quat))))
        for _ in range(draw(st.integers(0, 4)))
    ]
    return T[mt.TF_MESSAGE](transforms=items)


MESSAGES = {mt.LASER_SCAN: laser_scans(), mt.ODOMETRY: odometries(),
            mt.TF_MESSAGE: tf_messages()}


def library(msgtype: str, data: bytes, topic: str = "/t", where: str = "w"):
    return outcome(lambda: convert(msgtype, STORE.deserialize_ros1(data, msgtype), topic, where))


def gridmaps(msgtype: str, data: bytes, topic: str = "/t", where: str = "w"):
    raw = raw_ros1.CONVERTERS[msgtype]
    return outcome(lambda: convert(msgtype, Converted(raw(data, topic, where)), topic, where))


def assert_same(msgtype: str, data: bytes, topic: str = "/t") -> None:
    theirs, their_error = library(msgtype, data, topic)
    mine, my_error = gridmaps(msgtype, data, topic)
    if theirs is None:  # gridmap refuses it too: the read decodes it with the library
        assert mine is None, f"raw decodes what the library refuses ({their_error})"
        return
    assert mine is not None, f"raw refuses what the library reads: {my_error}"
    assert record_difference(mine, theirs) is None, record_difference(mine, theirs)


# -- messages ---------------------------------------------------------------------------------


@pytest.mark.parametrize("msgtype", TYPES)
def test_generated_messages_decode_as_rosbags(msgtype: str) -> None:
    @HYPO
    @given(msg=MESSAGES[msgtype], static=st.booleans())
    def check(msg, static: bool) -> None:
        assert_same(msgtype, bytes(STORE.serialize_ros1(msg, msgtype)),
                    "/tf_static" if static else "/tf")

    check()


@pytest.mark.parametrize("msgtype", TYPES)
def test_cut_or_padded_messages_are_refused_as_rosbags_does(msgtype: str) -> None:
    @HYPO
    @given(msg=MESSAGES[msgtype], cut=st.integers(1, 30), pad=st.binary(min_size=1, max_size=3))
    def check(msg, cut: int, pad: bytes) -> None:
        data = bytes(STORE.serialize_ros1(msg, msgtype))
        for damaged in (data[:-cut], data + pad):
            assert library(msgtype, damaged)[0] is None  # the library refuses it
            assert gridmaps(msgtype, damaged)[0] is None

    check()


def test_a_scan_record_holds_what_the_message_says() -> None:
    """First principles, not rosbags: the values written are the values read."""
    msg = T[mt.LASER_SCAN](
        header=_header((12, 345), "laser"), angle_min=-0.5, angle_max=0.5,
        angle_increment=0.25, time_increment=0.0, scan_time=0.1, range_min=0.1,
        range_max=30.0, ranges=np.array([1.0, 2.5, np.inf, 0.0, 4.0], dtype=np.float32),
        intensities=np.zeros(0, dtype=np.float32))
    (scan,) = raw_ros1.laser_scan(bytes(STORE.serialize_ros1(msg, mt.LASER_SCAN)), "/s", "w")
    assert scan.stamp_ns == 12_000_000_345 and scan.frame_id == "laser"
    assert scan.angles.tolist() == [-0.5, -0.25, 0.0, 0.25, 0.5]
    assert scan.ranges.dtype == np.float64
    assert scan.ranges.tolist() == [1.0, 2.5, math.inf, 0.0, 4.0]
    assert (scan.range_min, scan.range_max) == (np.float32(0.1).item(), 30.0)
    assert (scan.topic, scan.where, scan.pose) == ("/s", "w", None)


def test_two_transforms_are_numbered_in_where() -> None:
    item = T["geometry_msgs/msg/TransformStamped"](
        header=_header((1, 2), "odom"), child_frame_id="base",
        transform=T["geometry_msgs/msg/Transform"](translation=_vec(1.0, 2.0, 3.0),
                                                   rotation=_quat((0.0, 0.0, 0.0, 1.0))))
    data = bytes(STORE.serialize_ros1(T[mt.TF_MESSAGE](transforms=[item, item]), mt.TF_MESSAGE))
    first, second = raw_ros1.tf_message(data, "/ns/tf_static", "x.bag: /tf message 1")
    assert (first.where, second.where) == ("x.bag: /tf message 1 transform 1",
                                           "x.bag: /tf message 1 transform 2")
    assert first.static and first.stamp_ns == 1_000_000_002
    assert first.transform.translation == (1.0, 2.0, 3.0)


# -- which connections are decoded by gridmap -------------------------------------------------


def test_only_standard_definitions_get_a_raw_converter() -> None:
    md5 = raw_ros1.STANDARD_MD5[mt.LASER_SCAN]
    assert raw_ros1.converter_for(mt.LASER_SCAN, md5, md5) is raw_ros1.laser_scan
    assert raw_ros1.converter_for(mt.LASER_SCAN, md5, "0" * 32) is None  # a definition that lies
    assert raw_ros1.converter_for(mt.LASER_SCAN, "0" * 32, md5) is None
    assert raw_ros1.converter_for(mt.LASER_SCAN, md5, None) is None
    assert raw_ros1.converter_for(mt.POSE_STAMPED, md5, md5) is None  # not a hot type
    assert raw_ros1.converter_for("my_msgs/msg/Scan", md5, md5) is None


def test_standard_md5s_are_rosbags() -> None:
    for msgtype, md5 in raw_ros1.STANDARD_MD5.items():
        if msgtype != mt.TF1_MESSAGE:
            assert STORE.generate_msgdef(msgtype)[1] == md5


def _streams(path: Path) -> dict[str, object]:
    with Rosbag1Reader(path) as reader:
        container = reader._opened()
        return {stream.topic: stream.raw
                for stream, _raw in container.messages({"/scan", "/tf", "/odom"})}


EXTENDED_SCAN = """std_msgs/Header header
float32 angle_min
float32 angle_max
float32 angle_increment
float32 time_increment
float32 scan_time
float32 range_min
float32 range_max
float32[] ranges
float32[] intensities
float32 extra
================================================================================
MSG: std_msgs/Header
uint32 seq
time stamp
string frame_id
"""


def _extended_bag(path: Path, md5: str) -> Path:
    """A bag whose /scan is ``sensor_msgs/LaserScan`` with one more field, and a /tf."""
    store = get_typestore(Stores.EMPTY)
    store.register({name: fields for name, fields in
                    get_typestore(Stores.ROS1_NOETIC).fielddefs.items()
                    if name != mt.LASER_SCAN})
    store.register(get_types_from_msg(EXTENDED_SCAN.split("=" * 80)[0],
                                      "sensor_msgs/msg/LaserScan"))
    msg = store.types[mt.LASER_SCAN](
        header=store.types["std_msgs/msg/Header"](
            seq=0, stamp=store.types["builtin_interfaces/msg/Time"](sec=5, nanosec=0),
            frame_id="laser"),
        angle_min=-0.1, angle_max=0.1, angle_increment=0.1, time_increment=0.0,
        scan_time=0.1, range_min=0.1, range_max=10.0,
        ranges=np.array([1.0, 2.0, 3.0], dtype=np.float32),
        intensities=np.zeros(0, dtype=np.float32), extra=7.0)
    with Writer1(path) as writer:
        conn = writer.add_connection("/scan", mt.LASER_SCAN, msgdef=EXTENDED_SCAN, md5sum=md5)
        writer.write(conn, 5_000_000_000, store.serialize_ros1(msg, mt.LASER_SCAN))
    return path


@pytest.mark.parametrize("md5", ["feedfacefeedfacefeedfacefeedface",
                                 raw_ros1.STANDARD_MD5[mt.LASER_SCAN]])
def test_a_non_standard_definition_is_decoded_by_the_library(tmp_path: Path, md5: str) -> None:
    """An extra field, whether the md5sum says so or (lying) claims the standard one."""
    path = _extended_bag(tmp_path / "extended.bag", md5)
    assert _streams(path) == {"/scan": None}
    with Rosbag1Reader(path) as reader:
        (scan,) = list(reader.events())
    assert scan.ranges.tolist() == [1.0, 2.0, 3.0] and scan.stamp_ns == 5_000_000_000


def _read_error_as_the_library_gives_it(path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    """The error of reading the bag at ``path``, asserted the same word for word when the
    raw decoders are turned off (the library path's error)."""
    def error() -> str:
        with Rosbag1Reader(path) as reader, pytest.raises(InputError) as caught:
            list(reader.events())
        return str(caught.value)

    mine = error()
    monkeypatch.setattr(RosbagsContainer, "_raw_converter", staticmethod(lambda c, s: None))
    assert mine == error()  # the library path's error, word for word
    return mine


def test_a_truncated_message_gives_the_library_error(tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    msg = T[mt.LASER_SCAN](
        header=_header((5, 0), "laser"), angle_min=-0.1, angle_max=0.1, angle_increment=0.1,
        time_increment=0.0, scan_time=0.1, range_min=0.1, range_max=10.0,
        ranges=np.array([1.0, 2.0, 3.0], dtype=np.float32),
        intensities=np.zeros(0, dtype=np.float32))
    data = bytes(STORE.serialize_ros1(msg, mt.LASER_SCAN))[:-6]
    path = tmp_path / "cut.bag"
    with Writer1(path) as writer:
        conn = writer.add_connection("/scan", mt.LASER_SCAN, typestore=STORE)
        writer.write(conn, 5_000_000_000, data)
    assert _streams(path)["/scan"] is not None  # the connection itself is standard

    mine = _read_error_as_the_library_gives_it(path, monkeypatch)
    assert mine.startswith("cut.bag: /scan message 1: cannot decode sensor_msgs/msg/LaserScan")
    assert "\n" not in mine


@pytest.mark.parametrize(("translation", "rotation", "words"), [
    ((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), "non-finite transform"),
    ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), "is zero, not a rotation"),
])
@pytest.mark.parametrize("count", [1, 2])
def test_a_refused_transform_is_declined_and_gives_the_library_error(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, translation, rotation, words,
        count) -> None:
    """The raw decoder declines what ``convert`` refuses (a whole read takes its records
    unchecked), so the read's bad record is the library path's, word for word."""
    good = T["geometry_msgs/msg/TransformStamped"](
        header=_header((1, 2), "odom"), child_frame_id="base",
        transform=T["geometry_msgs/msg/Transform"](translation=_vec(1.0, 2.0, 3.0),
                                                   rotation=_quat((0.0, 0.0, 0.0, 1.0))))
    bad = T["geometry_msgs/msg/TransformStamped"](
        header=_header((1, 2), "odom"), child_frame_id="base",
        transform=T["geometry_msgs/msg/Transform"](translation=_vec(*translation),
                                                   rotation=_quat(rotation)))
    data = bytes(STORE.serialize_ros1(T[mt.TF_MESSAGE](transforms=[good, bad][-count:]),
                                      mt.TF_MESSAGE))
    with pytest.raises(ValueError):
        raw_ros1.tf_message(data, "/tf", "w")
    path = tmp_path / "bad_tf.bag"
    with Writer1(path) as writer:
        conn = writer.add_connection("/tf", mt.TF_MESSAGE, typestore=STORE)
        writer.write(conn, 1_000_000_002, data)
        scan = T[mt.LASER_SCAN](
            header=_header((1, 5), "base"), angle_min=-0.1, angle_max=0.1,
            angle_increment=0.1, time_increment=0.0, scan_time=0.1, range_min=0.1,
            range_max=10.0, ranges=np.ones(3, dtype=np.float32),
            intensities=np.zeros(0, dtype=np.float32))
        conn = writer.add_connection("/scan", mt.LASER_SCAN, typestore=STORE)
        writer.write(conn, 1_000_000_005, bytes(STORE.serialize_ros1(scan, mt.LASER_SCAN)))
    assert _streams(path)["/tf"] is not None  # the connection itself is standard

    mine = _read_error_as_the_library_gives_it(path, monkeypatch)
    assert mine.startswith("bad_tf.bag: /tf message 1: tf2_msgs/msg/TFMessage: ") and words in mine


# -- whole bags -------------------------------------------------------------------------------


def _rosbags_order(path: Path, topics: set[str], window=None) -> list[tuple[int, bytes]]:
    """rosbags' own ``Reader.messages`` (its subclass trusting index entry counts)."""
    start, stop = window or (None, None)
    reader = internals.open_tolerant_bag1(path)
    try:
        conns = [c for c in reader.connections if c.topic in topics]
        return [(c.id, bytes(raw)) for c, _t, raw in reader.messages(conns, start, stop)]
    finally:
        reader.close()


def _gridmaps_order(path: Path, topics: set[str], window=None) -> list[tuple[int, bytes]]:
    with Rosbag1Reader(path) as reader:
        bag = reader._opened().reader
        ids = [c.id for c in bag.connections if c.topic in topics]
        return [(cid, bytes(raw)) for cid, raw in ros1_chunks.bag1_messages(bag, ids, window)]


def _check_every_message(path: Path) -> int:
    """Every message of a bag: rosbags' order and bytes, and each decodable one decoded alike."""
    reader = internals.open_tolerant_bag1(path)
    topics = {c.topic for c in reader.connections}
    start, end = reader.start_time, reader.end_time
    reader.close()
    assert _gridmaps_order(path, topics) == _rosbags_order(path, topics)
    middle = (start + (end - start) // 3, start + 2 * (end - start) // 3)
    assert _gridmaps_order(path, topics, middle) == _rosbags_order(path, topics, middle)
    decoded = 0
    with Rosbag1Reader(path) as reader:
        for stream, raw in reader._opened().messages(topics):
            if stream.raw is not None:
                assert_same(stream.msgtype, bytes(raw), stream.topic)
                decoded += 1
    return decoded


@settings(max_examples=15, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(scans=st.lists(laser_scans(), min_size=1, max_size=12),
       poses=st.lists(st.tuples(odometries(), tf_messages()), max_size=12),
       jitter=st.lists(st.integers(-3, 3), min_size=24, max_size=24),
       compression=st.sampled_from([None, "bz2", "lz4"]))
def test_generated_bags_read_as_rosbags(tmp_path_factory, raw_decoding_checked, scans, poses,
                                        jitter, compression) -> None:
    """Written by rosbags' writer in small chunks, log times out of order (chunks overlap)."""
    path = tmp_path_factory.mktemp("bags") / "gen.bag"
    writer = Writer1(path)
    writer.chunk_threshold = 600
    if compression:
        writer.set_compression(getattr(Writer1.CompressionFormat, compression.upper()))
    messages = [("/scan", mt.LASER_SCAN, m) for m in scans]
    messages += [(t, k, m) for o, tf in poses for t, k, m in (("/odom", mt.ODOMETRY, o),
                                                               ("/tf", mt.TF_MESSAGE, tf))]
    with writer:
        conns = {}
        for i, (topic, msgtype, msg) in enumerate(messages):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=STORE)
            log_time = 10**9 + (i + jitter[i % len(jitter)]) * 1000
            writer.write(conns[topic], log_time, STORE.serialize_ros1(msg, msgtype))
    assert _check_every_message(path) == len(messages)
    checked = raw_decoding_checked.checked
    with Rosbag1Reader(path, ReadOptions(skip_bad=True)) as reader:  # NaN transforms, say
        list(reader.events())
    assert raw_decoding_checked.checked > checked  # the read itself went through the check


@pytest.mark.parametrize(("kept", "ahead"), [(1, 64 << 20), (64 << 20, 1), (1, 1)])
def test_chunks_dropped_past_the_memory_bounds_are_read_again(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, kept: int, ahead: int) -> None:
    path = tmp_path / "overlap.bag"
    writer = Writer1(path)
    writer.chunk_threshold = 300
    msg = T["std_msgs/msg/String"](data="x" * 100)
    with writer:
        conn = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=STORE)
        for i in range(60):  # times interleave across chunks: 0, 59, 1, 58, ...
            writer.write(conn, 10**9 + (i // 2 if i % 2 == 0 else 59 - i // 2),
                         STORE.serialize_ros1(msg, "std_msgs/msg/String"))
    monkeypatch.setattr(ros1_chunks, "KEPT_BYTES", kept)
    monkeypatch.setattr(ros1_chunks, "READ_AHEAD_BYTES", ahead)
    expected = _rosbags_order(path, {"/chatter"})
    assert len(expected) == 60
    assert _gridmaps_order(path, {"/chatter"}) == expected


def _bags() -> list[Path]:
    root = Path(__file__).resolve().parents[2]
    real = sorted((root.parent / "shared" / "real_logs" / "ros1_bags").glob("*.bag"))
    return sorted((root / "sample_logs").glob("*.bag")) + [
        p for p in real if p.name != "hokuyo-format-1.2.bag"]


@pytest.mark.parametrize("path", _bags(), ids=lambda p: p.name)
def test_every_bag_reads_as_rosbags(path: Path) -> None:
    """sample_logs/*.bag and ../shared/real_logs (absent there: only the samples)."""
    assert _check_every_message(path) > 0
