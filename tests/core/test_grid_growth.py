"""Growing grids: the same cells as a fixed grid, and never two arrays' worth of memory.

A growing grid keeps its cells in a window of a reserved array (``core/grid.py``): growth
inside the reservation widens the window; growth past it moves the cells into a larger
reservation a block of rows at a time, giving the old rows' pages back. What must hold:
the map is cell for cell the one a grid of fixed extents makes; the memory the log-odds
arrays take (their resident pages, read from ``/proc/self/pagemap``) never exceeds the final
array by more than the pages a window's row ends share with the reservation and one block
in flight, where copying into a new array held both; a view of the cells held across growth
keeps its values; pickling, decay, export and the scan stamps' wrap-around see the window.
"""

from __future__ import annotations

import math
import mmap
import pickle
import sys
import weakref

import numpy as np
import pytest

from gridmap_cli.core import grid_storage, raycast
from gridmap_cli.core.geometry import GridGeometry
from gridmap_cli.core.grid import LogOddsStorage, OccupancyGrid, use_storage
from gridmap_cli.core.grid_storage import mapped_pages
from gridmap_cli.core.kernel_types import MARK_DTYPE

ANGLES = np.deg2rad(np.arange(-90.0, 91.0, 2.0))


def _drive(grid: OccupancyGrid, scans: int, heading: float, step: float = 0.5,
           start: int = 0) -> None:
    """An outward drive from (0, 0): scan ``i`` at ``i * step`` along ``heading``, walls 3 m off."""
    c, s = math.cos(heading), math.sin(heading)
    ranges = 3.0 + 0.5 * np.cos(3.0 * ANGLES)
    for i in range(start, start + scans):
        grid.insert_scan((i * step * c, i * step * s, heading), ANGLES, ranges, range_max=8.0)


def _same_cells(a: OccupancyGrid, b: OccupancyGrid) -> None:
    ma, mb = a.to_map(), b.to_map()
    assert (ma.width, ma.height, ma.origin) == (mb.width, mb.height, mb.origin)
    assert np.array_equal(ma.log_odds, mb.log_odds, equal_nan=True)
    assert np.array_equal(ma.occupancy, mb.occupancy)


