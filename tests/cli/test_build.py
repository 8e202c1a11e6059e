"""``gridmap build``: every sample format, the written files, the options and the errors."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from .helpers import (
    SAMPLES,
    YAML_KEYS,
    cell_value,
    fails,
    map_files,
    ok,
    read_yaml,
    run,
    sidecar_values,
    snapshot,
    truth_agreement,
    write_csv_log,
)

# sample, scans it holds (all placed)
SAMPLE_SCANS = [
    ("building.csv", 60),
    ("building.json", 30),
    ("building.jsonl", 30),
    ("seed_robot.json", 24),
    ("building.mcap", 60),
    ("building.bag", 60),
    ("building_ros2", 60),
    ("building.clf", 120),
]


def build_json(*args: object) -> dict:
    """Run a quiet build with --json and return the summary."""
    result = ok(run("build", *args, "--json", "-q"))
    assert result.stderr == ""
    return json.loads(result.stdout)


# -- every format ----------------------------------------------------------------------


@pytest.mark.parametrize(("sample", "scans"), SAMPLE_SCANS)
def test_build_each_sample_format(tmp_path: Path, sample: str, scans: int) -> None:
    prefix = tmp_path / "m"
    summary = build_json(SAMPLES / sample, "-r", "0.1", "-o", prefix)
    files = map_files(prefix)
    assert summary["files"] == [str(p) for p in files.values()]
    assert all(p.is_file() for p in files.values())
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in files.values())
    assert summary["logs"] == 1
    assert summary["scans_read"] == scans
    assert summary["scans_used"] == scans
    assert summary["scans_skipped"] == 0

    meta = read_yaml(files[".yaml"])
    assert set(meta) == YAML_KEYS
    assert meta["image"] == "m.pgm"  # a basename, resolved against the YAML's folder
    assert meta["mode"] == "trinary"
    assert meta["resolution"] == 0.1
    assert meta["negate"] == 0
    assert meta["occupied_thresh"] == 0.65
    assert meta["free_thresh"] == 0.196
    x0, y0, yaw = meta["origin"]
    assert yaw == 0.0

    grid = np.load(files[".npy"])
    assert grid.dtype == np.int8
    height, width = grid.shape
    assert summary["map"]["width"] == width and summary["map"]["height"] == height
    assert summary["map"]["origin"] == [x0, y0, 0.0]
    # the origin is the lower-left corner: the building [-7, 9] x [-4, 6] lies inside
    assert x0 <= -7.0 and y0 <= -4.0
    assert x0 + width * 0.1 >= 9.0 and y0 + height * 0.1 >= 6.0
    # row 0 = lowest y: occupied cells sit on the walls; upside down they would not
    assert truth_agreement(grid, 0.1, (x0, y0)) >= 0.99
    assert truth_agreement(grid[::-1], 0.1, (x0, y0)) < 0.9

    with Image.open(files[".pgm"]) as pgm:
        assert pgm.size == (width, height)
        pixels = np.asarray(pgm)
    assert set(np.unique(pixels)) <= {0, 205, 254}
    # the image is north up: its top row is the grid's last row
    assert np.array_equal(pixels[::-1] == 0, grid >= 65)
    with Image.open(files[".png"]) as png:
        assert np.array_equal(np.asarray(png.convert("L")), pixels)

    log_odds = sidecar_values(files[".logodds.npz"])
    assert log_odds.dtype == np.float32 and log_odds.shape == grid.shape
    assert np.array_equal(np.isnan(log_odds), grid == -1)

    lines = files[".trajectory.csv"].read_text().splitlines()
    assert lines[0] == "stamp_ns,x,y,yaw"
    assert len(lines) == 1 + scans


def test_npy_row_zero_is_lowest_y_on_known_features(csv_map: Path) -> None:
    """The two boxes tell north from south: room C's box (north-west) and room B's (south-east)."""
    grid = np.load(map_files(csv_map)[".npy"])
    meta = read_yaml(map_files(csv_map)[".yaml"])
    res, origin = meta["resolution"], meta["origin"]
    assert res == 0.05
    assert origin[:2] == pytest.approx([-7.3, -4.3])
    assert grid.shape == (212, 332)
    def across(x: float, y: float) -> list[int]:  # the two cells either side of y
        return [cell_value(grid, res, origin, x, y + d) for d in (-0.01, 0.01)]

    # box C [-6.5, -5.9] x [5.0, 5.6]: its south face (y = 5.0) is seen from the room
    assert max(across(-6.2, 5.0)) >= 65
    # mirrored about the map's middle row (y = 1.0) it would be at y = -3.0, in room A
    assert all(0 <= v <= 19 for v in across(-6.2, -3.0))
    # box B [6.6, 7.4] x [-2.8, -2.0]: its north face, and its mirror at y = 4 in room E
    assert max(across(7.0, -2.0)) >= 65
    assert all(0 <= v <= 19 for v in across(7.0, 4.0))
    # the south wall y = -4 lies on the border of rows 5 and 6 (floor(0.3 / 0.05) = 6):
    # nearly every column of the building has a hit there, and none in the mirrored rows
    south = np.count_nonzero(grid[5:7, 7:327] >= 65, axis=0)
    assert np.mean(south >= 1) > 0.9


def test_json_summary_fields(tmp_path: Path) -> None:
    summary = build_json(SAMPLES / "building.csv", "-o", tmp_path / "m")
    assert set(summary) == {
        "logs", "scans_read", "scans_used", "scans_skipped", "skipped_by_reason",
        "bad_records_skipped", "beams", "beams_dropped", "map", "seconds", "files", "warnings",
        "pose_sources",
    }
    assert summary["pose_sources"] == ["building.csv: inline"]
    assert summary["beams"] == 60 * 180
    assert summary["bad_records_skipped"] == 0
    assert summary["skipped_by_reason"] == {}
    assert summary["warnings"] == []
    assert summary["map"]["width"] == 332 and summary["map"]["height"] == 212
    # 332 x 0.05 and 212 x 0.05 m in decimal: the float product 212 * 0.05 is 10.600000000000001
    assert summary["map"]["size_m"] == [16.6, 10.6]
    assert summary["seconds"] >= 0


def test_summary_line_on_stderr(tmp_path: Path) -> None:
    result = ok(run("build", SAMPLES / "building.csv", "-o", tmp_path / "m.yaml"))
    assert result.stdout == ""
    lines = result.stderr.splitlines()
    assert len(lines) == 1
    line = lines[0]
    # the prefix without the .yaml the user typed
    assert line.startswith(f"gridmap: {tmp_path / 'm'}.*: ")
    assert "60 scans used, 0 skipped" in line
    assert "332 x 212 cells = 16.60 x 10.60 m at 0.05 m" in line
    assert "\r" not in result.stderr  # no progress line: stderr is not a terminal
    assert (tmp_path / "m.yaml").is_file() and not (tmp_path / "m.yaml.yaml").exists()


def test_quiet_prints_nothing(tmp_path: Path) -> None:
    result = ok(run("build", SAMPLES / "building.csv", "-o", tmp_path / "m", "-q"))
    assert result.stderr == "" and result.stdout == ""
    assert (tmp_path / "m.yaml").is_file()


def test_several_logs_into_one_map(tmp_path: Path) -> None:
    both = build_json(SAMPLES / "building.csv", SAMPLES / "building.json", "-o", tmp_path / "m")
    assert both["logs"] == 2
    assert both["scans_used"] == 60 + 30
    lines = (tmp_path / "m.trajectory.csv").read_text().splitlines()
    assert len(lines) == 1 + 90
    grid = np.load(tmp_path / "m.npy")
    meta = read_yaml(tmp_path / "m.yaml")
    assert truth_agreement(grid, meta["resolution"], meta["origin"]) >= 0.99


# -- usage errors (exit 2) and bad data (exit 1) ---------------------------------------


@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (["-r", "0"], ["--resolution", "must be a number > 0"]),
        (["-r", "-0.05"], ["--resolution", "must be a number > 0"]),
        (["-r", "nan"], ["--resolution"]),
        (["--free-thresh", "0.7"], ["--occupied-thresh/--free-thresh",
                                    "occupied threshold 0.65 must be greater than the free "
                                    "threshold 0.7"]),
        (["--free-thresh", "0.65"], ["must be greater than"]),
        (["--free-thresh", "0.7", "--occupied-thresh", "0.6"], ["must be greater than"]),
        (["--occupied-thresh", "0.2"], ["0.2 must be greater than the free threshold 0.25"]),
        (["--occupied-thresh", "1.5"], ["--occupied-thresh", "[0, 1]"]),
        (["--size", "100x100"], ["--size and --origin go together"]),
        (["--origin", "0,0"], ["--size and --origin go together"]),
        (["--size", "0x10", "--origin", "0,0"], ["--size"]),
        # the sensor model's probabilities, named by the option that gave them
        (["--accuracy", "1.2"], ["--accuracy: sensor accuracy", "got 1.2"]),
        (["--hit", "0.3"], ["--hit: hit probability", "(0.5, 1), got 0.3"]),
        (["--miss", "0.6"], ["--miss: miss probability", "(0, 0.5), got 0.6"]),
        (["--clamp", "0.6,0.97"], ["--clamp: clamp_min", "(0, 0.5), got 0.6"]),
        (["--clamp", "0.12,0.4"], ["--clamp: clamp_max", "(0.5, 1), got 0.4"]),
        (["--scan-topic", "/scan=0.2"], ["--scan-topic /scan=0.2: sensor accuracy", "got 0.2"]),
        (["--format", "xml"], ["--format", "'xml'"]),
        (["--pose", "1,2"], ["--pose", "X,Y,YAW"]),
        (["--sensor-offset", "a,b,c"], ["--sensor-offset"]),
        (["--min-range", "-1"], ["--min-range", ">= 0"]),
        (["--min-range", "3", "--max-range", "2"], ["--min-range 3 must be below --max-range 2"]),
        (["--max-range", "0"], ["--max-range"]),
        (["--clear-no-return", "-2"], ["--clear-no-return"]),
        (["--mode", "fancy"], ["--mode"]),
        (["--scan-topic", "=0.9"], ["--scan-topic", "empty topic"]),
        (["--no-such-option"], ["--no-such-option"]),
        (["--pose", "0,0,0", "--trajectory", "t.csv"], ["--pose and --trajectory"]),
        (["--fixed-frame", "map", "--odom-topic", "/odom"], ["--fixed-frame and --odom-topic"]),
        (["--pose", "0,0,0", "--pose-source", "tf"], ["--pose does not go with --pose-source tf"]),
        (["--odom-topic", "/odom", "--pose-source", "tf"], ["--odom-topic does not go with"]),
        (["--start", "5", "--end", "2"], ["--start 5 must be before --end 2"]),
        (["--start", "-1"], ["--start", ">= 0"]),
        (["--end", "nan"], ["--end", ">= 0"]),
        # finite but huge: refused where they enter, never a traceback
        (["-r", "1e-320"], ["--resolution", "the resolution", ">= 1e-06"]),
        (["-r", "1e300"], ["--resolution", "the resolution", "<= 1e+09"]),
        (["--pose", "1e308,0,0"], ["--pose", "beyond 1e+09 m"]),
        (["--sensor-offset", "0,-1e12,0"], ["--sensor-offset", "beyond 1e+09 m"]),
        (["--start", "1e308"], ["--start", "<= 9e+09"]),
        (["--end", "1e308"], ["--end", "<= 9e+09"]),
        (["--clear-no-return", "1e308"], ["--clear-no-return", "<= 1e+09"]),
        (["--max-range", "1e308"], ["--max-range", "<= 1e+09"]),
        (["--min-range", "1e308"], ["--min-range", "<= 1e+09"]),
        (["--max-gap", "1e308"], ["--max-gap", "<= 9e+09"]),
        (["--max-gap", "0"], ["--max-gap", "> 0"]),
        (["--size", "10x10", "--origin", "1e308,0"], ["--origin", "beyond 1e+09 m"]),
    ],
)
def test_bad_usage_exits_2_with_one_line(tmp_path: Path, args: list[str],
                                         fragments: list[str]) -> None:
    result = run("build", SAMPLES / "building.csv", "-o", tmp_path / "m", *args)
    fails(result, 2, *fragments)
    assert list(tmp_path.iterdir()) == []


def test_no_log_is_usage_error(tmp_path: Path) -> None:
    fails(run("build", "-o", tmp_path / "m"), 2, "Missing argument", "gridmap build --help")


def test_output_prefix_that_is_a_folder(tmp_path: Path) -> None:
    fails(run("build", SAMPLES / "building.csv", "-o", tmp_path), 2, "is a folder")
    assert list(tmp_path.iterdir()) == []
    # a name ending in a slash is a folder too, whether it exists or not
    fails(run("build", SAMPLES / "building.csv", "-o", f"{tmp_path}/new/"), 2,
          f"{str(tmp_path / 'new')!r} is a folder; give a file prefix, e.g. "
          f"{str(tmp_path / 'new' / 'map')!r}")
    assert list(tmp_path.iterdir()) == []


def test_nonexistent_log(tmp_path: Path) -> None:
    missing = tmp_path / "nope.csv"
    fails(run("build", missing, "-o", tmp_path / "m"), 1, str(missing), "no such file")
    assert list(tmp_path.iterdir()) == []


def test_output_into_missing_folders_makes_them(tmp_path: Path) -> None:
    """``-o maps/floor1/m`` makes the folders, as ``mkdir -p`` would."""
    target = tmp_path / "maps" / "floor1" / "m"
    ok(run("build", SAMPLES / "building.csv", "-o", target, "-q"))
    assert sorted(p.name for p in target.parent.iterdir()) == sorted(
        p.name for p in map_files(target).values()
    )


def test_failed_build_makes_no_folder(tmp_path: Path) -> None:
    fails(run("build", bad_line_5(tmp_path), "-o", tmp_path / "new" / "m"), 1, "line 5")
    assert not (tmp_path / "new").exists()


def test_output_below_a_file(tmp_path: Path) -> None:
    (tmp_path / "plain").write_text("not a folder")
    line = fails(run("build", SAMPLES / "building.csv", "-o", tmp_path / "plain" / "sub" / "m"),
                 1)
    assert line == (f"gridmap: error: {tmp_path / 'plain' / 'sub'}: cannot make the output "
                    f"folder: {tmp_path / 'plain'} is a file")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plain"]


def test_csv_stamp_beyond_int64_nanoseconds(tmp_path: Path) -> None:
    """1e19 s is beyond 2^63 ns (9.2e9 s): refused with the line, not a traceback."""
    log = write_csv_log(tmp_path / "far.csv", [(1e19, 0.0, 0.0, 0.0, 0.0, 1.0),
                                               (1e19, 0.0, 0.0, 0.0, 0.1, 1.0)])
    fails(run("build", log, "-o", tmp_path / "m"), 1, "far.csv: line 2",
          "out of range; gridmap takes times within")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["far.csv"]


def test_window_beyond_the_log_says_where_the_scans_are(tmp_path: Path) -> None:
    """building.csv's scans are 0.25 s apart, 60 of them: 0 to 14.75 s after the first."""
    stamps = sorted({float(line.split(",")[0])
                     for line in (SAMPLES / "building.csv").read_text().splitlines()
                     if line[:1].isdigit()})
    assert len(stamps) == 60
    span = stamps[-1] - stamps[0]
    fails(run("build", SAMPLES / "building.csv", "-o", tmp_path / "m", "--start", "1000"), 1,
          f"no scans in the window (--start 1000 s); the log's scans span 0-{span:g} s")


