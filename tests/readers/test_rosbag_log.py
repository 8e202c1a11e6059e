"""ROS 1 and ROS 2 bags written with rosbags' own writers, read back exactly."""

from __future__ import annotations

import itertools
import os
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from gridmap_cli.core.records import PoseStamped, Scan, TransformStamped
from gridmap_cli.errors import FormatError, InputError
from gridmap_cli.readers.base import ReadOptions, ReadPlan
from gridmap_cli.readers.rosbag_log import Rosbag1Reader, Rosbag2Reader

ROS1 = get_typestore(Stores.EMPTY)
ROS1.register(get_typestore(Stores.ROS1_NOETIC).fielddefs)
ROS1.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                 "tf2_msgs/msg/TFMessage"))
ROS2 = get_typestore(Stores.ROS2_HUMBLE)
SEC = 1_700_000_000


def _header(store, stamp_ns: int, frame: str):
    t = store.types
    stamp = t["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    if store is ROS1:
        return t["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)
    return t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)


def laser_msg(store, stamp_ns: int, n: int, angle_min: float, frame: str = "laser"):
    inc = 0.01
    return store.types["sensor_msgs/msg/LaserScan"](
        header=_header(store, stamp_ns, frame),
        angle_min=angle_min, angle_max=angle_min + inc * (n - 1), angle_increment=inc,
        time_increment=0.0, scan_time=0.1, range_min=0.05, range_max=20.0,
        ranges=(np.arange(n, dtype=np.float32) * 0.01 + 1.0),
        intensities=np.zeros(0, dtype=np.float32),
    )


def _pose(store, x: float, y: float):
    t = store.types
    return t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
        orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
    )


def odom_msg(store, stamp_ns: int, x: float):
    t = store.types
    return t["nav_msgs/msg/Odometry"](
        header=_header(store, stamp_ns, "odom"), child_frame_id="base_link",
        pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(store, x, 0.5),
                                                        covariance=np.zeros(36)),
        twist=t["geometry_msgs/msg/TwistWithCovariance"](
            twist=t["geometry_msgs/msg/Twist"](
                linear=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                angular=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)),
            covariance=np.zeros(36)),
    )


def tf_msg(store, stamp_ns: int, parent: str, child: str, x: float):
    t = store.types
    ts = t["geometry_msgs/msg/TransformStamped"](
        header=_header(store, stamp_ns, parent), child_frame_id=child,
        transform=t["geometry_msgs/msg/Transform"](
            translation=t["geometry_msgs/msg/Vector3"](x=x, y=0.0, z=0.0),
            rotation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
    )
    return t["tf2_msgs/msg/TFMessage"](transforms=[ts])


def simulated_messages(store, n_scans: int = 6, scan_topics=("/scan",)):
    """(topic, msgtype, log_time, msg) of a small run; scans vary in beam count and start."""
    out = [("/tf_static", "tf2_msgs/msg/TFMessage", SEC * 10**9,
            tf_msg(store, SEC * 10**9, "base_link", "/laser", 0.2))]
    for i in range(n_scans):
        stamp = SEC * 10**9 + i * 100_000_000 + 7
        out.append(("/odom", "nav_msgs/msg/Odometry", stamp + 1, odom_msg(store, stamp, 0.1 * i)))
        out.append(("/tf", "tf2_msgs/msg/TFMessage", stamp + 1,
                    tf_msg(store, stamp, "odom", "base_link", 0.1 * i)))
        for topic in scan_topics:
            # receive time later than the header stamp: Scan.stamp_ns must be the header one
            out.append((topic, "sensor_msgs/msg/LaserScan", stamp + 5_000_000,
                        laser_msg(store, stamp, 10 + i, -0.5 + 0.1 * i)))
    return sorted(out, key=lambda m: m[2])


def write_bag1(path: Path, compression: str | None = None, **kw) -> Path:
    writer = Writer1(path)
    if compression:
        writer.set_compression(getattr(Writer1.CompressionFormat, compression.upper()))
    with writer:
        conns = {}
        for topic, msgtype, stamp, msg in simulated_messages(ROS1, **kw):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ROS1)
            writer.write(conns[topic], stamp, ROS1.serialize_ros1(msg, msgtype))
    return path


