r"""Map images: PGM (P5) and PNG encoding as Nav2's map_saver writes them, and decoding.

* **PGM**: the header is ``P5\n<width> <height>\n255\n`` with no comment line, so a 3×3 map
  is exactly 20 bytes (``nav2_map_server/test/map_saver_cli/test_map_saver_cli.cpp``). PGM
  has no alpha channel: a ``scale`` image (whose unknown cells are transparent) is refused
  unless the caller explicitly accepts dropping the alpha.
* **PNG** (:func:`png_rows`, encoded by :func:`~gridmap_cli.maps.png.encode_png` or
  streamed by :func:`~gridmap_cli.maps.png.png_chunks`): ``L`` for trinary and raw,
  ``RGBA`` for scale. Scale images are written
  as RGBA (grey in all three colour channels), as Nav2 does (``TrueColorMatte``:
  "GraphicsMagick seems to have trouble loading the alpha channel when saved with
  GreyscaleMatte"), so every map_server version reads their transparency.
* **Decoding** (:func:`open_map_image`, :func:`read_image`): any image pillow opens, as
  8-bit grey plus alpha. The size comes from the header and is checked
  (:mod:`.limits`: 32767 a side, the memory the read needs) before any pixel is decoded;
  pixels are converted a strip of rows at a time, so reading a grey map holds pillow's
  decoded image (1 byte a pixel) plus what the caller builds from it. Pillow's global
  ``Image.MAX_IMAGE_PIXELS`` is left as the application set it.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.errors import FormatError, InputError, ParameterError, excerpt
from gridmap_cli.maps.limits import check_map_size, ensure_memory, memory_error
from gridmap_cli.maps.raster import RasterImage

if TYPE_CHECKING:  # pillow is imported when a map is read: writing one needs none of it
    from PIL import Image


def encode_pgm_gray(gray: NDArray[np.uint8]) -> bytes:
    """Encode a uint8 ``(height, width)`` array (image row order) as binary P5 PGM."""
    pixels = np.asarray(gray)
    if pixels.ndim != 2 or pixels.dtype != np.uint8:
        raise ParameterError(
            f"a PGM holds one 8-bit grey channel: got {pixels.dtype} array of shape {pixels.shape}"
        )
    height, width = pixels.shape
    return _pgm_header(width, height) + np.ascontiguousarray(pixels).tobytes()


def _pgm_header(width: int, height: int) -> bytes:
    """``P5\n<width> <height>\n255\n``, with no comment line, as map_saver writes it."""
    return f"P5\n{width} {height}\n255\n".encode("ascii")


def pgm_chunks(blocks: Iterable[RasterImage], width: int, height: int) -> Iterator[bytes]:
    """Yield a PGM of ``blocks`` of rows (top first), block by block.

    A ``scale`` image's alpha is dropped (its unknown cells read back as grey 128, as
    map_saver writes them).
    """
    yield _pgm_header(width, height)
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


def png_rows(image: RasterImage) -> NDArray[np.uint8]:
    """Map pixels as PNG rows: grey, or grey with alpha as RGBA (as Nav2 writes scale maps)."""
    if image.alpha is None:
        return image.gray
    return np.stack([image.gray, image.gray, image.gray, image.alpha], axis=-1)


# ---------------------------------------------------------------------------- decoding

_STRIP_PIXELS = 1 << 20
"""Pixels converted at a time: the conversion's own memory stays a few MB."""
_PILLOW_BYTES_PER_PIXEL = {"1": 1, "L": 1, "P": 1, "I;16": 2, "I;16L": 2, "I;16B": 2, "I;16N": 2}
"""Bytes a pixel takes in pillow's decoded image, by mode (4 for every other mode)."""
_ALPHA_MODES = ("LA", "La", "RGBA", "RGBa", "PA")


def _pillow_errors() -> tuple[type[BaseException], ...]:
    """What pillow raises on damaged files (several plugins let their parsing errors through)."""
    from PIL import Image

    return (OSError, ValueError, EOFError, SyntaxError, IndexError, TypeError, struct.error,
            Image.DecompressionBombError)


def _open_with_pillow(handle: BinaryIO, path: Path) -> Image.Image:
    """Open (not decode) an image as ``Image.open`` does, without its global pixel limit.

    ``Image.open`` refuses images over ``2 * PIL.Image.MAX_IMAGE_PIXELS``, a setting every
    user of pillow in the process shares, and legitimate Nav2 maps are larger (up to 32767
    x 32767). gridmap checks the size itself (:func:`~gridmap_cli.maps.limits.check_map_size`
    and the memory check) and so opens through pillow's format registry (``Image.ID``,
    ``Image.OPEN``: the same lookup ``Image.open`` does, pillow >= 10) and never changes
    the setting. This is the one place gridmap relies on that registry.
    """
    from PIL import Image, UnidentifiedImageError

    prefix = handle.read(16)
    Image.preinit()
    for full_registry in (False, True):
        if full_registry:
            Image.init()
        for name in list(Image.ID):
            factory, accept = Image.OPEN[name]
            if accept is not None:
                accepted = accept(prefix)
                if not accepted or isinstance(accepted, str):
                    continue
            handle.seek(0)
            try:
                return factory(handle, str(path))
            except (SyntaxError, IndexError, TypeError, struct.error):
                continue
    raise UnidentifiedImageError(f"cannot identify image file {str(path)!r}")


