"""Where the cells of a grid lie in the world: one small value, one meaning per name.

In the spirit of affine/rasterio's ``from_origin`` / ``rowcol`` / ``xy``. Every grid and map
of gridmap is a lattice of square cells of side ``resolution`` metres, ``width`` columns by
``height`` rows, row 0 the lowest y (REP 103, as in nav_msgs/OccupancyGrid):

``origin``
    the world ``(x, y)`` of the lower-left corner of cell ``(0, 0)``: exactly the
    ``origin`` of a map_server YAML and of ``gridmap build --origin``. Nothing else in
    gridmap is called an origin, except the seed contract's cell ``origin``
    (:mod:`gridmap_cli.core.seed_contract`).
``anchor``, ``anchor_cell``
    the world point the cell arithmetic starts from, and the ``(col, row)`` of the cell
    whose lower-left corner it is. A map read from a file is anchored at its origin (cell
    ``(0, 0)``). A grid that grows keeps its anchor fixed and moves ``anchor_cell`` when
    it adds cells below or to the left, so the arithmetic, and with it every cell's place
    in the world, stays the same bit for bit as the grid grows.

World to cell is ``floor((x - ax) / res) + col_a`` (half-open cells: a point on a cell
border belongs to the cell above / to the right), cell to world is the cell's centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gridmap_cli.errors import ParameterError

__all__ = [
    "LARGEST_RESOLUTION",
    "SMALLEST_RESOLUTION",
    "GridGeometry",
    "check_resolution",
    "floor_index",
]

SMALLEST_RESOLUTION = 1e-6
"""Finest map resolution (a micron): 32767 cells a side are then 3 cm."""
LARGEST_RESOLUTION = 1e9
"""Coarsest map resolution (a million km a cell): beyond it, cell arithmetic in float64
loses the centimetres and, far enough out, overflows."""

_FAR_INDEX = float(2**62)


def check_resolution(resolution: object, name: str = "the resolution") -> float:
    """The resolution as a float, if it is a number of metres a grid can have.

    The one check of a resolution, for the grid, the build settings and the command line
    alike: a number (not a bool, not a string), finite, > 0, and within
    ``[SMALLEST_RESOLUTION, LARGEST_RESOLUTION]``.

    Raises:
        ParameterError: anything else; ``name`` says what the value is in the message.
    """
    if isinstance(resolution, bool) or not isinstance(resolution, (int, float, np.floating)):
        raise ParameterError(f"{name} must be a number of metres, got {resolution!r}")
    r = float(resolution)
    if not (math.isfinite(r) and r > 0):
        raise ParameterError(f"{name} must be a number > 0, not {r:g}")
    if not SMALLEST_RESOLUTION <= r <= LARGEST_RESOLUTION:
        raise ParameterError(
            f"{name} must be a number >= {SMALLEST_RESOLUTION:g} and "
            f"<= {LARGEST_RESOLUTION:g}, not {r:g}"
        )
    return r


def floor_index(value: float) -> int:
    """``floor(value)`` as a cell index, held within +/-2^62: far outside every map.

    A finite world coordinate divided by the resolution can overflow to infinity
    (``1e308 / 0.05``); such a point is outside the map, not an error. NaN raises
    ``ValueError``.
    """
    return math.floor(min(max(value, -_FAR_INDEX), _FAR_INDEX))


@dataclass(frozen=True, slots=True)
class GridGeometry:
    """The cell lattice of a grid or map: resolution, size, and where it lies in the world.

    Attributes:
        resolution: metres per cell.
        width: cells along x (columns).
        height: cells along y (rows).
        anchor: world point that is the lower-left corner of cell ``anchor_cell``.
        anchor_cell: ``(col, row)`` of that cell (may lie outside the grid).

    Build one from a map's origin with :meth:`from_origin`.
    """

    resolution: float
    width: int
    height: int
    anchor: tuple[float, float] = (0.0, 0.0)
    anchor_cell: tuple[int, int] = (0, 0)

    @classmethod
    def from_origin(
        cls, resolution: float, origin: tuple[float, float], width: int, height: int
    ) -> GridGeometry:
        """The geometry of a map whose cell ``(0, 0)`` has its lower-left corner at ``origin``."""
        return cls(
            float(resolution), int(width), int(height), (float(origin[0]), float(origin[1]))
        )

    # ------------------------------------------------------------------ extent

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)``: the shape of the arrays holding the cells, ``[row, col]``."""
        return (self.height, self.width)

    @property
    def origin(self) -> tuple[float, float]:
        """World ``(x, y)`` of the lower-left corner of cell ``(0, 0)`` (the YAML ``origin``).

        The anchor itself when the anchor is that corner (a map read from a file keeps its
        origin exactly), else :meth:`corner` ``(0, 0)``.
        """
        if self.anchor_cell == (0, 0):
            return self.anchor
        return self.corner(0, 0)

    def corner(self, col: int, row: int) -> tuple[float, float]:
        """World ``(x, y)`` of the lower-left corner of cell ``(col, row)``.

        Rounded to the nanometre, so that -146 cells at 0.05 m is -7.3, not
        -7.300000000000001 (what a map's YAML should say); no corner moves by more than
        1e-9 m.
        """
        ax, ay = self.anchor
        kx, ky = self.anchor_cell
        return (
            round(ax + (col - kx) * self.resolution, 9) + 0.0,
            round(ay + (row - ky) * self.resolution, 9) + 0.0,
        )

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """World ``(xmin, ymin, xmax, ymax)`` covered by the cells."""
        x0, y0 = self.origin
        return (x0, y0, x0 + self.width * self.resolution, y0 + self.height * self.resolution)

    def contains(self, col: int, row: int) -> bool:
        """Whether ``(col, row)`` is a cell of the grid."""
        return 0 <= col < self.width and 0 <= row < self.height

    # ------------------------------------------------------------------ world <-> cell

    def cell(self, x: float, y: float) -> tuple[int, int]:
        """``(col, row)`` of the cell holding world ``(x, y)`` (floor; may be outside).

        Held within +/-2^62 (:func:`floor_index`), so a point far beyond any map is a far
        cell, not an overflow.
        """
        ax, ay = self.anchor
        kx, ky = self.anchor_cell
        return (
            floor_index((x - ax) / self.resolution) + kx,
            floor_index((y - ay) / self.resolution) + ky,
        )

    def lattice_point(self, x: float, y: float) -> tuple[float, float]:
        """World ``(x, y)`` in cell units from the anchor: ``((x - ax) / res, (y - ay) / res)``.

        The kernel's *lattice* coordinates; for a map (anchored at its origin) the floor is
        the cell, and the fraction where in the cell the point lies.
        """
        ax, ay = self.anchor
        return ((x - ax) / self.resolution, (y - ay) / self.resolution)

    def cells(self, x: ArrayLike, y: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """:meth:`cell` of arrays of world points: int64 ``(cols, rows)``."""
        ax, ay = self.anchor
        kx, ky = self.anchor_cell
        res = self.resolution
        cols = np.floor((np.asarray(x, dtype=np.float64) - ax) / res).astype(np.int64)
        rows = np.floor((np.asarray(y, dtype=np.float64) - ay) / res).astype(np.int64)
        return cols + kx, rows + ky

    def centre(self, col: int, row: int) -> tuple[float, float]:
        """World ``(x, y)`` of the centre of cell ``(col, row)``."""
        ax, ay = self.anchor
        kx, ky = self.anchor_cell
        return (
            ax + (col - kx + 0.5) * self.resolution,
            ay + (row - ky + 0.5) * self.resolution,
        )

    def centres(
        self, cols: ArrayLike, rows: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`centre` of arrays of cells."""
        ax, ay = self.anchor
        kx, ky = self.anchor_cell
        c = np.asarray(cols, dtype=np.int64)
        r = np.asarray(rows, dtype=np.int64)
        return ax + (c - kx + 0.5) * self.resolution, ay + (r - ky + 0.5) * self.resolution

    # ------------------------------------------------------------------ other grids

    def resized(self, width: int, height: int, anchor_cell: tuple[int, int]) -> GridGeometry:
        """The same lattice (resolution, anchor) with another size and anchor cell."""
        return replace(self, width=int(width), height=int(height), anchor_cell=anchor_cell)

    def cells_from(self, other: GridGeometry) -> tuple[float, float]:
        """How many cells (of this resolution) ``other``'s origin lies from this origin.

        Whole numbers when the two lattices line up; see
        :func:`~gridmap_cli.maps.lattice.lattice_offset`.
        """
        return (
            (float(other.origin[0]) - float(self.origin[0])) / self.resolution,
            (float(other.origin[1]) - float(self.origin[1])) / self.resolution,
        )
