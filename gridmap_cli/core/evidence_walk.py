"""The exact traversal's walk as plain jitted functions, for the evidence kernel.

:mod:`gridmap_cli.core.raycast` inlines its walk by hand for speed (its grid reached
through raw pointers); the evidence kernel (:mod:`gridmap_cli.core.evidence_kernel`),
which updates three channels per cell, walks with these functions instead. They are the
walk of ``raycast`` as it was before that inlining, duplicated on purpose: the same
clipping, boundary comparisons and corner-tie rule, so the same cells, which
``tests/build/test_parallel.py`` checks (a one-part build is the serial map bit for bit).
"""

from __future__ import annotations

import math

import numba

_MARGIN = 2.0  # cells of margin around the grid kept when clipping rays
_BIG = 1e100


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _clip(x0, y0, x1, y1, xlo, ylo, xhi, yhi):
    """Start and end cells of the part of the segment inside a rectangle (lattice units).

    Returns ``(ok, ix, iy, ex, ey, end_inside)``; ``ok`` is False when the segment misses the
    rectangle. Endpoints inside the rectangle keep their exact cells ``floor(P)``.
    """
    in0 = xlo <= x0 <= xhi and ylo <= y0 <= yhi
    in1 = xlo <= x1 <= xhi and ylo <= y1 <= yhi
    if in0 and in1:
        return True, math.floor(x0), math.floor(y0), math.floor(x1), math.floor(y1), True
    dx = x1 - x0
    dy = y1 - y0
    t0 = 0.0
    t1 = 1.0
    for k in range(4):
        if k == 0:
            p = -dx
            q = x0 - xlo
        elif k == 1:
            p = dx
            q = xhi - x0
        elif k == 2:
            p = -dy
            q = y0 - ylo
        else:
            p = dy
            q = yhi - y0
        if p == 0.0:
            if q < 0.0:
                return False, 0, 0, 0, 0, False
        else:
            r = q / p
            if p < 0.0:
                t0 = max(t0, r)
            else:
                t1 = min(t1, r)
    if not t0 <= t1:
        return False, 0, 0, 0, 0, False
    if in0:
        ix = math.floor(x0)
        iy = math.floor(y0)
    else:
        ix = math.floor(min(max(x0 + t0 * dx, xlo), xhi))
        iy = math.floor(min(max(y0 + t0 * dy, ylo), yhi))
    if in1:
        ex = math.floor(x1)
        ey = math.floor(y1)
    else:
        ex = math.floor(min(max(x0 + t1 * dx, xlo), xhi))
        ey = math.floor(min(max(y0 + t1 * dy, ylo), yhi))
    return True, ix, iy, ex, ey, in1


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _prepare(x0, y0, x1, y1):
    dx = x1 - x0
    dy = y1 - y0
    adx = abs(dx)
    ady = abs(dy)
    m = max(adx, ady)
    if m > _BIG:  # keep the cross products finite for absurd lengths (exact: power of two)
        adx *= 2.0**-400
        ady *= 2.0**-400
    return adx, ady



@numba.njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _axes(ix, iy, ex, ey, sx, sy, dist_x, dist_y, adx, ady):
    """Which axes the walk steps along next, from cell ``(ix, iy)`` toward ``(ex, ey)``.

    ``dist_x``, ``dist_y`` are the distances from the start to the next x and y boundary,
    ``|bx - x0|`` and ``|by - y0|``. The crossings ``t = dist_x / |dx|`` and
    ``dist_y / |dy|`` are compared as cross products ``dist_x * |dy|`` vs
    ``dist_y * |dx|`` (no division, no accumulated increments). On an exact tie (a corner):
    same step signs -> diagonal step; mixed signs -> the axis moving in the positive
    direction first, since under floor its crossing is inclusive (the corner belongs to the
    cell above/right). Returns ``(step_x, step_y)``, both False at the end cell. Inlined
    into the walks by numba (``inline="always"``): a call per cell costs 1.7x.
    """
    step_x = ix != ex
    step_y = iy != ey
    if step_x and step_y:
        cx = dist_x * ady
        cy = dist_y * adx
        if cx < cy:
            step_y = False
        elif cy < cx:
            step_x = False
        elif sx != sy:
            if sx > 0:
                step_y = False
            else:
                step_x = False
    return step_x, step_y


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _walk_start(x0, y0, x1, y1, bounds):
    """Clip the segment to ``bounds``; return where the walk starts and ends, and how it steps.

    ``(ok, ix, iy, ex, ey, end_inside, sx, sy, adx, ady)``: start and end cells, step signs
    and the ``|d|`` used by :func:`_step`.
    """
    ok, ix, iy, ex, ey, end_inside = _clip(
        x0, y0, x1, y1, bounds[0], bounds[1], bounds[2], bounds[3]
    )
    adx, ady = _prepare(x0, y0, x1, y1)
    sx = 1 if ex >= ix else -1
    sy = 1 if ey >= iy else -1
    return ok, ix, iy, ex, ey, end_inside, sx, sy, adx, ady


