"""Posed scans as the kernel takes them: one conversion for the build and the grid."""

from __future__ import annotations

import math

import numpy as np

from gridmap_cli.core.records import Pose2D, PosedScan, Scan, kernel_batch

ANGLES = np.array([-0.5, 0.0, 0.5])


def _posed(range_min: float, range_max: float, mirrored: bool = False) -> PosedScan:
    scan = Scan(7, ANGLES, np.array([1.0, 2.0, 3.0]), range_min, range_max, where="x #1")
    return PosedScan(scan, Pose2D(1.0, 2.0, 0.25), Pose2D(0.0, 0.0, 0.0), mirrored)


def test_the_batch_holds_the_sensor_poses_and_the_logs_limits() -> None:
    batch = kernel_batch([_posed(0.1, 8.0), _posed(0.2, 9.0, mirrored=True)])
    np.testing.assert_array_equal(batch.poses, [[1.0, 2.0, 0.25], [1.0, 2.0, 0.25]])
    np.testing.assert_array_equal(batch.range_min, [0.1, 0.2])
    np.testing.assert_array_equal(batch.range_max, [8.0, 9.0])
    assert batch.angles[0] is ANGLES  # shared, not copied
    np.testing.assert_array_equal(batch.angles[1], -ANGLES)  # upside down: the other way
    np.testing.assert_array_equal(batch.ranges[1], [1.0, 2.0, 3.0])


def test_user_limits_win_and_a_logged_nan_means_no_limit() -> None:
    scans = [_posed(math.nan, math.nan)]
    unlimited = kernel_batch(scans)
    assert (unlimited.range_min[0], unlimited.range_max[0]) == (0.0, math.inf)
    limited = kernel_batch(scans, min_range=0.5, max_range=4.0)
    assert (limited.range_min[0], limited.range_max[0]) == (0.5, 4.0)


def test_records_made_through_their_slots_hold_what_was_given_and_stay_frozen() -> None:
    """The records' ``__init__`` (filling the slots directly, issue 16) takes the dataclass's
    parameters: positional, by keyword, with its defaults; assigning a field still raises."""
    import dataclasses

    import pytest

    from gridmap_cli.core.records import PoseStamped, Transform3D, TransformStamped

    t = Transform3D(translation=(1.0, 2.0, 3.0), rotation=(0.0, 0.0, 0.0, 1.0))
    sample = TransformStamped(5, "odom", child="base", transform=t)
    assert (sample.stamp_ns, sample.parent, sample.child, sample.transform) == (5, "odom",
                                                                              "base", t)
    assert sample.static is False and sample.where == ""  # the defaults
    scan = Scan(3, ANGLES, ANGLES, frame_id="laser")
    assert (scan.range_min, scan.range_max, scan.pose, scan.topic) == (0.0, math.inf, None, "")
    assert PoseStamped(1, "odom", "base", t, where="w").topic == ""
    assert Pose2D(1.0, 2.0, 3.0) == Pose2D(yaw=3.0, x=1.0, y=2.0) != Pose2D(1.0, 2.0, 3.5)
    assert hash(Pose2D(1.0, 2.0, 3.0)) == hash(Pose2D(1.0, 2.0, 3.0))
    assert dataclasses.replace(sample, static=True).static is True
    for record, name in ((Pose2D(0.0, 0.0, 0.0), "x"), (sample, "stamp_ns"), (scan, "where")):
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(record, name, 1)
    with pytest.raises(TypeError):
        Pose2D(1.0, 2.0)  # type: ignore[call-arg]
    assert PosedScan(scan, Pose2D(1.0, 0.0, 0.0), Pose2D(0.0, 0.0, 0.0)).mirrored is False


def _row_at_a_time(scans, min_range, max_range):
    """kernel_batch's arrays as it made them before issue 16: written a scan at a time."""
    from gridmap_cli.core.records import _limit

    n = len(scans)
    poses, low, high = np.empty((n, 3)), np.empty(n), np.empty(n)
    for i, posed in enumerate(scans):
        pose, scan = posed.sensor_pose, posed.scan
        poses[i] = (pose.x, pose.y, pose.yaw)
        low[i] = _limit(min_range, scan.range_min, 0.0)
        high[i] = _limit(max_range, scan.range_max, math.inf)
    return poses, low, high


def test_the_batch_arrays_are_those_written_a_scan_at_a_time() -> None:
    """Gathered in lists and made arrays once (issue 16): the same float64 bits, for
    hypothesis-generated poses (NaN, infinities, float32, ints) and limits, empty too."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    value = st.one_of(st.floats(), st.integers(-10**9, 10**9), st.floats(width=32).map(np.float32))
    limit = st.one_of(st.none(), st.floats(min_value=0.0))

    @settings(max_examples=150, deadline=None)
    @given(st.lists(st.tuples(value, value, value, st.floats(), st.floats()), max_size=20),
           limit, limit)
    def check(rows, min_range, max_range) -> None:
        scans = [PosedScan(Scan(0, ANGLES, ANGLES, lo, hi), Pose2D(x, y, yaw), Pose2D(0, 0, 0))
                 for x, y, yaw, lo, hi in rows]
        batch = kernel_batch(scans, min_range, max_range)
        got = (batch.poses, batch.range_min, batch.range_max)
        want = _row_at_a_time(scans, min_range, max_range)
        assert [(a.dtype, a.shape, a.tobytes()) for a in got] == [
            (a.dtype, a.shape, a.tobytes()) for a in want]

    check()
