"""Occupancy values to 8-bit map pixels and back, exactly as Nav2 writes and reads them.

**Writing** (:func:`rasterize`): three modes
(``nav2_map_server/src/map_io.cpp::tryWriteMapToFile``), with
``free_int = rint(free_thresh * 100)`` and ``occ_int = rint(occupied_thresh * 100)``:

``trinary`` (default)
    ``0 <= c <= free_int`` → 254 (free), ``c >= occ_int`` → 0 (occupied), anything else
    (values in between, -1 and values outside 0..100) → 205 (unknown). Free is tested
    first, as in Nav2.
``scale``
    grey ``round((100 - c) / 100 * 255)``; unknown (``c < 0`` or ``c > 100``) is grey 128
    (Nav2's ``ColorGray(0.5)``) with alpha 0. Only PNG holds the alpha channel.
``raw``
    the pixel is the value itself (0..100); unknown is 255.

**Reading** (:func:`occupancy_lut`, :func:`pixels_to_occupancy`): **Nav2 main**
(``nav2_map_server/src/map_io.cpp`` since PR #5071, the loader of Jazzy and Kilted). With
``g`` the 8-bit grey level and ``p = g / 255``, ``occ = p`` if ``negate`` else ``1 - p``:

* ``trinary``: ``occ >= occupied_thresh`` → 100, ``occ <= free_thresh`` → 0 (free wins
  when both hold), else -1;
* ``scale``: the same, and ``round((occ - free) / (occupied - free) * 100)`` strictly
  between the thresholds;
* trinary and scale: a pixel whose alpha is below 255 is -1;
* ``raw``: the value is ``g`` if ``g <= 100``, else -1 (``negate`` is ignored).

The value depends on the grey level alone, so reading is a 256-entry table applied to the
pixels (one byte a cell, whatever the map's size).

Row order: the grid's row 0 is the lowest y (``nav_msgs/OccupancyGrid``), the image's row
0 is the top. :func:`flip_rows` is the one place that converts between the two; every
writer, the map loader and the renderer go through it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.errors import ParameterError
from gridmap_cli.maps.conventions import (
    DEFAULT_FREE_THRESH,
    DEFAULT_OCCUPIED_THRESH,
    FREE_PIXEL,
    MODES,
    OCCUPIED_PIXEL,
    RAW_UNKNOWN_PIXEL,
    SCALE_UNKNOWN_GRAY,
    UNKNOWN_PIXEL,
)

__all__ = ["DEFAULT_FREE_THRESH", "DEFAULT_OCCUPIED_THRESH", "RasterImage", "rasterize"]


@dataclass(frozen=True)
class RasterImage:
    """A map rendered to pixels, in image order (row 0 = top = highest map row).

    Attributes:
        gray: uint8 array of shape ``(height, width)``.
        alpha: uint8 array of the same shape (255 opaque, 0 transparent), or ``None`` when
            the image needs no alpha channel (trinary and raw).
        mode: the map mode the pixels encode (``trinary``, ``scale`` or ``raw``).
    """

    gray: NDArray[np.uint8]
    alpha: NDArray[np.uint8] | None
    mode: str


def normalize_mode(mode: str) -> str:
    """Return ``mode`` lower-cased, or raise :class:`ParameterError` if nobody knows it."""
    name = str(mode).strip().lower()
    if name not in MODES:
        raise ParameterError(f"unknown map mode {mode!r}: expected one of {', '.join(MODES)}")
    return name


def validate_thresholds(occupied_thresh: float, free_thresh: float) -> tuple[float, float]:
    """Check saver thresholds as map_saver does: ``0 <= free < occupied <= 1``.

    Returns:
        ``(occupied_thresh, free_thresh)`` as floats.

    Raises:
        ParameterError: a threshold is not a finite number or they are out of order.
    """
    try:
        occ, free = float(occupied_thresh), float(free_thresh)
    except (TypeError, ValueError):
        raise ParameterError(
            f"thresholds must be numbers, got occupied {occupied_thresh!r}, free {free_thresh!r}"
        ) from None
    if not (math.isfinite(occ) and math.isfinite(free)):
        raise ParameterError(f"thresholds must be finite, got occupied {occ}, free {free}")
    if occ > 1.0:
        raise ParameterError(f"occupied threshold {occ} is above 1.0")
    if free < 0.0:
        raise ParameterError(f"free threshold {free} is below 0.0")
    if occ <= free:
        raise ParameterError(
            f"occupied threshold {occ} must be greater than the free threshold {free}"
        )
    return occ, free


_Item = TypeVar("_Item", bound=np.generic)


def flip_rows(array: NDArray[_Item]) -> NDArray[_Item]:
    """Convert between grid row order (row 0 = lowest y) and image row order (row 0 = top).

    The flip is its own inverse; this is the only place in gridmap that does it (writers,
    the map loader and the renderer all call it). Returns a contiguous copy.
    """
    return np.ascontiguousarray(array[::-1])


def _check_occupancy(occupancy: NDArray[np.integer]) -> NDArray[np.integer]:
    grid = np.asarray(occupancy)
    if grid.ndim != 2:
        raise ParameterError(f"an occupancy grid must be 2-D, got shape {grid.shape}")
    if grid.shape[0] == 0 or grid.shape[1] == 0:
        raise ParameterError(f"an occupancy grid must not be empty, got shape {grid.shape}")
    if not np.issubdtype(grid.dtype, np.integer):
        raise ParameterError(f"an occupancy grid must hold integers, got {grid.dtype}")
    return grid


_INT8_VALUES = np.where(np.arange(256) > 127, np.arange(256) - 256, np.arange(256))
"""The int8 value of each byte: tables indexed by :func:`value_index` hold one entry each."""
_KNOWN_TABLE = (_INT8_VALUES >= 0) & (_INT8_VALUES <= 100)


def value_index(occupancy: NDArray[np.integer]) -> NDArray[np.uint8]:
    """The grid's values as table indexes: the bytes of its int8 values (-1 is 255).

    An int8 grid is viewed, not copied; values of other integer types outside -1..100 become
    -1 (unknown). Tables of 256 entries indexed by it map every cell in one pass, one byte a
    cell (what lets 32767 x 32767 maps be read, drawn and written).
    """
    grid = np.asarray(occupancy)
    if grid.dtype != np.int8:
        grid = np.where((grid >= 0) & (grid <= 100), grid, -1).astype(np.int8)
    return grid.view(np.uint8)


def known_cells(occupancy: NDArray[np.integer]) -> NDArray[np.bool_]:
    """Whether each cell holds a value 0..100 (anything else is unknown)."""
    return _KNOWN_TABLE[value_index(occupancy)]


def trinary_values(
    occupancy: NDArray[np.integer],
    occupied_thresh: float = DEFAULT_OCCUPIED_THRESH,
    free_thresh: float = DEFAULT_FREE_THRESH,
) -> NDArray[np.uint8]:
    """Return trinary pixel values (254/0/205) in **grid** row order (no flip)."""
    occ, free = validate_thresholds(occupied_thresh, free_thresh)
    free_int = int(np.rint(free * 100.0))
    occ_int = int(np.rint(occ * 100.0))
    values = _INT8_VALUES
    table = np.full(256, UNKNOWN_PIXEL, dtype=np.uint8)
    table[_KNOWN_TABLE & (values >= occ_int)] = OCCUPIED_PIXEL
    table[_KNOWN_TABLE & (values <= free_int)] = FREE_PIXEL  # Nav2 tests free first: free wins
    return table[value_index(_check_occupancy(occupancy))]


_SCALE_TABLE = np.floor(
    (100 - np.clip(_INT8_VALUES, 0, 100)) * 255.0 / 100.0 + 0.5
).astype(np.uint8)


def scale_levels(occupancy: NDArray[np.integer]) -> NDArray[np.uint8]:
    """Scale-mode grey of each value: ``round((100 - c) / 100 * 255)`` (c clipped to 0..100).

    Rounds half up, as GraphicsMagick's quantum scaling does for these positive values.
    Unknown cells get a level too (that of 0 or 100); callers mark them their own way.
    """
    grid = np.asarray(occupancy)
    if grid.dtype != np.int8:
        grid = np.clip(grid, -1, 100).astype(np.int8)
    return _SCALE_TABLE[grid.view(np.uint8)]


def rasterize(
    occupancy: NDArray[np.integer],
    mode: str = "trinary",
    occupied_thresh: float = DEFAULT_OCCUPIED_THRESH,
    free_thresh: float = DEFAULT_FREE_THRESH,
) -> RasterImage:
    """Render an occupancy grid to map pixels as Nav2's map_saver does.

    Args:
        occupancy: integer grid ``(height, width)``, -1 unknown or 0..100, row 0 = lowest y.
        mode: ``trinary``, ``scale`` or ``raw`` (case-insensitive).
        occupied_thresh: saver occupied threshold (used by ``trinary`` only).
        free_thresh: saver free threshold (used by ``trinary`` only).

    Returns:
        The pixels in image order (row 0 = top).

    Raises:
        ParameterError: unknown mode, impossible thresholds, or a grid that is not a
            non-empty 2-D integer array.
    """
    name = normalize_mode(mode)
    validate_thresholds(occupied_thresh, free_thresh)
    index = value_index(_check_occupancy(occupancy))
    alpha: NDArray[np.uint8] | None = None
    if name == "trinary":
        gray = trinary_values(index.view(np.int8), occupied_thresh, free_thresh)
    elif name == "scale":
        gray = np.where(_KNOWN_TABLE, _SCALE_TABLE, SCALE_UNKNOWN_GRAY).astype(np.uint8)[index]
        alpha = np.where(_KNOWN_TABLE, 255, 0).astype(np.uint8)[index]
    else:
        gray = np.where(_KNOWN_TABLE, _INT8_VALUES, RAW_UNKNOWN_PIXEL).astype(np.uint8)[index]
    return RasterImage(
        gray=flip_rows(gray),
        alpha=None if alpha is None else flip_rows(alpha),
        mode=name,
    )


def occupancy_lut(
    mode: str, negate: int, occupied_thresh: float, free_thresh: float
) -> NDArray[np.int8]:
    """The occupancy value (-1, 0..100) of each grey level 0..255, by Nav2 main's rules.

    Alpha is not part of it: in ``trinary`` and ``scale`` a pixel with alpha below 255 is
    -1 whatever its grey (see :func:`pixels_to_occupancy`).
    """
    levels = np.arange(256, dtype=np.int16)
    if normalize_mode(mode) == "raw":
        return np.where(levels <= 100, levels, -1).astype(np.int8)
    normalized = levels.astype(np.float64) / 255.0
    occ = normalized if negate else 1.0 - normalized
    values = np.full(levels.shape, -1, dtype=np.int16)
    if mode == "scale":
        between = (occ > free_thresh) & (occ < occupied_thresh)
        span = occupied_thresh - free_thresh
        if between.any() and span > 0:
            scaled = np.floor((occ[between] - free_thresh) / span * 100.0 + 0.5)
            values[between] = scaled.astype(np.int16)
    values[occ >= occupied_thresh] = 100
    values[occ <= free_thresh] = 0
    return values.astype(np.int8)


def pixels_to_occupancy(
    gray: NDArray[np.uint8],
    alpha: NDArray[np.uint8] | None,
    lut: NDArray[np.int8],
    mode: str,
) -> NDArray[np.int8]:
    """Occupancy of image pixels by ``lut`` (:func:`occupancy_lut`), in the same row order.

    In ``trinary`` and ``scale`` a pixel whose alpha is below 255 is -1; ``raw`` ignores
    alpha. The caller flips rows (:func:`flip_rows`) when it needs grid order.
    """
    values = lut[np.asarray(gray, dtype=np.uint8)]
    if alpha is not None and normalize_mode(mode) != "raw":
        values[np.asarray(alpha) < 255] = -1
    return values
