"""Where a grid keeps its cells: the log-odds storage, its size limits, the int8 percent view.

The parts of :class:`~gridmap_cli.core.grid.OccupancyGrid` that are about arrays, not about
the world: the float32 log-odds array a grid allocates (and what pickling one sends, see
:class:`LogOddsStorage`), the room a growing grid reserves ahead of its cells and gives
back as it moves (:func:`reserve`, :func:`release`), the refusal of grids too big for
Nav2 or for memory (:func:`check_size`), and the conversions done a block of rows at a
time so temporaries stay small (:func:`percent`, :func:`row_blocks`).
"""

from __future__ import annotations

import mmap
import operator
from collections.abc import Iterator
from typing import SupportsIndex

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.records import MAX_CELLS_PER_SIDE
from gridmap_cli.errors import ParameterError

__all__ = [
    "CONVERT_CHUNK",
    "DEFAULT_MAX_CELLS",
    "LogOddsStorage",
    "advise_rows",
    "allocate",
    "any_observed",
    "check_count",
    "check_size",
    "export",
    "mapped_pages",
    "percent",
    "release",
    "reserve",
    "row_blocks",
    "use_storage",
]

DEFAULT_MAX_CELLS = 2**28
"""Default cap on grid storage: 268,435,456 cells, about 1.5 GiB of working memory (float32
log-odds plus a uint16 scratch array), e.g. 16384 x 16384 cells = 819 m square at 0.05 m."""

CONVERT_CHUNK = 1 << 20
"""Cells per block when converting or scanning the log-odds (bounds temporaries)."""

RESERVE_MAPPED_BYTES = 64 << 20
"""Reserved arrays of at least this size (16 M cells) are mapped pages, used once written.

Smaller ones come from the allocator like any array: it hands freed memory out again
without a page fault, which a grid that grows many times while small gains from (a
fresh mapping costs a fault per page written, and faults are dear on some machines);
and both arrays of a growth that small fit in a build's 300 MiB of headroom."""


