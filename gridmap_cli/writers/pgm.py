r"""Binary PGM (P5) encoding, byte for byte as Nav2's map_saver (GraphicsMagick) writes it.

The header is ``P5\n<width> <height>\n255\n`` with no comment line, so a 3×3 map is
exactly 20 bytes (``nav2_map_server/test/map_saver_cli/test_map_saver_cli.cpp``). PGM has
no alpha channel: a ``scale`` image (whose unknown cells are transparent) is refused
unless the caller explicitly accepts dropping the alpha.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.errors import ParameterError
from gridmap_cli.writers.raster import RasterImage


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


def encode_pgm(image: RasterImage, *, drop_alpha: bool = False) -> bytes:
    """Encode map pixels as PGM.

    Args:
        image: the pixels from :func:`~gridmap_cli.writers.raster.rasterize`.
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
