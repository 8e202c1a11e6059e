"""Reading a map back, for ``query``, ``info`` and ``render``.

:func:`load_map` accepts

* a map_server / Nav2 **YAML** (``image`` PGM, PNG, BMP or anything else pillow opens,
  resolved against the YAML's folder; a leading ``~/`` is expanded in the YAML path, as
  Nav2 does, and also in the image path);
* a gridmap **.npy** (the int8 grid, row 0 = lowest y). Resolution, origin and thresholds
  come from the YAML with the same stem beside it (``lab.npy`` → ``lab.yaml``) when there
  is one; else resolution 1 m and origin (0, 0), and ``LoadedMap.georeferenced`` is false.
  The log-odds sidecar beside it (``PREFIX.logodds.npz``, or an older build's
  ``PREFIX.logodds.npy``) is loaded too.

Pixel rules: **Nav2 main** (``nav2_map_server/src/map_io.cpp`` since PR #5071, the loader
of Jazzy and Kilted). With ``g`` the 8-bit grey level (luminance for colour images) and
``p = g / 255``, ``occ = p`` if ``negate`` else ``1 - p``:

* ``trinary``: ``occ >= occupied_thresh`` → 100, ``occ <= free_thresh`` → 0 (free wins
  when both hold), else -1;
* ``scale``: the same, and ``round((occ - free) / (occupied - free) * 100)`` strictly
  between the thresholds;
* trinary and scale: a pixel whose alpha is below 255 is -1;
* ``raw``: the value is ``g`` if ``g <= 100``, else -1 (``negate`` is ignored).

Colour images are reduced to grey with pillow's ITU-R 601-2 luma (``convert("L")``), the
same Rec. 601 weights as GraphicsMagick's ``GrayscaleType`` up to rounding; 16-bit images
are scaled to 8 bits.

The non-strict inequalities differ from ROS 1 and Humble (strict) only for a grey level
that lands exactly on a threshold; ``205`` with ``free_thresh: 0.196`` is unknown under
both (0.19608 > 0.196), and the ROS 1 spectrum counts (90/26/140 at 0.65/0.1) come out
the same. Differences from ROS 1 that do matter: ROS 1 averages alpha into the grey in
trinary mode, and its raw mode keeps 101..255 (wrapped to negative int8).

:func:`classify` and :func:`map_stats` read a 0..100 value ``v`` as the probability
``v / 100`` and apply the same non-strict rule with the map's YAML thresholds: occupied
if ``v / 100 >= occupied_thresh``, free if ``0 <= v / 100 <= free_thresh``, else unknown
(-1 is always unknown). That is what a Nav2 loader would make of the cell, so ``query``
and ``info`` agree with ``map_server``. :data:`SEED_THRESHOLDS` offers the older
rule of thumb (``> 80`` occupied, ``< 20`` free).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.records import GridMap
from gridmap_cli.errors import FormatError, InputError
from gridmap_cli.maps.descriptor import MapDescriptor, expand_home, parse_map_yaml
from gridmap_cli.maps.images import read_image
from gridmap_cli.maps.npy import LEGACY_LOGODDS_SUFFIX, LOGODDS_SUFFIX, read_sidecar
from gridmap_cli.maps.raster import flip_rows

TRAJECTORY_SUFFIX = ".trajectory.csv"
CellClass = Literal["free", "occupied", "unknown"]


@dataclass(frozen=True)
class Thresholds:
    """How a 0..100 occupancy value is classified.

    Attributes:
        occupied: probability at or above which (above, when ``strict``) a cell is occupied.
        free: probability at or below which (below, when ``strict``) a cell is free.
        strict: use ``>``/``<`` (ROS 1 / Humble style) instead of ``>=``/``<=`` (Nav2 main).
    """

    occupied: float = 0.65
    free: float = 0.196
    strict: bool = False


DEFAULT_THRESHOLDS = Thresholds(0.65, 0.196)
"""The thresholds gridmap writes into trinary YAMLs; used when a map has no YAML."""
SEED_THRESHOLDS = Thresholds(0.80, 0.20, strict=True)
"""The seed's rule of thumb: ``> 80`` obstacle, ``< 20`` free, else uncertain."""


