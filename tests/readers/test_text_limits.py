"""Bad values in text logs (CSV, JSON, CARMEN) stop at the reader, in one short line.

Finite but huge numbers, times that do not fit 64 bits, JSON beyond its parser's limits:
each is one InputError naming the file and the line or record, is skipped (and quoted)
with ``--skip-bad``, and never echoes a long input. The bounds are docs/formats.md's.
"""

from __future__ import annotations

import gzip
import json
import re
from collections.abc import Callable
from pathlib import Path

import pytest
from click.testing import CliRunner

from gridmap_cli.cli.main import cli
from gridmap_cli.core.records import Scan
from gridmap_cli.errors import EXCERPT_CHARS, InputError
from gridmap_cli.readers.base import ReadOptions, ReadPlan
from gridmap_cli.readers.registry import open_log

HEADER = "timestamp,x,y,theta,angle,distance"
GOOD_ROW = "1.0,0,0,0,0,1.5"


def read_all(path: Path, pose_source: str = "auto",
             **options: object) -> tuple[list[Scan], object]:
    with open_log(path, ReadOptions(**options)) as reader:  # type: ignore[arg-type]
        plan = ReadPlan(pose_source=pose_source)
        scans = [e for e in reader.events(plan) if isinstance(e, Scan)]
    return scans, reader


