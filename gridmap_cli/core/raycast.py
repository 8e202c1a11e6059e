"""Ray casting: the compiled kernel that turns laser beams into cell updates.

Importing this module imports numba; only the grid imports it, at its first insertion, so
``gridmap --help``, ``query`` and a build whose kernel runs in a helper process
(:mod:`gridmap_cli.mapping.kernel_process`) never pay for it. Kernels are compiled with
``cache=True`` and without ``fastmath`` (``error_model="numpy"``: no division here can
fail): results are exact IEEE arithmetic. One cohesive thing, so one module, longer than
most: the walk is inlined by hand in the kernels for speed.

Coordinates
    The kernel works in *lattice* units: world ``x`` becomes ``u = (x - ax) / res`` for the
    grid's :class:`~gridmap_cli.core.geometry.GridGeometry` anchor ``ax`` (a world point on a
    cell corner) and resolution ``res``. Lattice cell ``i`` covers ``[i, i + 1)`` (half-open,
    so ``i = floor(u)``, exactly as ``GridGeometry.cell``); it is storage column ``i + kx``,
    ``kx`` the geometry's ``anchor_cell``. Rows likewise.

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

How the walk is made fast (same cells, same log-odds bit for bit as the straightforward
loop: ``tests/core/test_raycast.py`` checks it against a frozen pure-Python copy of it, and
the cells against the exact brute-force oracle in ``tests/core/raycast_reference.py``)
    * One compiled function per batch; the grid is reached through raw pointers
      (:func:`_data`), since numba reference-counts arrays passed to jitted functions with
      atomic operations, per beam or per cell when the walk or the update is a function.
    * A walk takes exactly ``rx`` x steps and ``ry`` y steps: counted down, not compared
      with the end cell. A beam starting in the grid is walked without bounds tests (its
      in-grid cells are the beginning of its walk: each axis counts the steps it has
      before the edge); only beams starting outside the grid test each cell.
    * While both axes have steps left the one unpredictable branch a cell is the step, and
      the cross product deciding the next step is computed one step ahead; then a straight
      tail along the remaining axis.
    * A cell already updated in the scan is skipped by a branch (mostly predictable: only
      near the sensor do beams share cells); whether a cell is still unknown is a select,
      a mask (see :func:`_update`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Protocol, TypeVar, cast

import numba
import numpy as np
from numba import types
from numba.extending import intrinsic
from numpy.typing import NDArray

from gridmap_cli.core.geometry import GridGeometry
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
    "insert_beams_stacked",
    "trace_cells",
]

_MARK_MAX = int(np.iinfo(MARK_DTYPE).max)
_MARGIN = 2.0  # cells of margin around the grid kept when clipping rays
_BIG = 1e100


# --------------------------------------------------------------------------- pointers


_S = TypeVar("_S", bound=np.generic)
_N = TypeVar("_N", float, int)


class _Pointer(Protocol[_S]):
    """A raw pointer as compiled code uses it: indexed like a flat array, without checks."""

    def __getitem__(self, index: int, /) -> _S: ...
    def __setitem__(self, index: int, value: _S | float, /) -> None: ...


class _DataIntrinsic(Protocol):
    """:func:`_data` as compiled code calls it (numba passes the typing context itself)."""

    def __call__(self, arr: NDArray[_S], /) -> _Pointer[_S]: ...


class _SelectIntrinsic(Protocol):
    """:func:`_select` as compiled code calls it."""

    def __call__(self, cond: bool, a: _N, b: _N, /) -> _N: ...


@intrinsic
def _data_typing(typingctx, arr):
    """A raw pointer to a contiguous array's data (borrowed: valid while ``arr`` lives).

    Numba reference-counts every array passed to a jitted function, with atomic operations
    that its inliner keeps: a walk called per beam cost ~100 ns a beam, and a cell update
    written as a helper 1.5x, for those alone. Pointers are plain values, so the
    walk and the cell update below are ordinary (inlined) functions at no cost. Indexing a
    pointer is a bare load/store: callers guarantee the index is in the array.
    """
    if not isinstance(arr, types.Array) or arr.layout != "C":
        return None
    sig = types.CPointer(arr.dtype)(arr)

    def codegen(context, builder, signature, args):
        return context.make_array(signature.args[0])(context, builder, args[0]).data

    return sig, codegen


_data = cast(_DataIntrinsic, _data_typing)


@intrinsic
def _select_typing(typingctx, cond, a, b):
    """``a if cond else b`` as an LLVM ``select`` marked unpredictable.

    For the unknown-or-known choice of :func:`_update` (on a loaded value), which would
    mispredict as a branch at the edge of the known area.
    """
    if a != b or not isinstance(a, (types.Float, types.Integer)):
        return None
    sig = a(cond, a, b)

    def codegen(context, builder, signature, args):
        c = context.cast(builder, args[0], signature.args[0], types.boolean)
        v = builder.select(c, args[1], args[2])
        v.set_metadata("unpredictable", builder.module.add_metadata([]))
        return v

    return sig, codegen


_select = cast(_SelectIntrinsic, _select_typing)


@numba.njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _update(plo, pmark, j, sid, inc, clamps, plane):
    """Apply ``inc`` to flat cell ``j`` unless it is marked ``sid``; 1 if applied, else 0.

    The update of one cell under the once-per-scan rule: NaN (unknown) counts as 0, the
    sum is clamped to ``[cmin, cmax]`` (``cmin < cmax``, as a :class:`SensorModel` has
    it) and rounded to float32. ``clamps`` holds one ``(cmin, cmax)`` per plane of the
    storage (planes ``plane`` cells apart): every plane gets the same update of the same
    cell, each with its own clamp (one plane for a grid, three for
    :class:`~gridmap_cli.core.evidence.EvidenceGrid`). The tuple's length is a constant of
    the compiled code, so the loop over planes unrolls and one plane costs what it did
    before there were planes.

    A cell already updated in this scan is skipped by a branch, as the anchor loop in
    ``../shared/bench`` and the C reference do. This used to be branch-free (the value
    always computed, and stored through an unpredictable select on a float compare of the
    marks), but LLVM (numba 0.68.1) compiled that select into a branch anyway, after the
    float conversions; the plain branch is the same branch without that work. Speed is the
    same within the noise (interleaved A/B on the anchor's and the room workloads, see
    benchmarks/README.md). Whether the cell is still unknown (NaN counts as 0) stays a
    select (:func:`_select`), which compiles to a mask.
    """
    if pmark[j] == sid:
        return 0
    pmark[j] = sid
    for k in range(len(clamps)):
        q = j + k * plane
        f = plo[q]
        v = np.float64(_select(f != f, np.float32(0.0), f)) + inc
        cmin, cmax = clamps[k]
        v = cmin if v < cmin else v
        v = cmax if v > cmax else v
        plo[q] = np.float32(v)
    return 1


@numba.njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _update_evidence(plo, pmark, j, sid, inc, clamps, plane):
    """:func:`_update` for the three planes of evidence, without the work they never need.

    Plane 0 (the shift): NaN counts as 0, no clamp (a clamp to ``(-inf, inf)`` is a no-op
    on a finite sum). Planes 1 and 2 (low, high): never NaN as values (they start at -inf
    and +inf), both clamped by ``clamps[1]`` (the model's clamp; ``clamps[2]`` is the
    same). Once an update leaves low and high equal, the cell's composed update is a
    constant, and stays one: the same operations on the same value keep them equal, and
    the shift no longer matters (``min(high, max(low, x))`` is that constant for every
    ``x``). High then holds NaN ("as low"), and only low is updated from then on: one
    plane instead of three for a cell seen often. Low is :func:`_update`'s value bit for
    bit; high is too where it is not NaN (else it equals low); the shift too, up to the
    update that made the cell constant.
    """
    if pmark[j] == sid:
        return 0
    pmark[j] = sid
    ql = j + plane
    qh = ql + plane
    cmin, cmax = clamps[1]
    vl = np.float64(plo[ql]) + inc
    vl = cmin if vl < cmin else vl
    vl = cmax if vl > cmax else vl
    low = np.float32(vl)
    plo[ql] = low
    h = plo[qh]
    if h == h:  # not yet constant
        f = plo[j]
        plo[j] = np.float32(np.float64(_select(f != f, np.float32(0.0), f)) + inc)
        vh = np.float64(h) + inc
        vh = cmin if vh < cmin else vh
        vh = cmax if vh > cmax else vh
        high = np.float32(vh)
        plo[qh] = _select(high == low, np.float32(np.nan), high)
    return 1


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
    """``(|dx|, |dy|)`` of the segment, scaled by a power of two when absurdly long."""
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
def _walk_start(x0, y0, x1, y1, xlo, ylo, xhi, yhi):
    """Clip the segment to the rectangle; return where the walk starts and how it steps.

    ``(ok, ix, iy, ex, ey, end_inside, sx, sy, rx, ry, x0m, y0m, nbx, nby, adx, ady, tie_x,
    tie_y)``: start and end cells, step signs, steps to take on each axis (a diagonal step
    counts on both), the start and the next boundaries *mirrored* so that both axes count
    upward (``x0m = sx * x0``, ``nbx = sx * next x boundary``, so ``nbx - x0m`` is
    ``|bx - x0|`` exactly: negation is exact and rounding symmetric), ``|dx|``, ``|dy|``
    and which axes an exact corner tie steps (see :func:`_step`). Scalars only, so numba
    inlines it without reference counting.
    """
    ok, ix, iy, ex, ey, end_inside = _clip(x0, y0, x1, y1, xlo, ylo, xhi, yhi)
    adx, ady = _prepare(x0, y0, x1, y1)
    sx = 1 if ex >= ix else -1
    sy = 1 if ey >= iy else -1
    if sx > 0:
        x0m = x0
        nbx = ix + 1.0
    else:
        x0m = -x0
        nbx = -(ix + 0.0)
    if sy > 0:
        y0m = y0
        nby = iy + 1.0
    else:
        y0m = -y0
        nby = -(iy + 0.0)
    # Same signs: diagonal step; mixed: the axis moving in the positive direction first.
    tie_x = sx == sy or sx > 0
    tie_y = sx == sy or sy > 0
    rx = abs(ex - ix)
    ry = abs(ey - iy)
    return (ok, ix, iy, ex, ey, end_inside, sx, sy, rx, ry, x0m, y0m, nbx, nby, adx, ady,
            tie_x, tie_y)  # fmt: skip


@numba.njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _step(nbx, nby, x0m, y0m, adx, ady, tie_x, tie_y):
    """Which axes the walk steps along next, while both still have steps to take.

    The crossings ``t = |bx - x0| / |dx|`` and ``|by - y0| / |dy|`` of the next x and y
    boundaries are compared as cross products ``|bx - x0| * |dy|`` vs ``|by - y0| * |dx|``
    (no division, no accumulated increments). On an exact tie (a corner): same step signs
    -> diagonal step; mixed signs -> the axis moving in the positive direction first, since
    under floor its crossing is inclusive (the corner belongs to the cell above/right):
    ``tie_x``, ``tie_y`` from :func:`_walk_start`. Returns ``(step_x, step_y)``.
    """
    cx = (nbx - x0m) * ady
    cy = (nby - y0m) * adx
    if cx < cy:
        return True, False
    if cy < cx:
        return False, True
    return tie_x, tie_y


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _record(x0, y0, x1, y1, bounds, path):
    """Store the cells the kernel walks, both ends included, into ``path`` in order.

    The walk of :func:`_insert` (same start, same steps) without the grid. Returns how many
    cells there are (more than ``len(path)`` when it is too short).
    """
    (ok, ix, iy, _ex, _ey, _inside, sx, sy, rx, ry, x0m, y0m, nbx, nby, adx, ady, tie_x,
     tie_y) = _walk_start(x0, y0, x1, y1, bounds[0], bounds[1], bounds[2], bounds[3])  # fmt: skip
    if not ok:
        return 0
    n = 0
    while True:
        if n < path.shape[0]:
            path[n, 0] = ix
            path[n, 1] = iy
        n += 1
        if rx > 0 and ry > 0:
            step_x, step_y = _step(nbx, nby, x0m, y0m, adx, ady, tie_x, tie_y)
        elif rx > 0 or ry > 0:
            step_x = rx > 0
            step_y = ry > 0
        else:
            return n
        if step_x:
            ix += sx
            nbx += 1.0
            rx -= 1
        if step_y:
            iy += sy
            nby += 1.0
            ry -= 1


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
    n = _record_cells(
        float(x0), float(y0), float(x1), float(y1), np.array(bounds, dtype=np.float64), out
    )
    cells: NDArray[np.int64] = out[:n].copy()
    return cells


# --------------------------------------------------------------------------- scans


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _classify(poses, offsets, angles, ranges, rmin, rmax, clear):
    """Classify beams and compute their world endpoints (see the module docstring).

    Returns ``(ex, ey, kind, counts, bbox)`` as :func:`classify_beams`; ``bbox`` spans the
    sensor and the endpoints of each scan with a hit/clear beam. The arrays are made here,
    not by the caller: for one scan a call, every numpy allocation and argument counts.
    """
    n = ranges.shape[0]
    ex = np.empty(n, dtype=np.float64)
    ey = np.empty(n, dtype=np.float64)
    kind = np.empty(n, dtype=np.uint8)
    counts = np.zeros(4, dtype=np.int64)
    xmin = ymin = np.inf
    xmax = ymax = -np.inf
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
                    xmin = min(xmin, x)
                    ymin = min(ymin, y)
                    xmax = max(xmax, x)
                    ymax = max(ymax, y)
                else:
                    k = KIND_DROPPED
            kind[b] = k
            counts[k] += 1
        if used:
            xmin = min(xmin, px)
            ymin = min(ymin, py)
            xmax = max(xmax, px)
            ymax = max(ymax, py)
    return ex, ey, kind, counts, (xmin, ymin, xmax, ymax)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _walk(
    plo, pmark, sid, i, dix, diy, rx, ry, cut_x, cut_y, x0m, y0m, nbx, nby, adx, ady, tie_x,
    tie_y, include_end, inc, clamps, plane,
):  # fmt: skip
    """The walk of one beam that starts in the grid; returns the cells updated.

    From flat cell ``i`` (in the grid), ``rx`` steps of ``dix`` and ``ry`` steps of
    ``diy`` in the order of :func:`_step` (``x0m`` ... ``tie_y`` from
    :func:`_walk_start`), updating each cell with :func:`_update`, the end cell only if
    ``include_end``. No bounds tests: the cells of a segment in the grid are a contiguous
    part of its walk (the grid is convex), here its beginning, so the caller passes the
    steps each axis can take without leaving the grid, and ``cut_x`` / ``cut_y`` when that
    is fewer than the walk's (the next step along that axis would leave the grid: the walk
    stops there). While both axes have steps left there is one unpredictable branch a cell,
    the step; then a straight tail along the remaining axis.
    """
    n = 0
    # _step, spelled out: the cross products for the current boundaries (cx, cy) and for
    # the ones after (qx, qy), computed one step ahead so that after a mispredicted step
    # the next comparison is ready at once (the same values as computing them then)
    cx = (nbx - x0m) * ady
    cy = (nby - y0m) * adx
    if rx > 0 and ry > 0:
        qx = (nbx + 1.0 - x0m) * ady
        qy = (nby + 1.0 - y0m) * adx
        while True:
            n += _update(plo, pmark, i, sid, inc, clamps, plane)
            if cx < cy:
                i += dix
                nbx += 1.0
                cx = qx
                qx = (nbx + 1.0 - x0m) * ady
                rx -= 1
                if rx == 0:
                    break
            elif cy < cx:
                i += diy
                nby += 1.0
                cy = qy
                qy = (nby + 1.0 - y0m) * adx
                ry -= 1
                if ry == 0:
                    break
            else:
                if tie_x:
                    i += dix
                    nbx += 1.0
                    cx = qx
                    qx = (nbx + 1.0 - x0m) * ady
                    rx -= 1
                if tie_y:
                    i += diy
                    nby += 1.0
                    cy = qy
                    qy = (nby + 1.0 - y0m) * adx
                    ry -= 1
                if rx == 0 or ry == 0:
                    break
    if (rx == 0 and cut_x) or (ry == 0 and cut_y):
        # The next step along the exhausted axis leaves the grid: only steps along the
        # other one that come before it remain in the grid.
        while True:
            n += _update(plo, pmark, i, sid, inc, clamps, plane)
            if rx > 0 and not (cx < cy or (cx == cy and tie_x and not tie_y)):
                break  # y (or diagonal) first: out
            if ry > 0 and not (cy < cx or (cx == cy and tie_y and not tie_x)):
                break
            if rx > 0:
                i += dix
                nbx += 1.0
                cx = (nbx - x0m) * ady
                rx -= 1
            elif ry > 0:
                i += diy
                nby += 1.0
                cy = (nby - y0m) * adx
                ry -= 1
            else:
                break
        return n
    # Straight on along one axis: to the end cell (updated if include_end), or to the
    # edge of the grid (updated: its next step would leave).
    d = dix if rx > 0 else diy
    last = 1 if include_end or cut_x or cut_y else 0
    for _ in range(rx + ry + last):
        n += _update(plo, pmark, i, sid, inc, clamps, plane)
        i += d
    return n


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _walk_checked(
    plo, pmark, h, w, sid, c, r, sx, sy, rx, ry, x0m, y0m, nbx, nby, adx, ady, tie_x, tie_y,
    include_end, inc, clamps, plane,
):  # fmt: skip
    """The walk of :func:`_walk` from storage cell ``(c, r)``, testing each cell.

    For beams that start outside the grid (a sensor outside it): only the cells in the
    ``h`` x ``w`` grid are updated.
    """
    n = 0
    while True:
        if rx > 0 and ry > 0:
            step_x, step_y = _step(nbx, nby, x0m, y0m, adx, ady, tie_x, tie_y)
        elif rx > 0 or ry > 0:
            step_x = rx > 0
            step_y = ry > 0
        elif include_end:
            step_x = step_y = False
        else:
            break
        if 0 <= c < w and 0 <= r < h:
            n += _update(plo, pmark, r * w + c, sid, inc, clamps, plane)
        if step_x:
            c += sx
            nbx += 1.0
            rx -= 1
        if step_y:
            r += sy
            nby += 1.0
            ry -= 1
        if not (step_x or step_y):
            break
    return n


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _insert(
    lo, mark, sid, sensors, offsets, ex, ey, kind, ax, ay, res, kx, ky, hit, miss, clamps
):
    """Insert scans whose beams are classified: ``(last scan id, hit updates, miss updates)``.

    Each beam's walk (clipped to the
    grid plus a margin by :func:`_walk_start`) takes exactly ``rx`` x steps and ``ry`` y
    steps to its end cell, so it is counted down rather than tested against the end cell.
    Beams that start in the grid walk without bounds tests (:func:`_walk`), others test
    each cell (:func:`_walk_checked`).
    """
    _planes, h, w = lo.shape
    plane = h * w
    plo = _data(lo)
    pmark = _data(mark)
    xlo = -kx - _MARGIN
    ylo = -ky - _MARGIN
    xhi = w - kx + _MARGIN
    yhi = h - ky + _MARGIN
    n_hit = 0
    n_miss = 0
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
                    n_hit += _update(plo, pmark, int(fy) * w + int(fx), sid, hit, clamps, plane)
        # 2. misses along every beam, on cells not yet updated in this scan
        for b in range(b0, b1):
            k = kind[b]
            if k != KIND_HIT and k != KIND_CLEAR:
                continue
            x1 = (ex[b] - ax) / res
            y1 = (ey[b] - ay) / res
            (ok, ix, iy, _jx, _jy, end_inside, sx, sy, rx, ry, x0m, y0m, nbx, nby, adx, ady,
             tie_x, tie_y) = _walk_start(x0, y0, x1, y1, xlo, ylo, xhi, yhi)  # fmt: skip
            if not ok:
                continue
            # a clipped end is in the margin, outside the grid: "include" it (no update)
            include_end = k == KIND_CLEAR or not end_inside
            c = ix + kx  # storage column and row
            r = iy + ky
            if 0 <= c < w and 0 <= r < h:
                # steps each axis can take without leaving the grid
                lx = min(rx, w - 1 - c if sx > 0 else c)
                ly = min(ry, h - 1 - r if sy > 0 else r)
                n_miss += _walk(
                    plo, pmark, sid, r * w + c, sx, sy * w, lx, ly, lx < rx, ly < ry, x0m, y0m,
                    nbx, nby, adx, ady, tie_x, tie_y, include_end, miss, clamps, plane,
                )  # fmt: skip
            else:
                n_miss += _walk_checked(
                    plo, pmark, h, w, sid, c, r, sx, sy, rx, ry, x0m, y0m, nbx, nby, adx, ady,
                    tie_x, tie_y, include_end, miss, clamps, plane,
                )  # fmt: skip
    return sid, n_hit, n_miss


# --------------------------------------------------------------------------- typed entries

# numba compiles the kernels above from plain Python and types them itself; these are
# their signatures as Python code calls them, stated once for the type checker (each name
# is the compiled dispatcher itself, not a wrapper: no cost per call).
Classified = tuple[
    NDArray[np.float64],  # ex
    NDArray[np.float64],  # ey
    NDArray[np.uint8],  # kind
    NDArray[np.int64],  # counts
    tuple[float, float, float, float],  # bbox
]
_record_cells: Callable[
    [float, float, float, float, NDArray[np.float64], NDArray[np.int64]], int
] = _record
_classify_scans: Callable[
    [
        NDArray[np.float64], NDArray[np.int64], NDArray[np.float64], NDArray[np.float64],
        NDArray[np.float64], NDArray[np.float64], float,
    ],
    Classified,
] = _classify  # fmt: skip
_insert_scans: Callable[
    [
        NDArray[np.float32], NDArray[np.uint16], int, NDArray[np.float64], NDArray[np.int64],
        NDArray[np.float64], NDArray[np.float64], NDArray[np.uint8],
        float, float, float, int, int, float, float, tuple[tuple[float, float], ...],
    ],
    tuple[int, int, int],
] = _insert  # fmt: skip


def classify_beams(
    poses: NDArray[np.float64],
    offsets: NDArray[np.int64],
    angles: NDArray[np.float64],
    ranges: NDArray[np.float64],
    range_min: NDArray[np.float64],
    range_max: NDArray[np.float64],
    clear_no_return: float | None,
) -> Classified:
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
    clear = -1.0 if clear_no_return is None else float(clear_no_return)
    return _classify_scans(poses, offsets, angles, ranges, range_min, range_max, clear)


def insert_beams(
    log_odds: NDArray[np.float32],
    mark: NDArray[np.uint16],
    scan_id: int,
    sensors: NDArray[np.float64],
    offsets: NDArray[np.int64],
    ex: NDArray[np.float64],
    ey: NDArray[np.float64],
    kind: NDArray[np.uint8],
    lattice: GridGeometry,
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
        lattice: where the cells of ``log_odds`` lie: resolution, the anchor (world corner
            of lattice cell 0) and its storage ``(col, row)``, ``anchor_cell``; its shape
            must be ``log_odds``'s.
        model: ``(hit, miss, clamp_min, clamp_max)`` log-odds.

    Returns:
        ``(scan_id, hit_updates, miss_updates)``.
    """
    hit, miss, cmin, cmax = model
    return insert_beams_stacked(
        log_odds[np.newaxis], mark, scan_id, sensors, offsets, ex, ey, kind, lattice,
        (hit, miss), ((cmin, cmax),),
    )  # fmt: skip


