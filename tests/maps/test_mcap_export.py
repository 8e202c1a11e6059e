"""The MCAP writer on hand-made scans: mounts, uneven beams, no trajectory, time limits."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_typestore

from gridmap_cli.core.records import GridMap, Pose2D, PosedScan
from gridmap_cli.errors import InputError
from gridmap_cli.maps.diff import compare_classes
from gridmap_cli.maps.mcap_export import (
    ExportGrid,
    diff_grids,
    export_mcap,
    laser_angles,
    ros_time,
)

ROS2 = get_typestore(Stores.ROS2_HUMBLE)
T0 = 1_700_000_000_000_000_000
GRID = ExportGrid("/map", GridMap(np.zeros((2, 3), dtype=np.int8), 0.5, (1.0, 2.0)))


def messages(path: Path) -> list[tuple[str, int, Any]]:
    with path.open("rb") as stream:
        return [(channel.topic, message.log_time, ROS2.deserialize_cdr(message.data, schema.name))
                for schema, channel, message in make_reader(stream).iter_messages()]


def scan(stamp: int, base: Pose2D, mount: Pose2D, angles: list[float] | None = None) -> PosedScan:
    angles = angles if angles is not None else [-0.5, 0.0, 0.5]
    return PosedScan(stamp, base.compose(mount), base, np.array(angles),
                     np.linspace(1.0, 2.0, len(angles)), 0.1, 8.0, "/scan", f"log: #{stamp}")


def mount_of(message: Any) -> tuple[str, str, float, float, float]:
    (t,) = message.transforms
    r = t.transform.rotation
    return (t.header.frame_id, t.child_frame_id, t.transform.translation.x,
            t.transform.translation.y, 2 * math.atan2(r.z, r.w))


def test_evenly_spaced_beams_give_angle_min_and_increment() -> None:
    assert laser_angles(np.array([-1.0, -0.5, 0.0, 0.5])) == (-1.0, 0.5)
    assert laser_angles(np.array([0.5, 0.0, -0.5])) == (0.5, -0.5)  # mirrored: decreasing
    assert laser_angles(np.array([0.3])) == (0.3, 0.0)
    assert laser_angles(np.array([])) == (0.0, 0.0)
    assert laser_angles(np.array([0.0, 0.1, 0.3])) is None
    assert laser_angles(np.array([0.0, 0.1 + 5e-6, 0.2])) == pytest.approx((0.0, 0.1))


def test_a_moving_mount_gets_a_frame_of_its_own(tmp_path: Path) -> None:
    base = Pose2D(1.0, 2.0, 0.5)
    first, other = Pose2D(0.2, 0.0, 0.0), Pose2D(0.2, 0.1, 0.3)
    summary = export_mcap(tmp_path / "m.mcap", [GRID], scans=[
        (scan(T0, base, first), "laser"), (scan(T0 + 1, base, other), "laser"),
        (scan(T0 + 2, base, first), "laser")])
    assert summary.moving_mount_scans == 1
    got = messages(tmp_path / "m.mcap")
    statics = [m for topic, _t, m in got if topic == "/tf_static"]
    assert [mount_of(m) for m in statics] == [pytest.approx(("base_link", "laser", 0.2, 0.0, 0.0))]
    moving = [mount_of(m) for topic, _t, m in got if topic == "/tf"
              and m.transforms[0].child_frame_id == "laser_moving"]
    assert moving == [pytest.approx(("base_link", "laser_moving", 0.2, 0.1, 0.3))]
    frames = [m.header.frame_id for topic, _t, m in got if topic == "/scan"]
    assert frames == ["laser", "laser_moving", "laser"]


def test_every_static_message_holds_all_mounts(tmp_path: Path) -> None:
    base = Pose2D(0.0, 0.0, 0.0)
    export_mcap(tmp_path / "s.mcap", [GRID], scans=[
        (scan(T0, base, Pose2D(0.2, 0.0, 0.0)), "front"),
        (scan(T0 + 5, base, Pose2D(-0.2, 0.0, math.pi / 2)), "rear")])
    statics = [m for topic, _t, m in messages(tmp_path / "s.mcap") if topic == "/tf_static"]
    assert [[t.child_frame_id for t in m.transforms] for m in statics] == [
        ["front"], ["front", "rear"]]


def test_uneven_scans_are_left_out_and_counted(tmp_path: Path) -> None:
    base = Pose2D(0.0, 0.0, 0.0)
    summary = export_mcap(tmp_path / "u.mcap", [GRID], scans=[
        (scan(T0, base, base, [0.0, 0.1, 0.3]), ""), (scan(T0 + 1, base, base), "")])
    assert summary.uneven_scans == 1
    assert summary.messages["/scan"] == 1


def test_without_a_trajectory_tf_comes_from_the_scans(tmp_path: Path) -> None:
    bases = [Pose2D(0.0, 0.0, 0.0), Pose2D(1.0, 0.5, 0.25)]
    export_mcap(tmp_path / "t.mcap", [GRID], scans=[
        (scan(T0 + i, b, Pose2D(0.0, 0.0, 0.0)), "") for i, b in enumerate(bases)])
    got = messages(tmp_path / "t.mcap")
    assert [topic for topic, _t, _m in got] == ["/map", "/tf", "/scan", "/tf", "/scan"]
    tfs = [mount_of(m) for topic, _t, m in got if topic == "/tf"]
    assert tfs == [("map", "base_link", 0.0, 0.0, 0.0),
                   pytest.approx(("map", "base_link", 1.0, 0.5, 0.25))]
    assert {m.header.frame_id for topic, _t, m in got if topic == "/scan"} == {"base_link"}
    (grid,) = [m for topic, t, m in got if topic == "/map"]
    assert grid.header.stamp.sec == T0 // 10**9
    assert (grid.info.origin.position.x, grid.info.origin.position.y) == (1.0, 2.0)


def test_a_transform_comes_before_the_scan_at_its_stamp(tmp_path: Path) -> None:
    base = Pose2D(0.0, 0.0, 0.0)
    export_mcap(tmp_path / "o.mcap", [GRID], trajectory=[(T0, base), (T0 + 10, base)],
                scans=[(scan(T0 + 10, base, base), "")])
    got = messages(tmp_path / "o.mcap")
    assert [(topic, t - T0) for topic, t, _m in got] == [
        ("/map", 0), ("/path", 0), ("/tf", 0), ("/tf", 10), ("/scan", 10)]


@pytest.mark.parametrize("stamp", [-1, 2**31 * 10**9])
def test_stamps_outside_ros_time_are_refused(stamp: int) -> None:
    with pytest.raises(InputError, match=r"run\.csv: line 3: stamp"):
        ros_time(stamp, "run.csv: line 3")


def test_stamps_inside_ros_time() -> None:
    assert ros_time(0) == (0, 0)
    assert ros_time(T0 + 7) == (T0 // 10**9, 7)
    assert ros_time(2**31 * 10**9 - 1) == (2**31 - 1, 999_999_999)


def test_an_export_that_fails_on_a_stamp_writes_nothing(tmp_path: Path) -> None:
    base = Pose2D(0.0, 0.0, 0.0)
    with pytest.raises(InputError, match="log: #-5"):
        export_mcap(tmp_path / "x.mcap", [GRID],
                    scans=[(scan(T0, base, base), ""), (scan(-5, base, base), "")])
    assert list(tmp_path.iterdir()) == []


def test_diff_grids_mark_changes_compared_cells_and_the_rest() -> None:
    # old: free everywhere but one unknown cell; new: a 2-cell obstacle appeared
    old = np.zeros((3, 4), dtype=np.int8)
    old[2, 3] = -1
    new = old.copy()
    new[1, 1:3] = 100
    changes = compare_classes(old, new, GridMap(new, 0.5, (0.0, 0.0)))
    appeared, vanished = diff_grids(changes)
    expected = np.zeros((3, 4), dtype=np.int8)
    expected[2, 3] = -1
    expected[1, 1:3] = 100
    assert appeared.topic == "/diff/appeared"
    np.testing.assert_array_equal(appeared.map.occupancy, expected)
    expected[1, 1:3] = 0
    np.testing.assert_array_equal(vanished.map.occupancy, expected)
