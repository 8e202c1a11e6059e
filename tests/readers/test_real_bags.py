"""The shared real recordings (skipped when ../shared/real_logs is absent)."""

from __future__ import annotations

import math
import shutil
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from gridmap_cli.core.records import PoseStamped, Scan, TransformStamped
from gridmap_cli.errors import FormatError
from gridmap_cli.readers.base import ReadOptions
from gridmap_cli.readers.mcap_log import McapReader
from gridmap_cli.readers.rosbag_log import Rosbag1Reader, Rosbag2Reader

TB4_SQLITE = "ros2_bags/turtlebot4-sqlite3"
TB4_MCAP_DIR = "ros2_bags/turtlebot4-mcap"
TB4_MCAP = "ros2_bags/turtlebot4-mcap/macfirst_floor_take_2_mcap.mcap"

# file -> (scans, {beam count: scans}, odometry samples)
ROS1_EXPECTED = {
    "aces.orig.bag": (7374, {180: 7374}, 7375),
    "fr-clinic_robotlaser.orig.bag": (6917, {180: 5169, 181: 1748}, 6917),
    "fr079.orig.bag": (4934, {360: 4934}, 8951),
    "intel.clf2bag.bag": (13631, {180: 13631}, 13631),
    "intel.orig.bag": (13631, {180: 13631}, 26915),
    "mit-csail.orig.bag": (1988, {361: 1988}, 1988),
    "hokuyo-scan-only-bad-index.bag": (360, {681: 360}, 0),
    "pilz-upside-down-fragments.bag": (522, {500: 435, 250: 87}, 0),
}


def _read(reader) -> tuple[list, object]:
    with reader:
        return list(reader.events()), reader


def test_every_ros1_bag_is_known(real_logs: Path) -> None:
    names = {p.name for p in (real_logs / "ros1_bags").glob("*.bag")}
    assert names == set(ROS1_EXPECTED) | {"hokuyo-format-1.2.bag"}


@pytest.mark.parametrize("name", sorted(ROS1_EXPECTED))
def test_ros1_bag_reads(real_logs: Path, name: str) -> None:
    scans_n, beams, odom_n = ROS1_EXPECTED[name]
    events, _ = _read(Rosbag1Reader(real_logs / "ros1_bags" / name, ReadOptions()))
    scans = [e for e in events if isinstance(e, Scan)]
    assert len(scans) == scans_n
    assert Counter(s.ranges.size for s in scans) == beams
    assert sum(isinstance(e, PoseStamped) for e in events) == odom_n
    stamps = [s.stamp_ns for s in scans]
    assert all(isinstance(s, int) and s > 0 for s in stamps)
    assert scans[11].where == f"{name}: {scans[11].topic} message 12"
    for scan in scans[:50]:
        np.testing.assert_allclose(np.diff(scan.angles), np.diff(scan.angles)[0], atol=1e-9)


def test_ros1_describe_intel(real_logs: Path) -> None:
    with Rosbag1Reader(real_logs / "ros1_bags" / "intel.orig.bag", ReadOptions()) as reader:
        info = reader.describe()
    assert info.scan_topics == ["/scan"]
    assert set(info.frames) == {"base_link -> laser (static)", "odom -> base_link"}
    assert info.start_ns is not None and info.end_ns is not None and info.start_ns < info.end_ns
    assert {t.name for t in info.topics} == {"/scan", "/odom", "/tf", "/tf_static"}


def test_format_12_bag_is_refused(real_logs: Path) -> None:
    with pytest.raises(FormatError, match=r"format 1\.2 .*not supported.*rosbag fix"):
        Rosbag1Reader(real_logs / "ros1_bags" / "hokuyo-format-1.2.bag", ReadOptions())


def test_bad_index_bag_reads_with_a_warning(real_logs: Path) -> None:
    events, reader = _read(
        Rosbag1Reader(real_logs / "ros1_bags" / "hokuyo-scan-only-bad-index.bag", ReadOptions())
    )
    scans = [e for e in events if isinstance(e, Scan)]
    assert len(scans) == 360 and scans[0].frame_id == "/laser"
    assert not any(isinstance(e, (TransformStamped, PoseStamped)) for e in events)
    assert any("trusted the entry count" in w for w in reader.read_stats.warnings)
    stamps = [s.stamp_ns for s in scans]
    assert stamps == sorted(stamps)
    assert any(np.any((s.ranges == 0) | (s.ranges < s.range_min)) for s in scans)


