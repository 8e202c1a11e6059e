"""The original mapping module's contract and examples, with its defects fixed.

Each test names the defect of /work/shared/seed/defects.md it pins down.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import gridmap_cli
from gridmap_cli.core.grid import OccupancyGrid
from gridmap_cli.core.sensor_model import SensorModel

LN9 = math.log(9.0)
L_MIN, L_MAX = math.log(0.12 / 0.88), math.log(0.97 / 0.03)


def pct(log_odds: float) -> int:
    return int(np.rint(100.0 / (1.0 + math.exp(-log_odds))))


def test_defaults():
    g = OccupancyGrid()
    assert (g.width, g.height, g.resolution, g.origin) == (100, 100, 0.5, (50, 50))
    assert g.grid.shape == (100, 100) and g.grid.dtype == np.int8
    assert (g.grid == -1).all()
    assert gridmap_cli.OccupancyGrid is OccupancyGrid


def test_non_square_grid_is_height_by_width():  # defect 5
    g = OccupancyGrid(width=200, height=100, resolution=0.5)
    assert g.grid.shape == (100, 200)
    g.update_cell(199, 99, True)
    assert g.grid[99, 199] == 90
    assert g.origin == (100, 50)


def test_world_to_grid_example_and_floor():  # defect 4
    g = OccupancyGrid(width=100, height=100, resolution=0.5)
    assert g.world_to_grid(1.0, 0.5) == (52, 51)
    assert g.world_to_grid(0.0, 0.0) == (50, 50)
    assert g.world_to_grid(-0.25, -0.25) == (49, 49)
    assert g.world_to_grid(0.25, 0.25) == (50, 50)


def test_convergence_table_closed_form():  # defects 1, 2, 3
    # Occ, Occ, Free, Free, Free with accuracy 0.9: log-odds +/- ln 9 from the 0.5 prior,
    # clamped to [logit 0.12, logit 0.97] after each update
    g = OccupancyGrid()
    seq = [True, True, False, False, False]
    L, expected, got = 0.0, [], []
    for occ in seq:
        g.update_cell(10, 10, occ)
        L = min(max(L + (LN9 if occ else -LN9), L_MIN), L_MAX)
        expected.append(pct(L))
        got.append(int(g.grid[10, 10]))
    assert got == expected == [90, 97, 78, 29, 12]
    # without a practical clamp the sequence is the pure odds product 9, 81, 9, 1, 1/9
    wide = OccupancyGrid(model=SensorModel.from_accuracy(0.9, clamp_min=1e-9, clamp_max=1 - 1e-9))
    vals = []
    for occ in seq:
        wide.update_cell(10, 10, occ)
        vals.append(int(wide.grid[10, 10]))
    assert vals == [90, 99, 90, 50, 10]


def test_first_free_observation_is_informative():  # defect 2
    g = OccupancyGrid()
    g.update_cell(3, 3, False)
    assert g.grid[3, 3] == pct(L_MIN) == 12  # 10 % clamped to 12 %, not "50 = unknown"


def test_multi_sensor_fusion_example():
    g = OccupancyGrid()
    g.update_cell(5, 5, True, sensor_accuracy=0.85)
    g.update_cell(5, 5, True, sensor_accuracy=0.95)
    L = min(math.log(0.85 / 0.15) + math.log(0.95 / 0.05), L_MAX)
    assert g.log_odds[5, 5] == pytest.approx(L, abs=1e-6)
    assert g.grid[5, 5] > 85  # higher confidence than either alone


def test_scan_example():  # defects 6, 7
    g = OccupancyGrid(width=100, height=100, resolution=0.5)
    g.update_from_scan(
        (0.0, 0.0, 0.0),
        [
            {"inertial_angle": 0.0, "base_distance": 2.0},
            {"inertial_angle": np.pi / 4, "base_distance": 1.5},
        ],
    )
    # 2 m ahead: world (2, 0) -> cell (54, 50), the hit stays a hit
    assert g.grid[50, 54] == 90
    assert [g.grid[50, x] for x in range(50, 54)] == [12, 12, 12, 12]
    # 1.5 m at 45 deg: world (1.06, 1.06) -> cell (52, 52); the ray starts at the real
    # sensor position (world 0, 0 = the corner of cell (50, 50)) and crosses (51, 51)
    assert g.grid[52, 52] == 90
    assert g.grid[50, 50] == 12 and g.grid[51, 51] == 12
    # the seed's query example
    gx, gy = g.world_to_grid(2.0, 0.0)
    assert g.grid[gy, gx] > 80  # "likely occupied"


def test_seed_ray_example_robot_50_obstacle_55():  # defect 6
    g = OccupancyGrid()
    g.update_from_scan((0.0, 0.0, 0.0), [{"inertial_angle": 0.0, "base_distance": 2.5}])
    assert g.grid[50, 55] == 90
    assert all(g.grid[50, x] < 20 for x in range(50, 55))  # "likely free"
    assert g.grid[50, 56] == -1


def test_no_return_readings_are_not_obstacles():  # defect 8
    g = OccupancyGrid()
    g.update_from_scan(
        (0.0, 0.0, 0.0),
        [
            {"inertial_angle": 0.0, "base_distance": math.inf},
            {"inertial_angle": 1.0, "base_distance": math.nan},
        ],
    )
    assert (g.grid == -1).all()


def test_rows_go_up_in_y_for_origin_lower():
    g = OccupancyGrid()
    g.update_from_scan((0.0, 0.0, -np.pi / 2), [{"inertial_angle": 0.0, "base_distance": 2.25}])
    assert g.grid[45, 50] == 90  # world (0, -2.25): row 45, below the origin row 50


def test_decay_49_rises_51_falls():  # defect 9
    g = OccupancyGrid()
    g.update_cell(0, 0, False, sensor_accuracy=0.51)
    g.update_cell(1, 0, True, sensor_accuracy=0.51)
    before = g.probability()[0, :2]
    g.decay_grid()
    after = g.probability()[0, :2]
    assert after[0] > before[0] and after[1] < before[1]
    assert after[0] - before[0] == pytest.approx(before[1] - after[1], abs=1e-6)


def test_bad_scan_dicts():
    from gridmap_cli.errors import ParameterError

    with pytest.raises(ParameterError, match="inertial_angle"):
        OccupancyGrid().update_from_scan((0, 0, 0), [{"angle": 0.0, "distance": 1.0}])
