"""Reading a map back, for ``query``, ``info`` and ``render``.

:func:`load_map` accepts

* a map_server / Nav2 **YAML** (``image`` PGM, PNG, BMP or anything else pillow opens,
  resolved against the YAML's folder; a leading ``~/`` is expanded in the YAML path, as
  Nav2 does, and also in the image path). Pixels become occupancy by Nav2 main's rules
  (:mod:`.raster`); the image's size is checked from its header before it is decoded
  (:mod:`.limits`), and the read holds the decoded image plus one byte a cell.
* a gridmap **.npy** (the int8 grid, row 0 = lowest y). Resolution, origin and thresholds
  come from the YAML with the same stem beside it (``lab.npy`` → ``lab.yaml``); without
  one the caller must give the resolution and origin. The header is checked (size, dtype,
  the shape of the YAML's image) before the data is read (:mod:`.npy_read`). The log-odds
  sidecar beside it (``PREFIX.logodds.npz``, or an older build's ``PREFIX.logodds.npy``)
  is loaded too.

**One map, one set of thresholds**, whether it is read from its YAML or its ``.npy``: the
thresholds its cells were classified with when it was drawn. Those are the saver thresholds
gridmap records in a trinary YAML's comment (``free_thresh=0.25``, say) where they differ
from its keys (always 0.65 / 0.196 in trinary, so that map_server reads the grey 205 as
unknown); the keys otherwise; map_saver's default 0.65 / 0.25, which ``build`` draws with,
for a ``.npy`` with no YAML.
A trinary image is still decoded with its YAML's keys, as map_server does: it holds only
free, occupied and unknown, which both sets classify alike. :attr:`LoadedMap.thresholds_from`
says where each threshold came from.

The caller may override the YAML's thresholds, resolution and origin. What a user should
know about how the map reads is returned in :attr:`LoadedMap.notes` (the commands print
them as warnings): thresholds that read the unknown grey 205 as free or occupied (Nav2
Humble and many tools save ``free_thresh: 0.25``, so map_server reads never-observed
space as free), an origin yaw (ignored, as by map_server and Nav2), sidecars left out.

Colour images are reduced to grey with pillow's ITU-R 601-2 luma (``convert("L")``), the
same Rec. 601 weights as GraphicsMagick's ``GrayscaleType`` up to rounding; 16-bit images
are scaled to 8 bits.

The non-strict inequalities differ from ROS 1 and Humble (strict) only for a grey level
that lands exactly on a threshold; ``205`` with ``free_thresh: 0.196`` is unknown under
both (0.19608 > 0.196), and the ROS 1 spectrum counts (90/26/140 at 0.65/0.1) come out
the same. Differences from ROS 1 that do matter: ROS 1 averages alpha into the grey in
trinary mode, and its raw mode keeps 101..255 (wrapped to negative int8).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.geometry import check_resolution
from gridmap_cli.core.records import GridMap
from gridmap_cli.errors import FormatError, InputError, ParameterError
from gridmap_cli.maps.classify import Thresholds
from gridmap_cli.maps.conventions import (
    DEFAULT_FREE_THRESH,
    DEFAULT_OCCUPIED_THRESH,
    LEGACY_LOGODDS_SUFFIX,
    LOGODDS_SUFFIX,
    LOOPS_SUFFIX,
    MAP_IMAGE_SUFFIXES,
    NPY_SUFFIX,
    TRAJECTORY_SUFFIX,
    UNKNOWN_PIXEL,
    YAML_SUFFIXES,
)
from gridmap_cli.maps.descriptor import (
    TRINARY_FREE_THRESH,
    TRINARY_OCCUPIED_THRESH,
    MapDescriptor,
    expand_home,
    parse_map_yaml,
)
from gridmap_cli.maps.images import open_map_image
from gridmap_cli.maps.limits import ensure_memory
from gridmap_cli.maps.npy import read_sidecar
from gridmap_cli.maps.npy_read import load_npy
from gridmap_cli.maps.raster import (
    flip_rows,
    occupancy_lut,
    pixels_to_occupancy,
    validate_thresholds,
)


@dataclass(frozen=True)
class MapOverrides:
    """What the caller says about a map instead of (or in the absence of) its YAML.

    Attributes:
        occupied_thresh: the occupied threshold to read and classify with.
        free_thresh: the free threshold to read and classify with.
        resolution: metres per cell (needed for a ``.npy`` with no YAML beside it).
        origin: world ``(x, y)`` of the lower-left corner (likewise).
    """

    occupied_thresh: float | None = None
    free_thresh: float | None = None
    resolution: float | None = None
    origin: tuple[float, float] | None = None

    def is_empty(self) -> bool:
        """Whether nothing is overridden."""
        return self == NO_OVERRIDES

    def thresholds(self, occupied: float, free: float) -> tuple[float, float]:
        """The ``(occupied, free)`` to use: the overrides, else the given ones (checked)."""
        if self.occupied_thresh is None and self.free_thresh is None:
            return occupied, free
        return validate_thresholds(
            occupied if self.occupied_thresh is None else self.occupied_thresh,
            free if self.free_thresh is None else self.free_thresh,
        )

    def sources(self, occupied: str, free: str) -> tuple[str, str]:
        """Where the ``(occupied, free)`` thresholds come from: an override, else as given."""
        return (
            occupied if self.occupied_thresh is None else "--occupied-thresh",
            free if self.free_thresh is None else "--free-thresh",
        )

    def placement(
        self, resolution: float, origin: tuple[float, float]
    ) -> tuple[float, tuple[float, float]]:
        """The ``(resolution, origin)`` to use: the overrides, else the given ones."""
        if self.resolution is not None:
            check_resolution(self.resolution, "the resolution override (--resolution)")
        if self.origin is not None and not all(math.isfinite(v) for v in self.origin):
            raise ParameterError(f"origin must be two finite numbers, not {self.origin}")
        return (
            resolution if self.resolution is None else float(self.resolution),
            origin if self.origin is None else (float(self.origin[0]), float(self.origin[1])),
        )

    def unless_placed(self, path: str | Path) -> MapOverrides:
        """These overrides for one of several maps (``diff``, ``merge``).

        The resolution and origin place only a map that has no YAML (a ``.npy`` alone);
        a map with its YAML keeps the YAML's, so one ``--origin`` does not move them all.
        """
        if (self.resolution is None and self.origin is None) or yaml_beside(path) is None:
            return self
        return dataclasses.replace(self, resolution=None, origin=None)


NO_OVERRIDES = MapOverrides()

FROM_YAML = "the YAML"
"""A threshold read from the map YAML's key."""
FROM_SAVER_COMMENT = ("the YAML's saver comment, what the image was drawn with (the key's {key:g} "
                      "only makes map_server read the image's grey as unknown)")