def test_pilz_fragments_and_upside_down_mount(real_logs: Path) -> None:
    events, _ = _read(
        Rosbag1Reader(real_logs / "ros1_bags" / "pilz-upside-down-fragments.bag", ReadOptions())
    )
    scans = [e for e in events if isinstance(e, Scan)]
    starts = Counter(round(float(s.angles[0]), 3) for s in scans)
    assert len(starts) == 6 and set(starts.values()) == {87}
    first_rev = scans[:6]
    assert len({round(float(s.angles[0]), 3) for s in first_rev}) == 6
    assert [s.ranges.size for s in first_rev] == [500] * 5 + [250]
    statics = [e for e in events if isinstance(e, TransformStamped) and e.static]
    rolled = [t for t in statics if abs(t.transform.rotation[0]) > 0.99]
    assert rolled, "expected a 180 deg roll in /tf_static"
    assert scans[0].topic == "/laser_scanner/scan"


def test_fr_clinic_start_angle_changes(real_logs: Path) -> None:
    events, _ = _read(
        Rosbag1Reader(real_logs / "ros1_bags" / "fr-clinic_robotlaser.orig.bag", ReadOptions())
    )
    scans = [e for e in events if isinstance(e, Scan)]
    assert len({round(float(s.angles[0]), 4) for s in scans}) > 1
    assert {s.ranges.size for s in scans} == {180, 181}


def _tb4_events(real_logs: Path, which: str) -> list:
    path = real_logs / {"sqlite": TB4_SQLITE, "mcapdir": TB4_MCAP_DIR, "bare": TB4_MCAP}[which]
    reader = McapReader(path, ReadOptions()) if which == "bare" else Rosbag2Reader(
        path, ReadOptions())
    events, _ = _read(reader)
    return events


def _key(event) -> tuple:
    if isinstance(event, Scan):
        return ("S", event.stamp_ns, event.topic, event.frame_id, event.range_min,
                event.range_max, event.angles.tobytes(), event.ranges.tobytes())
    if isinstance(event, TransformStamped):
        return ("T", event.stamp_ns, event.parent, event.child, event.transform, event.static)
    return ("P", event.stamp_ns, event.frame_id, event.child_frame, event.transform, event.topic)


def test_turtlebot4_three_containers_identical(real_logs: Path) -> None:
    streams = {w: [_key(e) for e in _tb4_events(real_logs, w)]
               for w in ("sqlite", "mcapdir", "bare")}
    assert streams["sqlite"] == streams["mcapdir"] == streams["bare"]
    scans = [k for k in streams["sqlite"] if k[0] == "S"]
    assert len(scans) == 357


def test_turtlebot4_content(real_logs: Path) -> None:
    events = _tb4_events(real_logs, "sqlite")
    scans = [e for e in events if isinstance(e, Scan)]
    assert len(scans) == 357 and {s.ranges.size for s in scans} == {720}
    assert any(np.isinf(s.ranges).any() for s in scans)
    assert any((np.isfinite(s.ranges) & (s.ranges > s.range_max)).any() for s in scans)
    poses = [e for e in events if isinstance(e, PoseStamped)]
    assert len(poses) == 920
    x, y, _ = poses[0].transform.translation
    assert (round(x, 2), round(y, 2)) == (6.54, -8.86)
    mount = [e for e in events if isinstance(e, TransformStamped) and e.static
             and e.child == "rplidar_link"]
    assert mount and mount[0].parent == "base_link"
    _, _, qz, qw = mount[0].transform.rotation
    assert 2 * math.atan2(qz, qw) == pytest.approx(math.pi / 2, abs=0.01)
    with Rosbag2Reader(real_logs / TB4_SQLITE, ReadOptions()) as reader:
        info = reader.describe()
    assert "odom -> base_link" in info.frames
    assert "base_link -> rplidar_link (static)" in info.frames


def test_turtlebot4_sqlite_creates_no_files(real_logs: Path, tmp_path: Path) -> None:
    copy = tmp_path / "tb4"
    shutil.copytree(real_logs / TB4_SQLITE, copy)
    before = sorted(p.name for p in copy.iterdir())
    with Rosbag2Reader(copy, ReadOptions()) as reader:
        stream = reader.events()
        next(stream)
        assert sorted(p.name for p in copy.iterdir()) == before
        assert sum(1 for _ in stream) > 0
    assert sorted(p.name for p in copy.iterdir()) == before
    shared = real_logs / TB4_SQLITE
    assert not any(p.name.endswith(("-wal", "-shm")) for p in shared.iterdir())


def test_turtlebot4_describe_mcap(real_logs: Path) -> None:
    with McapReader(real_logs / TB4_MCAP, ReadOptions()) as reader:
        info = reader.describe()
    counts = {t.name: t.count for t in info.topics}
    assert counts["/scan"] == 357 and counts["/odom"] == 920 and counts["/tf_static"] == 2
    assert info.scan_topics == ["/scan"] and "odometry /odom" in info.pose_sources_available
