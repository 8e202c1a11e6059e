"""Scan insertion: how scans reach the compiled kernel (a mixin of ``OccupancyGrid``).

:class:`ScanInsertion` is the grid's one way in for laser scans: :meth:`~ScanInsertion.insert_scan`
(one scan), :meth:`~ScanInsertion.insert_scans` (many in one kernel call) and
:meth:`~ScanInsertion.insert_posed_scans` (a build's :class:`~gridmap_cli.core.records.PosedScan`
records) all flatten their scans and end in ``_insert``, which classifies the beams, grows a
growable grid to hold them and walks them into the log-odds with
:func:`gridmap_cli.core.raycast.insert_beams` on the grid's
:class:`~gridmap_cli.core.geometry.GridGeometry`. The kernel module (and numba) is imported
at the first insertion, not with the grid.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import replace
from types import ModuleType
from typing import TYPE_CHECKING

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
from gridmap_cli.core.records import Pose2D, PosedScan, kernel_batch
from gridmap_cli.core.sensor_model import SensorModel
from gridmap_cli.errors import ParameterError

if TYPE_CHECKING:
    from gridmap_cli.core.geometry import GridGeometry

__all__ = ["PoseLike", "ScanInsertion"]

PoseLike = Pose2D | Sequence[float]

MARK_MAX = int(np.iinfo(MARK_DTYPE).max)
"""The last scan id a stamp can hold."""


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


class ScanInsertion:
    """Insertion of laser scans through the compiled kernel (a mixin of ``OccupancyGrid``)."""

    if TYPE_CHECKING:
        _geometry: GridGeometry
        _log_odds: NDArray[np.float32]
        _mark: NDArray[np.uint16] | None
        _scan_id: int
        model: SensorModel
        growable: bool

        def ensure_contains(  # noqa: D102 (OccupancyGrid's)
            self, xmin: float, ymin: float, xmax: float, ymax: float
        ) -> bool: ...
        def _touch(self) -> None: ...
        def _kernel_arrays(self) -> tuple[NDArray[np.float32], GridGeometry]: ...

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
        angles: NDArray[np.generic] | Sequence[ArrayLike],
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
        if not isinstance(angles, np.ndarray) and all(np.ndim(a) == 0 for a in angles):
            angles = np.asarray(angles, dtype=np.float64)  # a list of floats: shared
        if isinstance(angles, np.ndarray) and angles.ndim == 1:
            if not np.all(counts == angles.size):
                raise ParameterError(
                    f"shared angles have {angles.size} beams but scans have {sorted(set(counts))}"
                )
            flat_a = np.tile(np.asarray(angles, dtype=np.float64), n)
        else:
            arows = [np.asarray(row, dtype=np.float64).reshape(-1) for row in angles]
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

    def _insert(
        self,
        poses: NDArray[np.float64],
        offsets: NDArray[np.int64],
        angles: NDArray[np.float64],
        ranges: NDArray[np.float64],
        rmin: NDArray[np.float64],
        rmax: NDArray[np.float64],
        model: SensorModel | None,
        sensor_accuracy: float | None,
    ) -> InsertStats:
        """Classify the flat beams, grow to hold them, and walk them into the log-odds."""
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
            # the whole reservation, so that the kernel's arithmetic is a fixed grid's
            cells, lattice = self._kernel_arrays()
            if self._scan_id + poses.shape[0] > MARK_MAX:
                # fresh stamps here rather than the kernel's zeroing of every stamp: only
                # the pages scans touch take memory (the same cells either way)
                self._mark, self._scan_id = None, 0
            if self._mark is None:
                self._mark = np.zeros(cells.shape, dtype=MARK_DTYPE)
            self._scan_id, hits, misses = raycast.insert_beams(
                cells, self._mark, self._scan_id, np.ascontiguousarray(poses[:, :2]),
                offsets, ex, ey, kind,
                lattice,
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
