"""The evidence kernel: one ray-casting pass that updates the three channels of evidence.

:class:`~gridmap_cli.core.evidence.EvidenceGrid` needs, per cell, the chain of updates
applied to NaN with no clamp (the shift), to -inf and to +inf with the clamp (low and
high). Three runs of :func:`gridmap_cli.core.raycast.insert_beams` give exactly that, at
three times the cost of ray casting; this kernel walks each beam once and updates the
three channels of every cell it passes, with the same rules: the cells and the order
come from :mod:`~gridmap_cli.core.evidence_walk` (a copy of raycast's walk on purpose,
its clipping and corner-tie rules), the once-per-scan marks and "hits first" as in
``raycast._insert`` (the batch loop below repeats its shape on purpose), and each
channel's update is the kernel's ``float64`` add, clamp, round to ``float32``. The tests
check it against three runs of the plain kernel, cell for cell.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.evidence_walk import _MARGIN, _axes, _walk_start
from gridmap_cli.core.kernel_types import KIND_CLEAR, KIND_HIT, MARK_DTYPE

_MARK_MAX = int(np.iinfo(MARK_DTYPE).max)


@numba.njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _compose(fs, fl, fh, i, inc, cmin, cmax):
    """Add ``inc`` to cell ``i``: unclamped to the shift, clamped to low and high."""
    s = np.float64(fs[i])
    if s != s:
        s = 0.0
    fs[i] = s + inc
    lo = np.float64(fl[i]) + inc
    if lo < cmin:
        lo = cmin
    elif lo > cmax:
        lo = cmax
    fl[i] = lo
    hi = np.float64(fh[i]) + inc
    if hi < cmin:
        hi = cmin
    elif hi > cmax:
        hi = cmax
    fh[i] = hi


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _trace3(fs, fl, fh, fm, h, w, sid, x0, y0, x1, y1, include_end, kx, ky, inc, cmin, cmax,
            bounds):
    """``raycast._trace`` over three channels: the same cells, each updated once a scan."""
    ok, ix, iy, ex, ey, end_inside, sx, sy, adx, ady = _walk_start(x0, y0, x1, y1, bounds)
    if not ok:
        return 0
    if not end_inside:
        include_end = True
    if not (include_end or ix != ex or iy != ey):
        return 0
    c = ix + kx
    r = iy + ky
    i = r * w + c
    di = sy * w
    nbx = ix + 1.0 if sx > 0 else ix + 0.0
    nby = iy + 1.0 if sy > 0 else iy + 0.0
    fsx = 1.0 if sx > 0 else -1.0
    fsy = 1.0 if sy > 0 else -1.0
    n = 0
    while True:
        if 0 <= c < w and 0 <= r < h and fm[i] != sid:
            fm[i] = sid
            _compose(fs, fl, fh, i, inc, cmin, cmax)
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
def _insert3(shift, low, high, mark, sid, sensors, offsets, ex, ey, kind, ax, ay, res, kx, ky,
             hit, miss, cmin, cmax, upd):
    """``raycast._insert`` over three channels; returns the last scan id used."""
    h, w = shift.shape
    fs = shift.reshape(-1)
    fl = low.reshape(-1)
    fh = high.reshape(-1)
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
        for b in range(b0, b1):
            if kind[b] == KIND_HIT:
                fx = np.floor((ex[b] - ax) / res) + kx
                fy = np.floor((ey[b] - ay) / res) + ky
                if 0.0 <= fx < w and 0.0 <= fy < h:
                    i = int(fy) * w + int(fx)
                    if fm[i] != sid:
                        fm[i] = sid
                        _compose(fs, fl, fh, i, hit, cmin, cmax)
                        upd[0] += 1
        for b in range(b0, b1):
            k = kind[b]
            if k == KIND_HIT or k == KIND_CLEAR:  # noqa: SIM109 (numba)
                x1 = (ex[b] - ax) / res
                y1 = (ey[b] - ay) / res
                upd[1] += _trace3(
                    fs, fl, fh, fm, h, w, sid, x0, y0, x1, y1, k == KIND_CLEAR, kx, ky, miss,
                    cmin, cmax, bounds,
                )  # fmt: skip
    return sid


def insert_evidence(
    channels: tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]],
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
    """:func:`gridmap_cli.core.raycast.insert_beams` into ``(shift, low, high)`` at once.

    Same arguments and result, with the three channels (same shape) in place of the
    log-odds array.
    """
    shift, low, high = channels
    ax, ay, res, kx, ky = lattice
    hit, miss, cmin, cmax = model
    upd = np.zeros(2, dtype=np.int64)
    sid = _insert3(
        shift, low, high, mark, int(scan_id), sensors, offsets, ex, ey, kind,
        float(ax), float(ay), float(res), int(kx), int(ky),
        float(hit), float(miss), float(cmin), float(cmax), upd,
    )  # fmt: skip
    return int(sid), int(upd[0]), int(upd[1])