def write_bag2(path: Path, storage: str = "sqlite3", definitions: bool = True, **kw) -> Path:
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    with Writer2(path, version=9, storage_plugin=plugin) as writer:
        conns = {}
        for topic, msgtype, stamp, msg in simulated_messages(ROS2, **kw):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ROS2)
            writer.write(conns[topic], stamp, ROS2.serialize_cdr(msg, msgtype))
    if not definitions:
        (db,) = path.glob("*.db3")
        with sqlite3.connect(db) as conn:
            conn.execute("DELETE FROM message_definitions")
    return path


def read_all(reader, plan: ReadPlan | None = None) -> list:
    with reader:
        return list(reader.events(plan))


def check_stream(events: list, n_scans: int = 6, laser_frame: str = "/laser") -> None:
    scans = [e for e in events if isinstance(e, Scan)]
    assert len(scans) == n_scans
    for i, scan in enumerate(scans):
        assert scan.stamp_ns == SEC * 10**9 + i * 100_000_000 + 7
        assert scan.ranges.size == 10 + i
        np.testing.assert_allclose(scan.angles[0], -0.5 + 0.1 * i, atol=1e-6)
        np.testing.assert_allclose(np.diff(scan.angles), 0.01, atol=1e-6)
        np.testing.assert_allclose(scan.ranges, np.arange(10 + i) * 0.01 + 1.0, atol=1e-6)
        assert scan.range_min == pytest.approx(0.05) and scan.range_max == 20.0
        assert scan.frame_id == "laser" and scan.topic == "/scan"
        assert scan.where.endswith(f": /scan message {i + 1}")
    tfs = [e for e in events if isinstance(e, TransformStamped)]
    static = [t for t in tfs if t.static]
    assert len(static) == 1 and (static[0].parent, static[0].child) == ("base_link", laser_frame)
    assert static[0].transform.translation == (0.2, 0.0, 0.0)
    assert len(tfs) == n_scans + 1
    poses = [e for e in events if isinstance(e, PoseStamped)]
    assert len(poses) == n_scans and poses[0].child_frame == "base_link"
    assert poses[3].transform.translation == pytest.approx((0.3, 0.5, 0.0))
    # time order: static first, then per step odom/tf before the scan
    kinds = [type(e).__name__[0] for e in events]
    assert kinds[:4] == ["T", "P", "T", "S"] or kinds[:4] == ["T", "T", "P", "S"]


@pytest.mark.parametrize("compression", [None, "bz2", "lz4"])
def test_ros1_bag_round_trip(tmp_path: Path, compression: str | None) -> None:
    bag = write_bag1(tmp_path / "run.bag", compression)
    events = read_all(Rosbag1Reader(bag, ReadOptions()))
    check_stream(events)
    assert events[-1].where.startswith("run.bag: ")


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_bag_round_trip(tmp_path: Path, storage: str) -> None:
    bag = write_bag2(tmp_path / "run", storage)
    check_stream(read_all(Rosbag2Reader(bag, ReadOptions())))


def test_ros2_mcap_storage_needs_no_rosbag2_reader(tmp_path: Path) -> None:
    """A rosbag2 directory with mcap storage is read by gridmap's MCAP reader: a build of
    one does not import rosbags' rosbag2 package (its reader, ruamel.yaml: 50-60 ms)."""
    import subprocess
    import sys

    bag = write_bag2(tmp_path / "run", "mcap")
    code = ("import sys; from pathlib import Path\n"
            "from gridmap_cli.readers.base import ReadOptions\n"
            "from gridmap_cli.readers.rosbag_log import Rosbag2Reader\n"
            "with Rosbag2Reader(Path(sys.argv[1]), ReadOptions()) as reader:\n"
            "    reader.describe(); n = sum(1 for _ in reader.events())\n"
            "print(n, sorted(m for m in sys.modules\n"
            "                if m.startswith(('rosbags.rosbag2', 'ruamel'))))")
    out = subprocess.run([sys.executable, "-c", code, str(bag)], capture_output=True, text=True,
                         check=True, timeout=60).stdout.split(maxsplit=1)
    assert out == ["19", "[]\n"]