"""A threshold gridmap recorded in a trinary YAML's comment (its key, formatted in as ``key``,
reads the image)."""
FROM_DEFAULT = "map_saver's default, which build draws with (no YAML beside the .npy)"
"""The threshold of a ``.npy`` with no YAML: its 0..100 values are gridmap's, drawn by default
with map_saver's 0.65 / 0.25."""


def drawn_thresholds(
    descriptor: MapDescriptor | None,
) -> tuple[tuple[float, float], tuple[str, str]]:
    """The ``(occupied, free)`` thresholds a map was drawn with, and where each came from."""
    if descriptor is None:
        return (DEFAULT_OCCUPIED_THRESH, DEFAULT_FREE_THRESH), (FROM_DEFAULT,) * 2
    keys = (descriptor.occupied_thresh, descriptor.free_thresh)
    saver = descriptor.saver_thresholds
    if saver is None or descriptor.mode != "trinary":
        return keys, (FROM_YAML,) * 2
    occupied, free = (FROM_YAML if mine == key else FROM_SAVER_COMMENT.format(key=key)
                      for mine, key in zip(saver, keys, strict=True))
    return saver, (occupied, free)


def yaml_beside(path: str | Path) -> Path | None:
    """The YAML that places a map file, or None.

    The file itself when it is a YAML, else ``PREFIX.yaml`` beside a ``.npy``
    (``lab.npy`` -> ``lab.yaml``) when it exists.
    """
    source = expand_home(path)
    if source.suffix.lower() in YAML_SUFFIXES:
        return source
    prefix = _prefix_of(source)
    yaml_path = prefix.with_name(prefix.name + YAML_SUFFIXES[0])
    return yaml_path if yaml_path.is_file() else None


