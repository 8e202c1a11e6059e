"""A streaming PNG encoder: rows in, file out, so a map is never held whole as an image.

8-bit grey (``L``), RGB and RGBA, no interlace, filter type 0 on every row and zlib level
6. For map images (long runs of one grey) that is smaller and about twice as fast as
pillow's adaptive filtering; any PNG reader decodes it (pillow, GraphicsMagick in
map_server, browsers).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterable, Iterator
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.errors import ParameterError

SIGNATURE = b"\x89PNG\r\n\x1a\n"
COLOR_TYPES = {1: 0, 3: 2, 4: 6}  # channels -> PNG colour type (grey, RGB, RGBA)
_IDAT_BYTES = 1 << 18  # compressed bytes per IDAT chunk


class ByteSink(Protocol):
    """Where a :class:`PngWriter` writes: anything with ``write(bytes)`` (a file, a buffer)."""

    def write(self, data: bytes, /) -> object:
        """Take ``data`` (what it returns is ignored)."""
        ...


class PngWriter:
    """Write one PNG to ``handle`` a block of rows at a time (top row first).

    Raises:
        ParameterError: an empty size, an unsupported channel count, rows of the wrong
            shape or dtype, or more or fewer rows than ``height`` at :meth:`close`.
    """

    def __init__(self, handle: ByteSink, width: int, height: int, channels: int = 1) -> None:
        if width <= 0 or height <= 0:
            raise ParameterError(f"cannot encode an empty picture ({width} x {height})")
        if channels not in COLOR_TYPES:
            raise ParameterError(f"a PNG holds 1, 3 or 4 channels, not {channels}")
        self._handle, self.width, self.height, self.channels = handle, width, height, channels
        self._rows = 0
        self._zlib = zlib.compressobj(6)
        self._pending = bytearray()
        handle.write(SIGNATURE)
        self._chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8,
                                         COLOR_TYPES[channels], 0, 0, 0))

    def write_rows(self, rows: NDArray[np.uint8]) -> None:
        """Append ``rows``: ``(n, width)`` for grey, ``(n, width, channels)`` otherwise."""
        block = np.asarray(rows)
        expected = (self.width,) if self.channels == 1 else (self.width, self.channels)
        if block.dtype != np.uint8 or block.shape[1:] != expected:
            raise ParameterError(
                f"PNG rows must be uint8 of shape (n, {', '.join(map(str, expected))}), "
                f"got {block.dtype} {block.shape}"
            )
        n = block.shape[0]
        if self._rows + n > self.height:
            raise ParameterError(f"more than the {self.height} rows of this PNG")
        filtered = np.zeros((n, 1 + self.width * self.channels), dtype=np.uint8)
        filtered[:, 1:] = block.reshape(n, -1)  # filter type 0 (None) in column 0
        self._pending += self._zlib.compress(filtered.tobytes())
        self._rows += n
        if len(self._pending) >= _IDAT_BYTES:
            self._chunk(b"IDAT", bytes(self._pending))
            self._pending.clear()

    def close(self) -> None:
        """Finish the image data and write the end chunk."""
        if self._rows != self.height:
            raise ParameterError(f"PNG got {self._rows} of its {self.height} rows")
        self._pending += self._zlib.flush()
        self._chunk(b"IDAT", bytes(self._pending))
        self._pending.clear()
        self._chunk(b"IEND", b"")

    def _chunk(self, kind: bytes, data: bytes) -> None:
        crc = zlib.crc32(data, zlib.crc32(kind))
        self._handle.write(struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc))


class _Chunks:
    """A write-only handle that collects what is written, for :func:`png_chunks`."""

    def __init__(self) -> None:
        self._parts: list[bytes] = []

    def write(self, data: bytes) -> int:
        self._parts.append(data)
        return len(data)

    def take(self) -> bytes:
        data = b"".join(self._parts)
        self._parts.clear()
        return data


def png_chunks(blocks: Iterable[NDArray[np.uint8]], width: int, height: int,
               channels: int = 1) -> Iterator[bytes]:
    """Yield the bytes of a PNG made of ``blocks`` of rows (top first), block by block."""
    sink = _Chunks()
    writer = PngWriter(sink, width, height, channels)
    for rows in blocks:
        writer.write_rows(rows)
        yield sink.take()
    writer.close()
    yield sink.take()


def encode_png(pixels: NDArray[np.uint8]) -> bytes:
    """Encode a whole uint8 picture: ``(H, W)`` grey, ``(H, W, 3)`` RGB, ``(H, W, 4)`` RGBA."""
    array = np.asarray(pixels)
    if array.dtype != np.uint8 or not (
        array.ndim == 2 or (array.ndim == 3 and array.shape[2] in (3, 4))
    ):
        raise ParameterError(f"cannot encode a {array.dtype} array of shape {array.shape} as PNG")
    channels = 1 if array.ndim == 2 else array.shape[2]
    return b"".join(png_chunks([array], array.shape[1], array.shape[0], channels))