def test_ros2_sqlite_without_definitions_uses_builtin_store(tmp_path: Path) -> None:
    bag = write_bag2(tmp_path / "run", definitions=False)
    with sqlite3.connect(next(bag.glob("*.db3"))) as conn:
        assert conn.execute("SELECT count(*) FROM message_definitions").fetchone() == (0,)
    check_stream(read_all(Rosbag2Reader(bag, ReadOptions())))
    # the bare .db3 too
    check_stream(read_all(Rosbag2Reader(next(bag.glob("*.db3")), ReadOptions())))


def test_describe(tmp_path: Path) -> None:
    bag = write_bag1(tmp_path / "run.bag", "lz4")
    with Rosbag1Reader(bag, ReadOptions()) as reader:
        info = reader.describe()
    assert info.format == "rosbag1"
    topics = {t.name: (t.msgtype, t.count) for t in info.topics}
    assert topics == {
        "/odom": ("nav_msgs/msg/Odometry", 6),
        "/scan": ("sensor_msgs/msg/LaserScan", 6),
        "/tf": ("tf2_msgs/msg/TFMessage", 6),
        "/tf_static": ("tf2_msgs/msg/TFMessage", 1),
    }
    assert info.start_ns == SEC * 10**9
    assert info.end_ns == SEC * 10**9 + 5 * 100_000_000 + 7 + 5_000_000
    assert info.scan_topics == ["/scan"]
    assert set(info.frames) == {"base_link -> /laser (static)", "odom -> base_link"}
    assert "odometry /odom" in info.pose_sources_available


def test_several_scan_topics(tmp_path: Path) -> None:
    bag = write_bag1(tmp_path / "two.bag", scan_topics=("/scan", "/scan_rear"))
    with Rosbag1Reader(bag, ReadOptions()) as reader:
        with pytest.raises(InputError, match=r"several laser scan topics \(/scan, /scan_rear\)"):
            list(reader.events())
        assert reader.describe().scan_topics == ["/scan", "/scan_rear"]
    events = read_all(Rosbag1Reader(bag, ReadOptions(scan_topics=("/scan_rear",))))
    assert {e.topic for e in events if isinstance(e, Scan)} == {"/scan_rear"}
    events = read_all(Rosbag1Reader(bag, ReadOptions(scan_topics=("/scan", "/scan_rear"))))
    assert [e.topic for e in events if isinstance(e, Scan)][:2] == ["/scan", "/scan_rear"]
    with pytest.raises(InputError, match=r"/front is not in the log; scan topics present: "
                                         r"/scan, /scan_rear"):
        read_all(Rosbag1Reader(bag, ReadOptions(scan_topics=("/front",))))


def test_pose_source_tf_skips_odometry(tmp_path: Path) -> None:
    bag = write_bag1(tmp_path / "run.bag")
    events = read_all(Rosbag1Reader(bag), ReadPlan(pose_source="tf"))
    assert not any(isinstance(e, PoseStamped) for e in events)
    assert sum(isinstance(e, TransformStamped) for e in events) == 7


def test_legacy_and_garbage_files(tmp_path: Path) -> None:
    old = tmp_path / "old.bag"
    old.write_bytes(b"#ROSRECORD V1.2\n" + b"\0" * 100)
    with pytest.raises(FormatError, match=r"format 1\.2.*not supported.*rosbag fix"):
        Rosbag1Reader(old, ReadOptions())
    garbage = tmp_path / "garbage.bag"
    garbage.write_bytes(os.urandom(2000))
    with pytest.raises(FormatError, match="not a ROS 1 bag"):
        Rosbag1Reader(garbage, ReadOptions())
    empty = tmp_path / "empty.bag"
    empty.write_bytes(b"")
    with pytest.raises(InputError, match="empty file"):
        Rosbag1Reader(empty, ReadOptions())
    empty_db = tmp_path / "empty.db3"
    empty_db.write_bytes(b"")
    with pytest.raises(InputError, match="empty file"):
        Rosbag2Reader(empty_db, ReadOptions())
    with pytest.raises(InputError, match=r"no metadata\.yaml"):
        Rosbag2Reader(tmp_path, ReadOptions())