@dataclass(frozen=True)
class LoadedMap:
    """A map read from disk, with what its files said about it.

    Attributes:
        map: the grid (row 0 = lowest y), resolution and origin.
        mode: ``trinary``, ``scale`` or ``raw`` (for a ``.npy`` without YAML: ``trinary``).
        negate: the YAML's ``negate`` (0 or 1).
        occupied_thresh: the occupied threshold the map's cells are classified with: the
            one it was drawn with (module docstring), or the caller's override.
        free_thresh: the free threshold the map's cells are classified with.
        thresholds_from: where ``occupied_thresh`` and ``free_thresh`` came from, for
            people (:data:`FROM_YAML`, :data:`FROM_SAVER_COMMENT`, :data:`FROM_DEFAULT`,
            or the option that overrode it).
        yaw: ``origin[2]`` (radians; map_server consumers ignore it, and so does gridmap).
        yaml_path: the YAML read, if any.
        image_path: the image read, if any.
        npy_path: the ``.npy`` read, if any.
        logodds_path: the log-odds sidecar read (``.logodds.npz``, or an older
            ``.logodds.npy``), if any; :func:`~gridmap_cli.maps.npy.read_sidecar` reads
            its composed updates, when it kept them.
        trajectory_path: ``PREFIX.trajectory.csv`` beside the map (same stem as the YAML or
            the ``.npy``), when it exists; ``render --trajectory`` can draw it.
        loops_path: ``PREFIX.loops.csv`` beside the map (a corrected build's loop closures),
            when it exists; ``render --loop-closures`` draws them.
        notes: what the user should know about how the map reads (warnings): thresholds
            that misread the unknown grey, an ignored yaw, a sidecar left out.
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
    trajectory_path: Path | None = None
    loops_path: Path | None = None
    notes: tuple[str, ...] = ()
    thresholds_from: tuple[str, str] = ("", "")

    @property
    def thresholds(self) -> Thresholds:
        """The thresholds read with, for :func:`classify` and :func:`map_stats`."""
        return Thresholds(self.occupied_thresh, self.free_thresh)


# ---------------------------------------------------------------------------- notes


def _yaw_note(descriptor: MapDescriptor) -> tuple[str, ...]:
    if descriptor.yaw == 0.0:
        return ()
    return (
        f"{descriptor.path}: origin yaw {descriptor.yaw!r} rad is ignored: the map is read "
        "unrotated, as map_server, Nav2 and AMCL read it",
    )


def _unknown_grey_note(
    descriptor: MapDescriptor, lut: NDArray[np.int8], occupied: float, free: float, count: int
) -> tuple[str, ...]:
    """The warning for maps whose thresholds read the unknown grey 205 as known."""
    value = int(lut[UNKNOWN_PIXEL])
    if count == 0 or value < 0:
        return ()
    occupancy = 1.0 - UNKNOWN_PIXEL / 255.0
    if value == 0:
        reason = f"free_thresh {free!r} reads the unknown grey {UNKNOWN_PIXEL} as free"
        option = f"--free-thresh {TRINARY_FREE_THRESH!r}"
    else:
        reason = f"occupied_thresh {occupied!r} reads the unknown grey {UNKNOWN_PIXEL} as known"
        option = f"--occupied-thresh {TRINARY_OCCUPIED_THRESH!r}"
    return (
        f"{descriptor.path}: {reason} (its occupancy is 1 - {UNKNOWN_PIXEL}/255 = "
        f"{occupancy:.5f}), and so does map_server: {count} never-observed pixels read as "
        f"{'free' if value == 0 else f'value {value}'}; {option} reads them as unknown",
    )


# ---------------------------------------------------------------------------- loading


def _read_occupancy(
    descriptor: MapDescriptor, occupied: float, free: float
) -> tuple[NDArray[np.int8], tuple[str, ...]]:
    """Decode the YAML's image into occupancy (grid row order), a strip at a time."""
    lut = occupancy_lut(descriptor.mode, descriptor.negate, occupied, free)
    watch_unknown = descriptor.mode != "raw" and not descriptor.negate and lut[UNKNOWN_PIXEL] >= 0
    misread = 0
    with open_map_image(descriptor.image_path) as image:
        width, height = image.width, image.height
        ensure_memory(image.decoded_bytes + width * height, image.description)
        occupancy = np.empty((height, width), dtype=np.int8)
        for top, gray, alpha in image.strips():
            rows = gray.shape[0]
            values = pixels_to_occupancy(gray, alpha, lut, descriptor.mode)
            occupancy[height - top - rows : height - top] = flip_rows(values)
            if watch_unknown:
                unknown = gray == UNKNOWN_PIXEL
                if alpha is not None:
                    unknown &= alpha == 255
                misread += int(np.count_nonzero(unknown))
    return occupancy, _unknown_grey_note(descriptor, lut, occupied, free, misread)


