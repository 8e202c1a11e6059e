"""Connected regions and morphology (maps/regions.py) against a plain flood fill."""

from __future__ import annotations

from collections import deque

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from gridmap_cli.maps.regions import dilate, drop_isolated, label_regions


def flood_fill_regions(mask: np.ndarray, reach: int = 1) -> set[tuple[int, int, int, int, int]]:
    """Regions as (cells, col_min, row_min, col_max, row_max): cells joined when their
    chessboard distance is at most ``reach`` (1 = 8-connectivity), by breadth-first search."""
    cells = {(int(r), int(c)) for r, c in zip(*np.nonzero(mask), strict=True)}
    seen: set[tuple[int, int]] = set()
    out = set()
    for start in sorted(cells):
        if start in seen:
            continue
        seen.add(start)
        queue, members = deque([start]), []
        while queue:
            r, c = queue.popleft()
            members.append((r, c))
            for dr in range(-reach, reach + 1):
                for dc in range(-reach, reach + 1):
                    other = (r + dr, c + dc)
                    if other in cells and other not in seen:
                        seen.add(other)
                        queue.append(other)
        rows = [m[0] for m in members]
        cols = [m[1] for m in members]
        out.add((len(members), min(cols), min(rows), max(cols), max(rows)))
    return out


def as_set(mask: np.ndarray, bridge: int = 0) -> set[tuple[int, int, int, int, int]]:
    found = label_regions(mask, bridge=bridge)
    return {
        (int(n), int(c0), int(r0), int(c1), int(r1))
        for n, c0, r0, c1, r1 in zip(
            found.cells, found.col_min, found.row_min, found.col_max, found.row_max, strict=True
        )
    }


masks = arrays(np.bool_, st.tuples(st.integers(1, 12), st.integers(1, 12)))


@settings(max_examples=150, deadline=None)
@given(masks)
def test_regions_match_a_flood_fill(mask: np.ndarray) -> None:
    assert as_set(mask) == flood_fill_regions(mask)


@settings(max_examples=100, deadline=None)
@given(masks)
def test_bridged_regions_join_cells_up_to_three_apart(mask: np.ndarray) -> None:
    # grown by one cell each, two cells touch when at most 3 apart (a gap of 2)
    assert as_set(mask, bridge=1) == flood_fill_regions(mask, reach=3)


@settings(max_examples=60, deadline=None)
@given(masks, st.data())
def test_mask_rebuilds_the_chosen_regions(mask: np.ndarray, data: st.DataObject) -> None:
    found = label_regions(mask)
    chosen = data.draw(
        st.sets(st.sampled_from(range(len(found)))) if len(found) else st.just(set())
    )
    keep = np.array(sorted(chosen), dtype=np.int64)
    rebuilt = found.mask(keep)
    assert not (rebuilt & ~mask).any()
    assert int(rebuilt.sum()) == int(found.cells[keep].sum())
    assert np.array_equal(found.mask(np.arange(len(found))), mask)


def test_corner_touching_cells_are_one_region() -> None:
    mask = np.zeros((4, 5), dtype=bool)
    mask[0, 0] = mask[1, 1] = mask[2, 2] = True  # a diagonal: 8-connected
    mask[0, 4] = True
    found = label_regions(mask)
    assert sorted(found.cells.tolist()) == [1, 3]


def test_a_serpentine_is_one_region() -> None:
    # a long snake whose runs meet in alternating ends: many hops for the union-find
    mask = np.zeros((401, 60), dtype=bool)
    mask[::2, :] = True
    mask[1::4, -1] = True
    mask[3::4, 0] = True
    found = label_regions(mask)
    assert len(found) == 1
    assert int(found.cells[0]) == int(mask.sum())
    assert (found.col_min[0], found.row_min[0], found.col_max[0], found.row_max[0]) == (
        0,
        0,
        59,
        400,
    )


def test_empty_mask() -> None:
    found = label_regions(np.zeros((3, 4), dtype=bool))
    assert len(found) == 0
    assert not found.mask(np.zeros(0, dtype=np.int64)).any()


def test_dilate_is_a_chessboard_square() -> None:
    mask = np.zeros((7, 7), dtype=bool)
    mask[3, 3] = True
    grown = dilate(mask, 2)
    expected = np.zeros((7, 7), dtype=bool)
    expected[1:6, 1:6] = True
    assert np.array_equal(grown, expected)
    assert np.array_equal(dilate(mask, 0), mask)


def test_drop_isolated_keeps_cells_with_a_neighbour() -> None:
    mask = np.zeros((5, 6), dtype=bool)
    mask[0, 0] = True  # alone
    mask[2, 2] = mask[3, 3] = True  # diagonal pair
    mask[0, 5] = mask[1, 5] = True  # vertical pair at the edge
    expected = mask.copy()
    expected[0, 0] = False
    assert np.array_equal(drop_isolated(mask), expected)