MEMORY_LIMIT = """
import resource, sys
resource.setrlimit(resource.RLIMIT_AS, (int(sys.argv[1]), int(sys.argv[1])))
from gridmap_cli.cli.main import cli
cli.main(sys.argv[2:], prog_name="gridmap")
"""


def test_map_too_large_for_the_memory_is_refused_with_the_figure(tmp_path: Path) -> None:
    """16000 x 16000 cells under a 1.5 GiB address space: refused before allocating."""
    limit = 3 << 29
    proc = subprocess.run(
        [sys.executable, "-c", MEMORY_LIMIT, str(limit), "build", str(SAMPLES / "building.csv"),
         "-o", str(tmp_path / "m"), "--size", "16000x16000", "--origin", "0,0"],
        capture_output=True, text=True, timeout=120,
        env={**os.environ, "GRIDMAP_KERNEL": "thread"},
    )
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.splitlines()) == 1
    assert proc.stderr.startswith("gridmap: error: a map of 16000 x 16000 cells (800 x 800 m")
    assert "GiB are available" in proc.stderr
    assert list(tmp_path.iterdir()) == []


def bad_line_5(tmp_path: Path) -> Path:
    """building.csv with its line 5 (the second data row) broken."""
    lines = (SAMPLES / "building.csv").read_text().splitlines(keepends=True)
    assert lines[2].startswith("timestamp,")
    lines[4] = "1700000000.0,-6.2000,oops,0.000000,-3.106686,0.800\n"
    path = tmp_path / "bad.csv"
    path.write_text("".join(lines))
    return path


