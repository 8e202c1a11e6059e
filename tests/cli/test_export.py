"""``gridmap export``: the MCAP file read back with mcap's reader and rosbags' deserialiser.

Golden values come from the files the file was made from (the map's YAML and image read
as map_server reads them, its .npy, its trajectory CSV parsed here, the scans as the
reader decodes them), from rmw's QoS enums and from the sample's known laser mount.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_typestore

from gridmap_cli.core.records import Scan
from gridmap_cli.maps import mcap_export
from gridmap_cli.maps.diff import diff_maps
from gridmap_cli.maps.loading import NO_OVERRIDES, load_map
from gridmap_cli.readers.base import ReadOptions
from gridmap_cli.readers.registry import open_log
from sample_logs import changes
from sample_logs.make_robot_logs import MOUNT_X

from .helpers import SAMPLES, fails, ok, run

ROS2 = get_typestore(Stores.ROS2_HUMBLE)
# rmw/types.h: the QoS policy enums rosbag2 writes as integers
KEEP_LAST, RELIABLE, TRANSIENT_LOCAL, VOLATILE = 1, 1, 1, 2


def read_back(path: Path) -> dict[str, Any]:
    """Every message of an MCAP file: header profile, channels, schemas, decoded messages."""
    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None
        out: dict[str, Any] = {"profile": reader.get_header().profile,
                               "channels": {c.topic: c for c in summary.channels.values()},
                               "schemas": summary.schemas, "messages": []}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            out["messages"].append((channel.topic, message.log_time,
                                    ROS2.deserialize_cdr(message.data, schema.name)))
        out["metadata"] = {m.name: m.metadata for m in reader.iter_metadata()}
    return out


def on(content: dict[str, Any], topic: str) -> list[Any]:
    return [msg for name, _t, msg in content["messages"] if name == topic]


def stamp_ns(header: Any) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def yaw_of(q: Any) -> float:
    assert q.x == 0.0 and q.y == 0.0
    return 2.0 * math.atan2(q.z, q.w)


@pytest.fixture(scope="module")
def floor(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A map built from building.bag and its export with the bag's scans."""
    folder = tmp_path_factory.mktemp("export")
    ok(run("build", SAMPLES / "building.bag", "-o", folder / "floor", "-q"))
    ok(run("export", folder / "floor.yaml", "-o", folder / "floor.mcap", "--log",
           SAMPLES / "building.bag", "-q"))
    return folder / "floor", folder / "floor.mcap"


def test_the_map_is_the_grid_map_server_reads_from_the_yaml(floor: tuple[Path, Path]) -> None:
    prefix, out = floor
    content = read_back(out)
    (grid,) = on(content, "/map")
    descriptor = yaml.safe_load(prefix.with_suffix(".yaml").read_text())
    expected = load_map(prefix.with_suffix(".yaml"), NO_OVERRIDES).map.occupancy
    assert set(np.unique(expected)) == {-1, 0, 100}  # trinary, as map_server reads it
    assert (grid.info.height, grid.info.width) == expected.shape
    np.testing.assert_array_equal(np.asarray(grid.data).reshape(expected.shape), expected)
    assert grid.info.resolution == np.float32(descriptor["resolution"])
    origin = grid.info.origin
    assert [origin.position.x, origin.position.y, origin.position.z] == descriptor["origin"]
    assert yaw_of(origin.orientation) == 0.0
    assert grid.header.frame_id == "map"
    first_pose = int(prefix.with_suffix(".trajectory.csv").read_text().splitlines()[1]
                     .split(",")[0])
    assert stamp_ns(grid.header) == first_pose
    assert (grid.info.map_load_time.sec, grid.info.map_load_time.nanosec) == (
        grid.header.stamp.sec, grid.header.stamp.nanosec)


def test_the_map_comes_first_and_messages_are_in_stamp_order(
        floor: tuple[Path, Path]) -> None:
    content = read_back(floor[1])
    times = [t for _topic, t, _msg in content["messages"]]
    assert content["messages"][0][0] == "/map"
    assert times == sorted(times)
    assert times[0] == min(times)


