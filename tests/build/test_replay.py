"""Replaying logs for export: the build's poses, streamed, several logs merged by stamp."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gridmap_cli.build.replay import replay_scans
from gridmap_cli.build.settings import BuildStats, PoseSettings
from gridmap_cli.core.records import Pose2D
from gridmap_cli.trajectories import read_trajectory_csv
from tests.cli.helpers import SAMPLES, ok, run


def test_scans_stream_out_before_the_log_is_read() -> None:
    stats = BuildStats()
    seen: list[tuple[int, int | None]] = []

    def progress(s: BuildStats) -> None:
        if s.read is not None:
            seen.append((s.read.done, s.read.total))

    scans = replay_scans([SAMPLES / "building.bag"], stats=stats, on_progress=progress)
    first = next(scans)
    done, total = seen[-1]
    assert total is not None and done < total  # the first scan came early in the log
    assert first.frame_id == "laser"
    assert sum(1 for _ in scans) + 1 == stats.scans_used == 60


def test_the_poses_are_the_builds(tmp_path: Path) -> None:
    ok(run("build", SAMPLES / "building.mcap", "-o", tmp_path / "m", "-q"))
    rows = list(read_trajectory_csv(tmp_path / "m.trajectory.csv"))
    replayed = list(replay_scans([SAMPLES / "building.mcap"]))
    assert [r.posed.stamp_ns for r in replayed] == [stamp for stamp, _pose in rows]
    for scan, (_stamp, pose) in zip(replayed, rows, strict=True):
        base = scan.posed.base_pose
        assert (base.x, base.y, base.yaw) == (pose.x, pose.y, pose.yaw)


def test_the_pose_settings_are_the_builds() -> None:
    fixed = Pose2D(1.0, 2.0, 0.5)
    replayed = list(replay_scans([SAMPLES / "building.csv"],
                                 poses=PoseSettings(fixed_pose=fixed)))
    assert len(replayed) == 60
    assert {r.posed.base_pose for r in replayed} == {fixed}
    assert np.all([r.frame_id == "" for r in replayed])
