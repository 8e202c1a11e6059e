from __future__ import annotations

import gzip
import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from gridmap_cli.core.pose_sources import pose_resolver
from gridmap_cli.core.records import Pose2D, PoseStamped, Scan
from gridmap_cli.errors import InputError, ParameterError
from gridmap_cli.readers.base import ReadOptions, ReadPlan
from gridmap_cli.readers.carmen_log import DEFAULT_RANGE_MAX, CarmenReader, beam_angles
from gridmap_cli.readers.registry import detect_format, open_log


def flaser(n, ranges=None, pose="1.0 2.0 0.5", odom="0.9 2.0 0.5", tail=" 12.5 host 0.1"):
    values = ranges if ranges is not None else [1.0 + 0.01 * i for i in range(n)]
    text = " ".join(f"{v:g}" for v in values)
    return f"FLASER {n} {text} {pose} {odom}{tail}"


def read(tmp_path, lines, name="log.clf", pose_source="auto", **options):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    with CarmenReader(path, ReadOptions(**options)) as reader:
        return list(reader.events(ReadPlan(pose_source=pose_source))), reader


# -- angle conventions --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("n", "convention", "second", "last"),
    [
        (180, "carmen", -89.0, 89.0),
        (180, "ros", -90.0 + 180 / 179, 90.0),
        (181, "carmen", -89.0, 90.0),
        (181, "ros", -89.0, 90.0),
        (360, "carmen", -89.5, 89.5),
        (360, "ros", -90.0 + 180 / 359, 90.0),
        (361, "carmen", -89.5, 90.0),
        (361, "ros", -89.5, 90.0),
    ],
)
def test_beam_angles(tmp_path, n, convention, second, last):
    (scan,), _ = read(tmp_path, [flaser(n)], carmen_angles=convention)
    assert len(scan.angles) == n
    assert scan.angles[0] == pytest.approx(-math.pi / 2, abs=1e-15)
    assert math.degrees(scan.angles[1]) == pytest.approx(second, abs=1e-12)
    assert math.degrees(scan.angles[-1]) == pytest.approx(last, abs=1e-12)
    np.testing.assert_array_equal(scan.angles, beam_angles(n, convention))


def test_unknown_convention():
    with pytest.raises(ParameterError, match="carmen, ros"):
        CarmenReader(Path(__file__), ReadOptions(carmen_angles="sick"))


# -- parsing ------------------------------------------------------------------------------


def test_flaser_fields(tmp_path):
    (scan,), reader = read(tmp_path, ["# comment", "NEFF 3 0.1 0.2 0.3", flaser(180)])
    assert isinstance(scan, Scan)
    assert scan.pose == Pose2D(1.0, 2.0, 0.5)  # the first pose: the laser's
    assert scan.frame_id == ""
    assert scan.topic == "FLASER"
    assert scan.stamp_ns == 12_500_000_000
    assert scan.ranges[0] == 1.0 and scan.ranges[-1] == pytest.approx(2.79)
    assert scan.range_max == DEFAULT_RANGE_MAX
    assert scan.where == "log.clf: line 3"
    assert reader.read_stats.records == 1


def test_missing_trailing_fields_and_stamps(tmp_path):
    lines = [flaser(181, tail=""), flaser(181, tail=""), flaser(181, tail=" 5.0 h 5.0"),
             flaser(181, tail=" 4.0 h 4.0"), flaser(181, tail=" 6.0")]
    scans, _ = read(tmp_path, lines)
    # the file's stamps where they increase, else one nanosecond after the previous one
    assert [s.stamp_ns for s in scans] == [0, 1, 5 * 10**9, 5 * 10**9 + 1, 6 * 10**9]


def test_six_significant_digit_stamps_stay_distinct(tmp_path):
    lines = [flaser(180, tail=" 1.13486e+09 pippo 1.13486e+09")] * 3
    scans, _ = read(tmp_path, lines)
    base = 1_134_860_000_000_000_000
    assert [s.stamp_ns for s in scans] == [base, base + 1, base + 2]