@dataclass(frozen=True)
class LoadedMap:
    """A map read from disk, with what its files said about it.

    Attributes:
        map: the grid (row 0 = lowest y), resolution and origin.
        mode: ``trinary``, ``scale`` or ``raw`` (for a ``.npy`` without YAML: ``trinary``).
        negate: the YAML's ``negate`` (0 or 1).
        occupied_thresh: the YAML's occupied threshold.
        free_thresh: the YAML's free threshold.
        yaw: ``origin[2]`` (radians; map_server consumers ignore it).
        yaml_path: the YAML read, if any.
        image_path: the image read, if any.
        npy_path: the ``.npy`` read, if any.
        logodds_path: the log-odds sidecar read (``.logodds.npz``, or an older
            ``.logodds.npy``), if any; :func:`~gridmap_cli.maps.npy.read_sidecar` reads
            its composed updates, when it kept them.
        georeferenced: false when resolution and origin are placeholders (a ``.npy`` with
            no YAML beside it: resolution 1, origin (0, 0)).
        trajectory_path: ``PREFIX.trajectory.csv`` beside the map (same stem as the YAML or
            the ``.npy``), when it exists; ``render --trajectory`` can draw it.
        notes: what was left out while loading (e.g. a log-odds file that does not fit).
    """

    map: GridMap
    mode: str
    negate: int
    occupied_thresh: float
    free_thresh: float
    yaw: float = 0.0
    yaml_path: Path | None = None
    image_path: Path | None = None
    npy_path: Path | None = None
    logodds_path: Path | None = None
    georeferenced: bool = True
    trajectory_path: Path | None = None
    notes: tuple[str, ...] = ()

    @property
    def thresholds(self) -> Thresholds:
        """The YAML thresholds, for :func:`classify` and :func:`map_stats`."""
        return Thresholds(self.occupied_thresh, self.free_thresh)


def pixels_to_occupancy(
    gray: NDArray[np.uint8],
    alpha: NDArray[np.uint8] | None,
    *,
    mode: str,
    negate: int,
    occupied_thresh: float,
    free_thresh: float,
) -> NDArray[np.int8]:
    """Turn image pixels (row 0 = top) into occupancy (row 0 = lowest y) by Nav2 main rules."""
    levels = np.asarray(gray, dtype=np.int16)
    if mode == "raw":
        values = np.where(levels <= 100, levels, -1)
        return flip_rows(values.astype(np.int8))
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
    if alpha is not None:
        values[np.asarray(alpha) < 255] = -1
    return flip_rows(values.astype(np.int8))


# ---------------------------------------------------------------------------- loading


def _load_yaml_map(descriptor: MapDescriptor) -> LoadedMap:
    image_path = descriptor.image_path
    if not image_path.is_file():
        what = "is not a file" if image_path.exists() else "does not exist"
        raise InputError(
            f"{descriptor.path}: key 'image': {descriptor.image!r} ({image_path}) {what}"
        )
    gray, alpha = read_image(image_path)
    occupancy = pixels_to_occupancy(
        gray,
        alpha,
        mode=descriptor.mode,
        negate=descriptor.negate,
        occupied_thresh=descriptor.occupied_thresh,
        free_thresh=descriptor.free_thresh,
    )
    prefix = descriptor.path.with_suffix("")
    log_odds, logodds_path, notes = _log_odds_beside(prefix, occupancy.shape)
    return LoadedMap(
        map=GridMap(occupancy, descriptor.resolution, descriptor.origin, log_odds),
        mode=descriptor.mode,
        negate=descriptor.negate,
        occupied_thresh=descriptor.occupied_thresh,
        free_thresh=descriptor.free_thresh,
        yaw=descriptor.yaw,
        yaml_path=descriptor.path,
        image_path=image_path,
        logodds_path=logodds_path,
        trajectory_path=_trajectory_beside(prefix),
        notes=notes,
    )


def _log_odds_beside(
    prefix: Path, shape: tuple[int, ...]
) -> tuple[NDArray[np.float32] | None, Path | None, tuple[str, ...]]:
    """The build's log-odds sidecar beside a YAML, when it fits the image.

    A YAML's image holds only what the saver drew (trinary: free, occupied, unknown); the
    log-odds beside it hold the exact probabilities. A file that does not fit is left out
    with a note, never an error: the YAML and its image are the map.
    """
    path = sidecar_beside(prefix)
    if path is None:
        return None, None, ()
    try:
        values = read_sidecar(path, shape).log_odds
    except InputError as err:
        return None, None, (f"{err}; probabilities come from the image",)
    return values, path, ()


def sidecar_beside(prefix: Path) -> Path | None:
    """``PREFIX.logodds.npz``, else an older build's ``PREFIX.logodds.npy``, if there is one."""
    for suffix in (LOGODDS_SUFFIX, LEGACY_LOGODDS_SUFFIX):
        path = prefix.with_name(prefix.name + suffix)
        if path.is_file():
            return path
    return None


def _read_npy(path: Path) -> NDArray[np.generic]:
    try:
        return np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise InputError(f"{path}: file does not exist") from None
    except (OSError, ValueError, EOFError) as err:
        raise InputError(f"{path}: not a readable .npy file: {err}") from err


def _trajectory_beside(prefix: Path) -> Path | None:
    path = prefix.with_name(prefix.name + TRAJECTORY_SUFFIX)
    return path if path.is_file() else None


def _prefix_of(npy_path: Path) -> Path:
    name = npy_path.name
    return npy_path.with_name(name[: -len(".npy")] if name.lower().endswith(".npy") else name)


