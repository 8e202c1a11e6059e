"""Classifying occupancy values as free, occupied or unknown, and a map's summary numbers.

:func:`classify` and :func:`map_stats` read a 0..100 value ``v`` as the probability
``v / 100`` and apply the same non-strict rule with the map's YAML thresholds: occupied
if ``v / 100 >= occupied_thresh``, free if ``0 <= v / 100 <= free_thresh``, else unknown
(-1 is always unknown). That is what a Nav2 loader would make of the cell, so ``query``
and ``info`` agree with ``map_server``. :data:`SEED_THRESHOLDS` offers the seed
module's rule of thumb (``> 80`` occupied, ``< 20`` free).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.records import GridMap
from gridmap_cli.json_numbers import along, area
from gridmap_cli.maps.descriptor import TRINARY_FREE_THRESH, TRINARY_OCCUPIED_THRESH
from gridmap_cli.maps.raster import value_index

CellClass = Literal["free", "occupied", "unknown"]


@dataclass(frozen=True)
class Thresholds:
    """How a 0..100 occupancy value is classified.

    Attributes:
        occupied: probability at or above which (above, when ``strict``) a cell is occupied.
        free: probability at or below which (below, when ``strict``) a cell is free.
        strict: use ``>``/``<`` (ROS 1 / Humble style) instead of ``>=``/``<=`` (Nav2 main).
    """

    occupied: float = TRINARY_OCCUPIED_THRESH
    free: float = TRINARY_FREE_THRESH
    strict: bool = False


DEFAULT_THRESHOLDS = Thresholds()
"""The thresholds gridmap writes into trinary YAMLs."""
SEED_THRESHOLDS = Thresholds(0.80, 0.20, strict=True)
"""The seed module's rule of thumb: ``> 80`` obstacle, ``< 20`` free."""


_STRIP_CELLS = 1 << 20
"""Cells handled at a time: temporaries stay a few MB, whatever the map's size."""


def _class_table(thresholds: Thresholds) -> NDArray[np.int8]:
    """Class (0, 100, -1) of every int8 value, indexed by the value's byte (-1 is 255)."""
    values = np.arange(256, dtype=np.int16)
    values[values > 127] -= 256
    prob = values.astype(np.float64) / 100.0
    if thresholds.strict:
        occupied, free = prob > thresholds.occupied, prob < thresholds.free
    else:
        occupied, free = prob >= thresholds.occupied, prob <= thresholds.free
    known = (values >= 0) & (values <= 100)
    table = np.full(256, -1, dtype=np.int8)
    table[known & occupied] = 100
    table[known & free] = 0  # free wins, as in Nav2 main
    return table


def _row_strips(shape: tuple[int, ...]) -> range:
    width = shape[1] if len(shape) > 1 and shape[1] else 1
    return range(0, shape[0], max(1, _STRIP_CELLS // width))


def classify_array(
    occupancy: NDArray[np.integer], thresholds: Thresholds = DEFAULT_THRESHOLDS
) -> NDArray[np.int8]:
    """Classify every cell: 0 free, 100 occupied, -1 unknown (see :func:`classify`)."""
    return _class_table(thresholds)[value_index(occupancy)]


def classify(value: int, thresholds: Thresholds = DEFAULT_THRESHOLDS) -> CellClass:
    """Return ``"free"``, ``"occupied"`` or ``"unknown"`` for one occupancy value.

    ``v`` in 0..100 is read as probability ``v / 100``: occupied if ``>= occupied``, free
    if ``<= free`` (``>``/``<`` with ``strict``); -1 (and anything outside 0..100) is
    unknown. Pass a map's :attr:`LoadedMap.thresholds` to agree with how Nav2 loads it.
    """
    result = int(classify_array(np.array([[int(value)]]), thresholds)[0, 0])
    return "occupied" if result == 100 else "free" if result == 0 else "unknown"


@dataclass(frozen=True)
class MapStats:
    """Summary numbers of a map, for ``info``.

    Attributes:
        width: cells along x.
        height: cells along y.
        cells: width × height.
        resolution: metres per cell.
        origin: world ``(x, y)`` of the lower-left corner.
        extent_m: ``(width × resolution, height × resolution)``.
        bounds: ``(x_min, y_min, x_max, y_max)`` in metres.
        free_cells: cells classified free.
        occupied_cells: cells classified occupied.
        unknown_cells: the rest (-1 and values between the thresholds).
        free_area_m2: free cells × resolution².
        occupied_area_m2: occupied cells × resolution².
        unknown_area_m2: unknown cells × resolution².
        thresholds: the classification used.
    """

    width: int
    height: int
    cells: int
    resolution: float
    origin: tuple[float, float]
    extent_m: tuple[float, float]
    bounds: tuple[float, float, float, float]
    free_cells: int
    occupied_cells: int
    unknown_cells: int
    free_area_m2: float
    occupied_area_m2: float
    unknown_area_m2: float
    thresholds: Thresholds

    def as_dict(self) -> dict[str, object]:
        """The numbers as a JSON-ready dict."""
        return {
            "width": self.width,
            "height": self.height,
            "cells": self.cells,
            "resolution": self.resolution,
            "origin": list(self.origin),
            "extent_m": list(self.extent_m),
            "bounds": list(self.bounds),
            "free_cells": self.free_cells,
            "occupied_cells": self.occupied_cells,
            "unknown_cells": self.unknown_cells,
            "free_area_m2": self.free_area_m2,
            "occupied_area_m2": self.occupied_area_m2,
            "unknown_area_m2": self.unknown_area_m2,
            "occupied_thresh": self.thresholds.occupied,
            "free_thresh": self.thresholds.free,
        }


def map_stats(map: GridMap, thresholds: Thresholds = DEFAULT_THRESHOLDS) -> MapStats:
    """Size, extent and free/occupied/unknown counts and areas of ``map``.

    Cells are classified by :func:`classify_array` with ``thresholds`` (pass
    :attr:`LoadedMap.thresholds` to use the map's YAML).
    """
    grid = value_index(map.occupancy)
    counts = np.zeros(256, dtype=np.int64)
    strips = _row_strips(grid.shape)
    for top in strips:
        counts += np.bincount(grid[top : top + strips.step].ravel(), minlength=256)
    table = _class_table(thresholds)
    free = int(counts[table == 0].sum())
    occupied = int(counts[table == 100].sum())
    unknown = int(grid.size) - free - occupied
    # In decimal, from the numbers as written: 212 x 0.05 m is 10.6, not 10.600000000000001.
    res, x0, y0 = (float(v) for v in (map.resolution, *map.origin))
    extent = (along(0.0, map.width, res), along(0.0, map.height, res))
    x1, y1 = along(x0, map.width, res), along(y0, map.height, res)
    return MapStats(
        width=map.width,
        height=map.height,
        cells=map.width * map.height,
        resolution=res,
        origin=(x0, y0),
        extent_m=extent,
        bounds=(x0, y0, x1, y1),
        free_cells=free,
        occupied_cells=occupied,
        unknown_cells=unknown,
        free_area_m2=area(free, res),
        occupied_area_m2=area(occupied, res),
        unknown_area_m2=area(unknown, res),
        thresholds=thresholds,
    )


def cell_at(map: GridMap, x: float, y: float) -> tuple[int, int, int | None]:
    """Return ``(col, row, value)`` of the cell holding world ``(x, y)``; value None outside."""
    if not (math.isfinite(x) and math.isfinite(y)):
        return 0, 0, None
    col, row = map.world_to_cell(x, y)
    if not map.contains(col, row):
        return col, row, None
    return col, row, int(map.occupancy[row, col])
