"""The kernel's test oracles: the exact set of cells a segment passes through, and a slow
pure-Python insertion of one scan built on it.

They define what :mod:`gridmap_cli.core.raycast` must compute (tests compare the compiled
kernel with them); they are test code, so they live with the tests, not in the package.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.kernel_types import KIND_CLEAR, KIND_HIT

__all__ = ["reference_cells", "reference_insert"]


def _axis_interval(p0: Fraction, d: Fraction, i: int):
    """``t`` where ``i <= p0 + t*d < i + 1``, as ``(lo, lo_closed, hi, hi_closed)`` or None."""
    if d == 0:
        return (Fraction(0), True, Fraction(1), True) if i <= p0 < i + 1 else None
    if d > 0:
        return ((i - p0) / d, True, (i + 1 - p0) / d, False)
    return ((i + 1 - p0) / d, False, (i - p0) / d, True)


def _intersect(a, b):
    lo, lo_c = (
        (a[0], a[1]) if a[0] > b[0] else (b[0], b[1]) if b[0] > a[0] else (a[0], a[1] and b[1])
    )
    hi, hi_c = (
        (a[2], a[3]) if a[2] < b[2] else (b[2], b[3]) if b[2] < a[2] else (a[2], a[3] and b[3])
    )
    if lo < hi or (lo == hi and lo_c and hi_c):
        return (lo, lo_c, hi, hi_c)
    return None


def reference_cells(x0: float, y0: float, x1: float, y1: float) -> set[tuple[int, int]]:
    """Brute-force, exact set of lattice cells holding a point of the closed segment.

    Pure Python with :class:`fractions.Fraction` arithmetic on the exact values of the float
    inputs: cell ``(i, j)`` is in the set iff some ``t`` in ``[0, 1]`` has
    ``i <= x(t) < i + 1`` and ``j <= y(t) < j + 1``. Slow (tests every cell of the bounding
    box); the definition the kernel is tested against.
    """
    fx0, fy0, fx1, fy1 = (Fraction(v) for v in (x0, y0, x1, y1))
    dx, dy = fx1 - fx0, fy1 - fy0
    unit = (Fraction(0), True, Fraction(1), True)
    cells = set()
    for i in range(math.floor(min(fx0, fx1)) - 1, math.floor(max(fx0, fx1)) + 2):
        ix = _axis_interval(fx0, dx, i)
        tx = ix and _intersect(unit, ix)
        if tx is None:
            continue
        for j in range(math.floor(min(fy0, fy1)) - 1, math.floor(max(fy0, fy1)) + 2):
            iy = _axis_interval(fy0, dy, j)
            if iy is not None and _intersect(tx, iy) is not None:
                cells.add((i, j))
    return cells


def reference_insert(
    log_odds: NDArray[np.float32],
    sensor: tuple[float, float],
    endpoints: list[tuple[float, float, int]],
    lattice: tuple[int, int],
    model: tuple[float, float, float, float],
) -> None:
    """Slow pure-Python insertion of one scan given in lattice units (for tests).

    Args:
        log_odds: ``(H, W)`` log-odds, updated in place.
        sensor: sensor position in lattice units.
        endpoints: ``(x, y, kind)`` per beam, lattice units, ``kind`` in ``KIND_HIT`` /
            ``KIND_CLEAR`` (others ignored).
        lattice: ``(kx, ky)``, storage index of lattice cell 0.
        model: ``(hit, miss, clamp_min, clamp_max)``.
    """
    kx, ky = lattice
    hit, miss, cmin, cmax = model
    h, w = log_odds.shape
    done: set[tuple[int, int]] = set()

    def apply(cell: tuple[int, int], inc: float) -> None:
        c, r = cell[0] + kx, cell[1] + ky
        if (c, r) in done or not (0 <= c < w and 0 <= r < h):
            return
        done.add((c, r))
        v = float(log_odds[r, c])
        v = min(max((0.0 if math.isnan(v) else v) + inc, cmin), cmax)
        log_odds[r, c] = v

    for x, y, k in endpoints:
        if k == KIND_HIT:
            apply((math.floor(x), math.floor(y)), hit)
    for x, y, k in endpoints:
        if k in (KIND_HIT, KIND_CLEAR):
            end = (math.floor(x), math.floor(y))
            for cell in sorted(reference_cells(sensor[0], sensor[1], x, y)):
                if k == KIND_CLEAR or cell != end:
                    apply(cell, miss)
