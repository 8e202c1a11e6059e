"""Bare MCAP files written with mcap's Writer (CDR via rosbags, Foxglove JSON), read back."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import CompressionType, IndexType, Writer
from rosbags.typesys import Stores, get_typestore

from gridmap_cli.core.records import PoseStamped, Scan, TransformStamped
from gridmap_cli.errors import FormatError, InputError
from gridmap_cli.readers.base import ReadOptions, ReadPlan
from gridmap_cli.readers.foxglove_messages import scan_origin_frame
from gridmap_cli.readers.mcap_log import McapReader

ROS2 = get_typestore(Stores.ROS2_HUMBLE)
T0 = 1_700_000_000 * 10**9


def _stamp(ns: int):
    return ROS2.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)


def _header(ns: int, frame: str):
    return ROS2.types["std_msgs/msg/Header"](stamp=_stamp(ns), frame_id=frame)


def laser(ns: int, n: int, angle_min: float):
    return ROS2.types["sensor_msgs/msg/LaserScan"](
        header=_header(ns, "laser"), angle_min=angle_min, angle_max=angle_min + 0.02 * (n - 1),
        angle_increment=0.02, time_increment=0.0, scan_time=0.1, range_min=0.1,
        range_max=12.0, ranges=np.linspace(1.0, 2.0, n, dtype=np.float32),
        intensities=np.zeros(0, dtype=np.float32),
    )


def tf(ns: int, parent: str, child: str, x: float):
    t = ROS2.types
    return t["tf2_msgs/msg/TFMessage"](transforms=[t["geometry_msgs/msg/TransformStamped"](
        header=_header(ns, parent), child_frame_id=child,
        transform=t["geometry_msgs/msg/Transform"](
            translation=t["geometry_msgs/msg/Vector3"](x=x, y=0.0, z=0.0),
            rotation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))])


def write_cdr_mcap(path: Path, compression=CompressionType.ZSTD, n: int = 8, chunk_size: int = 4096,
                   summary: bool = True, chunking: bool = True, extra_scan: str | None = None,
                   idl_schema: bool = False) -> Path:
    kw = {}
    if not summary:
        kw = dict(index_types=IndexType.NONE, repeat_channels=False, repeat_schemas=False,
                  use_statistics=False, use_summary_offsets=False)
    with path.open("wb") as stream:
        writer = Writer(stream, chunk_size=chunk_size, compression=compression,
                        use_chunking=chunking, **kw)
        writer.start(profile="ros2", library="test")
        channels = {}

        def channel(topic: str, msgtype: str) -> int:
            if topic not in channels:
                text, _ = ROS2.generate_msgdef(msgtype, ros_version=2)
                schema = writer.register_schema(msgtype, "ros2msg", text.encode())
                channels[topic] = writer.register_channel(topic, "cdr", schema)
            return channels[topic]

        def put(topic: str, msgtype: str, log_time: int, msg) -> None:
            writer.add_message(channel(topic, msgtype), log_time, ROS2.serialize_cdr(msg, msgtype),
                               log_time)

        put("/tf_static", "tf2_msgs/msg/TFMessage", T0, tf(T0, "base_link", "laser", 0.2))
        for i in range(n):
            ns = T0 + i * 100_000_000 + 3
            put("/tf", "tf2_msgs/msg/TFMessage", ns, tf(ns, "odom", "base_link", 0.1 * i))
            put("/scan", "sensor_msgs/msg/LaserScan", ns + 10, laser(ns, 20 + i, -0.3 - 0.01 * i))
            if extra_scan:
                put(extra_scan, "sensor_msgs/msg/LaserScan", ns + 11, laser(ns, 5, 0.0))
        writer.finish()
    return path


def check_cdr(events: list, n: int = 8) -> None:
    scans = [e for e in events if isinstance(e, Scan)]
    assert len(scans) == n
    for i, scan in enumerate(scans):
        assert scan.stamp_ns == T0 + i * 100_000_000 + 3
        assert scan.ranges.size == 20 + i
        assert scan.angles[0] == pytest.approx(-0.3 - 0.01 * i, abs=1e-6)
        assert scan.angles[-1] == pytest.approx(-0.3 - 0.01 * i + 0.02 * (19 + i), abs=1e-5)
        np.testing.assert_allclose(scan.ranges, np.linspace(1, 2, 20 + i), atol=1e-6)
        assert (scan.range_min, scan.range_max) == (pytest.approx(0.1), 12.0)
        assert scan.where.endswith(f".mcap: /scan message {i + 1}")
    tfs = [e for e in events if isinstance(e, TransformStamped)]
    assert len(tfs) == n + 1 and tfs[0].static and not any(t.static for t in tfs[1:])
    stamps = [e.stamp_ns for e in events]
    assert stamps == sorted(stamps)


@pytest.mark.parametrize("compression", [CompressionType.ZSTD, CompressionType.LZ4,
                                         CompressionType.NONE])
def test_cdr_round_trip(tmp_path: Path, compression) -> None:
    path = write_cdr_mcap(tmp_path / "run.mcap", compression)
    with McapReader(path, ReadOptions()) as reader:
        events = list(reader.events())
        info = reader.describe()
    check_cdr(events)
    assert reader.read_stats.warnings == []
    assert {t.name: t.count for t in info.topics} == {"/tf_static": 1, "/tf": 8, "/scan": 8}
    assert info.start_ns == T0 and info.end_ns == T0 + 7 * 100_000_000 + 13
    assert set(info.frames) == {"base_link -> laser (static)", "odom -> base_link"}


@pytest.mark.parametrize("chunking", [True, False])
def test_without_summary_reads_linearly(tmp_path: Path, chunking: bool) -> None:
    path = write_cdr_mcap(tmp_path / "nosum.mcap", summary=False, chunking=chunking)
    with McapReader(path, ReadOptions()) as reader:
        events = list(reader.events())
        info = reader.describe()
    check_cdr(events)
    assert {t.name: t.count for t in info.topics}["/scan"] == 8


def test_truncated_file_reads_the_messages_before_the_damage(tmp_path: Path) -> None:
    path = write_cdr_mcap(tmp_path / "run.mcap", n=40, chunk_size=2000)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with McapReader(cut, ReadOptions()) as reader:
        events = list(reader.events())
    scans = [e for e in events if isinstance(e, Scan)]
    assert 0 < len(scans) < 40
    assert [s.stamp_ns for s in scans] == [T0 + i * 100_000_000 + 3 for i in range(len(scans))]
    assert any("damaged or truncated at byte" in w for w in reader.read_stats.warnings)


def test_garbage_and_empty(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(FormatError, match="not an MCAP file"):
        McapReader(bad, ReadOptions())
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(InputError, match="empty file"):
        McapReader(empty, ReadOptions())
    header_only = tmp_path / "short.mcap"
    header_only.write_bytes(write_cdr_mcap(tmp_path / "x.mcap").read_bytes()[:9])
    with McapReader(header_only, ReadOptions()) as reader, pytest.raises(
        InputError, match=r"truncated at byte 8 of 9 .*before any channel"
    ):
        list(reader.events())


def test_scan_topic_choice(tmp_path: Path) -> None:
    path = write_cdr_mcap(tmp_path / "two.mcap", extra_scan="/scan_rear")
    with McapReader(path, ReadOptions()) as reader, pytest.raises(
        InputError, match=r"several laser scan topics \(/scan, /scan_rear\)"
    ):
        list(reader.events())
    with McapReader(path, ReadOptions(scan_topics=("/scan_rear",))) as reader:
        scans = [e for e in reader.events() if isinstance(e, Scan)]
    assert len(scans) == 8 and {s.topic for s in scans} == {"/scan_rear"}
    with McapReader(path, ReadOptions(scan_topics=("/x",))) as reader, pytest.raises(
        InputError, match="scan topics present: /scan, /scan_rear"
    ):
        list(reader.events())


def test_corrupt_cdr_message(tmp_path: Path) -> None:
    path = tmp_path / "bad.mcap"
    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start(profile="ros2")
        text, _ = ROS2.generate_msgdef("sensor_msgs/msg/LaserScan", ros_version=2)
        schema = writer.register_schema("sensor_msgs/msg/LaserScan", "ros2msg", text.encode())
        chan = writer.register_channel("/scan", "cdr", schema)
        writer.add_message(chan, T0, b"\x00\x01\x00\x00\x05", T0)
        writer.add_message(chan, T0 + 1, ROS2.serialize_cdr(laser(T0 + 1, 4, 0.0),
                                                               "sensor_msgs/msg/LaserScan"), T0)
        writer.finish()
    with McapReader(path, ReadOptions()) as reader, pytest.raises(
        InputError, match=r"bad\.mcap: /scan message 1: cannot decode"
    ):
        list(reader.events())
    with McapReader(path, ReadOptions(skip_bad=True)) as reader:
        assert len(list(reader.events())) == 1
        assert reader.read_stats.skipped_bad == 1


def _fox_time(ns: int) -> dict:
    return {"sec": ns // 10**9, "nsec": ns % 10**9}


def test_foxglove_json_channels(tmp_path: Path) -> None:
    path = tmp_path / "fox.mcap"
    with path.open("wb") as stream:
        writer = Writer(stream, compression=CompressionType.LZ4)
        writer.start()

        def chan(topic: str, name: str) -> int:
            schema = writer.register_schema(name, "jsonschema", b"{}")
            return writer.register_channel(topic, "json", schema)

        scan_c = chan("/lidar", "foxglove.LaserScan")
        tf_c = chan("/tf", "foxglove.FrameTransforms")
        static_c = chan("/tf_static", "foxglove.FrameTransform")
        pose_c = chan("/pose", "foxglove.PoseInFrame")

        def put(c: int, ns: int, obj: dict) -> None:
            writer.add_message(c, ns, json.dumps(obj).encode(), ns)

        put(static_c, T0, {"timestamp": _fox_time(T0), "parent_frame_id": "base",
                           "child_frame_id": "lidar", "translation": {"x": 0.1, "y": 0, "z": 0},
                           "rotation": {"x": 0, "y": 0, "z": 0, "w": 1}})
        for i in range(3):
            ns = T0 + 10**8 * (i + 1)
            put(tf_c, ns, {"transforms": [{"timestamp": _fox_time(ns), "parent_frame_id": "odom",
                                           "child_frame_id": "base",
                                           "translation": {"x": i, "y": 0, "z": 0},
                                           "rotation": {"x": 0, "y": 0, "z": 0, "w": 1}}]})
            put(pose_c, ns, {"timestamp": _fox_time(ns), "frame_id": "odom",
                             "pose": {"position": {"x": i, "y": 0, "z": 0},
                                      "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}})
            put(scan_c, ns + 1, {
                "timestamp": _fox_time(ns), "frame_id": "lidar",
                "pose": {"position": {"x": 0, "y": 0, "z": 0.5 * (i == 2)},
                         "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}},
                "start_angle": -math.pi / 2, "end_angle": math.pi / 2,
                "ranges": [1.0 + k for k in range(5 + i)], "intensities": []})
        writer.finish()
    with McapReader(path, ReadOptions()) as reader:
        events = list(reader.events(ReadPlan(odom_topic="/pose")))
        info = reader.describe()
    scans = [e for e in events if isinstance(e, Scan)]
    assert [s.ranges.size for s in scans] == [5, 6, 7]
    for scan in scans:
        assert scan.angles[0] == pytest.approx(-math.pi / 2)
        assert scan.angles[-1] == pytest.approx(math.pi / 2)
    assert scans[0].frame_id == "lidar" and scans[2].frame_id == scan_origin_frame("lidar",
                                                                                   "/lidar")
    tfs = [e for e in events if isinstance(e, TransformStamped)]
    assert tfs[0].static and (tfs[0].parent, tfs[0].child) == ("base", "lidar")
    assert tfs[-1].child == scans[2].frame_id and tfs[-1].transform.translation == (0, 0, 0.5)
    poses = [e for e in events if isinstance(e, PoseStamped)]
    assert [p.transform.translation[0] for p in poses] == [0, 1, 2]
    assert info.scan_topics == ["/lidar"]
    assert {t.name: t.msgtype for t in info.topics}["/lidar"] == "foxglove.LaserScan"
    assert "base -> lidar (static)" in info.frames


def _chunk_offsets(path: Path) -> list[int]:
    from mcap.reader import SeekingReader

    with path.open("rb") as stream:
        return [c.chunk_start_offset for c in SeekingReader(stream).get_summary().chunk_indexes]


def with_bad_crc(path: Path, chunk: int) -> Path:
    """A copy of ``path`` whose chunk number ``chunk`` has a wrong CRC (its data intact)."""
    data = bytearray(path.read_bytes())
    # opcode, record length, message start and end time, uncompressed size: then the CRC
    data[_chunk_offsets(path)[chunk] + 1 + 8 + 8 + 8 + 8] ^= 0x5A
    bad = path.with_name(f"crc{chunk}-{path.name}")
    bad.write_bytes(bytes(data))
    return bad


@pytest.mark.parametrize("summary", [True, False])
def test_chunk_with_a_wrong_crc_stops_the_read_with_a_warning(tmp_path: Path,
                                                              summary: bool) -> None:
    path = write_cdr_mcap(tmp_path / "run.mcap", n=40, chunk_size=2000)
    offsets = _chunk_offsets(path)
    assert len(offsets) >= 4
    bad = with_bad_crc(path, 2)
    if not summary:  # the same damage, in a file whose summary is cut off
        bad.write_bytes(bad.read_bytes()[: offsets[-1] + 10])
    with McapReader(bad, ReadOptions()) as reader:
        events = list(reader.events())
    scans = [e for e in events if isinstance(e, Scan)]
    assert 0 < len(scans) < 40  # the scans of the chunks before the bad one
    assert [s.stamp_ns for s in scans] == [T0 + i * 100_000_000 + 3 for i in range(len(scans))]
    (warning,) = [w for w in reader.read_stats.warnings if "stopped reading" in w]
    assert "crc validation failed" in warning and warning.startswith(bad.name)


def test_wrong_crc_of_the_only_chunk_refuses_the_file(tmp_path: Path) -> None:
    bad = with_bad_crc(write_cdr_mcap(tmp_path / "run.mcap", chunk_size=1 << 20), 0)
    with McapReader(bad, ReadOptions()) as reader:
        assert list(reader.events()) == []
    assert any("crc validation failed" in w for w in reader.read_stats.warnings)


@pytest.mark.parametrize("keep", ["header", "half of its only chunk"])
def test_file_cut_before_its_channels_is_truncated(tmp_path: Path, keep: str) -> None:
    path = write_cdr_mcap(tmp_path / "run.mcap", chunk_size=1 << 20)
    (chunk_at,) = _chunk_offsets(path)
    data = path.read_bytes()
    size = chunk_at if keep == "header" else chunk_at + 200
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:size])
    with McapReader(cut, ReadOptions()) as reader:
        with pytest.raises(InputError, match=rf"cut\.mcap: the file is damaged or truncated at "
                                             rf"byte {chunk_at} of {size} .*before any channel"):
            list(reader.events())
        info = reader.describe()
    assert info.topics == [] and any("truncated at byte" in note for note in info.notes)


def test_error_lines_cut_a_long_schema_name(tmp_path: Path) -> None:
    path = tmp_path / "long.mcap"
    name = "pkg/msg/" + "X" * 2400
    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start(profile="ros2")
        schema = writer.register_schema(name, "ros2msg", b"int32 x")
        writer.add_message(writer.register_channel("/odd", "cdr", schema), T0, b"\0" * 8, T0)
        writer.finish()
    with McapReader(path, ReadOptions()) as reader, pytest.raises(InputError) as err:
        list(reader.events())
    assert "no LaserScan topic" in str(err.value) and len(str(err.value)) < 300
    assert f"/odd ({name[:40]}" in str(err.value)  # the name cut: its start...
    assert str(err.value).endswith("X" * 20 + ")") and "X...X" in str(err.value)  # ...its end
    assert "X" * 80 not in str(err.value)


def test_progress_counts_the_messages_the_read_visits(tmp_path: Path) -> None:
    for summary in (True, False):
        path = write_cdr_mcap(tmp_path / f"run-{summary}.mcap", n=12, chunk_size=1500,
                              summary=summary, extra_scan="/other")
        with McapReader(path, ReadOptions(scan_topics=("/scan",))) as reader:
            events = reader.events()
            first = reader.progress()
            seen = [(reader.progress().done, reader.progress().total) for _ in events]
            last = reader.progress()
        # /tf_static 1 + /tf 12 + /scan 12; the 12 messages of /other are not visited
        assert (first.done, first.total, first.unit) == (0, 25, "messages")
        assert {total for _, total in seen} == {25}
        assert [done for done, _ in seen] == sorted(done for done, _ in seen)
        assert (last.done, last.total) == (25, 25)



def test_the_reader_checks_the_first_bytes_detection_read_instead_of_reading_them_again(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """open_log reads a file's first bytes once, to tell its format, and hands them to the
    reader: shown here by handing it other bytes than the file's (a real MCAP)."""
    from gridmap_cli.errors import FormatError
    from gridmap_cli.readers import registry

    path = Path(__file__).resolve().parents[2] / "sample_logs" / "building.mcap"
    with registry.open_log(path, ReadOptions()) as reader:
        assert reader.describe().scan_topics == ["/scan"]
    monkeypatch.setattr(registry, "_detect", lambda p: ("mcap", b"#ROSBAG V2.0\n"))
    with pytest.raises(FormatError, match="bad magic bytes"):
        registry.open_log(path, ReadOptions())
