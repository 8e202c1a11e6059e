"""The streaming PNG encoder: any split into row blocks decodes to the same pixels."""

from __future__ import annotations

import io

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from gridmap_cli.errors import ParameterError
from gridmap_cli.maps.png import PngWriter, encode_png, png_chunks


def _decode(data: bytes) -> np.ndarray:
    with Image.open(io.BytesIO(data)) as img:
        img.load()
        return np.asarray(img)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 40), st.integers(1, 40), st.sampled_from([1, 3, 4]),
       st.lists(st.integers(1, 15), min_size=1, max_size=8), st.integers(0, 2**32 - 1))
def test_blocks_of_any_size_decode_to_the_pixels(width, height, channels, steps, seed):
    rng = np.random.default_rng(seed)
    shape = (height, width) if channels == 1 else (height, width, channels)
    pixels = rng.integers(0, 256, shape, dtype=np.uint8)
    cuts, row = [], 0
    for step in steps:
        if row >= height:
            break
        cuts.append(pixels[row : row + step])
        row += step
    if row < height:
        cuts.append(pixels[row:])
    data = b"".join(png_chunks(cuts, width, height, channels))
    np.testing.assert_array_equal(_decode(data), pixels)


def test_modes_pillow_reads():
    grey = np.array([[0, 128, 254], [205, 255, 1]], dtype=np.uint8)
    with Image.open(io.BytesIO(encode_png(grey))) as img:
        assert img.mode == "L" and img.size == (3, 2)
    rgba = np.dstack([grey, grey, grey, np.full_like(grey, 255)])
    with Image.open(io.BytesIO(encode_png(rgba))) as img:
        assert img.mode == "RGBA"


def test_wrong_rows_are_refused():
    out = io.BytesIO()
    writer = PngWriter(out, 3, 2)
    with pytest.raises(ParameterError, match="shape"):
        writer.write_rows(np.zeros((1, 4), np.uint8))
    writer.write_rows(np.zeros((1, 3), np.uint8))
    with pytest.raises(ParameterError, match="1 of its 2 rows"):
        writer.close()
    with pytest.raises(ParameterError, match="more than"):
        writer.write_rows(np.zeros((2, 3), np.uint8))
    with pytest.raises(ParameterError, match="empty"):
        PngWriter(out, 0, 2)
    with pytest.raises(ParameterError):
        encode_png(np.zeros((2, 2), np.int16))
