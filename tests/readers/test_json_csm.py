"""Tests of the CSM ``laser_data`` layout of the JSON reader (gridmap_cli.readers.json_log).

Golden values come from the layout's definition (CSM's ``ld_to_json`` / ``json_to_ld``):
angles are ``theta[]`` or ``min_theta + i*(max_theta - min_theta)/(nrays - 1)``, a null
reading or ``valid[i] == 0`` is no reading, poses are ``[x, y, theta]`` with null for NaN,
``timestamp`` is ``[sec, usec]``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gridmap_cli.core.records import Pose2D, Scan
from gridmap_cli.errors import InputError
from gridmap_cli.readers.base import ReadOptions
from gridmap_cli.readers.json_log import JsonReader

NULL3 = [None, None, None]
_ABSENT = object()  # a field value that drops the field from the record
CONTAINERS = ["array", "array-pretty", "jsonl", "concatenated", "concatenated-pretty"]


def csm(**fields: Any) -> dict[str, Any]:
    """A CSM laser_data record as ld_to_json writes it; ``fields`` override or add keys."""
    record: dict[str, Any] = {
        "nrays": 5,
        "min_theta": -1.0,
        "max_theta": 1.0,
        "odometry": [1.0, 2.0, 0.5],
        "estimate": NULL3,
        "true_pose": NULL3,
        "theta": [-1.0, -0.5, 0.0, 0.5, 1.0],
        "readings": [1.0, 2.0, None, 4.0, 5.0],
        "valid": [1, 1, 0, 1, 1],
        "timestamp": [1700000000, 123456],
    }
    record.update(fields)
    return {k: v for k, v in record.items() if v is not _ABSENT}


def container(records: list[dict[str, Any]], layout: str) -> tuple[str, str]:
    """(text, file name) of the records in one of the reader's containers."""
    if layout == "array":
        return json.dumps(records), "run.json"
    if layout == "array-pretty":
        return json.dumps(records, indent=2), "run.json"
    if layout == "jsonl":
        return "\n".join(json.dumps(r) for r in records) + "\n", "run.jsonl"
    if layout == "concatenated":  # as CSM's tools write them: one object after another
        return "".join(json.dumps(r) + "\n" for r in records), "run.json"
    return "\n".join(json.dumps(r, indent=1) for r in records), "run.json"


def write(tmp_path: Path, records: list[dict[str, Any]], layout: str = "concatenated") -> Path:
    text, name = container(records, layout)
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def read(
    path: Path, chunk_size: int | None = None, **options: Any
) -> tuple[list[Scan], JsonReader]:
    cls: type[JsonReader] = JsonReader
    if chunk_size:
        cls = type("SmallChunkReader", (JsonReader,), {"chunk_size": chunk_size})
    with cls(path, ReadOptions(**options)) as reader:
        scans = list(reader.events())
    assert all(isinstance(s, Scan) for s in scans)
    return scans, reader  # type: ignore[return-value]


def error(path: Path, **options: Any) -> str:
    with pytest.raises(InputError) as info:
        read(path, **options)
    return str(info.value)


# -- golden values -------------------------------------------------------------------------


@pytest.mark.parametrize("layout", CONTAINERS)
@pytest.mark.parametrize("chunk", [None, 7])
def test_all_containers(tmp_path: Path, layout: str, chunk: int | None) -> None:
    second = csm(odometry=[3.0, 4.0, -0.25], timestamp=[1700000001, 5], readings=[5, 4, 3, 2, 1])
    path = write(tmp_path, [csm(), second], layout)
    (a, b), reader = read(path, chunk_size=chunk)
    np.testing.assert_array_equal(a.angles, [-1.0, -0.5, 0.0, 0.5, 1.0])
    np.testing.assert_array_equal(a.ranges, [1.0, 2.0, math.nan, 4.0, 5.0])
    # valid[2] == 0 makes a real reading NaN too
    np.testing.assert_array_equal(b.ranges, [5.0, 4.0, math.nan, 2.0, 1.0])
    assert a.pose == Pose2D(1.0, 2.0, 0.5) and b.pose == Pose2D(3.0, 4.0, -0.25)
    assert a.stamp_ns == 1_700_000_000_123_456_000
    assert b.stamp_ns == 1_700_000_001_000_005_000
    assert (a.range_min, a.range_max) == (0.0, math.inf)
    assert ": record 1 (line " in a.where and ": record 2 (line " in b.where
    assert a.angles.dtype == np.float64 and a.ranges.dtype == np.float64
    assert reader.read_stats.records == 2 and reader.read_stats.warnings == []


