"""The occupancy grid: float32 log-odds cells on a fixed world lattice, grown to fit the data.

:class:`OccupancyGrid` is what a build inserts scans into and exports a map from. One class,
its seams in one module each:

* this module: the storage and where it lies (:attr:`~OccupancyGrid.geometry`, a
  :class:`~gridmap_cli.core.geometry.GridGeometry`), the constructors
  (:meth:`~OccupancyGrid.growing`, :meth:`~OccupancyGrid.from_origin`,
  :meth:`~OccupancyGrid.from_bounds`), growth to fit the data in one streaming pass
  (:meth:`~OccupancyGrid.ensure_contains`), the values (:attr:`~OccupancyGrid.log_odds`,
  :attr:`~OccupancyGrid.occupancy`) and the export of a cropped
  :class:`~gridmap_cli.core.records.GridMap` (:meth:`~OccupancyGrid.to_map`);
* :mod:`~gridmap_cli.core.grid_insertion`: scan insertion on the compiled kernel;
* :mod:`~gridmap_cli.core.seed_contract`: the seed contract (the constructor
  ``OccupancyGrid(width=100, height=100, resolution=0.5)``, the cell ``origin``, ``grid``,
  ``update_cell``, ``world_to_grid``, ``update_from_scan``, ``decay_grid``);
* :mod:`~gridmap_cli.core.grid_storage`: the log-odds array's allocation and pickling, the
  size limits, the int8 percent conversion.

Storage is float32 log-odds, NaN = never observed; ``occupancy`` (int8 percent) is derived
from it, read-only. Cells sit on a fixed world lattice: the geometry's *anchor* (world
``(0, 0)`` unless given) is a cell corner, and growing the grid only adds whole cells
around it, so a cell never moves in the world.

A growing grid keeps its cells in a window of a larger *reserved* array
(:func:`~gridmap_cli.core.grid_storage.reserve`: pages that take memory only once
written). Growth within the reservation fills the new cells and widens the window, nothing
is copied; growth past it reserves a larger array (half as large again on the sides that
grow, so copies stay amortised O(1) a cell) and moves the cells over a block of rows at a
time, giving each block's old pages back (:func:`~gridmap_cli.core.grid_storage.release`)
before the next. So a growing map costs its bounding box of cells, not twice that, and
the kernel walks the whole reservation with the same arithmetic, cell for cell, as a
grid of fixed extents.
"""

from __future__ import annotations

import math
import sys
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from typing_extensions import Self

from gridmap_cli.core.geometry import GridGeometry, check_resolution
from gridmap_cli.core.grid_insertion import PoseLike, ScanInsertion
from gridmap_cli.core.grid_storage import (
    CONVERT_CHUNK,
    DEFAULT_MAX_CELLS,
    LogOddsStorage,
    allocate,
    check_count,
    check_size,
    export,
    mapped_pages,
    percent,
    release,
    reserve,
    row_blocks,
    use_storage,
)
from gridmap_cli.core.kernel_types import InsertStats
from gridmap_cli.core.records import MAX_CELLS_PER_SIDE, GridMap
from gridmap_cli.core.seed_contract import SEED_ACCURACY, SeedContract
from gridmap_cli.core.sensor_model import SensorModel
from gridmap_cli.errors import ParameterError

__all__ = [
    "DEFAULT_MAX_CELLS",
    "MAX_CELLS_PER_SIDE",
    "InsertStats",
    "LogOddsStorage",
    "OccupancyGrid",
    "PoseLike",
    "check_size",
    "use_storage",
]

DEFAULT_CHUNK_CELLS = 64

_LARGEST_CELL_INDEX = 2.0**52
"""Cells further than this from the anchor cannot be indexed exactly in float64."""


