"""The matching kernels against brute force and first principles."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gridmap_cli.slam.likelihood import LikelihoodGrid, max_pyramid
from gridmap_cli.slam.matching import bnb_search, exhaustive_search, point_cells, refine
from gridmap_cli.slam.points import angular_step, thin

RES = 0.05


def _room(seed: int, n_extra: int = 6) -> np.ndarray:
    """Points on a 4 x 3 m room outline plus a few random boxes' corners (world metres)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, 80, endpoint=False)
    walls = [np.stack([-2 + 4 * t, np.full_like(t, -1.5)], 1),
             np.stack([np.full_like(t, 2.0), -1.5 + 3 * t], 1),
             np.stack([2 - 4 * t, np.full_like(t, 1.5)], 1),
             np.stack([np.full_like(t, -2.0), 1.5 - 3 * t], 1)]
    extra = rng.uniform([-1.8, -1.3], [1.8, 1.3], (n_extra, 2))
    return np.concatenate([*walls, extra])


def test_splat_is_the_gaussian_of_the_distance_to_the_nearest_point() -> None:
    grid = LikelihoodGrid(RES, 0.05)
    grid.insert(np.array([[0.0125, 0.0125], [1.0, 1.0]]))
    ox, oy = grid.offset
    # cell (0, 0) centre (0.025, 0.025): distance sqrt(2) * 0.0125 from the first point
    d2 = 2 * 0.0125**2
    assert grid.field[-oy, -ox] == pytest.approx(math.exp(-d2 / (2 * 0.05**2)), rel=1e-6)
    # two cells right: centre (0.125, 0.025), dx 0.1125, dy 0.0125
    d2 = 0.1125**2 + 0.0125**2
    assert grid.field[-oy, -ox + 2] == pytest.approx(math.exp(-d2 / (2 * 0.05**2)), rel=1e-6)
    # far from both points: nothing
    assert grid.field[-oy + 10, -ox + 10] == 0.0


def test_grid_grows_without_losing_what_it_holds() -> None:
    grid = LikelihoodGrid(RES, 0.05)
    grid.insert(np.array([[0.0, 0.0]]))
    before = grid.field.max()
    grid.insert(np.array([[40.0, -30.0]]))
    ox, oy = grid.offset
    assert grid.field[-oy, -ox] == pytest.approx(before)
    assert grid.field[int(-30 / RES) - oy, int(40 / RES) - ox] > 0.5


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), depth=st.integers(1, 4))
def test_max_pyramid_bounds_every_offset_of_its_block(seed: int, depth: int) -> None:
    rng = np.random.default_rng(seed)
    field = rng.random((23, 17)).astype(np.float32)
    pyramid = max_pyramid(field, depth)
    for d in range(depth + 1):
        size = 1 << d
        for j in range(field.shape[0]):
            for i in range(field.shape[1]):
                block = field[j : j + size, i : i + size]
                assert pyramid[d, j, i] == block.max()


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), dx=st.floats(-0.4, 0.4), dy=st.floats(-0.4, 0.4),
       dyaw=st.floats(-0.15, 0.15), depth=st.integers(1, 5))
def test_branch_and_bound_finds_the_exhaustive_optimum(seed: int, dx: float, dy: float,
                                                       dyaw: float, depth: int) -> None:
    world = _room(seed)
    grid = LikelihoodGrid(RES, 0.05)
    grid.insert(world)
    # the scan: the room seen from (dx, dy, dyaw), i.e. world points in that frame
    c, s = math.cos(dyaw), math.sin(dyaw)
    local = world - [dx, dy]
    scan = np.stack([c * local[:, 0] + s * local[:, 1], -s * local[:, 0] + c * local[:, 1]],
                    1).astype(np.float32)
    angles = np.linspace(-0.2, 0.2, 17)
    cells = point_cells(scan, 0.0, 0.0, 0.0, angles, 1 / RES, *grid.offset)
    window = 10
    brute = exhaustive_search(grid.field, cells, window)
    found = bnb_search(max_pyramid(grid.field, depth), cells, window, 0.0)
    assert found[3] == pytest.approx(brute[3], abs=1e-12)
    # the same candidate unless two score exactly the same
    if found[:3] != brute[:3]:
        a = found[0]
        single = point_cells(scan, found[1] * RES, found[2] * RES, angles[a], np.zeros(1),
                             1 / RES, *grid.offset)
        assert exhaustive_search(grid.field, single, 0)[3] == pytest.approx(brute[3], abs=1e-12)


def test_branch_and_bound_gives_up_below_the_minimum_score() -> None:
    grid = LikelihoodGrid(RES, 0.05)
    grid.insert(_room(1))
    far = (_room(1) + np.array([30.0, 30.0])).astype(np.float32)  # all off the grid
    cells = point_cells(far, 0.0, 0.0, 0.0, np.zeros(1), 1 / RES, *grid.offset)
    assert bnb_search(max_pyramid(grid.field, 3), cells, 8, 0.1)[3] == -1.0


def test_refinement_recovers_a_sub_cell_offset() -> None:
    world = _room(3)
    grid = LikelihoodGrid(RES, 0.05)
    grid.insert(world)
    true = (0.013, -0.021, 0.012)
    c, s = math.cos(true[2]), math.sin(true[2])
    local = world - true[:2]
    scan = np.stack([c * local[:, 0] + s * local[:, 1], -s * local[:, 0] + c * local[:, 1]],
                    1).astype(np.float32)
    pose, score, normal = refine(grid.field, 1 / RES, *grid.offset, scan,
                                 np.zeros(3), 1.0, 0.0, 0.0, 50)
    assert pose[0] == pytest.approx(true[0], abs=0.001)
    assert pose[1] == pytest.approx(true[1], abs=0.001)
    assert pose[2] == pytest.approx(true[2], abs=0.0005)
    assert score > 0.85  # interpolated between cell centres: a point itself scores below 1
    # a closed room pins down every direction
    assert np.linalg.eigvalsh(normal[:2, :2])[0] > 0


def test_thin_keeps_points_at_least_the_spacing_apart_in_order() -> None:
    pts = np.array([[0.0, 0.0], [0.01, 0.0], [0.06, 0.0], [0.07, 0.0], [0.2, 0.0]])
    assert thin(pts, 0.05).tolist() == [[0.0, 0.0], [0.06, 0.0], [0.2, 0.0]]


def test_angular_step_moves_the_far_points_by_the_linear_step() -> None:
    pts = np.array([[10.0, 0.0]] * 20, dtype=np.float32)
    step = angular_step(pts, 0.05)
    # chord of a 10 m radius over the step: 2 r sin(step / 2) = 0.05
    assert 2 * 10 * math.sin(step / 2) == pytest.approx(0.05, rel=1e-6)