def test_malformed_csv_names_file_and_line(tmp_path: Path) -> None:
    log = bad_line_5(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    fails(run("build", log, "-o", out / "m"), 1, str(log), "line 5", "'oops'")
    assert list(out.iterdir()) == []


def test_skip_bad_counts_the_bad_records(tmp_path: Path) -> None:
    log = bad_line_5(tmp_path)
    result = ok(run("build", log, "-o", tmp_path / "m", "--skip-bad", "--json"))
    summary = json.loads(result.stdout)
    assert summary["bad_records_skipped"] == 1
    assert summary["scans_used"] == 60
    assert summary["beams"] == 60 * 180 - 1
    assert "1 bad records skipped" in result.stderr.splitlines()[-1]


@pytest.mark.parametrize(
    ("name", "content", "fragment"),
    [
        ("empty.csv", "", "empty file"),
        ("header.csv", "timestamp,x,y,theta,angle,distance\n", "no data rows"),
        ("empty.json", "[]", "no records"),
        ("empty.clf", "# nothing here\n", ""),
    ],
)
def test_empty_log(tmp_path: Path, name: str, content: str, fragment: str) -> None:
    log = tmp_path / name
    log.write_text(content)
    fails(run("build", log, "-o", tmp_path / "m"), 1, str(log), fragment)
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]


