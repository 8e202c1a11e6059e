"""``gridmap diff OLD NEW -o PREFIX``: summary, JSON, picture, refusals, help examples."""

from __future__ import annotations

import json
import shlex
import shutil
from decimal import Decimal
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from gridmap_cli.core.records import GridMap
from gridmap_cli.maps.diff_picture import APPEARED_COLOR, VANISHED_COLOR
from gridmap_cli.maps.outputs import write_map
from sample_logs import changes

from .helpers import ROOT, fails, map_files, ok, run, snapshot


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """YAMLs of the simulated building before and after (pallet moved, wall built)."""
    folder = tmp_path_factory.mktemp("scene")
    write_map(changes.before_map(), folder / "before")
    write_map(changes.after_map(), folder / "after")
    return folder / "before.yaml", folder / "after.yaml"


def test_summary_lists_the_changes(tmp_path: Path, scene: tuple[Path, Path]) -> None:
    before, after = scene
    result = ok(run("diff", before, after, "-o", tmp_path / "changes"))
    lines = result.stdout.splitlines()
    assert lines[0].startswith("compared: ") and lines[0].endswith(" observed in both maps")
    assert lines[1].startswith("appeared: ") and lines[2].startswith("vanished: ")
    assert lines[3].startswith("newly observed: ")
    assert lines[4] == "3 changed regions of at least 0.01 m2, largest first:"
    kinds = sorted(line.split()[0] for line in lines[5:8])
    assert kinds == ["appeared", "appeared", "vanished"]
    # the wall, 2.05 m long: its bounds as printed (cm precision)
    assert any("x -2.05 .. 0.05  y -1.85 .. -1.75" in line for line in lines[5:8])
    assert lines[-1] == f"picture: {tmp_path / 'changes.png'}"
    assert result.stderr == ""


def test_json_is_one_object(tmp_path: Path, scene: tuple[Path, Path]) -> None:
    before, after = scene
    result = ok(run("diff", before, after, "-o", tmp_path / "c.png", "--json",
                    "--min-area", "0.15"))  # fmt: skip
    data = json.loads(result.stdout)
    assert data["old"] == str(before) and data["new"] == str(after)
    assert data["picture"] == str(tmp_path / "c.png")
    assert data["resolution"] == changes.RESOLUTION
    assert data["min_area_m2"] == 0.15
    # the wall (0.205 m²) and the vanished pallet (0.19 m²); the pallet that appeared is
    # smaller (its far face is hidden from most of the tour)
    assert [r["kind"] for r in data["regions"]] == ["appeared", "vanished"]
    areas = [r["area_m2"] for r in data["regions"]]
    assert areas == sorted(areas, reverse=True) and min(areas) >= 0.15
    # metres and m² as the 0.05 m cells make them: n x 0.0025 m² in decimal, bounds on the
    # 5 cm lattice of the world origin (never 90.49500000000002 or 0.15000000000000002)
    cell_m2 = Decimal("0.05") ** 2
    for region in data["regions"]:
        assert region["area_m2"] == float(region["cells"] * cell_m2)
        x0, y0, x1, y1 = region["bounds"]
        assert x0 < x1 and y0 < y1
        for bound in region["bounds"]:
            assert bound == float(round(Decimal(bound) / Decimal("0.05")) * Decimal("0.05"))
    for key in ("appeared", "vanished", "newly_observed", "compared"):
        assert set(data[key]) == {"cells", "area_m2"}
        assert data[key]["area_m2"] == float(data[key]["cells"] * cell_m2)
    assert data["appeared"]["cells"] > 0 and data["vanished"]["cells"] > 0


def test_json_default_minimum_area_is_four_cells_in_decimal(
    tmp_path: Path, scene: tuple[Path, Path]
) -> None:
    data = json.loads(ok(run("diff", *scene, "-o", tmp_path / "c", "--json")).stdout)
    assert data["min_area_m2"] == 0.01  # 4 x 0.05² m², not 4 * 0.05**2 = 0.010000000000000002


def test_picture_shows_the_regions(tmp_path: Path, scene: tuple[Path, Path]) -> None:
    before, after = scene
    ok(run("diff", before, after, "-o", tmp_path / "p", "--scale", "2"))
    with Image.open(tmp_path / "p.png") as img:
        assert img.format == "PNG" and img.mode == "RGB"
        pixels = np.asarray(img)
    with Image.open(map_files(after.with_suffix(""))[".png"]) as img:
        height, width = img.height, img.width
    assert pixels.shape[1] == 2 * width and pixels.shape[0] > 2 * height  # + legend strip
    colours = pixels.reshape(-1, 3)
    for colour in (APPEARED_COLOR, VANISHED_COLOR):
        assert np.all(colours == colour, axis=1).sum() > 4 * 20  # region cells, 2 x 2 px each