def test_truncated_ros1_bag_is_a_clear_error(tmp_path: Path) -> None:
    bag = write_bag1(tmp_path / "run.bag", "bz2")
    data = bag.read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(InputError, match=r"cut\.bag: .*(truncated|index)"):
        Rosbag1Reader(cut, ReadOptions())


def test_damaged_ros2_db3_is_a_clear_error(tmp_path: Path) -> None:
    bag = write_bag2(tmp_path / "run")
    db = next(bag.glob("*.db3"))
    db.write_bytes(db.read_bytes()[:2048])
    with pytest.raises(InputError, match="cannot read ROS 2 bag"):
        read_all(Rosbag2Reader(db, ReadOptions()))


def test_corrupt_message_is_wrapped_or_skipped(tmp_path: Path) -> None:
    bag = write_bag2(tmp_path / "run")
    db = next(bag.glob("*.db3"))
    with sqlite3.connect(db) as conn:
        (scan_id,) = conn.execute("SELECT id FROM topics WHERE name='/scan'").fetchone()
        (msg_id,) = conn.execute(
            "SELECT min(id) FROM messages WHERE topic_id=?", (scan_id,)).fetchone()
        conn.execute("UPDATE messages SET data=? WHERE id=?", (b"\0\1\0\0\7", msg_id))
    with pytest.raises(InputError, match=r"run: /scan message 1: cannot decode"):
        read_all(Rosbag2Reader(bag, ReadOptions()))
    reader = Rosbag2Reader(bag, ReadOptions(skip_bad=True))
    events = read_all(reader)
    assert sum(isinstance(e, Scan) for e in events) == 5
    assert reader.read_stats.skipped_bad == 1


def _listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_sqlite_wal_bag_is_opened_read_only(tmp_path: Path) -> None:
    bag = write_bag2(tmp_path / "run")
    db = next(bag.glob("*.db3"))
    with sqlite3.connect(db) as conn:
        assert conn.execute("PRAGMA journal_mode=WAL").fetchone() == ("wal",)
    before = _listing(bag)
    assert not any(name.endswith(("-wal", "-shm")) for name in before)
    for target in (bag, db):
        with Rosbag2Reader(target, ReadOptions()) as reader:
            stream = reader.events()
            next(stream)
            assert _listing(bag) == before  # nothing created while reading
            list(stream)
            reader.describe()
        assert _listing(bag) == before


def test_sqlite_bag_in_read_only_directory(tmp_path: Path) -> None:
    bag = write_bag2(tmp_path / "run")
    db = next(bag.glob("*.db3"))
    with sqlite3.connect(db) as conn:
        conn.execute("PRAGMA journal_mode=WAL")
    ro = tmp_path / "ro"
    shutil.copytree(bag, ro)
    for p in ro.iterdir():
        p.chmod(0o444)
    ro.chmod(0o555)
    try:
        check_stream(read_all(Rosbag2Reader(ro, ReadOptions())))
        assert _listing(ro) == _listing(bag)
    finally:
        ro.chmod(0o755)


def _key(event) -> tuple:
    if isinstance(event, Scan):
        return ("S", event.stamp_ns, event.frame_id, event.angles.tobytes(),
                event.ranges.tobytes(), event.range_max)
    if isinstance(event, TransformStamped):
        return ("T", event.stamp_ns, event.parent, event.child, event.transform, event.static)
    return ("P", event.stamp_ns, event.frame_id, event.child_frame, event.transform)


