"""Ray casting during a build: batches of posed scans go to the kernel on a worker thread.

The kernel releases the GIL, so ray casting of one batch overlaps the decoding and pose
resolution of the next. The worker thread either calls the kernel itself (``"thread"``)
or drives a helper process that does (``"process"``, see
:mod:`~gridmap_cli.mapping.kernel_process`): then the build's process never loads numba and
shares no GIL with the kernel. With no core to spare (a part on a local Dask cluster of a
worker per core), ``"inline"`` calls the kernel in the caller's own thread. Also here: the
compact per-scan trajectory a build keeps.
"""

from __future__ import annotations

import sys
import threading
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.records import Pose2D, PosedScan, kernel_batch
from gridmap_cli.errors import InputError, ParameterError
from gridmap_cli.mapping.kernel_process import KernelProcess, start_helper
from gridmap_cli.mapping.settings import BuildStats, ModelSettings, ProgressCallback

if TYPE_CHECKING:
    from gridmap_cli.core.grid import OccupancyGrid
    from gridmap_cli.core.sensor_model import SensorModel

BATCH_SCANS = 128

_HANDOVER = "the grid handed to the helper process"  # the in-flight entry of its start
STAMP_RANGE_NS = (-(2**63), 2**63 - 1)
"""Stamps a trajectory can hold (int64 nanoseconds: the years 1677 to 2262)."""


