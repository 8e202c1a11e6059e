"""``gridmap query``: points from arguments and stdin, text and JSON, maps from other tools."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from tests.maps.crafted import humble_map, map_yaml
from tests.maps.nav2_golden import NAV2_TESTMAP_ROWS as NAV2_ROWS
from tests.maps.nav2_golden import NAV2_TESTMAP_YAML as NAV2_YAML

from .helpers import fails, map_files, ok, read_yaml, run, sidecar_values


def records(result_stdout: str) -> list[dict]:
    return [json.loads(line) for line in result_stdout.splitlines()]


def sigmoid(value: float) -> float:
    return 1.0 / (1.0 + math.exp(-value))


def as_float32(value: float) -> float:
    """The shortest decimal of the float32 nearest ``value`` (what the log-odds can hold)."""
    return float(np.format_float_positional(np.float32(value), unique=True))


@pytest.fixture
def nav2_map(tmp_path: Path) -> Path:
    """Nav2's 10 x 10 test map, written by hand as map_server reads it (P5, 0 and 254)."""
    grid = np.array(NAV2_ROWS)
    pixels = np.where(grid[::-1] == 100, 0, 254).astype(np.uint8)  # image row 0 = top
    pixels[0, 9] = 205  # top-right cell (map row 9, col 9): unknown grey
    (tmp_path / "testmap.pgm").write_bytes(b"P5\n10 10\n255\n" + pixels.tobytes())
    (tmp_path / "testmap.yaml").write_text(NAV2_YAML)  # no mode key: trinary, as ROS 1
    return tmp_path / "testmap.yaml"


def test_single_point_text(csv_map: Path) -> None:
    result = ok(run("query", "0.01", "1.01", "--map", map_files(csv_map)[".yaml"]))
    assert result.stderr == ""
    # in the corridor; the origin is (-7.3, -4.3): column 146, row 106
    col, row = 146, 106
    log_odds = float(sidecar_values(map_files(csv_map)[".logodds.npz"])[row, col])
    assert result.stdout == (
        f"0.01 1.01: cell ({col}, {row})  value 0  free  p={sigmoid(log_odds):.3f}\n"
    )


def test_several_points_with_negative_coordinates(csv_map: Path) -> None:
    result = ok(run("query", "-6.9", "-3.9", "0", "1", "100", "-100", "--json",
                    "--map", map_files(csv_map)[".yaml"]))
    got = records(result.stdout)
    assert [(r["x"], r["y"]) for r in got] == [(-6.9, -3.9), (0.0, 1.0), (100.0, -100.0)]
    for r in got:
        assert set(r) == {"x", "y", "cell", "value", "state", "probability"}
    x0, y0 = read_yaml(map_files(csv_map)[".yaml"])["origin"][:2]
    # -6.9 and -3.9 lie on cell borders (8 cells from the origin); floor decides
    assert got[0]["cell"] == [math.floor((-6.9 - x0) / 0.05), math.floor((-3.9 - y0) / 0.05)]
    assert got[0]["cell"][0] in (7, 8) and got[0]["cell"][1] in (7, 8)
    assert got[0]["state"] == "free" and got[0]["value"] == 0  # room A's south-west corner
    assert got[1]["state"] == "free"
    assert got[2] == {"x": 100.0, "y": -100.0, "cell": None, "value": None,
                      "state": "outside", "probability": None}


