"""gridmap's own CDR decoding of LaserScan, TFMessage and Odometry, checked against rosbags.

Messages are made by hypothesis, serialised by rosbags' own serializer and written with
mcap's and rosbags' own writers; every record the raw converters give is compared, field by
field, with what ``ros_messages`` makes of rosbags' deserialised message. Anything the raw
decoder does not read (big-endian CDR, a non-standard definition, an unknown type, a
malformed message) must come out exactly as the library path gives it, errors included.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.writer import CompressionType, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from gridmap_cli.core.records import PoseStamped, Scan, TransformStamped
from gridmap_cli.errors import InputError
from gridmap_cli.readers import mcap_log, raw_cdr, rosbag_log
from gridmap_cli.readers import message_types as mt
from gridmap_cli.readers.base import ReadOptions
from gridmap_cli.readers.mcap_log import McapFile
from gridmap_cli.readers.registry import open_log
from gridmap_cli.readers.ros_messages import convert

ROS2 = get_typestore(Stores.ROS2_HUMBLE)
T = ROS2.types
ROOT = Path(__file__).resolve().parents[2]
REAL = ROOT.parent / "shared" / "real_logs" / "ros2_bags"
HOT = (mt.LASER_SCAN, mt.TF_MESSAGE, mt.ODOMETRY)


def cdr(msg, msgtype: str, little_endian: bool = True) -> bytes:
    """rosbags' own serialisation (as bytes: the readers hand bytes to the decoders)."""
    return bytes(ROS2.serialize_cdr(msg, msgtype, little_endian=little_endian))


# -- messages ---------------------------------------------------------------------------------

frames = st.text(st.characters(codec="utf-8", exclude_characters="\x00"), max_size=12)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
any64 = st.floats(width=64)
any32 = st.floats(width=32)
stamps = st.tuples(st.integers(-(2**31), 2**31 - 1), st.integers(0, 2**32 - 1))


def _header(stamp: tuple[int, int], frame: str):
    sec, nanosec = stamp
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame)


@st.composite
def laser_scans(draw):
    n = draw(st.integers(0, 40))
    ranges = np.array(draw(st.lists(any32, min_size=n, max_size=n)), dtype=np.float32)
    k = draw(st.integers(0, 6))
    intensities = np.array(draw(st.lists(any32, min_size=k, max_size=k)), dtype=np.float32)
    return T[mt.LASER_SCAN](
        header=_header(draw(stamps), draw(frames)), angle_min=draw(any32),
        angle_max=draw(any32), angle_increment=draw(any32), time_increment=draw(any32),
        scan_time=draw(any32), range_min=draw(any32), range_max=draw(any32), ranges=ranges,
        intensities=intensities)


def _vector(draw, kind: str, values=any64):
    names = ("x", "y", "z", "w") if kind == "Quaternion" else ("x", "y", "z")
    return T[f"geometry_msgs/msg/{kind}"](**{n: draw(values) for n in names})


@st.composite
def tf_messages(draw):
    transforms = [
        T["geometry_msgs/msg/TransformStamped"](
            header=_header(draw(stamps), draw(frames)), child_frame_id=draw(frames),
            transform=T["geometry_msgs/msg/Transform"](
                translation=_vector(draw, "Vector3"), rotation=_vector(draw, "Quaternion")))
        for _ in range(draw(st.integers(0, 3)))
    ]
    return T[mt.TF_MESSAGE](transforms=transforms)


@st.composite
def odometries(draw):
    covariance = np.array(draw(st.lists(any64, min_size=36, max_size=36)), dtype=np.float64)
    return T[mt.ODOMETRY](
        header=_header(draw(stamps), draw(frames)), child_frame_id=draw(frames),
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](position=_vector(draw, "Point"),
                                             orientation=_vector(draw, "Quaternion")),
            covariance=covariance),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=_vector(draw, "Vector3"),
                                               angular=_vector(draw, "Vector3")),
            covariance=covariance[::-1].copy()))


MESSAGES = {mt.LASER_SCAN: laser_scans(), mt.TF_MESSAGE: tf_messages(),
            mt.ODOMETRY: odometries()}


# -- the field-by-field comparison ----------------------------------------------------------