def test_a_npy_map_exports_its_own_values(floor: tuple[Path, Path], tmp_path: Path) -> None:
    prefix, _ = floor
    ok(run("export", prefix.with_suffix(".npy"), "-o", tmp_path / "n.mcap", "-q"))
    (grid,) = on(read_back(tmp_path / "n.mcap"), "/map")
    expected = np.load(prefix.with_suffix(".npy"))
    assert len(np.unique(expected)) > 3  # percent values, not the trinary image
    np.testing.assert_array_equal(np.asarray(grid.data).reshape(expected.shape), expected)


def test_the_origin_yaw_is_published(floor: tuple[Path, Path], tmp_path: Path) -> None:
    prefix, _ = floor
    for suffix in (".yaml", ".pgm"):
        shutil.copy(prefix.with_suffix(suffix), tmp_path / f"turned{suffix}")
    descriptor = yaml.safe_load((tmp_path / "turned.yaml").read_text())
    descriptor["image"] = "turned.pgm"
    descriptor["origin"][2] = 0.5
    (tmp_path / "turned.yaml").write_text(yaml.safe_dump(descriptor))
    result = ok(run("export", tmp_path / "turned.yaml", "-o", tmp_path / "t.mcap"))
    assert "origin yaw" not in result.stderr  # published, not ignored
    (grid,) = on(read_back(tmp_path / "t.mcap"), "/map")
    q = grid.info.origin.orientation
    assert (q.z, q.w) == pytest.approx((math.sin(0.25), math.cos(0.25)), abs=1e-15)


def test_path_and_tf_are_the_trajectory_csv(floor: tuple[Path, Path]) -> None:
    prefix, out = floor
    with prefix.with_suffix(".trajectory.csv").open() as handle:
        rows = [(int(r["stamp_ns"]), float(r["x"]), float(r["y"]), float(r["yaw"]))
                for r in csv.DictReader(handle)]
    assert len(rows) == 60
    content = read_back(out)
    (path,) = on(content, "/path")
    assert path.header.frame_id == "map"
    got = [(stamp_ns(p.header), p.pose.position.x, p.pose.position.y,
            yaw_of(p.pose.orientation)) for p in path.poses]
    assert [g[0] for g in got] == [r[0] for r in rows]
    np.testing.assert_allclose([g[1:] for g in got], [r[1:] for r in rows], atol=1e-12)
    tfs = on(content, "/tf")
    assert len(tfs) == len(rows)
    for message, (stamp, x, y, yaw) in zip(tfs, rows, strict=True):
        (t,) = message.transforms
        assert (t.header.frame_id, t.child_frame_id, stamp_ns(t.header)) == (
            "map", "base_link", stamp)
        assert (t.transform.translation.x, t.transform.translation.y) == (x, y)
        assert yaw_of(t.transform.rotation) == pytest.approx(yaw, abs=1e-12)


def test_scans_are_what_the_reader_decodes_with_the_mount_static(
        floor: tuple[Path, Path]) -> None:
    content = read_back(floor[1])
    with open_log(SAMPLES / "building.bag", ReadOptions()) as reader:
        decoded = [e for e in reader.events() if isinstance(e, Scan)]
    scans = on(content, "/scan")
    assert len(scans) == len(decoded) == 60
    for scan, original in zip(scans, decoded, strict=True):
        assert stamp_ns(scan.header) == original.stamp_ns
        assert scan.header.frame_id == "laser"
        np.testing.assert_array_equal(scan.ranges, original.ranges.astype(np.float32))
        angles = scan.angle_min + scan.angle_increment * np.arange(len(scan.ranges))
        np.testing.assert_allclose(angles, original.angles, atol=1e-5)
        assert (scan.range_min, scan.range_max) == (np.float32(original.range_min),
                                                    np.float32(original.range_max))
    (static,) = on(content, "/tf_static")
    (mount,) = static.transforms
    assert (mount.header.frame_id, mount.child_frame_id) == ("base_link", "laser")
    assert mount.transform.translation.x == pytest.approx(MOUNT_X, abs=1e-12)
    assert mount.transform.translation.y == pytest.approx(0.0, abs=1e-12)
    assert yaw_of(mount.transform.rotation) == pytest.approx(0.0, abs=1e-12)


