r"""Map images: PGM (P5) and PNG encoding as Nav2's map_saver writes them, and decoding.

* **PGM**: the header is ``P5\n<width> <height>\n255\n`` with no comment line, so a 3×3 map
  is exactly 20 bytes (``nav2_map_server/test/map_saver_cli/test_map_saver_cli.cpp``). PGM
  has no alpha channel: a ``scale`` image (whose unknown cells are transparent) is refused
  unless the caller explicitly accepts dropping the alpha.
* **PNG** (pillow): ``L`` for trinary and raw, ``RGBA`` for scale. Scale images are written
  as RGBA (grey in all three colour channels), as Nav2 does (``TrueColorMatte``:
  "GraphicsMagick seems to have trouble loading the alpha channel when saved with
  GreyscaleMatte"), so every map_server version reads their transparency.
* **Decoding** (:func:`read_image`): any image pillow opens, as 8-bit grey plus alpha.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from PIL import Image, UnidentifiedImageError

from gridmap_cli.core.records import MAX_CELLS_PER_SIDE
from gridmap_cli.errors import FormatError, InputError, ParameterError
from gridmap_cli.maps import png
from gridmap_cli.maps.raster import RasterImage

MAX_MAP_PIXELS = MAX_CELLS_PER_SIDE * MAX_CELLS_PER_SIDE  # Nav2's largest map


def encode_pgm_gray(gray: NDArray[np.uint8]) -> bytes:
    """Encode a uint8 ``(height, width)`` array (image row order) as binary P5 PGM."""
    pixels = np.asarray(gray)
    if pixels.ndim != 2 or pixels.dtype != np.uint8:
        raise ParameterError(
            f"a PGM holds one 8-bit grey channel: got {pixels.dtype} array of shape {pixels.shape}"
        )
    height, width = pixels.shape
    header = f"P5\n{width} {height}\n255\n".encode("ascii")
    return header + np.ascontiguousarray(pixels).tobytes()


def pgm_chunks(blocks: Iterable[RasterImage], width: int, height: int) -> Iterator[bytes]:
    """Yield a PGM of ``blocks`` of rows (top first), block by block.

    A ``scale`` image's alpha is dropped (its unknown cells read back as grey 128, as
    map_saver writes them).
    """
    yield f"P5\n{width} {height}\n255\n".encode("ascii")
    for image in blocks:
        if image.gray.dtype != np.uint8 or image.gray.ndim != 2 or image.gray.shape[1] != width:
            raise ParameterError(f"PGM rows must be uint8 of width {width}")
        yield np.ascontiguousarray(image.gray).tobytes()


def encode_pgm(image: RasterImage, *, drop_alpha: bool = False) -> bytes:
    """Encode map pixels as PGM.

    Args:
        image: the pixels from :func:`~gridmap_cli.maps.raster.rasterize`.
        drop_alpha: accept losing the alpha channel of a ``scale`` image (its unknown cells
            then read back as grey 128, i.e. about 50 % occupied).

    Raises:
        ParameterError: the image has an alpha channel and ``drop_alpha`` is false.
    """
    if image.alpha is not None and not drop_alpha:
        raise ParameterError(
            f"{image.mode} mode needs transparency for unknown cells, which PGM cannot hold: "
            "write a PNG instead"
        )
    return encode_pgm_gray(image.gray)


def encode_png_array(pixels: NDArray[np.uint8]) -> bytes:
    """Encode a uint8 picture as PNG: ``(H, W)`` → L, ``(H, W, 3)`` → RGB, ``(H, W, 4)`` → RGBA."""
    array = np.asarray(pixels)
    if array.ndim >= 2 and (array.shape[0] == 0 or array.shape[1] == 0):
        raise ParameterError(f"cannot encode an empty picture (shape {array.shape})")
    return png.encode_png(array)


def encode_png(image: RasterImage) -> bytes:
    """Encode map pixels as PNG (L without alpha, RGBA with it)."""
    if image.alpha is None:
        return encode_png_array(image.gray)
    rgba = np.stack([image.gray, image.gray, image.gray, image.alpha], axis=-1)
    return encode_png_array(rgba)


def read_image(path: Path) -> tuple[NDArray[np.uint8], NDArray[np.uint8] | None]:
    """Read an image as 8-bit grey (luminance) and, when it has one, its alpha channel.

    Both arrays are in image row order (row 0 = top). 16-bit images are scaled to 8 bits.

    Raises:
        InputError: the file is missing; FormatError: pillow cannot read it.
    """
    # Maps up to Nav2's 32767 x 32767 are legitimate; pillow's default guard (179 M
    # pixels) would refuse maps gridmap itself writes.
    Image.MAX_IMAGE_PIXELS = max(Image.MAX_IMAGE_PIXELS or 0, MAX_MAP_PIXELS)
    try:
        with Image.open(path) as img:
            img.load()
            has_alpha = img.mode in ("LA", "La", "RGBA", "RGBa", "PA") or (
                "transparency" in img.info
            )
            alpha = None
            if img.mode.startswith("I") or img.mode == "F":
                values = np.asarray(img, dtype=np.float64)
                if img.mode.startswith("I;16") or values.max(initial=0) > 255:
                    values = values / 257.0
                gray = np.clip(np.floor(values + 0.5), 0, 255).astype(np.uint8)
            else:
                if has_alpha:
                    rgba = img.convert("RGBA")
                    alpha = np.asarray(rgba.getchannel("A"), dtype=np.uint8).copy()
                    source = rgba.convert("RGB")
                else:
                    source = img
                gray = np.asarray(source.convert("L"), dtype=np.uint8).copy()
    except FileNotFoundError:
        raise InputError(f"{path}: map image does not exist") from None
    except UnidentifiedImageError as err:
        raise FormatError(f"{path}: not an image format pillow can read") from err
    except (OSError, ValueError, Image.DecompressionBombError) as err:
        raise InputError(f"{path}: cannot read map image: {err}") from err
    if gray.ndim != 2 or gray.size == 0:
        raise InputError(f"{path}: map image is empty or not 2-D (shape {gray.shape})")
    return gray, alpha
