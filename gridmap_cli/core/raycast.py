"""Ray casting: the compiled kernel that turns laser beams into cell updates.

Importing this module imports numba; only the grid imports it, at its first insertion, so
``gridmap --help``, ``query`` and a build whose kernel runs in a helper process
(:mod:`gridmap_cli.build.kernel_process`) never pay for it. Kernels are compiled with
``cache=True`` and without ``fastmath`` (``error_model="numpy"``: no division here can
fail): results are exact IEEE arithmetic.

Coordinates
    The kernel works in *lattice* units: world ``x`` becomes ``u = (x - ax) / res`` for the
    grid's anchor ``ax`` (a world point on a cell corner) and resolution ``res``. Lattice cell
    ``i`` covers ``[i, i + 1)`` (half-open, so ``i = floor(u)``, exactly as
    ``OccupancyGrid.world_to_grid``); it is storage column ``i + kx``. Rows likewise.

Which cells a beam touches
    The beam is the closed segment from the sensor's real (float) position ``P0`` to its
    endpoint ``P1``. The cells it *passes through* are exactly ``{floor(p) : p in [P0, P1]}``
    with half-open cells: the cells holding at least one point of the segment. So:

    * a segment running exactly along a cell boundary ``u = k`` passes through the cells on
      its upper/right side (those holding the boundary), never both sides;
    * at an exact corner crossing going up-right or down-left the walk steps diagonally
      (the two side cells hold no point of the segment); going up-left or down-right it
      also visits the one side cell that holds the corner point (the cell whose lower-left
      corner it is). Amanatides-Woo with this tie rule; decisions compare
      ``|bx - x0| * |dy|`` with ``|by - y0| * |dx|`` (no accumulated increments), so ties
      are found exactly whenever the inputs and their differences are exactly representable;
    * the walk ends in ``floor(P1)``, the same cell the hit goes to.

Per-scan rule (OctoMap ``insertPointCloud``, Cartographer ``CastRays``)
    Within one scan each cell is updated at most once and a hit wins over a miss: first the
    endpoint cell of every hit beam gets a hit (once, however many beams end there), then
    every beam is walked and each cell it passes through gets a miss unless it was already
    updated in this scan. A hit beam's own endpoint cell is never a miss. A scratch array of
    uint16 "scan ids" marks the cells updated by the current scan (zeroed when ids wrap).

Beams
    * dropped (no update at all): NaN range, ``-inf``, ``r <= 0``, ``r < range_min``, a NaN
      bearing, or a non-finite sensor pose;
    * hit: ``range_min <= r < range_max`` and finite: a miss on every cell the segment
      passes through except the endpoint cell ``floor(P1)``, a hit there;
    * no return: ``r >= range_max`` (``+inf`` included): never a hit; by default nothing,
      with ``clear_no_return = d`` misses on every cell of the segment from the sensor to
      ``min(d, range_max)`` metres along the beam, *its end cell included*.

    Cells outside the grid are ignored; rays that leave the grid (or start outside it) are
    clipped to the grid plus a two-cell margin before walking, so a 10 km reading costs no
    more than one crossing the map.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numba
import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.kernel_types import (
    KIND_CLEAR,
    KIND_DROPPED,
    KIND_HIT,
    KIND_NO_RETURN,
    MARK_DTYPE,
    InsertStats,
)

__all__ = [
    "KIND_CLEAR",
    "KIND_DROPPED",
    "KIND_HIT",
    "KIND_NO_RETURN",
    "MARK_DTYPE",
    "InsertStats",
    "classify_beams",
    "insert_beams",
    "reference_cells",
    "reference_insert",
    "trace_cells",
]

_MARK_MAX = int(np.iinfo(MARK_DTYPE).max)
_MARGIN = 2.0  # cells of margin around the grid kept when clipping rays
_BIG = 1e100


# --------------------------------------------------------------------------- walk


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


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _update(lo, mark, sid, r, c, inc, cmin, cmax):
    """One cell update under the once-per-scan rule (used for hits; misses are inlined)."""
    if mark[r, c] == sid:
        return 0
    mark[r, c] = sid
    v = np.float64(lo[r, c])
    if v != v:
        v = 0.0
    v += inc
    if v < cmin:
        v = cmin
    elif v > cmax:
        v = cmax
    lo[r, c] = v
    return 1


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


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _trace(flo, fm, h, w, sid, x0, y0, x1, y1, include_end, kx, ky, inc, cmin, cmax, bounds):
    """Walk the segment ``(x0, y0) -> (x1, y1)`` (lattice units); the one hot loop.

    Applies ``inc`` to every in-grid cell the segment passes through that is not yet marked
    with ``sid`` (marking it), the end cell only if ``include_end``; returns how many.
    ``flo`` and ``fm`` are flat views of the ``h`` x ``w`` log-odds and mark arrays (made
    once per batch: a view per beam costs 10 %).
    ``bounds`` = ``(xlo, ylo, xhi, yhi)`` is the clip rectangle (the grid plus a margin).
    The walk only ever steps toward the end cell, so it always ends there, in at most
    ``|ex - ix| + |ey - iy|`` steps. The cell update is hand-inlined (numba does not
    inline small jitted helpers here).
    """
    ok, ix, iy, ex, ey, end_inside, sx, sy, adx, ady = _walk_start(x0, y0, x1, y1, bounds)
    if not ok:
        return 0
    if not end_inside:
        include_end = True  # the clipped end is in the margin, outside the grid
    if not (include_end or ix != ex or iy != ey):
        return 0
    # Storage column/row and flat index, stepped along with the lattice cell.
    c = ix + kx
    r = iy + ky
    i = r * w + c
    di = sy * w
    # The next boundary crossed on each axis, as a float kept exact (whole numbers), and
    # the signs that turn ``boundary - start`` into the distances |bx - x0|, |by - y0|.
    nbx = ix + 1.0 if sx > 0 else ix + 0.0
    nby = iy + 1.0 if sy > 0 else iy + 0.0
    fsx = 1.0 if sx > 0 else -1.0
    fsy = 1.0 if sy > 0 else -1.0
    n = 0
    while True:
        if 0 <= c < w and 0 <= r < h and fm[i] != sid:
            fm[i] = sid
            v = np.float64(flo[i])
            if v != v:
                v = 0.0
            v += inc
            if v < cmin:
                v = cmin
            elif v > cmax:
                v = cmax
            flo[i] = v
            n += 1
        step_x, step_y = _axes(
            ix, iy, ex, ey, sx, sy, fsx * (nbx - x0), fsy * (nby - y0), adx, ady
        )
        if not (step_x or step_y):
            break
        if step_x:
            ix += sx
            c += sx
            i += sx
            nbx += fsx
        if step_y:
            iy += sy
            r += sy
            i += di
            nby += fsy
        if not include_end and ix == ex and iy == ey:
            break
    return n


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _record(x0, y0, x1, y1, bounds, path):
    """Store the cells :func:`_trace` walks, both ends included, into ``path`` in order.

    Returns how many there are (more than ``len(path)`` when it is too short).
    """
    ok, ix, iy, ex, ey, _inside, sx, sy, adx, ady = _walk_start(x0, y0, x1, y1, bounds)
    if not ok:
        return 0
    nbx = ix + 1.0 if sx > 0 else ix + 0.0
    nby = iy + 1.0 if sy > 0 else iy + 0.0
    fsx = 1.0 if sx > 0 else -1.0
    fsy = 1.0 if sy > 0 else -1.0
    n = 0
    while True:
        if n < path.shape[0]:
            path[n, 0] = ix
            path[n, 1] = iy
        n += 1
        step_x, step_y = _axes(
            ix, iy, ex, ey, sx, sy, fsx * (nbx - x0), fsy * (nby - y0), adx, ady
        )
        if not (step_x or step_y):
            return n
        if step_x:
            ix += sx
            nbx += fsx
        if step_y:
            iy += sy
            nby += fsy


def trace_cells(
    x0: float,
    y0: float,
    x1: float,
    y1: float,
    bounds: tuple[float, float, float, float] = (-1e9, -1e9, 1e9, 1e9),
) -> NDArray[np.int64]:
    """Return the lattice cells the kernel walks from ``(x0, y0)`` to ``(x1, y1)``, in order.

    Both end cells included; the segment is first clipped to ``bounds``
    ``(xlo, ylo, xhi, yhi)`` as the kernel clips to the grid. For tests and debugging.
    """
    n_max = 8 + 2 * int(min(abs(x1 - x0), 1e7) + min(abs(y1 - y0), 1e7))
    out = np.empty((n_max, 2), dtype=np.int64)
    n = _record(
        float(x0), float(y0), float(x1), float(y1), np.array(bounds, dtype=np.float64), out
    )
    return out[:n].copy()


# --------------------------------------------------------------------------- scans


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _classify(poses, offsets, angles, ranges, rmin, rmax, clear, ex, ey, kind, counts, bbox):
    """Classify beams and compute their world endpoints (see the module docstring).

    ``counts`` gets ``[dropped, hit, clear, no_return]`` added; ``bbox`` (xmin, ymin, xmax,
    ymax) is widened by the sensor and the endpoints of each scan with a hit/clear beam.
    """
    for s in range(poses.shape[0]):
        px = poses[s, 0]
        py = poses[s, 1]
        yaw = poses[s, 2]
        pose_ok = math.isfinite(px) and math.isfinite(py) and math.isfinite(yaw)
        lo_r = rmin[s]
        hi_r = rmax[s]
        used = False
        for b in range(offsets[s], offsets[s + 1]):
            r = ranges[b]
            a = angles[b] + yaw
            k = KIND_DROPPED
            length = 0.0
            if not pose_ok or not math.isfinite(a) or r != r or r <= 0.0 or r < lo_r:
                k = KIND_DROPPED
            elif r >= hi_r:
                if clear > 0.0:
                    length = min(clear, hi_r)
                    k = KIND_CLEAR
                else:
                    k = KIND_NO_RETURN
            else:
                length = r
                k = KIND_HIT
            if k == KIND_HIT or k == KIND_CLEAR:  # noqa: SIM109 (numba)
                x = px + length * math.cos(a)
                y = py + length * math.sin(a)
                if math.isfinite(x) and math.isfinite(y):
                    ex[b] = x
                    ey[b] = y
                    used = True
                    bbox[0] = min(bbox[0], x)
                    bbox[1] = min(bbox[1], y)
                    bbox[2] = max(bbox[2], x)
                    bbox[3] = max(bbox[3], y)
                else:
                    k = KIND_DROPPED
            kind[b] = k
            counts[k] += 1
        if used:
            bbox[0] = min(bbox[0], px)
            bbox[1] = min(bbox[1], py)
            bbox[2] = max(bbox[2], px)
            bbox[3] = max(bbox[3], py)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _insert(
    lo, mark, sid, sensors, offsets, ex, ey, kind, ax, ay, res, kx, ky, hit, miss, cmin, cmax, upd
):
    """Insert scans whose beams are classified; return the last scan id used.

    ``upd`` gets ``[hit_updates, miss_updates]`` added.
    """
    h, w = lo.shape
    flo = lo.reshape(-1)
    fm = mark.reshape(-1)
    bounds = np.array([-kx - _MARGIN, -ky - _MARGIN, w - kx + _MARGIN, h - ky + _MARGIN])
    for s in range(sensors.shape[0]):
        sid += 1
        if sid > _MARK_MAX:
            mark[:, :] = 0
            sid = 1
        b0 = offsets[s]
        b1 = offsets[s + 1]
        x0 = (sensors[s, 0] - ax) / res
        y0 = (sensors[s, 1] - ay) / res
        # 1. hits: one per cell per scan
        for b in range(b0, b1):
            if kind[b] == KIND_HIT:
                fx = np.floor((ex[b] - ax) / res) + kx
                fy = np.floor((ey[b] - ay) / res) + ky
                if 0.0 <= fx < w and 0.0 <= fy < h:
                    upd[0] += _update(lo, mark, sid, int(fy), int(fx), hit, cmin, cmax)
        # 2. misses along every beam, on cells not yet updated in this scan
        for b in range(b0, b1):
            k = kind[b]
            if k == KIND_HIT or k == KIND_CLEAR:  # noqa: SIM109 (numba)
                x1 = (ex[b] - ax) / res
                y1 = (ey[b] - ay) / res
                upd[1] += _trace(
                    flo, fm, h, w, sid, x0, y0, x1, y1, k == KIND_CLEAR, kx, ky, miss, cmin,
                    cmax, bounds,
                )  # fmt: skip
    return sid


def classify_beams(
    poses: NDArray[np.float64],
    offsets: NDArray[np.int64],
    angles: NDArray[np.float64],
    ranges: NDArray[np.float64],
    range_min: NDArray[np.float64],
    range_max: NDArray[np.float64],
    clear_no_return: float | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.uint8], NDArray[np.int64], tuple]:
    """Classify beams of ``N`` scans and compute their world endpoints.

    Args:
        poses: ``(N, 3)`` sensor poses ``x, y, yaw`` in the world.
        offsets: ``(N + 1,)`` beam offsets: scan ``s`` owns beams ``offsets[s]:offsets[s+1]``.
        angles: bearings relative to the sensor heading, flat.
        ranges: ranges, flat, parallel to ``angles``.
        range_min: ``(N,)`` per-scan minimum ranges.
        range_max: ``(N,)`` per-scan maximum ranges.
        clear_no_return: see :class:`~gridmap_cli.core.sensor_model.SensorModel`.

    Returns:
        ``(ex, ey, kind, counts, bbox)``: endpoint arrays (undefined where the beam is
        dropped or has no return), the ``KIND_*`` of each beam, ``counts`` =
        ``[dropped, hit, clear, no_return]`` and the world bounding box
        ``(xmin, ymin, xmax, ymax)`` of sensors and endpoints (``+inf, +inf, -inf, -inf``
        when nothing is to be inserted).
    """
    n = ranges.shape[0]
    ex = np.empty(n, dtype=np.float64)
    ey = np.empty(n, dtype=np.float64)
    kind = np.empty(n, dtype=np.uint8)
    counts = np.zeros(4, dtype=np.int64)
    bbox = np.array([np.inf, np.inf, -np.inf, -np.inf])
    clear = -1.0 if clear_no_return is None else float(clear_no_return)
    _classify(
        poses, offsets, angles, ranges, range_min, range_max, clear, ex, ey, kind, counts, bbox
    )
    return ex, ey, kind, counts, (float(bbox[0]), float(bbox[1]), float(bbox[2]), float(bbox[3]))


def insert_beams(
    log_odds: NDArray[np.float32],
    mark: NDArray[np.uint16],
    scan_id: int,
    sensors: NDArray[np.float64],
    offsets: NDArray[np.int64],
    ex: NDArray[np.float64],
    ey: NDArray[np.float64],
    kind: NDArray[np.uint8],
    lattice: tuple[float, float, float, int, int],
    model: tuple[float, float, float, float],
) -> tuple[int, int, int]:
    """Insert classified beams into ``log_odds`` in place.

    Args:
        log_odds: ``(H, W)`` float32 log-odds, NaN = never observed; updated in place.
        mark: ``(H, W)`` uint16 scratch of scan ids, same shape.
        scan_id: last scan id used on ``mark``.
        sensors: ``(N, 2)`` world sensor positions.
        offsets: ``(N + 1,)`` beam offsets.
        ex: world endpoint x of each beam (from :func:`classify_beams`).
        ey: world endpoint y of each beam.
        kind: ``KIND_*`` of each beam.
        lattice: ``(ax, ay, res, kx, ky)``: anchor, resolution and the storage index of
            lattice cell 0.
        model: ``(hit, miss, clamp_min, clamp_max)`` log-odds.

    Returns:
        ``(scan_id, hit_updates, miss_updates)``.
    """
    ax, ay, res, kx, ky = lattice
    hit, miss, cmin, cmax = model
    upd = np.zeros(2, dtype=np.int64)
    sid = _insert(
        log_odds, mark, int(scan_id), sensors, offsets, ex, ey, kind,
        float(ax), float(ay), float(res), int(kx), int(ky),
        float(hit), float(miss), float(cmin), float(cmax), upd,
    )  # fmt: skip
    return int(sid), int(upd[0]), int(upd[1])


# --------------------------------------------------------------------------- references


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


def warm_up() -> None:
    """Load (or compile) the kernels now, on a 4 x 4 grid, so the first real scan does not wait.

    Numba loads compiled code from its cache at the first call of each function; a build
    calls this on its kernel thread while the main thread opens the log.
    """
    grid = np.full((4, 4), np.nan, dtype=np.float32)
    mark = np.zeros((4, 4), dtype=MARK_DTYPE)
    poses = np.array([[0.5, 0.5, 0.0]])
    offsets = np.array([0, 1], dtype=np.int64)
    ex, ey, kind, _counts, _bbox = classify_beams(
        poses, offsets, np.zeros(1), np.array([2.0]), np.zeros(1), np.full(1, np.inf), None
    )
    insert_beams(
        grid, mark, 0, np.ascontiguousarray(poses[:, :2]), offsets, ex, ey, kind,
        (0.0, 0.0, 1.0, 0, 0), (0.85, -0.4, -2.0, 3.5),
    )  # fmt: skip