def test_failed_build_leaves_previous_map_untouched(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    ok(run("build", SAMPLES / "building.json", "-o", out / "m", "-q"))
    before = snapshot(out)
    assert sorted(before) == sorted(p.name for p in map_files(out / "m").values())
    # bad data: stops while reading
    fails(run("build", bad_line_5(tmp_path), "-o", out / "m"), 1, "line 5")
    assert snapshot(out) == before
    # bad usage caught by the library (after the log is named)
    fails(run("build", SAMPLES / "building.csv", "-o", out / "m", "--hit", "0.2"), 2)
    assert snapshot(out) == before


def test_failed_write_leaves_no_temporary_files(tmp_path: Path) -> None:
    """A target that cannot be replaced (a folder named m.png) stops the whole set."""
    out = tmp_path / "out"
    out.mkdir()
    ok(run("build", SAMPLES / "building.json", "-o", out / "m", "-q"))
    (out / "m.png").unlink()
    (out / "m.png").mkdir()
    before = snapshot(out)
    fails(run("build", SAMPLES / "building.csv", "-o", out / "m"), 1, "m.png")
    assert snapshot(out) == before
    assert sorted(p.name for p in out.iterdir()) == sorted(
        p.name for p in map_files(out / "m").values()
    )


# -- options that change the map -------------------------------------------------------


def test_pose_places_every_scan_at_one_pose(tmp_path: Path) -> None:
    """--pose: one beam straight ahead, 1 m, from the fixed pose (1.05, 2.05, 90 deg)."""
    log = write_csv_log(tmp_path / "two.csv", [
        (1.0, 0.0, 0.0, 0.0, 0.0, 1.0),
        (2.0, 5.0, 5.0, 1.0, 0.0, 1.0),
    ])
    summary = build_json(log, "-o", tmp_path / "m", "-r", "0.1", "--pose", "1.05,2.05,90deg")
    assert summary["scans_used"] == 2
    rows = (tmp_path / "m.trajectory.csv").read_text().splitlines()[1:]
    assert len(rows) == 2
    for row in rows:
        _stamp, x, y, yaw = (float(v) for v in row.split(","))
        assert (x, y, yaw) == pytest.approx((1.05, 2.05, math.pi / 2))
    grid = np.load(tmp_path / "m.npy")
    meta = read_yaml(tmp_path / "m.yaml")
    assert cell_value(grid, 0.1, meta["origin"], 1.05, 3.05) >= 65  # the hit, north
    assert np.count_nonzero(grid >= 65) == 1
    # a cell on the way: two misses at 0.4 -> odds (0.4/0.6)^2 -> p = 0.16/0.52 -> 31 %
    assert cell_value(grid, 0.1, meta["origin"], 1.05, 2.55) == 31


def test_sensor_offset_moves_the_beams_not_the_trajectory(tmp_path: Path) -> None:
    """The robot at (0, 0.05) facing +x; a laser 0.5 m ahead sees the hit 1.05 m further."""
    log = write_csv_log(tmp_path / "one.csv", [(1.0, 0.0, 0.05, 0.0, 0.0, 1.05)])
    plain = tmp_path / "plain"
    mounted = tmp_path / "mounted"
    ok(run("build", log, "-o", plain, "-r", "0.1", "-q"))
    ok(run("build", log, "-o", mounted, "-r", "0.1", "-q", "--sensor-offset", "0.5,0,0"))
    for prefix, hit_x in ((plain, 1.1), (mounted, 1.6)):
        grid = np.load(f"{prefix}.npy")
        meta = read_yaml(Path(f"{prefix}.yaml"))
        assert cell_value(grid, 0.1, meta["origin"], hit_x - 0.05, 0.05) >= 65, prefix
        assert np.count_nonzero(grid >= 65) == 1
    # the trajectory is the robot's pose, the same in both
    assert (Path(f"{plain}.trajectory.csv").read_text()
            == Path(f"{mounted}.trajectory.csv").read_text())
    # rotated mount: yaw 90 deg sends the beam north from (0.5, 0.05)
    ok(run("build", log, "-o", tmp_path / "turned", "-r", "0.1", "-q",
           "--sensor-offset", "0.5,0,90deg"))
    grid = np.load(tmp_path / "turned.npy")
    meta = read_yaml(tmp_path / "turned.yaml")
    assert cell_value(grid, 0.1, meta["origin"], 0.55, 1.15) >= 65


def test_trajectory_refeed_gives_the_same_grid(tmp_path: Path, csv_map: Path) -> None:
    trajectory = map_files(csv_map)[".trajectory.csv"]
    summary = build_json(SAMPLES / "building.csv", "-o", tmp_path / "again",
                         "--trajectory", trajectory)
    assert summary["scans_used"] == 60
    assert np.array_equal(np.load(tmp_path / "again.npy"), np.load(map_files(csv_map)[".npy"]))
    assert np.array_equal(sidecar_values(tmp_path / "again.logodds.npz"),
                          sidecar_values(map_files(csv_map)[".logodds.npz"]), equal_nan=True)
    assert (tmp_path / "again.yaml").read_text().replace("again.pgm", "building.pgm") == (
        map_files(csv_map)[".yaml"].read_text()
    )
    assert (tmp_path / "again.trajectory.csv").read_bytes() == trajectory.read_bytes()


def test_missing_trajectory_file(tmp_path: Path) -> None:
    missing = tmp_path / "poses.tum"
    fails(run("build", SAMPLES / "building.csv", "-o", tmp_path / "m", "--trajectory", missing),
          1, str(missing))
    assert list(tmp_path.iterdir()) == []


def test_clear_no_return_clears_out_of_the_door(tmp_path: Path, csv_map: Path) -> None:
    """Beams through the open east door (x = 9, y in [0.4, 1.6]) return nothing."""
    default = build_json(SAMPLES / "building.csv", "-o", tmp_path / "d")
    cleared = build_json(SAMPLES / "building.csv", "-o", tmp_path / "c",
                         "--clear-no-return", "8")
    x_max = {}
    for name, summary in (("d", default), ("c", cleared)):
        m = summary["map"]
        x_max[name] = m["origin"][0] + m["width"] * m["resolution"]
    assert x_max["d"] < 9.5  # nothing observed past the east wall (+ margin)
    assert x_max["c"] > 12.0  # a fan of free space out of the door
    grid = np.load(tmp_path / "c.npy")
    meta = read_yaml(tmp_path / "c.yaml")
    assert 0 <= cell_value(grid, 0.05, meta["origin"], 10.0, 1.0) <= 19
    # inside, the same walls as without clearing
    assert truth_agreement(grid, 0.05, meta["origin"]) >= 0.99


def test_max_range_limits_hits_to_the_range(tmp_path: Path) -> None:
    full = build_json(SAMPLES / "building.csv", "-o", tmp_path / "full")
    short = build_json(SAMPLES / "building.csv", "-o", tmp_path / "short", "--max-range", "2")
    assert short["scans_used"] == full["scans_used"] == 60
    grid = np.load(tmp_path / "short.npy")
    meta = read_yaml(tmp_path / "short.yaml")
    x0, y0 = meta["origin"][:2]
    rows, cols = np.nonzero(grid >= 65)
    centres = np.stack([x0 + (cols + 0.5) * 0.05, y0 + (rows + 0.5) * 0.05], axis=1)
    poses = np.loadtxt(tmp_path / "short.trajectory.csv", delimiter=",", skiprows=1)[:, 1:3]
    nearest = np.min(np.linalg.norm(centres[:, None, :] - poses[None, :, :], axis=2), axis=1)
    assert len(nearest) > 100
    assert nearest.max() < 2.0 + 0.05  # every wall seen lies within 2 m of a pose
    assert np.count_nonzero(grid >= 65) < np.count_nonzero(np.load(tmp_path / "full.npy") >= 65)


@pytest.mark.parametrize("mode", ["scale", "raw"])
def test_modes(tmp_path: Path, mode: str) -> None:
    ok(run("build", SAMPLES / "building.csv", "-o", tmp_path / "m", "--mode", mode, "-q",
           "--free-thresh", "0.2", "--occupied-thresh", "0.7"))
    meta = read_yaml(tmp_path / "m.yaml")
    assert set(meta) == YAML_KEYS
    assert meta["mode"] == mode
    # scale and raw carry the user's thresholds (trinary always 0.65/0.196)
    assert (meta["occupied_thresh"], meta["free_thresh"]) == (0.7, 0.2)
    grid = np.load(tmp_path / "m.npy")
    if mode == "scale":
        assert meta["image"] == "m.png"  # only the PNG keeps unknown cells (transparent)
        with Image.open(tmp_path / "m.png") as png:
            rgba = np.asarray(png.convert("RGBA"))[::-1]
        assert np.array_equal(rgba[..., 3] == 0, grid == -1)
    else:
        assert meta["image"] == "m.pgm"
        with Image.open(tmp_path / "m.pgm") as pgm:
            pixels = np.asarray(pgm)[::-1].astype(int)
        assert np.array_equal(np.where(pixels == 255, -1, pixels), grid)


def test_fixed_frame_means_tf(tmp_path: Path) -> None:
    """An explicit --fixed-frame that the TF tree lacks is an error, not odometry instead."""
    bag = SAMPLES / "building.bag"
    fails(run("build", bag, "-o", tmp_path / "m", "--fixed-frame", "nope"), 1,
          "'nope'", "not in the TF tree")
    assert list(tmp_path.iterdir()) == []
    summary = build_json(bag, "-o", tmp_path / "m", "--fixed-frame", "odom")
    assert summary["scans_used"] == 60


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--pose-source", "trajectory"], "--pose-source trajectory needs --trajectory"),
        (["--scan-topic", "/scan=1.2"], "accuracy"),
    ],
)
def test_bag_usage_errors(tmp_path: Path, args: list[str], fragment: str) -> None:
    fails(run("build", SAMPLES / "building.bag", "-o", tmp_path / "m", *args), 2, fragment)


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--scan-topic", "/nope"], "scan topic /nope is not in the log"),
        (["--pose-source", "odom", "--odom-topic", "/nope"], "pose topic /nope"),
        (["--pose-source", "inline"], "no pose"),
        (["--format", "mcap"], "not an MCAP file"),
    ],
)
def test_bag_data_errors(tmp_path: Path, args: list[str], fragment: str) -> None:
    fails(run("build", SAMPLES / "building.bag", "-o", tmp_path / "m", *args), 1, fragment)


