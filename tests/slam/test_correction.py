"""Pose correction end to end on simulated runs with known truth (sample_logs/simulator.py)."""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from gridmap_cli.core.grid import OccupancyGrid
from gridmap_cli.core.records import GridMap
from gridmap_cli.slam import CorrectionResult, CorrectionSettings, correct_trajectory
from gridmap_cli.slam.poses import between
from sample_logs.simulator import BOUNDS, truth_grid
from tests.helpers_maps import dilate, known, occupied
from tests.slam.helpers import (
    TWIN_ROOMS,
    TWIN_ROUTE,
    aligned_to_first,
    position_errors,
    simulated_run,
)


@cache
def _loop_run() -> tuple[list, np.ndarray, CorrectionResult]:
    scans, truth = simulated_run(600)
    return scans, truth, correct_trajectory(iter(scans))


def _odometry(scans) -> np.ndarray:
    return np.asarray([(s.base_pose.x, s.base_pose.y, s.base_pose.yaw) for s in scans])


def test_drifting_odometry_is_corrected_to_centimetres() -> None:
    scans, truth, result = _loop_run()
    odo = _odometry(scans)
    # the odometry really drifts (3 % scale, 2 deg/m heading bias, noise): metres off
    assert np.hypot(*(odo[:, :2] - truth[:, :2]).T).max() > 3.0
    errors = position_errors(result.poses, truth)
    assert errors.mean() < 0.05
    assert errors.max() < 0.12
    yaw_error = np.abs(np.angle(np.exp(1j * (result.poses.yaw - truth[:, 2]))))
    assert np.degrees(yaw_error).mean() < 1.0
    assert result.stats.loops_accepted > 0 and len(result.loop_closures) > 0
    assert result.stats.keyframes < len(scans)


def test_every_scan_gets_a_pose_in_input_order() -> None:
    scans, _, result = _loop_run()
    assert len(result.poses) == len(scans) == result.stats.scans
    assert result.poses.stamp_ns.tolist() == [s.scan.stamp_ns for s in scans]
    assert result.poses.stamp_ns.dtype == np.int64


RES = 0.1
ORIGIN = (BOUNDS[0] - 1.0 - RES / 2, BOUNDS[1] - 1.0 - RES / 2)
SIZE = (round((BOUNDS[2] - BOUNDS[0] + 2.0) / RES) + 1,
        round((BOUNDS[3] - BOUNDS[1] + 2.0) / RES) + 1)


def _map(scans, poses: np.ndarray) -> GridMap:
    """The exact kernel's map of the scans at ``poses`` (the build's insertion, on a fixed grid
    whose cell centres lie on the walls, as tests/test_accuracy.py lays it out)."""
    grid = OccupancyGrid.from_origin(SIZE[0], SIZE[1], RES, ORIGIN)
    for scan, (x, y, yaw) in zip(scans, poses, strict=True):
        grid.insert_scan((x, y, yaw), scan.angles, scan.scan.ranges,
                         range_min=scan.scan.range_min, range_max=scan.scan.range_max)
    return grid.to_map(margin_cells=0, crop=False)


def _wall_scores(m: GridMap) -> tuple[float, float]:
    """(observed truth-wall cells with an occupied cell within one cell, occupied cells
    farther than one cell from every truth wall)."""
    wall, _ = truth_grid(m.resolution, m.origin, m.occupancy.shape)
    occ, seen = occupied(m), known(m)
    return (float((dilate(occ, 1) & wall).sum() / max(1, (wall & seen).sum())),
            float((occ & ~dilate(wall, 1)).sum() / max(1, occ.sum())))


def test_the_map_at_the_corrected_poses_matches_the_truth_grid() -> None:
    scans, truth, result = _loop_run()
    p = result.poses
    corrected = _wall_scores(_map(scans, np.stack([p.x, p.y, p.yaw], axis=1)))
    raw = _wall_scores(_map(scans, _odometry(scans)))
    exact = _wall_scores(_map(scans, truth))
    # walls where the truth has them (measured: 0.93 at the true poses, whose 1 cm range
    # noise leaves some wall cells below the occupied threshold), nothing where it has none
    assert corrected[0] >= exact[0] - 0.03 and corrected[0] > 0.9
    assert corrected[1] <= exact[1] + 0.01
    # and the odometry's map is visibly folded
    assert raw[0] < 0.5 and raw[1] > 0.3


def test_a_scan_only_log_gets_its_poses_from_matching_alone() -> None:
    scans, truth = simulated_run(600, odometry=False)
    assert all(s.base_pose.x == s.base_pose.y == s.base_pose.yaw == 0.0 for s in scans)
    result = correct_trajectory(scans, settings=CorrectionSettings(odometry=False))
    moved = aligned_to_first(result.poses, truth)
    errors = np.hypot(*(moved[:, :2] - truth[:, :2]).T)
    assert errors.mean() < 0.05
    assert errors.max() < 0.15