def test_probability_is_exact_from_the_logodds_beside_the_yaml(csv_map: Path) -> None:
    files = map_files(csv_map)
    grid = np.load(files[".npy"])
    log_odds = sidecar_values(files[".logodds.npz"])
    meta = read_yaml(files[".yaml"])
    x0, y0 = meta["origin"][:2]
    # one cell of each kind: free, occupied, observed but between the thresholds, never seen
    picks = {
        "free": np.argwhere((grid >= 0) & (grid <= 15))[0],
        "occupied": np.argwhere(grid >= 90)[0],
        "between": np.argwhere((grid >= 40) & (grid <= 60))[0],
        "unseen": np.argwhere(np.isnan(log_odds))[0],
    }
    lines = "".join(f"{x0 + (c + 0.5) * 0.05} {y0 + (r + 0.5) * 0.05}\n"
                    for r, c in picks.values())
    from_yaml = records(ok(run("query", "--json", "--map", files[".yaml"], input=lines)).stdout)
    from_npy = records(ok(run("query", "--json", "--map", files[".npy"], input=lines)).stdout)
    for (kind, (r, c)), y_rec, n_rec in zip(picks.items(), from_yaml, from_npy, strict=True):
        assert y_rec["cell"] == n_rec["cell"] == [int(c), int(r)], kind
        expected = None if kind == "unseen" else as_float32(sigmoid(float(log_odds[r, c])))
        assert y_rec["probability"] == n_rec["probability"] == expected, kind
        assert n_rec["value"] == int(grid[r, c])  # the .npy keeps the 0..100 value
    # the YAML's image is trinary: values and states as map_server reads them
    assert [(r["value"], r["state"]) for r in from_yaml] == [
        (0, "free"), (100, "occupied"), (-1, "unknown"), (-1, "unknown"),
    ]


def test_without_logodds_the_probability_comes_from_the_image(tmp_path: Path,
                                                               csv_map: Path) -> None:
    for suffix in (".yaml", ".pgm"):
        (tmp_path / f"m{suffix}").write_bytes(map_files(csv_map)[suffix].read_bytes())
    (tmp_path / "m.yaml").write_text(
        (tmp_path / "m.yaml").read_text().replace("building.pgm", "m.pgm")
    )
    got = records(ok(run("query", "0", "1", "--json", "-m", tmp_path / "m.yaml")).stdout)
    assert got[0]["value"] == 0 and got[0]["probability"] == 0.0


def test_points_on_stdin(csv_map: Path) -> None:
    text = "# points\n-6.9 -3.9\n\n0,1\n  100 , 100  # far away\n"
    result = ok(run("query", "--map", map_files(csv_map)[".yaml"], "--json", input=text))
    got = records(result.stdout)
    assert [(r["x"], r["y"], r["state"]) for r in got] == [
        (-6.9, -3.9, "free"), (0.0, 1.0, "free"), (100.0, 100.0, "outside"),
    ]
    # --stdin with arguments: the arguments first
    result = ok(run("query", "5", "5", "--stdin", "--map", map_files(csv_map)[".yaml"],
                    "--json", input="0 1\n"))
    assert [(r["x"], r["y"]) for r in records(result.stdout)] == [(5.0, 5.0), (0.0, 1.0)]


def test_bad_stdin_line_names_the_line(csv_map: Path) -> None:
    result = run("query", "--map", map_files(csv_map)[".yaml"], input="0 1\n1 2\n3 x\n4 4\n")
    assert result.exit_code == 1
    assert isinstance(result.exception, SystemExit)
    # the good points before it were answered; the error names line 3 on stderr
    assert len(result.stdout.splitlines()) == 2
    assert result.stderr.splitlines() == [
        "gridmap: error: <stdin>: line 3: expected two numbers 'X Y', got '3 x'"
    ]
    result = run("query", "--map", map_files(csv_map)[".yaml"], input="1 2 3\n")
    assert "line 1: expected 'X Y'" in result.stderr and result.exit_code == 1
    result = run("query", "--map", map_files(csv_map)[".yaml"], input="1 nan\n")
    assert "line 1: expected two finite numbers" in result.stderr and result.exit_code == 1


@pytest.mark.parametrize(
    ("coords", "fragment"),
    [
        (["1"], "coordinates come in pairs"),
        (["1", "2", "-3"], "coordinates come in pairs"),
        (["1", "abc"], "'abc' is not a number"),
        (["1", "inf"], "'inf' is not a finite number"),
        (["1", "2", "--bogus"], "No such option '--bogus'"),
    ],
)
def test_bad_coordinates_exit_2(csv_map: Path, coords: list[str], fragment: str) -> None:
    fails(run("query", *coords, "--map", map_files(csv_map)[".yaml"]), 2, fragment,
          "gridmap query --help")


def test_missing_map(tmp_path: Path) -> None:
    missing = tmp_path / "nope.yaml"
    fails(run("query", "0", "0", "--map", missing), 1, str(missing), "does not exist")
    fails(run("query", "0", "0", "--map", tmp_path / "nope.npy"), 1, "does not exist")
    fails(run("query", "0", "0", "--map", tmp_path / "map.txt"), 1, "suffix")