def test_angles_from_min_max_when_theta_absent(tmp_path: Path) -> None:
    path = write(tmp_path, [csm(theta=_ABSENT, min_theta=-0.5, max_theta=1.5)])
    (scan,), reader = read(path)
    np.testing.assert_array_equal(scan.angles, [-0.5, 0.0, 0.5, 1.0, 1.5])
    assert reader.read_stats.warnings == []


def test_angles_from_min_max_when_theta_incomplete(tmp_path: Path) -> None:
    path = write(tmp_path, [csm(theta=[-1.0, None, 0.0, 0.5, 1.0], min_theta=0.0, max_theta=2.0)])
    (scan,), reader = read(path)
    np.testing.assert_array_equal(scan.angles, [0.0, 0.5, 1.0, 1.5, 2.0])
    assert any("'theta' has nulls" in w for w in reader.read_stats.warnings)


def test_theta_wins_over_min_max(tmp_path: Path) -> None:
    # theta need not be uniform: it is the beams' own bearings
    theta = [0.0, 0.1, 0.3, 0.6, 1.0]
    (scan,), _ = read(write(tmp_path, [csm(theta=theta, min_theta=None, max_theta=None)]))
    np.testing.assert_array_equal(scan.angles, theta)


def test_full_circle_like_the_real_file(tmp_path: Path) -> None:
    n, lo, hi = 1024, 0.0031, 6.2801
    record = csm(
        nrays=n,
        min_theta=lo,
        max_theta=hi,
        theta=_ABSENT,
        readings=[1.0] * n,
        valid=[1] * n,
    )
    (scan,), _ = read(write(tmp_path, [record]))
    assert scan.angles[0] == lo and scan.angles[-1] == pytest.approx(hi, abs=1e-12)
    assert scan.angles[1] - scan.angles[0] == pytest.approx((hi - lo) / (n - 1))


def test_single_ray_and_empty_scan(tmp_path: Path) -> None:
    one = csm(nrays=1, theta=_ABSENT, min_theta=0.25, max_theta=0.25, readings=[2.0], valid=[1])
    empty = csm(nrays=0, theta=[], readings=[], valid=[])
    (a, b), _ = read(write(tmp_path, [one, empty]))
    np.testing.assert_array_equal(a.angles, [0.25])
    assert len(b.angles) == len(b.ranges) == 0


def test_valid_absent_keeps_every_number(tmp_path: Path) -> None:
    (scan,), _ = read(write(tmp_path, [csm(valid=_ABSENT)]))
    np.testing.assert_array_equal(scan.ranges, [1.0, 2.0, math.nan, 4.0, 5.0])


def test_valid_one_with_null_reading_is_nan(tmp_path: Path) -> None:
    (scan,), _ = read(write(tmp_path, [csm(valid=[1, 1, 1, 1, 1])]))
    assert math.isnan(scan.ranges[2]) and np.isfinite(scan.ranges).sum() == 4


def test_raw_readings_kept(tmp_path: Path) -> None:
    text = json.dumps(csm(readings=[0.0, -1.0, 1e9, 2.0, 3.0], valid=[1] * 5)).replace(
        "1000000000.0", "Infinity"
    )
    path = tmp_path / "run.json"
    path.write_text(text)
    (scan,), _ = read(path)
    np.testing.assert_array_equal(scan.ranges, [0.0, -1.0, math.inf, 2.0, 3.0])


def test_min_max_reading(tmp_path: Path) -> None:
    (scan,), _ = read(write(tmp_path, [csm(min_reading=0.1, max_reading=30)]))
    assert (scan.range_min, scan.range_max) == (0.1, 30.0)


def test_csm_is_always_radians_and_metres(tmp_path: Path) -> None:
    (scan,), _ = read(write(tmp_path, [csm(min_reading=0.1)]), angle_unit="deg", range_unit="mm")
    np.testing.assert_array_equal(scan.angles, [-1.0, -0.5, 0.0, 0.5, 1.0])
    assert scan.ranges[0] == 1.0 and scan.range_min == 0.1
    assert scan.pose == Pose2D(1.0, 2.0, 0.5)


