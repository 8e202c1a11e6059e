"""The build's trajectory keeps its newest poses in plain columns (issue 16).

:class:`~gridmap_cli.mapping.insertion.Trajectory` used to write each pose into a numpy
row as it came; it now gathers the newest ones in two lists and makes a chunk of every
``CHUNK``. Checked against that row-at-a-time store (kept here as it was) on
hypothesis-generated poses, small chunks so that several fill: the same float64 and int64
bits from ``arrays``, iteration and indexing, and after ``from_arrays``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gridmap_cli.core.records import Pose2D
from gridmap_cli.mapping.insertion import Trajectory


class RowTrajectory:
    """The trajectory's store as it was: preallocated chunks, a row written a pose."""

    def __init__(self, chunk: int) -> None:
        self.chunk, self.rows, self.stamps, self.fill = chunk, [], [], chunk

    def append(self, stamp_ns: int, pose: Pose2D) -> None:
        if self.fill == self.chunk:
            self.rows.append(np.empty((self.chunk, 3), dtype=np.float64))
            self.stamps.append(np.empty(self.chunk, dtype=np.int64))
            self.fill = 0
        self.rows[-1][self.fill] = (pose.x, pose.y, pose.yaw)
        self.stamps[-1][self.fill] = stamp_ns
        self.fill += 1

    def arrays(self):
        n = max(0, len(self.rows) - 1) * self.chunk + (self.fill if self.rows else 0)
        if not n:
            return np.empty(0, dtype=np.int64), np.empty((0, 3))
        return np.concatenate(self.stamps)[:n], np.concatenate(self.rows)[:n]


values = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**6, 10**6),
                   st.floats(width=32).map(np.float32))


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.integers(-(2**63), 2**63 - 1), values, values, values),
                max_size=40), st.sampled_from([1, 3, 8]))
def test_columns_equal_rows_written_a_pose_at_a_time(poses, chunk):
    class Small(Trajectory):
        CHUNK = chunk

    columns, rows = Small(), RowTrajectory(chunk)
    for stamp, x, y, yaw in poses:
        columns.append(stamp, Pose2D(x, y, yaw))
        rows.append(stamp, Pose2D(x, y, yaw))
    stamps, got = columns.arrays()
    want_stamps, want = rows.arrays()
    assert len(columns) == len(poses)
    assert stamps.dtype == np.int64 and got.dtype == np.float64 and got.shape == (len(poses), 3)
    assert stamps.tobytes() == want_stamps.tobytes() and got.tobytes() == want.tobytes()
    expected = [(int(s), Pose2D(*(float(v) for v in row))) for s, row in
                zip(want_stamps, want, strict=True)]
    same = [(s, np.array([p.x, p.y, p.yaw]).tobytes()) for s, p in expected]
    assert [(s, np.array([p.x, p.y, p.yaw]).tobytes()) for s, p in columns] == same
    assert [(s, np.array([p.x, p.y, p.yaw]).tobytes())
            for s, p in (columns[i] for i in range(-len(poses), len(poses)))] == same + same
    again = Small.from_arrays(stamps, got)
    assert len(again) == len(poses)
    assert [x.tobytes() for x in again.arrays()] == [stamps.tobytes(), got.tobytes()]
    with pytest.raises(IndexError):
        columns[len(poses)]


def test_a_full_chunk_is_made_when_the_last_pose_of_it_comes():
    """Three poses in chunks of two: one chunk of the first two, the third in the columns;
    the third read back exactly, by index and at the end of the arrays."""
    class Small(Trajectory):
        CHUNK = 2

    trajectory = Small()
    for i in range(3):
        trajectory.append(10 * i, Pose2D(i + 0.5, -i, math.pi / (i + 1)))
    assert len(trajectory._chunks) == 1 and trajectory._times == [20]
    assert trajectory[2] == (20, Pose2D(2.5, -2.0, math.pi / 3))
    assert trajectory[-3] == (0, Pose2D(0.5, 0.0, math.pi))
    stamps, poses = trajectory.arrays()
    assert stamps.tolist() == [0, 10, 20]
    assert poses[2].tolist() == [2.5, -2.0, math.pi / 3]