def test_map_made_by_another_tool(nav2_map: Path) -> None:
    # every cell centre, lower-left row first
    points = [(2.0 + (c + 0.5) * 0.1, 3.0 + (r + 0.5) * 0.1) for r in range(10) for c in range(10)]
    text = "".join(f"{x!r} {y!r}\n" for x, y in points)
    got = records(ok(run("query", "--json", "--map", nav2_map, input=text)).stdout)
    assert len(got) == 100
    for (r, c), rec in zip(np.ndindex(10, 10), got, strict=True):
        assert rec["cell"] == [c, r]
        if (r, c) == (9, 9):
            assert (rec["value"], rec["state"], rec["probability"]) == (-1, "unknown", None)
            continue
        expected = NAV2_ROWS[r][c]
        assert rec["value"] == expected
        assert rec["state"] == ("occupied" if expected == 100 else "free")
        assert rec["probability"] == expected / 100
    # the corners: (2, 3) is the lower-left corner of cell (0, 0); (3, 4) is outside
    corner = records(ok(run("query", "2", "3", "3", "4", "1.99", "3", "--json",
                            "--map", nav2_map)).stdout)
    assert [r["cell"] for r in corner] == [[0, 0], None, None]
    assert corner[0]["state"] == "free"  # NAV2_ROWS[0][0] == 0


def test_text_output_outside(nav2_map: Path) -> None:
    result = ok(run("query", "-10", "-10", "--map", nav2_map))
    assert result.stdout == "-10 -10: outside the map  value -  outside  p=-\n"


def copy_map(csv_map: Path, folder: Path, name: str = "m") -> Path:
    """A copy of the CSV map under another prefix (the YAML pointing at its own image)."""
    for suffix, source in map_files(csv_map).items():
        (folder / f"{name}{suffix}").write_bytes(source.read_bytes())
    yaml_path = folder / f"{name}.yaml"
    yaml_path.write_text(yaml_path.read_text().replace("building.pgm", f"{name}.pgm"))
    return yaml_path


def test_logodds_of_another_shape_are_ignored(tmp_path: Path, csv_map: Path) -> None:
    yaml_path = copy_map(csv_map, tmp_path)
    # a stale pair from a smaller build: its log-odds cannot describe this image
    np.save(tmp_path / "m.npy", np.zeros((3, 3), dtype=np.int8))
    np.savez(tmp_path / "m.logodds.npz", log_odds=np.zeros((3, 3), dtype=np.float32))
    got = records(ok(run("query", "0.01", "1.01", "--json", "-m", yaml_path)).stdout)
    assert (got[0]["value"], got[0]["probability"]) == (0, 0.0)


def test_broken_logodds_warn_and_fall_back(tmp_path: Path, csv_map: Path) -> None:
    yaml_path = copy_map(csv_map, tmp_path)
    (tmp_path / "m.logodds.npz").write_bytes(b"not numpy")
    result = ok(run("query", "0.01", "1.01", "--json", "-m", yaml_path))
    assert json.loads(result.stdout)["probability"] == 0.0
    assert result.stderr.startswith("gridmap: warning: ")
    assert "m.logodds.npz" in result.stderr and len(result.stderr.splitlines()) == 1