def fields(record) -> dict:
    """A record's fields, arrays by dtype and bytes (NaN equal to itself, -0.0 not 0.0)."""
    out = {}
    for name in record.__slots__:
        value = getattr(record, name)
        if isinstance(value, np.ndarray):
            value = (value.dtype.str, value.shape, value.tobytes())
        elif isinstance(value, float):
            value = np.float64(value).tobytes()
        elif name == "transform":
            value = tuple(np.float64(v).tobytes() for v in (*value.translation, *value.rotation))
        out[name] = value
    return {"type": type(record).__name__, **out}


def library_records(msgtype: str, data: bytes, topic: str, where: str):
    """What the library path makes: rosbags' deserialiser, then ``ros_messages.convert``
    (its checks of the transforms included: a raw converter declines what it refuses)."""
    return convert(msgtype, ROS2.deserialize_cdr(data, msgtype), topic, where)


def assert_same(msgtype: str, data: bytes, topic: str = "/t", where: str = "w") -> None:
    """The raw converter gives what the library gives, or falls back where it fails."""
    try:
        expected = [fields(r) for r in library_records(msgtype, data, topic, where)]
    except Exception:
        expected = None
    try:
        got = [fields(r) for r in raw_cdr.CONVERTERS[msgtype](data, topic, where)]
    except Exception:
        got = None
    assert got == expected


@pytest.mark.parametrize("msgtype", HOT)
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_raw_converters_give_the_library_records(msgtype: str, data) -> None:
    msg = data.draw(MESSAGES[msgtype])
    raw = cdr(msg, msgtype)
    assert_same(msgtype, raw)
    assert_same(msgtype, raw, "/tf_static", "x.mcap: /tf_static message 2")
    cut = data.draw(st.integers(0, len(raw) - 1))
    assert_same(msgtype, raw[:cut])  # truncated: both fail
    assert_same(msgtype, raw + b"\x00" * data.draw(st.integers(1, 9)))  # padding: <= 3 ok


def test_a_standard_message_is_read_raw_and_matches() -> None:
    """Guards the comparison itself: a plain scan does not fall back, and the values are
    those put in (from first principles, not from either decoder)."""
    msg = T[mt.LASER_SCAN](
        header=_header((12, 345), "laser"), angle_min=-0.5, angle_max=0.5, angle_increment=0.25,
        time_increment=0.0, scan_time=0.1, range_min=0.125, range_max=8.0,
        ranges=np.array([1.0, 2.5, np.inf, np.nan, 0.0], dtype=np.float32),
        intensities=np.zeros(2, dtype=np.float32))
    (scan,) = raw_cdr.laser_scan(cdr(msg, mt.LASER_SCAN), "/scan", "w")
    assert isinstance(scan, Scan)
    assert scan.stamp_ns == 12_000_000_345 and scan.frame_id == "laser"
    np.testing.assert_array_equal(scan.angles, [-0.5, -0.25, 0.0, 0.25, 0.5])
    np.testing.assert_array_equal(scan.ranges, [1.0, 2.5, np.inf, np.nan, 0.0])
    assert scan.ranges.dtype == np.float64
    assert (scan.range_min, scan.range_max, scan.topic, scan.where) == (0.125, 8.0, "/scan", "w")
    tf = T[mt.TF_MESSAGE](transforms=[T["geometry_msgs/msg/TransformStamped"](
        header=_header((1, 2), "odom"), child_frame_id="base",
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=1.0, y=2.0, z=3.0),
            rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.6, w=0.8)))] * 2)
    a, b = raw_cdr.tf_message(cdr(tf, mt.TF_MESSAGE), "/tf_static", "w")
    assert isinstance(a, TransformStamped) and a.static and (a.parent, a.child) == ("odom", "base")
    assert a.stamp_ns == 1_000_000_002 and (a.where, b.where) == ("w transform 1", "w transform 2")
    assert a.transform.translation == (1.0, 2.0, 3.0)
    assert a.transform.rotation == (0.0, 0.0, 0.6, 0.8)


def test_big_endian_cdr_falls_back() -> None:
    msg = T[mt.TF_MESSAGE](transforms=[])
    big = cdr(msg, mt.TF_MESSAGE, little_endian=False)
    assert big[:2] == b"\x00\x00"
    with pytest.raises(raw_cdr.CdrFallback):
        raw_cdr.tf_message(big, "/tf", "w")


# -- which channels get a raw converter -----------------------------------------------------