class OccupancyGrid(SeedContract, ScanInsertion):
    """A 2-D occupancy grid of float32 log-odds cells.

    ``OccupancyGrid(width=100, height=100, resolution=0.5, origin=None)`` is the seed
    contract's constructor (:class:`~gridmap_cli.core.seed_contract.SeedContract`: world
    ``(0, 0)`` at the centre cell); a build makes its grids with :meth:`growing` or
    :meth:`from_origin`.

    Attributes:
        model: the default :class:`SensorModel`.
        max_cells: the memory budget in cells.
        growable: whether :meth:`insert_scan` grows the grid to fit the data.
    """

    kernel_planes: ClassVar[int] = 1
    """Planes of cells one walk of the kernel updates (see ``raycast.warm_up``)."""

    grows_in_place: ClassVar[bool] = True
    """Whether growth widens a window of a reserved array (see the module); a subclass
    that keeps more per cell than :meth:`_allocate` gives may copy into a new one instead."""

    def _setup(
        self,
        geometry: GridGeometry,
        model: SensorModel | None,
        max_cells: int,
        growable: bool,
        chunk_cells: int = DEFAULT_CHUNK_CELLS,
    ) -> None:
        resolution = check_resolution(geometry.resolution)
        self.max_cells = check_count("max_cells", max_cells)
        if model is None:
            model = SensorModel.from_accuracy(SEED_ACCURACY)
        if not isinstance(model, SensorModel):
            raise ParameterError(f"model must be a SensorModel, got {model!r}")
        self.model = model
        ax, ay = (float(geometry.anchor[0]), float(geometry.anchor[1]))
        if not (math.isfinite(ax) and math.isfinite(ay)):
            raise ParameterError(f"the grid anchor/origin must be finite, got {geometry.anchor!r}")
        self.growable = growable
        self._chunk = check_count("chunk_cells", chunk_cells)
        check_size(geometry.width, geometry.height, resolution, self.max_cells)
        kx, ky = geometry.anchor_cell
        # the lattice: the anchor stays, anchor_cell (the storage col, row of the cell whose
        # lower-left corner is the anchor) moves when the grid grows left or down
        self._geometry = GridGeometry(
            resolution, geometry.width, geometry.height, (ax, ay), (int(kx), int(ky))
        )
        # log-odds of every cell from the 0.5 prior, NaN = never observed: the window
        # [row, col] of _buffer (C-contiguous, what the kernel walks) at _window (col, row)
        self._log_odds = self._allocate(geometry.shape)
        self._buffer: NDArray[np.float32] | None = self._log_odds
        self._window = (0, 0)
        # per-cell scan stamps for the once-per-scan rule: scratch, made at the first
        # insertion and dropped by release_scratch()
        self._mark: NDArray[np.uint16] | None = None
        self._scan_id = 0
        self._cache: NDArray[np.int8] | None = None

    # ------------------------------------------------------------------ constructors

    @classmethod
    def growing(
        cls,
        resolution: float,
        *,
        anchor: tuple[float, float] = (0.0, 0.0),
        model: SensorModel | None = None,
        max_cells: int = DEFAULT_MAX_CELLS,
        chunk_cells: int = DEFAULT_CHUNK_CELLS,
    ) -> Self:
        """An empty grid that grows to fit whatever is inserted (one streaming pass).

        Args:
            resolution: metres per cell.
            anchor: a world point that is a cell corner; every cell is
                ``[ax + i*res, ax + (i+1)*res)``. Default world ``(0, 0)``.
            model: default sensor model (see the class).
            max_cells: memory budget in cells; growth past it (or past 32767 a side) raises.
            chunk_cells: minimum growth step; steps are also at least half the current size,
                so growing costs amortised O(1) copies per cell.

        Returns:
            A 0 x 0 grid with :attr:`growable` set.
        """
        grid = cls.__new__(cls)
        geometry = GridGeometry(resolution, 0, 0, anchor, (0, 0))
        grid._setup(geometry, model, max_cells, True, chunk_cells)
        return grid

    @classmethod
    def from_origin(
        cls,
        width: int,
        height: int,
        resolution: float,
        origin: tuple[float, float],
        *,
        model: SensorModel | None = None,
        max_cells: int = DEFAULT_MAX_CELLS,
    ) -> Self:
        """A fixed grid whose cell ``(0, 0)`` has its lower-left corner at world ``origin``.

        ``origin`` is exactly the map YAML ``origin`` (and ``--origin``); the exported map
        keeps it (to the nanometre) when not cropped.
        """
        width = check_count("width", width)
        height = check_count("height", height)
        geometry = GridGeometry(resolution, width, height, origin)
        return cls.on_lattice(geometry, model=model, max_cells=max_cells)

    @classmethod
    def on_lattice(
        cls,
        geometry: GridGeometry,
        *,
        model: SensorModel | None = None,
        max_cells: int = DEFAULT_MAX_CELLS,
    ) -> Self:
        """A fixed, never-observed grid whose cells are exactly those of ``geometry``.

        For a grid that must sit on another's lattice (the same anchor, the same
        arithmetic) rather than at a rounded origin.
        """
        grid = cls.__new__(cls)
        grid._setup(geometry, model, max_cells, False)
        return grid

    @classmethod
    def from_bounds(
        cls,
        xmin: float,
        ymin: float,
        xmax: float,
        ymax: float,
        resolution: float,
        *,
        model: SensorModel | None = None,
        max_cells: int = DEFAULT_MAX_CELLS,
    ) -> Self:
        """A fixed grid with origin ``(xmin, ymin)`` covering at least up to ``(xmax, ymax)``.

        Raises:
            ParameterError: empty or non-finite bounds, or a grid over the size limits.
        """
        res = check_resolution(resolution)
        vals = (xmin, ymin, xmax, ymax)
        if not all(math.isfinite(float(v)) for v in vals) or not (xmin < xmax and ymin < ymax):
            raise ParameterError(
                f"extents must be finite with xmin < xmax and ymin < ymax, got {vals!r}"
            )
        # ceil, forgiving float noise: 10 m at 0.05 m is 200 cells, not 201
        width = max(1, math.ceil((xmax - xmin) / res - 1e-9))
        height = max(1, math.ceil((ymax - ymin) / res - 1e-9))
        check_size(width, height, res, max_cells)
        return cls.from_origin(
            width, height, res, (float(xmin), float(ymin)), model=model, max_cells=max_cells
        )

    # ------------------------------------------------------------------ geometry

    @property
    def geometry(self) -> GridGeometry:
        """Where the stored cells lie in the world (changes when the grid grows)."""
        return self._geometry

    @property
    def resolution(self) -> float:
        """Metres per cell."""
        return self._geometry.resolution

    @property
    def width(self) -> int:
        """Cells along x (columns) of the current storage."""
        return self._geometry.width

    @property
    def height(self) -> int:
        """Cells along y (rows) of the current storage."""
        return self._geometry.height

    # ------------------------------------------------------------------ values

    @property
    def log_odds(self) -> NDArray[np.float32]:
        """Read-only view of the float32 log-odds, ``[y, x]``, NaN = never observed.

        A live view: later insertions show through it; growth replaces the storage.
        """
        view: NDArray[np.float32] = self._log_odds.view()
        view.flags.writeable = False
        return view

    @property
    def occupancy(self) -> NDArray[np.int8]:
        """Read-only int8 ``[y, x]`` array: -1 unknown, else ``round(100 * p)`` (half to even).

        The same encoding as :attr:`GridMap.occupancy <gridmap_cli.core.records.GridMap>`
        (nav_msgs/OccupancyGrid's). Derived from the log-odds (and cached until the next
        update); writing to it raises. The seed contract calls it ``grid``.
        """
        if self._cache is None:
            self._cache = percent(self._log_odds)
            self._cache.flags.writeable = False
        return self._cache

    def probability(self) -> NDArray[np.float64]:
        """Return the occupancy probability of every cell, NaN where never observed."""
        return 1.0 / (1.0 + np.exp(-self._log_odds.astype(np.float64)))

    @property
    def observed_cells(self) -> int:
        """How many cells have been observed at least once."""
        return sum(int(np.count_nonzero(~np.isnan(block))) for block in row_blocks(self._log_odds))

    def _touch(self) -> None:
        self._cache = None

    def release_scratch(self) -> None:
        """Free the per-scan stamps (2 bytes a cell) once no more scans will be inserted.

        Inserting again afterwards works; it allocates them anew.
        """
        self._mark = None

    def __getstate__(self) -> dict[str, object]:
        """Pickle without scratch or cache, and the log-odds as the storage exports them."""
        state = self.__dict__.copy()
        state["_mark"] = None
        state["_cache"] = None
        within = None if self._buffer is self._log_odds else self._buffer
        state["_log_odds"] = export(self._log_odds, within)
        state["_buffer"], state["_window"] = None, (0, 0)
        state.pop("_lattice", None)
        return state

    def __setstate__(self, state: dict[str, object]) -> None:
        """Restore a pickled grid; a window of a reserved array finds that array again."""
        self.__dict__.update(state)
        if "_buffer" not in state:  # pickled before grids had windows
            self._window = (0, 0)
        self._buffer, self._window = _buffer_of(self._log_odds)

    def _adopt(self, log_odds: NDArray[np.float32]) -> None:
        """Make ``log_odds`` (of the grid's shape) the grid's storage."""
        self._log_odds = log_odds
        self._buffer, self._window = _buffer_of(log_odds)
        self._mark = None
        self._touch()

    def _kernel_arrays(self) -> tuple[NDArray[np.float32], GridGeometry]:
        """The array the kernel walks (the whole reservation) and its geometry."""
        buffer = self._buffer
        if buffer is self._log_odds:  # a fixed grid, or one not grown in place
            return buffer, self._geometry
        if buffer is None:  # a window whose reservation is not known: a copy
            self._log_odds = np.ascontiguousarray(self._log_odds)
            self._buffer, self._window = self._log_odds, (0, 0)
            return self._log_odds, self._geometry
        cached = self.__dict__.get("_lattice")
        if cached is not None and cached[0] is self._geometry and cached[1] is buffer \
                and cached[2] == self._window:
            return buffer, cached[3]
        c, r = self._window
        kx, ky = self._geometry.anchor_cell
        bh, bw = buffer.shape
        lattice = self._geometry.resized(bw, bh, (kx + c, ky + r))
        self._lattice = (self._geometry, buffer, self._window, lattice)
        return buffer, lattice

    # ------------------------------------------------------------------ extents

    def _allocate(self, shape: tuple[int, int]) -> NDArray[np.float32]:
        """New log-odds storage of ``shape``, all NaN (a subclass may keep more per cell)."""
        return allocate(shape)

    def ensure_contains(self, xmin: float, ymin: float, xmax: float, ymax: float) -> bool:
        """Grow the storage so that every world point of the box lies in a stored cell.

        Whole cells are added around the existing ones (the lattice anchor never moves, so
        no cell shifts in the world; grid indices of existing cells shift by the cells added
        below/left, and ``geometry.anchor_cell`` with them). A side that must grow grows by at least
        ``chunk_cells`` and half its current size, so repeated growth is amortised.

        Returns:
            Whether the storage grew.

        Raises:
            ParameterError: non-finite box, or the cells needed exceed the size limits
                (checked before allocating).
        """
        vals = (xmin, ymin, xmax, ymax)
        if not all(math.isfinite(float(v)) for v in vals) or xmin > xmax or ymin > ymax:
            raise ParameterError(f"cannot fit the map to the box {vals!r}")
        res = self.resolution
        ax, ay = self._geometry.anchor
        cells = ((xmin - ax) / res, (ymin - ay) / res, (xmax - ax) / res, (ymax - ay) / res)
        if not all(abs(c) < _LARGEST_CELL_INDEX for c in cells):  # also catches overflow
            raise ParameterError(
                f"the box {vals!r} lies more than {_LARGEST_CELL_INDEX:.3g} cells of "
                f"{res:g} m from the grid's anchor {self._geometry.anchor}"
            )
        need = tuple(math.floor(c) for c in cells)
        h, w = self._log_odds.shape
        empty = self._log_odds.size == 0
        kc, kr = self._geometry.anchor_cell
        cur = (-kc, -kr, w - 1 - kc, h - 1 - kr)
        if not empty and (
            cur[0] <= need[0] and cur[1] <= need[1] and need[2] <= cur[2] and need[3] <= cur[3]
        ):
            return False
        if empty:
            lo_x, lo_y, hi_x, hi_y = need
        else:
            lo_x, lo_y = min(cur[0], need[0]), min(cur[1], need[1])
            hi_x, hi_y = max(cur[2], need[2]), max(cur[3], need[3])
        nw, nh = hi_x - lo_x + 1, hi_y - lo_y + 1
        check_size(nw, nh, res, self.max_cells)
        grow = (
            empty or need[0] < cur[0],
            empty or need[1] < cur[1],
            empty or need[2] > cur[2],
            empty or need[3] > cur[3],
        )
        if self.grows_in_place:
            self._widen(lo_x, lo_y, hi_x, hi_y, grow)
            return True
        lo_x, lo_y, nw, nh = self._padded(lo_x, lo_y, nw, nh, grow, (h, w))
        new_log_odds = self._allocate((nh, nw))
        if not empty:
            ox, oy = cur[0] - lo_x, cur[1] - lo_y
            new_log_odds[oy : oy + h, ox : ox + w] = self._log_odds
        self._log_odds = self._buffer = new_log_odds
        self._mark = None
        self._geometry = self._geometry.resized(nw, nh, (-lo_x, -lo_y))
        self._touch()
        return True

    def _padded(self, lo_x: int, lo_y: int, nw: int, nh: int, grow: tuple[bool, ...],
                shape: tuple[int, int]) -> tuple[int, int, int, int]:
        """Cells ``lo_x, lo_y, nw, nh`` with slack on the sides that ``grow``.

        At least ``chunk_cells`` and half of ``shape`` (the storage being outgrown) on each
        side that grows, ``chunk_cells // 2`` all round for a first storage. A reservation
        (:attr:`grows_in_place`) also keeps ``chunk_cells // 2`` on the other sides (room for
        a map's margin), and may reach 4 x ``max_cells`` (only its cells' pages are used).
        An axis whose slack would pass 32767 cells gets none, nor does a storage past the
        budget.
        """
        h, w = shape
        sx = max(self._chunk, w // 2)
        sy = max(self._chunk, h // 2)
        pads = [sx if grow[0] else 0, sy if grow[1] else 0,
                sx if grow[2] else 0, sy if grow[3] else 0]
        if h * w == 0:
            pads = [self._chunk // 2] * 4
        budget = self.max_cells
        if self.grows_in_place:
            pads = [max(pad, self._chunk // 2) for pad in pads]
            budget *= 4
        if nw + pads[0] + pads[2] > MAX_CELLS_PER_SIDE:
            pads[0] = pads[2] = 0
        if nh + pads[1] + pads[3] > MAX_CELLS_PER_SIDE:
            pads[1] = pads[3] = 0
        if (nw + pads[0] + pads[2]) * (nh + pads[1] + pads[3]) > budget:
            pads = [0, 0, 0, 0]
        return lo_x - pads[0], lo_y - pads[1], nw + pads[0] + pads[2], nh + pads[1] + pads[3]

    def _widen(self, lo_x: int, lo_y: int, hi_x: int, hi_y: int,
               grow: tuple[bool, ...] = (True, True, True, True)) -> None:
        """Make the window the lattice cells ``[lo_x, hi_x] x [lo_y, hi_y]`` (it holds the old).

        Reserves a larger array first when the present one has no room for them
        (:meth:`_reserve_more`); the new cells are NaN.
        """
        buffer, lattice = self._kernel_arrays()
        bkx, bky = lattice.anchor_cell  # buffer column and row of lattice cell 0
        bh, bw = buffer.shape
        if not (lo_x + bkx >= 0 and lo_y + bky >= 0 and hi_x + bkx < bw and hi_y + bky < bh):
            self._reserve_more(lo_x, lo_y, hi_x, hi_y, grow)
            buffer, lattice = self._kernel_arrays()
            bkx, bky = lattice.anchor_cell
        x0, y0, x1, y1 = lo_x + bkx, lo_y + bky, hi_x + bkx + 1, hi_y + bky + 1
        h, w = self._log_odds.shape
        c, r = self._window
        if h * w == 0:
            buffer[y0:y1, x0:x1] = np.nan
        else:  # the new cells: rows below and above the old window, then its sides
            buffer[y0:r, x0:x1] = np.nan
            buffer[r + h : y1, x0:x1] = np.nan
            buffer[r : r + h, x0:c] = np.nan
            buffer[r : r + h, c + w : x1] = np.nan
        self._window = (x0, y0)
        self._log_odds = buffer[y0:y1, x0:x1]
        self._geometry = self._geometry.resized(x1 - x0, y1 - y0, (-lo_x, -lo_y))
        self._touch()

    def _reserve_more(self, lo_x: int, lo_y: int, hi_x: int, hi_y: int,
                      grow: tuple[bool, ...]) -> None:
        """Move the cells into a new reservation with room for ``[lo_x, hi_x] x [lo_y, hi_y]``.

        A block of rows at a time, each block's old pages given back before the next (unless
        something outside the grid still views the old array), so the memory in use never
        holds both arrays' cells. The scan stamps start afresh, as after any growth.
        """
        old, lattice = self._kernel_arrays()
        bkx, bky = lattice.anchor_cell
        h, w = self._log_odds.shape
        x0, y0, nw, nh = self._padded(lo_x, lo_y, hi_x - lo_x + 1, hi_y - lo_y + 1, grow,
                                      old.shape)
        new = reserve((nh, nw))
        c, r = self._window
        nc, nr = c - bkx - x0, r - bky - y0  # the old window's place in the new array
        window = self._log_odds
        # the old array's memory is referenced by it and the window (and this call's
        # argument): any more means a view held elsewhere, whose values must stay
        alone = (mapped_pages(old) is not None and old.base is not None
                 and sys.getrefcount(old.base) <= 3)
        # blocks of 4 M cells, and at most a sixteenth of the cells in flight
        step = max(1, min(4 * CONVERT_CHUNK, h * w // 16) // max(1, w))
        for start in range(0, h, step):
            stop = min(h, start + step)
            new[nr + start : nr + stop, nc : nc + w] = window[start:stop]
            if alone:
                release(old, r + stop)
        del window, old
        self._buffer = new
        self._window = (nc, nr)
        self._log_odds = new[nr : nr + h, nc : nc + w]
        self._mark = None

    def observed_bounds(self) -> tuple[int, int, int, int] | None:
        """Return ``(col_min, row_min, col_max, row_max)`` of observed cells, inclusive, or None."""
        rows_seen = np.zeros(self._log_odds.shape[0], dtype=bool)
        cols_seen = np.zeros(self._log_odds.shape[1], dtype=bool)
        start = 0
        for block in row_blocks(self._log_odds):
            observed = ~np.isnan(block)
            rows_seen[start : start + block.shape[0]] = observed.any(axis=1)
            cols_seen |= observed.any(axis=0)
            start += block.shape[0]
        rows = np.flatnonzero(rows_seen)
        if rows.size == 0:
            return None
        cols = np.flatnonzero(cols_seen)
        return int(cols[0]), int(rows[0]), int(cols[-1]), int(rows[-1])

    def to_map(self, margin_cells: int = 1, crop: bool = True, share: bool = False) -> GridMap:
        """Export a :class:`GridMap` for the writers.

        Args:
            margin_cells: unknown cells kept around the observed ones when cropping.
            crop: crop to the observed cells plus the margin (cells beyond the storage are
                added as unknown); ``False`` exports the whole storage. A grid with no
                observed cell is exported whole.
            share: the map's ``log_odds`` is a view of this grid's storage where it can be
                (no copy: for a grid that is discarded afterwards, as a build's is); inserting
                into the grid later would then change the map.

        Returns:
            The map; ``origin`` is the world corner of its cell ``(0, 0)``, on this grid's
            lattice; ``log_odds`` is a float32 copy (a view with ``share``).

        Raises:
            ParameterError: negative margin, or a cropped map over 32767 cells a side.
        """
        m = check_count("margin_cells", margin_cells, minimum=0)
        bounds = self.observed_bounds() if crop else None
        if bounds is None:
            lo = self._log_odds if share else self._log_odds.copy()
            return GridMap(percent(lo), self.resolution, self._geometry.corner(0, 0), lo)
        c0, r0, c1, r1 = bounds[0] - m, bounds[1] - m, bounds[2] + m, bounds[3] + m
        w, h = c1 - c0 + 1, r1 - r0 + 1
        check_size(w, h, self.resolution, max(self.max_cells, w * h))
        inside = c0 >= 0 and r0 >= 0 and c1 < self.width and r1 < self.height
        if share and not inside and self.grows_in_place and self._fits(c0, r0, c1, r1):
            # the margin's cells from the reservation: NaN, as a copy would have them
            kx, ky = self._geometry.anchor_cell
            shift_x, shift_y = max(0, -c0), max(0, -r0)
            self._widen(min(c0, 0) - kx, min(r0, 0) - ky, max(c1, self.width - 1) - kx,
                        max(r1, self.height - 1) - ky)
            c0, c1, r0, r1 = c0 + shift_x, c1 + shift_x, r0 + shift_y, r1 + shift_y
            inside = True
        if share and inside:
            view = self._log_odds[r0 : r1 + 1, c0 : c1 + 1]
            return GridMap(percent(view), self.resolution, self._geometry.corner(c0, r0), view)
        lo = np.full((h, w), np.nan, dtype=np.float32)
        sc0, sr0 = max(c0, 0), max(r0, 0)
        sc1, sr1 = min(c1, self.width - 1), min(r1, self.height - 1)
        lo[sr0 - r0 : sr1 - r0 + 1, sc0 - c0 : sc1 - c0 + 1] = self._log_odds[
            sr0 : sr1 + 1, sc0 : sc1 + 1
        ]
        return GridMap(percent(lo), self.resolution, self._geometry.corner(c0, r0), lo)

    def _fits(self, c0: int, r0: int, c1: int, r1: int) -> bool:
        """Whether storage cells ``[c0, c1] x [r0, r1]`` lie inside the reservation."""
        if self._buffer is None:
            return False
        c, r = self._window
        bh, bw = self._buffer.shape
        return c0 + c >= 0 and r0 + r >= 0 and c1 + c < bw and r1 + r < bh

    def __repr__(self) -> str:
        """Size, resolution, world origin and the seed contract's cell origin."""
        x0, y0 = self._geometry.corner(0, 0)
        return (
            f"OccupancyGrid({self.width} x {self.height} cells at {self.resolution:g} m, "
            f"origin ({x0:g}, {y0:g}) m, seed origin cell {self.origin}"
            f"{', growable' if self.growable else ''})"
        )


def _buffer_of(
    log_odds: NDArray[np.float32],
) -> tuple[NDArray[np.float32] | None, tuple[int, int]]:
    """The C-contiguous array ``log_odds`` is a window of, and the window's ``(col, row)``.

    ``log_odds`` itself when it is C-contiguous; None when its rows are not those of one
    C-contiguous 2-D array (the grid then copies it before the kernel walks it).
    """
    if log_odds.flags.c_contiguous:
        return log_odds, (0, 0)
    root = log_odds.base
    item = log_odds.itemsize
    if (not isinstance(root, np.ndarray) or not root.flags.c_contiguous
            or log_odds.strides[1] != item or log_odds.strides[0] % item):
        return None, (0, 0)
    width = log_odds.strides[0] // item
    offset, rest = divmod(log_odds.ctypes.data - root.ctypes.data, item)
    if width == 0 or rest or root.nbytes % (width * item):
        return None, (0, 0)
    buffer = root.reshape(-1).view(np.float32).reshape(-1, width)
    row, col = divmod(offset, width)
    return buffer, (col, row)