def test_fixed_size_map(tmp_path: Path) -> None:
    summary = build_json(SAMPLES / "building.csv", "-o", tmp_path / "m", "-r", "0.2",
                         "--size", "100x80", "--origin", "-8,-5")
    assert (summary["map"]["width"], summary["map"]["height"]) == (100, 80)
    meta = read_yaml(tmp_path / "m.yaml")
    assert meta["origin"] == [-8.0, -5.0, 0.0]
    grid = np.load(tmp_path / "m.npy")
    assert grid.shape == (80, 100)
    assert truth_agreement(grid, 0.2, (-8.0, -5.0)) >= 0.99


@pytest.mark.parametrize(
    ("frame", "why"),
    [
        ("odom", "'odom' is not joined to the scan frame 'laser' by static transforms"),
        ("nope", "the log has no TF frame 'nope'"),
    ],
)
def test_a_base_frame_the_mounts_do_not_reach_says_why(tmp_path: Path, frame: str,
                                                       why: str) -> None:
    """building.bag: base_link -static-> laser, odom -> base_link by /tf."""
    bag = SAMPLES / "building.bag"
    fails(run("build", bag, "-o", tmp_path / "m", "--base-frame", frame), 1,
          f"{bag}: --base-frame {frame} cannot be the robot base: {why}; the scan frame is "
          "mounted statically on base_link")
    assert list(tmp_path.iterdir()) == []


