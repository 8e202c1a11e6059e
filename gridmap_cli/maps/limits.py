"""How big a map file may be before gridmap reads its pixels or cells.

A map image or a ``.npy`` says its size in a few header bytes: a 948 KB PNG can claim
30000 x 30000 pixels, a 128-byte ``.npy`` a million by a million cells. Readers check that
claim here first, then decode:

* **Sides**: at most :data:`~gridmap_cli.core.records.MAX_CELLS_PER_SIDE` (32767) cells or
  pixels a side: Nav2 (Jazzy and later) refuses larger maps and gridmap never writes one.
* **Memory**: what the read will hold at its peak (the decoded pixels plus the grid, about
  2 bytes a pixel for a grey image) must fit in the memory the process can still have:
  the address-space limit (``ulimit -v``) less what it already uses, and the system's
  available memory (Linux ``MemAvailable``). Where neither is known, the read is tried
  and a ``MemoryError`` becomes the same one-line error.
"""

from __future__ import annotations

from pathlib import Path

try:
    import resource
except ImportError:  # not on Windows: the system's available memory is then unknown
    resource = None  # type: ignore[assignment]

from gridmap_cli.core.records import MAX_CELLS_PER_SIDE
from gridmap_cli.errors import InputError


def check_map_size(width: int, height: int, what: str) -> None:
    """Refuse a map of ``width`` x ``height`` cells (or pixels) that no map can be.

    Args:
        width: columns the header claims.
        height: rows the header claims.
        what: the file and what it is, for the message (``"m.png: map image"``).

    Raises:
        InputError: a side is 0 or over 32767.
    """
    if width <= 0 or height <= 0:
        raise InputError(f"{what} is {width} x {height}: empty")
    if width > MAX_CELLS_PER_SIDE or height > MAX_CELLS_PER_SIDE:
        raise InputError(
            f"{what} is {width} x {height}, over the {MAX_CELLS_PER_SIDE} a side a map can "
            "have (Nav2 refuses larger maps; gridmap never writes one)"
        )


def _meminfo_available() -> int | None:
    try:
        with open("/proc/meminfo", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def _address_space_left() -> int | None:
    if resource is None:
        return None
    try:
        soft, _hard = resource.getrlimit(resource.RLIMIT_AS)
    except (ValueError, OSError):
        return None
    if soft == resource.RLIM_INFINITY:
        return None
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[0])
        used = pages * resource.getpagesize()
    except (OSError, ValueError, IndexError):
        used = 0
    return max(0, soft - used)


def memory_available() -> int | None:
    """Bytes this process can still allocate, as far as the system says; None if unknown."""
    known = [n for n in (_address_space_left(), _meminfo_available()) if n is not None]
    return min(known) if known else None


def format_bytes(count: float) -> str:
    """``1.8 GB``, ``640 MB``: a byte count for messages (decimal units)."""
    for unit, size in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if count >= size:
            return f"{count / size:.1f} {unit}"
    return f"{int(count)} bytes"


def memory_error(what: str, needed: int) -> InputError:
    """The error for a read of ``needed`` bytes that could not have its memory."""
    available = memory_available()
    have = f"; about {format_bytes(available)} is available" if available is not None else ""
    return InputError(f"{what} needs about {format_bytes(needed)} of memory to read{have}")


def ensure_memory(needed: int, what: str) -> None:
    """Refuse a read that needs ``needed`` bytes when the system says they cannot be had.

    Raises:
        InputError: more than :func:`memory_available` (the message gives both figures).
    """
    available = memory_available()
    if available is not None and needed > available:
        raise memory_error(what, needed)
