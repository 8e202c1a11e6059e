"""Scan matching kernels: correlative search (exhaustive and branch and bound) and refinement.

Everything scores a scan the same way: the mean, over its points, of the likelihood grid
(:mod:`~gridmap_cli.slam.likelihood`) at the cell each point falls in (0 outside the grid).
A search tries rotations ``angles`` around a centre pose and, per rotation, integer cell
offsets ``dx, dy`` in ``[-window, window]``:

* :func:`exhaustive_search` scores every candidate (Olson's correlative matcher at one
  resolution; the reference the tests hold branch and bound to);
* :func:`bnb_search` is Hess et al.'s depth-first branch and bound on the max pyramid:
  a candidate at level ``d`` stands for a ``2^d x 2^d`` block of offsets and its score on
  level ``d`` bounds all of them, so blocks whose bound cannot beat the best score so far
  (initially the minimum score) are never opened. Same optimum as the exhaustive search
  (ties aside), a small fraction of the work;
* :func:`refine` then fits the pose continuously (Cartographer's Ceres scan matcher as the
  model): Gauss-Newton with Levenberg damping on ``Σ (w_o/√n (1 - M(p)))²`` over the points,
  ``M`` bicubic in the grid, plus ``w_t² |t - t₀|² + w_r² (θ - θ₀)²`` against the start.

Kernels are compiled with ``cache=True``, ``nogil``, no fastmath (as
:mod:`gridmap_cli.core.raycast`).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray


@numba.njit(cache=True, nogil=True, error_model="numpy")
def point_cells(points: NDArray[np.float32], x: float, y: float, yaw: float,
                angles: NDArray[np.float64], inv_res: float, ox: int, oy: int
                ) -> NDArray[np.int32]:
    """Grid cells ``(A, n, 2)`` (column, row) of the points at pose ``(x, y, yaw + angles[a])``."""
    n = points.shape[0]
    out = np.empty((angles.shape[0], n, 2), dtype=np.int32)
    for a in range(angles.shape[0]):
        c, s = math.cos(yaw + angles[a]), math.sin(yaw + angles[a])
        for k in range(n):
            px, py = points[k, 0], points[k, 1]
            out[a, k, 0] = math.floor((x + c * px - s * py) * inv_res) - ox
            out[a, k, 1] = math.floor((y + s * px + c * py) * inv_res) - oy
    return out


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _cell_score(grid: NDArray[np.float32], cells: NDArray[np.int32], a: int, dx: int,
                dy: int) -> float:
    height, width = grid.shape
    total = 0.0
    for k in range(cells.shape[1]):
        i = cells[a, k, 0] + dx
        j = cells[a, k, 1] + dy
        if 0 <= i < width and 0 <= j < height:
            total += grid[j, i]
    return total / max(cells.shape[1], 1)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def exhaustive_search(field: NDArray[np.float32], cells: NDArray[np.int32],
                      window: int) -> tuple[int, int, int, float]:
    """The best ``(angle index, dx, dy, score)`` over every candidate (first best on ties)."""
    best = (0, 0, 0, -1.0)
    for a in range(cells.shape[0]):
        for dy in range(-window, window + 1):
            for dx in range(-window, window + 1):
                score = _cell_score(field, cells, a, dx, dy)
                if score > best[3]:
                    best = (a, dx, dy, score)
    return best


@numba.njit(cache=True, nogil=True, error_model="numpy")
def bnb_search(pyramid: NDArray[np.float32], cells: NDArray[np.int32], window: int,
               min_score: float) -> tuple[int, int, int, float]:
    """Branch and bound: the best ``(angle index, dx, dy, score)`` scoring above ``min_score``.

    ``pyramid`` is :func:`~gridmap_cli.slam.likelihood.max_pyramid`'s stack; its top level
    is the search's first. Returns score -1 when no candidate beats ``min_score``.
    """
    depth = pyramid.shape[0] - 1
    step = 1 << depth
    per_axis = (2 * window) // step + 1
    n_top = cells.shape[0] * per_axis * per_axis
    cap = n_top + 4 * (depth + 1)
    st_level = np.empty(cap, dtype=np.int64)
    st_a = np.empty(cap, dtype=np.int64)
    st_dx = np.empty(cap, dtype=np.int64)
    st_dy = np.empty(cap, dtype=np.int64)
    st_bound = np.empty(cap, dtype=np.float64)
    top_bound = np.empty(n_top, dtype=np.float64)
    top_a = np.empty(n_top, dtype=np.int64)
    top_dx = np.empty(n_top, dtype=np.int64)
    top_dy = np.empty(n_top, dtype=np.int64)
    top = pyramid[depth]
    m = 0
    for a in range(cells.shape[0]):
        for iy in range(per_axis):
            for ix in range(per_axis):
                dx, dy = -window + ix * step, -window + iy * step
                top_bound[m] = _cell_score(top, cells, a, dx, dy)
                top_a[m], top_dx[m], top_dy[m] = a, dx, dy
                m += 1
    order = np.argsort(top_bound)  # ascending: the best ends on top of the stack
    size = 0
    for r in range(n_top):
        t = order[r]
        if top_bound[t] > min_score:
            st_level[size], st_a[size] = depth, top_a[t]
            st_dx[size], st_dy[size], st_bound[size] = top_dx[t], top_dy[t], top_bound[t]
            size += 1
    best_a, best_dx, best_dy, best = 0, 0, 0, min_score
    found = False
    child_b = np.empty(4)
    child_x = np.empty(4, dtype=np.int64)
    child_y = np.empty(4, dtype=np.int64)
    while size > 0:
        size -= 1
        level, a, dx, dy, bound = (st_level[size], st_a[size], st_dx[size], st_dy[size],
                                   st_bound[size])
        if bound <= best:
            continue
        if level == 0:
            best_a, best_dx, best_dy, best = a, dx, dy, bound
            found = True
            continue
        half = 1 << (level - 1)
        grid = pyramid[level - 1]
        nc = 0
        for oy in (0, half):
            for ox in (0, half):
                cx, cy = dx + ox, dy + oy
                if cx > window or cy > window:
                    continue
                b = _cell_score(grid, cells, a, cx, cy)
                if b <= best:
                    continue
                # insertion sort, ascending, so the best child is pushed last
                p = nc
                while p > 0 and child_b[p - 1] > b:
                    child_b[p] = child_b[p - 1]
                    child_x[p], child_y[p] = child_x[p - 1], child_y[p - 1]
                    p -= 1
                child_b[p], child_x[p], child_y[p] = b, cx, cy
                nc += 1
        for c in range(nc):
            st_level[size], st_a[size] = level - 1, a
            st_dx[size], st_dy[size], st_bound[size] = child_x[c], child_y[c], child_b[c]
            size += 1
    if not found:
        return 0, 0, 0, -1.0
    return best_a, best_dx, best_dy, best


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _cubic(p0: float, p1: float, p2: float, p3: float, t: float) -> tuple[float, float]:
    """Catmull-Rom (Keys, a = -0.5) interpolation between ``p1`` and ``p2``: value, slope."""
    a = 0.5 * (p2 - p0)
    b = p0 - 2.5 * p1 + 2.0 * p2 - 0.5 * p3
    c = -0.5 * p0 + 1.5 * p1 - 1.5 * p2 + 0.5 * p3
    return p1 + t * (a + t * (b + t * c)), a + t * (2.0 * b + 3.0 * t * c)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _at(field: NDArray[np.float32], i: int, j: int) -> float:
    """``field[j, i]``, 0 outside."""
    if 0 <= i < field.shape[1] and 0 <= j < field.shape[0]:
        return float(field[j, i])
    return 0.0


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _row(field: NDArray[np.float32], i0: int, j: int, t: float) -> tuple[float, float]:
    """Cubic interpolation along row ``j`` between columns ``i0`` and ``i0 + 1``."""
    if 1 <= i0 < field.shape[1] - 2 and 0 <= j < field.shape[0]:
        return _cubic(field[j, i0 - 1], field[j, i0], field[j, i0 + 1], field[j, i0 + 2], t)
    return _cubic(_at(field, i0 - 1, j), _at(field, i0, j), _at(field, i0 + 1, j),
                  _at(field, i0 + 2, j), t)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _bicubic(field: NDArray[np.float32], u: float, v: float) -> tuple[float, float, float]:
    """Value and gradient (per cell) of the grid, bicubic between cell centres, 0 outside.

    Cartographer's refinement interpolates bicubically too: bilinear interpolation of a
    peaked field puts its maxima on cell centres, which snaps each wall to the lattice.
    """
    fu, fv = u - 0.5, v - 0.5
    i0, j0 = math.floor(fu), math.floor(fv)
    tu, tv = fu - i0, fv - j0
    r0, s0 = _row(field, i0, j0 - 1, tu)
    r1, s1 = _row(field, i0, j0, tu)
    r2, s2 = _row(field, i0, j0 + 1, tu)
    r3, s3 = _row(field, i0, j0 + 2, tu)
    value, dv = _cubic(r0, r1, r2, r3, tv)
    du, _ = _cubic(s0, s1, s2, s3, tv)
    return value, du, dv


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _solve3(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Solve the 3 x 3 system ``a x = b`` by Cramer's rule (``a`` symmetric positive)."""
    det = (a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1])
           - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
           + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]))
    x = np.zeros(3)
    if det == 0.0 or not math.isfinite(det):
        return x
    for col in range(3):
        m = a.copy()
        for r in range(3):
            m[r, col] = b[r]
        x[col] = (m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1])
                  - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
                  + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0])) / det
    return x


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _evaluate(field: NDArray[np.float32], inv_res: float, ox: int, oy: int,
              points: NDArray[np.float32], pose: NDArray[np.float64],
              start: NDArray[np.float64], scale: float, prior: NDArray[np.float64]
              ) -> tuple[float, NDArray[np.float64], NDArray[np.float64],
                         NDArray[np.float64], float]:
    """Cost, gradient, normal matrix (with and without the prior) and mean score at ``pose``."""
    n = points.shape[0]
    c, s = math.cos(pose[2]), math.sin(pose[2])
    h_pts = np.zeros((3, 3))
    g = np.zeros(3)
    jac = np.zeros(3)
    cost = 0.0
    mean = 0.0
    for k in range(n):
        px, py = points[k, 0], points[k, 1]
        wx, wy = pose[0] + c * px - s * py, pose[1] + s * px + c * py
        value, du, dv = _bicubic(field, wx * inv_res - ox, wy * inv_res - oy)
        mean += value
        r = scale * (1.0 - value)
        jac[0] = -scale * du * inv_res
        jac[1] = -scale * dv * inv_res
        jac[2] = -scale * (du * (-s * px - c * py) + dv * (c * px - s * py)) * inv_res
        for a in range(3):
            g[a] += jac[a] * r
            for b in range(3):
                h_pts[a, b] += jac[a] * jac[b]
        cost += r * r
    h = h_pts.copy()
    dtheta = (pose[2] - start[2] + math.pi) % (2 * math.pi) - math.pi
    diff = np.array([pose[0] - start[0], pose[1] - start[1], dtheta])
    for a in range(3):
        cost += (prior[a] * diff[a]) ** 2
        g[a] += prior[a] * prior[a] * diff[a]
        h[a, a] += prior[a] * prior[a]
    return cost, g, h, h_pts, mean / max(n, 1)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def refine(field: NDArray[np.float32], inv_res: float, ox: int, oy: int,
           points: NDArray[np.float32], start: NDArray[np.float64], w_occupied: float,
           w_translation: float, w_rotation: float, iterations: int
           ) -> tuple[NDArray[np.float64], float, NDArray[np.float64]]:
    """Fit the pose to the grid from ``start`` (also the prior): ``(pose, mean M, H)``.

    ``H`` is the Gauss-Newton normal matrix of the points' term alone, per point (3 x 3,
    in metres and radians): its eigenvalues say how well the scan pins the pose down in
    each direction (a corridor leaves one near zero).
    """
    n = points.shape[0]
    scale = w_occupied / math.sqrt(max(n, 1))
    prior = np.array([w_translation, w_translation, w_rotation])
    pose = start.copy()
    lam = 1e-3
    cost, g, h, h_pts, mean = _evaluate(field, inv_res, ox, oy, points, pose, start, scale,
                                        prior)
    for _ in range(iterations):
        damped = h.copy()
        for a in range(3):
            damped[a, a] += lam * (h[a, a] + 1e-9)
        step = _solve3(damped, -g)
        trial = pose + step
        t_cost, t_g, t_h, t_hp, t_mean = _evaluate(field, inv_res, ox, oy, points, trial,
                                                   start, scale, prior)
        if t_cost < cost:
            pose, cost, g, h, h_pts, mean = trial, t_cost, t_g, t_h, t_hp, t_mean
            lam = max(lam * 0.3, 1e-7)
            if abs(step[0]) < 1e-5 and abs(step[1]) < 1e-5 and abs(step[2]) < 1e-6:
                break
        else:
            lam *= 10.0
            if lam > 1e4:
                break
    pose[2] = (pose[2] + math.pi) % (2 * math.pi) - math.pi
    return pose, mean, h_pts / (scale * scale * max(n, 1))