@pytest.mark.parametrize("store", [s.name for s in Stores if s.name.startswith("ROS2_")])
def test_the_standard_definitions_are_those_of_every_ros2_distro(store: str) -> None:
    """Every built-in ROS 2 store (``raw_cdr.cdr_types`` relies on it for logs that define
    no types)."""
    fielddefs = get_typestore(getattr(Stores, store)).fielddefs
    for msgtype in HOT:
        assert raw_cdr.raw_converter(fielddefs, msgtype) is raw_cdr.CONVERTERS[msgtype]


def test_a_different_definition_or_an_unknown_type_gets_no_raw_converter() -> None:
    fielddefs = dict(ROS2.fielddefs)
    assert raw_cdr.raw_converter(fielddefs, mt.POSE_STAMPED) is None
    assert raw_cdr.raw_converter(fielddefs, "foxglove.LaserScan") is None
    extra = get_types_from_msg(
        "std_msgs/Header header\nfloat32 angle_min\nfloat32 angle_max\nfloat32 angle_increment\n"
        "float32 time_increment\nfloat32 scan_time\nfloat32 range_min\nfloat32 range_max\n"
        "float32[] ranges\nfloat32[] intensities\nuint8 quality\n", mt.LASER_SCAN)
    assert raw_cdr.raw_converter({**fielddefs, **extra}, mt.LASER_SCAN) is None
    wide = get_types_from_msg("float64 x\nfloat64 y\nfloat32 z\n", "geometry_msgs/msg/Vector3")
    assert raw_cdr.raw_converter({**fielddefs, **wide}, mt.TF_MESSAGE) is None
    assert raw_cdr.raw_converter({**fielddefs, **wide}, mt.LASER_SCAN) is not None
    bounded = get_types_from_msg("builtin_interfaces/Time stamp\nstring<=8 frame_id\n",
                                 "std_msgs/msg/Header")
    assert raw_cdr.raw_converter({**fielddefs, **bounded}, mt.ODOMETRY) is None


# -- through the readers: files written by mcap's and rosbags' writers ----------------------


def events(path: Path, raw: bool, monkeypatch: pytest.MonkeyPatch, **options) -> list[dict]:
    """The read's records (as :func:`fields`), with or without the raw converters."""
    with monkeypatch.context() as patch:
        if not raw:
            patch.setattr(mcap_log, "raw_converter", lambda fielddefs, msgtype: None)
            patch.setattr(rosbag_log, "cdr_converter", lambda types, msgtype: None)
        with open_log(path, ReadOptions(**options), None) as reader:
            return [fields(e) for e in reader.events()]


def write_mcap(path: Path, messages: list[tuple[str, str, bytes]], definitions=None,
               compression=CompressionType.ZSTD) -> Path:
    """``(topic, msgtype, cdr)`` in an MCAP file, log times 1, 2, 3... ns."""
    with path.open("wb") as stream:
        writer = Writer(stream, chunk_size=2048, compression=compression)
        writer.start(profile="ros2", library="test")
        channels: dict[str, int] = {}
        for i, (topic, msgtype, data) in enumerate(messages, start=1):
            if topic not in channels:
                text = (definitions or {}).get(msgtype) or ROS2.generate_msgdef(msgtype)[0]
                schema = writer.register_schema(msgtype, "ros2msg", text.encode())
                channels[topic] = writer.register_channel(topic, "cdr", schema)
            writer.add_message(channels[topic], i, data, i)
        writer.finish()
    return path


TOPICS = {mt.LASER_SCAN: "/scan", mt.TF_MESSAGE: "/tf", mt.ODOMETRY: "/odom"}


@st.composite
def logs(draw):
    """A little log: a static mount, then scans, TF and odometry in some order."""
    out = []
    for _ in range(draw(st.integers(1, 12))):
        msgtype = draw(st.sampled_from(HOT))
        out.append((TOPICS[msgtype], msgtype, cdr(draw(MESSAGES[msgtype]),
                                                                  msgtype)))
    return out


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(log=logs(), compression=st.sampled_from([CompressionType.ZSTD, CompressionType.LZ4,
                                                CompressionType.NONE]))
def test_mcap_reads_give_the_library_records(log, compression, monkeypatch) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = write_mcap(Path(tmp) / "h.mcap", log, compression=compression)
        for skip_bad in (True, False):
            try:
                expected = events(path, False, monkeypatch, skip_bad=skip_bad)
            except InputError as err:
                with pytest.raises(InputError) as raised:
                    events(path, True, monkeypatch, skip_bad=skip_bad)
                assert str(raised.value) == str(err)
            else:
                assert events(path, True, monkeypatch, skip_bad=skip_bad) == expected


