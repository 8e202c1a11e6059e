"""Occupancy values to 8-bit map pixels, exactly as Nav2's ``map_saver`` writes them.

Three modes (``nav2_map_server/src/map_io.cpp::tryWriteMapToFile``), with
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

Row order: the grid's row 0 is the lowest y (``nav_msgs/OccupancyGrid``), the image's row
0 is the top. :func:`flip_rows` is the one place that converts between the two; every
writer, the map loader and the renderer go through it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.errors import ParameterError

MODES: tuple[str, ...] = ("trinary", "scale", "raw")
"""The map modes of map_server / Nav2, in the lower case both accept."""

DEFAULT_OCCUPIED_THRESH = 0.65
"""map_saver's default occupied threshold (``occupied_thresh_default``)."""
DEFAULT_FREE_THRESH = 0.25
"""map_saver's default free threshold (``free_thresh_default``)."""

FREE_PIXEL = 254
OCCUPIED_PIXEL = 0
UNKNOWN_PIXEL = 205
RAW_UNKNOWN_PIXEL = 255
SCALE_UNKNOWN_GRAY = 128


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


def flip_rows(array: NDArray[np.generic]) -> NDArray[np.generic]:
    """Convert between grid row order (row 0 = lowest y) and image row order (row 0 = top).

    The flip is its own inverse; this is the only place in gridmap that does it (writers,
    the map loader and the renderer all call it). Returns a contiguous copy.
    """
    return np.ascontiguousarray(array[::-1])


def _check_occupancy(occupancy: NDArray[np.integer]) -> NDArray[np.int16]:
    grid = np.asarray(occupancy)
    if grid.ndim != 2:
        raise ParameterError(f"an occupancy grid must be 2-D, got shape {grid.shape}")
    if grid.shape[0] == 0 or grid.shape[1] == 0:
        raise ParameterError(f"an occupancy grid must not be empty, got shape {grid.shape}")
    if not np.issubdtype(grid.dtype, np.integer):
        raise ParameterError(f"an occupancy grid must hold integers, got {grid.dtype}")
    return grid.astype(np.int16)


def trinary_values(
    occupancy: NDArray[np.integer],
    occupied_thresh: float = DEFAULT_OCCUPIED_THRESH,
    free_thresh: float = DEFAULT_FREE_THRESH,
) -> NDArray[np.uint8]:
    """Return trinary pixel values (254/0/205) in **grid** row order (no flip)."""
    occ, free = validate_thresholds(occupied_thresh, free_thresh)
    grid = _check_occupancy(occupancy)
    free_int = int(np.rint(free * 100.0))
    occ_int = int(np.rint(occ * 100.0))
    known = (grid >= 0) & (grid <= 100)
    out = np.full(grid.shape, UNKNOWN_PIXEL, dtype=np.uint8)
    out[known & (grid >= occ_int)] = OCCUPIED_PIXEL
    out[known & (grid <= free_int)] = FREE_PIXEL  # Nav2 tests free first: free wins
    return out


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
    grid = _check_occupancy(occupancy)
    known = (grid >= 0) & (grid <= 100)
    alpha: NDArray[np.uint8] | None = None
    if name == "trinary":
        gray = trinary_values(grid, occupied_thresh, free_thresh)
    elif name == "scale":
        # round half up, as GraphicsMagick's quantum scaling does for these positive values
        levels = np.floor((100 - np.clip(grid, 0, 100)) * 255.0 / 100.0 + 0.5).astype(np.uint8)
        gray = np.where(known, levels, SCALE_UNKNOWN_GRAY).astype(np.uint8)
        alpha = np.where(known, 255, 0).astype(np.uint8)
    else:
        gray = np.where(known, grid, RAW_UNKNOWN_PIXEL).astype(np.uint8)
    return RasterImage(
        gray=flip_rows(gray),
        alpha=None if alpha is None else flip_rows(alpha),
        mode=name,
    )
