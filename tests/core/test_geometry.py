"""GridGeometry: the one world <-> cell arithmetic, and the one resolution check."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gridmap_cli.core.geometry import GridGeometry, check_resolution
from gridmap_cli.core.grid import OccupancyGrid
from gridmap_cli.core.records import GridMap
from gridmap_cli.errors import ParameterError


def test_a_map_geometry_is_its_yaml_placement():
    # map_server: cell (col, row) covers [x0 + col * res, x0 + (col + 1) * res)
    g = GridGeometry.from_origin(0.05, (-12.5, -3.025), 400, 200)
    assert g.origin == (-12.5, -3.025) and g.shape == (200, 400)
    assert g.cell(-12.5, -3.025) == (0, 0)
    assert g.cell(-12.5 + 0.05 * 3.5, -3.025 - 0.01) == (3, -1)
    assert g.centre(0, 0) == pytest.approx((-12.475, -3.0))
    assert g.bounds == pytest.approx((-12.5, -3.025, 7.5, 6.975))
    assert g.contains(399, 199) and not g.contains(400, 0) and not g.contains(0, -1)


def test_a_far_point_is_a_far_cell_not_an_overflow():
    g = GridGeometry.from_origin(0.05, (0.0, 0.0), 10, 10)
    col, row = g.cell(1e308, -1e308)
    assert col == 2**62 and row == -(2**62)


def test_an_anchored_geometry_keeps_the_anchor_arithmetic():
    # anchor (0, 0) at storage cell (146, 10): cell = floor(x / res) + 146, the grid's rule
    g = GridGeometry(0.05, 300, 40, (0.0, 0.0), (146, 10))
    assert g.origin == (-7.3, -0.5)  # rounded to the nanometre, as a YAML says it
    assert g.corner(146, 10) == (0.0, 0.0)
    assert g.cell(0.0, 0.0) == (146, 10)
    assert g.cell(-0.01, 0.049) == (145, 10)
    cols, rows = g.cells(np.array([-0.01, 0.05]), np.array([0.0, -0.5]))
    assert cols.tolist() == [145, 147] and rows.tolist() == [10, 0]


@given(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4), st.sampled_from([0.025, 0.05, 0.3, 1.0]))
def test_a_point_lies_in_the_cell_it_is_given(x, y, res):
    g = GridGeometry.from_origin(res, (-3.7, 12.1), 10, 10)
    col, row = g.cell(x, y)
    cx, cy = g.centre(col, row)
    slack = res * 1e-6
    assert abs(x - cx) <= res / 2 + slack and abs(y - cy) <= res / 2 + slack
    cols, rows = g.cells(np.array([x]), np.array([y]))
    assert (int(cols[0]), int(rows[0])) == (col, row)


def test_grid_map_and_grid_share_the_geometry():
    grid = OccupancyGrid.from_origin(40, 20, 0.1, (-1.0, 2.0))
    assert grid.geometry == GridGeometry(0.1, 40, 20, (-1.0, 2.0), (0, 0))
    m = grid.to_map(crop=False)
    assert m.geometry == grid.geometry
    assert m.world_to_cell(-0.95, 2.15) == (0, 1)
    assert GridMap(m.occupancy, 0.1, (5.0, 5.0)).geometry.origin == (5.0, 5.0)


def test_the_seed_contract_origin_is_a_cell_the_geometry_origin_a_point():
    g = OccupancyGrid(100, 100, 0.5)
    assert g.origin == (50, 50)  # the seed contract's name: the cell holding world (0, 0)
    assert g.geometry.origin == (-25.0, -25.0)  # the world corner of cell (0, 0)
    assert g.grid is g.occupancy


@pytest.mark.parametrize(
    ("value", "fragment"),
    [
        (0.0, "must be a number > 0"),
        (-0.05, "must be a number > 0"),
        (math.nan, "must be a number > 0"),
        (math.inf, "must be a number > 0"),
        (1e-7, ">= 1e-06"),
        (2e9, r"<= 1e\+09"),
        ("0.05", "must be a number of metres"),
        (True, "must be a number of metres"),
    ],
)
def test_one_resolution_check_for_grid_and_build(value, fragment):
    with pytest.raises(ParameterError, match=fragment):
        check_resolution(value)
    with pytest.raises(ParameterError, match=fragment):
        OccupancyGrid.growing(value)  # type: ignore[arg-type]


def test_good_resolutions_pass_as_floats():
    assert check_resolution(1) == 1.0 and isinstance(check_resolution(np.float32(0.5)), float)
    assert check_resolution(1e-6) == 1e-6 and check_resolution(1e9) == 1e9