@pytest.mark.parametrize("storage", ["MCAP", "SQLITE3"])
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                HealthCheck.function_scoped_fixture])
@given(log=logs())
def test_rosbags_writer_bags_give_the_library_records(log, storage: str,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Bag2Writer

    scan = T[mt.LASER_SCAN](
        header=_header((5, 0), "laser"), angle_min=-1.0, angle_max=1.0, angle_increment=0.5,
        time_increment=0.0, scan_time=0.1, range_min=0.1, range_max=10.0,
        ranges=np.arange(5, dtype=np.float32), intensities=np.zeros(0, dtype=np.float32))
    log = [*log, ("/scan", mt.LASER_SCAN, cdr(scan, mt.LASER_SCAN))]
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        with Bag2Writer(bag, version=9, storage_plugin=getattr(StoragePlugin, storage)) as writer:
            connections = {}
            for i, (topic, msgtype, data) in enumerate(log, start=1):
                if topic not in connections:
                    connections[topic] = writer.add_connection(topic, msgtype, typestore=ROS2)
                writer.write(connections[topic], i, data)
        expected = events(bag, False, monkeypatch, skip_bad=True)
        assert events(bag, True, monkeypatch, skip_bad=True) == expected
    assert any(e["type"] == "Scan" and e["stamp_ns"] == 5 * 10**9 for e in expected)


def test_a_non_standard_definition_is_read_by_the_library(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    text = ("std_msgs/Header header\nfloat32 angle_min\nfloat32 angle_max\n"
            "float32 angle_increment\nfloat32 time_increment\nfloat32 scan_time\n"
            "float32 range_min\nfloat32 range_max\nfloat32[] ranges\nfloat32[] intensities\n"
            "uint8 quality\n")
    store = get_typestore(Stores.EMPTY)
    store.register({**ROS2.fielddefs, **get_types_from_msg(text, mt.LASER_SCAN)})
    scan = store.types[mt.LASER_SCAN](
        header=store.types["std_msgs/msg/Header"](
            stamp=store.types["builtin_interfaces/msg/Time"](sec=3, nanosec=0), frame_id="l"),
        angle_min=0.0, angle_max=0.2, angle_increment=0.1, time_increment=0.0, scan_time=0.1,
        range_min=0.1, range_max=5.0, ranges=np.ones(3, dtype=np.float32),
        intensities=np.zeros(0, dtype=np.float32), quality=7)
    path = write_mcap(tmp_path / "odd.mcap", [("/scan", mt.LASER_SCAN,
                                               bytes(store.serialize_cdr(scan, mt.LASER_SCAN)))],
                      {mt.LASER_SCAN: store.generate_msgdef(mt.LASER_SCAN)[0]})
    file = McapFile(path, path.name)
    try:
        (stream,) = file._streams({"/scan"}).values()
    finally:
        file.close()
    assert stream.raw is None
    (record,) = events(path, True, monkeypatch)
    assert record["type"] == "Scan" and record["stamp_ns"] == 3 * 10**9


def test_a_truncated_message_gives_the_same_error(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    scan = T[mt.LASER_SCAN](
        header=_header((3, 0), "laser"), angle_min=0.0, angle_max=0.2, angle_increment=0.1,
        time_increment=0.0, scan_time=0.1, range_min=0.1, range_max=5.0,
        ranges=np.ones(30, dtype=np.float32), intensities=np.zeros(0, dtype=np.float32))
    data = cdr(scan, mt.LASER_SCAN)
    path = write_mcap(tmp_path / "cut.mcap", [("/scan", mt.LASER_SCAN, data[:60])])
    file = McapFile(path, path.name)
    try:
        (stream,) = file._streams({"/scan"}).values()
    finally:
        file.close()
    assert stream.raw is raw_cdr.laser_scan  # the raw path is the one tried first
    messages = []
    for raw in (False, True):
        with pytest.raises(InputError) as raised:
            events(path, raw, monkeypatch)
        messages.append(str(raised.value))
    assert messages[0] == messages[1]
    assert messages[1].startswith("cut.mcap: /scan message 1: cannot decode sensor_msgs/msg/"
                                  "LaserScan: ") and "\n" not in messages[1]


def test_a_non_finite_transform_is_the_same_bad_record(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    tf = T[mt.TF_MESSAGE](transforms=[T["geometry_msgs/msg/TransformStamped"](
        header=_header((1, 0), "odom"), child_frame_id="base",
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=float("nan"), y=0.0, z=0.0),
            rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))])
    scan = T[mt.LASER_SCAN](
        header=_header((1, 0), "base"), angle_min=0.0, angle_max=0.2, angle_increment=0.1,
        time_increment=0.0, scan_time=0.1, range_min=0.1, range_max=5.0,
        ranges=np.ones(3, dtype=np.float32), intensities=np.zeros(0, dtype=np.float32))
    path = write_mcap(tmp_path / "nan.mcap", [("/tf", mt.TF_MESSAGE, cdr(tf, mt.TF_MESSAGE)),
                                              ("/scan", mt.LASER_SCAN, cdr(scan, mt.LASER_SCAN))])
    messages = []
    for raw in (False, True):
        with pytest.raises(InputError) as raised:
            events(path, raw, monkeypatch)
        messages.append(str(raised.value))
    assert messages[0] == messages[1] and "non-finite transform" in messages[1]


# -- every MCAP and ROS 2 bag of the project and of ../shared/real_logs ----------------------


def _mcap_files() -> list[Path]:
    files = sorted((ROOT / "sample_logs").glob("**/*.mcap"))
    files += sorted((REAL).glob("**/*.mcap")) if REAL.is_dir() else []
    return files


@pytest.mark.parametrize("path", _mcap_files(), ids=lambda p: p.name)
def test_every_hot_message_of_the_real_mcap_files(path: Path) -> None:
    file = McapFile(path, path.name)
    try:
        topics = [t.name for t in file.topics() if t.msgtype in HOT]
        checked = 0
        for stream, data in file.messages(set(topics)):
            assert stream.raw is raw_cdr.CONVERTERS[stream.msgtype]
            where = f"{path.name}: {stream.topic}"
            expected = [fields(r) for r in library_records(stream.msgtype, data, stream.topic,
                                                           where)]
            assert [fields(r) for r in stream.raw(data, stream.topic, where)] == expected
            checked += 1
    finally:
        file.close()
    assert checked > 100


def _bags() -> list[Path]:
    bags = [ROOT / "sample_logs" / "building_ros2"]
    if REAL.is_dir():
        bags += sorted(p for p in REAL.iterdir() if (p / "metadata.yaml").is_file())
    return bags


@pytest.mark.parametrize("bag", _bags(), ids=lambda p: p.name)
def test_every_hot_message_of_the_ros2_bags(bag: Path) -> None:
    """sqlite3 storage too: each LaserScan, TFMessage and Odometry is read raw, and its
    records are, field by field, those of the bag's own rosbags decoder + ``convert``."""
    with open_log(bag, ReadOptions(), None) as reader:
        container = reader._opened()
        topics = {t.name for t in container.topics() if t.msgtype in HOT}
        checked = 0
        for stream, data in container.messages(topics):
            assert stream.raw is raw_cdr.CONVERTERS[stream.msgtype]
            where = f"{bag.name}: {stream.topic}"
            expected = [fields(r) for r in convert(stream.msgtype, stream.decode(data),
                                                   stream.topic, where)]
            assert [fields(r) for r in stream.raw(data, stream.topic, where)] == expected
            checked += 1
    assert checked > 100


@pytest.mark.parametrize("bag", _bags(), ids=lambda p: p.name)
def test_every_ros2_bag_reads_as_the_library_reads_it(bag: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    expected = events(bag, False, monkeypatch)
    assert len(expected) > 100
    assert events(bag, True, monkeypatch) == expected
    kinds = {e["type"] for e in expected}
    assert "Scan" in kinds and kinds & {"TransformStamped", "PoseStamped"}


def test_odometry_record(tmp_path: Path) -> None:
    odom = T[mt.ODOMETRY](
        header=_header((7, 5), "odom"), child_frame_id="base_footprint",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=1.5, y=-2.0, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=1.0, w=0.0)),
            covariance=np.zeros(36)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](
                linear=T["geometry_msgs/msg/Vector3"](x=0.1, y=0.0, z=0.0),
                angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.2)),
            covariance=np.zeros(36)))
    (pose,) = raw_cdr.odometry(cdr(odom, mt.ODOMETRY), "/odom", "w")
    assert isinstance(pose, PoseStamped)
    assert (pose.stamp_ns, pose.frame_id, pose.child_frame) == (7_000_000_005, "odom",
                                                                "base_footprint")
    assert pose.transform.translation == (1.5, -2.0, 0.0)
    assert pose.transform.rotation == (0.0, 0.0, 1.0, 0.0)