def test_gzip_detected_by_magic_not_name(tmp_path):
    path = tmp_path / "intel.log"  # no .gz suffix
    path.write_bytes(gzip.compress((flaser(180) + "\n" + flaser(180) + "\n").encode()))
    with open_log(path, ReadOptions()) as reader:
        assert len(list(reader.events())) == 2
    assert detect_format(path) == "carmen"
    other = tmp_path / "data.bin"
    other.write_bytes(path.read_bytes())
    assert detect_format(other) == "carmen"


def test_truncated_gzip(tmp_path):
    path = tmp_path / "cut.clf.gz"
    data = gzip.compress(("\n".join([flaser(180)] * 50) + "\n").encode())
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="corrupt or truncated gzip"):
        list(CarmenReader(path, ReadOptions()).events())


def robotlaser(n=5, start=-1.5, fov=0.5, res=0.1, max_range=30.0, remissions=2):
    ranges = " ".join(f"{1 + i}" for i in range(n))
    rem = " ".join("0.5" for _ in range(remissions))
    return (
        f"ROBOTLASER1 0 {start} {fov} {res} {max_range} 0.01 0 {n} {ranges} {remissions} {rem} "
        "3.0 4.0 1.0 2.9 4.0 1.0 0.1 0.0 0.5 0.5 0.3 100.25 b21 0.25"
    )


def test_robotlaser1_step_from_resolution(tmp_path):
    # fov is n*resolution in real logs, not (n-1)*resolution: the step is the resolution
    (scan,), _ = read(tmp_path, [robotlaser()])
    np.testing.assert_allclose(scan.angles, [-1.5, -1.4, -1.3, -1.2, -1.1], atol=1e-15)
    np.testing.assert_array_equal(scan.ranges, [1, 2, 3, 4, 5])
    assert scan.range_max == 30.0
    assert scan.pose == Pose2D(3.0, 4.0, 1.0)  # laser pose, not the robot pose
    assert scan.stamp_ns == 100_250_000_000
    assert scan.topic == "ROBOTLASER1"
    (scan,), _ = read(tmp_path, [robotlaser(remissions=0)])
    assert scan.pose == Pose2D(3.0, 4.0, 1.0)


def test_range_max_from_param_default_and_mm_error_band(tmp_path):
    band = [1.0] * 179 + [32.767]
    above = [1.0] * 178 + [32.767, 40.0]
    lines = [flaser(180), flaser(180, band), flaser(180, above),
             "PARAM robot_front_laser_max 80.99 nohost 0", flaser(180),
             "PARAM robot_front_laser_max on nohost 0"]
    scans, reader = read(tmp_path, lines)
    assert [s.range_max for s in scans] == [DEFAULT_RANGE_MAX, 32.759, DEFAULT_RANGE_MAX, 80.99]
    assert reader.params["robot_front_laser_max"] == "on"


def test_odom_lines_only_for_the_odom_source(tmp_path):
    lines = ["ODOM 1.0 2.0 0.5 0 0 0 1.0 h 1.0", flaser(180, tail=" 2.0 h 2.0")]
    events, _ = read(tmp_path, lines)
    assert [type(e) for e in events] == [Scan]
    events, _ = read(tmp_path, lines, pose_source="odom")
    assert [type(e) for e in events] == [PoseStamped, Scan]
    assert events[0].stamp_ns == 10**9 and events[0].frame_id == "odom"


@pytest.mark.parametrize(
    ("line", "match"),
    [
        (flaser(180)[:200], r"line 2: FLASER: expected 180 readings and 6 pose values"),
        ("FLASER x 1 2", r"line 2: FLASER: reading count: expected a count"),
        (flaser(3, pose="1 nan 0"), r"line 2: FLASER: laser y: expected a finite number"),
        ("FLASER 2 1.0 abc 0 0 0 0 0 0", r"line 2: FLASER: reading 2: expected a number"),
    ],
)
def test_bad_lines(tmp_path, line, match):
    with pytest.raises(InputError, match=match):
        read(tmp_path, [flaser(180), line])