def test_bundled_robot_samples_agree(sample_logs: Path) -> None:
    from gridmap_cli.readers.mcap_log import McapReader

    paths = [sample_logs / n for n in ("building.mcap", "building.bag", "building_ros2")]
    if not all(p.exists() for p in paths):
        pytest.skip("run sample_logs/make_robot_logs.py")
    streams = [
        [_key(e) for e in read_all(cls(p, ReadOptions()))]
        for cls, p in zip((McapReader, Rosbag1Reader, Rosbag2Reader), paths, strict=True)
    ]
    assert streams[0] == streams[1] == streams[2]
    scans = [k for k in streams[0] if k[0] == "S"]
    assert len(scans) == 60 and all(len(k[4]) == 360 * 8 for k in scans)
    static = [k for k in streams[0] if k[0] == "T" and k[5]]
    assert len(static) == 1 and static[0][2:4] == ("base_link", "laser")
    assert static[0][4].translation == (0.2, 0.0, 0.0)


def _decoded(event) -> tuple[tuple, np.ndarray]:
    """What a reader makes of one message: its exact fields, and its float values apart.

    Floats are compared with a tolerance: the libraries' float formatting and the platform's
    libm may change the last bits of a quaternion from one machine to the next.
    """
    if isinstance(event, Scan):
        exact = ("S", event.stamp_ns, event.frame_id, event.angles.size)
        values = np.concatenate([event.angles, event.ranges,
                                 [event.range_min, event.range_max]])
    else:
        tf = event.transform
        if isinstance(event, TransformStamped):
            exact = ("T", event.stamp_ns, event.parent, event.child, event.static)
        else:
            exact = ("P", event.stamp_ns, event.frame_id, event.child_frame)
        values = np.array([*tf.translation, *tf.rotation])
    return exact, values


def test_robot_samples_are_deterministic_and_current(sample_logs: Path, tmp_path: Path) -> None:
    """Regenerating the robot samples gives the committed logs' messages (decoded content,
    never bytes: compression and float bits depend on library versions and platform)."""
    import importlib.util

    from gridmap_cli.readers.mcap_log import McapReader

    spec = importlib.util.spec_from_file_location("make_robot_logs",
                                                  sample_logs / "make_robot_logs.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.main(tmp_path)
    for cls, name in ((McapReader, "building.mcap"), (Rosbag1Reader, "building.bag"),
                      (Rosbag2Reader, "building_ros2")):
        assert sum(f.stat().st_size for f in [tmp_path / name, *(tmp_path / name).glob("*")]
                   if f.is_file()) < 1_000_000
        fresh = [_decoded(e) for e in read_all(cls(tmp_path / name, ReadOptions()))]
        committed = [_decoded(e) for e in read_all(cls(sample_logs / name, ReadOptions()))]
        assert [f[0] for f in fresh] == [c[0] for c in committed], name
        assert sum(f[0][0] == "S" for f in fresh) == 60, name
        for (_, a), (_, b) in zip(fresh, committed, strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12, err_msg=name)


def test_chunks_overlapping_in_time_are_decompressed_once(tmp_path: Path, monkeypatch) -> None:
    """Each scan is recorded after the next step's odometry and TF (a late driver), so
    neighbouring chunks overlap in time: a time-ordered read switches back and forth
    between them, and each chunk is still decompressed only once (as in intel.orig.bag)."""
    import rosbags.rosbag1.reader as rosbags_reader

    path = tmp_path / "overlap.bag"
    writer = Writer1(path)
    writer.set_compression(Writer1.CompressionFormat.BZ2)
    writer.chunk_threshold = 1500
    messages = simulated_messages(ROS1, n_scans=40)
    late = [m for m in messages if m[0] == "/scan"]
    on_time = [m for m in messages if m[0] != "/scan"]
    recorded = on_time[:3]
    for i, scan in enumerate(late):  # step i's scan after step i + 1's odom and TF
        recorded += [*on_time[3 + 2 * i : 5 + 2 * i], scan]
    with writer:
        conns = {}
        for topic, msgtype, stamp, msg in recorded:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ROS1)
            writer.write(conns[topic], stamp, ROS1.serialize_ros1(msg, msgtype))
    with rosbags_reader.Reader(path) as plain:
        chunks = len(plain.chunk_infos)
        order = [e.chunk_pos for e in sorted(x for c in plain.connections
                                             for x in plain.indexes[c.id])]
    plain_decompressions = 1 + sum(a != b for a, b in itertools.pairwise(order))
    assert chunks >= 4 and plain_decompressions > chunks  # the case this is about
    calls = []
    real = rosbags_reader.decompressors["bz2"]
    monkeypatch.setitem(rosbags_reader.decompressors, "bz2",
                        lambda data: calls.append(1) or real(data))
    events = read_all(Rosbag1Reader(path, ReadOptions()))
    scans = [e for e in events if isinstance(e, Scan)]
    assert [s.stamp_ns for s in scans] == [m[3].header.stamp.sec * 10**9
                                           + m[3].header.stamp.nanosec for m in late]
    assert len(calls) == chunks


