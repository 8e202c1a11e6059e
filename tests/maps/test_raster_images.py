from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from gridmap_cli.errors import ParameterError
from gridmap_cli.maps.images import encode_pgm, png_rows
from gridmap_cli.maps.png import encode_png
from gridmap_cli.maps.raster import flip_rows, rasterize, validate_thresholds

from .nav2_golden import NAV2_TESTMAP, nav2_testmap_pgm


def test_nav2_testmap_trinary_pgm_is_byte_identical_to_nav2s_file():
    assert encode_pgm(rasterize(NAV2_TESTMAP)) == nav2_testmap_pgm()


def test_three_by_three_pgm_is_20_bytes_as_nav2_cli_test():
    # test_map_saver_cli.cpp publishes 3x3 data [0, 101, 100, 50, 0, ...]
    data = np.array([0, 101, 100, 50, 0, 0, 0, 0, 0], dtype=np.int8).reshape(3, 3)
    pgm = encode_pgm(rasterize(data))
    assert len(pgm) == 20
    assert pgm[:11] == b"P5\n3 3\n255\n"
    # saver defaults 0.65/0.25: 0 -> 254, 101 -> 205, 100 -> 0, 50 -> 205; top row = map row 2
    assert list(pgm[11:]) == [254, 254, 254, 205, 254, 254, 254, 205, 0]


def test_trinary_thresholds_use_rint_percent_and_non_strict_compare():
    row = np.array([[-1, 0, 25, 26, 64, 65, 100, 101, -128]], dtype=np.int8)
    got = rasterize(row, "trinary", 0.65, 0.25).gray[0].tolist()
    assert got == [205, 254, 254, 205, 205, 0, 0, 205, 205]


def test_image_row_zero_is_highest_map_row():
    grid = np.zeros((4, 3), dtype=np.int8)
    grid[3, 0] = 100  # top map row
    grid[0, 2] = -1  # bottom map row
    gray = rasterize(grid).gray
    assert gray[0, 0] == 0
    assert gray[3, 2] == 205
    assert flip_rows(flip_rows(grid)).tolist() == grid.tolist()


def test_scale_pixels_and_alpha():
    row = np.array([[0, 100, 50, 10, -1]], dtype=np.int8)
    image = rasterize(row, "scale")
    # (100-c)/100*255: 255, 0, 127.5 -> 128, 229.5 -> 230; unknown grey 0.5 -> 128, alpha 0
    assert image.gray[0].tolist() == [255, 0, 128, 230, 128]
    assert image.alpha is not None
    assert image.alpha[0].tolist() == [255, 255, 255, 255, 0]


def test_raw_pixels_are_the_values():
    row = np.array([[0, 1, 42, 100, -1, 101]], dtype=np.int8)
    image = rasterize(row, "raw")
    assert image.gray[0].tolist() == [0, 1, 42, 100, 255, 255]
    assert image.alpha is None


def test_png_modes():
    grid = np.array([[0, -1], [100, 50]], dtype=np.int8)
    trinary = Image.open(io.BytesIO(encode_png(png_rows(rasterize(grid)))))
    assert trinary.mode == "L"
    scale = Image.open(io.BytesIO(encode_png(png_rows(rasterize(grid, "scale")))))
    assert scale.mode == "RGBA"
    rgba = np.asarray(scale)
    assert rgba[1, 1, 3] == 0  # image row 1 = map row 0, col 1 = the unknown cell
    assert rgba[0, 0, :3].tolist() == [0, 0, 0]


def test_pgm_refuses_alpha_unless_dropped():
    image = rasterize(np.array([[0, -1]], dtype=np.int8), "scale")
    with pytest.raises(ParameterError, match="PGM"):
        encode_pgm(image)
    assert encode_pgm(image, drop_alpha=True)[-2:] == bytes([255, 128])


@pytest.mark.parametrize(
    ("occ", "free"),
    [(2.0, 2.0), (-2.0, -2.0), (0.2, 0.7), (0.5, 0.5), (1.01, 0.2), (0.6, -0.1), (float("nan"), 0)],
)
def test_impossible_thresholds(occ, free):
    # Nav2 saveInvalidParameters: (2,2), (-2,-2), (free 0.7, occ 0.2) fail
    with pytest.raises(ParameterError):
        validate_thresholds(occ, free)


def test_valid_threshold_edges():
    assert validate_thresholds(1.0, 0.0) == (1.0, 0.0)


def test_unknown_mode():
    with pytest.raises(ParameterError, match="mode"):
        rasterize(np.zeros((1, 1), np.int8), "fake_mode")
    assert rasterize(np.zeros((1, 1), np.int8), "TriNary").mode == "trinary"
