"""Likelihood grids: where a scan's points are expected to fall, and their max-pooled pyramid.

A grid holds, per cell, ``max_p exp(-d(p)² / (2 σ²))`` over the points ``p`` inserted so
far, with ``d`` the distance from the point to the cell centre: 1 on a wall, falling off
within a few σ (Olson's blurred "rasterised lookup table"). Values only ever grow, so a
point is inserted by raising the cells within ``3 σ`` of it (:func:`_splat_levels`): no
re-blurring of the whole grid per scan.

The lattice is the world's: cell ``(i, j)`` covers ``[(ox + i) res, (ox + i + 1) res)`` in x
(likewise y) for the grid's integer cell offset ``(ox, oy)``, so grids of one resolution
share their cell borders. Grids grow by whole blocks when points fall outside.

The pyramid for branch and bound (Hess et al. 2016): level ``d`` holds, at cell ``(i, j)``,
the maximum of the fine cells ``[i, i + 2^d) x [j, j + 2^d)``. A scan placed at a coarse
candidate offset and scored on level ``d`` therefore bounds from above the score of every
fine offset in the ``2^d x 2^d`` block the candidate stands for (:func:`max_pyramid`).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

_GROW = 64  # cells added on each side beyond what is needed when a grid grows


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _splat_levels(levels: NDArray[np.float32], us: NDArray[np.float64],
                  vs: NDArray[np.float64], sigma_cells: float, radius: int) -> None:
    """Raise the cells of ``levels[0]`` near each point ``(u, v)`` to its Gaussian.

    The cells within ``radius`` of the point; the max pyramid above (levels 1 and up, if
    any) is kept exact. Level ``d`` at ``(i, j)`` is the max of the fine cells
    ``[i, i + 2^d) x [j, j + 2^d)``, so a fine cell raised to ``v`` raises to ``v`` the
    level-``d`` cells ``(i - 2^d, i] x (j - 2^d, j]``: values only grow, so raising is the
    whole update.
    """
    depth = levels.shape[0] - 1
    height, width = levels.shape[1], levels.shape[2]
    inv = -0.5 / (sigma_cells * sigma_cells)
    for k in range(us.shape[0]):
        u, v = us[k], vs[k]
        ci, cj = math.floor(u), math.floor(v)
        for j in range(max(cj - radius, 0), min(cj + radius + 1, height)):
            dv = j + 0.5 - v
            for i in range(max(ci - radius, 0), min(ci + radius + 1, width)):
                du = i + 0.5 - u
                value = math.exp((du * du + dv * dv) * inv)
                if value <= levels[0, j, i]:
                    continue
                levels[0, j, i] = value
                for d in range(1, depth + 1):
                    size = 1 << d
                    for q in range(max(j - size + 1, 0), j + 1):
                        for p in range(max(i - size + 1, 0), i + 1):
                            if value > levels[d, q, p]:
                                levels[d, q, p] = value


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pool(fine: NDArray[np.float32], half: int) -> NDArray[np.float32]:
    """One pyramid step: the max of ``fine`` at ``(i, j)``, ``(i + half, j)``, ... (0 outside)."""
    height, width = fine.shape
    out = np.zeros_like(fine)
    for j in range(height):
        j2 = j + half
        for i in range(width):
            i2 = i + half
            m = fine[j, i]
            if i2 < width and fine[j, i2] > m:
                m = fine[j, i2]
            if j2 < height:
                if fine[j2, i] > m:
                    m = fine[j2, i]
                if i2 < width and fine[j2, i2] > m:
                    m = fine[j2, i2]
            out[j, i] = m
    return out


def max_pyramid(field: NDArray[np.float32], depth: int) -> NDArray[np.float32]:
    """Levels ``0..depth`` of the max pyramid, stacked as ``(depth + 1, h, w)``.

    Level ``d`` is the max of the fine cells ``[i, i + 2^d) x [j, j + 2^d)`` (cells
    outside the grid count as 0).
    """
    levels = np.empty((depth + 1, *field.shape), dtype=np.float32)
    levels[0] = field
    for d in range(1, depth + 1):
        levels[d] = _pool(levels[d - 1], 1 << (d - 1))
    return levels


class LikelihoodGrid:
    """A growing likelihood field in world-aligned cells (see the module docstring).

    With ``depth`` > 0 the grid also keeps its max pyramid (``levels``, as
    :func:`max_pyramid` would compute it) up to date as points are inserted, for the
    multi-resolution local search; ``field`` is then ``levels[0]``.
    """

    def __init__(self, resolution: float, sigma: float, depth: int = 0) -> None:
        self.resolution = resolution
        self.sigma_cells = sigma / resolution
        self.radius = max(1, math.ceil(3.0 * self.sigma_cells))
        self.offset = (0, 0)  # (ox, oy): world cell index of field[0, 0]
        self.levels: NDArray[np.float32] = np.zeros((depth + 1, 0, 0), dtype=np.float32)

    @property
    def field(self) -> NDArray[np.float32]:
        """The likelihood per cell, ``(h, w)``."""
        field: NDArray[np.float32] = self.levels[0]
        return field

    @property
    def empty(self) -> bool:
        """Whether no point was inserted yet."""
        return bool(self.levels[0].size == 0)

    def insert(self, world_points: NDArray[np.float64]) -> None:
        """Add points given in world metres, ``(n, 2)``."""
        if len(world_points) == 0:
            return
        cells = world_points / self.resolution
        lo = np.floor(cells.min(axis=0)).astype(np.int64) - self.radius
        hi = np.floor(cells.max(axis=0)).astype(np.int64) + self.radius + 1
        self._cover(int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1]))
        us = np.ascontiguousarray(cells[:, 0] - self.offset[0])
        vs = np.ascontiguousarray(cells[:, 1] - self.offset[1])
        _splat_levels(self.levels, us, vs, self.sigma_cells, self.radius)

    def _cover(self, i0: int, j0: int, i1: int, j1: int) -> None:
        """Grow the field so world cells ``[i0, i1) x [j0, j1)`` are inside it."""
        ox, oy = self.offset
        height, width = self.levels.shape[1:]
        size = self.levels[0].size
        if size and i0 >= ox and j0 >= oy and i1 <= ox + width and j1 <= oy + height:
            return
        if size == 0:
            nx0, ny0, nx1, ny1 = i0 - _GROW, j0 - _GROW, i1 + _GROW, j1 + _GROW
        else:
            nx0 = min(ox, i0 - _GROW) if i0 < ox else ox
            ny0 = min(oy, j0 - _GROW) if j0 < oy else oy
            nx1 = max(ox + width, i1 + _GROW) if i1 > ox + width else ox + width
            ny1 = max(oy + height, j1 + _GROW) if j1 > oy + height else oy + height
        grown = np.zeros((self.levels.shape[0], ny1 - ny0, nx1 - nx0), dtype=np.float32)
        if size:
            grown[0, oy - ny0 : oy - ny0 + height, ox - nx0 : ox - nx0 + width] = self.levels[0]
            if self.levels.shape[0] > 1:
                # new coarse cells left of and below the old grid cover old fine cells:
                # pool again (a grid grows by whole blocks, rarely)
                grown = max_pyramid(grown[0], self.levels.shape[0] - 1)
        self.levels = grown
        self.offset = (nx0, ny0)

    def nbytes(self) -> int:
        """Bytes held by the field (and its pyramid)."""
        return int(self.levels.nbytes)
