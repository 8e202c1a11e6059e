from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from gridmap_cli.core.records import GridMap
from gridmap_cli.errors import FormatError, InputError
from gridmap_cli.maps.classify import SEED_THRESHOLDS, Thresholds, cell_at, classify, map_stats
from gridmap_cli.maps.loading import MapOverrides, load_map

from .nav2_golden import NAV2_OCCUPIED_CELLS, NAV2_TESTMAP, NAV2_TESTMAP_YAML, nav2_testmap_pgm


def _yaml(folder: Path, image: str, *, mode="trinary", occ=0.65, free=0.196, negate=0) -> Path:
    path = folder / "map.yaml"
    path.write_text(
        f"image: {image}\nmode: {mode}\nresolution: 0.05\norigin: [-1.5, 2.25, 0.0]\n"
        f"negate: {negate}\noccupied_thresh: {occ}\nfree_thresh: {free}\n"
    )
    return path


def _spectrum_png(folder: Path) -> None:
    # ROS 1 map_server/test/spectrum.png: 16x16, one pixel per grey level 0..255
    Image.fromarray(np.arange(256, dtype=np.uint8).reshape(16, 16)).save(folder / "spectrum.png")


def test_nav2_testmap_pgm_loads_to_the_golden_content(tmp_path):
    (tmp_path / "testmap.pgm").write_bytes(nav2_testmap_pgm())
    (tmp_path / "testmap.yaml").write_text(NAV2_TESTMAP_YAML)
    loaded = load_map(tmp_path / "testmap.yaml")
    assert loaded.map.occupancy.dtype == np.int8
    assert loaded.map.occupancy.tolist() == NAV2_TESTMAP.tolist()
    assert loaded.map.resolution == 0.1
    assert loaded.map.origin == (2.0, 3.0)
    assert loaded.yaw == 1.0
    assert (loaded.mode, loaded.negate, loaded.occupied_thresh, loaded.free_thresh) == (
        "trinary",
        0,
        0.65,
        0.196,
    )
    assert loaded.image_path == tmp_path / "testmap.pgm"


@pytest.mark.parametrize("fmt", ["PNG", "BMP"])
def test_nav2_testmap_png_bmp(tmp_path, fmt):
    pixels = np.where(NAV2_TESTMAP[::-1] == 100, 0, 254).astype(np.uint8)
    Image.fromarray(pixels).save(tmp_path / f"testmap.{fmt.lower()}", format=fmt)
    (tmp_path / "testmap.yaml").write_text(
        NAV2_TESTMAP_YAML.replace("testmap.pgm", f"testmap.{fmt.lower()}")
    )
    assert load_map(tmp_path / "testmap.yaml").map.occupancy.tolist() == NAV2_TESTMAP.tolist()


def test_ros1_pgm_with_creator_comment_loads(tmp_path):
    body = nav2_testmap_pgm()[len(b"P5\n10 10\n255\n") :]
    header = b"P5\n# CREATOR: map_saver.cpp 0.100 m/pix\n10 10\n255\n"
    (tmp_path / "testmap.pgm").write_bytes(header + body)
    (tmp_path / "testmap.yaml").write_text(NAV2_TESTMAP_YAML)
    assert load_map(tmp_path / "testmap.yaml").map.occupancy.tolist() == NAV2_TESTMAP.tolist()


def test_spectrum_trinary_ros1_counts(tmp_path):
    # ROS 1 testMapMode at occ 0.65 / free 0.1: 90 occupied, 26 free, 140 unknown. These
    # come from strict inequalities; our Nav2-main (non-strict) loader gives the same because
    # no grey level lands exactly on 0.65*255 = 165.75 or 0.1*255 = 25.5.
    _spectrum_png(tmp_path)
    occ = load_map(_yaml(tmp_path, "spectrum.png", occ=0.65, free=0.1)).map.occupancy
    assert (occ == 100).sum() == 90
    assert (occ == 0).sum() == 26
    assert (occ == -1).sum() == 140


def test_spectrum_scale(tmp_path):
    # ROS 1 maps the 140 in-between cells to 1 + 98*(...) (all in 1..99). Nav2 main uses
    # round((occ - free) / (occ_th - free) * 100), so grey 229 (occ 26/255 = 0.10196,
    # (0.00196 / 0.55) * 100 = 0.36) rounds to 0: 27 zeros, 139 cells in 1..99.
    _spectrum_png(tmp_path)
    occ = load_map(_yaml(tmp_path, "spectrum.png", mode="scale", occ=0.65, free=0.1)).map.occupancy
    image = occ[::-1].reshape(-1)  # back to grey-level order
    assert (occ == 100).sum() == 90
    assert (occ == 0).sum() == 27
    assert image[229] == 0
    assert image[90] == 99  # occ 165/255 = 0.64706: (0.54706 / 0.55) * 100 = 99.47
    assert image[228] == 1  # occ 27/255 = 0.10588: 1.07
    between = image[90:230]
    assert between.size == 140
    assert ((between >= 1) & (between <= 99)).sum() == 139


