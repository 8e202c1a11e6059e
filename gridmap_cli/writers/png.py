"""PNG encoding with pillow: ``L`` for trinary and raw, ``RGBA`` for scale.

Scale images are written as RGBA (grey in all three colour channels), as Nav2 does
(``TrueColorMatte``: "GraphicsMagick seems to have trouble loading the alpha channel when
saved with GreyscaleMatte"), so every map_server version reads their transparency.
"""

from __future__ import annotations

import io

import numpy as np
from numpy.typing import NDArray
from PIL import Image

from gridmap_cli.errors import ParameterError
from gridmap_cli.writers.raster import RasterImage


def encode_png_array(pixels: NDArray[np.uint8]) -> bytes:
    """Encode a uint8 picture as PNG: ``(H, W)`` → L, ``(H, W, 3)`` → RGB, ``(H, W, 4)`` → RGBA."""
    array = np.ascontiguousarray(pixels)
    if array.dtype != np.uint8:
        raise ParameterError(f"a PNG picture must be uint8, got {array.dtype}")
    if not (array.ndim == 2 or (array.ndim == 3 and array.shape[2] in (3, 4))):
        raise ParameterError(f"cannot encode an array of shape {array.shape} as PNG")
    if array.shape[0] == 0 or array.shape[1] == 0:
        raise ParameterError(f"cannot encode an empty picture (shape {array.shape})")
    buffer = io.BytesIO()
    Image.fromarray(array).save(buffer, format="PNG")
    return buffer.getvalue()


def encode_png(image: RasterImage) -> bytes:
    """Encode map pixels as PNG (L without alpha, RGBA with it)."""
    if image.alpha is None:
        return encode_png_array(image.gray)
    rgba = np.stack([image.gray, image.gray, image.gray, image.alpha], axis=-1)
    return encode_png_array(rgba)
