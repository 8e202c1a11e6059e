"""Map diff (maps/diff.py, maps/diff_picture.py): the change rule, alignment, the picture,
and the simulated building with a moved pallet and a new wall (sample_logs/changes.py)."""

from __future__ import annotations

import numpy as np
import pytest

from gridmap_cli.core.geometry import GridGeometry
from gridmap_cli.core.records import GridMap
from gridmap_cli.errors import InputError, ParameterError
from gridmap_cli.maps.diff import diff_maps, lattice_offset
from gridmap_cli.maps.diff_picture import APPEARED_COLOR, VANISHED_COLOR, render_diff
from gridmap_cli.maps.loading import LoadedMap
from sample_logs import changes

FREE, OCC, UNK = 0, 100, -1
RES = 0.1


def loaded(grid: np.ndarray, origin=(0.0, 0.0), res: float = RES, occ=0.65, free=0.196):
    """A LoadedMap of an int grid (row 0 = lowest y)."""
    m = GridMap(np.asarray(grid, dtype=np.int8), res, origin)
    return LoadedMap(map=m, mode="trinary", negate=0, occupied_thresh=occ, free_thresh=free)


def free_room(h: int = 20, w: int = 30) -> np.ndarray:
    return np.full((h, w), FREE, dtype=np.int8)


# ------------------------------------------------------------------- the change rule


def test_identical_maps_have_no_changes() -> None:
    grid = free_room()
    grid[10, 5:25] = OCC
    d = diff_maps(loaded(grid), loaded(grid))
    s = d.summary()
    assert s["appeared"] == {"cells": 0, "area_m2": 0.0}
    assert s["vanished"]["cells"] == 0 and s["newly_observed"]["cells"] == 0
    assert s["compared"]["cells"] == grid.size
    assert d.regions == ()


def test_a_wall_moved_by_one_cell_is_flicker_not_change() -> None:
    old, new = free_room(), free_room()
    old[10, 5:25] = OCC
    new[11, 5:25] = OCC  # the edge moved by a cell, as range noise does
    d = diff_maps(loaded(old), loaded(new))
    assert not d.appeared.any() and not d.vanished.any()
    assert d.regions == ()


def test_a_new_wall_one_cell_thick_is_one_region_with_its_bounds() -> None:
    old, new = free_room(), free_room()
    new[4, 3:13] = OCC  # cols 3..12 of row 4
    d = diff_maps(loaded(old, origin=(-1.0, 2.0)), loaded(new, origin=(-1.0, 2.0)))
    assert int(d.appeared.sum()) == 10
    (region,) = d.regions
    assert region.kind == "appeared" and region.cells == 10
    assert region.area_m2 == pytest.approx(10 * RES * RES)
    # cell edges: x from -1 + 3 * 0.1 to -1 + 13 * 0.1, y from 2 + 4 * 0.1 to 2 + 5 * 0.1
    assert region.bounds == pytest.approx((-0.7, 2.4, 0.3, 2.5))


def test_an_obstacle_that_vanished() -> None:
    old, new = free_room(), free_room()
    old[5:8, 10:14] = OCC
    d = diff_maps(loaded(old), loaded(new))
    assert int(d.vanished.sum()) == 12 and not d.appeared.any()
    (region,) = d.regions
    assert region.kind == "vanished" and region.cells == 12
    assert region.bounds == pytest.approx((1.0, 0.5, 1.4, 0.8))


def test_next_to_an_old_obstacle_nothing_appears() -> None:
    old, new = free_room(), free_room()
    old[10, 5:25] = OCC
    new[10, 5:25] = OCC
    new[9, 5:25] = OCC  # thicker by one cell: within one cell of the old wall
    new[7, 5:25] = OCC  # two cells off: a new obstacle
    d = diff_maps(loaded(old), loaded(new))
    assert np.array_equal(np.flatnonzero(d.appeared.any(axis=1)), [7])
    assert [r.cells for r in d.regions] == [20]


def test_isolated_cells_are_dropped_and_small_regions_not_listed() -> None:
    old, new = free_room(), free_room()
    new[3, 3] = OCC  # alone
    new[10, 10] = new[10, 11] = OCC  # a pair: counted, but under 4 cells
    d = diff_maps(loaded(old), loaded(new))
    assert int(d.appeared.sum()) == 2 and not d.appeared[3, 3]
    assert d.regions == ()
    assert d.min_area_m2 == pytest.approx(4 * RES * RES)
    listed = diff_maps(loaded(old), loaded(new), min_area_m2=2 * RES * RES)
    assert [r.cells for r in listed.regions] == [2]


def test_regions_bridge_gaps_of_two_cells_and_sort_largest_first() -> None:
    old, new = free_room(30, 40), free_room(30, 40)
    new[5, 2:6] = OCC
    new[5, 8:12] = OCC  # two cells after the first: one region of 8 cells
    new[20, 2:6] = OCC
    new[20, 9:14] = OCC  # three cells after: a region of its own
    old[25, 20:30] = OCC  # vanished, 10 cells
    d = diff_maps(loaded(old), loaded(new))
    assert [(r.kind, r.cells) for r in d.regions] == [
        ("vanished", 10), ("appeared", 8), ("appeared", 5), ("appeared", 4),
    ]  # fmt: skip
    assert d.regions[1].cell_bounds == (2, 5, 11, 5)