def test_turtlebot_base_footprint_is_refused_for_its_dynamic_edge(tmp_path: Path,
                                                                  real_logs: Path) -> None:
    """``info`` lists odom -> base_footprint: a /tf edge, not a mount of rplidar_link."""
    bag = real_logs / "ros2_bags" / "turtlebot4-mcap"
    fails(run("build", bag, "-o", tmp_path / "m", "--base-frame", "base_footprint"), 1,
          "'base_footprint' is joined to 'odom' by /tf, which changes over time, not to the "
          "scan frame 'rplidar_link' by static transforms")


def test_output_name_too_long_for_the_file_system(tmp_path: Path) -> None:
    """Found by the fuzzer: a 300-character name raised OSError in the -o callback."""
    fails(run("build", SAMPLES / "building.csv", "-o", tmp_path / ("m" * 300)), 2,
          "File name too long")
    assert list(tmp_path.iterdir()) == []


def _first_line(log: Path, starts: tuple[str, ...]) -> int:
    """The number of the log's first line that starts with one of ``starts``."""
    with log.open() as lines:
        return next(n for n, line in enumerate(lines, start=1) if line.startswith(starts))


@pytest.mark.parametrize(
    ("sample", "first_scan"),
    [
        # the CSV's first data row (comments and the header row before it)
        ("building.csv", lambda log: f"line {_first_line(log, tuple('0123456789'))}:"),
        # the JSON array's first record, on its own line after '['
        ("building.json", lambda log: f"record 1 (line {_first_line(log, ('{',))}):"),
    ],
    ids=["building.csv", "building.json"],
)
def test_a_pose_error_names_the_first_scan_that_failed(tmp_path: Path, sample: str,
                                                        first_scan) -> None:
    log = SAMPLES / sample
    line = fails(run("build", log, "--pose-source", "odom", "-o", tmp_path / "m"), 1,
                 "none of the")
    assert f"; first: {log}: {first_scan(log)} " in line