def test_spectrum_raw_nav2_main(tmp_path):
    # ROS 1 keeps every byte 0..255 once (int8 wrap); Nav2 main maps 101..255 to -1.
    _spectrum_png(tmp_path)
    occ = load_map(_yaml(tmp_path, "spectrum.png", mode="raw")).map.occupancy
    assert sorted(occ[occ >= 0].tolist()) == list(range(101))
    assert (occ == -1).sum() == 155


def test_205_is_unknown_with_0196_but_free_with_025(tmp_path):
    Image.fromarray(np.array([[205, 254, 0]], dtype=np.uint8)).save(tmp_path / "g.png")
    assert load_map(_yaml(tmp_path, "g.png")).map.occupancy.tolist() == [[-1, 0, 100]]
    # the Humble trap (§1.5): a YAML with the saver's 0.25 reloads 205 as free
    assert load_map(_yaml(tmp_path, "g.png", free=0.25)).map.occupancy.tolist() == [[0, 0, 100]]


def test_row_flip_on_load(tmp_path):
    pixels = np.full((3, 2), 254, dtype=np.uint8)
    pixels[0, 1] = 0  # image top row
    Image.fromarray(pixels).save(tmp_path / "f.png")
    occ = load_map(_yaml(tmp_path, "f.png")).map.occupancy
    assert occ[2, 1] == 100  # map top row (highest y)
    assert occ.sum() == 100


def test_negate(tmp_path):
    Image.fromarray(np.array([[0, 255]], dtype=np.uint8)).save(tmp_path / "n.png")
    assert load_map(_yaml(tmp_path, "n.png", negate=1)).map.occupancy.tolist() == [[0, 100]]


def test_alpha_below_255_is_unknown_in_trinary_and_scale(tmp_path):
    rgba = np.zeros((1, 3, 4), dtype=np.uint8)
    rgba[0, :, 3] = [255, 254, 0]
    Image.fromarray(rgba).save(tmp_path / "a.png")
    for mode in ("trinary", "scale"):
        got = load_map(_yaml(tmp_path, "a.png", mode=mode)).map.occupancy.tolist()
        assert got == [[100, -1, -1]]


def test_scale_in_between_value(tmp_path):
    # grey 128 at free 0.25 / occ 0.65: occ = 1 - 128/255 = 0.49804; (0.49804-0.25)/0.4 = 62.0
    Image.fromarray(np.array([[128]], dtype=np.uint8)).save(tmp_path / "s.png")
    got = load_map(_yaml(tmp_path, "s.png", mode="scale", occ=0.65, free=0.25)).map.occupancy
    assert got.tolist() == [[62]]


def test_missing_or_bad_image(tmp_path):
    with pytest.raises(InputError, match=r"map\.yaml.*'image'.*nothere\.png"):
        load_map(_yaml(tmp_path, "nothere.png"))
    (tmp_path / "junk.png").write_bytes(b"not an image")
    with pytest.raises(FormatError, match=r"junk\.png"):
        load_map(_yaml(tmp_path, "junk.png"))


def test_unknown_suffix_and_missing_file(tmp_path):
    with pytest.raises(FormatError, match="suffix"):
        load_map(tmp_path / "map.txt")
    with pytest.raises(InputError, match="does not exist"):
        load_map(tmp_path / "foo.yaml")
    with pytest.raises(InputError):
        load_map("")