# -- pose choice ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("true_pose", "estimate", "odometry", "expected"),
    [
        ([9.0, 8.0, 0.1], [5.0, 6.0, 0.2], [1.0, 2.0, 0.3], Pose2D(9.0, 8.0, 0.1)),
        (NULL3, [5.0, 6.0, 0.2], [1.0, 2.0, 0.3], Pose2D(5.0, 6.0, 0.2)),
        (_ABSENT, _ABSENT, [1.0, 2.0, 0.3], Pose2D(1.0, 2.0, 0.3)),
        (None, None, [1.0, 2.0, 0.3], Pose2D(1.0, 2.0, 0.3)),
    ],
)
def test_pose_priority(
    tmp_path: Path, true_pose: Any, estimate: Any, odometry: Any, expected: Pose2D
) -> None:
    record = csm(true_pose=true_pose, estimate=estimate, odometry=odometry)
    (scan,), reader = read(write(tmp_path, [record]))
    assert scan.pose == expected
    assert reader.read_stats.warnings == []


def test_no_pose_at_all_is_origin_with_warning(tmp_path: Path) -> None:
    (scan,), reader = read(write(tmp_path, [csm(odometry=NULL3)]))
    assert scan.pose == Pose2D(0.0, 0.0, 0.0)
    assert any("without a pose" in w for w in reader.read_stats.warnings)


def test_pose_source_kept_for_the_whole_file(tmp_path: Path) -> None:
    first = csm()  # odometry only
    second = csm(estimate=[7.0, 7.0, 0.0], odometry=[3.0, 3.0, 0.0])
    (a, b), reader = read(write(tmp_path, [first, second]))
    assert a.pose == Pose2D(1.0, 2.0, 0.5) and b.pose == Pose2D(3.0, 3.0, 0.0)
    assert any("'estimate'" in w and "'odometry'" in w for w in reader.read_stats.warnings)
    info = JsonReader(write(tmp_path, [first, second]), ReadOptions()).describe()
    assert any("CSM laser_data" in n and "poses from odometry" in n for n in info.notes)


def test_pose_source_missing_later_is_bad(tmp_path: Path) -> None:
    first = csm(estimate=[5.0, 6.0, 0.2])
    second = csm(estimate=NULL3)
    path = write(tmp_path, [first, second, first])
    message = error(path)
    assert "record 2 (line 2): estimate: missing or null, but record 1" in message
    scans, reader = read(path, skip_bad=True)
    assert [s.pose for s in scans] == [Pose2D(5.0, 6.0, 0.2)] * 2
    assert reader.read_stats.skipped_bad == 1


# -- timestamps ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("stamp", "ns"),
    [
        ([0, 0], 0),
        ([1, 999999], 1_999_999_000),
        ([1700000000, 1], 1_700_000_000_000_001_000),
        (12.5, 12_500_000_000),  # a plain number of seconds, as in the other layouts
    ],
)
def test_timestamps_exact(tmp_path: Path, stamp: Any, ns: int) -> None:
    (scan,), _ = read(write(tmp_path, [csm(timestamp=stamp)]))
    assert scan.stamp_ns == ns


@pytest.mark.parametrize("stamp", [_ABSENT, None, [-1, -1], [None, None]])
def test_missing_timestamp_is_record_index(tmp_path: Path, stamp: Any) -> None:
    scans, reader = read(write(tmp_path, [csm(timestamp=stamp)] * 3))
    assert [s.stamp_ns for s in scans] == [0, 1_000_000_000, 2_000_000_000]
    assert any("without 'timestamp'" in w for w in reader.read_stats.warnings)