def test_metadata_yaml_names_its_directory(tmp_path: Path) -> None:
    from gridmap_cli.readers.registry import detect_format, open_log

    bag = write_bag2(tmp_path / "run")
    meta = bag / "metadata.yaml"
    assert detect_format(meta) == "rosbag2"
    with open_log(meta, ReadOptions()) as reader:
        assert reader.path == bag
        check_stream(list(reader.events()))


def _mcap_in(bag: Path) -> Path:
    (file,) = bag.glob("*.mcap")
    return file


def _without_name(warnings: list[str], name: str) -> list[str]:
    """The warnings, the log's name at their start replaced."""
    return [w.replace(f"{name}: ", "NAME: ", 1) for w in warnings]


@pytest.mark.parametrize("damage", ["cut before the summary", "wrong chunk CRC"])
def test_damaged_mcap_reads_alike_bare_and_in_a_rosbag2_directory(tmp_path: Path,
                                                                  damage: str) -> None:
    from gridmap_cli.readers.mcap_log import McapReader
    from tests.readers.test_mcap_log import with_bad_crc

    bag = write_bag2(tmp_path / "run", "mcap", n_scans=6)
    file = _mcap_in(bag)
    if damage == "cut before the summary":
        file.write_bytes(file.read_bytes()[:-300])
    else:
        shutil.move(with_bad_crc(file, 0), file)
    bare = tmp_path / "bare.mcap"
    shutil.copy(file, bare)
    with Rosbag2Reader(bag, ReadOptions()) as in_dir, McapReader(bare, ReadOptions()) as alone:
        dir_events, bare_events = list(in_dir.events()), list(alone.events())
        assert _without_name(in_dir.read_stats.warnings, "run") == _without_name(
            alone.read_stats.warnings, "bare.mcap"
        )
        assert in_dir.describe().notes == alone.describe().notes
    assert [(type(e), e.stamp_ns) for e in dir_events] == [
        (type(e), e.stamp_ns) for e in bare_events
    ]
    if damage == "cut before the summary":
        check_stream(dir_events)
        assert any("read linearly" in w for w in in_dir.read_stats.warnings)
    else:
        assert any("crc validation failed" in w for w in in_dir.read_stats.warnings)


@pytest.mark.parametrize("kind", ["rosbag1", "sqlite3", "mcap"])
def test_progress_counts_the_messages_the_read_visits(tmp_path: Path, kind: str) -> None:
    if kind == "rosbag1":
        reader = Rosbag1Reader(write_bag1(tmp_path / "run.bag", "bz2", n_scans=9))
    else:
        reader = Rosbag2Reader(write_bag2(tmp_path / "run", kind, n_scans=9))
    with reader:
        events = reader.events(ReadPlan(pose_source="tf"))
        before = reader.progress()
        done = [reader.progress().done for _ in events]
        after = reader.progress()
    # /tf_static 1, /tf 9, /scan 9; /odom is not read for a TF build
    assert (before.done, before.total, before.unit) == (0, 19, "messages")
    assert done == sorted(done) and done[-1] == 19
    assert (after.done, after.total) == (19, 19)