class MapImage:
    """A map image opened and sized from its header, its pixels not yet decoded.

    Use :func:`open_map_image` (a context manager); :meth:`strips` decodes.
    """

    def __init__(self, path: Path, handle: BinaryIO, image: Image.Image) -> None:
        self.path = path
        self._handle = handle
        self._image = image

    @property
    def width(self) -> int:
        """Pixels along x."""
        return int(self._image.size[0])

    @property
    def height(self) -> int:
        """Pixels along y."""
        return int(self._image.size[1])

    @property
    def description(self) -> str:
        """``m.png: a 30000 x 30000 map image``, for messages."""
        return f"{self.path}: a {self.width} x {self.height} map image"

    @property
    def has_alpha(self) -> bool:
        """Whether the image carries transparency (an alpha channel or a transparent colour)."""
        return self._image.mode in _ALPHA_MODES or "transparency" in self._image.info

    @property
    def decoded_bytes(self) -> int:
        """Bytes pillow holds once the image is decoded (1 a pixel for grey and palette)."""
        per_pixel = _PILLOW_BYTES_PER_PIXEL.get(self._image.mode, 4)
        return self.width * self.height * per_pixel

    def close(self) -> None:
        """Release the decoded pixels and the file."""
        self._image.close()
        self._handle.close()

    def __enter__(self) -> MapImage:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def strips(self) -> Iterator[tuple[int, NDArray[np.uint8], NDArray[np.uint8] | None]]:
        """Decode, and yield ``(top_row, grey, alpha)`` strips of whole rows, top first.

        ``grey`` is 8-bit luminance (16-bit images scaled to 8 bits); ``alpha`` is None for
        images without transparency. Only one strip is converted at a time, so the peak is
        pillow's decoded image (:attr:`decoded_bytes`) plus what the caller keeps.

        Raises:
            InputError: the pixels cannot be decoded, or their memory cannot be had.
        """
        image = self._image
        try:
            image.load()
            extrema = image.getextrema() if _is_wide(image.mode) else None
        except MemoryError:
            raise memory_error(self.description, self.decoded_bytes) from None
        except _pillow_errors() as err:
            raise InputError(f"{self.path}: cannot read map image: {excerpt(str(err))}") from err
        # one band (the wide modes): extrema is (min, max)
        top = extrema[1] if isinstance(extrema, tuple) else None
        high = float(top) if isinstance(top, (int, float)) else 0.0
        scale16 = image.mode.startswith("I;16") or high > 255
        rows = max(1, _STRIP_PIXELS // self.width)
        for top in range(0, self.height, rows):
            strip = image.crop((0, top, self.width, min(self.height, top + rows)))
            yield (top, *_strip_pixels(strip, self.has_alpha, scale16))


def _is_wide(mode: str) -> bool:
    return mode.startswith("I") or mode == "F"


def _strip_pixels(
    strip: Image.Image, has_alpha: bool, scale16: bool
) -> tuple[NDArray[np.uint8], NDArray[np.uint8] | None]:
    if _is_wide(strip.mode):
        values = np.asarray(strip, dtype=np.float64)
        if scale16:
            values = values / 257.0
        return np.clip(np.floor(values + 0.5), 0, 255).astype(np.uint8), None
    if has_alpha:
        rgba = strip.convert("RGBA")
        alpha = np.asarray(rgba.getchannel("A"), dtype=np.uint8)
        return np.asarray(rgba.convert("L"), dtype=np.uint8), alpha
    grey = strip if strip.mode == "L" else strip.convert("L")
    return np.asarray(grey, dtype=np.uint8), None


def open_map_image(path: Path) -> MapImage:
    """Open a map image and check its size from the header, before any pixel is decoded.

    Raises:
        InputError: the file is missing or unreadable, or its size is no map's
            (:func:`~gridmap_cli.maps.limits.check_map_size`).
        FormatError: pillow cannot read the format.
    """
    from PIL import UnidentifiedImageError

    try:
        handle = open(path, "rb")  # noqa: SIM115 - MapImage closes it
    except FileNotFoundError:
        raise InputError(f"{path}: map image does not exist") from None
    except OSError as err:
        raise InputError(f"{path}: cannot read map image: {err.strerror or err}") from err
    try:
        image = _open_with_pillow(handle, path)
        check_map_size(image.size[0], image.size[1], f"{path}: map image")
    except BaseException as err:
        handle.close()
        if isinstance(err, UnidentifiedImageError):
            raise FormatError(f"{path}: not an image format pillow can read") from err
        if isinstance(err, _pillow_errors()) and not isinstance(err, InputError):
            raise InputError(f"{path}: cannot read map image: {excerpt(str(err))}") from err
        raise
    return MapImage(path, handle, image)


def read_image(path: Path) -> tuple[NDArray[np.uint8], NDArray[np.uint8] | None]:
    """Read a whole image as 8-bit grey (luminance) and, when it has one, its alpha channel.

    Both arrays are in image row order (row 0 = top). 16-bit images are scaled to 8 bits.

    Raises:
        InputError: the file is missing, no map's size, undecodable or too big for the
            memory; FormatError: pillow cannot read it.
    """
    with open_map_image(path) as image:
        planes = 2 if image.has_alpha else 1
        ensure_memory(image.decoded_bytes + planes * image.width * image.height,
                      image.description)
        gray = np.empty((image.height, image.width), dtype=np.uint8)
        alpha = np.empty_like(gray) if image.has_alpha else None
        for top, grey_strip, alpha_strip in image.strips():
            gray[top : top + grey_strip.shape[0]] = grey_strip
            if alpha is not None and alpha_strip is not None:
                alpha[top : top + alpha_strip.shape[0]] = alpha_strip
    return gray, alpha
