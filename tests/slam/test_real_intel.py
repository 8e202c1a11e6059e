"""Pose correction on the real Intel Research Lab recording (skips without ../shared)."""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import numpy as np

from gridmap_cli.slam import correct_trajectory

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from bench_correct import posed_scans, read_relations, relation_errors

SCANS = 4000  # the first 13 minutes of 45: one tour of the lab, loops included


def test_intel_relations_error_after_correction(real_logs: Path) -> None:
    scans = itertools.islice(posed_scans(real_logs / "ros1_bags" / "intel.orig.bag"), SCANS)
    odometry = []

    def tap(stream):
        for scan in stream:
            odometry.append((scan.base_pose.x, scan.base_pose.y, scan.base_pose.yaw))
            yield scan

    result = correct_trajectory(tap(scans))
    p = result.poses
    stamps = p.stamp_ns / 1e9
    relations = read_relations(real_logs / "relations" / "intel.relations")
    inside = ((relations[:, :2].min(axis=1) >= stamps[0])
              & (relations[:, :2].max(axis=1) <= stamps[-1]))
    relations = relations[inside]
    assert len(relations) > 500
    trans, rot = relation_errors(stamps, p.x, p.y, p.yaw, relations)
    odo = np.asarray(odometry)
    raw_trans, _ = relation_errors(stamps, odo[:, 0], odo[:, 1], odo[:, 2], relations)
    # measured on these 807 relations: odometry 3.93 m / 42.7 deg, corrected 0.0333 m /
    # 0.408 deg (the whole log: 0.0321 m / 0.528 deg, benchmarks/README.md); bounds with
    # room for platform floating point, far below what a wrong closure gives
    assert raw_trans.mean() > 3.0
    assert trans.mean() < 0.045 and rot.mean() < 0.65
    assert result.stats.loops_accepted > 100
