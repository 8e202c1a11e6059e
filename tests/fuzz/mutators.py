"""Byte-level damage and rewritten headers of binary map files.

Every mutator takes a seeded ``random.Random`` and the file's bytes and returns the new
bytes with a short note of what it did (for the report), so a case can say
``flip_bits@1234`` instead of only "mutated".
"""

from __future__ import annotations

import random
import struct
import zlib
from collections.abc import Callable

Mutation = tuple[bytes, str]
Mutator = Callable[[random.Random, bytes], Mutation]

INTERESTING_INTS = (0, 1, 0x7F, 0x80, 0xFF, 0x7FFF, 0xFFFF, 0x7FFFFFFF, 0x80000000, 0xFFFFFFFF)
"""Integers that break length and count fields (written as 2, 4 or 8 bytes)."""

HUGE_DIMENSIONS = (0, 1, 32767, 32768, 30000, 65535, 1_000_000, 2**31, 2**31 - 1)
"""Image and array dimensions around the limits a map loader must check."""


def truncate(rng: random.Random, data: bytes) -> Mutation:
    """Cut the file at a random offset (often near its start, where headers live)."""
    cut = rng.randrange(min(len(data), 4096)) if rng.random() < 0.3 else rng.randrange(len(data))
    return data[:cut], f"truncate@{cut}"


def flip_bits(rng: random.Random, data: bytes) -> Mutation:
    """Flip one to a few dozen random bits."""
    out = bytearray(data)
    count = rng.choice((1, 1, 2, 4, 8, 32))
    for _ in range(count):
        pos = rng.randrange(len(out))
        out[pos] ^= 1 << rng.randrange(8)
    return bytes(out), f"flip_bits x{count}"


def insert_bytes(rng: random.Random, data: bytes) -> Mutation:
    """Insert random, zero, 0xFF or copied bytes at a random offset."""
    pos = rng.randrange(len(data) + 1)
    size = rng.choice((1, 2, 4, 16, 256, 4096))
    kind = rng.choice(("random", "zero", "ff", "copy"))
    if kind == "random":
        chunk = bytes(rng.randrange(256) for _ in range(size))
    elif kind == "copy":
        start = rng.randrange(len(data))
        chunk = data[start:start + size]
    else:
        chunk = (b"\x00" if kind == "zero" else b"\xff") * size
    return data[:pos] + chunk + data[pos:], f"insert_{kind}@{pos}+{len(chunk)}"


def remove_bytes(rng: random.Random, data: bytes) -> Mutation:
    """Remove a run of 1 to 4096 bytes."""
    pos = rng.randrange(len(data))
    size = rng.choice((1, 2, 4, 16, 256, 4096))
    return data[:pos] + data[pos + size:], f"remove@{pos}-{size}"


def overwrite_int(rng: random.Random, data: bytes) -> Mutation:
    """Write an interesting integer over 2, 4 or 8 bytes (length fields, counts, sizes)."""
    width = rng.choice((2, 4, 8))
    value = rng.choice(INTERESTING_INTS) % (1 << (8 * width))
    raw = value.to_bytes(width, rng.choice(("little", "big")))
    pos = rng.randrange(max(1, len(data) - width))
    return data[:pos] + raw + data[pos + width:], f"int{8 * width}={value:#x}@{pos}"


BYTE_MUTATORS: tuple[Mutator, ...] = (
    truncate, flip_bits, insert_bytes, remove_bytes, overwrite_int,
)


def damage_bytes(rng: random.Random, data: bytes) -> Mutation:
    """One to three byte-level mutations in a row."""
    notes = []
    for _ in range(rng.choice((1, 1, 2, 3))):
        if not data:
            break
        data, note = rng.choice(BYTE_MUTATORS)(rng, data)
        notes.append(note)
    return data, "+".join(notes) or "empty"