def test_layout_is_rosbag2s_with_latched_qos(floor: tuple[Path, Path]) -> None:
    content = read_back(floor[1])
    assert content["profile"] == "ros2"
    assert content["metadata"]["rosbag2"]["ROS_DISTRO"] == "humble"
    for topic, channel in content["channels"].items():
        schema = content["schemas"][channel.schema_id]
        assert (channel.message_encoding, schema.encoding) == ("cdr", "ros2msg")
        text = schema.data.decode()
        assert "=" * 80 + "\nMSG: std_msgs/Header\n" in text  # dependent definitions
        (profile,) = yaml.safe_load(channel.metadata["offered_qos_profiles"])
        assert profile["reliability"] == RELIABLE, topic
        assert profile["history"] == KEEP_LAST, topic
        if topic in ("/map", "/path", "/tf_static"):
            assert (profile["durability"], profile["depth"]) == (TRANSIENT_LOCAL, 1), topic
        else:
            assert profile["durability"] == VOLATILE, topic
    assert set(content["channels"]) == {"/map", "/path", "/tf", "/tf_static", "/scan"}


def test_foxglove_s_own_decoder_reads_the_schemas(floor: tuple[Path, Path]) -> None:
    """mcap-ros2-support parses the schema text as Foxglove does, not with rosbags."""
    from mcap_ros2.decoder import DecoderFactory

    prefix, out = floor
    expected = load_map(prefix.with_suffix(".yaml"), NO_OVERRIDES).map.occupancy
    topics = set()
    with out.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, decoded in reader.iter_decoded_messages():
            topics.add(channel.topic)
            if channel.topic == "/map":
                grid = np.asarray(decoded.data, dtype=np.int8).reshape(expected.shape)
                np.testing.assert_array_equal(grid, expected)
    assert topics == {"/map", "/path", "/tf", "/tf_static", "/scan"}


def test_gridmap_builds_the_same_map_from_the_export(floor: tuple[Path, Path],
                                                      tmp_path: Path) -> None:
    prefix, out = floor
    ok(run("build", out, "-o", tmp_path / "again", "-q"))
    np.testing.assert_array_equal(np.load(tmp_path / "again.npy"),
                                  np.load(prefix.with_suffix(".npy")))


def test_inline_pose_scans_are_published_in_the_base_frame(csv_map: Path,
                                                          tmp_path: Path) -> None:
    result = ok(run("export", csv_map.with_suffix(".yaml"), "-o", tmp_path / "c",
                    "--log", SAMPLES / "building.csv", "--json"))
    content = read_back(tmp_path / "c.mcap")  # the suffix was added
    scans = on(content, "/scan")
    assert len(scans) == 60
    assert {s.header.frame_id for s in scans} == {"base_link"}
    assert on(content, "/tf_static") == []
    report = json.loads(result.stdout)
    assert report["scans"]["off_trajectory"] == 0
    assert report["topics"]["/scan"] == 60
    assert report["scans"]["published"] == 60


def test_scans_off_the_trajectory_are_counted(csv_map: Path, tmp_path: Path) -> None:
    result = ok(run("export", csv_map.with_suffix(".yaml"), "-o", tmp_path / "c.mcap",
                    "--log", SAMPLES / "building.csv", "--pose", "1,0,0"))
    assert "60 scans are not at the map's trajectory poses" in result.stderr


def test_the_diff_grids_are_what_diff_computes(tmp_path: Path) -> None:
    from gridmap_cli.maps.outputs import write_map

    write_map(changes.before_map(), tmp_path / "before")
    write_map(changes.after_map(), tmp_path / "after")
    ok(run("export", tmp_path / "after.yaml", "--diff", tmp_path / "before.yaml",
           "-o", tmp_path / "d.mcap", "-q"))
    content = read_back(tmp_path / "d.mcap")
    old = load_map(tmp_path / "before.yaml", NO_OVERRIDES)
    new = load_map(tmp_path / "after.yaml", NO_OVERRIDES)
    diff = diff_maps(old, new)
    assert diff.offset_cells == (0, 0)  # one lattice and extent: cell by cell
    compared = (old.map.occupancy >= 0) & (new.map.occupancy >= 0)  # trinary: -1 unknown
    for topic, mask in (("/diff/appeared", diff.appeared), ("/diff/vanished", diff.vanished)):
        assert mask.sum() > 10, topic  # the pallet moved: both kinds of change
        (grid,) = on(content, topic)
        cells = np.asarray(grid.data).reshape(mask.shape)
        np.testing.assert_array_equal(cells == 100, mask)
        np.testing.assert_array_equal(cells == 0, compared & ~mask)
        np.testing.assert_array_equal(cells == -1, ~compared)
        assert grid.header.frame_id == "map"
    (grid,) = on(content, "/map")
    np.testing.assert_array_equal(np.asarray(grid.data).reshape(new.map.occupancy.shape),
                                  new.map.occupancy)