@pytest.mark.parametrize(
    ("cut", "match"),
    [
        (40, r"line 2: ROBOTLASER1: expected at least 10 fields"),
        (52, r"line 2: ROBOTLASER1: expected 5 readings, 2 remissions, 6 pose values"),
        (-30, r"line 2: ROBOTLASER1: expected 5 readings, 2 remissions, 6 pose values"),
    ],
)
def test_bad_robotlaser_lines(tmp_path, cut, match):
    with pytest.raises(InputError, match=match):
        read(tmp_path, [robotlaser(), robotlaser()[:cut]])


def test_skip_bad(tmp_path):
    scans, reader = read(tmp_path, [flaser(180), "FLASER 5 1 2", flaser(180)], skip_bad=True)
    assert len(scans) == 2
    assert reader.read_stats.skipped_bad == 1
    assert "line 2" in reader.read_stats.warnings[0]


def test_nan_readings_are_kept(tmp_path):
    (scan,), _ = read(tmp_path, ["FLASER 3 1.0 nan inf 0 0 0 0 0 0"])
    assert math.isnan(scan.ranges[1]) and math.isinf(scan.ranges[2])


def test_one_laser_type_by_default(tmp_path):
    lines = [flaser(180), flaser(180).replace("FLASER", "RLASER"), flaser(180)]
    scans, reader = read(tmp_path, lines)
    assert [s.topic for s in scans] == ["FLASER", "FLASER"]
    assert "1 RLASER lines skipped" in reader.read_stats.warnings[0]
    scans, _ = read(tmp_path, lines, scan_topics=("rlaser",))
    assert [s.topic for s in scans] == ["RLASER"]


def test_describe(tmp_path):
    path = tmp_path / "d.clf"
    path.write_text("\n".join(["# c", "PARAM robot_frontlaser_offset 0.1 h 0", "NEFF 1 2",
                               flaser(180), "#another", flaser(180, tail=" 13.5 h 1"),
                               "ODOM 0 0 0 0 0 0"])
                    + "\n")
    info = CarmenReader(path, ReadOptions()).describe()
    assert info.format == "carmen"
    # comments are not a line type: not a topic, counted in the notes
    assert {t.name: t.count for t in info.topics} == {
        "PARAM": 1, "NEFF": 1, "FLASER": 2, "ODOM": 1}
    assert info.notes[0] == "line types: FLASER 2, NEFF 1, ODOM 1, PARAM 1; 2 comment lines"
    assert info.scan_topics == ["FLASER"]
    assert (info.start_ns, info.end_ns) == (12_500_000_000, 13_500_000_000)
    assert info.pose_sources_available == "inline"
    text = "\n".join(info.notes)
    assert "FLASER: scans x beams 2x180" in text
    assert "PARAM robot_frontlaser_offset = 0.1" in text


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        CarmenReader(tmp_path / "nope.clf", ReadOptions())


# -- the bundled sample -------------------------------------------------------------------


def test_sample_building_clf(sample_logs, tmp_path):

    from sample_logs.make_carmen_sample import main
    from tests.numeric_text import assert_same_text

    main(["--out", str(tmp_path)])
    assert_same_text((tmp_path / "building.clf").read_text(),
                     (sample_logs / "building.clf").read_text(), "building.clf")
    with open_log(sample_logs / "building.clf", ReadOptions()) as reader:
        scans = list(reader.events())
    assert len(scans) == 120 and {len(s.ranges) for s in scans} == {181}
    assert {s.range_max for s in scans} == {8.0}
    posed = list(pose_resolver("inline").resolve(scans))
    assert len(posed) == 120


