"""Tests of the JSON / JSON Lines reader (gridmap_cli.readers.json_log)."""

from __future__ import annotations

import io
import itertools
import json
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gridmap_cli.core.records import Scan
from gridmap_cli.errors import InputError, ParameterError
from gridmap_cli.readers import json_log
from gridmap_cli.readers.base import ReadOptions
from gridmap_cli.readers.json_log import JsonReader
from gridmap_cli.readers.registry import detect_format, open_log
from gridmap_cli.readers.text_values import COORDINATE_LIMIT_M, STAMP_LIMIT_NS

FIXTURE_SETTINGS = settings(
    deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


def write(tmp_path: Path, text: str, name: str = "run.json") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def reader_with_chunk(chunk_size: int) -> type[JsonReader]:
    return type("SmallChunkReader", (JsonReader,), {"chunk_size": chunk_size})


def read(
    path: Path, chunk_size: int | None = None, **options: object
) -> tuple[list[Scan], JsonReader]:
    cls = reader_with_chunk(chunk_size) if chunk_size else JsonReader
    with cls(path, ReadOptions(**options)) as reader:  # type: ignore[arg-type]
        scans = list(reader.events())
    assert all(isinstance(s, Scan) for s in scans)
    return scans, reader  # type: ignore[return-value]


def seconds_text(ns: int) -> str:
    return f"{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}"


def scan_object(
    ns: int, pose: tuple, beams: list, key: str = "scan", indent: int | None = None
) -> str:
    body = json.dumps({"pose": list(pose), key: beams}, indent=indent)
    return '{"timestamp": ' + seconds_text(ns) + ", " + body[1:]


def seed_beams(beams: list) -> list[dict]:
    return [{"inertial_angle": a, "base_distance": r} for a, r in beams]


def robot_beams(beams: list) -> list[dict]:
    return [{"position": {"angle": a, "distance": r}} for a, r in beams]


def container(records: list[str], layout: str) -> tuple[str, str]:
    """Return (text, file name) of the records in a container layout."""
    if layout == "array":
        return "[" + ",".join(records) + "]", "run.json"
    if layout == "array-pretty":
        return "[\n  " + ",\n\n  ".join(records) + "\n]\n", "run.json"
    if layout == "jsonl":
        return "\n".join(r.replace("\n", " ") for r in records) + "\n", "run.jsonl"
    return "\n".join(records) + "\n", "run.json"  # concatenated values


def expected_range(value: float | None) -> float:
    return math.nan if value is None else value


# -- round trips ---------------------------------------------------------------------------

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
metres = st.floats(-COORDINATE_LIMIT_M, COORDINATE_LIMIT_M)  # the bound docs/formats.md sets
range_st = st.one_of(metres, st.just(math.inf), st.just(-math.inf), st.just(math.nan), st.none())
scans_st = st.lists(
    st.tuples(
        st.integers(0, STAMP_LIMIT_NS),
        st.tuples(metres, metres, finite),
        st.lists(st.tuples(finite, range_st), max_size=5),
    ),
    min_size=1,
    max_size=4,
)
layouts = st.sampled_from(["array", "array-pretty", "jsonl", "values"])


@FIXTURE_SETTINGS
@given(scans=scans_st, layout=layouts, chunk=st.integers(1, 64), indent=st.sampled_from([None, 2]))
def test_round_trip_seed_layout(
    tmp_path: Path, scans: list, layout: str, chunk: int, indent: int | None
) -> None:
    records = [scan_object(ns, pose, seed_beams(b), indent=indent) for ns, pose, b in scans]
    text, name = container(records, layout)
    path = write(tmp_path, text, name)
    got, reader = read(path, chunk_size=chunk)
    assert len(got) == len(scans) == reader.read_stats.records
    for scan, (ns, (x, y, th), beams) in zip(got, scans, strict=True):
        assert scan.stamp_ns == ns
        assert scan.pose is not None
        assert (scan.pose.x, scan.pose.y, scan.pose.yaw) == (x, y, th)
        assert scan.angles.dtype == np.float64 and scan.ranges.dtype == np.float64
        np.testing.assert_array_equal(scan.angles, [a for a, _ in beams])
        np.testing.assert_array_equal(scan.ranges, [expected_range(r) for _, r in beams])


@FIXTURE_SETTINGS
@given(
    scans=st.lists(
        st.tuples(
            st.integers(0, STAMP_LIMIT_NS),
            st.tuples(metres, metres, st.floats(-10, 10)),
            st.lists(
                st.tuples(
                    st.one_of(st.integers(0, 359), st.floats(-720, 720)),
                    st.one_of(st.integers(0, 100_000), st.floats(0, 1e6), st.none()),
                ),
                max_size=5,
            ),
        ),
        min_size=1,
        max_size=3,
    ),
    layout=layouts,
    key=st.sampled_from(["scan", "scan_results"]),
    options=st.sampled_from([{}, {"angle_unit": "deg", "range_unit": "mm"}]),
)
def test_round_trip_robot_layout(
    tmp_path: Path, scans: list, layout: str, key: str, options: dict
) -> None:
    records = [scan_object(ns, pose, robot_beams(b), key=key) for ns, pose, b in scans]
    text, name = container(records, layout)
    got, _ = read(write(tmp_path, text, name), **options)
    factor = math.pi / 180 if options else 1.0  # the pose theta follows the options
    for scan, (ns, (x, y, th), beams) in zip(got, scans, strict=True):
        assert scan.stamp_ns == ns
        assert scan.pose is not None
        assert (scan.pose.x, scan.pose.y) == (x, y)
        assert scan.pose.yaw == pytest.approx(th * factor)
        # position records are ALWAYS degrees and millimetres, whatever the options
        np.testing.assert_array_equal(scan.angles, np.deg2rad([float(a) for a, _ in beams]))
        want = [math.nan if r is None else float(r) / 1000.0 for _, r in beams]
        np.testing.assert_array_equal(scan.ranges, want)


def sample_array_text() -> str:
    records = [
        scan_object(
            1700000000123456789 + i,
            (i, -i, 0.5),
            seed_beams([(0.1 * j, j) for j in range(7)]),
            indent=1,
        )
        for i in range(6)
    ]
    return "  [ \n\t" + " ,\r\n ".join(records) + "\n\n ]  \n\n"


def test_array_split_at_every_chunk_size(tmp_path: Path) -> None:
    path = write(tmp_path, sample_array_text())
    reference, _ = read(path)
    assert len(reference) == 6
    for chunk in range(1, 80):
        got, _ = read(path, chunk_size=chunk)
        assert [s.stamp_ns for s in got] == [s.stamp_ns for s in reference]
        assert [s.where for s in got] == [s.where for s in reference]
        for a, b in zip(got, reference, strict=True):
            np.testing.assert_array_equal(a.angles, b.angles)
            np.testing.assert_array_equal(a.ranges, b.ranges)


def test_where_names_record_and_line(tmp_path: Path) -> None:
    path = write(tmp_path, sample_array_text())
    scans, _ = read(path, chunk_size=5)
    assert scans[0].where == f"{path}: record 1 (line 2)"
    # each indented record takes 1 + 1 (pose) ... lines; record 2 starts where record 1 ends
    assert scans[1].where.startswith(f"{path}: record 2 (line ")
    first_lines = [int(s.where.rsplit("line ", 1)[1].rstrip(")")) for s in scans]
    assert first_lines == sorted(first_lines) and len(set(first_lines)) == 6


# -- layouts ---------------------------------------------------------------------------------


def test_seed_scan_data_list_is_one_scan(tmp_path: Path) -> None:
    # the seed module's scan_data list itself, as in its docs
    text = json.dumps(
        [
            {"inertial_angle": 0.785, "base_distance": 1.5},
            {"inertial_angle": 1.571, "base_distance": 2.0},
        ]
    )
    (scan,), reader = read(write(tmp_path, text))
    assert scan.stamp_ns == 0
    assert scan.pose is not None and (scan.pose.x, scan.pose.y, scan.pose.yaw) == (0, 0, 0)
    np.testing.assert_array_equal(scan.angles, [0.785, 1.571])
    np.testing.assert_array_equal(scan.ranges, [1.5, 2.0])
    assert any("pose (0, 0, 0)" in w for w in reader.read_stats.warnings)


def test_seed_robot_records_list_is_one_scan(tmp_path: Path) -> None:
    text = "\n".join(
        json.dumps({"position": {"angle": a, "distance": d}}) for a, d in [(0, 1000), (90, 2500)]
    )
    for name in ("robot.jsonl", "robot.json"):
        (scan,), _ = read(write(tmp_path, text, name))
        np.testing.assert_allclose(scan.angles, [0.0, math.pi / 2])
        np.testing.assert_array_equal(scan.ranges, [1.0, 2.5])
        assert scan.where.endswith("record 1 (line 1)")


def test_single_pretty_object(tmp_path: Path) -> None:
    text = json.dumps(
        {"timestamp": 3, "pose": {"x": 1, "y": 2, "theta": 0.5}, "scan": seed_beams([(0, 1)])},
        indent=4,
    )
    (scan,), _ = read(write(tmp_path, text))
    assert scan.stamp_ns == 3 * 10**9
    assert scan.pose is not None and (scan.pose.x, scan.pose.y, scan.pose.yaw) == (1, 2, 0.5)


def test_missing_timestamp_and_pose(tmp_path: Path) -> None:
    lines = [json.dumps({"scan": seed_beams([(0, 1)])}) for _ in range(3)]
    scans, reader = read(write(tmp_path, "\n".join(lines), "run.jsonl"))
    assert [s.stamp_ns for s in scans] == [0, 10**9, 2 * 10**9]
    assert all(s.pose is not None and (s.pose.x, s.pose.y, s.pose.yaw) == (0, 0, 0) for s in scans)
    assert len(reader.read_stats.warnings) == 2  # one each, not one per record
    assert any("timestamp" in w for w in reader.read_stats.warnings)
    assert any("pose" in w for w in reader.read_stats.warnings)


@pytest.mark.parametrize(
    ("stamp", "ns"),
    [
        ("1700000000.123456789", 1700000000123456789),
        ("1700000000", 1700000000000000000),
        ("1.7e9", 1700000000000000000),
        ('"1700000000.000000001"', 1700000000000000001),
        ("4611686018", 4611686018 * 10**9),  # the largest whole second within 2^62 ns
        ("-4611686018.427387904", -(2**62)),
    ],
)
def test_timestamps_exact(tmp_path: Path, stamp: str, ns: int) -> None:
    text = '[{"timestamp": ' + stamp + ', "pose": [0, 0, 0], "scan": []}]'
    (scan,), _ = read(write(tmp_path, text))
    assert scan.stamp_ns == ns
    assert len(scan.ranges) == 0


def test_special_ranges_and_limits(tmp_path: Path) -> None:
    text = (
        '[{"timestamp": 1, "pose": [0, 0, 0], "range_min": 0.1, "range_max": 8, "scan": ['
        '{"inertial_angle": 0, "base_distance": NaN},'
        '{"inertial_angle": 1, "base_distance": Infinity},'
        '{"inertial_angle": 2, "base_distance": -Infinity},'
        '{"inertial_angle": 3, "base_distance": null},'
        '{"inertial_angle": -1e-3, "base_distance": 0, "intensity": 7}]}]'
    )
    (scan,), _ = read(write(tmp_path, text))
    r = scan.ranges
    assert math.isnan(r[0]) and r[1] == math.inf and r[2] == -math.inf and math.isnan(r[3])
    assert r[4] == 0.0 and scan.angles[4] == -1e-3
    assert (scan.range_min, scan.range_max) == (0.1, 8.0)


def test_options_override_seed_units(tmp_path: Path) -> None:
    text = json.dumps(
        [
            {
                "timestamp": 1,
                "pose": [1000, 0, 90],
                "range_max": 8000,
                "scan": seed_beams([(180, 1500)]),
            }
        ]
    )
    (scan,), _ = read(write(tmp_path, text), angle_unit="deg", range_unit="mm")
    assert scan.pose is not None
    assert scan.pose.x == 1000.0  # x, y are always metres
    assert scan.pose.yaw == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(scan.angles, [math.pi])
    np.testing.assert_array_equal(scan.ranges, [1.5])
    assert scan.range_max == 8.0


def test_bad_unit_is_parameter_error(tmp_path: Path) -> None:
    path = write(tmp_path, "[]")
    with pytest.raises(ParameterError):
        JsonReader(path, ReadOptions(range_unit="ft"))


def test_registry(tmp_path: Path) -> None:
    path = write(tmp_path, '{"scan": []}', "run.ndjson")
    assert detect_format(path) == "json"
    unnamed = write(tmp_path, "  [ ]", "log.txt")
    assert detect_format(unnamed) == "json"
    with open_log(path, ReadOptions()) as reader:
        assert isinstance(reader, JsonReader) and reader.format_name == "json"
        assert len(list(reader.events())) == 1


def test_describe(tmp_path: Path) -> None:
    path = write(tmp_path, sample_array_text())
    reader = JsonReader(path, ReadOptions())
    info = reader.describe()
    assert info.format == "json" and info.topics[0].count == 6
    assert (info.start_ns, info.end_ns) == (1700000000123456789, 1700000000123456794)
    assert any("JSON array" in n for n in info.notes)
    assert reader.read_stats.records == 0


# -- errors --------------------------------------------------------------------------------

OK = '{"timestamp": 1, "pose": [0, 0, 0], "scan": [{"inertial_angle": 0, "base_distance": 1}]}'


def error(path: Path, **options: object) -> str:
    with pytest.raises(InputError) as info:
        read(path, chunk_size=7, **options)
    assert info.value.exit_code == 1
    message = str(info.value)
    assert message.startswith(f"{path}: "), message
    assert "\n" not in message
    return message


def beam_scan(beams: str, extra: str = '"timestamp": 1, "pose": [0, 0, 0], ') -> str:
    return "{" + extra + '"scan": [' + beams + "]}"


@pytest.mark.parametrize(
    ("text", "name", "prefix", "needle"),
    [
        ("", "run.json", "line 1", "empty file"),
        ("  \n\n ", "run.json", "line 1", "empty file"),
        ("\n\nhello", "run.json", "line 3", "got 'h'"),
        ("[]", "run.json", "", "no records"),
        ("[ \n ]", "run.json", "", "no records"),
        (f"[\n{OK},\n{OK}\n", "run.json", "line 4: after record 2", "unexpected end of file"),
        (f"[{OK},]", "run.json", "record 2 (line 1)", "got ']'"),
        (f"[{OK}\n {OK}]", "run.json", "line 2: after record 1", "expected ',' or ']', got '{'"),
        (f"[{OK}]\n junk", "run.json", "line 2", "after the array's closing ']'"),
        (f"[{OK}] [{OK}]", "run.json", "line 1", "unexpected '['"),
        (
            f'[\n{OK},\n{OK},\n{{"timestamp": 1, "scan": [}}\n]',
            "run.json",
            "record 3 (line 4)",
            "invalid JSON",
        ),
        ('[{"timestamp": 1, "scan": [', "run.json", "record 1 (line 1)", "invalid JSON"),
        (
            f"[{OK},\n"
            + beam_scan(
                '{"inertial_angle": 0, "base_distance": 1}, '
                '{"inertial_angle": 0, "base_distance": "x"}'
            )
            + "]",
            "run.json",
            "record 2 (line 2)",
            "scan[1].base_distance: expected a number or null, got 'x'",
        ),
        (
            "[" + beam_scan('{"inertial_angle": NaN, "base_distance": 1}') + "]",
            "run.json",
            "record 1 (line 1)",
            "scan[0].inertial_angle: expected a finite number",
        ),
        (
            "[" + beam_scan('{"inertial_angle": true, "base_distance": 1}') + "]",
            "run.json",
            "record 1",
            "scan[0].inertial_angle: expected a finite number, got True",
        ),
        (
            "[" + beam_scan('{"inertial_angle": 0}') + "]",
            "run.json",
            "record 1",
            "scan[0].base_distance: missing",
        ),
        (
            "[" + beam_scan('{"position": {"angle": 0}}') + "]",
            "run.json",
            "record 1",
            "scan[0].position.distance: missing",
        ),
        (
            "[" + beam_scan('{"position": [0, 1]}') + "]",
            "run.json",
            "record 1",
            "scan[0].position: expected an object",
        ),
        (
            "["
            + beam_scan(
                '{"inertial_angle": 0, "base_distance": 1}, {"position": '
                '{"angle": 0, "distance": 1}}'
            )
            + "]",
            "run.json",
            "record 1",
            "scan[1]: a different beam layout",
        ),
        ("[" + beam_scan("7") + "]", "run.json", "record 1", "scan[0]: expected a beam object"),
        (
            '[{"timestamp": 1, "pose": [0, 0, 0]}]',
            "run.json",
            "record 1",
            "expected a scan object with a 'scan'",
        ),
        ('[{"timestamp": 1, "scan": {}}]', "run.json", "record 1", "scan: expected a list"),
        ('[{"scan": [], "scan_results": []}]', "run.json", "record 1", "both 'scan'"),
        (
            '[{"timestamp": 1, "pose": [0, 0], "scan": []}]',
            "run.json",
            "record 1",
            "pose: expected [x, y, theta]",
        ),
        (
            '[{"timestamp": 1, "pose": [0, "a", 0], "scan": []}]',
            "run.json",
            "record 1",
            "pose[1]: expected a finite number",
        ),
        (
            '[{"timestamp": 1, "pose": {"x": 0, "y": 0}, "scan": []}]',
            "run.json",
            "record 1",
            "pose: missing 'theta'",
        ),
        ('[{"timestamp": true, "scan": []}]', "run.json", "record 1", "timestamp"),
        ('[{"timestamp": "soon", "scan": []}]', "run.json", "record 1", "timestamp"),
        ('[{"timestamp": NaN, "scan": []}]', "run.json", "record 1", "timestamp"),
        ('[{"timestamp": 1, "range_max": "far", "scan": []}]', "run.json", "record 1", "range_max"),
        (f"[{OK}, 42]", "run.json", "record 2 (line 1)", "expected an object"),
        (f"[{OK}, [1, 2]]", "run.json", "record 2", "got a list of 2"),
        (
            f'[{OK}, {{"position": {{"angle": 0, "distance": 1}}}}]',
            "run.json",
            "record 2",
            "a bare beam record among scan objects",
        ),
        (
            '[{"position": {"angle": 0, "distance": 1}}, ' + OK + "]",
            "run.json",
            "record 2",
            "expected a beam record like the first one",
        ),
        (
            '[{"position": {"angle": 0, "distance": 1}}, '
            '{"inertial_angle": 0, "base_distance": 1}]',
            "run.json",
            "record 2",
            "a different beam layout",
        ),
        (f"{OK}\n\n{{oops}}\n", "run.jsonl", "record 2 (line 3)", "invalid JSON"),
        (f"{OK}\n{OK} x\n", "run.jsonl", "record 2 (line 2)", "invalid JSON: Extra data"),
        (f"{OK}\n\n{{oops}}\n", "run.json", "record 2 (line 3)", "invalid JSON"),
        (f"{OK}\n42\n", "run.json", "record 2 (line 2)", "expected an object"),
    ],
)
def test_errors_name_file_record_and_line(
    tmp_path: Path, text: str, name: str, prefix: str, needle: str
) -> None:
    path = write(tmp_path, text, name)
    message = error(path)
    if prefix:
        assert message.startswith(f"{path}: {prefix}"), message
    assert needle in message, message


def test_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "run.json"
    path.write_bytes(b"[" + OK.encode() + b', {"x": "\xff"}]')
    assert "UTF-8" in error(path)


def test_missing_file() -> None:
    with pytest.raises(InputError, match="cannot read"):
        JsonReader(Path("/nonexistent/run.json"), ReadOptions())


# -- skip_bad --------------------------------------------------------------------------------


def test_skip_bad_array(tmp_path: Path) -> None:
    bad_beam = beam_scan('{"inertial_angle": 0, "base_distance": "x"}')
    text = f'[{OK}, {bad_beam}, 42, {{"pose": [0, 0, 0]}}, {OK}]'
    scans, reader = read(write(tmp_path, text), skip_bad=True)
    assert len(scans) == 2
    assert reader.read_stats.skipped_bad == 3
    assert [s.where.split(": ", 1)[1] for s in scans] == ["record 1 (line 1)", "record 5 (line 1)"]


def test_skip_bad_jsonl_skips_invalid_lines(tmp_path: Path) -> None:
    text = f"{OK}\n{{broken\n{OK}\n[1]\n"
    scans, reader = read(write(tmp_path, text, "run.jsonl"), skip_bad=True)
    assert len(scans) == 2 and reader.read_stats.skipped_bad == 2
    assert scans[1].where.endswith("record 3 (line 3)")


def test_skip_bad_does_not_resync_array_syntax(tmp_path: Path) -> None:
    path = write(tmp_path, f"[{OK}, {{broken}}, {OK}]")
    assert "invalid JSON" in error(path, skip_bad=True)


def test_skip_bad_robot_beam_records(tmp_path: Path) -> None:
    text = json.dumps(
        [
            {"position": {"angle": 0, "distance": 1000}},
            {"position": {"angle": "x", "distance": 1000}},
            {"position": {"angle": 90, "distance": 2000}},
        ]
    )
    (scan,), reader = read(write(tmp_path, text), skip_bad=True)
    assert reader.read_stats.skipped_bad == 1
    np.testing.assert_array_equal(scan.ranges, [1.0, 2.0])


def test_skip_bad_everything_bad(tmp_path: Path) -> None:
    path = write(tmp_path, "[1, 2, 3]")
    assert "no valid records (3 bad records skipped)" in error(path, skip_bad=True)


# -- streaming -----------------------------------------------------------------------------


class SpyText(io.StringIO):
    """A text file that counts the characters handed out (by read or iteration)."""

    def __init__(self, text: str) -> None:
        super().__init__(text)
        self.served = 0
        self.largest_read = 0

    def read(self, size: int | None = -1) -> str:
        assert size is not None and size > 0, "the reader must read in chunks"
        chunk = super().read(size)
        self.served += len(chunk)
        self.largest_read = max(self.largest_read, len(chunk))
        return chunk

    def __next__(self) -> str:
        line = super().__next__()
        self.served += len(line)
        return line


def big_records(n: int) -> list[str]:
    beams = seed_beams([(i * 0.01, 1.0 + i * 0.001) for i in range(100)])
    return [scan_object(10**18 + i, (i * 0.1, 0.0, 0.0), beams) for i in range(n)]


@pytest.mark.parametrize("layout", ["array", "array-pretty", "jsonl", "values"])
def test_streams_without_reading_whole_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, layout: str
) -> None:
    text, name = container(big_records(1500), layout)
    assert len(text) > 4_000_000
    path = write(tmp_path, text, name)
    spies: list[SpyText] = []

    def spy_open(p: Path) -> SpyText:
        spies.append(SpyText(text))
        return spies[-1]

    monkeypatch.setattr(json_log, "_open_text", spy_open)
    with JsonReader(path, ReadOptions()) as reader:
        events = reader.events()
        first = next(events)
        assert isinstance(first, Scan) and first.stamp_ns == 10**18
        spy = spies[-1]
        assert spy.served <= 2 * JsonReader.chunk_size + 10_000
        for _ in range(100):
            next(events)
        assert spy.served < len(text) // 5
        assert sum(1 for _ in events) == 1399
        assert spy.largest_read <= 2 * JsonReader.chunk_size
    assert spy.closed


class EndlessArray(io.TextIOBase):
    """A JSON array that never ends: a reader that loads it whole never returns."""

    def __init__(self) -> None:
        self._pieces = self._generate()
        self._pending = ""
        self.served = 0

    @staticmethod
    def _generate() -> Iterator[str]:
        yield "[\n"
        for i in itertools.count():
            yield scan_object(i * 10**8, (0, 0, 0), seed_beams([(0.5, 2.0)] * 3)) + ",\n"

    def readable(self) -> bool:
        return True

    def read(self, size: int | None = -1) -> str:
        assert size is not None and size > 0
        while len(self._pending) < size:
            self._pending += next(self._pieces)
        out, self._pending = self._pending[:size], self._pending[size:]
        self.served += len(out)
        return out


def test_endless_array_streams(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = write(tmp_path, "[")  # the sniffer sees '[' too
    monkeypatch.setattr(json_log, "_open_text", lambda p: EndlessArray())
    with reader_with_chunk(100)(path, ReadOptions()) as reader:
        scans = list(itertools.islice(reader.events(), 50))
    assert [s.stamp_ns for s in scans] == [i * 10**8 for i in range(50)]
    assert reader.read_stats.records == 50