def test_a_folder_of_logs_is_refused_with_its_logs_and_the_glob_that_passes_them(
        tmp_path: Path) -> None:
    import glob
    import shlex
    import shutil

    folder = tmp_path / "bags"
    folder.mkdir()
    for name in ("b.bag", "a.bag"):
        shutil.copy(SAMPLES / "building.bag", folder / name)
    shutil.copy(SAMPLES / "building.mcap", folder / "c.mcap")
    shutil.copytree(SAMPLES / "building_ros2", folder / "d_ros2")
    (folder / "notes.txt").write_text("not a log\n")
    line = fails(run("build", folder, "-o", tmp_path / "m"), 2,
                 f"{folder}: a folder, but not a rosbag2 bag (no metadata.yaml in it); it "
                 "holds 4 logs (a.bag, b.bag, c.mcap, ...): pass them as arguments, e.g. ")
    assert not list(tmp_path.glob("m*"))
    globs = shlex.split(line.split(", e.g. ", 1)[1])
    assert globs == [f"{folder}/*.bag", f"{folder}/*.mcap", f"{folder}/*/metadata.yaml"]
    logs = sorted(p for pattern in globs for p in glob.glob(pattern))  # as a shell expands
    summary = build_json(*logs, "-o", tmp_path / "m")
    assert summary["scans_used"] == 4 * 60  # every sample holds the same 60 scans
    fails(run("info", folder), 2, "holds 4 logs")


def test_a_folder_of_one_log_names_it_and_a_folder_of_none_says_so(tmp_path: Path) -> None:
    import shutil

    fails(run("build", tmp_path, "-o", tmp_path / "m"), 1,
          f"{tmp_path}: a folder, but not a rosbag2 bag", "and it holds no log (.csv, .json")
    shutil.copy(SAMPLES / "building.bag", tmp_path / "run.bag")
    (tmp_path / "old.trajectory.csv").write_text("stamp_ns,x,y,yaw\n")  # a build's, no log
    fails(run("build", tmp_path, "-o", tmp_path / "m"), 2,
          f"it holds 1 log: pass it as the argument, {tmp_path}/run.bag")
