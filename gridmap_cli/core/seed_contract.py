"""The seed contract: the API of the mapping module gridmap grew from, kept with its defects fixed.

gridmap began as the rewrite of one robot project's mapping module,
``mapping/occupancy_grid.py`` with its class ``OccupancyGrid`` (described in
``../shared/seed/occupancy_grid_module.md``, its defects in ``defects.md`` beside it).
That module is *the seed*, and its API is **the seed contract**; the robot whose records
(``{"position": {"angle": deg, "distance": mm}}``) fed it is *the seed robot*. Everywhere
else in gridmap, "seed" alone means a random seed.

:class:`SeedContract` is the seed contract's one home: the methods and names
:class:`~gridmap_cli.core.grid.OccupancyGrid` keeps for the seed's users, with the
behaviour ``tests/core/test_seed_contract.py`` pins (each test names the defect it fixes):

* ``OccupancyGrid(width=100, height=100, resolution=0.5)``: world ``(0, 0)`` at the
  corner of the centre cell ``(width // 2, height // 2)``;
* :attr:`~SeedContract.origin`: the grid **cell** holding world ``(0, 0)``. This is the
  seed contract's name; everywhere else in gridmap an origin is a world point, the
  lower-left corner of cell ``(0, 0)`` (:attr:`GridGeometry.origin
  <gridmap_cli.core.geometry.GridGeometry.origin>`, the YAML ``origin``, ``--origin``);
* :attr:`~SeedContract.grid`: the int8 ``[y, x]`` percent array (-1 unknown), which the
  grid calls :attr:`~gridmap_cli.core.grid.OccupancyGrid.occupancy`;
* :meth:`~SeedContract.world_to_grid`, :meth:`~SeedContract.update_cell`,
  :meth:`~SeedContract.update_from_scan` (the seed's ``scan_data`` dicts) and
  :meth:`~SeedContract.decay_grid`.

gridmap's own build never calls them: it uses the grid's geometry and scan insertion.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gridmap_cli.core.geometry import GridGeometry
from gridmap_cli.core.grid_storage import DEFAULT_MAX_CELLS, check_count, row_blocks
from gridmap_cli.core.kernel_types import InsertStats
from gridmap_cli.core.sensor_model import SensorModel
from gridmap_cli.errors import ParameterError

if TYPE_CHECKING:
    from gridmap_cli.core.grid_insertion import PoseLike

__all__ = ["SEED_ACCURACY", "SeedContract"]

SEED_ACCURACY = 0.9
"""The seed's default sensor accuracy (``update_cell(..., sensor_accuracy=0.9)``)."""


class SeedContract:
    """The seed contract's constructor, names and methods (a mixin of ``OccupancyGrid``).

    Args:
        width: cells along x (columns).
        height: cells along y (rows).
        resolution: metres per cell.
        origin: the seed contract's cell origin: grid cell ``(gx, gy)`` whose lower-left
            corner is world ``(0, 0)``; default the grid centre ``(width // 2,
            height // 2)``. Cell ``(gx, gy)`` then covers world
            ``[(gx - origin_x) * res, (gx - origin_x + 1) * res)`` along x (likewise y).
        model: sensor model for scan insertion and the clamp; default
            ``SensorModel.from_accuracy(0.9)`` (the seed's accuracy) with OctoMap's clamp
            0.12 / 0.97.
        max_cells: memory budget in cells (see
            :data:`~gridmap_cli.core.grid_storage.DEFAULT_MAX_CELLS`).

    Raises:
        ParameterError: non-positive sizes or resolution, or a grid over the size limits.
    """

    if TYPE_CHECKING:
        _geometry: GridGeometry
        _log_odds: NDArray[np.float32]
        model: SensorModel

        def _setup(self, geometry: GridGeometry, model: SensorModel | None, max_cells: int,
                   growable: bool) -> None: ...
        def _touch(self) -> None: ...
        @property
        def occupancy(self) -> NDArray[np.int8]: ...  # noqa: D102 (OccupancyGrid's)
        def insert_scan(  # noqa: D102 (ScanInsertion's)
            self, pose: PoseLike, angles: ArrayLike, ranges: ArrayLike, *,
            range_min: float = 0.0, range_max: float = math.inf,
            model: SensorModel | None = None, sensor_accuracy: float | None = None,
        ) -> InsertStats: ...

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
        width = check_count("width", width)
        height = check_count("height", height)
        if origin is None:
            cell = (width // 2, height // 2)
        else:
            try:
                cell = (operator.index(origin[0]), operator.index(origin[1]))
            except (TypeError, IndexError) as exc:
                raise ParameterError(
                    f"origin must be a pair of integer cell indices, got {origin!r}"
                ) from exc
        geometry = GridGeometry(resolution, width, height, (0.0, 0.0), cell)
        self._setup(geometry, model, max_cells, False)

    @property
    def origin(self) -> tuple[int, int]:
        """The seed contract's origin: grid cell ``(gx, gy)`` holding world ``(0, 0)``.

        A cell index (it may lie outside the grid, and moves when the grid grows left or
        down). The world lower-left corner of the grid is ``geometry.origin``.
        """
        return self._geometry.cell(0.0, 0.0)

    @property
    def grid(self) -> NDArray[np.int8]:
        """The seed contract's name for :attr:`~gridmap_cli.core.grid.OccupancyGrid.occupancy`.

        Read-only ``[y, x]`` int8: -1 unknown, else ``round(100 * p)``; write through
        :meth:`update_cell`.
        """
        return self.occupancy

    def world_to_grid(self, world_x: ArrayLike, world_y: ArrayLike) -> Any:
        """Return the grid cell ``(gx, gy)`` holding a world point (floor; may be outside).

        ``gx = floor(x / res) + origin_x`` for a grid made by the seed contract's
        constructor (the seed truncated toward zero): world -0.25 at 0.5 m is cell
        ``origin_x - 1``. Scalars give Python ints, arrays int64 arrays
        (:meth:`GridGeometry.cell <gridmap_cli.core.geometry.GridGeometry.cell>` and
        ``cells``).
        """
        if np.ndim(world_x) == 0 and np.ndim(world_y) == 0:
            return self._geometry.cell(float(np.asarray(world_x)), float(np.asarray(world_y)))
        return self._geometry.cells(world_x, world_y)

    def update_cell(self, x: int, y: int, occupied: bool, sensor_accuracy: float = SEED_ACCURACY
                    ) -> None:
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
        if not self._geometry.contains(gx, gy):
            return
        v = float(self._log_odds[gy, gx])
        v = (0.0 if math.isnan(v) else v) + (inc if occupied else -inc)
        self._log_odds[gy, gx] = min(max(v, self.model.clamp_min), self.model.clamp_max)
        self._touch()

    def update_from_scan(
        self,
        robot_pose: PoseLike,
        scan_data: Iterable[Mapping[str, Any]],
        *,
        sensor_accuracy: float | None = None,
    ) -> InsertStats:
        """Insert one scan as the seed took it: ``{'inertial_angle', 'base_distance'}`` dicts.

        Each bearing is added to the robot heading (``robot_pose = (x, y, theta)``), and the
        scan is inserted with ``insert_scan`` (the grid's model, or ``sensor_accuracy``).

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
        # in blocks of rows, in place: the storage may be a window of a larger array
        for block in row_blocks(self._log_odds):
            p = 1.0 / (1.0 + np.exp(-block.astype(np.float64)))
            p += rate * (0.5 - p)
            block[...] = np.log(p / (1.0 - p))
        self._touch()