def test_different_extents_and_a_npy(tmp_path: Path, scene: tuple[Path, Path]) -> None:
    """A crop of the old map, written as a map of its own, lines up and finds the same."""
    before, after = scene
    grid = np.load(map_files(before.with_suffix(""))[".npy"])
    meta = yaml.safe_load(before.read_text())
    res = meta["resolution"]
    crop = grid[40:160, 100:260]  # x from -2.15 to 5.85, y from -2.15 to 3.85
    origin = (meta["origin"][0] + 100 * res, meta["origin"][1] + 40 * res)
    write_map(GridMap(crop, res, origin), tmp_path / "crop")
    cropped = json.loads(ok(run("diff", tmp_path / "crop.yaml", after.with_suffix(".npy"),
                                "-o", tmp_path / "d", "--json")).stdout)  # fmt: skip
    whole = json.loads(ok(run("diff", before, after, "-o", tmp_path / "w", "--json")).stdout)
    assert cropped["old_offset_cells"] == [
        round((origin[0] - whole["origin"][0]) / res), round((origin[1] - whole["origin"][1]) / res)
    ]  # fmt: skip
    assert cropped["compared"]["cells"] < whole["compared"]["cells"]
    # the three changes lie inside the crop: the same regions
    bounds = lambda d: sorted((r["kind"], *np.round(r["bounds"], 6)) for r in d["regions"])  # noqa: E731
    assert bounds(cropped) == bounds(whole)


def test_misaligned_maps_fail_with_one_line(tmp_path: Path, scene: tuple[Path, Path]) -> None:
    before, after = scene
    for name in ("before.yaml", "before.pgm"):
        shutil.copy(before.parent / name, tmp_path / name)
    meta = yaml.safe_load((tmp_path / "before.yaml").read_text())
    meta["origin"][0] += 0.5 * meta["resolution"]
    (tmp_path / "before.yaml").write_text(yaml.safe_dump(meta))
    fails(run("diff", tmp_path / "before.yaml", after, "-o", tmp_path / "x"), 1,
          "0.500000 cells apart along x")  # fmt: skip
    meta["origin"][0] -= 0.5 * meta["resolution"]
    meta["resolution"] = 0.1
    (tmp_path / "before.yaml").write_text(yaml.safe_dump(meta))
    fails(run("diff", tmp_path / "before.yaml", after, "-o", tmp_path / "x"), 1,
          "resolutions differ")  # fmt: skip
    assert not (tmp_path / "x.png").exists()


def test_refuses_to_overwrite_an_input_map(tmp_path: Path, scene: tuple[Path, Path]) -> None:
    before, after = scene
    folder = tmp_path / "maps"
    folder.mkdir()
    for source in (before, after):
        for suffix in (".yaml", ".pgm", ".png", ".npy"):
            shutil.copy(source.with_suffix(suffix), folder / source.with_suffix(suffix).name)
    # after.yaml points at after.pgm; make it point at the PNG, then -o after would replace it
    meta = yaml.safe_load((folder / "after.yaml").read_text())
    meta["image"] = "after.png"
    (folder / "after.yaml").write_text(yaml.safe_dump(meta))
    files = snapshot(folder)
    fails(run("diff", folder / "before.yaml", folder / "after.yaml", "-o", folder / "after"), 2,
          "is a file of an input map")  # fmt: skip
    assert snapshot(folder) == files


def test_missing_map_and_bad_options(tmp_path: Path, scene: tuple[Path, Path]) -> None:
    before, _after = scene
    fails(run("diff", before, tmp_path / "nope.yaml", "-o", tmp_path / "x"), 1, "nope.yaml")
    fails(run("diff", before, before), 2, "-o")
    fails(run("diff", before, before, "-o", tmp_path / "x", "--min-area", "-1"), 2,
          "minimum area")  # fmt: skip
    fails(run("diff", before, before, "-o", tmp_path / "x", "--scale", "0"), 2, "--scale")


