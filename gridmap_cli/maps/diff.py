"""What changed between two maps of the same place, for ``gridmap diff``.

Both maps must share the resolution and the cell lattice (their origins a whole number of
cells apart, see :mod:`~gridmap_cli.maps.lattice`, and the same origin yaw); their extents
may differ. The comparison runs in the NEW map's frame: a cell of the old map outside the
new one cannot have changed in a way the new map saw. Each map's cells are classified
free, occupied or unknown by that map's own thresholds
(:func:`~gridmap_cli.maps.classify.classify_array`), and cells are compared only where both
maps observed them.

The change rule (why: two builds of an unchanged building disagree on single cells along
every wall, where range noise moves a wall's edge by a cell; those must not read as
changes, while a new wall one cell thick or a moved pallet must):

1. a cell **appeared** when the old map saw it free, the new map sees it occupied, and the
   old map had no obstacle within one cell of it (8-neighbourhood); a cell **vanished**
   when the old map saw it occupied, the new map sees it free, and the new map has no
   obstacle within one cell of it. A wall whose edge shifted by one cell is neither.
2. of these, cells with no appeared (vanished) neighbour are dropped as isolated
   flicker; the counts of appeared and vanished cells are taken after this step.
3. **regions** are the 8-connected components of the appeared cells and, apart, of the
   vanished cells, joined across gaps of up to :data:`BRIDGE_CELLS` x 2 cells (a face
   seen only at grazing angles has holes: a pallet stays one region), kept when their own
   cells cover at least the minimum area (default :data:`DEFAULT_MIN_CELLS` cells);
   they are listed largest first.

A cell is **newly observed** when the new map observed it (free or occupied) and the old
one did not (unknown, or outside the old map).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.records import GridMap
from gridmap_cli.errors import InputError, ParameterError
from gridmap_cli.json_numbers import along, area
from gridmap_cli.maps.classify import classify_array
from gridmap_cli.maps.lattice import RESOLUTION_TOLERANCE, lattice_offset
from gridmap_cli.maps.loading import LoadedMap
from gridmap_cli.maps.regions import BoolArray, dilate, drop_isolated, label_regions

DEFAULT_MIN_CELLS = 4
"""Default minimum region area, in cells of the maps' resolution."""
BRIDGE_CELLS = 1
"""Regions are joined across gaps of up to twice this many cells."""
ChangeKind = Literal["appeared", "vanished"]
CHANGE_KINDS: tuple[ChangeKind, ...] = ("appeared", "vanished")


@dataclass(frozen=True)
class ChangeRegion:
    """One region where obstacles appeared or vanished.

    Attributes:
        kind: ``appeared`` or ``vanished``.
        cells: cells in the region.
        area_m2: its area (cells × resolution²).
        bounds: world ``(x_min, y_min, x_max, y_max)`` of its cells' outer edges, metres.
        cell_bounds: ``(col_min, row_min, col_max, row_max)`` in the new map, inclusive.
    """

    kind: ChangeKind
    cells: int
    area_m2: float
    bounds: tuple[float, float, float, float]
    cell_bounds: tuple[int, int, int, int]

    def as_dict(self) -> dict[str, object]:
        """The region as a JSON-ready dict."""
        return {
            "kind": self.kind,
            "cells": self.cells,
            "area_m2": self.area_m2,
            "bounds": list(self.bounds),
        }


@dataclass(frozen=True)
class MapDiff:
    """The changes from an old map to a new one, on the new map's cells.

    Attributes:
        new: the new map (the frame of every mask).
        offset_cells: ``(col, row)`` of the old map's cell (0, 0) in the new map.
        compared_cells: cells both maps observed.
        appeared: cells where an obstacle appeared (after the change rule).
        vanished: cells where an obstacle vanished (after the change rule).
        newly_observed: cells the new map observed and the old one did not.
        regions: the changed regions of at least ``min_area_m2``, largest first.
        region_cells: the cells of those regions, per kind (what the picture colours).
        min_area_m2: the minimum region area used.
        compared: the cells both maps observed (``compared_cells`` of them).
    """

    new: GridMap
    offset_cells: tuple[int, int]
    compared_cells: int
    appeared: BoolArray
    vanished: BoolArray
    newly_observed: BoolArray
    regions: tuple[ChangeRegion, ...]
    region_cells: dict[ChangeKind, BoolArray]
    min_area_m2: float
    compared: BoolArray | None = None

    @property
    def cell_area_m2(self) -> float:
        """Area of one cell."""
        return float(self.new.resolution) ** 2

    def summary(self) -> dict[str, object]:
        """Counts, areas and regions as a JSON-ready dict."""
        res = self.new.resolution

        def amount(mask: BoolArray) -> dict[str, object]:
            cells = int(np.count_nonzero(mask))
            return {"cells": cells, "area_m2": area(cells, res)}

        return {
            "resolution": float(self.new.resolution),
            "origin": [float(self.new.origin[0]), float(self.new.origin[1])],
            "old_offset_cells": list(self.offset_cells),
            "compared": {"cells": self.compared_cells, "area_m2": area(self.compared_cells, res)},
            "appeared": amount(self.appeared),
            "vanished": amount(self.vanished),
            "newly_observed": amount(self.newly_observed),
            "min_area_m2": self.min_area_m2,
            "regions": [region.as_dict() for region in self.regions],
        }