def refused(path: Path, *fragments: str) -> str:
    with pytest.raises(InputError) as caught:
        read_all(path)
    message = str(caught.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: ")
    for fragment in fragments:
        assert fragment in message, message
    return message


def csv_log(tmp_path: Path, row: str) -> Path:
    path = tmp_path / "run.csv"
    path.write_text(f"{HEADER}\n{GOOD_ROW}\n{row}\n3.0,0,0,0,0,1.5\n")
    return path


def jsonl_log(tmp_path: Path, record: str) -> Path:
    good = ('{"timestamp": %s, "pose": [0, 0, 0], '
            '"scan": [{"inertial_angle": 0, "base_distance": 1}]}')
    path = tmp_path / "run.jsonl"
    path.write_text("\n".join([good % 1, record, good % 3]) + "\n")
    return path


def flaser(pose: str = "1 2 0.5", ranges: str = "1 2 3", stamp: str = "12.5") -> str:
    return f"FLASER 3 {ranges} {pose} 0 0 0 {stamp} host 0.1"


def robotlaser(x: str = "3.0", stamp: str = "12.5") -> str:
    return (f"ROBOTLASER1 0 -1.5 0.5 0.1 30 0.01 0 2 1 2 0 {x} 4.0 1.0 2.9 4.0 1.0 0.1 0.0 0.5 "
            f"0.5 0.3 {stamp} b21 0.25")


def carmen_log(tmp_path: Path, line: str, good: Callable[..., str] = flaser) -> Path:
    path = tmp_path / "run.clf"
    path.write_text("\n".join([good(stamp="1"), line, good(stamp="3")]) + "\n")
    return path


# -- every bad value: refused naming the line, skipped with --skip-bad --------------------

CASES: list[tuple[str, Callable[[Path], Path], str, str]] = [
    ("csv timestamp 1e19 s", lambda d: csv_log(d, "1e19,0,0,0,0,1"),
     "line 3: column 'timestamp': 1e+19 s is out of range", "2^62 ns"),
    ("csv x 1e300", lambda d: csv_log(d, "1.5,1e300,0,0,0,1"),
     "line 3: column 'x': 1e+300 m is beyond the 1e+07 m", ""),
    ("csv y just beyond", lambda d: csv_log(d, "1.5,0,-10000000.5,0,0,1"),
     "line 3: column 'y': -1e+07 m is beyond", ""),
    ("csv distance 1.797e308", lambda d: csv_log(d, "1.5,0,0,0,0,1.797e308"),
     "line 3: column 'distance': a reading of 1.797e+308 m is beyond", ""),
    ("jsonl reading 1.797e308", lambda d: jsonl_log(d, json.dumps(
        {"timestamp": 2, "pose": [0, 0, 0],
         "scan": [{"inertial_angle": 0, "base_distance": 1.797e308}]})),
     "record 2 (line 2): scan[0].base_distance: a reading of 1.797e+308 m", ""),
    ("jsonl pose 1e300", lambda d: jsonl_log(d, json.dumps(
        {"timestamp": 2, "pose": [0, 1e300, 0], "scan": []})),
     "record 2 (line 2): pose[1]: 1e+300 m is beyond", ""),
    ("jsonl pose object", lambda d: jsonl_log(d, json.dumps(
        {"timestamp": 2, "pose": {"x": -2e7, "y": 0, "theta": 0}, "scan": []})),
     "record 2 (line 2): pose.x: -2e+07 m is beyond", ""),
    ("jsonl integer timestamp", lambda d: jsonl_log(d, json.dumps(
        {"timestamp": 10**19, "pose": [0, 0, 0], "scan": []})),
     "record 2 (line 2): timestamp: 1e+19 s is out of range", ""),
    ("jsonl robot distance", lambda d: jsonl_log(d, json.dumps(
        {"timestamp": 2, "pose": [0, 0, 0],
         "scan": [{"position": {"angle": 0, "distance": 2e10}}]})),  # mm
     "scan[0].position.distance: a reading of 2e+07 m is beyond", ""),
    ("jsonl csm reading", lambda d: jsonl_log(d, json.dumps(
        {"nrays": 2, "min_theta": 0, "max_theta": 1, "readings": [1, 3e7],
         "odometry": [0, 0, 0], "timestamp": [2, 0]})),
     "record 2 (line 2): readings[1]: a reading of 3e+07 m is beyond", ""),
    ("jsonl csm pose", lambda d: jsonl_log(d, json.dumps(
        {"nrays": 1, "min_theta": 0, "max_theta": 0, "readings": [1],
         "odometry": [5e7, 0, 0], "timestamp": [2, 0]})),
     "record 2 (line 2): odometry[0]: 5e+07 m is beyond", ""),
    ("jsonl csm stamp", lambda d: jsonl_log(d, json.dumps(
        {"nrays": 1, "min_theta": 0, "max_theta": 0, "readings": [1],
         "odometry": [0, 0, 0], "timestamp": [10**12, 0]})),
     "record 2 (line 2): timestamp: 1e+12 s is out of range", ""),
    ("jsonl 5000-digit integer", lambda d: jsonl_log(d, '{"timestamp": ' + "7" * 5000 + "}"),
     "record 2 (line 2): invalid JSON: an integer with more than 4300 digits", ""),
    ("jsonl deep nesting", lambda d: jsonl_log(d, "[" * 100_000),
     "record 2 (line 2): invalid JSON: nested deeper than the JSON parser allows", ""),
    ("carmen reading", lambda d: carmen_log(d, flaser(ranges="1 4e7 3", stamp="2")),
     "line 2: FLASER: reading 2: a reading of 4e+07 m is beyond", ""),
    ("carmen laser pose", lambda d: carmen_log(d, flaser(pose="1 1e300 0", stamp="2")),
     "line 2: FLASER: laser y: 1e+300 m is beyond", ""),
    ("carmen robotlaser pose", lambda d: carmen_log(d, robotlaser("9e9", "2"), robotlaser),
     "line 2: ROBOTLASER1: laser x: 9e+09 m is beyond", ""),
]


@pytest.mark.parametrize(("make", "fragment", "more"), [c[1:] for c in CASES],
                         ids=[c[0] for c in CASES])
def test_bad_value_is_one_line_naming_the_record(
    tmp_path: Path, make: Callable[[Path], Path], fragment: str, more: str
) -> None:
    refused(make(tmp_path), fragment, more)


@pytest.mark.parametrize(("make", "fragment"), [c[1:3] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_value_is_skipped_and_quoted_with_skip_bad(
    tmp_path: Path, make: Callable[[Path], Path], fragment: str
) -> None:
    path = make(tmp_path)
    scans, reader = read_all(path, skip_bad=True)
    assert [s.stamp_ns for s in scans] == [1_000_000_000, 3_000_000_000]
    assert reader.read_stats.skipped_bad == 1  # type: ignore[attr-defined]
    (warning,) = [w for w in reader.read_stats.warnings if w.startswith("skipped: ")]  # type: ignore[attr-defined]
    assert fragment in warning and str(path) in warning


def test_carmen_odom_pose_out_of_range(tmp_path: Path) -> None:
    path = tmp_path / "odom.clf"
    path.write_text("ODOM 1e8 0 0 0 0 0 1.0 h 1.0\n" + flaser() + "\n")
    with pytest.raises(InputError, match=r"line 1: ODOM: x: 1e\+08 m is beyond"):
        read_all(path, pose_source="odom")


def test_carmen_stamps_out_of_range_follow_the_carmen_rule(tmp_path: Path) -> None:
    # an unusable stamp (too large, like a missing one) is the previous stamp + 1 ns
    lines = [flaser(stamp="5"), flaser(stamp="1e19"), flaser(stamp="-1e300"), flaser(stamp="6")]
    path = tmp_path / "stamps.clf"
    path.write_text("\n".join(lines) + "\n")
    scans, _ = read_all(path)
    assert [s.stamp_ns for s in scans] == [5 * 10**9, 5 * 10**9 + 1, 5 * 10**9 + 2, 6 * 10**9]


def test_json_array_nesting_and_digits_name_the_record(tmp_path: Path) -> None:
    path = tmp_path / "deep.json"
    path.write_text('[{"timestamp": 1, "pose": [0, 0, 0], "scan": []},\n' + "[" * 100_000)
    refused(path, "record 2 (line 2): invalid JSON: nested deeper")
    path.write_text('[{"timestamp": ' + "1" * 5000 + ', "pose": [0, 0, 0], "scan": []}]')
    refused(path, "record 1 (line 1): invalid JSON: an integer with more than 4300 digits")


def test_json_long_numbers_within_python_limits_are_refused_as_values(tmp_path: Path) -> None:
    # 4000 digits: Python parses it; it is no time (and its excerpt is short)
    path = jsonl_log(tmp_path, '{"timestamp": ' + "9" * 4000 + ', "pose": [0, 0, 0], "scan": []}')
    message = refused(path, "record 2 (line 2): timestamp: about 1e4000 s is out of range")
    assert len(message) < 200


# -- error messages quote at most a short excerpt ---------------------------------------


@pytest.mark.parametrize(
    ("name", "text"),
    [
        ("run.csv", f"{HEADER}\n1.0,0,0,0,0,{'x' * 100_000}\n"),
        ("run.csv", f"{HEADER}\n{'7' * 100_000},0,0,0,0,1\n"),
        ("run.csv", "timestamp,x,y,theta,angle," + "d" * 100_000 + "\n1,0,0,0,0,1\n"),
        ("run.jsonl", '{"timestamp": "' + "1" * 300_000 + '", "pose": [0, 0, 0], "scan": []}\n'),
        ("run.jsonl", '{"' + "k" * 300_000 + '": 1}\n'),
        ("run.jsonl", '{"timestamp": 1, "pose": [0, 0, 0], "scan": [' + "1," * 100_000 + "1]}\n"),
        ("run.clf", "FLASER 3 1 2 " + "9" * 300_000 + "x 0 0 0 0 0 0\n"),
        ("run.clf", "ROBOTLASER1 0 " + "a" * 300_000 + " 0 0 0 0 0 0 0 0\n"),
    ],
)
def test_messages_never_echo_long_input(tmp_path: Path, name: str, text: str) -> None:
    path = tmp_path / name
    path.write_text(text)
    message = refused(path)
    assert len(message) < len(str(path)) + 300, message
    longest_run = max(len(m.group(0)) for m in re.finditer(r"(.)\1*", message))
    assert longest_run < EXCERPT_CHARS, message


# -- the command line: the fuzzer's cases end in one line, exit 1 ------------------------


@pytest.mark.parametrize(
    ("name", "text", "fragment"),
    [
        ("huge.jsonl", '{"timestamp": 1, "pose": [0, 0, 0], "scan": [{"inertial_angle": 0, '
         '"base_distance": 1.797e308}]}\n', "record 1 (line 1): scan[0].base_distance"),
        ("late.csv", f"{HEADER}\n1e19,0,0,0,0,1\n", "line 2: column 'timestamp'"),
        ("deep.json", "[" * 100_000, "nested deeper"),
        ("digits.json", '[{"timestamp": ' + "1" * 5000 + "}]", "more than 4300 digits"),
    ],
)
def test_cli_refuses_in_one_line(tmp_path: Path, name: str, text: str, fragment: str) -> None:
    log = tmp_path / name
    log.write_text(text)
    result = CliRunner().invoke(cli, ["build", str(log), "-o", str(tmp_path / "m"), "-q"])
    assert result.exit_code == 1, result.output
    assert isinstance(result.exception, SystemExit)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gridmap: error: ") and fragment in lines[0]
    assert not list(tmp_path.glob("m*"))


# -- progress: bytes consumed of the file size --------------------------------------------


def _progress_run(path: Path) -> tuple[list[int], int | None, int]:
    seen: list[int] = []
    with open_log(path, ReadOptions()) as reader:
        first = reader.progress()
        assert first is not None and first.unit == "bytes" and first.done == 0
        for _ in reader.events():
            progress = reader.progress()
            assert progress is not None
            seen.append(progress.done)
        end = reader.progress()
        assert end is not None
    return seen, end.total, end.done


def _csv_text(n: int) -> str:
    rows = [HEADER] + [f"{i}.5,{i},0,0,{b / 10},{b}" for i in range(n) for b in range(30)]
    return "\n".join(rows) + "\n"


def _jsonl_text(n: int) -> str:
    beams = [{"inertial_angle": b / 10, "base_distance": 1 + b} for b in range(30)]
    return "".join(json.dumps({"timestamp": i, "pose": [i, 0, 0], "scan": beams}) + "\n"
                   for i in range(n))


def _carmen_text(n: int) -> str:
    def ranges(i: int) -> str:  # varied digits, so that gzip leaves several buffers' worth
        return " ".join(f"{1 + (i * 7919 + b * 104729) % 9973 / 1000:.3f}" for b in range(181))

    return "".join(f"FLASER 181 {ranges(i)} {i} 0 0 0 0 0 {i}.5 host 0\n" for i in range(n))


@pytest.mark.parametrize(
    ("name", "make", "compress"),
    [
        ("run.csv", _csv_text, False),
        ("run.json", lambda n: "[" + ",\n".join(_jsonl_text(n).splitlines()) + "]", False),
        ("run.jsonl", _jsonl_text, False),
        ("run.clf", _carmen_text, False),
        ("run.log.gz", _carmen_text, True),
    ],
)
def test_progress_counts_bytes_to_the_file_size(
    tmp_path: Path, name: str, make: Callable[[int], str], compress: bool
) -> None:
    data = make(2000).encode()
    path = tmp_path / name
    path.write_bytes(gzip.compress(data) if compress else data)
    size = path.stat().st_size
    assert size > 5 * 8192  # several buffers' worth
    seen, total, done = _progress_run(path)
    assert total == size  # compressed: of the compressed size
    assert done == size  # the end of the read: every byte consumed
    assert seen == sorted(seen)  # never backwards
    assert seen[0] < size // 4  # the first scan did not need the whole file
    assert len(set(seen)) > 3  # it moved while reading


def test_progress_after_an_abandoned_read_stays_where_it_was(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    path.write_text(_csv_text(3000))
    with open_log(path, ReadOptions()) as reader:
        events = reader.events()
        next(events)
        middle = reader.progress()
        events.close()
        after = reader.progress()
    assert middle is not None and after is not None
    assert 0 < middle.done < path.stat().st_size
    assert after.done == middle.done