def _fixed_like(resolution: float, cells: int = 12000) -> OccupancyGrid:
    """A fixed grid on the growing grid's lattice (anchor world (0, 0)), 600 m a side."""
    geometry = GridGeometry(resolution, cells, cells, (0.0, 0.0), (cells // 2, cells // 2))
    return OccupancyGrid.on_lattice(geometry, max_cells=cells * cells)


@pytest.mark.parametrize("heading", [math.atan2(1.0, 8.0), math.atan2(-3.0, -2.0), math.pi])
def test_a_grown_map_is_the_fixed_extent_map_cell_for_cell(heading: float) -> None:
    grown = OccupancyGrid.growing(0.05)
    fixed = _fixed_like(0.05, 4000)
    _drive(grown, 160, heading)
    _drive(fixed, 160, heading)
    _same_cells(grown, fixed)
    assert grown.observed_cells == fixed.observed_cells > 100_000


# --------------------------------------------------------------------------- memory


def _resident_bytes(array: np.ndarray) -> int:
    """Bytes of the pages under ``array`` that are in memory (``/proc/self/pagemap``).

    Per page, not per mapping: the kernel merges neighbouring anonymous mappings, so a
    mapping's ``Rss`` in smaps may be two arrays'.
    """
    page = mmap.PAGESIZE
    first = array.ctypes.data // page
    last = (array.ctypes.data + array.nbytes - 1) // page
    with open("/proc/self/pagemap", "rb") as pagemap:
        pagemap.seek(first * 8)
        entries = np.frombuffer(pagemap.read((last - first + 1) * 8), dtype=np.uint64)
    present = (entries >> np.uint64(63)) & np.uint64(1)
    return int(present.sum()) * page


class _Metered(LogOddsStorage):
    """Measures, whenever grids allocate, reserve or release, what their arrays take.

    An allocated array (NaN-filled) takes its bytes; a reserved one its resident pages
    when it is mapped, else its bytes. ``peak`` is the largest sum over the live arrays.
    """

    def __init__(self) -> None:
        self.arrays: list[tuple[weakref.ref[np.ndarray], bool]] = []
        self.peak = 0
        self.reservations = 0

    def measure(self) -> None:
        total = 0
        for ref, mapped in self.arrays:
            array = ref()
            if array is not None:
                total += _resident_bytes(array) if mapped else array.nbytes
        self.peak = max(self.peak, total)

    def allocate(self, shape):
        array = super().allocate(shape)
        self.arrays.append((weakref.ref(array), False))
        self.measure()
        return array

    def reserve(self, shape):
        self.reservations += 1
        array = super().reserve(shape)
        self.arrays.append((weakref.ref(array), mapped_pages(array) is not None))
        self.measure()
        return array

    def release(self, array, stop_row):
        self.measure()  # the moment of most: these rows are in the old and the new array
        super().release(array, stop_row)


@pytest.fixture
def metered(monkeypatch: pytest.MonkeyPatch):
    """A metered storage, mapping reservations from 1 MiB (not 64) so small grids show it."""
    monkeypatch.setattr(grid_storage, "RESERVE_MAPPED_BYTES", 1 << 20)
    storage = _Metered()
    use_storage(storage)
    yield storage
    use_storage(LogOddsStorage())


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/pagemap")
def test_growth_never_holds_two_arrays(metered: _Metered) -> None:
    grid = OccupancyGrid.growing(0.05)
    heading = math.atan2(1.0, 8.0)  # a long, low map: 500 m x 62 m
    for start in range(0, 1000, 50):
        _drive(grid, 50, heading, start=start)
        metered.measure()
    h, w = grid.log_odds.shape
    final = grid.log_odds.nbytes
    assert final > 40 << 20 and metered.reservations >= 4  # it grew past its room often
    # each row's cells, plus the pages its two ends share with the room around it, and
    # one sixteenth of the cells in flight while they move
    page = mmap.PAGESIZE
    bound = h * (w * 4 // page + 2) * page * (1 + 1 / 16) + (1 << 20)
    assert metered.peak <= bound, (metered.peak / final, bound / final)
    assert bound < 1.3 * final


def test_a_view_held_across_growth_keeps_its_values(metered: _Metered) -> None:
    grid = OccupancyGrid.growing(0.05)
    _drive(grid, 200, 0.3)
    held = grid.log_odds
    before = held.copy()
    assert held.nbytes > 4 << 20  # a mapped reservation, whose pages could be given back
    reservations = metered.reservations
    assert grid.ensure_contains(-300.0, -300.0, 300.0, 300.0)
    assert metered.reservations > reservations  # the cells moved to a new reservation
    assert np.array_equal(held, before, equal_nan=True)  # not given back under the view
    assert np.array_equal(grid.log_odds[~np.isnan(grid.log_odds)],
                          before[~np.isnan(before)])


def test_growth_copies_are_amortised(metered: _Metered) -> None:
    grid = OccupancyGrid.growing(0.05)
    _drive(grid, 1000, math.atan2(1.0, 8.0))
    # 500 m of drive in 0.5 m steps: a thousand growths of the window, few reservations
    assert metered.reservations <= 20


# --------------------------------------------------------------------------- the window


def test_a_grown_grid_pickles_and_grows_on_as_the_original() -> None:
    grown = OccupancyGrid.growing(0.05)
    _drive(grown, 100, 2.0)
    copy = pickle.loads(pickle.dumps(grown))
    assert np.array_equal(copy.log_odds, grown.log_odds, equal_nan=True)
    _drive(grown, 100, 2.0, start=100)
    _drive(copy, 100, 2.0, start=100)
    _same_cells(copy, grown)


def test_decay_reaches_every_cell_of_a_window() -> None:
    grown = OccupancyGrid.growing(0.05)
    fixed = _fixed_like(0.05, 2000)
    for grid in (grown, fixed):
        _drive(grid, 60, -0.7)
        grid.decay_grid(0.25)
    _same_cells(grown, fixed)
    assert grown.log_odds[~np.isnan(grown.log_odds)].max() < 0.75 * 3.5  # decayed


def test_a_shared_export_takes_its_margin_from_the_reservation() -> None:
    grown = OccupancyGrid.growing(0.05)
    _drive(grown, 100, 0.6)
    copied = grown.to_map(margin_cells=3)
    shared = grown.to_map(margin_cells=3, share=True)
    assert np.shares_memory(shared.log_odds, grown.log_odds)  # not a copy
    assert (shared.width, shared.height, shared.origin) == (copied.width, copied.height,
                                                            copied.origin)
    assert np.array_equal(shared.log_odds, copied.log_odds, equal_nan=True)
    assert np.isnan(shared.log_odds[:3]).all() and np.isnan(shared.log_odds[:, -3:]).all()


def test_stamps_start_afresh_before_the_ids_wrap_with_the_kernels_cells() -> None:
    """Scan ids wrap after 65535 scans: the grid's fresh stamps give the kernel's cells."""
    res = 0.1
    geometry = GridGeometry(res, 40, 40, (0.0, 0.0), (20, 20))
    grid = OccupancyGrid.on_lattice(geometry)
    n = 30_000
    rng = np.random.default_rng(7)
    poses = np.column_stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n),
                             rng.uniform(-3, 3, n)])
    ranges = rng.uniform(0.2, 1.5, (n, 2))
    lo = np.full(geometry.shape, np.nan, dtype=np.float32)
    mark = np.zeros(geometry.shape, dtype=MARK_DTYPE)
    sid = 0
    m = grid.model
    for _batch in range(3):  # 90,000 scans: the ids wrap once
        grid.insert_scans(poses, np.array([0.0, 1.0]), ranges, range_max=8.0)
        flat = np.ascontiguousarray(ranges.reshape(-1))
        offsets = np.arange(0, 2 * n + 1, 2, dtype=np.int64)
        ex, ey, kind, _counts, _bbox = raycast.classify_beams(
            poses, offsets, np.tile([0.0, 1.0], n), flat, np.zeros(n), np.full(n, 8.0),
            m.clear_no_return)
        sid, _h, _m = raycast.insert_beams(lo, mark, sid, np.ascontiguousarray(poses[:, :2]),
                                           offsets, ex, ey, kind, geometry,
                                           (m.hit, m.miss, m.clamp_min, m.clamp_max))
    assert np.array_equal(grid.log_odds, lo, equal_nan=True)


@pytest.mark.parametrize("chunk", [7, 1 << 20])  # row blocks of one row, and one block
def test_percent_is_the_occupancy_encoding_of_each_cell(monkeypatch: pytest.MonkeyPatch,
                                                        chunk: int) -> None:
    """-1 where NaN, else rint(100 / (1 + exp(-v))) in float64 (map_conventions.md)."""
    monkeypatch.setattr(grid_storage, "CONVERT_CHUNK", chunk)
    rng = np.random.default_rng(5)
    log_odds = rng.uniform(-6.0, 6.0, size=(9, 13)).astype(np.float32)
    log_odds[rng.random((9, 13)) < 0.6] = np.nan
    log_odds[0, :4] = [0.0, np.inf, -np.inf, np.nan]
    got = grid_storage.percent(log_odds)
    assert got.dtype == np.int8 and got.shape == (9, 13)
    for (row, col), value in np.ndenumerate(log_odds):
        expected = -1 if math.isnan(value) else round(100.0 / (1.0 + math.exp(-float(value))))
        assert got[row, col] == expected, (row, col, value)
    assert got[0, :4].tolist() == [50, 100, 0, -1]
