"""Pose correction of a real scan-only log: no odometry, no TF (skips without ../shared)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gridmap_cli.core.records import Pose2D
from gridmap_cli.mapping.pipeline import PoseSettings, build_map
from gridmap_cli.mapping.pipeline import posed_scans as log_pass
from gridmap_cli.mapping.planning import plan_log
from gridmap_cli.mapping.settings import BuildStats
from gridmap_cli.readers.base import ReadOptions
from gridmap_cli.readers.registry import open_log
from gridmap_cli.slam import CorrectionSettings, correct_trajectory
from gridmap_cli.trajectories import write_trajectory_csv

FIXED = PoseSettings(fixed_pose=Pose2D(0.0, 0.0, 0.0))


def _scans(path: Path):
    options = ReadOptions()
    with open_log(path, options, None) as reader:
        yield from log_pass(reader, plan_log(reader, FIXED, options), BuildStats())


def test_a_scan_only_bag_gets_a_crisp_map_from_matching_alone(real_logs: Path,
                                                             tmp_path: Path) -> None:
    bag = real_logs / "ros1_bags" / "hokuyo-scan-only-bad-index.bag"
    result = correct_trajectory(_scans(bag), settings=CorrectionSettings(odometry=False))
    p = result.poses
    assert len(p) == 360 and not result.stats.failed_stretches
    # the scanner was carried about 6.7 m around one room (measured), not left standing
    path_length = float(np.hypot(np.diff(p.x), np.diff(p.y)).sum())
    assert 4.0 < path_length < 10.0
    trajectory = tmp_path / "scan_only.trajectory.csv"
    write_trajectory_csv(trajectory, ((int(t), Pose2D(float(x), float(y), float(a)))
                                      for t, x, y, a in zip(p.stamp_ns, p.x, p.y, p.yaw,
                                                            strict=True)))
    smeared = build_map(bag, poses=FIXED).map
    corrected = build_map(bag, poses=PoseSettings(trajectory=trajectory)).map
    # every scan at one pose smears the room over 1866 occupied cells; at the corrected
    # poses its walls take 693 (measured): a crisp map, well under half
    occupied = int((corrected.occupancy >= 65).sum())
    assert occupied < 0.5 * int((smeared.occupancy >= 65).sum())
