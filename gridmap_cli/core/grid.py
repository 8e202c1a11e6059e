"""The occupancy grid: log-odds cells, world/grid transforms, scan insertion, growth.

:class:`OccupancyGrid` keeps the contract of the original mapping module
(``OccupancyGrid(width=100, height=100, resolution=0.5)``, ``origin`` = grid cell of world
``(0, 0)``, ``grid[y, x]`` in -1 / 0..100, ``update_cell``, ``world_to_grid``,
``update_from_scan``, ``decay_grid``) with its defects fixed, and adds what an offline map
builder needs: vectorised :meth:`OccupancyGrid.insert_scan` /
:meth:`OccupancyGrid.insert_scans` on the compiled kernel, growth to fit the data in one
streaming pass (:meth:`OccupancyGrid.growing`, :meth:`OccupancyGrid.ensure_contains`) and
export of a cropped :class:`~gridmap_cli.core.records.GridMap` (:meth:`OccupancyGrid.to_map`).
One class with one storage, so one module, longer than most.

Storage is float32 log-odds, NaN = never observed; ``grid`` (int8 percent) is derived from
it, read-only. Cells sit on a fixed world lattice: the *anchor* (world ``(0, 0)`` unless
given) is a cell corner, and growing the grid only adds whole cells around it, so a cell
never moves in the world.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import replace
from types import ModuleType
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gridmap_cli.core.kernel_types import (
    KIND_CLEAR,
    KIND_DROPPED,
    KIND_HIT,
    KIND_NO_RETURN,
    MARK_DTYPE,
    InsertStats,
)
from gridmap_cli.core.records import (
    MAX_CELLS_PER_SIDE,
    GridMap,
    Pose2D,
    PosedScan,
    kernel_batch,
)
from gridmap_cli.core.sensor_model import SensorModel
from gridmap_cli.errors import ParameterError

__all__ = [
    "DEFAULT_MAX_CELLS",
    "MAX_CELLS_PER_SIDE",
    "InsertStats",
    "OccupancyGrid",
    "check_size",
]

DEFAULT_MAX_CELLS = 2**28
"""Default cap on grid storage: 268,435,456 cells, about 1.5 GiB of working memory (float32
log-odds plus a uint16 scratch array), e.g. 16384 x 16384 cells = 819 m square at 0.05 m."""

DEFAULT_CHUNK_CELLS = 64


class LogOddsStorage:
    """Where grids allocate their log-odds array, and what pickling a grid sends for it.

    This default keeps the array in the process's memory and pickles it as it is (an
    unobserved array as its shape only). A process may install another storage with
    :func:`use_storage` (the ray-casting helper process shares its grids' arrays with the
    caller that way instead of copying them through a pipe).
    """

    def allocate(self, shape: tuple[int, int]) -> NDArray[np.float32]:
        """A float32 array of ``shape`` filled with NaN (never observed)."""
        return np.full(shape, np.nan, dtype=np.float32)

    def export(self, log_odds: NDArray[np.float32]) -> object:
        """What a pickled grid holds for ``log_odds`` (unpickles to an equal array)."""
        if _any_observed(log_odds):
            return log_odds
        return _Unobserved(log_odds.shape)


class _Unobserved:
    """A never-observed log-odds array, pickled as its shape."""

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.shape = (int(shape[0]), int(shape[1]))

    def __reduce__(self) -> tuple[object, tuple[object, ...]]:
        return _allocate_unobserved, (self.shape,)


def _allocate_unobserved(shape: tuple[int, int]) -> NDArray[np.float32]:
    return _storage.allocate(shape)


_storage = LogOddsStorage()


def use_storage(storage: LogOddsStorage) -> None:
    """Install where this process's grids allocate and pickle their log-odds arrays."""
    global _storage
    _storage = storage
_CONVERT_CHUNK = 1 << 20  # cells per block when deriving percentages (bounds temporaries)

PoseLike = Pose2D | Sequence[float]