def test_a_failed_export_keeps_the_old_file(floor: tuple[Path, Path], tmp_path: Path) -> None:
    prefix, _ = floor
    target = tmp_path / "keep.mcap"
    target.write_bytes(b"old content")
    bad = tmp_path / "bad.csv"
    bad.write_text("timestamp,x,y,theta,angle,distance\n0,0,0,0,zero,1\n")
    fails(run("export", prefix.with_suffix(".yaml"), "-o", target, "--log", bad), 1,
          "bad.csv")
    assert target.read_bytes() == b"old content"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv", "keep.mcap"]


def test_an_interrupted_export_keeps_the_old_file(floor: tuple[Path, Path], tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    prefix, _ = floor
    target = tmp_path / "keep.mcap"
    target.write_bytes(b"old content")
    calls = []

    def interrupt(*args: Any, **kwargs: Any) -> Any:
        calls.append(1)
        if len(calls) == 30:  # half way through the scans
            raise KeyboardInterrupt
        return original(*args, **kwargs)

    original = mcap_export._Messages.scan
    monkeypatch.setattr(mcap_export._Messages, "scan", interrupt)
    result = run("export", prefix.with_suffix(".yaml"), "-o", target, "--log",
                 SAMPLES / "building.bag")
    assert result.exit_code == 130
    assert result.stderr.strip().splitlines()[-1] == (
        "gridmap: interrupted; the existing output files were not replaced")
    assert target.read_bytes() == b"old content"
    assert [p.name for p in tmp_path.iterdir()] == ["keep.mcap"]
    target.unlink()
    calls.clear()
    result = run("export", prefix.with_suffix(".yaml"), "-o", target, "--log",
                 SAMPLES / "building.bag")
    assert result.exit_code == 130
    assert result.stderr.strip().splitlines()[-1] == "gridmap: interrupted; nothing was written"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("args", "code", "fragment"), [
    (["missing.yaml", "-o", "x.mcap"], 1, "missing.yaml"),
    (["MAP", "-o", "x.mcap", "--scan-topic", "/scan"], 2, "--scan-topic"),
    (["MAP", "-o", "LOG", "--log", "LOG"], 2, "is an input"),
    (["MAP", "-o", "x.mcap", "--log", "nowhere.bag"], 1, "nowhere.bag"),
])
def test_errors_are_one_line(floor: tuple[Path, Path], tmp_path: Path,
                             monkeypatch: pytest.MonkeyPatch, args: list[str], code: int,
                             fragment: str) -> None:
    prefix, _ = floor
    log = tmp_path / "run.mcap"
    shutil.copy(floor[1], log)
    monkeypatch.chdir(tmp_path)
    words = [str(prefix.with_suffix(".yaml")) if a == "MAP" else str(log) if a == "LOG" else a
             for a in args]
    fails(run("export", *words), code, fragment)
    assert log.read_bytes() == floor[1].read_bytes()


def test_several_logs_are_merged_in_stamp_order(tmp_path: Path) -> None:
    logs = (SAMPLES / "building.csv", SAMPLES / "building.json")
    ok(run("build", *logs, "-o", tmp_path / "both", "-q"))
    result = ok(run("export", tmp_path / "both.yaml", "-o", tmp_path / "both.mcap",
                    "--log", logs[0], "--log", logs[1], "--json"))
    report = json.loads(result.stdout)
    assert report["scans"]["read"] == report["scans"]["published"] == 60 + 30
    assert report["scans"]["off_trajectory"] == 0
    content = read_back(tmp_path / "both.mcap")
    stamps = [stamp_ns(m.header) for m in on(content, "/scan")]
    assert stamps == sorted(stamps)
    with open_log(logs[1], ReadOptions()) as reader:
        json_stamps = [e.stamp_ns for e in reader.events() if isinstance(e, Scan)]
    assert set(json_stamps) <= set(stamps)  # the JSON drive's scans among the CSV's
    assert len(on(content, "/tf")) == 90  # one per trajectory pose, both logs