class Trajectory:
    """The base pose of every scan used, kept compactly: 32 bytes a scan in numpy chunks.

    This is the one thing a build keeps per scan (an hour of 40 Hz scans is 4.6 MB).
    Iterating yields ``(stamp_ns, Pose2D)`` pairs, as the trajectory writer takes them.
    The newest poses (fewer than :attr:`CHUNK`) wait in two lists, columns of plain
    floats and ints, and become a chunk when there are :attr:`CHUNK` of them: a pose a
    scan written into a numpy row one at a time cost a microsecond each.
    """

    CHUNK = 4096

    def __init__(self) -> None:
        self._chunks: list[NDArray[np.float64]] = []  # full chunks, (CHUNK, 3)
        self._stamps: list[NDArray[np.int64]] = []
        self._poses: list[float] = []  # x, y, yaw of the poses after the chunks
        self._times: list[int] = []  # their stamps

    @classmethod
    def from_arrays(cls, stamps: NDArray[np.int64], poses: NDArray[np.float64]) -> Trajectory:
        """The trajectory of ``(N,)`` stamps and ``(N, 3)`` poses (as :meth:`arrays` gives)."""
        trajectory = cls()
        full = len(stamps) - len(stamps) % cls.CHUNK
        for start in range(0, full, cls.CHUNK):
            trajectory._chunks.append(np.array(poses[start : start + cls.CHUNK],
                                               dtype=np.float64))
            trajectory._stamps.append(np.array(stamps[start : start + cls.CHUNK],
                                               dtype=np.int64))
        trajectory._poses = np.asarray(poses[full:], dtype=np.float64).reshape(-1).tolist()
        trajectory._times = np.asarray(stamps[full:], dtype=np.int64).tolist()
        return trajectory

    def append(self, stamp_ns: int, pose: Pose2D) -> None:
        """Add one pose."""
        times = self._times
        times.append(stamp_ns)
        self._poses += (pose.x, pose.y, pose.yaw)
        if len(times) == self.CHUNK:
            self._seal()

    def _seal(self) -> None:
        """The waiting poses as a chunk (what a row written at a time held)."""
        self._chunks.append(np.array(self._poses, dtype=np.float64).reshape(-1, 3))
        self._stamps.append(np.array(self._times, dtype=np.int64))
        self._poses, self._times = [], []

    def __len__(self) -> int:
        return len(self._chunks) * self.CHUNK + len(self._times)

    def _tail(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        return (np.array(self._times, dtype=np.int64),
                np.array(self._poses, dtype=np.float64).reshape(-1, 3))

    def arrays(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """``(stamps_ns, poses)``: an ``(N,)`` int64 and an ``(N, 3)`` x, y, yaw array."""
        if not len(self):
            return np.empty(0, dtype=np.int64), np.empty((0, 3))
        stamps, poses = self._tail()
        return np.concatenate([*self._stamps, stamps]), np.concatenate([*self._chunks, poses])

    def __iter__(self) -> Iterator[tuple[int, Pose2D]]:
        for stamps, poses in (*zip(self._stamps, self._chunks, strict=True), self._tail()):
            for i in range(len(stamps)):
                x, y, yaw = poses[i]
                yield int(stamps[i]), Pose2D(float(x), float(y), float(yaw))

    def __getitem__(self, index: int) -> tuple[int, Pose2D]:
        n = len(self)
        if not -n <= index < n:
            raise IndexError(index)
        index %= n
        chunk, i = divmod(index, self.CHUNK)
        if chunk == len(self._chunks):
            x, y, yaw = self._poses[3 * i : 3 * i + 3]
            return int(self._times[i]), Pose2D(float(x), float(y), float(yaw))
        x, y, yaw = self._chunks[chunk][i]
        return int(self._stamps[chunk][i]), Pose2D(float(x), float(y), float(yaw))


_SWITCH_LOCK = threading.Lock()
_SWITCH_USERS = [0, 0.005]  # builds running, the interval to restore when none is


@contextmanager
def short_switch_interval() -> Iterator[None]:
    """Lower the GIL switch interval while builds run (reference-counted, thread-safe).

    The kernel thread must get the GIL back quickly after each compiled call, or it
    idles for the default 5 ms while the reader thread runs Python.
    """
    with _SWITCH_LOCK:
        if _SWITCH_USERS[0] == 0:
            _SWITCH_USERS[1] = sys.getswitchinterval()
            sys.setswitchinterval(min(_SWITCH_USERS[1], 5e-5))
        _SWITCH_USERS[0] += 1
    try:
        yield
    finally:
        with _SWITCH_LOCK:
            _SWITCH_USERS[0] -= 1
            if _SWITCH_USERS[0] == 0:
                sys.setswitchinterval(_SWITCH_USERS[1])


def _load_kernel(planes: int) -> None:
    """Import the kernel (numba) and load its compiled code for grids of ``planes``."""
    from gridmap_cli.core import raycast

    raycast.warm_up(planes)


class _InlineExecutor:
    """The one method of an executor that :class:`BatchInserter` uses, run in the caller."""

    def submit(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Future[Any]:
        future: Future[Any] = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except Exception as err:  # handed over as a thread's would be
            future.set_exception(err)
        return future

    def shutdown(self, wait: bool = True) -> None:
        """Nothing runs in the background."""


def shared_angles(angles: list[NDArray[np.float64]], ranges: list[NDArray[np.float64]],
                  ) -> NDArray[np.float64] | None:
    """The one angles array a batch's scans share (each ``ranges`` row its length), or None.

    A log's scans of one topic mostly share one angles array (the readers make it once),
    and ``OccupancyGrid.insert_scans`` flattens a shared one with one ``np.tile``, not a
    concatenation of ``N`` arrays each checked and reshaped: the same beams.
    """
    first = angles[0] if angles else None
    if first is None or first.ndim != 1 or not all(a is first for a in angles):
        return None
    if not all(r.shape == first.shape for r in ranges):
        return None
    return first


def stacked(angles: list[NDArray[np.float64]], ranges: list[NDArray[np.float64]],
            ) -> tuple[Any, Any]:
    """A batch's angles and ranges as one array each, when its scans share one angles array.

    What goes to a helper process is pickled: one ``(N, B)`` array of ranges and the one
    angles array cost a single copy each, where ``N`` arrays cost their pickling each
    (0.15 s of CPU on the two sides for the 13,352 scans of intel.orig.bag).
    ``OccupancyGrid.insert_scans`` takes both forms and flattens them to the same beams,
    so the map is the same. Scans with angles of their own (several topics in one batch,
    lengths that differ) keep the lists.
    """
    first = shared_angles(angles, ranges)
    if first is None:
        return angles, ranges
    return first, np.stack(ranges)


class BatchInserter:
    """Batches posed scans into kernel calls on a worker thread, and keeps the trajectory.

    The kernel releases the GIL, so ray casting of one batch overlaps the decoding and pose
    resolution of the next: on two cores a build costs little more than reading the log.
    At most ``max_in_flight`` batches (and, for a helper, ``MAX_IN_FLIGHT_BYTES`` of
    ranges) wait, so memory stays bounded. One sensor model per batch (per scan topic when
    topics have their own accuracy).

    ``kernel`` is ``"thread"`` (the worker thread calls the kernel on ``grid``),
    ``"process"`` (it drives a new :class:`~gridmap_cli.mapping.kernel_process.KernelProcess`
    holding the grid; if no helper can be started, it falls back to ``"thread"``), a
    helper already started (the same, with that helper; :meth:`close` ends it) or ``"inline"``
    (no worker thread: each batch is ray-cast when it is full, in the caller's thread). In
    every case :meth:`result` returns the grid with everything inserted.
    """

    MAX_IN_FLIGHT = 2
    #: Batches queued for a helper process: enough to cover its start-up (0.4 s of
    #: decoding), within a bound on their ranges' bytes (angles are mostly shared).
    MAX_IN_FLIGHT_PROCESS = 32
    MAX_IN_FLIGHT_BYTES = 16 << 20

    def __init__(self, new_grid: Callable[[], OccupancyGrid], models: dict[str, SensorModel],
                 settings: ModelSettings, on_progress: ProgressCallback | None,
                 kernel: str | KernelProcess = "thread") -> None:
        # in-process only: a helper process makes and holds its own
        self.grid: OccupancyGrid | None = None
        self.models = models
        self.settings = settings
        self.on_progress = on_progress
        self.stats = BuildStats()
        self.trajectory = Trajectory()
        self.batches: dict[int, list[PosedScan]] = {}  # one per sensor model (id)
        self.hit_beams = 0
        self.worker: ThreadPoolExecutor | _InlineExecutor = (
            _InlineExecutor() if kernel == "inline"
            else ThreadPoolExecutor(max_workers=1, thread_name_prefix="gridmap-raycast")
        )  # fmt: skip
        self.in_flight: deque[tuple[Future[Any], str, int]] = deque()
        self.in_flight_bytes = 0
        self.helper: KernelProcess | None = None
        if isinstance(kernel, KernelProcess):
            self.helper = kernel
        elif kernel == "process":
            self.helper = start_helper()  # None: none can start, the thread casts instead
        if self.helper is not None:
            self.grid = None
            self.max_in_flight = self.MAX_IN_FLIGHT_PROCESS
            self._insert_scans = self.helper.insert_scans
            # Sent from the worker thread: the helper reads it once its kernel is loaded.
            self.in_flight.append((self.worker.submit(self.helper.start, new_grid),
                                   _HANDOVER, 0))
        else:
            self.grid = grid = new_grid()
            self.max_in_flight = self.MAX_IN_FLIGHT
            self._insert_scans = grid.insert_scans
            # numba is imported and the kernel loaded on the worker, while this thread
            # opens and reads the log
            self.worker.submit(_load_kernel, grid.kernel_planes)

    def add(self, posed: PosedScan) -> None:
        """Queue one scan in its sensor model's batch; a full batch goes to the kernel."""
        scan = posed.scan
        if not STAMP_RANGE_NS[0] <= scan.stamp_ns <= STAMP_RANGE_NS[1]:
            raise InputError(
                f"{scan.where or 'a scan'}: stamp {scan.stamp_ns / 1e9:.6g} s lies outside the "
                "years 1677-2262 that nanosecond stamps can hold"
            )
        model = self.models.get(scan.topic, self.models[""])
        batch = self.batches.setdefault(id(model), [])
        batch.append(posed)
        self.trajectory.append(scan.stamp_ns, posed.base_pose)
        if len(batch) >= BATCH_SCANS:
            self._submit(model, self.batches.pop(id(model)))

    def flush(self) -> None:
        """Hand every partial batch to the worker."""
        models = {id(m): m for m in self.models.values()}
        for key in list(self.batches):
            self._submit(models[key], self.batches.pop(key))

    def _submit(self, model: SensorModel, batch: list[PosedScan]) -> None:
        """Send one batch to the worker (waiting while too many are in flight).

        The batch becomes the kernel's arrays as in ``OccupancyGrid.insert_posed_scans``
        (:func:`~gridmap_cli.core.records.kernel_batch`), with the user's range limits.
        """
        n = len(batch)
        arrays = kernel_batch(batch, self.settings.min_range, self.settings.max_range)
        size = sum(r.nbytes for r in arrays.ranges)
        angles: Any = arrays.angles
        ranges: Any = arrays.ranges
        if self.helper is not None:
            angles, ranges = stacked(angles, ranges)
        else:  # in this process: no copy to send, the shared angles flattened at once
            angles = shared_angles(angles, ranges)
            if angles is None:
                angles = arrays.angles
        while self.in_flight and (
            len(self.in_flight) >= self.max_in_flight
            or self.in_flight_bytes + size > self.MAX_IN_FLIGHT_BYTES
        ):
            self._collect_oldest()
        first, last = batch[0].scan.where, batch[-1].scan.where
        where = first if n == 1 else f"{first} .. {last}"
        self.in_flight.append((self.worker.submit(
            self._insert_scans, arrays.poses, angles, ranges,
            range_min=arrays.range_min, range_max=arrays.range_max, model=model,
        ), where, size))
        self.in_flight_bytes += size

    def finish(self) -> None:
        """Insert what is left and wait for the worker."""
        self.flush()
        while self.in_flight:
            self._collect_oldest()

    def result(self) -> OccupancyGrid:
        """The grid with every scan inserted (call after :meth:`finish`)."""
        if self.helper is None:
            assert self.grid is not None  # made here when there is no helper
            return self.grid
        return self.worker.submit(self.helper.grid).result()

    def close(self) -> None:
        """Stop the worker and the helper (after an error: drop what has not started)."""
        for future, _where, _size in self.in_flight:
            future.cancel()
        self.worker.shutdown(wait=True)
        if self.helper is not None:
            self.helper.close()

    def _collect_oldest(self) -> None:
        future, where, size = self.in_flight.popleft()
        self.in_flight_bytes -= size
        self._collect(future, where)

    def _collect(self, future: Future[Any], where: str) -> None:
        if where == _HANDOVER:  # the helper made its grid: errors come as they are
            future.result()
            return
        try:
            inserted = future.result()
        except ParameterError as err:
            # Only growth can fail here: a reading far beyond the rest of the data.
            raise InputError(
                f"{where}: a reading lies so far away that {err}. Limit the ranges with "
                "--max-range (or check --range-unit), or fix the extents with --size/--origin"
            ) from err
        self.hit_beams += inserted.hit_beams
        self.stats.scans_used += inserted.scans
        self.stats.beams += inserted.beams
        self.stats.beams_dropped += inserted.dropped_beams
        if self.on_progress is not None:
            self.on_progress(self.stats)
