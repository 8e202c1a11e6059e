"""The picture of a :class:`~gridmap_cli.maps.diff.MapDiff`, for people.

North up, on the new map's cells: the new map drawn trinary and dimmed (free white,
occupied mid grey, unknown light grey), newly observed cells tinted, the cells of the
changed regions in solid colour (:data:`APPEARED_COLOR`, :data:`VANISHED_COLOR`: the
Okabe-Ito vermilion and blue, told apart with any colour vision) with a frame around
each region so that small ones are found on a large map, the scale bar of
``gridmap render``, and a legend in a strip below the map.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from PIL import Image, ImageDraw, ImageFont

from gridmap_cli.errors import ParameterError
from gridmap_cli.maps.diff import ChangeKind, MapDiff
from gridmap_cli.maps.raster import flip_rows
from gridmap_cli.maps.rendering import MAX_PICTURE_PIXELS, draw_scale_bar, render_map

Colour = tuple[int, int, int]
APPEARED_COLOR: Colour = (213, 94, 0)
VANISHED_COLOR: Colour = (0, 114, 178)
NEWLY_OBSERVED_COLOR: Colour = (240, 228, 66)
NEWLY_OBSERVED_TINT = 0.35
"""How much of :data:`NEWLY_OBSERVED_COLOR` is mixed into a newly observed cell."""
DIM = 0.45
"""Dimmed grey = 255 - DIM * (255 - grey): occupied 0 becomes 140, unknown 205 becomes 232."""
AUTO_WIDTH_PX = 800
"""The automatic scale draws at least this many pixels across (up to :data:`MAX_AUTO_SCALE`)."""
MAX_AUTO_SCALE = 8
NEW_MAP_SWATCH: Colour = (140, 140, 140)
LEGEND = (
    (NEW_MAP_SWATCH, "new map (dimmed)"),
    (APPEARED_COLOR, "obstacle appeared"),
    (VANISHED_COLOR, "obstacle vanished"),
    (NEWLY_OBSERVED_COLOR, "newly observed"),
)


def auto_scale(width_cells: int) -> int:
    """Pixels per cell so that a picture is about :data:`AUTO_WIDTH_PX` wide or more."""
    return max(1, min(MAX_AUTO_SCALE, math.ceil(AUTO_WIDTH_PX / max(1, width_cells))))


def render_diff(
    diff: MapDiff,
    *,
    occupied_thresh: float,
    free_thresh: float,
    scale: int | None = None,
    scale_bar: bool = True,
) -> NDArray[np.uint8]:
    """Draw ``diff`` as an RGB picture ``(H, W, 3)``.

    Args:
        diff: the comparison.
        occupied_thresh: the new map's occupied threshold (its trinary drawing).
        free_thresh: the new map's free threshold.
        scale: pixels per cell; default :func:`auto_scale`.
        scale_bar: draw the scale bar (off for a map without real resolution).

    Raises:
        ParameterError: a scale below 1 or a picture over the renderer's pixel limit.
    """
    new = diff.new
    scale = auto_scale(new.width) if scale is None else scale
    if isinstance(scale, bool) or int(scale) != scale or scale < 1:
        raise ParameterError(f"the upscaling factor must be an integer >= 1, got {scale!r}")
    pixels = new.width * new.height * scale * scale
    if pixels > MAX_PICTURE_PIXELS:
        raise ParameterError(
            f"a {new.width} x {new.height} map at --scale {scale} is {pixels:,} pixels, more "
            f"than the {MAX_PICTURE_PIXELS:,} a picture may have; use a smaller --scale"
        )
    gray = render_map(
        new, style="trinary", occupied_thresh=occupied_thresh, free_thresh=free_thresh
    )
    # every grey level's dimmed colour, and its colour when newly observed: a lookup, not
    # float arithmetic over every pixel of a large map
    levels = 255.0 - DIM * (255.0 - np.arange(256, dtype=np.float64))
    dimmed = np.repeat(levels[:, None], 3, axis=1)
    tinted = (1 - NEWLY_OBSERVED_TINT) * dimmed + NEWLY_OBSERVED_TINT * np.asarray(
        NEWLY_OBSERVED_COLOR, dtype=np.float64
    )
    dimmed_lut, tinted_lut = np.rint(dimmed).astype(np.uint8), np.rint(tinted).astype(np.uint8)
    picture = np.empty((*gray.shape, 3), dtype=np.uint8)
    for channel in range(3):  # one 1-D lookup per channel: the fastest way numpy has
        picture[..., channel] = dimmed_lut[:, channel][gray]
    newly = flip_rows(diff.newly_observed)
    picture[newly] = tinted_lut[gray[newly]]
    kinds: tuple[tuple[ChangeKind, Colour], ...] = (
        ("appeared", APPEARED_COLOR), ("vanished", VANISHED_COLOR)
    )
    for kind, colour in kinds:
        picture[flip_rows(diff.region_cells[kind])] = colour
    if scale > 1:
        picture = np.repeat(np.repeat(picture, scale, axis=0), scale, axis=1)

    image = Image.fromarray(np.ascontiguousarray(picture))
    draw = ImageDraw.Draw(image)
    pad = 2 + scale
    for region in diff.regions:
        c0, r0, c1, r1 = region.cell_bounds
        top, bottom = (new.height - 1 - r1) * scale, (new.height - r0) * scale - 1
        colour = APPEARED_COLOR if region.kind == "appeared" else VANISHED_COLOR
        draw.rectangle(
            (c0 * scale - pad, top - pad, (c1 + 1) * scale - 1 + pad, bottom + pad),
            outline=colour,
            width=max(1, scale // 2),
        )
    if scale_bar:
        draw_scale_bar(draw, image.size, new.resolution / scale, rgb=True)
    return np.asarray(_with_legend(image), dtype=np.uint8).copy()


def _font(size: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # pillow < 10.1: the fixed bitmap font
        return ImageFont.load_default()


def _with_legend(image: Image.Image) -> Image.Image:
    """``image`` above a white strip with the legend, wrapped to the picture's width."""
    font = _font(max(11, image.width // 90))
    probe = ImageDraw.Draw(image)
    line_h = max(int(probe.textbbox((0, 0), "Ag", font=font)[3]), 8)
    box, gap, margin = line_h, line_h // 2 + 2, line_h // 2 + 2
    entries = [
        (colour, text, box + 4 + probe.textlength(text, font=font)) for colour, text in LEGEND
    ]
    width = max(image.width, int(max(w for _c, _t, w in entries)) + 2 * margin)
    lines: list[list[tuple[Colour, str, float]]] = [[]]
    used: float = margin
    for entry in entries:
        if lines[-1] and used + entry[2] > width - margin:
            lines.append([])
            used = margin
        lines[-1].append(entry)
        used += entry[2] + 2 * gap
    strip = len(lines) * (line_h + gap) + gap
    out = Image.new("RGB", (width, image.height + strip), (255, 255, 255))
    out.paste(image, (0, 0))
    draw = ImageDraw.Draw(out)
    y = image.height + gap
    for line in lines:
        x = margin
        for colour, text, entry_w in line:
            draw.rectangle((x, y, x + box - 1, y + box - 1), fill=colour, outline=(0, 0, 0))
            draw.text((x + box + 4, y), text, fill=(0, 0, 0), font=font)
            x += int(entry_w) + 2 * gap
        y += line_h + gap
    return out