@pytest.mark.parametrize("path", [ROOT / "sample_logs" / "building.mcap",
                                  ROOT / "sample_logs" / "building.bag", *_bags()],
                         ids=lambda p: p.name)
def test_describe_and_read_leave_the_hot_types_to_the_raw_decoders(
        path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """describe()'s peek takes the raw converters' records too, so a build never has rosbags
    decode (nor generate the deserialiser of) a standard LaserScan, TFMessage or Odometry;
    the description and the records are those of the library path."""
    from gridmap_cli.readers import raw_ros1, typestore

    decoded: list[str] = []

    def counting_bind(deserialize, msgtype):
        decode = typestore.bind(deserialize, msgtype)

        def counted(data: bytes):
            decoded.append(msgtype)
            return decode(data)

        return counted

    def read() -> tuple:
        with open_log(path, ReadOptions(), None) as reader:
            info = reader.describe()
            records = [fields(e) for e in reader.events()]
        return sorted(info.tf_edges), info.frames, info.first_scan_frame, records

    with monkeypatch.context() as patch:
        for module in (mcap_log, rosbag_log):
            patch.setattr(module, "bind", counting_bind)
        raw = read()
        assert decoded == []
        patch.setattr(mcap_log, "raw_converter", lambda fielddefs, msgtype: None)
        patch.setattr(rosbag_log, "cdr_converter", lambda types, msgtype: None)
        patch.setattr(raw_ros1, "converter_for", lambda *args: None)
        library = read()
        assert len(decoded) > 100  # the library path decoded every message
    assert raw == library
    assert raw[0] and raw[2] and len(raw[3]) > 100


@pytest.mark.parametrize("fallback", [False, True])
def test_a_bag_without_definitions_loads_the_builtin_store_only_for_a_fallback(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fallback: bool) -> None:
    """An sqlite3 bag that defines none of its types (older bags, the TurtleBot 4's): the
    raw converters read its hot types without rosbags' built-in store (0.07 s to load),
    which is loaded at the first message that falls back (here a big-endian one); the
    records are the library path's either way."""
    import sqlite3

    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Bag2Writer

    from gridmap_cli.readers import typestore

    scan = T[mt.LASER_SCAN](
        header=_header((5, 0), "laser"), angle_min=-1.0, angle_max=1.0, angle_increment=0.5,
        time_increment=0.0, scan_time=0.1, range_min=0.1, range_max=10.0,
        ranges=np.arange(5, dtype=np.float32), intensities=np.zeros(0, dtype=np.float32))
    tf = T[mt.TF_MESSAGE](transforms=[T["geometry_msgs/msg/TransformStamped"](
        header=_header((5, 0), "odom"), child_frame_id="laser",
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=1.0, y=2.0, z=0.0),
            rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.6, w=0.8)))])
    log = [("/tf", mt.TF_MESSAGE, cdr(tf, mt.TF_MESSAGE, little_endian=not fallback)),
           ("/scan", mt.LASER_SCAN, cdr(scan, mt.LASER_SCAN))]
    bag = tmp_path / "bag"
    with Bag2Writer(bag, version=8, storage_plugin=StoragePlugin.SQLITE3) as writer:
        connections = {}
        for i, (topic, msgtype, data) in enumerate(log, start=1):
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=ROS2)
            writer.write(connections[topic], i, data)
    (db,) = bag.glob("*.db3")
    with sqlite3.connect(db) as connection:
        connection.execute("DELETE FROM message_definitions")
    connection.close()
    loads: list[str | None] = []
    build = typestore._build_typestore

    def counted(label, definitions, needed, ros_distro):
        loads.append(ros_distro)
        return build(label, definitions, needed, ros_distro)

    monkeypatch.setattr(typestore, "_TYPESTORES", {})
    monkeypatch.setattr(typestore, "_build_typestore", counted)
    raw = events(bag, True, monkeypatch)
    assert len(loads) == (1 if fallback else 0)
    assert events(bag, False, monkeypatch) == raw
    assert [r["type"] for r in raw] == ["TransformStamped", "Scan"]
    assert raw[0]["child"] == "laser" and raw[1]["stamp_ns"] == 5 * 10**9
