"""``gridmap info``: maps and every sample log, as text and JSON."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from tests.maps.crafted import humble_map

from .helpers import SAMPLES, fails, map_files, ok, read_yaml, run

ROS_TOPICS = [
    {"name": "/odom", "type": "nav_msgs/msg/Odometry", "count": 60},
    {"name": "/scan", "type": "sensor_msgs/msg/LaserScan", "count": 60},
    {"name": "/tf", "type": "tf2_msgs/msg/TFMessage", "count": 60},
    {"name": "/tf_static", "type": "tf2_msgs/msg/TFMessage", "count": 1},
]
# sample, format, scans, beams, pose source
LOGS = [
    ("building.csv", "csv", 60, 60 * 180, "inline"),
    ("building.json", "json", 30, 30 * 180, "inline"),
    ("building.jsonl", "json", 30, 30 * 180, "inline"),
    ("seed_robot.json", "json", 24, None, "inline"),
    ("building.mcap", "mcap", 60, 60 * 360, "tf (fixed frame odom)"),
    ("building.bag", "rosbag1", 60, 60 * 360, "tf (fixed frame odom)"),
    ("building_ros2", "rosbag2", 60, 60 * 360, "tf (fixed frame odom)"),
    ("building.clf", "carmen", 120, 120 * 181, "inline"),
]


def info_json(*args: object) -> dict:
    result = ok(run("info", *args, "--json"))
    assert result.stderr == ""
    return json.loads(result.stdout)


@pytest.mark.parametrize("suffix", [".yaml", ".npy"])
def test_info_on_a_map(csv_map: Path, suffix: str) -> None:
    path = map_files(csv_map)[suffix]
    facts = info_json(path)
    grid = np.load(map_files(csv_map)[".npy"])
    meta = read_yaml(map_files(csv_map)[".yaml"])
    assert facts["kind"] == "map" and facts["path"] == str(path) and facts["mode"] == "trinary"
    assert (facts["width"], facts["height"]) == (332, 212) == grid.shape[::-1]
    assert facts["cells"] == grid.size
    assert facts["resolution"] == 0.05
    assert facts["origin"] == meta["origin"][:2]
    assert facts["extent_m"] == [16.6, 10.6]  # 332 x 0.05 and 212 x 0.05 in decimal
    assert facts["free_cells"] + facts["occupied_cells"] + facts["unknown_cells"] == grid.size
    # the image's occupied cells are the grid's >= 65 ones, read either way
    assert facts["occupied_cells"] == np.count_nonzero(grid >= 65)
    assert facts["free_area_m2"] == pytest.approx(facts["free_cells"] * 0.0025)
    # the building's inside is about 16 x 10 m, nearly all seen
    assert 150 < facts["free_area_m2"] + facts["occupied_area_m2"] < 165


def test_info_on_a_map_text(csv_map: Path) -> None:
    result = ok(run("info", map_files(csv_map)[".yaml"]))
    lines = result.stdout.splitlines()
    assert "kind: map" in lines
    assert "width: 332" in lines and "height: 212" in lines
    assert "resolution: 0.05" in lines


def test_info_on_a_map_from_another_tool(tmp_path: Path) -> None:
    pixels = np.full((4, 6), 254, dtype=np.uint8)
    pixels[0, :] = 0  # top row occupied
    pixels[1, 0] = 205
    (tmp_path / "t.pgm").write_bytes(b"P5\n6 4\n255\n" + pixels.tobytes())
    (tmp_path / "t.yaml").write_text(
        "image: t.pgm\nresolution: 0.5\norigin: [-1.0, -2.0, 0.0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    facts = info_json(tmp_path / "t.yaml")
    assert (facts["width"], facts["height"]) == (6, 4)
    assert (facts["occupied_cells"], facts["unknown_cells"], facts["free_cells"]) == (6, 1, 17)
    assert facts["bounds"] == [-1.0, -2.0, 2.0, 0.0]


@pytest.mark.parametrize(("sample", "fmt", "scans", "beams", "pose_source"), LOGS)
def test_info_on_every_sample_log(sample: str, fmt: str, scans: int, beams: int | None,
                                  pose_source: str) -> None:
    facts = info_json(SAMPLES / sample)
    assert facts["kind"] == "log"
    assert facts["format"] == fmt
    assert facts["scans"] == scans
    assert facts["scans_with_pose"] == scans
    assert facts["scans_skipped"] == {}
    if beams is not None:
        assert facts["beams"] == beams
    assert facts["pose_source"] == pose_source
    extent = facts["pose_extent_m"]
    # the tour stays inside the building [-7, 9] x [-4, 6]
    assert -7 < extent["x"][0] < extent["x"][1] < 9
    assert -4 < extent["y"][0] < extent["y"][1] < 6
    if fmt in ("mcap", "rosbag1", "rosbag2"):
        assert facts["topics"] == ROS_TOPICS
        assert facts["scan_topics"] == ["/scan"]
        assert facts["pose_topics"] == ["/odom"]
        assert facts["tf_frames"] == ["base_link -> laser (static)", "odom -> base_link"]
        # the simulated scans: every 0.25 s from T0 = 1.7e9 s (sample_logs/simulator.py)
        assert facts["scan_time_span"] == {
            "start": "2023-11-14T22:13:20Z", "end": "2023-11-14T22:13:34.75Z",
            "duration_s": 14.75,
        }
    elif fmt == "carmen":
        assert facts["scan_topics"] == ["FLASER"]
        assert {"name": "FLASER", "type": "carmen/FLASER", "count": 120} in facts["topics"]
    else:
        assert facts["pose_sources_available"] == "inline"


@pytest.mark.parametrize("sample", ["building.bag", "building.mcap", "building.csv"])
def test_info_quick(sample: str) -> None:
    full = info_json(SAMPLES / sample)
    quick = info_json(SAMPLES / sample, "--quick")
    # only the index: no pass over the scans
    assert "scans" not in quick and "pose_source" not in quick and "beams" not in quick
    for key in ("format", "topics", "scan_topics", "pose_topics", "tf_frames"):
        assert quick[key] == full[key], key


def test_info_log_text() -> None:
    result = ok(run("info", SAMPLES / "building.bag"))
    lines = result.stdout.splitlines()
    assert "format: rosbag1" in lines
    assert "scans: 60" in lines
    assert "  - /scan (sensor_msgs/msg/LaserScan): 60" in lines


def test_info_format_option(tmp_path: Path) -> None:
    renamed = tmp_path / "scans.txt"
    shutil.copy(SAMPLES / "building.csv", renamed)
    assert info_json(renamed, "--format", "csv")["scans"] == 60
    fails(run("info", renamed, "--format", "xml"), 2, "--format")


def test_info_errors(tmp_path: Path) -> None:
    fails(run("info", tmp_path / "none.bag"), 1, "none.bag")
    fails(run("info", tmp_path / "none.yaml"), 1, "does not exist")
    fails(run("info", tmp_path), 1, str(tmp_path))
    fails(run("info"), 2, "Missing argument")


def test_info_on_a_npy_without_yaml(tmp_path: Path, csv_map: Path) -> None:
    shutil.copy(map_files(csv_map)[".npy"], tmp_path / "lone.npy")
    # no silent 1 m and (0, 0): refused with what is missing, unless both are given
    fails(run("info", tmp_path / "lone.npy"), 1, "no lone.yaml beside it",
          "resolution and origin", "--resolution")
    fails(run("info", tmp_path / "lone.npy", "--resolution", "0.1"), 1, "its origin is unknown")
    facts = info_json(tmp_path / "lone.npy", "--resolution", "0.1", "--origin", "-2,3.5")
    assert (facts["resolution"], facts["origin"]) == (0.1, [-2.0, 3.5])
    assert (facts["width"], facts["height"]) == (332, 212)
    assert facts["bounds"] == [-2.0, 3.5, 31.2, 24.7]  # -2 + 332 x 0.1, 3.5 + 212 x 0.1
    # the resolution that places it is checked as a build's is (one check, core.geometry)
    for bad, fragment in (("0", "must be a number > 0"), ("1e300", "<= 1e+09")):
        fails(run("info", tmp_path / "lone.npy", "--resolution", bad, "--origin", "0,0"), 2,
              "--resolution", fragment)


@pytest.mark.parametrize("suffix", [".pgm", ".png"])
def test_a_map_image_is_refused_alike_by_info_query_and_render(
    tmp_path: Path, csv_map: Path, suffix: str
) -> None:
    """Once, info took the image for a log ("cannot tell the log format")."""
    image = map_files(csv_map)[suffix]
    expected = (f"gridmap: error: {image}: a map image holds no resolution or origin: pass the "
                f"map YAML that names it ({csv_map.name}.yaml is beside it) or the grid (.npy)")
    for args in (["info", image], ["info", image, "--json"], ["query", "0", "0", "--map", image],
                 ["render", image, "-o", tmp_path / "r.png"]):
        assert fails(run(*args), 1) == expected, args
    lone = tmp_path / f"lone{suffix}"
    shutil.copy(image, lone)
    assert fails(run("info", lone), 1).endswith(
        f"{lone}: a map image holds no resolution or origin: pass the map YAML that names it "
        "or the grid (.npy)")


SAVER_COMMENT = ("the YAML's saver comment, what the image was drawn with (the key's 0.196 "
                 "only makes map_server read the image's grey as unknown)")
COUNTS = ("free_cells", "occupied_cells", "unknown_cells", "occupied_thresh", "free_thresh")


def test_a_map_has_one_set_of_thresholds_from_its_yaml_or_its_npy(
    tmp_path: Path, csv_map: Path
) -> None:
    """The build draws with map_saver's 0.65 / 0.25 and writes Nav2's trinary keys 0.65 / 0.196
    (conventions §1.5); its YAML and its .npy are one map, classified with 0.65 / 0.25."""
    assert read_yaml(map_files(csv_map)[".yaml"])["free_thresh"] == 0.196
    from_yaml = info_json(map_files(csv_map)[".yaml"])
    from_npy = info_json(map_files(csv_map)[".npy"])
    assert (from_yaml["occupied_thresh"], from_yaml["free_thresh"]) == (0.65, 0.25)
    assert {key: from_npy[key] for key in COUNTS} == {key: from_yaml[key] for key in COUNTS}
    sources = {"occupied_thresh": "the YAML", "free_thresh": SAVER_COMMENT}  # 0.65 is both
    assert from_yaml["thresholds_from"] == from_npy["thresholds_from"] == sources
    text = ok(run("info", map_files(csv_map)[".npy"])).stdout.splitlines()
    assert text[-3:] == ["thresholds_from:", "  occupied_thresh: the YAML",
                         f"  free_thresh: {SAVER_COMMENT}"]
    # an override says so
    wider = info_json(map_files(csv_map)[".npy"], "--free-thresh", "0.3")
    assert wider["free_thresh"] == 0.3
    assert wider["thresholds_from"] == {"occupied_thresh": "the YAML",
                                        "free_thresh": "--free-thresh"}
    # the .npy alone: map_saver's default, which is what build drew it with
    shutil.copy(map_files(csv_map)[".npy"], tmp_path / "lone.npy")
    lone = info_json(tmp_path / "lone.npy", "--resolution", "0.05", "--origin",
                     ",".join(str(v) for v in from_yaml["origin"]))
    assert {key: lone[key] for key in COUNTS} == {key: from_yaml[key] for key in COUNTS}
    default = "map_saver's default, which build draws with (no YAML beside the .npy)"
    assert lone["thresholds_from"] == {"occupied_thresh": default, "free_thresh": default}


def test_info_warns_when_unknown_grey_reads_as_free(tmp_path: Path) -> None:
    yaml_path = humble_map(tmp_path)
    result = ok(run("info", yaml_path, "--json"))
    facts = json.loads(result.stdout)
    # as map_server reads it: the three grey-205 pixels count as free
    assert (facts["free_cells"], facts["occupied_cells"], facts["unknown_cells"]) == (8, 4, 0)
    assert "free_thresh 0.25" in result.stderr and "--free-thresh 0.196" in result.stderr
    assert facts["warnings"] == result.stderr.replace("gridmap: warning: ", "").splitlines()
    fixed = info_json(yaml_path, "--free-thresh", "0.196")
    assert (fixed["free_cells"], fixed["occupied_cells"], fixed["unknown_cells"]) == (5, 4, 3)
    assert (fixed["free_thresh"], fixed["occupied_thresh"]) == (0.196, 0.65)
    assert "warnings" not in fixed


def test_map_options_are_refused_for_logs() -> None:
    fails(run("info", SAMPLES / "building.csv", "--free-thresh", "0.2"), 2, "apply to maps only")


def test_info_log_text_shows_iso_times() -> None:
    lines = ok(run("info", SAMPLES / "building.bag", "--quick")).stdout.splitlines()
    assert "time_span:" in lines
    assert "  start: 2023-11-14T22:13:20Z" in lines  # T0 = 1.7e9 s
    assert "  duration_s: 14.755" in lines


@pytest.mark.parametrize(("stamp_ns", "text"), [
    (0, "1970-01-01T00:00:00Z"),
    (1_700_000_000_250_000_000, "2023-11-14T22:13:20.25Z"),
    (1_663_967_380_123_456_789, "2022-09-23T21:09:40.123456789Z"),
    (-1, "1969-12-31T23:59:59.999999999Z"),
    (10**28, "10000000000000000000000000000 ns since 1970"),
])
def test_iso_utc(stamp_ns: int, text: str) -> None:
    from gridmap_cli.inspection import iso_utc

    assert iso_utc(stamp_ns) == text


@pytest.mark.parametrize(("value", "shown"), [
    (float(np.float32(0.12)), 0.12),  # 0.11999999731779099 as a double
    (float(np.float32(30.0)), 30.0),
    (float(np.float32(0.0045)), 0.0045),
    (0.12, 0.12),
    (8.327470878535411, 8.327470878535411),  # a double stays as it is
    (0.1 + 0.2, 0.30000000000000004),
    (1e300, 1e300),
    (float("inf"), float("inf")),
])
def test_shortest_float(value: float, shown: float) -> None:
    from gridmap_cli.json_numbers import shortest_float

    assert repr(shortest_float(value)) == repr(shown)
    if abs(value) < 3e38 and np.float32(value) == value:  # the float32 reads back the same
        assert np.float32(shortest_float(value)) == np.float32(value)