def _in_frame(
    classes: NDArray[np.int8], offset: tuple[int, int], shape: tuple[int, ...]
) -> NDArray[np.int8]:
    """``classes`` of the old map placed on the new map's cells (-1 where it has none)."""
    out = np.full(shape, -1, dtype=np.int8)
    dc, dr = offset
    h, w = classes.shape
    r0, r1 = max(dr, 0), min(dr + h, shape[0])
    c0, c1 = max(dc, 0), min(dc + w, shape[1])
    if r0 < r1 and c0 < c1:
        out[r0:r1, c0:c1] = classes[r0 - dr : r1 - dr, c0 - dc : c1 - dc]
    return out


def diff_maps(
    old: LoadedMap,
    new: LoadedMap,
    *,
    min_area_m2: float | None = None,
    names: tuple[str, str] = ("OLD", "NEW"),
) -> MapDiff:
    """Compare two loaded maps of the same place by the change rule of this module.

    Args:
        old: the earlier map.
        new: the later map (its cells are the frame of the result).
        min_area_m2: smallest region listed; default :data:`DEFAULT_MIN_CELLS` cells.
        names: how error messages name the two maps (their paths).

    Raises:
        InputError: the maps do not share resolution and lattice (nor the origin's yaw).
        ParameterError: a negative or non-finite minimum area.
    """
    offset = lattice_offset(old.map, new.map, names)
    if abs(float(old.yaw) - float(new.yaw)) > RESOLUTION_TOLERANCE:
        raise InputError(
            f"{names[0]}, {names[1]}: the origins' yaws differ ({old.yaw:g} and {new.yaw:g} "
            "rad): the maps' cells do not line up"
        )
    if min_area_m2 is None:
        min_area_m2 = area(DEFAULT_MIN_CELLS, new.map.resolution)
    if not (math.isfinite(min_area_m2) and min_area_m2 >= 0):
        raise ParameterError(f"the minimum area must be >= 0 m2, got {min_area_m2}")
    return compare_classes(
        _in_frame(
            classify_array(old.map.occupancy, old.thresholds), offset, new.map.occupancy.shape
        ),
        classify_array(new.map.occupancy, new.thresholds),
        new.map,
        offset,
        min_area_m2,
    )


def compare_classes(
    old: NDArray[np.int8],
    new: NDArray[np.int8],
    new_map: GridMap,
    offset: tuple[int, int] = (0, 0),
    min_area_m2: float = 0.0,
) -> MapDiff:
    """Apply the change rule to two classified grids on the same cells (0 / 100 / -1)."""
    old_free, old_occupied = old == 0, old == 100
    new_free, new_occupied = new == 0, new == 100
    appeared = drop_isolated(old_free & new_occupied & ~dilate(old_occupied))
    vanished = drop_isolated(old_occupied & new_free & ~dilate(new_occupied))
    old_known, new_known = old_free | old_occupied, new_free | new_occupied
    regions: list[ChangeRegion] = []
    region_cells: dict[ChangeKind, BoolArray] = {}
    for kind, mask in zip(CHANGE_KINDS, (appeared, vanished), strict=True):
        found, region_cells[kind] = _regions(kind, mask, new_map, min_area_m2)
        regions.extend(found)
    regions.sort(key=lambda r: (-r.cells, r.kind, r.cell_bounds[1], r.cell_bounds[0]))
    return MapDiff(
        new=new_map,
        offset_cells=offset,
        compared_cells=int(np.count_nonzero(old_known & new_known)),
        appeared=appeared,
        vanished=vanished,
        newly_observed=new_known & ~old_known,
        regions=tuple(regions),
        region_cells=region_cells,
        min_area_m2=float(min_area_m2),
        compared=old_known & new_known,
    )


def _regions(
    kind: ChangeKind, mask: BoolArray, map_: GridMap, min_area_m2: float
) -> tuple[list[ChangeRegion], BoolArray]:
    """The regions of ``mask`` of at least ``min_area_m2``, and their cells."""
    found = label_regions(mask, bridge=BRIDGE_CELLS)
    res = float(map_.resolution)
    x0, y0 = float(map_.origin[0]), float(map_.origin[1])
    # the same comparison as the listed area, with a hair of slack for the m² rounding
    big = np.flatnonzero(found.cells * res * res >= min_area_m2 * (1 - 1e-9))
    out = []
    for i in big:
        c0, r0 = int(found.col_min[i]), int(found.row_min[i])
        c1, r1 = int(found.col_max[i]), int(found.row_max[i])
        out.append(
            ChangeRegion(
                kind=kind,
                cells=int(found.cells[i]),
                area_m2=area(int(found.cells[i]), res),
                bounds=(along(x0, c0, res), along(y0, r0, res), along(x0, c1 + 1, res),
                        along(y0, r1 + 1, res)),
                cell_bounds=(c0, r0, c1, r1),
            )
        )
    return out, found.mask(big)
