"""Pictures of a map, for ``gridmap render``: pure functions returning numpy arrays.

:func:`render_map` draws a :class:`~gridmap_cli.core.records.GridMap` north up (the grid's
highest row at the top, through :func:`~gridmap_cli.maps.raster.flip_rows`):

* style ``trinary``: the map_saver look: free 254, occupied 0, unknown 205 (saver
  thresholds, default 0.65 / 0.25);
* style ``probability``: grey ``(1 - p) · 255`` with ``p = value / 100`` (white free,
  black occupied); unknown cells in :data:`UNKNOWN_COLOR` (or grey 205 when ``color`` is
  false, which a reader must then tell apart from ``p ≈ 0.2`` by context).

Options: integer upscaling (nearest neighbour, ``scale`` pixels per cell), a trajectory
polyline on top (start marked by a filled circle, end by a square), and a scale bar of a
round length (1, 2 or 5 × 10^k m) at the bottom left, labelled when pillow has a font.

The result is ``uint8`` ``(H, W)`` (grey) or ``(H, W, 3)`` (RGB, when colour is used).
:func:`save_picture` writes PNG or PGM by suffix; PGM holds grey only, so an RGB picture is
refused for ``.pgm``: render with ``color=False`` (trajectory in black) for PGM output.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from PIL import Image, ImageDraw, ImageFont

from gridmap_cli.atomic import write_file_atomic
from gridmap_cli.core.geometry import floor_index
from gridmap_cli.core.records import GridMap, Pose2D
from gridmap_cli.errors import ParameterError
from gridmap_cli.maps.conventions import RENDER_STYLES, UNKNOWN_PIXEL
from gridmap_cli.maps.images import encode_pgm_gray
from gridmap_cli.maps.png import encode_png
from gridmap_cli.maps.raster import (
    DEFAULT_FREE_THRESH,
    DEFAULT_OCCUPIED_THRESH,
    flip_rows,
    known_cells,
    rasterize,
    scale_levels,
)

UNKNOWN_COLOR = (160, 190, 220)
"""Unknown cells in the colour ``probability`` style: a light blue no grey level matches."""
TRAJECTORY_COLOR = (220, 20, 60)
START_COLOR = (0, 160, 0)
END_COLOR = (0, 70, 220)
LOOP_COLOR = (255, 140, 0)
"""Loop closures: a line between the two places a corrected build tied together."""
PICTURE_SUFFIXES: tuple[str, ...] = (".png", ".pgm")
_PIXEL_LIMIT = 1 << 22
MAX_PICTURE_PIXELS = 1 << 30  # 1 G pixels: 3 GiB as RGB, already more than is sensible


def _xy(item: Any) -> tuple[float, float]:
    """Accept a Pose2D, a ``(stamp_ns, Pose2D)`` pair, or an ``(x, y)`` pair."""
    if isinstance(item, Pose2D):
        item = (item.x, item.y)
    elif isinstance(item, tuple) and len(item) == 2 and isinstance(item[1], Pose2D):
        item = (item[1].x, item[1].y)
    try:
        x, y = item
        point = float(x), float(y)
    except (TypeError, ValueError):
        raise ParameterError(
            f"a trajectory point must be a Pose2D, (stamp_ns, Pose2D) or (x, y), got {item!r}"
        ) from None
    if not (math.isfinite(point[0]) and math.isfinite(point[1])):
        raise ParameterError(f"a trajectory point must be finite, got {item!r}")
    return point


def world_to_pixel(map_: GridMap, x: float, y: float, scale: int = 1) -> tuple[int, int]:
    """Return the ``(column, row)`` picture pixel (row 0 = top) holding world ``(x, y)``.

    At ``scale`` 1 it is the pixel of the cell :meth:`GridMap.world_to_cell` finds, with the
    row flipped; at higher scales, the sub-pixel of that cell's block. May lie outside.
    """
    col_f, row_f = map_.geometry.lattice_point(x, y)  # cell units from the map's origin
    return floor_index(col_f * scale), map_.height * scale - 1 - floor_index(row_f * scale)


def choose_scale_bar_length(max_length_m: float) -> float:
    """Return the largest 1, 2 or 5 × 10^k metres that is <= ``max_length_m`` (> 0)."""
    if not (math.isfinite(max_length_m) and max_length_m > 0):
        raise ParameterError(f"a scale bar needs a positive length, got {max_length_m}")
    exponent = math.floor(math.log10(max_length_m))
    for mantissa in (5.0, 2.0, 1.0):
        length = mantissa * 10.0**exponent
        if length <= max_length_m * (1 + 1e-12):
            return float(f"{length:.12g}")
    return float(f"{10.0 ** (exponent - 1) * 5:.12g}")


def _format_length(length_m: float) -> str:
    if length_m >= 1000:
        return f"{length_m / 1000:g} km"
    if length_m >= 1:
        return f"{length_m:g} m"
    if length_m >= 0.01:
        return f"{length_m * 100:g} cm"
    return f"{length_m * 1000:g} mm"


def _base_picture(
    map_: GridMap, style: str, color: bool, occupied_thresh: float, free_thresh: float
) -> NDArray[np.uint8]:
    if style == "trinary":
        return rasterize(map_.occupancy, "trinary", occupied_thresh, free_thresh).gray
    unknown = flip_rows(~known_cells(map_.occupancy))
    gray = flip_rows(scale_levels(map_.occupancy))
    gray[unknown] = UNKNOWN_PIXEL
    if not color:
        return gray
    rgb = np.repeat(gray[:, :, None], 3, axis=2)
    rgb[unknown] = UNKNOWN_COLOR
    return rgb


def render_map(
    map: GridMap,
    *,
    style: str = "trinary",
    scale: int = 1,
    trajectory: Iterable[Any] | None = None,
    scale_bar: bool = False,
    color: bool = True,
    occupied_thresh: float = DEFAULT_OCCUPIED_THRESH,
    free_thresh: float = DEFAULT_FREE_THRESH,
    line_width: int | None = None,
    loops: Iterable[tuple[tuple[float, float], tuple[float, float]]] | None = None,
) -> NDArray[np.uint8]:
    """Draw ``map`` as a picture, north up.

    Args:
        map: the map.
        style: ``trinary`` or ``probability``.
        scale: pixels per cell (integer >= 1, nearest-neighbour upscaling).
        trajectory: poses to draw as a polyline: Pose2D, ``(stamp_ns, Pose2D)`` or
            ``(x, y)`` items in world metres. The first is marked with a filled circle,
            the last with a square.
        scale_bar: draw a scale bar (bottom left) of a round length, about a quarter of
            the picture's width at most.
        color: allow colour (trajectory, markers, unknown in ``probability``); when false
            the picture is grey and everything drawn on top is black.
        occupied_thresh: saver occupied threshold for the ``trinary`` style.
        free_thresh: saver free threshold for the ``trinary`` style.
        line_width: trajectory width in pixels (default: about half a cell, at least 1).
        loops: loop closures to draw, each a line between two ``(x, y)`` world points
            (orange, drawn over the trajectory, the width of its line).

    Returns:
        ``uint8`` ``(H, W)`` when grey, ``(H, W, 3)`` when colour is used
        (``color`` and either a trajectory or the ``probability`` style).

    Raises:
        ParameterError: unknown style, a scale below 1, bad thresholds or trajectory items.
    """
    name = str(style).strip().lower()
    if name not in RENDER_STYLES:
        raise ParameterError(
            f"unknown render style {style!r}: expected one of {', '.join(RENDER_STYLES)}"
        )
    if isinstance(scale, bool) or int(scale) != scale or scale < 1:
        raise ParameterError(f"the upscaling factor must be an integer >= 1, got {scale!r}")
    scale = int(scale)
    area = map.width * map.height * scale * scale
    if area > MAX_PICTURE_PIXELS:
        raise ParameterError(
            f"a {map.width} x {map.height} map at --scale {scale} is {area:,} pixels, more "
            f"than the {MAX_PICTURE_PIXELS:,} a picture may have; use a smaller --scale"
        )
    points = [_xy(item) for item in trajectory] if trajectory is not None else []
    links = [(_xy(a), _xy(b)) for a, b in loops] if loops is not None else []

    picture = _base_picture(map, name, color, occupied_thresh, free_thresh)
    if color and (points or links) and picture.ndim == 2:
        picture = np.repeat(picture[:, :, None], 3, axis=2)
    if scale > 1:
        picture = np.repeat(np.repeat(picture, scale, axis=0), scale, axis=1)
    if not points and not links and not scale_bar:
        return np.ascontiguousarray(picture)

    image = Image.fromarray(np.ascontiguousarray(picture))
    draw = ImageDraw.Draw(image)
    rgb = picture.ndim == 3

    def ink(colour: tuple[int, int, int]) -> Any:
        return colour if rgb else 0

    def pixel(x: float, y: float) -> tuple[int, int]:
        # far-away points are pulled in (pillow draws with C ints); lines stay the same
        # within the picture unless a point is millions of pixels away
        px, py = world_to_pixel(map, x, y, scale)
        return (min(max(px, -_PIXEL_LIMIT), _PIXEL_LIMIT),
                min(max(py, -_PIXEL_LIMIT), _PIXEL_LIMIT))

    width = line_width if line_width is not None else max(1, round(scale / 2))
    if points:
        path = [pixel(x, y) for x, y in points]
        if len(path) > 1:
            draw.line(path, fill=ink(TRAJECTORY_COLOR), width=width)
        radius = max(2, scale, width + 1)
        sx, sy = path[0]
        ex, ey = path[-1]
        draw.rectangle(
            (ex - radius, ey - radius, ex + radius, ey + radius),
            fill=ink(END_COLOR) if rgb else None,
            outline=ink(END_COLOR),
        )
        draw.ellipse((sx - radius, sy - radius, sx + radius, sy + radius), fill=ink(START_COLOR))
    for a, b in links:
        draw.line([pixel(*a), pixel(*b)], fill=ink(LOOP_COLOR), width=width)

    if scale_bar:
        draw_scale_bar(draw, image.size, map.resolution / scale, rgb)
    return np.asarray(image, dtype=np.uint8).copy()


def draw_scale_bar(
    draw: ImageDraw.ImageDraw, size: tuple[int, int], m_per_px: float, rgb: bool
) -> None:
    """Draw a scale bar of a round length at the bottom left of a ``size`` picture.

    At most a quarter of the width, labelled when pillow has a font; black on a white
    border (``rgb`` says whether the picture is colour). Nothing on a tiny picture.
    """
    width, height = size
    if width < 16 or height < 8:
        return  # no room for a readable bar
    length_m = choose_scale_bar_length(width * m_per_px / 4)
    length_px = max(1, round(length_m / m_per_px))
    margin = max(3, width // 50)
    bar_h = max(2, height // 100)
    x0, y1 = margin, height - margin
    black, white = ((0, 0, 0), (255, 255, 255)) if rgb else (0, 255)
    draw.rectangle((x0 - 1, y1 - bar_h - 1, x0 + length_px, y1 + 1), fill=white)
    draw.rectangle((x0, y1 - bar_h, x0 + length_px - 1, y1), fill=black)
    try:
        font = ImageFont.load_default()
    except OSError:
        return
    label = _format_length(length_m)
    try:
        _, _, _, bottom = draw.textbbox((0, 0), label, font=font)
        ty = y1 - bar_h - 3 - bottom
        if ty >= 0:
            draw.text((x0, ty), label, fill=black, font=font, stroke_width=1, stroke_fill=white)
    except (OSError, ValueError, TypeError):
        return


def save_picture(picture: NDArray[np.uint8], path: str | Path) -> Path:
    """Write a picture from :func:`render_map` as PNG or PGM, chosen by the suffix.

    Raises:
        ParameterError: another suffix, or a colour picture for ``.pgm`` (PGM is grey only:
            render with ``color=False``).
        OutputError: the file could not be written (atomically: no partial file is left).
    """
    target = Path(path)
    suffix = target.suffix.lower()
    array = np.asarray(picture)
    if suffix == ".png":
        data = encode_png(array)
    elif suffix == ".pgm":
        if array.ndim != 2:
            raise ParameterError(
                f"{target}: PGM holds grey pictures only: render with color=False, or save as .png"
            )
        data = encode_pgm_gray(array.astype(np.uint8))
    else:
        raise ParameterError(
            f"{target}: cannot tell the picture format from {target.suffix!r}: "
            f"use one of {', '.join(PICTURE_SUFFIXES)}"
        )
    return write_file_atomic(target, data)


def picture_wants_color(path: str | Path) -> bool:
    """Whether a picture saved at ``path`` can hold colour (PNG yes, PGM no)."""
    return Path(path).suffix.lower() != ".pgm"