class LogOddsStorage:
    """Where grids allocate their log-odds array, and what pickling a grid sends for it.

    This default keeps the array in the process's memory and pickles it as it is (an
    unobserved array as its shape only). A process may install another storage with
    :func:`use_storage` (the ray-casting helper process shares its grids' arrays with the
    caller that way instead of copying them through a pipe).
    """

    def allocate(self, shape: tuple[int, int]) -> NDArray[np.float32]:
        """A float32 array of ``shape`` filled with NaN (never observed)."""
        return np.full(shape, np.nan, dtype=np.float32)

    def reserve(self, shape: tuple[int, int]) -> NDArray[np.float32]:
        """A C-contiguous float32 array of ``shape`` whose values are undefined.

        A large one is private anonymous memory (:data:`RESERVE_MAPPED_BYTES`): a page
        takes memory only once written, so a growing grid can reserve room around its
        cells that costs nothing until it fills it.
        """
        nbytes = shape[0] * shape[1] * 4
        if nbytes < RESERVE_MAPPED_BYTES:
            return np.empty(shape, dtype=np.float32)
        pages = mmap.mmap(-1, nbytes, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
        return np.frombuffer(pages, dtype=np.float32).reshape(shape)

    def release(self, array: NDArray[np.float32], stop_row: int) -> None:
        """Give back the memory of rows ``[0, stop_row)`` of a reserved ``array``.

        Their values become undefined (zero); whole pages only. Arrays not reserved as
        mapped pages are left alone.
        """
        advise_rows(array, stop_row, getattr(mmap, "MADV_DONTNEED", None))

    def export(self, log_odds: NDArray[np.float32],
               within: NDArray[np.float32] | None = None) -> object:
        """What a pickled grid holds for ``log_odds`` (unpickles to an equal array).

        ``within`` is the reserved array ``log_odds`` is a window of, if it is one.
        """
        if any_observed(log_odds):
            return log_odds
        return _Unobserved(log_odds.shape)


def mapped_pages(array: NDArray[np.generic]) -> mmap.mmap | None:
    """The mmap that ``array`` (as :meth:`LogOddsStorage.reserve` makes them) views, if any."""
    base: object = array
    while isinstance(base, np.ndarray):
        base = base.base
    if isinstance(base, memoryview):  # what numpy keeps of a buffer it was given
        base = base.obj
    return base if isinstance(base, mmap.mmap) else None


def advise_rows(array: NDArray[np.float32], stop_row: int, advice: int | None) -> None:
    """``madvise`` rows ``[0, stop_row)`` of a mapped ``array`` (whole pages; None: nothing)."""
    pages = mapped_pages(array)
    if pages is None or advice is None or not array.flags.c_contiguous:
        return
    start = array.ctypes.data - np.frombuffer(pages, dtype=np.uint8).ctypes.data
    end = start + stop_row * array.shape[1] * array.itemsize
    first = -(-start // mmap.PAGESIZE) * mmap.PAGESIZE
    last = end // mmap.PAGESIZE * mmap.PAGESIZE
    if last > first:
        pages.madvise(advice, first, last - first)


class _Unobserved:
    """A never-observed log-odds array, pickled as its shape."""

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.shape = (int(shape[0]), int(shape[1]))

    def __reduce__(self) -> tuple[object, tuple[object, ...]]:
        return _allocate_unobserved, (self.shape,)


def _allocate_unobserved(shape: tuple[int, int]) -> NDArray[np.float32]:
    return _storage.allocate(shape)


_storage = LogOddsStorage()


def use_storage(storage: LogOddsStorage) -> None:
    """Install where this process's grids allocate and pickle their log-odds arrays."""
    global _storage
    _storage = storage


def allocate(shape: tuple[int, int]) -> NDArray[np.float32]:
    """New log-odds storage of ``shape``, all NaN, from this process's storage."""
    return _storage.allocate(shape)


def reserve(shape: tuple[int, int]) -> NDArray[np.float32]:
    """Room for ``shape`` cells, values undefined (see :meth:`LogOddsStorage.reserve`)."""
    return _storage.reserve(shape)


def release(array: NDArray[np.float32], stop_row: int) -> None:
    """Give back rows ``[0, stop_row)`` of a reserved array (see :meth:`LogOddsStorage.release`)."""
    _storage.release(array, stop_row)


def export(log_odds: NDArray[np.float32], within: NDArray[np.float32] | None = None) -> object:
    """What a pickled grid holds for ``log_odds`` (see :meth:`LogOddsStorage.export`)."""
    return _storage.export(log_odds, within)


def check_size(width: int, height: int, resolution: float, max_cells: int) -> None:
    """Refuse, before anything is allocated, a grid too big for Nav2 or for memory.

    Raises:
        ParameterError: a side over :data:`MAX_CELLS_PER_SIDE`, or more than ``max_cells``
            cells; the message gives the size in cells and metres and what to change.
    """
    size = (
        f"{width} x {height} cells ({width * resolution:.6g} m x {height * resolution:.6g} m "
        f"at {resolution:g} m/cell)"
    )
    if width > MAX_CELLS_PER_SIDE or height > MAX_CELLS_PER_SIDE:
        raise ParameterError(
            f"the map would be {size}, over the {MAX_CELLS_PER_SIDE} cells a side that Nav2 "
            f"accepts; use a coarser --resolution or smaller extents"
        )
    if width * height > max_cells:
        raise ParameterError(
            f"the map would be {size} = {width * height} cells, over the memory budget of "
            f"{max_cells} cells; use a coarser --resolution, smaller extents or a larger "
            f"max_cells"
        )


def percent(log_odds: NDArray[np.float32]) -> NDArray[np.int8]:
    """int8 percent occupied, -1 where NaN; computed in row blocks to bound temporaries.

    ``rint(100 / (1 + exp(-v)))`` in float64 of the observed cells only (most of a cropped
    map is unknown: 70 % of intel.orig.bag's; the same values, half the time).
    """
    out = np.full(log_odds.shape, -1, dtype=np.int8)
    start = 0
    for block in row_blocks(log_odds):
        seen = ~np.isnan(block)
        values = block[seen].astype(np.float64)
        out[start : start + block.shape[0]][seen] = np.rint(100.0 / (1.0 + np.exp(-values)))
        start += block.shape[0]
    return out


def row_blocks(array: NDArray[np.generic]) -> Iterator[NDArray[np.generic]]:
    """Views of consecutive rows of ``array``, about :data:`CONVERT_CHUNK` cells each."""
    step = max(1, CONVERT_CHUNK // max(1, array.shape[1]))
    for start in range(0, array.shape[0], step):
        yield array[start : start + step]


def any_observed(log_odds: NDArray[np.float32]) -> bool:
    """Whether any cell of ``log_odds`` has been observed (is not NaN)."""
    return any(not np.isnan(block).all() for block in row_blocks(log_odds))


def check_count(name: str, value: object, minimum: int = 1) -> int:
    """``value`` as an int (a count of cells), refusing non-integers and values below ``minimum``.

    Raises:
        ParameterError: ``value`` is not an integer, or is below ``minimum``.
    """
    if not isinstance(value, SupportsIndex):
        raise ParameterError(f"{name} must be an integer, got {value!r}")
    try:
        v = operator.index(value)
    except TypeError as exc:
        raise ParameterError(f"{name} must be an integer, got {value!r}") from exc
    if v < minimum:
        raise ParameterError(f"{name} must be at least {minimum}, got {v}")
    return v