def test_only_cells_both_maps_observed_are_compared() -> None:
    old, new = free_room(), free_room()
    old[:, :10] = UNK
    new[5, 0:8] = OCC  # where the old map saw nothing: newly observed, not appeared
    old[15, 20:28] = OCC
    new[15, 20:28] = UNK  # the new map no longer sees it: not vanished
    d = diff_maps(loaded(old), loaded(new))
    assert not d.appeared.any() and not d.vanished.any()
    assert int(d.newly_observed.sum()) == 20 * 10
    assert d.compared_cells == 20 * 30 - 20 * 10 - 8


def test_each_map_is_classified_by_its_own_thresholds() -> None:
    old, new = free_room(), free_room()
    old[4, 3:13] = 30
    new[4, 3:13] = 70
    # 30 % is free for an old map whose free threshold is 0.35; 70 % is occupied at 0.65
    d = diff_maps(loaded(old, free=0.35, occ=0.9), loaded(new))
    assert int(d.appeared.sum()) == 10
    # with the usual 0.196 the old cells were unknown: nothing to compare
    d = diff_maps(loaded(old), loaded(new))
    assert not d.appeared.any() and int(d.newly_observed.sum()) == 10


# ------------------------------------------------------------------- alignment


def test_maps_of_different_extents_are_compared_on_the_new_cells() -> None:
    old = free_room(10, 12)  # old covers new's cols 5..16, rows 3..12
    old[6, 2:8] = OCC  # -> new row 9, cols 7..12
    new = free_room()
    d = diff_maps(loaded(old, origin=(0.5, 0.3)), loaded(new, origin=(0.0, 0.0)))
    assert d.offset_cells == (5, 3)
    assert np.array_equal(np.argwhere(d.vanished), [[9, c] for c in range(7, 13)])
    (region,) = d.regions
    assert region.bounds == pytest.approx((0.7, 0.9, 1.3, 1.0))
    assert d.compared_cells == 10 * 12
    assert int(d.newly_observed.sum()) == 20 * 30 - 10 * 12


def test_lattice_offsets_within_a_millionth_of_a_cell() -> None:
    new = GridMap(np.zeros((2, 2), np.int8), 0.05, (1.0, 2.0))
    near = GridMap(np.zeros((2, 2), np.int8), 0.05, (1.0 - 7 * 0.05 + 1e-9, 2.0 + 3 * 0.05))
    assert lattice_offset(near, new, ("a", "b")) == (-7, 3)
    half = GridMap(np.zeros((2, 2), np.int8), 0.05, (1.025, 2.0))
    with pytest.raises(InputError, match=r"a, b: .*0\.500000 cells apart along x"):
        lattice_offset(half, new, ("a", "b"))
    off = GridMap(np.zeros((2, 2), np.int8), 0.05, (1.0, 2.0 + 0.05 * 1e-5))
    with pytest.raises(InputError, match="along y"):
        lattice_offset(off, new, ("a", "b"))


def test_different_resolutions_are_refused() -> None:
    with pytest.raises(InputError, match=r"resolutions differ \(0\.05 and 0\.1 m"):
        diff_maps(loaded(free_room(), res=0.05), loaded(free_room(), res=0.1))


def test_origins_with_different_yaws_are_refused() -> None:
    turned = LoadedMap(
        map=GridMap(free_room(), RES, (0.0, 0.0)), mode="trinary", negate=0,
        occupied_thresh=0.65, free_thresh=0.196, yaw=0.1,
    )  # fmt: skip
    with pytest.raises(InputError, match="yaws differ"):
        diff_maps(turned, loaded(free_room()))


def test_a_negative_minimum_area_is_a_usage_error() -> None:
    with pytest.raises(ParameterError, match="minimum area"):
        diff_maps(loaded(free_room()), loaded(free_room()), min_area_m2=-1.0)


# ------------------------------------------------------------------- the picture


def test_picture_colours_regions_and_dims_the_new_map() -> None:
    old, new = free_room(), free_room()
    new[0, :] = OCC  # an obstacle in both maps, drawn dimmed
    old[0, :] = OCC
    new[4, 3:13] = OCC  # appeared
    old[15, 20:26] = OCC  # vanished
    d = diff_maps(loaded(old), loaded(new))
    pic = render_diff(d, occupied_thresh=0.65, free_thresh=0.196, scale=2, scale_bar=False)
    height = 20 * 2
    assert pic.ndim == 3 and pic.shape[0] > height and pic.shape[1] >= 30 * 2  # legend below
    image_row = lambda row: (20 - 1 - row) * 2  # noqa: E731  (north up, scale 2)
    assert tuple(pic[image_row(4), 3 * 2]) == APPEARED_COLOR
    assert tuple(pic[image_row(15), 20 * 2 + 1]) == VANISHED_COLOR
    # dimmed: 255 - 0.45 * (255 - grey): free 254 -> 254.55 -> 255, occupied 0 -> 140.25
    assert tuple(pic[image_row(10), 15 * 2]) == (255, 255, 255)
    assert tuple(pic[image_row(0), 15 * 2]) == (140, 140, 140)
    assert (pic[height:] == 255).mean() > 0.5  # a white legend strip


