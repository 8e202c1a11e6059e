"""Tests of the CSV long-form reader (gridmap_cli.readers.csv_log)."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gridmap_cli.core.records import Scan
from gridmap_cli.core.timestamps import parse_seconds_ns
from gridmap_cli.errors import InputError, ParameterError
from gridmap_cli.readers import csv_log
from gridmap_cli.readers.base import ReadOptions
from gridmap_cli.readers.csv_log import CsvReader
from gridmap_cli.readers.registry import open_log
from gridmap_cli.readers.text_values import COORDINATE_LIMIT_M, STAMP_LIMIT_NS

HEADER = "timestamp,x,y,theta,angle,distance"


def write(tmp_path: Path, text: str, name: str = "run.csv") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def read(path: Path, **options: object) -> tuple[list[Scan], CsvReader]:
    with CsvReader(path, ReadOptions(**options)) as reader:  # type: ignore[arg-type]
        scans = list(reader.events())
    assert all(isinstance(s, Scan) for s in scans)
    return scans, reader  # type: ignore[return-value]


def seconds_text(ns: int) -> str:
    return f"{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}"


def fmt(value: float) -> str:
    return repr(float(value))


# -- round trips ---------------------------------------------------------------------------

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
metres = st.floats(-COORDINATE_LIMIT_M, COORDINATE_LIMIT_M)  # the bound docs/formats.md sets
ranges_st = st.one_of(metres, st.just(math.inf), st.just(-math.inf), st.just(math.nan))
scan_st = st.tuples(
    st.integers(0, STAMP_LIMIT_NS),
    st.tuples(metres, metres, finite),
    st.lists(st.tuples(finite, ranges_st), min_size=1, max_size=6),
)


def distinct_consecutive(scans: list) -> list:
    out: list = []
    for scan in scans:
        if not out or out[-1][0] != scan[0]:
            out.append(scan)
    return out


def csv_text(scans: list, header: str = HEADER) -> str:
    lines = [header]
    for ns, (x, y, th), beams in scans:
        lines.extend(
            f"{seconds_text(ns)},{fmt(x)},{fmt(y)},{fmt(th)},{fmt(a)},{fmt(r)}" for a, r in beams
        )
    return "\n".join(lines) + "\n"


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(scans=st.lists(scan_st, min_size=1, max_size=5).map(distinct_consecutive))
def test_round_trip_exact(tmp_path: Path, scans: list) -> None:
    path = write(tmp_path, csv_text(scans))
    got, reader = read(path)
    assert len(got) == len(scans)
    assert reader.read_stats.records == len(scans)
    for scan, (ns, (x, y, th), beams) in zip(got, scans, strict=True):
        assert scan.stamp_ns == ns
        assert scan.pose is not None
        assert (scan.pose.x, scan.pose.y, scan.pose.yaw) == (x, y, th)
        assert scan.angles.dtype == np.float64 and scan.ranges.dtype == np.float64
        np.testing.assert_array_equal(scan.angles, [a for a, _ in beams])
        np.testing.assert_array_equal(scan.ranges, [r for _, r in beams])


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    scans=st.lists(
        st.tuples(
            st.integers(0, STAMP_LIMIT_NS),
            st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-720, 720)),
            st.lists(st.tuples(st.floats(-360, 360), st.floats(0, 1e5)), min_size=1, max_size=4),
        ),
        min_size=1,
        max_size=4,
    ).map(distinct_consecutive)
)
def test_round_trip_degrees_millimetres(tmp_path: Path, scans: list) -> None:
    path = write(tmp_path, csv_text(scans))
    got, _ = read(path, angle_unit="deg", range_unit="mm")
    for scan, (ns, (x, y, th), beams) in zip(got, scans, strict=True):
        assert scan.stamp_ns == ns
        assert scan.pose is not None
        assert scan.pose.x == x and scan.pose.y == y  # x, y stay metres
        assert scan.pose.yaw == pytest.approx(math.radians(th), rel=1e-15, abs=1e-300)
        np.testing.assert_allclose(scan.angles, np.deg2rad([a for a, _ in beams]), rtol=1e-15)
        np.testing.assert_allclose(scan.ranges, [r / 1000.0 for _, r in beams], rtol=1e-15)


# -- timestamps ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "ns"),
    [
        ("1700000000.123456789", 1700000000123456789),
        ("1700000000", 1700000000000000000),
        ("1700000000.5", 1700000000500000000),
        ("0.000000001", 1),
        ("1.7e9", 1700000000000000000),
        ("-1.5", -1500000000),
        ("1700000000.1234567895", 1700000000123456790),  # half to even below 1 ns
        ("1700000000.1234567885", 1700000000123456788),
        (" 12.25 ", 12250000000),
    ],
)
def test_parse_seconds_ns_exact(text: str, ns: int) -> None:
    assert parse_seconds_ns(text) == ns


@pytest.mark.parametrize("text", ["", "abc", "nan", "inf", "1_000", "1.2.3", "0x10", "1e99999"])
def test_parse_seconds_ns_rejects(text: str) -> None:
    with pytest.raises(ValueError):
        parse_seconds_ns(text)


def test_timestamp_not_via_float(tmp_path: Path) -> None:
    path = write(tmp_path, f"{HEADER}\n1700000000.123456789,0,0,0,0,1\n")
    (scan,), _ = read(path)
    assert scan.stamp_ns == 1700000000123456789
    assert scan.stamp_ns != round(1700000000.123456789 * 1e9)


# -- grouping, header, comments ------------------------------------------------------------


def test_grouping_and_where(tmp_path: Path) -> None:
    text = (
        "# comment\n"
        f"{HEADER}\n"
        "10.0,1,2,0.5,0.1,1.0\n"
        "10.00,1,2,0.5,0.2,inf\n"  # same time, other spelling
        "\n"
        "  # indented comment\n"
        "11,1,2,0.5,0.1,nan\n"
        "11,1,2,0.5,0.3,-inf\n"
        "10,3,4,0.0,0.1,2\n"  # time goes back: a new scan, and a warning
    )
    path = write(tmp_path, text)
    scans, reader = read(path)
    assert [s.stamp_ns for s in scans] == [10 * 10**9, 11 * 10**9, 10 * 10**9]
    assert [len(s.ranges) for s in scans] == [2, 2, 1]
    assert [s.where for s in scans] == [f"{path}: line 3", f"{path}: line 7", f"{path}: line 9"]
    np.testing.assert_array_equal(scans[0].ranges, [1.0, math.inf])
    assert math.isnan(scans[1].ranges[0]) and scans[1].ranges[1] == -math.inf
    assert scans[2].pose is not None and (scans[2].pose.x, scans[2].pose.y) == (3.0, 4.0)
    assert scans[0].range_min == 0.0 and scans[0].range_max == math.inf
    assert scans[0].frame_id == "" and scans[0].topic == ""
    assert len(reader.read_stats.warnings) == 1 and "line 9" in reader.read_stats.warnings[0]
    assert reader.read_stats.records == 3


def test_columns_by_name_any_order_and_case(tmp_path: Path) -> None:
    path = write(tmp_path, " Distance , ANGLE,theta,y,x,timestamp\n1.5,0.25,0.5,2,1,7\n")
    (scan,), _ = read(path)
    assert scan.stamp_ns == 7 * 10**9
    assert scan.pose is not None and (scan.pose.x, scan.pose.y, scan.pose.yaw) == (1, 2, 0.5)
    np.testing.assert_array_equal(scan.angles, [0.25])
    np.testing.assert_array_equal(scan.ranges, [1.5])


def test_commented_header(tmp_path: Path) -> None:
    path = write(tmp_path, f"# note\n#{HEADER}\n1,0,0,0,0,1\n")
    (scan,), _ = read(path)
    assert scan.where == f"{path}: line 3"


def test_crlf_and_bom(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    path.write_bytes(("\ufeff" + HEADER + "\r\n1,0,0,0,0,1\r\n1,0,0,0,1,2\r\n").encode())
    (scan,), _ = read(path)
    np.testing.assert_array_equal(scan.ranges, [1.0, 2.0])


def test_units_degrees_millimetres(tmp_path: Path) -> None:
    path = write(tmp_path, f"{HEADER}\n1,1000,2000,90,-90,1500\n1,1000,2000,90,180,inf\n")
    (scan,), _ = read(path, angle_unit="deg", range_unit="mm")
    assert scan.pose is not None
    assert (scan.pose.x, scan.pose.y) == (1000.0, 2000.0)  # x, y are always metres
    assert scan.pose.yaw == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(scan.angles, [-math.pi / 2, math.pi])
    np.testing.assert_array_equal(scan.ranges, [1.5, math.inf])


def test_bad_unit_is_parameter_error(tmp_path: Path) -> None:
    path = write(tmp_path, f"{HEADER}\n1,0,0,0,0,1\n")
    with pytest.raises(ParameterError, match="grad"):
        CsvReader(path, ReadOptions(angle_unit="grad"))
    with pytest.raises(ParameterError, match="cm"):
        CsvReader(path, ReadOptions(range_unit="cm"))


def test_registry_opens_csv(tmp_path: Path) -> None:
    path = write(tmp_path, f"{HEADER}\n1,0,0,0,0,1\n")
    with open_log(path, ReadOptions()) as reader:
        assert isinstance(reader, CsvReader)
        assert reader.format_name == "csv"
        assert reader.path == path
        assert len(list(reader.events())) == 1


def test_describe(tmp_path: Path) -> None:
    path = write(tmp_path, f"{HEADER}\n2,0,0,0,0,1\n2,0,0,0,1,1\n1,0,0,0,0,1\nbad\n")
    reader = CsvReader(path, ReadOptions(skip_bad=True))
    info = reader.describe()
    assert info.format == "csv" and info.path == path
    assert (info.start_ns, info.end_ns) == (10**9, 2 * 10**9)
    assert info.topics[0].count == 2
    assert info.pose_sources_available == "inline"
    assert any("3 beams" in note for note in info.notes)
    assert reader.read_stats.records == 0  # describe leaves the stats alone


# -- errors --------------------------------------------------------------------------------


def error(path: Path, **options: object) -> str:
    with pytest.raises(InputError) as info:
        read(path, **options)
    assert info.value.exit_code == 1
    message = str(info.value)
    assert message.startswith(f"{path}: ")
    assert "\n" not in message
    return message


@pytest.mark.parametrize(
    ("text", "line", "needle"),
    [
        ("", 1, "empty file"),
        ("# only a comment\n\n", 2, "empty file"),
        (f"{HEADER}\n", 1, "header only"),
        (f"# c\n{HEADER}\n# c\n", 2, "header only"),
        ("timestamp,x,y,theta,angle\n1,0,0,0,0\n", 1, "missing 'distance'"),
        ("timestamp,x,y,yaw,angle,distance\n", 1, "unknown 'yaw'"),
        (f"{HEADER},intensity\n", 1, "unknown 'intensity'"),
        ("timestamp,x,x,theta,angle,distance\n", 1, "repeated 'x'"),
        ("1,0,0,0,0,1\n", 1, "got a data row"),
        (f"{HEADER}\n1,0,0,0,0,1\n1,0,0,0\n", 3, "expected 6 columns"),
        (f"{HEADER}\n1,0,0,0,0,1\n1,0,0,0,0,1,\n", 3, "got 7"),
        (f"{HEADER}\n1,0,0,0,0,abc\n", 2, "column 'distance': expected a number, got 'abc'"),
        (f"{HEADER}\n1,0,zero,0,0,1\n", 2, "column 'y'"),
        (f"{HEADER}\n1,0,0,0,nan,1\n", 2, "column 'angle': expected a finite number"),
        (f"{HEADER}\n1,inf,0,0,0,1\n", 2, "column 'x': expected a finite number"),
        (f"{HEADER}\nnow,0,0,0,0,1\n", 2, "column 'timestamp'"),
        (f"{HEADER}\n1,0,0,0,0,1\n\n1,0,0,0,0,\n", 4, "column 'distance'"),
        (f"{HEADER}\n1,0,0,0,0,1\n1,0,0.5,0,0.1,1\n", 3, "starts at line 2"),
        (f"{HEADER}\n1,,,,0,1\n", 2, "column 'x': expected a number, got ''"),
        (f"{HEADER}\n1,0,0,0,0,1\n1,0,,0,0,1\n", 3, "column 'y': expected a number, got ''"),
    ],
)
def test_errors_name_file_and_line(tmp_path: Path, text: str, line: int, needle: str) -> None:
    path = write(tmp_path, text)
    message = error(path)
    assert message.startswith(f"{path}: line {line}: "), message
    assert needle in message, message


def test_header_error_names_expected_header(tmp_path: Path) -> None:
    path = write(tmp_path, "t,x,y,theta,angle,distance\n")
    with pytest.raises(InputError, match="timestamp,x,y,theta,angle,distance"):
        CsvReader(path, ReadOptions())  # fails early, at open time


def test_wrong_count_message_lists_columns(tmp_path: Path) -> None:
    path = write(tmp_path, f"{HEADER}\n1,0,0,0\n")
    assert error(path) == (
        f"{path}: line 2: expected 6 columns (timestamp,x,y,theta,angle,distance), got 4"
    )


def test_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    path.write_bytes(HEADER.encode() + b"\n1,0,0,0,0,1\n1,0,0,0,0,\xff\xfe\n")
    message = error(path)
    assert "UTF-8" in message


def test_missing_file() -> None:
    with pytest.raises(InputError, match="cannot read"):
        CsvReader(Path("/nonexistent/run.csv"), ReadOptions())


# -- skip_bad ------------------------------------------------------------------------------


def test_skip_bad_counts_rows(tmp_path: Path) -> None:
    text = (
        f"{HEADER}\n"
        "1,0,0,0,0,1\n"
        "1,0,0,0\n"  # wrong count
        "1,0,0,0,0.1,x\n"  # not a number
        "1,5,0,0,0.2,1\n"  # pose differs
        "1,0,0,0,0.3,2\n"
        "2,0,0,0,nan,1\n"  # angle nan
        "2,0,0,0,0,3\n"
    )
    path = write(tmp_path, text)
    scans, reader = read(path, skip_bad=True)
    assert reader.read_stats.skipped_bad == 4
    # the first five skipped rows are quoted, naming their lines
    skipped = [w for w in reader.read_stats.warnings if w.startswith("skipped: ")]
    assert [w.split(": line ")[1].split(":")[0] for w in skipped] == ["3", "4", "5", "7"]
    assert [len(s.ranges) for s in scans] == [2, 1]
    np.testing.assert_array_equal(scans[0].ranges, [1.0, 2.0])


def test_skip_bad_all_rows_bad(tmp_path: Path) -> None:
    path = write(tmp_path, f"{HEADER}\n1,0\n2,0\n")
    message = error(path, skip_bad=True)
    assert "no valid data rows (2 bad rows skipped)" in message


def test_skip_bad_never_skips_header(tmp_path: Path) -> None:
    path = write(tmp_path, "timestamp,x,y\n1,0,0\n")
    with pytest.raises(InputError, match="line 1: bad header"):
        CsvReader(path, ReadOptions(skip_bad=True))


# -- streaming -----------------------------------------------------------------------------


class SpyText(io.StringIO):
    """A text file that counts the characters handed out (by iteration or read)."""

    def __init__(self, text: str) -> None:
        super().__init__(text)
        self.served = 0

    def __next__(self) -> str:
        line = super().__next__()
        self.served += len(line)
        return line

    def read(self, size: int | None = -1) -> str:
        chunk = super().read(size)
        self.served += len(chunk)
        return chunk


def test_streams_without_reading_whole_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    rows = [HEADER]
    for i in range(3000):
        rows.extend(f"{i}.5,{i},0,0,{a / 10},{a}" for a in range(20))
    text = "\n".join(rows) + "\n"
    path = write(tmp_path, text)
    spies: list[SpyText] = []

    def spy_open(p: Path) -> SpyText:
        spies.append(SpyText(text))
        return spies[-1]

    monkeypatch.setattr(csv_log, "_open_text", spy_open)
    with CsvReader(path, ReadOptions()) as reader:
        events = reader.events()
        first = next(events)
        assert isinstance(first, Scan) and len(first.ranges) == 20
        spy = spies[-1]
        assert spy.served < len(text) // 100  # only the first scan (and a bit) was read
        second = next(events)
        assert isinstance(second, Scan) and second.stamp_ns == 1_500_000_000
        assert spy.served < len(text) // 100
        assert sum(1 for _ in events) == 2998
    assert spy.closed