# -- real recordings ----------------------------------------------------------------------

REAL = [
    ("carmen_corrected/intel-corrected.log.gz", 910, 180),
    ("carmen_corrected/aces-corrected.log.gz", 440, 180),
    ("carmen_corrected/freiburg-079-corrected.log.gz", 4791, 360),
    ("carmen_corrected/freiburg-101-corrected.log.gz", 292, 360),
    ("carmen_corrected/freiburg-campus-corrected.log.gz", 2008, 360),
    ("carmen_corrected/infinite-corridor-corrected.log.gz", 1941, 180),
    ("carmen_corrected/csail-corrected.log.gz", 406, 361),
    ("carmen_corrected/edmonton-corrected.log.gz", 340, 180),
    ("carmen_corrected/fhw-corrected.log.gz", 488, 180),
    ("carmen_corrected/orebro-corrected.log.gz", 237, 181),
    ("carmen_corrected/csail-robotlaser1.log", 686, 361),
    ("carmen_raw/mit-csail.clf", 1988, 361),
    ("carmen_raw/zaragoza-laserazosSM3.log", 778, 361),
]


def test_every_real_carmen_file_is_listed(real_logs):
    found = {
        str(p.relative_to(real_logs))
        for sub in ("carmen_corrected", "carmen_raw")
        for pattern in ("*.clf", "*.log", "*.log.gz")
        for p in (real_logs / sub).glob(pattern)
    }
    assert found == {name for name, _, _ in REAL}


@pytest.mark.parametrize(("name", "scans", "beams"), REAL, ids=[r[0].split("/")[1] for r in REAL])
def test_real_carmen_logs(real_logs, name, scans, beams):
    path = real_logs / name
    with open_log(path, ReadOptions()) as reader:
        events = list(reader.events())
    assert all(isinstance(e, Scan) for e in events)
    assert len(events) == scans
    assert {len(e.ranges) for e in events} == {beams}
    stamps = [e.stamp_ns for e in events]
    assert all(a < b for a, b in itertools.pairwise(stamps))
    assert all(e.pose is not None and math.isfinite(e.pose.x) for e in events)
    # the no-return values these logs write are at or beyond range_max
    for e in events[:50]:
        top = e.ranges[np.isfinite(e.ranges)].max()
        if top in (81.83, 81.91, 50.0, 32.767):
            assert top >= e.range_max


def test_real_intel_first_scan_golden(real_logs):
    with open_log(real_logs / "carmen_corrected/intel-corrected.log.gz", ReadOptions()) as r:
        first = next(iter(r.events()))
    # FLASER 180 ... 0.600266 -0.0320327 -0.354665 ... 32.9068 pippo 32.9068
    assert first.pose == Pose2D(0.600266, -0.0320327, -0.354665)
    assert first.stamp_ns == 32_906_800_000
    assert math.degrees(first.angles[-1]) == pytest.approx(89.0)


def test_real_zaragoza_has_no_stamps(real_logs):
    with open_log(real_logs / "carmen_raw/zaragoza-laserazosSM3.log", ReadOptions()) as r:
        stamps = [e.stamp_ns for e in r.events()]
    assert stamps == list(range(778))


def test_describe_counts_unknown_line_types_boundedly(tmp_path):
    # the first word of a line may be anything: describe names at most 64 line types
    path = tmp_path / "junk.clf"
    junk = [f"JUNK{i} 1 2" for i in range(200)] + ["Z" * 10_000 + " 1"]
    path.write_text("\n".join([flaser(180), *junk]) + "\n")
    info = CarmenReader(path, ReadOptions()).describe()
    counts = {t.name: t.count for t in info.topics}
    assert len(counts) == 65  # 64 by name, the rest together
    assert counts["FLASER"] == 1
    assert counts["(other)"] == 201 - 63
    assert sum(counts.values()) == 202
    assert max(len(name) for name in counts) <= 40
