"""OccupancyGrid: transforms, Bayes updates, scan insertion, decay, growth and export."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gridmap_cli.core.grid import MAX_CELLS_PER_SIDE, LogOddsStorage, OccupancyGrid, use_storage
from gridmap_cli.core.records import GridMap, Pose2D, PosedScan, Scan
from gridmap_cli.core.sensor_model import SensorModel
from gridmap_cli.errors import ParameterError

LN9 = math.log(9.0)
WIDE = SensorModel.from_accuracy(0.9, clamp_min=1e-6, clamp_max=1 - 1e-6)


def sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x))


def pct(p: float) -> int:
    return int(np.rint(100 * p))


# --------------------------------------------------------------------------- transforms


def test_world_to_grid_floors_negatives():
    g = OccupancyGrid(100, 100, 0.5)
    assert g.world_to_grid(-0.25, 0.25) == (49, 50)
    assert g.world_to_grid(-0.5, -0.5) == (49, 49)
    assert g.world_to_grid(-0.51, 0.0) == (48, 50)
    assert g.world_to_grid(0.0, 0.0) == (50, 50)


def test_world_to_grid_arrays():
    g = OccupancyGrid(100, 100, 0.5)
    gx, gy = g.world_to_grid(np.array([-0.25, 0.25, 1.0]), np.array([0.5, -0.5, -1.0]))
    assert gx.tolist() == [49, 50, 52]
    assert gy.tolist() == [51, 49, 48]
    cx, cy = g.geometry.centres(np.array([49, 50]), np.array([50, 51]))
    assert cx.tolist() == [-0.25, 0.25] and cy.tolist() == [0.25, 0.75]


def test_geometry_centre_is_the_cell_centre():
    g = OccupancyGrid(100, 100, 0.5)
    assert g.geometry.centre(50, 50) == (0.25, 0.25)
    assert g.geometry.centre(49, 48) == (-0.25, -0.75)


coord = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(coord, coord, st.sampled_from([0.05, 0.1, 0.5, 1.0, 0.025]))
def test_round_trip_world_grid_world(x, y, res):
    g = OccupancyGrid(10, 10, res)
    gx, gy = g.world_to_grid(x, y)
    cx, cy = g.geometry.centre(gx, gy)
    tol = res * 1e-9 + 1e-9
    assert abs(cx - x) <= res / 2 + tol and abs(cy - y) <= res / 2 + tol
    assert g.world_to_grid(cx, cy) == (gx, gy)


@settings(max_examples=100, deadline=None)
@given(
    st.integers(-(10**5), 10**5), st.integers(-(10**5), 10**5), st.sampled_from([0.05, 0.3, 2.0])
)
def test_round_trip_grid_world_grid(gx, gy, res):
    g = OccupancyGrid.from_origin(10, 10, res, (-3.7, 12.1))
    assert g.world_to_grid(*g.geometry.centre(gx, gy)) == (gx, gy)


def test_from_origin_and_bounds():
    g = OccupancyGrid.from_origin(40, 20, 0.05, (-3.7, 12.1))
    assert g.geometry.origin == (-3.7, 12.1)
    assert g.world_to_grid(-3.7, 12.1) == (0, 0)
    assert g.world_to_grid(-3.7 + 0.05 * 40 - 1e-9, 12.1) == (39, 0)
    g = OccupancyGrid.from_bounds(-5.0, -2.0, 5.0, 3.0, 0.05)
    assert (g.width, g.height) == (200, 100)
    with pytest.raises(ParameterError):
        OccupancyGrid.from_bounds(1.0, 0.0, 0.0, 1.0, 0.05)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"width": 0},
        {"height": -3},
        {"width": 2.5},
        {"resolution": 0.0},
        {"resolution": -0.1},
        {"resolution": math.nan},
        {"resolution": "0.5"},
        {"origin": (1.5, 2)},
    ],
)
def test_constructor_validation(kwargs):
    with pytest.raises(ParameterError):
        OccupancyGrid(**kwargs)


# --------------------------------------------------------------------------- values


def test_occupancy_and_log_odds_are_read_only():
    g = OccupancyGrid(10, 5, 1.0)
    with pytest.raises(ValueError):
        g.occupancy[0, 0] = 100
    with pytest.raises(ValueError):
        g.log_odds[0, 0] = 1.0
    assert g.occupancy.dtype == np.int8 and g.occupancy.shape == (5, 10)
    assert g.grid is g.occupancy  # the seed contract's name for it
    assert g.log_odds.dtype == np.float32


def test_occupancy_reflects_updates():
    g = OccupancyGrid(10, 5, 1.0)
    before = g.occupancy
    g.update_cell(7, 2, True)
    assert before[2, 7] == -1  # the old array is a snapshot
    assert g.occupancy[2, 7] == 90
    assert g.probability()[2, 7] == pytest.approx(0.9)
    assert np.isnan(g.probability()[0, 0])
    assert g.observed_cells == 1


def test_update_cell_closed_form_and_clamp():
    g = OccupancyGrid(4, 4, 1.0)
    lmin, lmax = math.log(0.12 / 0.88), math.log(0.97 / 0.03)
    L = 0.0
    for occupied in [True] * 100:
        g.update_cell(1, 1, occupied)
        L = min(max(L + LN9, lmin), lmax)
    assert g.log_odds[1, 1] == pytest.approx(L, abs=1e-6)
    assert g.occupancy[1, 1] == 97
    g.update_cell(1, 1, False)  # never locked: one miss moves it
    assert g.occupancy[1, 1] == pct(sigmoid(lmax - LN9)) == 78


def test_update_cell_fuses_accuracies():
    g = OccupancyGrid(4, 4, 1.0, model=WIDE)
    g.update_cell(0, 0, True, sensor_accuracy=0.85)
    g.update_cell(0, 0, True, sensor_accuracy=0.95)
    odds = (0.85 / 0.15) * (0.95 / 0.05)
    assert g.probability()[0, 0] == pytest.approx(odds / (1 + odds), rel=1e-6)
    assert g.occupancy[0, 0] == 99
    g.update_cell(1, 0, True, sensor_accuracy=0.85)
    g.update_cell(1, 0, False, sensor_accuracy=0.95)
    odds = (0.85 / 0.15) / (0.95 / 0.05)
    assert g.probability()[0, 1] == pytest.approx(odds / (1 + odds), rel=1e-6)
    assert g.occupancy[0, 1] == 23


def test_update_cell_out_of_bounds_and_bad_accuracy():
    g = OccupancyGrid(4, 3, 1.0)
    for x, y in [(-1, 0), (0, -1), (4, 0), (0, 3), (100, 100)]:
        g.update_cell(x, y, True)
    assert (g.occupancy == -1).all()
    with pytest.raises(ParameterError):
        g.update_cell(0, 0, True, sensor_accuracy=1.0)


# --------------------------------------------------------------------------- scans


def _fixed(res=0.1, model=None):
    # 100 x 100 cells, corner (-5, -5): world x -> lattice (x + 5) / res
    return OccupancyGrid.from_origin(100, 100, res, (-5.0, -5.0), model=model)


def _observed(g):
    return {(int(x), int(y)) for y, x in zip(*np.nonzero(g.occupancy != -1), strict=True)}


SENSOR = (0.05, 0.05, 0.0)  # centre of cell (50, 50)


def test_insert_scan_hit_and_path():
    g = _fixed()
    st_ = g.insert_scan(SENSOR, [0.0], [2.0])
    assert g.occupancy[50, 70] == 90
    assert all(g.occupancy[50, c] == 12 for c in range(50, 70))
    assert _observed(g) == {(c, 50) for c in range(50, 71)}
    assert (st_.hit_beams, st_.hit_updates, st_.miss_updates) == (1, 1, 20)


@pytest.mark.parametrize(
    ("reading", "kind"),
    [
        (math.nan, "dropped"),
        (-math.inf, "dropped"),
        (0.0, "dropped"),
        (-1.0, "dropped"),
        (0.05, "dropped"),  # below range_min 0.1
        (3.0, "no_return"),  # exactly range_max
        (3.5, "no_return"),  # finite beyond range_max
        (math.inf, "no_return"),
    ],
)
@pytest.mark.parametrize("clear", [None, 1.0, 10.0])
def test_readings_that_never_hit(reading, kind, clear):
    g = _fixed(model=SensorModel.from_accuracy(0.9, clear_no_return=clear))
    st_ = g.insert_scan(SENSOR, [0.0], [reading], range_min=0.1, range_max=3.0)
    assert st_.hit_updates == 0
    if kind == "dropped" or clear is None:
        assert _observed(g) == set()
        assert (st_.dropped_beams, st_.no_return_beams) == ((1, 0) if kind == "dropped" else (0, 1))
    else:
        # cleared to min(clear, range_max) metres: x = 0.05 + 1.0 -> cell 60; or 3.05 -> 80;
        # the end cell is a miss too
        last = 60 if clear == 1.0 else 80
        assert _observed(g) == {(c, 50) for c in range(50, last + 1)}
        assert all(g.occupancy[50, c] == 12 for c in range(50, last + 1))
        assert st_.cleared_beams == 1


def test_reading_at_range_min_is_a_hit():
    g = _fixed()
    g.insert_scan(SENSOR, [0.0], [0.1], range_min=0.1, range_max=3.0)
    assert g.occupancy[50, 51] == 90 and g.occupancy[50, 50] == 12


def test_per_scan_rule_through_the_grid():
    g = _fixed()
    # two beams ending in cell (70, 50), one passing on through it to (80, 50)
    g.insert_scan(SENSOR, [0.0, 0.0, 0.0], [3.0, 2.0, 2.04])
    assert g.occupancy[50, 70] == 90 and g.occupancy[50, 80] == 90
    assert g.log_odds[50, 70] == pytest.approx(LN9)


def test_sensor_accuracy_or_model_per_scan():
    g = _fixed()
    g.insert_scan(SENSOR, [0.0], [1.0], sensor_accuracy=0.75)
    assert g.occupancy[50, 60] == 75
    g.insert_scan(SENSOR, [math.pi / 2], [1.0], model=SensorModel())
    assert g.occupancy[60, 50] == 70
    with pytest.raises(ParameterError):
        g.insert_scan(SENSOR, [0.0], [1.0], model=SensorModel(), sensor_accuracy=0.8)
    with pytest.raises(ParameterError):
        g.insert_scan(SENSOR, [0.0, 1.0], [1.0])
    with pytest.raises(ParameterError):
        g.insert_scan(SENSOR, [0.0], [1.0], range_max=math.nan)


def test_pose_forms_and_heading():
    a, b = _fixed(), _fixed()
    a.insert_scan(Pose2D(0.05, 0.05, math.pi / 2), [0.0], [1.0])
    b.insert_scan((0.05, 0.05, 0.0), [math.pi / 2], [1.0])
    np.testing.assert_array_equal(a.occupancy, b.occupancy)
    assert a.occupancy[60, 50] == 90


def _random_scans(rng, n, beams=40):
    poses = np.column_stack(
        [rng.uniform(-2, 2, n), rng.uniform(-2, 2, n), rng.uniform(-math.pi, math.pi, n)]
    )
    angles = np.linspace(-math.pi, math.pi, beams, endpoint=False)
    ranges = rng.uniform(0.05, 4.0, (n, beams))
    ranges[rng.random((n, beams)) < 0.1] = math.inf
    ranges[rng.random((n, beams)) < 0.05] = math.nan
    return poses, angles, ranges


def test_batch_equals_sequential():
    rng = np.random.default_rng(7)
    poses, angles, ranges = _random_scans(rng, 30)
    model = SensorModel(clear_no_return=1.5)
    a, b = _fixed(model=model), _fixed(model=model)
    total = a.insert_scans(poses, angles, ranges, range_max=3.5)
    seq = [b.insert_scan(p, angles, r, range_max=3.5) for p, r in zip(poses, ranges, strict=True)]
    np.testing.assert_array_equal(a.log_odds, b.log_odds)
    s = seq[0]
    for x in seq[1:]:
        s = s + x
    assert total == s
    assert total.scans == 30 and total.beams == 1200
    c = _fixed(model=model)
    c.insert_scans(list(poses), angles.tolist(), list(ranges), range_max=3.5)
    np.testing.assert_array_equal(a.log_odds, c.log_odds)
    with pytest.raises(ParameterError):
        c.insert_scans(poses[:2], angles[:3], ranges[:2])


def test_insert_posed_scans():
    rng = np.random.default_rng(3)
    poses, angles, ranges = _random_scans(rng, 5)
    scans = [
        PosedScan(Scan(i, angles, r, 0.1, 3.0), Pose2D(*p), Pose2D(*p))
        for i, (p, r) in enumerate(zip(poses, ranges, strict=True))
    ]
    a, b = _fixed(), _fixed()
    a.insert_posed_scans(scans)
    b.insert_scans(poses, [angles] * 5, list(ranges), range_min=0.1, range_max=3.0)
    np.testing.assert_array_equal(a.log_odds, b.log_odds)
    assert a.insert_posed_scans([]).scans == 0


# --------------------------------------------------------------------------- decay


def test_decay_is_symmetric_and_moves_toward_half():
    g = OccupancyGrid(3, 1, 1.0)
    g.update_cell(0, 0, False, sensor_accuracy=0.51)  # 49 %
    g.update_cell(1, 0, True, sensor_accuracy=0.51)  # 51 %
    assert g.occupancy[0].tolist() == [49, 51, -1]
    g.decay_grid(0.01)
    p = g.probability()[0]
    assert p[0] == pytest.approx(0.49 + 0.01 * 0.01, abs=1e-6)  # 49 rises
    assert p[1] == pytest.approx(0.51 - 0.01 * 0.01, abs=1e-6)  # 51 falls
    assert p[0] + p[1] == pytest.approx(1.0, abs=1e-6)
    g.decay_grid(0.5)
    g.decay_grid(0.5)
    assert g.occupancy[0].tolist() == [50, 50, -1]


def test_decay_limits():
    g = OccupancyGrid(2, 1, 1.0)
    g.update_cell(0, 0, True)
    g.decay_grid(0.0)
    assert g.occupancy[0, 0] == 90
    g.decay_grid(1.0)
    assert g.occupancy[0].tolist() == [50, -1]
    for bad in (-0.1, 1.5):
        with pytest.raises(ParameterError):
            g.decay_grid(bad)


# --------------------------------------------------------------------------- growth


def test_growing_grid_keeps_lattice_and_values():
    rng = np.random.default_rng(11)
    fixed = OccupancyGrid.from_origin(700, 700, 0.05, (-10.0, -10.0))
    grow = OccupancyGrid.growing(0.05, chunk_cells=16)
    grown = 0
    for step in range(6):
        poses, angles, ranges = _random_scans(rng, 3)
        poses[:, :2] += step * 1.2  # walk away so the grid must grow
        fixed.insert_scans(poses, angles, ranges, range_max=3.5)
        w0 = grow.width
        grow.insert_scans(poses, angles, ranges, range_max=3.5)
        grown += grow.width != w0
        # the corner stays on the lattice anchored at world (0, 0)
        cx, cy = grow.geometry.origin
        assert abs(cx / 0.05 - round(cx / 0.05)) < 1e-9
        assert abs(cy / 0.05 - round(cy / 0.05)) < 1e-9
    assert grown >= 2
    a, b = fixed.to_map(margin_cells=2), grow.to_map(margin_cells=2)
    np.testing.assert_array_equal(a.occupancy, b.occupancy)
    np.testing.assert_array_equal(a.log_odds, b.log_odds)
    assert a.origin == pytest.approx(b.origin, abs=1e-9)


def test_growth_preserves_cells_in_the_world():
    g = OccupancyGrid.growing(0.5)
    g.insert_scan((0.0, 0.0, 0.0), [0.0], [2.2])
    hit_world = (2.2, 0.0)
    before = g.log_odds[g.world_to_grid(*hit_world)[::-1]]
    assert g.ensure_contains(-100.0, -50.0, 30.0, 5.0)
    gx, gy = g.world_to_grid(*hit_world)
    assert g.log_odds[gy, gx] == before == pytest.approx(LN9)
    assert not g.ensure_contains(-1.0, -1.0, 1.0, 1.0)


class _CountingStorage(LogOddsStorage):
    """Counts the arrays grids allocate or reserve (each growth past the room is one)."""

    def __init__(self) -> None:
        self.arrays = 0

    def allocate(self, shape):
        self.arrays += 1
        return super().allocate(shape)

    def reserve(self, shape):
        self.arrays += 1
        return super().reserve(shape)


def test_growth_is_amortised():
    storage = _CountingStorage()
    use_storage(storage)
    try:
        g = OccupancyGrid.growing(1.0, chunk_cells=4)
        grew = sum(g.ensure_contains(0.0, 0.0, float(i), 0.0) for i in range(2000))
    finally:
        use_storage(LogOddsStorage())
    assert storage.arrays <= 20
    assert g.width >= 2000
    assert grew >= storage.arrays - 1  # the first array is the empty grid's


def test_size_guards_refuse_before_allocating():
    with pytest.raises(ParameterError, match=r"40000 x 10 cells .*2000 m x 0\.5 m.*resolution"):
        OccupancyGrid(40000, 10, 0.05)
    with pytest.raises(ParameterError, match="memory budget"):
        OccupancyGrid(20000, 20000, 0.05)
    g = OccupancyGrid.growing(0.05, max_cells=10_000)
    with pytest.raises(ParameterError, match="cells"):
        g.insert_scan((0.0, 0.0, 0.0), [0.0], [1000.0])  # 20001 x 1 cells needed
    assert (g.width, g.height) == (0, 0)  # nothing allocated, nothing inserted
    g = OccupancyGrid.growing(0.001)
    with pytest.raises(ParameterError, match=str(MAX_CELLS_PER_SIDE)):
        g.ensure_contains(0.0, 0.0, 40.0, 1.0)
    with pytest.raises(ParameterError):
        g.ensure_contains(0.0, 0.0, math.inf, 1.0)


# --------------------------------------------------------------------------- export


def test_to_map_crops_with_margin():
    g = _fixed()
    g.insert_scan(SENSOR, [0.0], [2.0])  # cells (50..70, 50)
    m = g.to_map(margin_cells=3)
    assert isinstance(m, GridMap)
    assert (m.width, m.height) == (21 + 6, 1 + 6)
    # corner of cell (47, 47) of a grid with corner (-5, -5) at 0.1 m
    assert m.origin == pytest.approx((-0.3, -0.3))
    col, row = m.world_to_cell(2.05, 0.05)
    assert m.occupancy[row, col] == 90
    assert m.log_odds is not None and m.log_odds.dtype == np.float32
    assert (m.occupancy[0] == -1).all()
    full = g.to_map(crop=False)
    assert (full.width, full.height) == (100, 100) and full.origin == (-5.0, -5.0)


def test_to_map_margin_beyond_storage_is_unknown():
    g = OccupancyGrid(5, 5, 1.0)
    g.update_cell(0, 0, True)
    m = g.to_map(margin_cells=2)
    assert (m.width, m.height) == (5, 5)
    # cell (0, 0) of a 5 x 5 grid centred on cell (2, 2) at 1 m has corner (-2, -2)
    assert m.origin == (-4.0, -4.0)
    assert m.occupancy[2, 2] == 90 and (m.occupancy == -1).sum() == 24
    with pytest.raises(ParameterError):
        g.to_map(margin_cells=-1)


def test_to_map_of_nothing_is_the_storage():
    assert OccupancyGrid.growing(0.05).to_map().occupancy.shape == (0, 0)
    assert OccupancyGrid(3, 2, 1.0).to_map().occupancy.shape == (2, 3)