def insert_beams_stacked(
    planes: NDArray[np.float32],
    mark: NDArray[np.uint16],
    scan_id: int,
    sensors: NDArray[np.float64],
    offsets: NDArray[np.int64],
    ex: NDArray[np.float64],
    ey: NDArray[np.float64],
    kind: NDArray[np.uint8],
    lattice: GridGeometry,
    increments: tuple[float, float],
    clamps: tuple[tuple[float, float], ...],
) -> tuple[int, int, int]:
    """Insert classified beams into every plane of ``planes`` in one walk, in place.

    Each plane gets the updates :func:`insert_beams` would give it (same cells, same
    increments, the same float32 results), with its own clamp: one walk of the beams
    instead of one per plane. ``planes`` is a C-contiguous ``(P, H, W)`` float32 array,
    ``clamps`` its ``P`` pairs ``(clamp_min, clamp_max)`` (``(-inf, inf)``: no clamp),
    ``increments`` ``(hit, miss)``; the other arguments are those of :func:`insert_beams`.
    """
    ax, ay = lattice.anchor
    kx, ky = lattice.anchor_cell
    res = lattice.resolution
    hit, miss = increments
    if planes.ndim != 3 or len(clamps) != planes.shape[0] or not planes.flags.c_contiguous:
        raise ValueError(f"{len(clamps)} clamps for planes of shape {planes.shape}")
    if planes.shape[1:] != lattice.shape:
        raise ValueError(f"a lattice of shape {lattice.shape} for planes of shape {planes.shape}")
    return _insert_scans(
        planes, mark, int(scan_id), sensors, offsets, ex, ey, kind,
        float(ax), float(ay), float(res), int(kx), int(ky), float(hit), float(miss),
        tuple((float(lo), float(hi)) for lo, hi in clamps),
    )  # fmt: skip