def _load_yaml_map(descriptor: MapDescriptor, overrides: MapOverrides) -> LoadedMap:
    image_path = descriptor.image_path
    if not image_path.is_file():
        what = "is not a file" if image_path.exists() else "does not exist"
        raise InputError(
            f"{descriptor.path}: key 'image': {descriptor.image!r} ({image_path}) {what}"
        )
    # the image is decoded with the YAML's keys, as map_server does; its cells classified
    # with the thresholds it was drawn with (the same classes for a trinary image)
    read_with = overrides.thresholds(descriptor.occupied_thresh, descriptor.free_thresh)
    drawn, sources = drawn_thresholds(descriptor)
    occupied, free = overrides.thresholds(*drawn)
    resolution, origin = overrides.placement(descriptor.resolution, descriptor.origin)
    try:
        occupancy, grey_notes = _read_occupancy(descriptor, *read_with)
    except InputError as err:  # the image's own message names only the image
        raise type(err)(f"{descriptor.path}: key 'image': {err}") from err
    prefix = descriptor.path.with_suffix("")
    log_odds, logodds_path, notes = _log_odds_beside(prefix, occupancy.shape)
    return LoadedMap(
        map=GridMap(occupancy, resolution, origin, log_odds),
        mode=descriptor.mode,
        negate=descriptor.negate,
        occupied_thresh=occupied,
        free_thresh=free,
        yaw=descriptor.yaw,
        yaml_path=descriptor.path,
        image_path=image_path,
        logodds_path=logodds_path,
        trajectory_path=_trajectory_beside(prefix),
        loops_path=_loops_beside(prefix),
        notes=(*grey_notes, *_yaw_note(descriptor), *notes),
        thresholds_from=overrides.sources(*sources),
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


def _trajectory_beside(prefix: Path) -> Path | None:
    path = prefix.with_name(prefix.name + TRAJECTORY_SUFFIX)
    return path if path.is_file() else None


def _loops_beside(prefix: Path) -> Path | None:
    path = prefix.with_name(prefix.name + LOOPS_SUFFIX)
    return path if path.is_file() else None


def _prefix_of(npy_path: Path) -> Path:
    name = npy_path.name
    cut = len(NPY_SUFFIX) if name.lower().endswith(NPY_SUFFIX) else 0
    return npy_path.with_name(name[: len(name) - cut])


def _image_shape(descriptor: MapDescriptor) -> tuple[int, int] | None:
    """``(height, width)`` of the YAML's image from its header, when it can be read."""
    try:
        with open_map_image(descriptor.image_path) as image:
            return image.height, image.width
    except InputError:
        return None


def _load_npy_map(path: Path, overrides: MapOverrides) -> LoadedMap:
    if path.name.lower().endswith(LEGACY_LOGODDS_SUFFIX):
        raise InputError(f"{path}: this is a log-odds file; load the occupancy PREFIX.npy")
    if not path.is_file():
        raise InputError(f"{path}: {'is not a file' if path.exists() else 'does not exist'}")
    prefix = _prefix_of(path)
    yaml_path = prefix.with_name(prefix.name + YAML_SUFFIXES[0])
    desc = parse_map_yaml(yaml_path) if yaml_path.is_file() else None
    if desc is None and (overrides.resolution is None or overrides.origin is None):
        missing = " and ".join(
            name for name, value in (("resolution", overrides.resolution),
                                     ("origin", overrides.origin)) if value is None
        )
        raise InputError(
            f"{path}: no {yaml_path.name} beside it, so its {missing} "
            f"{'are' if ' and ' in missing else 'is'} unknown: put the map's YAML beside it, "
            "or give them (--resolution R --origin X,Y)"
        )
    grid = load_npy(
        path,
        kinds="iu",
        what="an integer occupancy grid (int8 -1/0..100)",
        shape=_image_shape(desc) if desc is not None else None,
    )
    low, high = (int(grid.min()), int(grid.max()))
    if low < -1 or high > 100:
        raise InputError(f"{path}: occupancy values must be -1 or 0..100, found {low}..{high}")
    occupancy = grid.astype(np.int8, copy=False)

    logodds_path = sidecar_beside(prefix)
    log_odds = None
    if logodds_path is not None:
        log_odds = read_sidecar(logodds_path, occupancy.shape).log_odds

    if desc is None:
        notes: tuple[str, ...] = ()
        mode, negate, yaw = "trinary", 0, 0.0
        placed: tuple[float, tuple[float, float]] = (1.0, (0.0, 0.0))  # both overridden
    else:
        mode, negate, yaw, notes = desc.mode, desc.negate, desc.yaw, _yaw_note(desc)
        placed = (desc.resolution, desc.origin)
    # The .npy holds 0..100 values: classify them with the thresholds the image was drawn
    # with (recorded by gridmap in a comment), not the trinary reload ones.
    drawn, sources = drawn_thresholds(desc)
    occupied, free = overrides.thresholds(*drawn)
    resolution, origin = overrides.placement(*placed)
    return LoadedMap(
        map=GridMap(occupancy, resolution, origin, log_odds),
        mode=mode,
        negate=negate,
        occupied_thresh=occupied,
        free_thresh=free,
        yaw=yaw,
        yaml_path=None if desc is None else desc.path,
        npy_path=path,
        logodds_path=logodds_path,
        trajectory_path=_trajectory_beside(prefix),
        loops_path=_loops_beside(prefix),
        notes=notes,
        thresholds_from=overrides.sources(*sources),
    )


def load_map(path: str | Path, overrides: MapOverrides = NO_OVERRIDES) -> LoadedMap:
    """Load a map from a map_server / Nav2 YAML or a gridmap ``.npy``.

    Args:
        path: ``*.yaml`` / ``*.yml`` (the descriptor) or ``*.npy`` (the grid).
        overrides: thresholds, resolution or origin to use instead of the YAML's; a
            ``.npy`` with no YAML beside it needs the resolution and the origin.

    Returns:
        The map, its metadata, and notes on how it reads (see :attr:`LoadedMap.notes`).

    Raises:
        InputError: a missing file, a malformed YAML (the message names the file and the
            key), an unreadable image or a malformed grid, a size no map can have or whose
            memory cannot be had, a ``.npy`` without YAML and without resolution and origin.
        FormatError: any other suffix (a map image alone: pass its YAML), or an image
            format pillow cannot read.
        ParameterError: impossible overrides.
    """
    if not str(path):
        raise InputError("no map file name given")
    source = expand_home(path)
    suffix = source.suffix.lower()
    if suffix in YAML_SUFFIXES:
        return _load_yaml_map(parse_map_yaml(source), overrides)
    if suffix == NPY_SUFFIX:
        return _load_npy_map(source, overrides)
    if suffix in MAP_IMAGE_SUFFIXES:
        yaml_path = source.with_suffix(YAML_SUFFIXES[0])
        named = f" ({yaml_path.name} is beside it)" if yaml_path.is_file() else ""
        raise FormatError(
            f"{source}: a map image holds no resolution or origin: pass the map YAML that "
            f"names it{named} or the grid (.npy)"
        )
    raise FormatError(
        f"{source}: cannot tell the map format from the suffix {source.suffix!r}: "
        "pass the map YAML (.yaml) or the grid (.npy)"
    )
