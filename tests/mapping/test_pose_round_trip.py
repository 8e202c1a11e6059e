"""Every pose source places a scan alike: the static mounts hold whatever the source.

A build through TF writes the trajectory it used (the base pose of every scan); fed back
with ``--trajectory``, the same log must give the same map, cell for cell: the mounts come
from the log's static TF in both, also for the TurtleBot 4 bags whose first scan arrives
21 ms before ``/tf_static``. Real recordings are skipped when ``../shared/real_logs`` is
absent.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gridmap_cli.core.records import Pose2D
from gridmap_cli.mapping.pipeline import BuildResult, PoseSettings, TimeWindow, build_map
from tests.conftest import REAL_LOGS

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"

LOGS = [
    REAL_LOGS / "ros2_bags/turtlebot4-mcap",
    REAL_LOGS / "ros2_bags/turtlebot4-sqlite3",
    REAL_LOGS / "ros1_bags/fr079.orig.bag",
    SAMPLES / "building.bag",
]


def _need(log: Path) -> None:
    if not log.exists():
        pytest.skip(f"{log} is absent")


def assert_same_map(a: BuildResult, b: BuildResult) -> None:
    assert (a.map.width, a.map.height, a.map.origin) == (b.map.width, b.map.height, b.map.origin)
    assert np.array_equal(a.map.occupancy, b.map.occupancy)
    assert np.array_equal(a.map.log_odds, b.map.log_odds, equal_nan=True)


@pytest.mark.parametrize("log", LOGS, ids=lambda p: p.name)
def test_tf_build_fed_its_own_trajectory_gives_the_same_map(tmp_path: Path, log: Path) -> None:
    _need(log)
    first = build_map(log, kernel="thread")
    assert first.stats.pose_sources[0].startswith(f"{log.name}: tf (fixed frame odom")
    written = first.write(tmp_path / "first")
    trajectory = next(p for p in written if p.name.endswith(".trajectory.csv"))
    again = build_map(log, poses=PoseSettings(trajectory=trajectory), kernel="thread")
    assert again.stats.pose_sources == [f"{log.name}: trajectory"]
    assert again.stats.scans_used == first.stats.scans_used
    assert_same_map(first, again)
    assert np.array_equal(first.trajectory.arrays()[1], again.trajectory.arrays()[1])


def test_the_first_turtlebot_scan_keeps_its_lidar_mount_with_a_fixed_pose() -> None:
    """The first scan alone, placed at its TF base pose by --pose: the TF map of that scan."""
    log = REAL_LOGS / "ros2_bags/turtlebot4-mcap"
    _need(log)
    window = TimeWindow.from_seconds(0.0, 0.05)  # the first scan only
    through_tf = build_map(log, window=window, kernel="thread")
    assert through_tf.stats.scans_used == 1
    _stamp, base = through_tf.trajectory[0]
    fixed = build_map(log, window=window, poses=PoseSettings(fixed_pose=base), kernel="thread")
    assert fixed.stats.scans_used == 1
    assert_same_map(through_tf, fixed)


def test_a_scanner_standing_still_builds_in_the_root_of_its_static_tree() -> None:
    """The Pilz bag: no map, no odom, an all-static tree with an upside-down mount."""
    log = REAL_LOGS / "ros1_bags/pilz-upside-down-fragments.bag"
    _need(log)
    still = build_map(log, kernel="thread")
    assert still.stats.pose_sources == [
        f"{log.name}: tf (fixed frame laser_1_mount_link: the root of the scan frame's static "
        "TF tree, a scanner standing still)"
    ]
    assert still.stats.scans_used == 522
    assert {pose for _stamp, pose in still.trajectory} == {Pose2D(0.0, 0.0, 0.0)}
    tripod = build_map(log, poses=PoseSettings(fixed_pose=Pose2D(0.0, 0.0, 0.0)),
                       kernel="thread")
    assert_same_map(still, tripod)