def test_npy_with_and_without_yaml(tmp_path):
    grid = np.array([[-1, 0], [50, 100]], dtype=np.int8)
    np.save(tmp_path / "m.npy", grid)
    # no YAML: the metres are unknown, never silently 1 m and (0, 0)
    with pytest.raises(InputError, match=r"m\.npy: no m\.yaml beside it.*resolution and origin"):
        load_map(tmp_path / "m.npy")
    with pytest.raises(InputError, match=r"its origin is unknown"):
        load_map(tmp_path / "m.npy", MapOverrides(resolution=0.5))
    bare = load_map(tmp_path / "m.npy", MapOverrides(resolution=0.5, origin=(-1.0, 2.0)))
    assert (bare.map.resolution, bare.map.origin) == (0.5, (-1.0, 2.0))
    assert bare.map.occupancy.tolist() == grid.tolist()
    assert bare.map.log_odds is None
    # map_saver's default 0.65 / 0.25, which build draws a .npy's values with
    assert (bare.occupied_thresh, bare.free_thresh) == (0.65, 0.25)

    (tmp_path / "m.yaml").write_text(
        "image: m.pgm\nmode: trinary\nresolution: 0.0125\norigin: [12345.123, -7.5, 0.0]\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    lo = np.array([[np.nan, -2.0], [0.0, 3.5]], dtype=np.float32)
    np.save(tmp_path / "m.logodds.npy", lo)
    geo = load_map(tmp_path / "m.npy")
    assert (geo.map.resolution, geo.map.origin) == (0.0125, (12345.123, -7.5))
    assert geo.yaml_path == tmp_path / "m.yaml"
    assert geo.logodds_path == tmp_path / "m.logodds.npy"
    np.testing.assert_array_equal(geo.map.log_odds, lo)


def test_bad_npy(tmp_path):
    for stem in "frt":
        (tmp_path / f"{stem}.yaml").write_text(
            f"image: {stem}.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\n"
            "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
        )
    np.save(tmp_path / "f.npy", np.zeros((2, 2), dtype=np.float32))
    with pytest.raises(InputError, match="integer"):
        load_map(tmp_path / "f.npy")
    np.save(tmp_path / "r.npy", np.array([[0, 101]], dtype=np.int16))
    with pytest.raises(InputError, match=r"0\.\.100"):
        load_map(tmp_path / "r.npy")
    (tmp_path / "t.npy").write_bytes(b"garbage")
    with pytest.raises(InputError, match=r"t\.npy"):
        load_map(tmp_path / "t.npy")
    with pytest.raises(InputError, match="log-odds"):
        load_map(tmp_path / "m.logodds.npy")


def test_classify_default_rule_is_nav2_main_non_strict():
    assert classify(100) == "occupied"
    assert classify(65) == "occupied"  # 65/100 >= 0.65
    assert classify(64) == "unknown"
    assert classify(19) == "free"  # 0.19 <= 0.196
    assert classify(20) == "unknown"
    assert classify(0) == "free"
    assert classify(-1) == "unknown"
    assert classify(50, Thresholds(0.5, 0.1)) == "occupied"


def test_classify_seed_rule():
    assert [classify(v, SEED_THRESHOLDS) for v in (81, 80, 20, 19)] == [
        "occupied",
        "unknown",
        "unknown",
        "free",
    ]


def test_map_stats_on_nav2_testmap():
    stats = map_stats(GridMap(NAV2_TESTMAP, 0.1, (2.0, 3.0)))
    assert (stats.width, stats.height, stats.cells) == (10, 10, 100)
    assert stats.occupied_cells == NAV2_OCCUPIED_CELLS
    assert stats.free_cells == 100 - NAV2_OCCUPIED_CELLS
    assert stats.unknown_cells == 0
    assert stats.occupied_area_m2 == pytest.approx(0.29)
    assert stats.extent_m == pytest.approx((1.0, 1.0))
    assert stats.bounds == pytest.approx((2.0, 3.0, 3.0, 4.0))
    assert stats.as_dict()["occupied_cells"] == 29


def test_map_stats_counts_in_between_as_unknown():
    grid = np.array([[-1, 10, 50, 90]], dtype=np.int8)
    stats = map_stats(GridMap(grid, 0.5, (0.0, 0.0)), Thresholds(0.65, 0.196))
    assert (stats.free_cells, stats.occupied_cells, stats.unknown_cells) == (1, 1, 2)
    assert stats.unknown_area_m2 == 0.5


def test_cell_at():
    m = GridMap(NAV2_TESTMAP, 0.1, (2.0, 3.0))
    assert cell_at(m, 2.05, 3.15) == (0, 1, 100)
    assert cell_at(m, 2.95, 3.95) == (9, 9, 0)
    assert cell_at(m, 1.99, 3.0)[2] is None


def test_npy_classified_with_the_saver_thresholds_the_image_used(tmp_path: Path):
    """A value of 22 is drawn free at the saver's 0.25; query/info on the .npy must agree."""
    import numpy as np

    from gridmap_cli.core.records import GridMap
    from gridmap_cli.maps.outputs import write_map

    occupancy = np.array([[22, 70], [-1, 40]], dtype=np.int8)
    write_map(GridMap(occupancy, 0.5, (0.0, 0.0)), tmp_path / "m", free_thresh=0.25)
    from_npy = load_map(tmp_path / "m.npy")
    from_yaml = load_map(tmp_path / "m.yaml")
    assert classify(22, from_npy.thresholds) == "free"
    assert classify(40, from_npy.thresholds) == "unknown"
    assert classify(70, from_npy.thresholds) == "occupied"
    # the image holds 254 for that cell, which reloads as free (value 0) from the YAML
    assert from_yaml.map.occupancy[0, 0] == 0
