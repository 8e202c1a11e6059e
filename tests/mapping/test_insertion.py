"""The batch inserter: scans reach the kernel in order, with bounded memory in flight."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from gridmap_cli.core.grid import OccupancyGrid
from gridmap_cli.core.kernel_types import InsertStats
from gridmap_cli.core.records import Pose2D, PosedScan, Scan
from gridmap_cli.core.sensor_model import SensorModel
from gridmap_cli.mapping.insertion import BATCH_SCANS, BatchInserter
from gridmap_cli.mapping.settings import ModelSettings


class _SlowGrid:
    """Stands in for the grid: records each batch, and holds the first until released."""

    kernel_planes = 1

    def __init__(self) -> None:
        self.release = threading.Event()
        self.batches: list[list[float]] = []

    def insert_scans(self, poses, angles, ranges, **_kw) -> InsertStats:
        self.release.wait(timeout=30)
        self.batches.append([float(r[0]) for r in ranges])
        return InsertStats(scans=len(ranges), beams=sum(len(r) for r in ranges))


def _scan(i: int, beams: int) -> PosedScan:
    pose = Pose2D(0.0, 0.0, 0.0)
    return PosedScan(Scan(i, np.zeros(beams), np.full(beams, float(i)), where=f"#{i}"), pose, pose)


def test_ranges_in_flight_stay_within_the_byte_bound(monkeypatch: pytest.MonkeyPatch) -> None:
    """With the kernel stalled, the producer blocks once the bound is reached."""
    grid = _SlowGrid()
    inserter = BatchInserter(lambda: grid, {"": SensorModel.from_accuracy(0.9)}, ModelSettings(),
                             None)
    batch_bytes = BATCH_SCANS * 1000 * 8
    inserter.max_in_flight = 100
    monkeypatch.setattr(BatchInserter, "MAX_IN_FLIGHT_BYTES", 3 * batch_bytes)
    seen: list[int] = []
    done = threading.Event()

    def produce() -> None:
        for i in range(6 * BATCH_SCANS):
            inserter.add(_scan(i, 1000))
            seen.append(inserter.in_flight_bytes)
        done.set()

    producer = threading.Thread(target=produce)
    producer.start()
    try:
        assert not done.wait(timeout=1.0)  # blocked: three batches wait for the kernel
        assert max(seen) == 3 * batch_bytes
        grid.release.set()
        producer.join(timeout=30)
        inserter.finish()
    finally:
        grid.release.set()
        inserter.close()
    assert max(seen) <= 3 * batch_bytes
    assert inserter.in_flight_bytes == 0
    # every scan arrived, in order
    arrived = [r for batch in grid.batches for r in batch]
    assert arrived == [float(i) for i in range(6 * BATCH_SCANS)]
    assert inserter.stats.scans_used == 6 * BATCH_SCANS


@pytest.mark.parametrize("kernel", ["thread", "inline"])
def test_in_process_kernels_insert_into_the_given_grid(kernel: str) -> None:
    grid = OccupancyGrid.from_origin(40, 10, 0.1, (-1.0, -0.5))
    inserter = BatchInserter(lambda: grid, {"": grid.model}, ModelSettings(), None, kernel)
    try:
        pose = Pose2D(0.05, 0.05, 0.0)
        inserter.add(PosedScan(Scan(0, np.zeros(1), np.array([1.0])), pose, pose))
        inserter.finish()
        assert inserter.result() is grid
    finally:
        inserter.close()
    # hit at x = 1.05: column floor((1.05 + 1.0) / 0.1) = 20, row floor(0.55 / 0.1) = 5
    assert grid.occupancy[5, 20] > 50
    assert inserter.stats.scans_used == 1


def test_the_inline_kernel_runs_each_full_batch_in_the_callers_thread() -> None:
    grid = OccupancyGrid.from_origin(40, 10, 0.1, (-1.0, -0.5))
    threads: list[threading.Thread] = []
    insert = grid.insert_scans

    def recording(*args, **kwargs):
        threads.append(threading.current_thread())
        return insert(*args, **kwargs)

    grid.insert_scans = recording  # type: ignore[method-assign]
    inserter = BatchInserter(lambda: grid, {"": grid.model}, ModelSettings(), None, "inline")
    try:
        pose = Pose2D(0.05, 0.05, 0.0)
        for i in range(BATCH_SCANS):
            inserter.add(PosedScan(Scan(i, np.zeros(1), np.array([1.0])), pose, pose))
        assert threads == [threading.current_thread()]  # done as the batch filled
        assert inserter.grid.occupancy[5, 20] > 50
        inserter.finish()
    finally:
        inserter.close()
    assert inserter.stats.scans_used == BATCH_SCANS


@pytest.mark.parametrize("shared", [True, False])
def test_scans_sharing_one_angles_array_reach_the_grid_as_that_array(shared: bool) -> None:
    """In this process a batch whose scans share one angles array passes that array once
    (``insert_scans`` tiles it) and keeps the ranges' list; scans with angles of their own,
    or a mirrored one (its angles negated, a new array), pass the list. Either way the
    grid's log-odds are those of ``insert_posed_scans`` of the same scans, bit for bit."""
    angles = np.linspace(-1.0, 1.0, 7)
    scans = []
    for i in range(5):
        own = angles if shared else angles.copy()
        pose = Pose2D(0.1 * i, 0.05, 0.3 * i)
        scans.append(PosedScan(Scan(i, own, np.linspace(0.5, 2.0, 7) + i * 0.1), pose, pose,
                               mirrored=not shared and i == 3))
    grid = OccupancyGrid.from_origin(60, 60, 0.1, (-3.0, -3.0))
    reference = OccupancyGrid.from_origin(60, 60, 0.1, (-3.0, -3.0))
    reference.insert_posed_scans(scans)
    given: list[object] = []
    insert = grid.insert_scans

    def recording(poses, angles, ranges, **kwargs):
        given.append(angles)
        return insert(poses, angles, ranges, **kwargs)

    grid.insert_scans = recording  # type: ignore[method-assign]
    inserter = BatchInserter(lambda: grid, {"": grid.model}, ModelSettings(), None, "inline")
    try:
        for posed in scans:
            inserter.add(posed)
        inserter.finish()
    finally:
        inserter.close()
    assert len(given) == 1
    if shared:
        assert given[0] is angles
    else:
        assert isinstance(given[0], list) and len(given[0]) == 5
    assert grid.log_odds.tobytes() == reference.log_odds.tobytes()