def test_auto_scale_and_pixel_limit() -> None:
    d = diff_maps(loaded(free_room()), loaded(free_room()))
    pic = render_diff(d, occupied_thresh=0.65, free_thresh=0.196)
    assert pic.shape[1] == 30 * 8  # 800 px would need 27 per cell; at most 8
    with pytest.raises(ParameterError, match="--scale"):
        render_diff(d, occupied_thresh=0.65, free_thresh=0.196, scale=10_000)


# ------------------------------------------------------------------- the simulated building


@pytest.fixture(scope="module")
def scene() -> tuple[LoadedMap, LoadedMap]:
    wrap = lambda m: LoadedMap(  # noqa: E731
        map=m, mode="trinary", negate=0, occupied_thresh=0.65, free_thresh=0.25
    )
    return wrap(changes.before_map()), wrap(changes.after_map())


def box_cells_bounds(box: changes.Box, res: float = changes.RESOLUTION) -> tuple[float, ...]:
    """Outer edges of the cells (lattice of the world origin) the box's faces lie in."""
    x0, y0, x1, y1 = box
    lattice = GridGeometry(res, 1, 1)  # anchored at world (0, 0)
    c0, r0 = lattice.cell(x0, y0)
    c1, r1 = lattice.cell(x1, y1)
    return (*lattice.corner(c0, r0), *lattice.corner(c1 + 1, r1 + 1))


def test_the_new_wall_and_the_moved_pallet_are_found(scene) -> None:
    old, new = scene
    d = diff_maps(old, new)
    regions = {
        ("appeared", changes.NEW_WALL): None,
        ("appeared", changes.PALLET_AFTER): None,
        ("vanished", changes.PALLET_BEFORE): None,
    }
    for kind, box in regions:
        expected = box_cells_bounds(box)
        match = [
            r for r in d.regions
            if r.kind == kind and np.allclose(r.bounds, expected, atol=changes.RESOLUTION + 1e-9)
        ]  # fmt: skip
        assert len(match) == 1, (kind, box, expected, d.regions)
    assert len(d.regions) == 3, d.regions
    # the wall: 2.05 m x 5 cm, two rows of cells; (a face in each, at a cell centre)
    wall = next(r for r in d.regions if r.bounds[2] - r.bounds[0] > 2.0)
    assert wall.bounds == pytest.approx((-2.05, -1.85, 0.05, -1.75), abs=0.051)
    assert 0.5 * 41 * 2 <= wall.cells <= 41 * 2


@pytest.mark.parametrize(
    ("pose_jitter", "seeds"),
    [((0.0, 0.0), (1, 2)), ((0.0, 0.0), (5, 6)), ((0.01, 0.003), (7, 8))],
)
def test_two_runs_of_the_same_building_show_no_false_regions(pose_jitter, seeds) -> None:
    """2 cm range noise (and optionally 1 cm / 0.17 degree pose jitter), other scans."""
    wrap = lambda m: LoadedMap(  # noqa: E731
        map=m, mode="trinary", negate=0, occupied_thresh=0.65, free_thresh=0.25
    )
    first = changes.simulated_map(n_scans=200, seed=seeds[0], pose_jitter=pose_jitter)
    second = changes.simulated_map(n_scans=233, seed=seeds[1], pose_jitter=pose_jitter)
    d = diff_maps(wrap(first), wrap(second))
    false_area = sum(r.area_m2 for r in d.regions)
    assert false_area < 0.05, d.regions  # "well under a quarter of a square metre"
    assert d.compared_cells * changes.RESOLUTION**2 > 150  # most of the 160 m² building


def test_two_halves_of_a_real_run_show_little_false_change(real_logs) -> None:
    """intel-corrected (SLAM-corrected poses): the first and second 1325 s of one run
    through a static lab. What is found (people, doors, noise) stays under 0.25 m²."""
    from gridmap_cli.mapping.pipeline import build_map
    from gridmap_cli.mapping.settings import TimeWindow

    log = real_logs / "carmen_corrected" / "intel-corrected.log.gz"
    half = 1325 * 10**9
    maps = [
        build_map([log], window=TimeWindow(start, end, relative=True)).map
        for start, end in ((None, half), (half, None))
    ]
    wrap = lambda m: LoadedMap(  # noqa: E731  (the saver thresholds the image is drawn with)
        map=m, mode="trinary", negate=0, occupied_thresh=0.65, free_thresh=0.25
    )
    d = diff_maps(wrap(maps[0]), wrap(maps[1]))
    assert d.compared_cells * 0.05**2 > 200  # the halves overlap over most of the lab
    assert sum(r.area_m2 for r in d.regions) < 0.25, d.regions