def test_negate_and_alpha_maps_from_other_tools(tmp_path: Path) -> None:
    """ROS 1's testmap2 style (negate 1, 0.5 / 0.2) and an RGBA PNG (alpha < 255: unknown)."""
    from PIL import Image

    pixels = np.array([[0, 254, 205, 100], [255, 128, 30, 180]], dtype=np.uint8)  # top first
    (tmp_path / "n.pgm").write_bytes(b"P5\n4 2\n255\n" + pixels.tobytes())
    (tmp_path / "n.yaml").write_text(
        "image: n.pgm\nresolution: 1.0\norigin: [-2.0, -3.0, -1.0]\nnegate: 1\n"
        "occupied_thresh: 0.5\nfree_thresh: 0.2\n"
    )
    rgba = np.zeros((2, 4, 4), dtype=np.uint8)
    rgba[..., :3] = pixels[..., None]
    rgba[..., 3] = 255
    rgba[0, 0, 3] = 0
    Image.fromarray(rgba, "RGBA").save(tmp_path / "a.png")
    (tmp_path / "a.yaml").write_text(
        "image: a.png\nmode: trinary\nresolution: 1.0\norigin: [-2.0, -3.0, 0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    # map row 1 (y in [-2, -1]) is the image's top row
    points = "".join(f"{x} {y}\n" for y in (-1.5, -2.5) for x in (-1.5, -0.5, 0.5, 1.5))
    negated = records(ok(run("query", "--json", "-m", tmp_path / "n.yaml", input=points)).stdout)
    # occ = g / 255: 0 free, 254 and 205 occupied, 100 (0.39) unknown; 255, 128 (0.502),
    # 180 (0.71) occupied, 30 (0.12) free
    assert [r["state"] for r in negated] == [
        "free", "occupied", "occupied", "unknown",
        "occupied", "occupied", "free", "occupied",
    ]
    alpha = records(ok(run("query", "--json", "-m", tmp_path / "a.yaml", input=points)).stdout)
    # occ = 1 - g / 255: transparent unknown, 254 free, 205 unknown, 100 (0.61) unknown;
    # 255 free, 128 (0.498) unknown, 30 (0.88) occupied, 180 (0.29) unknown
    assert [r["state"] for r in alpha] == [
        "unknown", "free", "unknown", "unknown",
        "free", "unknown", "occupied", "unknown",
    ]
    assert [r["value"] for r in alpha] == [-1, 0, -1, -1, 0, -1, 100, -1]


# ------------------------------------------------ maps that would be misread, and odd input
# The Humble trap (conventions doc §4.3): grey 205 has occupancy 1 - 205/255 = 0.19608,
# unknown with free_thresh 0.196 but free with 0.25, which Nav2 Humble's saver writes.
UNKNOWN_POINT = ("-0.75", "2.75")  # cell (0, 1) of the humble map: image grey 205


def test_a_map_whose_thresholds_read_unknown_as_free_is_warned_about(tmp_path: Path) -> None:
    yaml_path = humble_map(tmp_path)
    result = ok(run("query", *UNKNOWN_POINT, "--map", yaml_path, "--json"))
    assert records(result.stdout) == [{"x": -0.75, "y": 2.75, "cell": [0, 1], "value": 0,
                                       "state": "free", "probability": 0.0}]
    warning, = result.stderr.splitlines()
    for fragment in ("gridmap: warning: ", "humble.yaml", "free_thresh 0.25", "grey 205",
                     "map_server", "3 never-observed pixels", "--free-thresh 0.196"):
        assert fragment in warning, fragment
    # the override reads them as map_saver meant, and nothing needs saying
    fixed = ok(run("query", *UNKNOWN_POINT, "--map", yaml_path, "--free-thresh", "0.196"))
    assert fixed.stdout == "-0.75 2.75: cell (0, 1)  value -1  unknown  p=-\n"
    assert fixed.stderr == ""


def test_no_warning_when_no_pixel_is_the_unknown_grey(tmp_path: Path) -> None:
    pixels = np.array([[0, 254], [254, 254]], dtype=np.uint8)
    (tmp_path / "m.pgm").write_bytes(b"P5\n2 2\n255\n" + pixels.tobytes())
    result = ok(run("query", "-0.75", "2.25", "--map",
                    map_yaml(tmp_path, "m.pgm", free=0.25)))
    assert result.stderr == "" and "free" in result.stdout


def test_origin_yaw_is_warned_about_and_ignored(tmp_path: Path) -> None:
    yaml_path = humble_map(tmp_path, free=0.196, yaw=0.5)
    result = ok(run("query", *UNKNOWN_POINT, "--map", yaml_path))
    assert result.stdout.startswith("-0.75 2.75: cell (0, 1)  value -1  unknown")  # unrotated
    warning, = result.stderr.splitlines()
    assert "origin yaw 0.5 rad is ignored" in warning and "map_server" in warning


@pytest.mark.parametrize(("options", "fragment"), [
    (["--free-thresh", "0.7"], "greater than the free threshold 0.7"),
    (["--free-thresh", "1.5"], "--free-thresh"),
    (["--occupied-thresh", "-0.1"], "--occupied-thresh"),
    (["--resolution", "0"], "--resolution"),
    (["--origin", "1"], "--origin"),
])
def test_bad_map_overrides_exit_2(tmp_path: Path, options: list[str], fragment: str) -> None:
    fails(run("query", "0", "0", "--map", humble_map(tmp_path), *options), 2, fragment)


def test_a_npy_without_yaml_needs_resolution_and_origin(tmp_path: Path) -> None:
    np.save(tmp_path / "m.npy", np.array([[0, 100], [-1, 50]], dtype=np.int8))
    fails(run("query", "0", "0", "--map", tmp_path / "m.npy"), 1,
          "no m.yaml beside it", "resolution and origin are unknown")
    result = ok(run("query", "1.5", "-0.5", "--map", tmp_path / "m.npy",
                    "-r", "1", "--origin", "-1,-1", "--json"))
    # cell (2, 0) is outside a 2-wide map; (1.5 - -1) / 1 = 2.5 -> col 2
    assert records(result.stdout)[0]["state"] == "outside"
    result = ok(run("query", "0.5", "-0.5", "--map", tmp_path / "m.npy",
                    "-r", "1", "--origin", "-1,-1", "--json"))
    assert records(result.stdout)[0]["cell"] == [1, 0] and records(result.stdout)[0]["value"] == 100


@pytest.mark.parametrize("coords", [["1e308", "1e308"], ["-1e308", "5"], ["1", "-1.7e308"]])
def test_huge_finite_coordinates_are_outside(nav2_map: Path, coords: list[str]) -> None:
    result = ok(run("query", *coords, "--map", nav2_map, "--json"))
    assert records(result.stdout)[0]["state"] == "outside"


def test_a_huge_stdin_line_is_not_echoed_whole(tmp_path: Path) -> None:
    line = "1 " * 150_000
    yaml_path = humble_map(tmp_path, free=0.196)
    error = fails(run("query", "--map", yaml_path, "--stdin", input=line + "\n"), 1,
                  "<stdin>: line 1", "expected 'X Y'")
    assert len(error) < 300


def test_json_probabilities_are_the_float32_values_at_their_shortest(csv_map: Path) -> None:
    """A cell at the clamp holds float32 logit(0.12): its probability prints as 0.12."""
    files = map_files(csv_map)
    log_odds = sidecar_values(files[".logodds.npz"])
    x0, y0 = read_yaml(files[".yaml"])["origin"][:2]
    lines = ""
    for p in (0.12, 0.97):  # the default clamp: the corridor's floor, the walls' faces
        r, c = np.argwhere(log_odds == np.float32(math.log(p / (1 - p))))[0]
        lines += f"{x0 + (c + 0.5) * 0.05} {y0 + (r + 0.5) * 0.05}\n"
    result = ok(run("query", "--json", "--map", files[".yaml"], input=lines))
    assert [record["probability"] for record in records(result.stdout)] == [0.12, 0.97]
    assert '"probability": 0.12}' in result.stdout  # not 0.11999999520329757


def test_an_unreadable_image_names_the_yaml_that_names_it(tmp_path: Path) -> None:
    (tmp_path / "m.yaml").write_text("image: /proc/self/status\nresolution: 0.05\n"
                                     "origin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\n"
                                     "free_thresh: 0.196\n")
    line = fails(run("query", "0", "0", "--map", tmp_path / "m.yaml"), 1)
    assert line == (f"gridmap: error: {tmp_path / 'm.yaml'}: key 'image': /proc/self/status: "
                    "not an image format pillow can read")
    (tmp_path / "t.pgm").write_bytes(b"P5\n4 4\n255\n" + bytes(5))  # 16 pixels, 5 bytes
    (tmp_path / "t.yaml").write_text((tmp_path / "m.yaml").read_text()
                                     .replace("/proc/self/status", "t.pgm"))
    line = fails(run("query", "0", "0", "--map", tmp_path / "t.yaml"), 1)
    assert line.startswith(f"gridmap: error: {tmp_path / 't.yaml'}: key 'image': "
                           f"{tmp_path / 't.pgm'}: ")