def check_size(width: int, height: int, resolution: float, max_cells: int) -> None:
    """Refuse, before anything is allocated, a grid too big for Nav2 or for memory.

    Raises:
        ParameterError: a side over :data:`MAX_CELLS_PER_SIDE`, or more than ``max_cells``
            cells; the message gives the size in cells and metres and what to change.
    """
    size = (
        f"{width} x {height} cells ({width * resolution:.6g} m x {height * resolution:.6g} m "
        f"at {resolution:g} m/cell)"
    )
    if width > MAX_CELLS_PER_SIDE or height > MAX_CELLS_PER_SIDE:
        raise ParameterError(
            f"the map would be {size}, over the {MAX_CELLS_PER_SIDE} cells a side that Nav2 "
            f"accepts; use a coarser --resolution or smaller extents"
        )
    if width * height > max_cells:
        raise ParameterError(
            f"the map would be {size} = {width * height} cells, over the memory budget of "
            f"{max_cells} cells; use a coarser --resolution, smaller extents or a larger "
            f"max_cells"
        )


def _as_pose(pose: PoseLike) -> tuple[float, float, float]:
    if isinstance(pose, Pose2D):
        return (float(pose.x), float(pose.y), float(pose.yaw))
    try:
        x, y, yaw = pose
        return (float(x), float(y), float(yaw))
    except (TypeError, ValueError) as exc:
        raise ParameterError(
            f"a pose must be a Pose2D or an (x, y, yaw) triple, got {pose!r}"
        ) from exc


def _check_positive_int(name: str, value: object, minimum: int = 1) -> int:
    try:
        v = operator.index(value)  # type: ignore[arg-type]
    except TypeError as exc:
        raise ParameterError(f"{name} must be an integer, got {value!r}") from exc
    if v < minimum:
        raise ParameterError(f"{name} must be at least {minimum}, got {v}")
    return v


def _check_resolution(resolution: object) -> float:
    if isinstance(resolution, bool) or not isinstance(resolution, (int, float, np.floating)):
        raise ParameterError(f"resolution must be a number of metres, got {resolution!r}")
    r = float(resolution)
    if not (math.isfinite(r) and r > 0):
        raise ParameterError(f"resolution must be a positive number of metres, got {r!r}")
    return r


_LARGEST_CELL_INDEX = 2.0**52
"""Cells further than this from the anchor cannot be indexed exactly in float64."""


