"""Map files crafted for tests: bombs (claiming far more than they hold) and other tools' maps."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def png_header_only(path: Path, width: int, height: int) -> Path:
    """A grey PNG whose header says ``width`` x ``height`` and whose pixel data is junk."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", b"junk")
        + _chunk(b"IEND", b"")
    )
    return path


def png_bomb(path: Path, side: int, grey: int = 254, rows_per_block: int = 100) -> Path:
    """A valid ``side`` x ``side`` grey PNG of one level, about 1 KB per million pixels.

    Deflate blocks after a full flush do not refer back, so one compressed block of rows
    is repeated; the zlib trailer's Adler-32 is computed over the whole picture.
    """
    assert side % rows_per_block == 0
    block = (b"\x00" + bytes([grey]) * side) * rows_per_block  # filter 0, then the row
    compressor = zlib.compressobj(9)
    first = compressor.compress(block) + compressor.flush(zlib.Z_FULL_FLUSH)
    again = compressor.compress(block) + compressor.flush(zlib.Z_FULL_FLUSH)
    final_block = compressor.flush()[:-4]  # the last (empty) block, without the trailer
    adler = 1
    for _ in range(side // rows_per_block):
        adler = zlib.adler32(block, adler)
    stream = first + again * (side // rows_per_block - 1) + final_block + struct.pack(">I", adler)
    ihdr = struct.pack(">IIBBBBB", side, side, 8, 0, 0, 0, 0)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", stream)
        + _chunk(b"IEND", b"")
    )
    return path


def npy_header_only(path: Path, shape: tuple[int, ...], descr: str = "|i1") -> Path:
    """A ``.npy`` whose header claims ``shape`` of ``descr`` and which holds 16 bytes of data."""
    with open(path, "wb") as handle:
        header = {"descr": descr, "fortran_order": False, "shape": shape}
        np.lib.format.write_array_header_1_0(handle, header)
        handle.write(bytes(16))
    return path


def map_yaml(folder: Path, image: str, *, free: float = 0.196, yaw: float = 0.0,
             name: str = "m.yaml") -> Path:
    """A map_server YAML naming ``image`` (resolution 0.5, origin (-1, 2))."""
    path = folder / name
    path.write_text(
        f"image: {image}\nresolution: 0.5\norigin: [-1.0, 2.0, {yaw!r}]\nnegate: 0\n"
        f"occupied_thresh: 0.65\nfree_thresh: {free!r}\n"
    )
    return path


def humble_map(folder: Path, *, free: float = 0.25, yaw: float = 0.0) -> Path:
    """A 4 x 3 trinary map as Nav2 Humble's saver writes it: ``free_thresh: 0.25``.

    Image rows (top first): ``0 0 0 0`` occupied, ``205 205 205 254``, ``254 254 254 254``.
    Map rows are flipped: row 0 (lowest y) is the last image row. Returns the YAML.
    """
    pixels = np.array([[0, 0, 0, 0], [205, 205, 205, 254], [254, 254, 254, 254]], np.uint8)
    (folder / "humble.pgm").write_bytes(b"P5\n4 3\n255\n" + pixels.tobytes())
    return map_yaml(folder, "humble.pgm", free=free, yaw=yaw, name="humble.yaml")