def _load_npy_map(path: Path) -> LoadedMap:
    if path.name.lower().endswith(LEGACY_LOGODDS_SUFFIX):
        raise InputError(f"{path}: this is a log-odds file; load the occupancy PREFIX.npy")
    grid = _read_npy(path)
    if grid.ndim != 2 or grid.size == 0 or not np.issubdtype(grid.dtype, np.integer):
        raise InputError(
            f"{path}: expected a non-empty 2-D integer occupancy grid (int8 -1/0..100), "
            f"got {grid.dtype} array of shape {grid.shape}"
        )
    low, high = int(grid.min()), int(grid.max())
    if low < -1 or high > 100:
        raise InputError(f"{path}: occupancy values must be -1 or 0..100, found {low}..{high}")
    occupancy = grid.astype(np.int8)

    prefix = _prefix_of(path)
    logodds_path = sidecar_beside(prefix)
    log_odds = None
    if logodds_path is not None:
        log_odds = read_sidecar(logodds_path, occupancy.shape).log_odds

    yaml_path = prefix.with_name(prefix.name + ".yaml")
    if yaml_path.is_file():
        desc = parse_map_yaml(yaml_path)
        # The .npy holds 0..100 values: classify them with the thresholds the image was
        # drawn with (recorded by gridmap in a comment), not the trinary reload ones.
        occupied, free = desc.saver_thresholds or (desc.occupied_thresh, desc.free_thresh)
        return LoadedMap(
            map=GridMap(occupancy, desc.resolution, desc.origin, log_odds),
            mode=desc.mode,
            negate=desc.negate,
            occupied_thresh=occupied,
            free_thresh=free,
            yaw=desc.yaw,
            yaml_path=desc.path,
            npy_path=path,
            logodds_path=logodds_path,
            trajectory_path=_trajectory_beside(prefix),
        )
    return LoadedMap(
        map=GridMap(occupancy, 1.0, (0.0, 0.0), log_odds),
        mode="trinary",
        negate=0,
        occupied_thresh=DEFAULT_THRESHOLDS.occupied,
        free_thresh=DEFAULT_THRESHOLDS.free,
        npy_path=path,
        logodds_path=logodds_path,
        georeferenced=False,
        trajectory_path=_trajectory_beside(prefix),
    )


def load_map(path: str | Path) -> LoadedMap:
    """Load a map from a map_server / Nav2 YAML or a gridmap ``.npy``.

    Args:
        path: ``*.yaml`` / ``*.yml`` (the descriptor) or ``*.npy`` (the grid).

    Returns:
        The map and its metadata.

    Raises:
        InputError: a missing file, a malformed YAML (the message names the file and the
            key), an unreadable image or a malformed grid.
        FormatError: any other suffix, or an image format pillow cannot read.
    """
    if not str(path):
        raise InputError("no map file name given")
    source = expand_home(path)
    suffix = source.suffix.lower()
    if suffix in (".yaml", ".yml"):
        return _load_yaml_map(parse_map_yaml(source))
    if suffix == ".npy":
        return _load_npy_map(source)
    raise FormatError(
        f"{source}: cannot tell the map format from the suffix {source.suffix!r}: "
        "pass the map YAML (.yaml) or the grid (.npy)"
    )


# ---------------------------------------------------------------------------- classify


def classify_array(
    occupancy: NDArray[np.integer], thresholds: Thresholds = DEFAULT_THRESHOLDS
) -> NDArray[np.int8]:
    """Classify every cell: 0 free, 100 occupied, -1 unknown (see :func:`classify`)."""
    grid = np.asarray(occupancy, dtype=np.int16)
    known = (grid >= 0) & (grid <= 100)
    prob = grid.astype(np.float64) / 100.0
    if thresholds.strict:
        occupied, free = prob > thresholds.occupied, prob < thresholds.free
    else:
        occupied, free = prob >= thresholds.occupied, prob <= thresholds.free
    out = np.full(grid.shape, -1, dtype=np.int8)
    out[known & occupied] = 100
    out[known & free] = 0  # free wins, as in Nav2 main
    return out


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
    classes = classify_array(map.occupancy, thresholds)
    free = int(np.count_nonzero(classes == 0))
    occupied = int(np.count_nonzero(classes == 100))
    unknown = int(classes.size) - free - occupied
    res = float(map.resolution)
    cell_area = res * res
    x0, y0 = float(map.origin[0]), float(map.origin[1])
    extent = (map.width * res, map.height * res)
    return MapStats(
        width=map.width,
        height=map.height,
        cells=map.width * map.height,
        resolution=res,
        origin=(x0, y0),
        extent_m=extent,
        bounds=(x0, y0, x0 + extent[0], y0 + extent[1]),
        free_cells=free,
        occupied_cells=occupied,
        unknown_cells=unknown,
        free_area_m2=free * cell_area,
        occupied_area_m2=occupied * cell_area,
        unknown_area_m2=unknown * cell_area,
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