def test_identical_maps_report_nothing(tmp_path: Path, scene: tuple[Path, Path]) -> None:
    before, _after = scene
    lines = ok(run("diff", before, before, "-o", tmp_path / "same")).stdout.splitlines()
    assert lines[1:4] == ["appeared: 0 cells (0.00 m2)", "vanished: 0 cells (0.00 m2)",
                          "newly observed: 0 cells (0.00 m2)"]  # fmt: skip
    assert lines[4] == "0 changed regions of at least 0.01 m2"


@pytest.mark.parametrize("flag", ["--help", "-h"])
def test_help_has_examples(flag: str) -> None:
    result = ok(run("diff", flag))
    assert result.stdout.startswith("Usage: gridmap diff [OPTIONS] OLD NEW")
    assert "gridmap diff " in result.stdout.split("Examples:", 1)[1]
    assert "  diff " in ok(run("--help")).stdout


def test_help_examples_run_as_written(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every example line, from the repository root, with /tmp/ moved into a test folder."""
    text = ok(run("diff", "--help")).stdout.split("Examples:", 1)[1].split("\n\n", 1)[0]
    examples = [line.strip() for line in text.splitlines() if line.strip()]
    assert len(examples) >= 3 and all(e.startswith("gridmap ") for e in examples)
    monkeypatch.chdir(ROOT)
    for example in examples:
        args = [a.replace("/tmp/", f"{tmp_path}/") for a in shlex.split(example)[1:]]
        result = ok(run(*args))
        if "--json" in args:
            assert json.loads(result.stdout)["picture"] == f"{tmp_path}/changes.png"
    assert (tmp_path / "changes.png").is_file()


def test_a_npy_without_its_yaml_is_placed_by_the_options_it_is_told_of(
        tmp_path: Path, scene: tuple[Path, Path]) -> None:
    before, after = scene
    grid = np.load(map_files(before.with_suffix(""))[".npy"])
    meta = yaml.safe_load(before.read_text())
    res = meta["resolution"]
    origin = (meta["origin"][0] + 100 * res, meta["origin"][1] + 40 * res)  # not after's
    crop = grid[40:160, 100:260]  # as -1, 0, 100: any thresholds read it alike
    crop = np.where(crop < 0, -1, np.where(crop >= 65, 100, 0)).astype(np.int8)
    write_map(GridMap(crop, res, origin), tmp_path / "crop")
    placed = json.loads(ok(run("diff", tmp_path / "crop.npy", after, "-o", tmp_path / "a",
                               "--json")).stdout)  # fmt: skip
    (tmp_path / "crop.yaml").unlink()
    line = fails(run("diff", tmp_path / "crop.npy", after, "-o", tmp_path / "b"), 1,
                 "crop.npy: no crop.yaml beside it")
    suggested = line.split("give them (", 1)[1].rstrip(")")
    assert suggested == "--resolution R --origin X,Y"
    given = ("--resolution", str(res), "--origin", f"{origin[0]!r},{origin[1]!r}")
    result = ok(run("diff", tmp_path / "crop.npy", after, "-o", tmp_path / "b", "--json", *given))
    unplaced = json.loads(result.stdout)
    # the options placed the .npy only: after.yaml kept its own origin
    for key in ("origin", "old_offset_cells", "compared", "appeared", "vanished", "regions"):
        assert unplaced[key] == placed[key], key
    assert result.stderr == ""


def test_the_threshold_the_unknown_grey_warning_suggests_is_an_option(
        tmp_path: Path, scene: tuple[Path, Path]) -> None:
    before, after = scene
    for suffix in (".yaml", ".pgm"):
        shutil.copy(before.with_suffix(suffix), tmp_path / f"humble{suffix}")
    meta = yaml.safe_load((tmp_path / "humble.yaml").read_text())
    meta.update(image="humble.pgm", free_thresh=0.25)  # as Nav2 Humble's map_saver saves
    (tmp_path / "humble.yaml").write_text(yaml.safe_dump(meta))
    warned = ok(run("diff", tmp_path / "humble.yaml", after, "-o", tmp_path / "a"))
    assert "reads the unknown grey 205 as free" in warned.stderr
    option = warned.stderr.split("; ", 1)[1].split(" reads them as unknown")[0]
    assert option == "--free-thresh 0.196"
    read = ok(run("diff", tmp_path / "humble.yaml", after, "-o", tmp_path / "b",
                  *option.split()))  # fmt: skip
    assert read.stderr == ""
    assert read.stdout.replace("/b.png", "") == ok(
        run("diff", before, after, "-o", tmp_path / "b")).stdout.replace("/b.png", "")
