"""Connected regions of a boolean cell mask, and the small morphology ``diff`` needs.

numpy only (no scipy): :func:`label_regions` encodes the mask as runs (maximal
horizontal stretches of set cells, one vectorised pass), joins runs of neighbouring rows
that touch (8-connectivity: they overlap or meet at a corner), and merges the joined
runs by vectorised union-find (hook every root onto the smallest root it touches, then
compress paths, until no edge joins two roots). The work is proportional to the number
of runs, not of cells, so a sparse change mask of a 5000 x 5000 map labels in a fraction
of a second.

Arrays are ``[row, col]`` with row 0 = lowest y, as in :class:`~gridmap_cli.core.records.GridMap`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class Regions:
    """The 8-connected regions of a mask, as arrays indexed by region.

    Regions are numbered in the order of their first cell (lowest row, then leftmost).
    The mask itself is kept as runs (``run_row``, ``run_first``, ``run_last``: a row and
    its inclusive column range) with the region of each (``run_region``), so
    :meth:`mask` can rebuild any chosen regions without a label image.

    Attributes:
        shape: ``(rows, cols)`` of the mask.
        cells: cells per region.
        col_min: leftmost column per region.
        row_min: lowest row per region.
        col_max: rightmost column per region (inclusive).
        row_max: highest row per region (inclusive).
        run_row: row of every run.
        run_first: first column of every run.
        run_last: last column of every run (inclusive).
        run_region: region of every run.
    """

    shape: tuple[int, int]
    cells: IntArray
    col_min: IntArray
    row_min: IntArray
    col_max: IntArray
    row_max: IntArray
    run_row: IntArray
    run_first: IntArray
    run_last: IntArray
    run_region: IntArray

    def __len__(self) -> int:
        return int(self.cells.size)

    def mask(self, keep: IntArray) -> BoolArray:
        """The cells of the regions whose indices are in ``keep``."""
        out = np.zeros(self.shape, dtype=bool)
        chosen = np.isin(self.run_region, keep)
        first, lengths = self.run_first[chosen], self.run_last[chosen] - self.run_first[chosen] + 1
        out[
            np.repeat(self.run_row[chosen], lengths), np.repeat(first, lengths) + _ramps(lengths)
        ] = True
        return out


def dilate(mask: BoolArray, cells: int = 1) -> BoolArray:
    """Grow ``mask`` by ``cells`` in the chessboard metric (a (2k+1) x (2k+1) square)."""
    out = np.asarray(mask, dtype=bool).copy()
    for _ in range(cells):
        grown = out.copy()
        grown[1:, :] |= out[:-1, :]
        grown[:-1, :] |= out[1:, :]
        rows = grown.copy()
        grown[:, 1:] |= rows[:, :-1]
        grown[:, :-1] |= rows[:, 1:]
        out = grown
    return out


def drop_isolated(mask: BoolArray) -> BoolArray:
    """``mask`` without its cells that have no set cell among their 8 neighbours."""
    mask = np.asarray(mask, dtype=bool)
    has_neighbour = np.zeros(mask.shape, dtype=bool)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr or dc:
                has_neighbour |= _shifted(mask, dr, dc)
    return mask & has_neighbour


def _shifted(mask: BoolArray, drow: int, dcol: int) -> BoolArray:
    """``out[r, c] = mask[r + drow, c + dcol]`` (False beyond the edges)."""
    h, w = mask.shape
    out = np.zeros((h, w), dtype=bool)
    rs, re = max(0, -drow), min(h, h - drow)
    cs, ce = max(0, -dcol), min(w, w - dcol)
    if rs < re and cs < ce:
        out[rs:re, cs:ce] = mask[rs + drow : re + drow, cs + dcol : ce + dcol]
    return out


def _runs(mask: BoolArray) -> tuple[IntArray, IntArray, IntArray]:
    """``(row, first_col, last_col)`` of every run of set cells, ordered by row then column."""
    h, w = mask.shape
    padded = np.zeros((h, w + 1), dtype=bool)  # a clear cell ends every row
    padded[:, :w] = mask
    flat = padded.reshape(-1)
    # positions where the value changes: a run starts after the odd ones, ends at the even
    changes = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    if flat[0]:
        changes = np.concatenate(([0], changes))
    starts, stops = changes[0::2], changes[1::2]
    rows, first = np.divmod(starts, w + 1)
    return (
        rows.astype(np.int64),
        first.astype(np.int64),
        (stops - rows * (w + 1) - 1).astype(np.int64),
    )


def _touching_pairs(
    rows: IntArray, first: IntArray, last: IntArray, width: int
) -> tuple[IntArray, IntArray]:
    """Index pairs ``(a, b)`` of runs in rows ``r`` and ``r + 1`` that touch (8-connected).

    Runs of one row are disjoint and sorted, so the runs of row ``r`` touching a run ``b``
    of row ``r + 1`` are a contiguous range: from the first whose last column is at least
    ``first[b] - 1`` to the last whose first column is at most ``last[b] + 1``.
    """
    stride = width + 4  # keys row * stride + col stay ordered for cols in [-1, width + 1]
    first_keys = rows * stride + first + 1
    last_keys = rows * stride + last + 1
    below = (rows - 1) * stride
    lo = np.searchsorted(last_keys, below + first, side="left")  # last >= first[b] - 1
    hi = np.searchsorted(first_keys, below + last + 2, side="right")  # first <= last[b] + 1
    counts = np.maximum(hi - lo, 0)
    b = np.repeat(np.arange(rows.size, dtype=np.int64), counts)
    return np.repeat(lo, counts) + _ramps(counts), b


def _ramps(counts: IntArray) -> IntArray:
    """``0, 1, ..., n - 1`` for every ``n`` in ``counts``, concatenated."""
    total = int(counts.sum())
    return np.arange(total, dtype=np.int64) - np.repeat(np.cumsum(counts) - counts, counts)


def _union_find(n: int, a: IntArray, b: IntArray) -> IntArray:
    """Component id (its smallest member) of each of ``n`` nodes joined by edges ``a``-``b``."""
    parent = np.arange(n, dtype=np.int64)
    while a.size:
        ra, rb = parent[a], parent[b]
        joined = ra != rb
        if not joined.any():
            break
        ra, rb = ra[joined], rb[joined]
        a, b = a[joined], b[joined]
        np.minimum.at(parent, np.maximum(ra, rb), np.minimum(ra, rb))
        while True:  # compress: every node points at its root
            grand = parent[parent]
            if np.array_equal(grand, parent):
                break
            parent = grand
    return parent


def label_regions(mask: BoolArray, *, bridge: int = 0) -> Regions:
    """Find the 8-connected regions of a 2-D boolean ``mask``.

    Args:
        mask: the cells.
        bridge: join cells across gaps of up to ``2 * bridge`` cells: the regions are those
            of the mask grown by ``bridge`` cells (:func:`dilate`), each holding only its
            own cells of ``mask`` (counts and bounds are of those).
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ValueError(f"a 2-D mask is needed, got shape {mask.shape}")
    rows, first, last = _runs(mask)
    if bridge > 0:
        grown_rows, grown_first, grown_last = _runs(dilate(mask, bridge))
        a, b = _touching_pairs(grown_rows, grown_first, grown_last, mask.shape[1])
        grown_roots = _union_find(grown_rows.size, a, b)
        # every run of the mask lies inside one run of the grown mask: the last one
        # starting at or before it
        stride = mask.shape[1] + 1
        inside = np.searchsorted(grown_rows * stride + grown_first, rows * stride + first, "right")
        roots = grown_roots[inside - 1]
    else:
        a, b = _touching_pairs(rows, first, last, mask.shape[1])
        roots = _union_find(rows.size, a, b)
    _root_ids, run_region = np.unique(roots, return_inverse=True)
    run_region = run_region.astype(np.int64).reshape(-1)
    k = _root_ids.size
    cells = np.bincount(run_region, weights=last - first + 1, minlength=k).astype(np.int64)
    col_min = np.full(k, np.iinfo(np.int64).max)
    row_min = np.full(k, np.iinfo(np.int64).max)
    col_max = np.full(k, -1, dtype=np.int64)
    row_max = np.full(k, -1, dtype=np.int64)
    np.minimum.at(col_min, run_region, first)
    np.minimum.at(row_min, run_region, rows)
    np.maximum.at(col_max, run_region, last)
    np.maximum.at(row_max, run_region, rows)
    return Regions(
        shape=(int(mask.shape[0]), int(mask.shape[1])),
        cells=cells,
        col_min=col_min,
        row_min=row_min,
        col_max=col_max,
        row_max=row_max,
        run_row=rows,
        run_first=first,
        run_last=last,
        run_region=run_region,
    )
