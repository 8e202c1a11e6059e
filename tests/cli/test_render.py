"""``gridmap render``: pictures by suffix, exact scaling, trajectory, north up, styles."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tests.maps.crafted import humble_map

from .helpers import fails, map_files, ok, read_yaml, run


def load_picture(path: Path) -> tuple[str, np.ndarray]:
    with Image.open(path) as img:
        return img.format, np.asarray(img)


def coloured(pixels: np.ndarray) -> int:
    """How many pixels are not grey."""
    if pixels.ndim == 2:
        return 0
    rgb = pixels[..., :3].astype(int)
    return int(np.count_nonzero((rgb[..., 0] != rgb[..., 1]) | (rgb[..., 1] != rgb[..., 2])))


@pytest.fixture
def npy_map(csv_map: Path) -> tuple[np.ndarray, Path]:
    return np.load(map_files(csv_map)[".npy"]), map_files(csv_map)[".npy"]


def test_png_and_pgm_by_suffix(tmp_path: Path, csv_map: Path) -> None:
    grid = np.load(map_files(csv_map)[".npy"])
    height, width = grid.shape
    for name, expected in (("p.png", "PNG"), ("p.pgm", "PPM"), ("P.PNG", "PNG")):
        result = ok(run("render", map_files(csv_map)[".yaml"], "-o", tmp_path / name))
        assert result.stdout == f"{tmp_path / name}\n" and result.stderr == ""
        fmt, pixels = load_picture(tmp_path / name)
        assert fmt == expected
        assert pixels.shape[:2] == (height, width)
    _, pgm = load_picture(tmp_path / "p.pgm")
    assert pgm.ndim == 2 and pgm.dtype == np.uint8


def test_north_up_and_trinary_levels(tmp_path: Path, csv_map: Path) -> None:
    grid = np.load(map_files(csv_map)[".npy"])
    ok(run("render", map_files(csv_map)[".npy"], "-o", tmp_path / "r.pgm", "--no-scale-bar"))
    _, pixels = load_picture(tmp_path / "r.pgm")
    # top row of the picture = highest y = the grid's last row
    assert np.array_equal(pixels[::-1] == 0, grid >= 65)
    assert np.array_equal(pixels[::-1] == 254, (grid >= 0) & (grid <= 25))
    # the map's own PGM (drawn by the writer) is the same picture
    _, written = load_picture(map_files(csv_map)[".pgm"])
    assert np.array_equal(pixels, written)


@pytest.mark.parametrize("scale", [2, 3, 7])
def test_scale_multiplies_the_size_exactly(tmp_path: Path, csv_map: Path, scale: int) -> None:
    ok(run("render", map_files(csv_map)[".npy"], "-o", tmp_path / "s.png", "--scale", scale,
           "--no-scale-bar"))
    ok(run("render", map_files(csv_map)[".npy"], "-o", tmp_path / "one.png", "--no-scale-bar"))
    _, big = load_picture(tmp_path / "s.png")
    _, one = load_picture(tmp_path / "one.png")
    assert big.shape[:2] == (one.shape[0] * scale, one.shape[1] * scale)
    # nearest neighbour: every cell becomes a scale x scale block
    assert np.array_equal(big[::scale, ::scale], one)


def test_scale_out_of_range(tmp_path: Path, csv_map: Path) -> None:
    fails(run("render", map_files(csv_map)[".npy"], "-o", tmp_path / "s.png", "-s", "0"),
          2, "--scale")
    assert list(tmp_path.iterdir()) == []


def test_trajectory_is_drawn_in_colour(tmp_path: Path, csv_map: Path) -> None:
    yaml_path = map_files(csv_map)[".yaml"]
    ok(run("render", yaml_path, "-o", tmp_path / "plain.png"))
    ok(run("render", yaml_path, "-o", tmp_path / "traj.png", "--trajectory"))
    _, plain = load_picture(tmp_path / "plain.png")
    _, traj = load_picture(tmp_path / "traj.png")
    assert coloured(plain) == 0
    assert coloured(traj) > 100
    # the trajectory's first pose (-6.2, 1.0) is marked: its pixel is coloured
    x0, y0, height = -7.3, -4.3, traj.shape[0]
    col, row = int((-6.2 - x0) / 0.05), height - 1 - int((1.0 - y0) / 0.05)
    assert coloured(traj[row - 1 : row + 2, col - 1 : col + 2]) == 9
    # an explicit file, here the same trajectory: the same picture
    ok(run("render", yaml_path, "-o", tmp_path / "file.png", "--trajectory",
           map_files(csv_map)[".trajectory.csv"]))
    assert np.array_equal(load_picture(tmp_path / "file.png")[1], traj)
    # PGM holds grey only: the trajectory is drawn in black
    ok(run("render", yaml_path, "-o", tmp_path / "traj.pgm", "--trajectory"))
    _, grey = load_picture(tmp_path / "traj.pgm")
    assert grey.ndim == 2
    _, map_pgm = load_picture(map_files(csv_map)[".pgm"])
    assert np.count_nonzero(grey == 0) > np.count_nonzero(map_pgm == 0)


def test_tum_trajectory(tmp_path: Path, csv_map: Path) -> None:
    tum = tmp_path / "poses.tum"
    tum.write_text("# t x y z qx qy qz qw\n1.0 0 1 0 0 0 0 1\n2.0 3 1 0 0 0 0 1\n")
    ok(run("render", map_files(csv_map)[".yaml"], "-o", tmp_path / "t.png", "--trajectory", tum))
    _, pixels = load_picture(tmp_path / "t.png")
    row = pixels.shape[0] - 1 - int((1.0 + 4.3) / 0.05)
    col = int((1.5 + 7.3) / 0.05)  # halfway along the line
    assert coloured(pixels[row - 1 : row + 2, col : col + 1]) >= 1


def test_probability_style(tmp_path: Path, npy_map: tuple[np.ndarray, Path]) -> None:
    grid, path = npy_map
    ok(run("render", path, "--style", "probability", "-o", tmp_path / "p.png", "--no-scale-bar"))
    _, pixels = load_picture(tmp_path / "p.png")
    assert pixels.shape == (*grid.shape, 3)
    picture = pixels[::-1].astype(int)
    known = grid >= 0
    # grey = (1 - p) * 255 with p = value / 100
    expected = np.floor((100 - grid[known].astype(int)) * 2.55 + 0.5)
    assert np.array_equal(picture[known][:, 0], expected)
    assert coloured(pixels) == np.count_nonzero(~known)  # unknown cells are tinted


def test_npy_without_yaml(tmp_path: Path, csv_map: Path) -> None:
    lone = tmp_path / "lone.npy"
    shutil.copy(map_files(csv_map)[".npy"], lone)
    # without a YAML there are no metres: refused, never drawn at a silent 1 m
    fails(run("render", lone), 1, "no lone.yaml beside it", "--origin")
    assert list(tmp_path.iterdir()) == [lone]
    # with both given (and the saver's free threshold the YAML records), it is drawn like
    # the map with its YAML
    meta = read_yaml(map_files(csv_map)[".yaml"])
    origin = ",".join(repr(v) for v in meta["origin"][:2])
    result = ok(run("render", lone, "--resolution", meta["resolution"], "--origin", origin,
                    "--free-thresh", "0.25"))
    out = tmp_path / "lone.render.png"
    assert result.stdout == f"{out}\n"
    ok(run("render", map_files(csv_map)[".npy"], "-o", tmp_path / "with_yaml.png"))
    assert np.array_equal(load_picture(out)[1], load_picture(tmp_path / "with_yaml.png")[1])
    # and no trajectory beside it
    fails(run("render", lone, "--trajectory", "-o", tmp_path / "t.png", "-r", "0.05",
              "--origin", origin), 1, "no trajectory")


def test_default_output_name(tmp_path: Path, csv_map: Path) -> None:
    for suffix in (".yaml", ".pgm", ".npy", ".logodds.npz", ".trajectory.csv"):
        shutil.copy(map_files(csv_map)[suffix], tmp_path / f"floor.v2{suffix}")
    (tmp_path / "floor.v2.yaml").write_text(
        (tmp_path / "floor.v2.yaml").read_text().replace("building.pgm", "floor.v2.pgm")
    )
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    for source in ("floor.v2.yaml", "floor.v2.npy"):
        result = ok(run("render", tmp_path / source))
        assert result.stdout == f"{tmp_path / 'floor.v2.render.png'}\n"
    # the map's own files are untouched; only the render was added
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert set(after) == {*before, "floor.v2.render.png"}
    assert all(after[name] == data for name, data in before.items())


def test_render_errors(tmp_path: Path, csv_map: Path) -> None:
    fails(run("render", map_files(csv_map)[".yaml"], "-o", tmp_path / "x.jpg"), 2, ".jpg")
    fails(run("render", tmp_path / "none.yaml"), 1, "does not exist")
    fails(run("render", map_files(csv_map)[".yaml"], "-o", tmp_path / "no" / "x.png"), 1,
          "output folder does not exist")
    fails(run("render", map_files(csv_map)[".yaml"], "--trajectory", tmp_path / "t.csv",
              "-o", tmp_path / "x.png"), 1, "t.csv")
    fails(run("render", map_files(csv_map)[".yaml"], "--style", "fancy"), 2, "--style")
    assert list(tmp_path.iterdir()) == []


def test_render_of_a_map_that_reads_unknown_as_free(tmp_path: Path) -> None:
    yaml_path = humble_map(tmp_path)
    result = ok(run("render", yaml_path, "-o", tmp_path / "as_read.png", "--no-scale-bar"))
    assert "free_thresh 0.25" in result.stderr and "--free-thresh 0.196" in result.stderr
    _, pixels = load_picture(tmp_path / "as_read.png")
    assert pixels[1].tolist() == [254, 254, 254, 254]  # never observed, drawn free
    ok(run("render", yaml_path, "-o", tmp_path / "fixed.png", "--no-scale-bar",
           "--free-thresh", "0.196"))
    _, pixels = load_picture(tmp_path / "fixed.png")
    assert pixels.tolist() == [[0, 0, 0, 0], [205, 205, 205, 254], [254, 254, 254, 254]]


def test_an_output_name_too_long_is_one_short_error(tmp_path: Path, csv_map: Path) -> None:
    long_name = tmp_path / ("a" * 300 + ".png")
    error = fails(run("render", map_files(csv_map)[".yaml"], "-o", long_name), 1, "too long")
    assert len(error) < 200
    assert list(tmp_path.iterdir()) == []



@pytest.mark.parametrize("option", ["--loop-closures", "--trajectory"])
def test_a_file_from_a_device_fails_in_one_line(tmp_path: Path, csv_map: Path,
                                                option: str) -> None:
    if not Path("/dev/zero").exists():
        pytest.skip("no /dev/zero")
    result = run("render", map_files(csv_map)[".yaml"], option, "/dev/zero",
                 "-o", tmp_path / "p.png")
    fails(result, 1, "/dev/zero: line 1: longer than 1,048,576 characters")
    assert not (tmp_path / "p.png").exists()