def warm_up(planes: int = 1) -> None:
    """Load (or compile) the kernels now, on a 4 x 4 grid, so the first real scan does not wait.

    Numba loads compiled code from its cache at the first call of each function; a build
    calls this on its kernel thread while the main thread opens the log. ``planes`` picks
    the kernel: 1 for a grid, 3 for an evidence grid (each is compiled on its own; an
    evidence grid's is :mod:`~gridmap_cli.core.evidence_kernel`'s, the stacked kernel
    specialised for its planes).
    """
    if planes == 3:
        from gridmap_cli.core import evidence_kernel

        evidence_kernel.warm_up()
        return
    stack = np.full((planes, 4, 4), np.nan, dtype=np.float32)
    mark = np.zeros((4, 4), dtype=MARK_DTYPE)
    poses = np.array([[0.5, 0.5, 0.0]])
    offsets = np.array([0, 1], dtype=np.int64)
    ex, ey, kind, _counts, _bbox = classify_beams(
        poses, offsets, np.zeros(1), np.array([2.0]), np.zeros(1), np.full(1, np.inf), None
    )
    insert_beams_stacked(
        stack, mark, 0, np.ascontiguousarray(poses[:, :2]), offsets, ex, ey, kind,
        GridGeometry(1.0, 4, 4), (0.85, -0.4), ((-2.0, 3.5),) * planes,
    )  # fmt: skip