# -- errors --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("fields", "expected"),
    [
        ({"nrays": 4}, "readings: 5 values, but nrays is 4"),
        ({"nrays": "5"}, "nrays: expected a non-negative integer, got '5'"),
        ({"nrays": -1}, "nrays: expected a non-negative integer, got -1"),
        ({"nrays": 5.0}, "nrays: expected a non-negative integer, got '5.0'"),
        ({"readings": "x"}, "readings: expected a list of 5 values (nrays), got the string"),
        ({"readings": [1, 2, "x", 4, 5]}, "readings[2]: expected a number or null, got 'x'"),
        ({"valid": [1, 1, 1]}, "valid: 3 values, but nrays is 5"),
        ({"valid": [1, 1, 2, 1, 1]}, "valid[2]: expected 0 or 1, got 2"),
        ({"valid": [1, "1", 1, 1, 1]}, "valid[1]: expected 0 or 1, got '1'"),
        ({"theta": [0, 1]}, "theta: 2 values, but nrays is 5"),
        ({"theta": [0, 1, "a", 3, 4]}, "theta[2]: expected a number or null, got 'a'"),
        ({"theta": None, "min_theta": None}, "min_theta: missing or null (needed when"),
        ({"theta": None, "max_theta": "z"}, "max_theta: expected a finite number, got 'z'"),
        ({"odometry": [1, 2]}, "odometry: expected [x, y, theta], got [1, 2]"),
        ({"odometry": [1, None, 2]}, "odometry[1]: expected a finite number, got None"),
        ({"true_pose": [1, 2, "t"]}, "true_pose[2]: expected a finite number, got 't'"),
        ({"timestamp": [1, 2, 3]}, "timestamp: expected [sec, usec], got [1, 2, 3]"),
        ({"timestamp": [1, 1000000]}, "timestamp[1]: microseconds must be 0..999999"),
        ({"timestamp": [1.5, 0]}, "timestamp[0]: expected an integer, got '1.5'"),
        ({"timestamp": "noon"}, "timestamp: expected a finite number of seconds"),
        ({"max_reading": "far"}, "max_reading: expected a number, got 'far'"),
    ],
)
@pytest.mark.parametrize("layout", ["array", "jsonl", "concatenated"])
def test_errors_name_file_record_and_field(
    tmp_path: Path, fields: dict[str, Any], expected: str, layout: str
) -> None:
    path = write(tmp_path, [csm(), csm(**fields)], layout)
    message = error(path)
    assert message.startswith(f"{path}: record 2 (line ")
    assert expected in message
    scans, reader = read(path, skip_bad=True)
    assert len(scans) == 1 and reader.read_stats.skipped_bad == 1


def test_half_a_csm_record_says_what_is_missing(tmp_path: Path) -> None:
    assert "readings: missing (a CSM laser_data record needs both" in error(
        write(tmp_path, [csm(readings=_ABSENT)])
    )
    assert "record 1 (line 1): nrays: missing" in error(write(tmp_path, [csm(nrays=_ABSENT)]))


def test_skip_bad_all_bad(tmp_path: Path) -> None:
    path = write(tmp_path, [csm(nrays=3)] * 2)
    assert "no valid records (2 bad records skipped)" in error(path, skip_bad=True)


# -- the real file ---------------------------------------------------------------------------


def test_real_stallo2_laserdata(real_logs: Path) -> None:
    path = real_logs / "carmen_raw" / "stallo2-csm-laserdata.json"
    decoder, text, pos, raw = json.JSONDecoder(), path.read_text(), 0, []
    while text[pos:].strip():
        while text[pos].isspace():
            pos += 1
        record, pos = decoder.raw_decode(text, pos)
        raw.append(record)

    scans, _ = read(path)
    assert len(scans) == 2 == len(raw)
    for scan, record in zip(scans, raw, strict=True):
        assert len(scan.ranges) == len(scan.angles) == record["nrays"] == 1024
        assert int(np.isfinite(scan.ranges).sum()) == sum(record["valid"])
        np.testing.assert_array_equal(scan.angles, record["theta"])
        # estimate and true_pose are all null in this file: the odometry is the pose
        assert scan.pose == Pose2D(*record["odometry"])
    assert [int(np.isfinite(s.ranges).sum()) for s in scans] == [736, 644]
    assert [s.stamp_ns for s in scans] == [0, 1_000_000_000]  # no timestamp field


def test_real_stallo2_builds_a_map(real_logs: Path) -> None:
    from gridmap_cli.mapping.pipeline import build_map

    result = build_map([real_logs / "carmen_raw" / "stallo2-csm-laserdata.json"])
    assert result.stats.scans_used == 2
    occupancy = result.map.occupancy
    assert (occupancy > 50).sum() > 0 and ((occupancy >= 0) & (occupancy < 50)).sum() > 0
