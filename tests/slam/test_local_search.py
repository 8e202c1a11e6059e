"""The local coarse-to-fine search: the active submap's kept pyramid, and what it finds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gridmap_cli.slam.likelihood import LikelihoodGrid, max_pyramid
from gridmap_cli.slam.matching import bnb_search, exhaustive_search, point_cells, refine
from tests.slam.test_kernels import RES, _room


def _seen_from(world: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    """World points in the frame of a scanner at ``pose`` (float32, as scans are)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    local = world - pose[:2]
    return np.stack([c * local[:, 0] + s * local[:, 1], -s * local[:, 0] + c * local[:, 1]],
                    1).astype(np.float32)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), depth=st.integers(1, 3), batches=st.integers(1, 5))
def test_the_kept_pyramid_is_the_max_pyramid_of_the_field(seed: int, depth: int,
                                                          batches: int) -> None:
    # points inserted batch by batch, spread so the grid grows left, right, up and down
    rng = np.random.default_rng(seed)
    grid = LikelihoodGrid(RES, 0.025, depth)
    for _ in range(batches):
        centre = rng.uniform(-6.0, 6.0, 2)
        grid.insert(centre + rng.normal(0.0, 0.6, (rng.integers(1, 40), 2)))
    assert grid.levels.shape[0] == depth + 1
    # exactly what pooling the field from scratch gives: every coarse cell is the max of
    # the fine block it stands for, so a scan scored on it bounds every offset in the block
    np.testing.assert_array_equal(grid.levels, max_pyramid(grid.field, depth))


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), depth=st.integers(1, 3),
       a=st.integers(0, 4), bx=st.integers(-3, 2), by=st.integers(-3, 2))
def test_a_coarse_score_bounds_every_fine_offset_of_its_block(seed: int, depth: int, a: int,
                                                              bx: int, by: int) -> None:
    world = _room(seed)
    grid = LikelihoodGrid(RES, 0.025, depth)
    grid.insert(world)
    scan = _seen_from(world, (0.07, -0.04, 0.02))
    angles = np.linspace(-0.04, 0.04, 5)
    cells = point_cells(scan, 0.0, 0.0, 0.0, angles, 1 / RES, *grid.offset)
    size = 1 << depth
    x0, y0 = bx * size, by * size

    def score(level: np.ndarray, dx: int, dy: int) -> float:
        i, j = cells[a, :, 0] + dx, cells[a, :, 1] + dy
        inside = (i >= 0) & (i < level.shape[1]) & (j >= 0) & (j < level.shape[0])
        return float(level[j[inside], i[inside]].astype(np.float64).sum() / len(i))

    bound = score(grid.levels[depth], x0, y0)
    fine = [score(grid.field, x0 + u, y0 + v) for v in range(size) for u in range(size)]
    assert max(fine) > 0  # the block is on the room, not off the map
    assert bound >= max(fine) - 1e-9


def test_the_search_finds_an_offset_beyond_the_refinements_basin() -> None:
    world = _room(5)
    grid = LikelihoodGrid(RES, 0.025, 2)
    grid.insert(world)
    true = (0.17, -0.12, math.radians(3.0))
    scan = _seen_from(world, true)
    start = np.zeros(3)
    # the refinement alone, from the prediction 21 cm and 3 degrees off, does not get there
    alone, alone_score, _ = refine(grid.field, 1 / RES, *grid.offset, scan, start, 1.0, 1.0,
                                   1.0, 20)
    assert math.hypot(alone[0] - true[0], alone[1] - true[1]) > 0.05
    # the coarse-to-fine search over +-0.25 m, +-5 degrees starts it in the right basin
    angles = np.radians(np.linspace(-5.0, 5.0, 21))
    cells = point_cells(scan, 0.0, 0.0, 0.0, angles, 1 / RES, *grid.offset)
    a, dx, dy, best = bnb_search(grid.levels, cells, 5, 0.0)
    assert (a, dx, dy, best) == exhaustive_search(grid.field, cells, 5)
    searched = np.array([dx * RES, dy * RES, angles[a]])
    pose, score, _ = refine(grid.field, 1 / RES, *grid.offset, scan, searched, 1.0, 1.0, 1.0,
                            20)
    assert pose[0] == pytest.approx(true[0], abs=0.005)
    assert pose[1] == pytest.approx(true[1], abs=0.005)
    assert pose[2] == pytest.approx(true[2], abs=math.radians(0.1))
    assert score > alone_score + 0.2
