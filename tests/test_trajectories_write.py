from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gridmap_cli.core.records import Pose2D
from gridmap_cli.errors import InputError, OutputError
from gridmap_cli.mapping.insertion import Trajectory
from gridmap_cli.trajectories import (
    format_trajectory_csv,
    read_trajectory_csv,
    write_trajectory_csv,
)

finite = st.floats(allow_nan=False, allow_infinity=False)
poses = st.lists(
    st.tuples(st.integers(-(2**63), 2**63 - 1), st.builds(Pose2D, finite, finite, finite)),
    max_size=20,
)


def test_format_is_exact():
    text = format_trajectory_csv([(1700000000000000000, Pose2D(0.0125, -3.5, 1.5707963267948966))])
    assert text == "stamp_ns,x,y,yaw\n1700000000000000000,0.0125,-3.5,1.5707963267948966\n"


@settings(max_examples=100, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(items=poses)
def test_round_trip(tmp_path, items):
    path = write_trajectory_csv(tmp_path / "t.csv", items)
    assert list(read_trajectory_csv(path)) == items


def _trajectory(items):
    trajectory = Trajectory()
    for stamp, pose in items:
        trajectory.append(stamp, pose)
    return trajectory


@settings(max_examples=100)
@given(items=poses)
def test_a_builds_trajectory_is_formatted_from_its_columns_exactly(items):
    # The column-wise path must give the very text of the pair-by-pair one.
    text = format_trajectory_csv(_trajectory(items))
    assert text == format_trajectory_csv(list(items))
    assert text.count("\n") == len(items) + 1


def test_a_builds_trajectory_with_a_non_finite_pose_is_refused():
    trajectory = _trajectory([(5, Pose2D(1.0, 2.0, 0.0)), (7, Pose2D(0.0, float("inf"), 0.0))])
    with pytest.raises(OutputError, match="#1 at 7 ns is not finite"):
        format_trajectory_csv(trajectory)


def test_writer_refuses_non_finite_and_non_integer_stamps(tmp_path):
    with pytest.raises(OutputError, match="not finite"):
        format_trajectory_csv([(1, Pose2D(float("nan"), 0.0, 0.0))])
    with pytest.raises(OutputError, match="integer"):
        format_trajectory_csv([(1.5, Pose2D(0.0, 0.0, 0.0))])
    with pytest.raises(OutputError):
        format_trajectory_csv([(1, (0.0, 0.0, 0.0))])


def test_reader_tolerates_bom_crlf_blank_lines_and_spaces(tmp_path):
    path = tmp_path / "t.csv"
    path.write_bytes(b"\xef\xbb\xbfstamp_ns, x, y, yaw\r\n\r\n 5 , 1.0,2,3\r\n")
    assert list(read_trajectory_csv(path)) == [(5, Pose2D(1.0, 2.0, 3.0))]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("time,x,y,theta\n1,0,0,0\n", "line 1: expected the header"),
        ("stamp_ns,x,y,yaw\n1,0,0,0\n2,0,0\n", "line 3: expected 4 fields"),
        ("stamp_ns,x,y,yaw\n1.5,0,0,0\n", "line 2: stamp_ns must be an integer"),
        ("stamp_ns,x,y,yaw\n\n1,0,abc,0\n", "line 3: y must be a finite number"),
        ("stamp_ns,x,y,yaw\n1,0,0,nan\n", "line 2: yaw must be a finite number"),
        ("", "empty trajectory"),
    ],
)
def test_reader_errors_name_file_and_line(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=f"bad.csv: {message}" if "line" in message else message):
        list(read_trajectory_csv(path))


def test_reader_missing_file(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        list(read_trajectory_csv(tmp_path / "none.csv"))