def test_scans_that_never_match_keep_the_odometry_and_are_reported() -> None:
    blind = range(250, 290)  # 40 scans in open space: no return at all
    scans, truth = simulated_run(600, blind=blind)
    result = correct_trajectory(scans)
    odo = _odometry(scans)
    p = np.stack([result.poses.x, result.poses.y, result.poses.yaw], axis=1)
    for i in range(blind.start + 1, blind.stop):
        got = between(tuple(p[i - 1]), tuple(p[i]))
        want = between(tuple(odo[i - 1]), tuple(odo[i]))
        # the odometry's step (7 cm), bent only by what the graph spreads along the
        # stretch to close the loop around it: the blind stretch is the chain's loosest
        # part, so it takes most of the correction (measured: up to 1.2 cm, 0.7 deg)
        assert math.hypot(got[0] - want[0], got[1] - want[1]) < 0.02
        assert abs(got[2] - want[2]) < math.radians(1.0)
    assert position_errors(result.poses, truth)[blind.start : blind.stop].max() < 0.25
    stretches = result.stats.failed_stretches
    assert (scans[blind.start].scan.stamp_ns, scans[blind.stop - 1].scan.stamp_ns) in stretches
    assert any(f"scans {blind.start}-{blind.stop - 1}" in w and "odometry kept" in w
               for w in result.stats.warnings)
    assert "odometry kept" in result.stats.summary()
    # the rest is still corrected: loops close around the blind stretch
    assert position_errors(result.poses, truth)[: blind.start].mean() < 0.1


def test_two_identical_rooms_do_not_wreck_the_trajectory() -> None:
    scans, truth = simulated_run(700, walls=TWIN_ROOMS, waypoints=TWIN_ROUTE)
    result = correct_trajectory(scans)
    errors = position_errors(result.poses, truth)
    assert errors.mean() < 0.05 and errors.max() < 0.15
    # every accepted closure says what the truth says (a wrong one, room B seen as room
    # A, would be 6 m off)
    assert result.loop_closures
    for c in result.loop_closures:
        true = between(tuple(truth[c.scan_a]), tuple(truth[c.scan_b]))
        assert math.hypot(c.relative[0] - true[0], c.relative[1] - true[1]) < 0.3


def test_the_aliasing_is_real_without_the_drift_gate() -> None:
    # the same run with Cartographer's fixed 7 m window and a search radius reaching the
    # other room: the wrong closures are found, and they fold the map (what the gate stops)
    scans, truth = simulated_run(700, walls=TWIN_ROOMS, waypoints=TWIN_ROUTE)
    ungated = CorrectionSettings(loop_base_window=7.0, loop_base_angle=math.radians(30),
                                 loop_max_distance=8.0)
    result = correct_trajectory(scans, settings=ungated)
    wrong = [c for c in result.loop_closures
             if math.dist(c.relative[:2], between(tuple(truth[c.scan_a]),
                                                  tuple(truth[c.scan_b]))[:2]) > 3.0]
    assert wrong
    assert position_errors(result.poses, truth).mean() > 0.5


def test_an_empty_log_gives_an_empty_result() -> None:
    result = correct_trajectory(iter([]))
    assert len(result.poses) == 0 and result.stats.scans == 0 and result.loop_closures == []


def test_without_gtsam_correction_says_how_to_install_it(monkeypatch) -> None:
    import gridmap_cli.slam.graph as graph
    from gridmap_cli.errors import ParameterError

    monkeypatch.setattr(graph, "gtsam", None)
    with pytest.raises(ParameterError, match=r"pip install 'gridmap-cli\[correct\]'") as info:
        correct_trajectory(iter([]))
    assert info.value.exit_code == 2


def test_progress_and_statistics_name_every_stage() -> None:
    scans, _ = simulated_run(300)
    seen: list[tuple[str, int, int | None]] = []
    result = correct_trajectory(scans, on_progress=lambda *a: seen.append(a))
    stages = {stage for stage, _, _ in seen}
    assert {"matching", "loop search", "optimisation"} <= stages
    # every stage ends complete, counts never exceed their totals
    for stage in ("matching", "loop search", "optimisation"):
        last = [(d, t) for s, d, t in seen if s == stage][-1]
        assert last[1] is not None and last[0] == last[1]
    assert all(t is None or 0 <= d <= t for _, d, t in seen)
    assert set(result.stats.seconds) == {"matching", "loop search", "optimisation"}
    summary = result.stats.summary()
    assert f"{result.stats.keyframes} keyframes" in summary and "loop closures" in summary
    as_dict = result.stats.as_dict()
    assert as_dict["loop_closures"]["accepted"] == len(result.loop_closures)
