"""Map measurements shared by the accuracy and real-log acceptance tests (numpy only)."""

from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.records import GridMap

BoolArray = NDArray[np.bool_]

#: map_server's trinary thresholds (percent): >= 65 occupied, <= 25 free.
OCCUPIED = 65
FREE = 25


def occupied(m: GridMap) -> BoolArray:
    """Cells map_server would load as occupied."""
    return m.occupancy >= OCCUPIED


def free(m: GridMap) -> BoolArray:
    """Cells map_server would load as free (observed and <= 25 %)."""
    return (m.occupancy >= 0) & (m.occupancy <= FREE)


def known(m: GridMap) -> BoolArray:
    """Cells observed at least once."""
    return m.occupancy >= 0


def shift(mask: BoolArray, drow: int, dcol: int) -> BoolArray:
    """``out[r, c] = mask[r + drow, c + dcol]`` (False beyond the edges)."""
    h, w = mask.shape
    out = np.zeros_like(mask)
    rs, re = max(0, -drow), min(h, h - drow)
    cs, ce = max(0, -dcol), min(w, w - dcol)
    if rs < re and cs < ce:
        out[rs:re, cs:ce] = mask[rs + drow : re + drow, cs + dcol : ce + dcol]
    return out


def dilate(mask: BoolArray, cells: int = 1) -> BoolArray:
    """Grow ``mask`` by ``cells`` in the chessboard metric (a (2k+1) x (2k+1) square)."""
    out = mask.copy()
    for dr in range(-cells, cells + 1):
        for dc in range(-cells, cells + 1):
            out |= shift(mask, dr, dc)
    return out


LINE_DIRECTIONS = ((0, 1), (1, 0), (1, 1), (1, -1))


def line_fraction(m: GridMap) -> float:
    """Fraction of occupied cells lying inside a straight run of >= 3 occupied cells.

    A cell counts when both of its neighbours along one of the four grid directions
    (horizontal, vertical, the two diagonals) are occupied too: the cell is part of a
    wall trace. Hits of a scan whose pose is wrong land beside the wall the other scans
    drew, as isolated speckle, so this fraction falls when poses are inconsistent.
    """
    occ = occupied(m)
    n = int(occ.sum())
    if n == 0:
        return 0.0
    on_line = np.zeros_like(occ)
    for dr, dc in LINE_DIRECTIONS:
        on_line |= shift(occ, dr, dc) & shift(occ, -dr, -dc)
    return float((occ & on_line).sum()) / n


def contested_fraction(m: GridMap) -> float:
    """Fraction of the cells next to occupied ones that are neither free nor occupied."""
    occ = occupied(m)
    band = dilate(occ, 1) & known(m) & ~occ
    grey = band & ~free(m)
    return float(grey.sum()) / max(1, int(band.sum()))


def occupied_per_free(m: GridMap) -> float:
    """Occupied cells per free cell."""
    return float(occupied(m).sum()) / max(1, int(free(m).sum()))


def jitter_carmen_log(src: Path, dst: Path, sigma_xy: float, sigma_yaw: float,
                      seed: int = 0) -> None:
    """Copy a CARMEN log to ``dst`` (plain text) with every FLASER pose jittered.

    Both poses of a FLASER line (laser and odometry) get the same Gaussian offset, so
    the laser pose the reader uses is off by about ``sigma_xy`` metres and ``sigma_yaw``
    radians, independently from scan to scan: a map built from it is a deliberately
    inconsistent one.
    """
    rng = np.random.default_rng(seed)
    opener = gzip.open if src.suffix == ".gz" else open
    with opener(src, "rt") as fin, open(dst, "w") as fout:
        for line in fin:
            tokens = line.split()
            if tokens and tokens[0] == "FLASER":
                n = int(tokens[1])
                dx, dy = (float(v) for v in rng.normal(0.0, sigma_xy, 2))
                dyaw = float(rng.normal(0.0, sigma_yaw))
                for base in (2 + n, 5 + n):
                    tokens[base] = repr(float(tokens[base]) + dx)
                    tokens[base + 1] = repr(float(tokens[base + 1]) + dy)
                    yaw = float(tokens[base + 2]) + dyaw
                    tokens[base + 2] = repr(math.atan2(math.sin(yaw), math.cos(yaw)))
                line = " ".join(tokens) + "\n"
            fout.write(line)