class OccupancyGrid:
    """A 2-D occupancy grid of float32 log-odds cells.

    Args:
        width: cells along x (columns).
        height: cells along y (rows).
        resolution: metres per cell.
        origin: grid cell ``(gx, gy)`` holding world ``(0, 0)``; default the grid centre
            ``(width // 2, height // 2)``. Cell ``(gx, gy)`` then covers world
            ``[(gx - origin_x) * res, (gx - origin_x + 1) * res)`` along x (likewise y).
        model: sensor model for scan insertion and the clamp; default
            ``SensorModel.from_accuracy(0.9)`` (the original module's accuracy) with
            OctoMap's clamp 0.12 / 0.97.
        max_cells: memory budget in cells (see :data:`DEFAULT_MAX_CELLS`).

    Raises:
        ParameterError: non-positive sizes or resolution, or a grid over the size limits.

    Attributes:
        resolution: metres per cell.
        model: the default :class:`SensorModel`.
        max_cells: the memory budget in cells.
        growable: whether :meth:`insert_scan` grows the grid to fit the data.
    """

    kernel_planes: ClassVar[int] = 1
    """Planes of cells one walk of the kernel updates (see ``raycast.warm_up``)."""

    def __init__(
        self,
        width: int = 100,
        height: int = 100,
        resolution: float = 0.5,
        origin: tuple[int, int] | None = None,
        *,
        model: SensorModel | None = None,
        max_cells: int = DEFAULT_MAX_CELLS,
    ) -> None:
        width = _check_positive_int("width", width)
        height = _check_positive_int("height", height)
        if origin is None:
            k = (width // 2, height // 2)
        else:
            try:
                k = (operator.index(origin[0]), operator.index(origin[1]))
            except (TypeError, IndexError) as exc:
                raise ParameterError(
                    f"origin must be a pair of integer cell indices, got {origin!r}"
                ) from exc
        self._setup(width, height, resolution, (0.0, 0.0), k, model, max_cells, False)

    def _setup(
        self,
        width: int,
        height: int,
        resolution: float,
        anchor: tuple[float, float],
        k: tuple[int, int],
        model: SensorModel | None,
        max_cells: int,
        growable: bool,
        chunk_cells: int = DEFAULT_CHUNK_CELLS,
    ) -> None:
        self.resolution = _check_resolution(resolution)
        self.max_cells = _check_positive_int("max_cells", max_cells)
        if model is None:
            model = SensorModel.from_accuracy(0.9)
        if not isinstance(model, SensorModel):
            raise ParameterError(f"model must be a SensorModel, got {model!r}")
        self.model = model
        ax, ay = (float(anchor[0]), float(anchor[1]))
        if not (math.isfinite(ax) and math.isfinite(ay)):
            raise ParameterError(f"the grid anchor/corner must be finite, got {anchor!r}")
        self._anchor = (ax, ay)
        self.growable = growable
        self._chunk = _check_positive_int("chunk_cells", chunk_cells)
        check_size(width, height, self.resolution, self.max_cells)
        # storage (col, row) of the cell whose lower-left corner is the anchor; it moves
        # when the grid grows left or down
        self._anchor_col, self._anchor_row = int(k[0]), int(k[1])
        # log-odds of every cell from the 0.5 prior, NaN = never observed
        self._log_odds = self._allocate((height, width))
        # per-cell scan stamps for the once-per-scan rule: scratch, made at the first
        # insertion and dropped by release_scratch()
        self._mark: NDArray[np.generic] | None = None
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
    ) -> OccupancyGrid:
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
        grid._setup(0, 0, resolution, anchor, (0, 0), model, max_cells, True, chunk_cells)
        return grid

    @classmethod
    def from_corner(
        cls,
        width: int,
        height: int,
        resolution: float,
        corner: tuple[float, float],
        *,
        model: SensorModel | None = None,
        max_cells: int = DEFAULT_MAX_CELLS,
    ) -> OccupancyGrid:
        """A fixed grid whose cell ``(0, 0)`` has its lower-left corner at world ``corner``.

        ``corner`` is exactly the map YAML ``origin``; the exported map keeps it unchanged
        when not cropped.
        """
        width = _check_positive_int("width", width)
        height = _check_positive_int("height", height)
        grid = cls.__new__(cls)
        grid._setup(width, height, resolution, corner, (0, 0), model, max_cells, False)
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
    ) -> OccupancyGrid:
        """A fixed grid with corner ``(xmin, ymin)`` covering at least up to ``(xmax, ymax)``.

        Raises:
            ParameterError: empty or non-finite bounds, or a grid over the size limits.
        """
        res = _check_resolution(resolution)
        vals = (xmin, ymin, xmax, ymax)
        if not all(math.isfinite(float(v)) for v in vals) or not (xmin < xmax and ymin < ymax):
            raise ParameterError(
                f"extents must be finite with xmin < xmax and ymin < ymax, got {vals!r}"
            )
        # ceil, forgiving float noise: 10 m at 0.05 m is 200 cells, not 201
        width = max(1, math.ceil((xmax - xmin) / res - 1e-9))
        height = max(1, math.ceil((ymax - ymin) / res - 1e-9))
        check_size(width, height, res, max_cells)
        return cls.from_corner(
            width, height, res, (float(xmin), float(ymin)), model=model, max_cells=max_cells
        )

    # ------------------------------------------------------------------ geometry

    @property
    def width(self) -> int:
        """Cells along x (columns) of the current storage."""
        return int(self._log_odds.shape[1])

    @property
    def height(self) -> int:
        """Cells along y (rows) of the current storage."""
        return int(self._log_odds.shape[0])

    @property
    def origin_cell(self) -> tuple[int, int]:
        """Grid cell ``(gx, gy)`` holding world ``(0, 0)`` (may lie outside the grid).

        Not the map YAML's ``origin``, which is a world point: that is :attr:`corner`.
        """
        return self.world_to_grid(0.0, 0.0)

    @property
    def origin(self) -> tuple[int, int]:
        """The original OccupancyGrid module's name for :attr:`origin_cell` (kept for its users)."""
        return self.origin_cell

    @property
    def anchor(self) -> tuple[float, float]:
        """The world point the cell lattice is anchored at (a cell corner)."""
        return self._anchor

    @property
    def corner(self) -> tuple[float, float]:
        """World ``(x, y)`` of the lower-left corner of cell ``(0, 0)`` (the YAML origin)."""
        return self._corner_of(0, 0)

    def _corner_of(self, col: int, row: int) -> tuple[float, float]:
        # Rounded to the nanometre so that -146 cells at 0.05 m is written -7.3, not
        # -7.300000000000001; no cell moves by more than 1e-9 m.
        ax, ay = self._anchor
        return (
            round(ax + (col - self._anchor_col) * self.resolution, 9) + 0.0,
            round(ay + (row - self._anchor_row) * self.resolution, 9) + 0.0,
        )

    def world_to_grid(self, world_x: ArrayLike, world_y: ArrayLike):
        """Return the grid cell ``(gx, gy)`` holding a world point (floor; may be outside).

        ``gx = floor((x - ax) / res) + kx``, which for the default anchor is the original module's
        ``floor(x / res) + origin_x``: world -0.25 at 0.5 m is cell ``origin_x - 1``.
        Scalars give Python ints, arrays give int64 arrays.
        """
        ax, ay = self._anchor
        res = self.resolution
        if np.ndim(world_x) == 0 and np.ndim(world_y) == 0:
            return (
                math.floor((float(world_x) - ax) / res) + self._anchor_col,  # type: ignore[arg-type]
                math.floor((float(world_y) - ay) / res) + self._anchor_row,  # type: ignore[arg-type]
            )
        gx = np.floor((np.asarray(world_x, dtype=np.float64) - ax) / res).astype(np.int64)
        gy = np.floor((np.asarray(world_y, dtype=np.float64) - ay) / res).astype(np.int64)
        return gx + self._anchor_col, gy + self._anchor_row

    def grid_to_world(self, grid_x: ArrayLike, grid_y: ArrayLike):
        """Return the world ``(x, y)`` of the centre of grid cell ``(gx, gy)``."""
        ax, ay = self._anchor
        res = self.resolution
        if np.ndim(grid_x) == 0 and np.ndim(grid_y) == 0:
            return (
                ax + (operator.index(grid_x) - self._anchor_col + 0.5) * res,  # type: ignore[arg-type]
                ay + (operator.index(grid_y) - self._anchor_row + 0.5) * res,  # type: ignore[arg-type]
            )
        gx = np.asarray(grid_x, dtype=np.int64)
        gy = np.asarray(grid_y, dtype=np.int64)
        return ax + (gx - self._anchor_col + 0.5) * res, ay + (gy - self._anchor_row + 0.5) * res

    def in_bounds(self, gx: int, gy: int) -> bool:
        """Whether grid cell ``(gx, gy)`` is stored."""
        return 0 <= gx < self.width and 0 <= gy < self.height

    # ------------------------------------------------------------------ values

    @property
    def log_odds(self) -> NDArray[np.float32]:
        """Read-only view of the float32 log-odds, ``[y, x]``, NaN = never observed.

        A live view: later insertions show through it; growth replaces the storage.
        """
        view = self._log_odds.view()
        view.flags.writeable = False
        return view

    @property
    def grid(self) -> NDArray[np.int8]:
        """Read-only int8 ``[y, x]`` array: -1 unknown, else ``round(100 * p)`` (half to even).

        Derived from the log-odds (and cached until the next update); writing to it raises,
        use :meth:`update_cell` instead.
        """
        if self._cache is None:
            self._cache = _percent(self._log_odds)
            self._cache.flags.writeable = False
        return self._cache

    def probability(self) -> NDArray[np.float64]:
        """Return the occupancy probability of every cell, NaN where never observed."""
        return 1.0 / (1.0 + np.exp(-self._log_odds.astype(np.float64)))

    @property
    def observed_cells(self) -> int:
        """How many cells have been observed at least once."""
        return sum(int(np.count_nonzero(~np.isnan(block))) for block in _row_blocks(self._log_odds))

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
        state["_log_odds"] = _storage.export(self._log_odds)
        return state

    # ------------------------------------------ the original OccupancyGrid module's contract

    def update_cell(self, x: int, y: int, occupied: bool, sensor_accuracy: float = 0.9) -> None:
        """Fuse one observation of grid cell ``(x, y)`` with Bayes' rule (in log-odds).

        Odds start at 1 (p = 0.5) and are multiplied by ``a / (1 - a)`` for an occupied
        observation, divided by it for a free one, then clamped to the model's
        ``[clamp_min, clamp_max]``: a first hit with ``a = 0.9`` gives 90, and a cell never
        locks at 0 or 100. Observations with different accuracies fuse (the odds factors
        multiply). Cells outside the grid are ignored.

        Raises:
            ParameterError: ``sensor_accuracy`` outside ``(0.5, 1)``.
        """
        inc = SensorModel.from_accuracy(sensor_accuracy).hit
        gx, gy = operator.index(x), operator.index(y)
        if not self.in_bounds(gx, gy):
            return
        v = float(self._log_odds[gy, gx])
        v = (0.0 if math.isnan(v) else v) + (inc if occupied else -inc)
        self._log_odds[gy, gx] = min(max(v, self.model.clamp_min), self.model.clamp_max)
        self._touch()

    def update_from_scan(
        self,
        robot_pose: PoseLike,
        scan_data: Iterable[dict],
        *,
        sensor_accuracy: float | None = None,
    ) -> InsertStats:
        """Insert one scan as the original module took it: ``{'inertial_angle', 'base_distance'}``.

        Each bearing is added to the robot heading (``robot_pose = (x, y, theta)``), and the
        scan is inserted with :meth:`insert_scan` (the grid's model, or ``sensor_accuracy``).

        Raises:
            ParameterError: a reading without those keys.
        """
        angles, ranges = [], []
        for i, reading in enumerate(scan_data):
            try:
                angles.append(float(reading["inertial_angle"]))
                ranges.append(float(reading["base_distance"]))
            except (KeyError, TypeError, ValueError) as exc:
                raise ParameterError(
                    f"scan reading #{i} must be a dict with numeric 'inertial_angle' (rad) and "
                    f"'base_distance' (m), got {reading!r}"
                ) from exc
        return self.insert_scan(robot_pose, angles, ranges, sensor_accuracy=sensor_accuracy)

    def decay_grid(self, decay_rate: float = 0.01) -> None:
        """Move every observed cell toward 50 %: ``p <- p + rate * (0.5 - p)``.

        Vectorised and symmetric: a cell at ``p`` and one at ``1 - p`` stay mirror images
        (49 % rises exactly as 51 % falls). Unobserved cells stay unknown.

        Raises:
            ParameterError: ``decay_rate`` outside ``[0, 1]``.
        """
        rate = float(decay_rate)
        if not 0.0 <= rate <= 1.0:
            raise ParameterError(f"decay_rate must be in [0, 1], got {decay_rate!r}")
        flat = self._log_odds.reshape(-1)
        for start in range(0, flat.size, _CONVERT_CHUNK):
            block = flat[start : start + _CONVERT_CHUNK].astype(np.float64)
            p = 1.0 / (1.0 + np.exp(-block))
            p += rate * (0.5 - p)
            flat[start : start + _CONVERT_CHUNK] = np.log(p / (1.0 - p))
        self._touch()

    # ------------------------------------------------------------------ insertion

    def _model_for(self, model: SensorModel | None, sensor_accuracy: float | None) -> SensorModel:
        if model is not None and sensor_accuracy is not None:
            raise ParameterError("give either a sensor model or a sensor_accuracy, not both")
        if model is not None:
            if not isinstance(model, SensorModel):
                raise ParameterError(f"model must be a SensorModel, got {model!r}")
            return model
        if sensor_accuracy is not None:
            acc = SensorModel.from_accuracy(sensor_accuracy)
            return replace(self.model, hit=acc.hit, miss=acc.miss)
        return self.model

    def insert_scan(
        self,
        pose: PoseLike,
        angles: ArrayLike,
        ranges: ArrayLike,
        *,
        range_min: float = 0.0,
        range_max: float = math.inf,
        model: SensorModel | None = None,
        sensor_accuracy: float | None = None,
    ) -> InsertStats:
        """Insert one scan: misses along each beam, a hit at each valid return.

        See :mod:`gridmap_cli.core.raycast` for exactly which cells a beam touches, the
        once-per-scan rule (hits win) and what NaN / inf / out-of-range readings do. A
        :attr:`growable` grid first grows to hold the sensor and every endpoint.

        Args:
            pose: sensor pose in the world, a :class:`Pose2D` or ``(x, y, yaw)``.
            angles: beam bearings (rad) relative to the sensor heading.
            ranges: beam ranges (m), same length.
            range_min: readings below it are dropped.
            range_max: readings at or above it (and ``+inf``) never hit.
            model: sensor model for this scan (default the grid's).
            sensor_accuracy: shortcut for ``SensorModel.from_accuracy`` with the grid's clamp.

        Returns:
            What the insertion did.

        Raises:
            ParameterError: mismatched arrays, NaN range limits, both ``model`` and
                ``sensor_accuracy``, or growth past the size limits.
        """
        a = np.ascontiguousarray(angles, dtype=np.float64).reshape(-1)
        r = np.ascontiguousarray(ranges, dtype=np.float64).reshape(-1)
        if a.shape != r.shape:
            raise ParameterError(
                f"angles and ranges must have the same length, got {a.size} and {r.size}"
            )
        poses = np.array([_as_pose(pose)], dtype=np.float64)
        offsets = np.array([0, r.size], dtype=np.int64)
        return self._insert(
            poses, offsets, a, r, _limits(range_min, 1), _limits(range_max, 1), model,
            sensor_accuracy,
        )  # fmt: skip

    def insert_scans(
        self,
        poses: Sequence[PoseLike] | NDArray[np.float64],
        angles: ArrayLike | Sequence[ArrayLike],
        ranges: NDArray[np.float64] | Sequence[ArrayLike],
        *,
        range_min: ArrayLike = 0.0,
        range_max: ArrayLike = math.inf,
        model: SensorModel | None = None,
        sensor_accuracy: float | None = None,
    ) -> InsertStats:
        """Insert many scans in one kernel call (same result as one :meth:`insert_scan` each).

        Args:
            poses: ``N`` sensor poses (``(N, 3)`` array or a sequence of :class:`Pose2D`).
            angles: one ``(B,)`` array shared by all scans, an ``(N, B)`` array, or a
                sequence of ``N`` arrays.
            ranges: an ``(N, B)`` array or a sequence of ``N`` arrays (lengths may differ).
            range_min: scalar or ``(N,)``.
            range_max: scalar or ``(N,)``.
            model: as in :meth:`insert_scan`.
            sensor_accuracy: as in :meth:`insert_scan`.

        Returns:
            Summed stats.
        """
        if isinstance(poses, np.ndarray):
            p = np.ascontiguousarray(poses, dtype=np.float64).reshape(-1, 3)
        else:
            p = np.array([_as_pose(q) for q in poses], dtype=np.float64).reshape(-1, 3)
        n = p.shape[0]
        if isinstance(ranges, np.ndarray) and ranges.ndim == 2:
            rows = [np.asarray(row, dtype=np.float64) for row in ranges]
        else:
            rows = [np.asarray(row, dtype=np.float64).reshape(-1) for row in ranges]
        if len(rows) != n:
            raise ParameterError(f"{n} poses but {len(rows)} rows of ranges")
        counts = np.array([row.size for row in rows], dtype=np.int64)
        offsets = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(counts, out=offsets[1:])
        flat_r = np.concatenate(rows) if rows else np.empty(0)
        if not isinstance(angles, np.ndarray) and all(np.ndim(a) == 0 for a in angles):  # type: ignore[union-attr]
            angles = np.asarray(angles, dtype=np.float64)  # a list of floats: shared
        if isinstance(angles, np.ndarray) and angles.ndim == 1:
            if not np.all(counts == angles.size):
                raise ParameterError(
                    f"shared angles have {angles.size} beams but scans have {sorted(set(counts))}"
                )
            flat_a = np.tile(np.asarray(angles, dtype=np.float64), n)
        else:
            arows = [np.asarray(row, dtype=np.float64).reshape(-1) for row in angles]  # type: ignore[union-attr]
            if [row.size for row in arows] != counts.tolist():
                raise ParameterError("angles and ranges of each scan must have the same length")
            flat_a = np.concatenate(arows) if arows else np.empty(0)
        return self._insert(
            p, offsets, np.ascontiguousarray(flat_a), np.ascontiguousarray(flat_r),
            _limits(range_min, n), _limits(range_max, n), model, sensor_accuracy,
        )  # fmt: skip

    def insert_posed_scans(
        self, scans: Iterable[PosedScan], *, model: SensorModel | None = None
    ) -> InsertStats:
        """Insert a batch of :class:`PosedScan` records in one kernel call (their own limits)."""
        batch = list(scans)
        if not batch:
            return InsertStats()
        poses, angles, ranges, range_min, range_max = kernel_batch(batch)
        return self.insert_scans(poses, angles, ranges, range_min=range_min,
                                 range_max=range_max, model=model)

    def _insert(self, poses, offsets, angles, ranges, rmin, rmax, model, sensor_accuracy):
        raycast = _kernel()
        m = self._model_for(model, sensor_accuracy)
        ex, ey, kind, counts, bbox = raycast.classify_beams(
            poses, offsets, angles, ranges, rmin, rmax, m.clear_no_return
        )
        if self.growable and bbox[0] <= bbox[2]:
            self.ensure_contains(*bbox)
        n_ins = int(counts[KIND_HIT] + counts[KIND_CLEAR])
        hits = misses = 0
        if n_ins and self._log_odds.size:
            if self._mark is None:
                self._mark = np.zeros(self._log_odds.shape, dtype=MARK_DTYPE)
            self._scan_id, hits, misses = raycast.insert_beams(
                self._log_odds, self._mark, self._scan_id, np.ascontiguousarray(poses[:, :2]),
                offsets, ex, ey, kind,
                (*self._anchor, self.resolution, self._anchor_col, self._anchor_row),
                (m.hit, m.miss, m.clamp_min, m.clamp_max),
            )  # fmt: skip
            self._touch()
        return InsertStats(
            scans=int(poses.shape[0]),
            beams=int(ranges.size),
            hit_beams=int(counts[KIND_HIT]),
            no_return_beams=int(counts[KIND_CLEAR] + counts[KIND_NO_RETURN]),
            cleared_beams=int(counts[KIND_CLEAR]),
            dropped_beams=int(counts[KIND_DROPPED]),
            hit_updates=hits,
            miss_updates=misses,
        )

    # ------------------------------------------------------------------ extents

    def _allocate(self, shape: tuple[int, int]) -> NDArray[np.float32]:
        """New log-odds storage of ``shape``, all NaN (a subclass may keep more per cell)."""
        return _storage.allocate(shape)

    def ensure_contains(self, xmin: float, ymin: float, xmax: float, ymax: float) -> bool:
        """Grow the storage so that every world point of the box lies in a stored cell.

        Whole cells are added around the existing ones (the lattice anchor never moves, so
        no cell shifts in the world; grid indices of existing cells shift by the cells added
        below/left, and :attr:`origin` with them). A side that must grow grows by at least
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
        ax, ay = self._anchor
        cells = ((xmin - ax) / res, (ymin - ay) / res, (xmax - ax) / res, (ymax - ay) / res)
        if not all(abs(c) < _LARGEST_CELL_INDEX for c in cells):  # also catches overflow
            raise ParameterError(
                f"the box {vals!r} lies more than {_LARGEST_CELL_INDEX:.3g} cells of "
                f"{res:g} m from the grid's anchor {self._anchor}"
            )
        need = tuple(math.floor(c) for c in cells)
        h, w = self._log_odds.shape
        empty = self._log_odds.size == 0
        kc, kr = self._anchor_col, self._anchor_row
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
        # slack on the sides that grow
        sx = max(self._chunk, w // 2)
        sy = max(self._chunk, h // 2)
        grow = [
            empty or need[0] < cur[0],
            empty or need[1] < cur[1],
            empty or need[2] > cur[2],
            empty or need[3] > cur[3],
        ]
        pads = [
            sx if grow[0] else 0,
            sy if grow[1] else 0,
            sx if grow[2] else 0,
            sy if grow[3] else 0,
        ]
        if empty:
            pads = [self._chunk // 2] * 4
        pw = nw + pads[0] + pads[2]
        ph = nh + pads[1] + pads[3]
        if pw > MAX_CELLS_PER_SIDE or ph > MAX_CELLS_PER_SIDE or pw * ph > self.max_cells:
            pads = [0, 0, 0, 0]
        lo_x -= pads[0]
        lo_y -= pads[1]
        nw += pads[0] + pads[2]
        nh += pads[1] + pads[3]
        new_log_odds = self._allocate((nh, nw))
        if not empty:
            ox, oy = cur[0] - lo_x, cur[1] - lo_y
            new_log_odds[oy : oy + h, ox : ox + w] = self._log_odds
        self._log_odds = new_log_odds
        self._mark = None
        self._anchor_col, self._anchor_row = -lo_x, -lo_y
        self._touch()
        return True

    def observed_bounds(self) -> tuple[int, int, int, int] | None:
        """Return ``(col_min, row_min, col_max, row_max)`` of observed cells, inclusive, or None."""
        rows_seen = np.zeros(self._log_odds.shape[0], dtype=bool)
        cols_seen = np.zeros(self._log_odds.shape[1], dtype=bool)
        start = 0
        for block in _row_blocks(self._log_odds):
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
        m = _check_positive_int("margin_cells", margin_cells, minimum=0)
        bounds = self.observed_bounds() if crop else None
        if bounds is None:
            lo = self._log_odds if share else self._log_odds.copy()
            return GridMap(_percent(lo), self.resolution, self.corner, lo)
        c0, r0, c1, r1 = bounds[0] - m, bounds[1] - m, bounds[2] + m, bounds[3] + m
        w, h = c1 - c0 + 1, r1 - r0 + 1
        check_size(w, h, self.resolution, max(self.max_cells, w * h))
        inside = c0 >= 0 and r0 >= 0 and c1 < self.width and r1 < self.height
        if share and inside:
            view = self._log_odds[r0 : r1 + 1, c0 : c1 + 1]
            return GridMap(_percent(view), self.resolution, self._corner_of(c0, r0), view)
        lo = np.full((h, w), np.nan, dtype=np.float32)
        sc0, sr0 = max(c0, 0), max(r0, 0)
        sc1, sr1 = min(c1, self.width - 1), min(r1, self.height - 1)
        lo[sr0 - r0 : sr1 - r0 + 1, sc0 - c0 : sc1 - c0 + 1] = self._log_odds[
            sr0 : sr1 + 1, sc0 : sc1 + 1
        ]
        return GridMap(_percent(lo), self.resolution, self._corner_of(c0, r0), lo)

    def __repr__(self) -> str:
        """Size, resolution and corner."""
        x0, y0 = self.corner
        return (
            f"OccupancyGrid({self.width} x {self.height} cells at {self.resolution:g} m, "
            f"corner ({x0:g}, {y0:g}), origin cell {self.origin}"
            f"{', growable' if self.growable else ''})"
        )


def _kernel() -> ModuleType:
    """The ray-casting kernel module, imported at the first insertion.

    Not with the grid: a process that only builds, exports or receives grids never loads
    numba.
    """
    global _raycast
    if _raycast is None:
        from gridmap_cli.core import raycast

        _raycast = raycast
    return _raycast


_raycast: ModuleType | None = None


def _limits(value: ArrayLike, n: int) -> NDArray[np.float64]:
    if isinstance(value, (float, int)):  # the per-scan fast path
        if value != value:
            raise ParameterError("range_min and range_max must be numbers, not NaN")
        return np.array((float(value),)) if n == 1 else np.full(n, float(value))
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    arr = np.ascontiguousarray(arr.reshape(-1))
    if arr.size != n:
        raise ParameterError(f"range limits: expected 1 or {n} values, got {arr.size}")
    if np.isnan(arr).any():
        raise ParameterError("range_min and range_max must be numbers, not NaN")
    return arr


def _percent(log_odds: NDArray[np.float32]) -> NDArray[np.int8]:
    """int8 percent occupied, -1 where NaN; computed in row blocks to bound temporaries."""
    out = np.empty(log_odds.shape, dtype=np.int8)
    start = 0
    for block in _row_blocks(log_odds):
        values = block.astype(np.float64)
        pct = np.rint(100.0 / (1.0 + np.exp(-values)))
        out[start : start + block.shape[0]] = np.where(np.isnan(values), -1, pct)
        start += block.shape[0]
    return out


def _row_blocks(array: NDArray[np.generic]) -> Iterator[NDArray[np.generic]]:
    """Views of consecutive rows of ``array``, about :data:`_CONVERT_CHUNK` cells each."""
    step = max(1, _CONVERT_CHUNK // max(1, array.shape[1]))
    for start in range(0, array.shape[0], step):
        yield array[start : start + step]


def _any_observed(log_odds: NDArray[np.float32]) -> bool:
    return any(not np.isnan(block).all() for block in _row_blocks(log_odds))
