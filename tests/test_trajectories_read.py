from __future__ import annotations

import math
from pathlib import Path

import pytest

from gridmap_cli.core.records import Pose2D, Transform3D
from gridmap_cli.core.timestamps import parse_seconds_ns as seconds_to_ns
from gridmap_cli.errors import InputError
from gridmap_cli.text_lines import MAX_LINE_CHARS
from gridmap_cli.trajectories import (
    detect_trajectory_format,
    read_trajectory,
    read_trajectory_csv,
    read_tum,
    write_trajectory_csv,
)

TUM = """# ground truth trajectory
# timestamp tx ty tz qx qy qz qw
1305031102.175304 1.3405 0.6266 1.6575 0.6574 0.6126 -0.2949 -0.3248

1305031102.211214\t1.3303 0.6256 1.6464 0 0 0 2
"""


def test_seconds_to_ns_is_exact():
    assert seconds_to_ns("1305031102.175304") == 1_305_031_102_175_304_000
    assert seconds_to_ns("1700000000.123456789") == 1_700_000_000_123_456_789
    assert seconds_to_ns("-0.5") == -500_000_000
    assert seconds_to_ns("1.5e2") == 150_000_000_000
    assert seconds_to_ns("0.0000000005") == 0  # half-even
    assert seconds_to_ns("0.0000000015") == 2
    for bad in ("nan", "inf", "x", ""):
        with pytest.raises(ValueError):
            seconds_to_ns(bad)


def test_read_tum(tmp_path):
    path = tmp_path / "traj.txt"
    path.write_text(TUM)
    assert detect_trajectory_format(path) == "tum"
    samples = list(read_trajectory(path))
    assert [s for s, _ in samples] == [1_305_031_102_175_304_000, 1_305_031_102_211_214_000]
    first = samples[0][1]
    assert isinstance(first, Transform3D)
    assert first.translation == (1.3405, 0.6266, 1.6575)
    assert math.fsum(c * c for c in first.rotation) == pytest.approx(1.0)
    assert samples[1][1].rotation == (0.0, 0.0, 0.0, 1.0)  # normalised


def test_read_gridmap_csv_through_the_writers_reader(tmp_path):
    poses = [(1_700_000_000_000_000_000, Pose2D(0.1, -0.2, 3.0)),
             (1_700_000_000_250_000_000, Pose2D(1 / 3, 2.0, -math.pi))]
    path = write_trajectory_csv(tmp_path / "t.csv", poses)
    assert detect_trajectory_format(path) == "csv"
    assert list(read_trajectory(path)) == poses


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("# c\n1 2 3 4 0 0 0 1\n2 2 3\n", r"line 3: expected 8 fields"),
        ("1 2 3 4 0 0 0 1\n2 2 3 4 0 0 x 1\n", r"line 2: expected numbers"),
        ("1 2 3 4 0 0 0 1\n0.5 2 3 4 0 0 0 1\n", r"line 2: stamps must not decrease"),
        ("1 2 3 4 0 0 0 0\n", r"line 1: quaternion .* zero length"),
        ("1 2 3 inf 0 0 0 1\n", r"line 1: non-finite"),
    ],
)
def test_tum_errors_name_file_and_line(tmp_path, text, match):
    path = tmp_path / "bad.tum"
    path.write_text(text)
    with pytest.raises(InputError, match=match) as info:
        list(read_tum(path))
    assert str(path) in str(info.value)


def test_csv_stamps_must_not_decrease(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("stamp_ns,x,y,yaw\n10,0,0,0\n5,0,0,0\n")
    with pytest.raises(InputError, match="must not decrease"):
        list(read_trajectory(path))


def test_unknown_or_empty(tmp_path):
    path = tmp_path / "x.txt"
    path.write_text("time,x,y\n1,2,3\n")
    with pytest.raises(InputError, match=r"TUM file .* gridmap CSV"):
        read_trajectory(path)
    path.write_text("# only a comment\n\n")
    with pytest.raises(InputError, match="empty trajectory"):
        read_trajectory(path)
    with pytest.raises(InputError, match="cannot read"):
        read_trajectory(tmp_path / "missing.txt")


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="no /dev/zero")
def test_a_device_without_line_ends_is_refused_at_its_first_line():
    # a plain line iteration read /dev/zero until memory ran out
    zero = Path("/dev/zero")
    for call in (detect_trajectory_format, lambda p: list(read_trajectory_csv(p)),
                 lambda p: list(read_tum(p))):
        with pytest.raises(InputError, match=r"^/dev/zero: line 1: longer than 1,048,576 "
                                             "characters: not a trajectory file"):
            call(zero)


def test_lines_up_to_the_limit_are_read(tmp_path):
    path = tmp_path / "t.tum"
    path.write_text("1.0 0 0 0 0 0 0 1" + " " * (MAX_LINE_CHARS - 17) + "\n2.0 1 0 0 0 0 0 1\n")
    assert [stamp for stamp, _ in read_tum(path)] == [1_000_000_000, 2_000_000_000]
    path.write_text("1.0 0 0 0 0 0 0 1" + " " * (MAX_LINE_CHARS - 16) + "\n")
    with pytest.raises(InputError, match=r"t.tum: line 1: longer than 1,048,576"):
        list(read_tum(path))