def test_topics_match_with_or_without_the_leading_slash(tmp_path: Path) -> None:
    bag = write_bag1(tmp_path / "run.bag")
    events = read_all(Rosbag1Reader(bag, ReadOptions(scan_topics=("scan",))),
                      ReadPlan(odom_topic="odom"))
    check_stream(events)
    with pytest.raises(InputError, match=r"scan topic /scna is not in the log \(did you mean "
                                         r"/scan\?\)"):
        read_all(Rosbag1Reader(bag, ReadOptions(scan_topics=("/scna",))))
    with pytest.raises(InputError, match=r"pose topic odon is not in the log \(did you mean "
                                         r"/odom\?\)"):
        read_all(Rosbag1Reader(bag), ReadPlan(odom_topic="odon"))


def test_odom_topic_without_slash_poses_the_scans(tmp_path: Path) -> None:
    from gridmap_cli.mapping.pipeline import build_map
    from gridmap_cli.mapping.settings import PoseSettings

    bag = write_bag1(tmp_path / "run.bag")
    results = [
        build_map([bag], poses=PoseSettings(odom_topic=topic), kernel="thread")
        for topic in ("/odom", "odom")
    ]
    assert results[0].stats.scans_used == results[1].stats.scans_used == 6
    np.testing.assert_array_equal(results[0].map.occupancy, results[1].map.occupancy)


def test_rosbag2_mcap_split_into_files_is_read_file_after_file(tmp_path: Path) -> None:
    bag = write_bag2(tmp_path / "run", "mcap", n_scans=6)
    file = _mcap_in(bag)
    shutil.copy(file, bag / "run_1.mcap")  # a second split file (here: the same messages)
    meta = bag / "metadata.yaml"
    meta.write_text(meta.read_text().replace(
        f"relative_file_paths:\n  - {file.name}",
        f"relative_file_paths:\n  - {file.name}\n  - run_1.mcap",
    ))
    with Rosbag2Reader(bag) as reader:
        counts = {t.name: t.count for t in reader.describe().topics}
        scans = [e for e in reader.events(ReadPlan(pose_source="tf")) if isinstance(e, Scan)]
        progress = reader.progress()
    assert counts == {"/tf_static": 2, "/odom": 12, "/tf": 12, "/scan": 12}
    assert [s.ranges.size for s in scans] == [10, 11, 12, 13, 14, 15] * 2
    assert (progress.done, progress.total) == (26, 26)


def test_a_read_stopped_by_the_library_names_the_last_message_read(monkeypatch) -> None:
    """A whole read that the library stops (a damaged chunk) keeps what came before it and
    names the last message read, per topic, in one warning (issue 16's lean message loop)."""
    from gridmap_cli.readers.base import ReadOptions, ReadPlan
    from gridmap_cli.readers.registry import open_log

    sample = Path(__file__).resolve().parents[2] / "sample_logs" / "building.bag"
    with open_log(sample, ReadOptions()) as reader:
        container = reader._opened()
        whole = container.messages
        given: list[str] = []  # the topics of what the library gave, in its order

        def damaged(topics, window=None):
            for number, item in enumerate(whole(topics, window)):
                if number == 5:
                    raise ValueError("bad chunk")
                given.append(item[0].topic)
                yield item

        monkeypatch.setattr(container, "messages", damaged)
        events = list(reader.events(ReadPlan(pose_source="tf")))
        warnings = reader.read_stats.warnings
    assert 0 < len(events) <= 5 * 2, warnings  # five messages, a TF message holding 1 or 2
    assert len(warnings) == 1
    last = f"{given[-1]} message {given.count(given[-1])}"  # the 5th, counted per topic
    assert warnings[0].startswith(f"building.bag: stopped reading after {last}: ")
    assert "bad chunk" in warnings[0]