def npy_header(rng: random.Random, data: bytes) -> Mutation:
    """Rewrite an ``.npy`` header: a huge, negative or wrong-rank shape, another dtype."""
    header_len = struct.unpack("<H", data[8:10])[0]
    body = data[10 + header_len:]
    descr, order, shape = "|i1", False, _npy_shape(data[10:10 + header_len])
    change = rng.choice(("shape", "shape", "descr", "order"))
    if change == "shape":
        shape = rng.choice((
            (rng.choice(HUGE_DIMENSIONS), rng.choice(HUGE_DIMENSIONS)), (shape[0],),
            (*shape, 2), (0, shape[1]), (-1, shape[1]), (shape[1], shape[0]), (),
        ))
    elif change == "descr":
        descr = rng.choice(("<f4", "<f8", ">i4", "|b1", "|O", "<U8", "<c16", "|V4", "i1x"))
    else:
        order = True
    header = f"{{'descr': '{descr}', 'fortran_order': {order}, 'shape': {shape!r}, }}"
    total = -(-(10 + len(header) + 1) // 64) * 64  # magic, version, length: 10 bytes
    padded = header.ljust(total - 11) + "\n"
    new = b"\x93NUMPY\x01\x00" + struct.pack("<H", len(padded)) + padded.encode()
    return new + body, f"npy_{change}={descr if change == 'descr' else shape}"


def _npy_shape(header: bytes) -> tuple[int, ...]:
    """The shape of a well-formed ``.npy`` header (the base map's)."""
    text = header.decode("latin-1")
    inside = text.split("'shape': (", 1)[1].split(")", 1)[0]
    return tuple(int(part) for part in inside.split(",") if part.strip())


def pgm_header(rng: random.Random, data: bytes) -> Mutation:
    """Rewrite a binary PGM's width, height or maxval (keeping the pixel bytes)."""
    magic, width, height, maxval, pixels = data.split(maxsplit=4)
    field = rng.choice(("width", "height", "maxval", "magic"))
    value = rng.choice((b"0", b"-1", b"65535", b"99999999", b"abc", b"1e3", b"30000", b"2"))
    if field == "magic":
        value = rng.choice((b"P2", b"P6", b"P4", b"P7", b"P9"))
    fields = {"magic": magic, "width": width, "height": height, "maxval": maxval}
    fields[field] = value
    head = b"%s\n%s %s\n%s\n" % (fields["magic"], fields["width"], fields["height"],
                                 fields["maxval"])
    return head + pixels, f"pgm_{field}={value.decode()}"


def png_header(rng: random.Random, data: bytes) -> Mutation:
    """Rewrite a PNG's IHDR (size, depth, colour type) with a valid CRC, so it is believed."""
    width, height, depth, colour = struct.unpack(">IIBB", data[16:26])
    field = rng.choice(("size", "size", "depth", "colour"))
    if field == "size":
        width, height = rng.choice(HUGE_DIMENSIONS), rng.choice(HUGE_DIMENSIONS)
        note = f"png_size={width}x{height}"
    elif field == "depth":
        depth = rng.choice((1, 2, 4, 16, 3, 0))
        note = f"png_depth={depth}"
    else:
        colour = rng.choice((0, 2, 3, 4, 6, 1, 7))
        note = f"png_colour={colour}"
    ihdr = struct.pack(">IIBB", width, height, depth, colour) + data[26:29]
    chunk = b"IHDR" + ihdr
    crc = struct.pack(">I", zlib.crc32(chunk))
    return data[:12] + chunk + crc + data[33:], note


def png_bomb(width: int, height: int) -> bytes:
    """A valid greyscale PNG of ``width`` x ``height`` zero pixels: a few hundred KB on disk.

    Decoded whole it takes ``width * height`` bytes (8 times that as float64): the
    decompression bomb a map YAML can name.
    """
    row = b"\x00" * (width + 1)  # filter byte + pixels
    packer = zlib.compressobj(9)
    compressed = b"".join(packer.compress(row) for _ in range(height)) + packer.flush()

    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(
            ">I", zlib.crc32(kind + body))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", compressed)
            + chunk(b"IEND", b""))
