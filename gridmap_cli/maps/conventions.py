"""The names and pixel values of map files, each defined once.

This module imports nothing, so the command line can build its choice lists and help texts
from it without paying for numpy. Everything else in gridmap imports these from here.

* The map modes of map_server / Nav2 (``map_mode.cpp``), in the lower case both accept.
* The pixel values Nav2's ``map_saver`` writes (``map_io.cpp::tryWriteMapToFile``):
  trinary free 254, occupied 0, unknown 205; raw unknown 255; scale unknown grey 128
  (``ColorGray(0.5)``, transparent).
* The file names of a build's output set: ``PREFIX`` + a suffix.
* The picture styles of ``gridmap render``.
"""

from __future__ import annotations

MODES: tuple[str, ...] = ("trinary", "scale", "raw")
"""The map modes of map_server / Nav2 (``trinary`` is the default)."""

FREE_PIXEL = 254
"""Trinary grey of a free cell."""
OCCUPIED_PIXEL = 0
"""Trinary grey of an occupied cell."""
UNKNOWN_PIXEL = 205
"""Trinary grey of an unknown cell (the de-facto contract: ROS 1 ``crop_map`` crops it)."""
RAW_UNKNOWN_PIXEL = 255
"""Raw-mode pixel of an unknown cell."""
SCALE_UNKNOWN_GRAY = 128
"""Scale-mode grey of an unknown cell (its alpha is 0)."""

YAML_SUFFIXES: tuple[str, ...] = (".yaml", ".yml")
"""Suffixes of a map descriptor (the first is the one gridmap writes)."""
NPY_SUFFIX = ".npy"
"""The occupancy grid as NumPy: ``PREFIX.npy``."""
LOGODDS_SUFFIX = ".logodds.npz"
"""The log-odds sidecar behind the grid (values or composed updates, docs/sidecar.md)."""
LEGACY_LOGODDS_SUFFIX = ".logodds.npy"
"""The plain float32 sidecar of older builds (read, no longer written)."""
TRAJECTORY_SUFFIX = ".trajectory.csv"
"""The build's trajectory: ``PREFIX.trajectory.csv``."""
TUM_SUFFIX = ".trajectory.tum"
"""A corrected build's trajectory in TUM (``t x y z qx qy qz qw``): ``PREFIX.trajectory.tum``."""
LOOPS_SUFFIX = ".loops.csv"
"""A corrected build's accepted loop closures: ``PREFIX.loops.csv``."""
IMAGE_SUFFIXES: tuple[str, ...] = (".pgm", ".png")
"""The map images a build writes: ``PREFIX.pgm`` and ``PREFIX.png``."""
MAP_SUFFIXES: tuple[str, ...] = (*YAML_SUFFIXES, NPY_SUFFIX)
"""What ``query``, ``render`` and ``info`` read as a map."""
MAP_IMAGE_SUFFIXES: tuple[str, ...] = (
    *IMAGE_SUFFIXES, ".bmp", ".gif", ".jpeg", ".jpg", ".ppm", ".tif", ".tiff",
)
"""Images a map YAML may name: given alone (no resolution, no origin), they are refused with
a pointer to the YAML or the .npy."""
RENDER_SUFFIX = ".render.png"
"""``render``'s default picture beside the map, never the map's own ``PREFIX.png``."""

RENDER_STYLES: tuple[str, ...] = ("trinary", "probability")
"""``render`` styles: the map_saver look, or grey = 1 - p with unknown tinted."""

DEFAULT_OCCUPIED_THRESH = 0.65
"""map_saver's default occupied threshold (``occupied_thresh_default``)."""
DEFAULT_FREE_THRESH = 0.25
"""map_saver's default free threshold (``free_thresh_default``)."""
