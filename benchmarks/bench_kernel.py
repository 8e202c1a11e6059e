"""Benchmark gridmap's scan-insertion kernel against a C loop and the seed module's Python.

Workload: 2000 scans x 360 beams at 0.05 m in a closed 16 m x 10 m room with a round
pillar, the robot driving an ellipse around it; ranges are exact ray-wall distances plus
1 cm noise, with 3 % +inf (no return) and 1 % NaN. Compared:

* numba kernel, batch: ``raycast.classify_beams`` + ``raycast.insert_beams`` on all scans;
* ``OccupancyGrid.insert_scans`` (batch, fixed grid and growing grid) and
  ``OccupancyGrid.insert_scan`` called once per scan (Python overhead included);
* ``c_reference/raycast.c``, the same algorithm in C, compiled here with
  ``-O3 -march=native -ffp-contract=off`` (the best flags on this machine; no FMA
  contraction, which numba does not do either and which would round the clipping
  differently) into a temporary directory and loaded with ctypes; its log-odds are
  checked bit-for-bit against numba's;
* the seed module's per-cell Python ``OccupancyGrid`` (its code, with only the array shape fixed
  so a non-square grid works) on the first scans, extrapolated.

Times are the least CPU time of the timing thread over the repeats (see :func:`best_of`).
Numba compile time is measured apart, in a subprocess with an empty ``NUMBA_CACHE_DIR``
(wall time). Single-threaded; BLAS thread settings play no part.

Run from the repository root::

    python benchmarks/bench_kernel.py            # full run
    python benchmarks/bench_kernel.py --quick    # 200 scans
"""

from __future__ import annotations

import argparse
import ctypes
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from gridmap_cli.core import raycast
from gridmap_cli.core.grid import OccupancyGrid

HERE = Path(__file__).resolve().parent
ROOM = (0.0, 0.0, 16.0, 10.0)
PILLAR = (8.0, 5.0, 1.0)
RES = 0.05
RANGE_MAX = 30.0
#: C flags for the reference: the fastest on this machine, without FMA contraction
CFLAGS = ["-O3", "-march=native", "-ffp-contract=off"]


def make_workload(n_scans: int, n_beams: int = 360, seed: int = 0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * math.pi, n_scans, endpoint=False)
    x = 8.0 + 5.5 * np.cos(t)
    y = 5.0 + 3.0 * np.sin(t)
    yaw = np.arctan2(3.0 * np.cos(t), -5.5 * np.sin(t))
    poses = np.column_stack([x, y, yaw])
    angles = np.linspace(-math.pi, math.pi, n_beams, endpoint=False)
    ranges = np.empty((n_scans, n_beams))
    x0, y0, x1, y1 = ROOM
    cx, cy, rad = PILLAR
    for s in range(n_scans):
        a = yaw[s] + angles
        c, sn = np.cos(a), np.sin(a)
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = np.where(c > 0, (x1 - x[s]) / c, (x0 - x[s]) / c)
            ty = np.where(sn > 0, (y1 - y[s]) / sn, (y0 - y[s]) / sn)
        d = np.minimum(np.where(np.isfinite(tx), tx, np.inf), np.where(np.isfinite(ty), ty, np.inf))
        # ray-circle: |p + t u - c|^2 = r^2
        ox, oy = x[s] - cx, y[s] - cy
        b = ox * c + oy * sn
        disc = b * b - (ox * ox + oy * oy - rad * rad)
        tc = -b - np.sqrt(np.maximum(disc, 0.0))
        d = np.where((disc > 0) & (tc > 0), np.minimum(d, tc), d)
        ranges[s] = d + rng.normal(0.0, 0.01, n_beams)
    ranges[rng.random(ranges.shape) < 0.03] = np.inf
    ranges[rng.random(ranges.shape) < 0.01] = np.nan
    return poses, angles, ranges


def fixed_grid() -> OccupancyGrid:
    return OccupancyGrid.from_bounds(-1.0, -1.0, 17.0, 11.0, RES)


def best_of(fn, repeat: int):
    """Run ``fn`` ``repeat`` times: (least CPU time of this thread, last result).

    CPU time, not wall time: everything timed here is single-threaded and in this thread
    (the C reference through ctypes too), and the machine is shared, so other processes
    inflate wall times by up to several times while CPU time moves by 10-20 %.
    """
    times, result = [], None
    for _ in range(repeat):
        t = time.thread_time()
        result = fn()
        times.append(time.thread_time() - t)
    return min(times), result


# --------------------------------------------------------------------------- C reference


def build_c(tmp: Path):
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        return None, "no C compiler"
    so = tmp / "raycast_ref.so"
    cmd = [
        cc,
        *CFLAGS,
        "-shared",
        "-fPIC",
        "-o",
        str(so),
        str(HERE / "c_reference" / "raycast.c"),
        "-lm",
    ]
    subprocess.run(cmd, check=True)
    lib = ctypes.CDLL(str(so))
    f = lib.insert_scans
    p = ctypes.c_void_p
    i64, dbl = ctypes.c_int64, ctypes.c_double
    f.argtypes = [p, p, i64, i64, i64, p, i64, p, p, p, p, p, dbl, dbl, dbl, dbl, i64, i64,
                  dbl, dbl, dbl, dbl, p]  # fmt: skip
    f.restype = i64
    version = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout.splitlines()[
        0
    ]
    return f, f"{' '.join(cmd[: 1 + len(CFLAGS)])} ({version})"


def run_c(f, grid: OccupancyGrid, poses, angles, ranges):
    n, b = ranges.shape
    lo = np.full((grid.height, grid.width), np.nan, dtype=np.float32)
    mark = np.zeros(lo.shape, dtype=np.uint16)
    offsets = np.arange(n + 1, dtype=np.int64) * b
    flat_a = np.ascontiguousarray(np.tile(angles, n))
    flat_r = np.ascontiguousarray(ranges.reshape(-1))
    rmin, rmax = np.zeros(n), np.full(n, RANGE_MAX)
    counts = np.zeros(6, dtype=np.int64)
    m = grid.model
    ax, ay = grid.geometry.anchor
    kx, ky = grid.geometry.anchor_cell  # a from_origin grid: column 0, row 0
    ptr = lambda a: a.ctypes.data  # noqa: E731
    f(ptr(lo), ptr(mark), lo.shape[0], lo.shape[1], 0, ptr(np.ascontiguousarray(poses)), n,
      ptr(offsets), ptr(flat_a), ptr(flat_r), ptr(rmin), ptr(rmax), -1.0, ax, ay, RES, kx, ky,
      m.hit, m.miss, m.clamp_min, m.clamp_max, ptr(counts))  # fmt: skip
    return lo, counts


# --------------------------------------------------------------------------- numba


def run_kernel(grid: OccupancyGrid, poses, angles, ranges):
    n, b = ranges.shape
    lo = np.full((grid.height, grid.width), np.nan, dtype=np.float32)
    mark = np.zeros(lo.shape, dtype=np.uint16)
    offsets = np.arange(n + 1, dtype=np.int64) * b
    flat_a = np.ascontiguousarray(np.tile(angles, n))
    flat_r = np.ascontiguousarray(ranges.reshape(-1))
    ex, ey, kind, _, _ = raycast.classify_beams(
        poses, offsets, flat_a, flat_r, np.zeros(n), np.full(n, RANGE_MAX), None
    )
    m = grid.model
    _, hits, misses = raycast.insert_beams(
        lo, mark, 0, np.ascontiguousarray(poses[:, :2]), offsets, ex, ey, kind,
        grid.geometry, (m.hit, m.miss, m.clamp_min, m.clamp_max),
    )  # fmt: skip
    return lo, hits + misses


def run_batch(grid_factory, poses, angles, ranges):
    g = grid_factory()
    st = g.insert_scans(poses, angles, ranges, range_max=RANGE_MAX)
    return g, st


def run_per_scan(poses, angles, ranges):
    g = fixed_grid()
    total = 0
    for p, r in zip(poses, ranges, strict=True):
        total += g.insert_scan(p, angles, r, range_max=RANGE_MAX).cell_updates
    return g, total


# --------------------------------------------------------------------------- seed


class SeedGrid:
    """The seed's mapping/occupancy_grid.py, verbatim except np.full((height, width))."""

    def __init__(self, width=100, height=100, resolution=0.5):
        self.width, self.height, self.resolution = width, height, resolution
        self.grid = np.full((self.height, self.width), -1, dtype=np.int8)
        self.origin = (width // 2, height // 2)
        self.calls = 0

    def update_cell(self, x, y, occupied, sensor_accuracy=0.9):
        self.calls += 1
        if not (0 <= x < self.width and 0 <= y < self.height):
            return
        current = self.grid[y, x]
        if current == -1:
            self.grid[y, x] = 100 if occupied else 50
        else:
            prior = current / 100.0
            if occupied:
                posterior = (sensor_accuracy * prior) / (
                    sensor_accuracy * prior + (1 - sensor_accuracy) * (1 - prior)
                )
            else:
                posterior = ((1 - sensor_accuracy) * prior) / (
                    (1 - sensor_accuracy) * prior + sensor_accuracy * (1 - prior)
                )
            self.grid[y, x] = int(posterior * 100)

    def world_to_grid(self, world_x, world_y):
        return int(world_x / self.resolution) + self.origin[0], int(
            world_y / self.resolution
        ) + self.origin[1]

    def update_from_scan(self, robot_pose, scan_data):
        robot_x, robot_y, robot_theta = robot_pose
        for scan in scan_data:
            angle, distance = scan["inertial_angle"], scan["base_distance"]
            world_x = robot_x + distance * np.cos(robot_theta + angle)
            world_y = robot_y + distance * np.sin(robot_theta + angle)
            grid_x, grid_y = self.world_to_grid(world_x, world_y)
            self.update_cell(grid_x, grid_y, occupied=True)
            robot_grid_x, robot_grid_y = self.world_to_grid(robot_x, robot_y)
            self._mark_free_cells(robot_grid_x, robot_grid_y, grid_x, grid_y)

    def _mark_free_cells(self, x0, y0, x1, y1):
        dx, dy = abs(x1 - x0), abs(y1 - y0)
        x, y = x0, y0
        n = 1 + dx + dy
        x_inc = 1 if x1 > x0 else -1
        y_inc = 1 if y1 > y0 else -1
        error = dx - dy
        dx *= 2
        dy *= 2
        for _ in range(n):
            self.update_cell(x, y, occupied=False)
            if error > 0:
                x += x_inc
                error -= dy
            else:
                y += y_inc
                error += dx


def run_seed(poses, angles, ranges):
    # the seed module cannot take inf/NaN (int(inf) raises): give it only the finite beams
    g = SeedGrid(width=400, height=300, resolution=RES)
    for p, r in zip(poses, ranges, strict=True):
        ok = np.isfinite(r)
        g.update_from_scan(
            (p[0] - 8.0, p[1] - 5.0, p[2]),
            [
                {"inertial_angle": a, "base_distance": d}
                for a, d in zip(angles[ok], r[ok], strict=True)
            ],
        )
    return g.calls


# --------------------------------------------------------------------------- compile time


COLD = """
import time, numpy as np
t = time.perf_counter()
from gridmap_cli.core.grid import OccupancyGrid
t1 = time.perf_counter()
OccupancyGrid(10, 10, 1.0).insert_scan((0.0, 0.0, 0.0), [0.0], [2.0])
t2 = time.perf_counter()
print(t1 - t, t2 - t1)
"""


def compile_times():
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("cold (empty cache)", "warm (cache filled)"):
            res = subprocess.run(
                [sys.executable, "-c", COLD], env=env, capture_output=True, text=True, check=True
            )
            out[label] = tuple(float(v) for v in res.stdout.split())
    return out


# --------------------------------------------------------------------------- main


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scans", type=int, default=2000)
    ap.add_argument("--beams", type=int, default=360)
    ap.add_argument("--seed-scans", type=int, default=10)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="200 scans, 1 repeat")
    args = ap.parse_args()
    if args.quick:
        args.scans, args.repeat, args.seed_scans = 200, 1, 3

    numba_version = __import__("numba").__version__
    print(f"python {platform.python_version()}, numpy {np.__version__}, numba {numba_version}, "
          f"{platform.machine()}, {os.cpu_count()} CPUs")  # fmt: skip
    for label, (imp, first) in compile_times().items():
        print(f"numba {label}: import grid {imp:.2f} s, first insert_scan {first:.2f} s")

    poses, angles, ranges = make_workload(args.scans, args.beams)
    grid = fixed_grid()
    print(f"workload: {args.scans} scans x {args.beams} beams, grid {grid.width} x {grid.height}"
          f" at {RES} m")  # fmt: skip
    run_kernel(grid, poses[:2], angles, ranges[:2])  # warm-up (loads the cache)

    t_k, (lo_k, upd) = best_of(lambda: run_kernel(grid, poses, angles, ranges), args.repeat)
    per_beam = upd / ranges.size
    print(f"cell updates: {upd} ({per_beam:.1f} per beam)")
    rows = [("numba kernel, batch", t_k)]
    t_b, (g_b, st) = best_of(lambda: run_batch(fixed_grid, poses, angles, ranges), args.repeat)
    assert st.cell_updates == upd
    np.testing.assert_array_equal(g_b.log_odds, lo_k)
    rows.append(("OccupancyGrid.insert_scans (batch)", t_b))
    t_g, (g_g, _) = best_of(
        lambda: run_batch(lambda: OccupancyGrid.growing(RES), poses, angles, ranges), args.repeat
    )
    np.testing.assert_array_equal(g_g.to_map().occupancy, g_b.to_map().occupancy)
    rows.append(("OccupancyGrid.growing + insert_scans", t_g))
    t_s, (g_s, n_s) = best_of(lambda: run_per_scan(poses, angles, ranges), args.repeat)
    assert n_s == upd
    np.testing.assert_array_equal(g_s.log_odds, lo_k)
    rows.append(("OccupancyGrid.insert_scan per scan", t_s))

    with tempfile.TemporaryDirectory() as tmp:
        f, cc = build_c(Path(tmp))
        if f is not None:
            t_c, (lo_c, counts) = best_of(
                lambda: run_c(f, grid, poses, angles, ranges), args.repeat
            )
            assert counts[4] + counts[5] == upd, (counts, upd)
            diff = int(np.count_nonzero(~((lo_c == lo_k) | (np.isnan(lo_c) & np.isnan(lo_k)))))
            print(f"C reference: {cc}; cells differing from numba: {diff}")
            rows.append(("C reference (-O3 -march=native)", t_c))
        else:
            t_c = None
            print(f"C reference skipped: {cc}")

    k = args.seed_scans
    t_seed, calls = best_of(lambda: run_seed(poses[:k], angles, ranges[:k]), 1)
    seed_total = t_seed * args.scans / k
    print(f"seed Python: {k} scans in {t_seed:.2f} s, {calls} update_cell calls "
          f"-> {seed_total:.0f} s for {args.scans} scans (extrapolated)")  # fmt: skip

    print()
    print(f"load average {os.getloadavg()[0]:.1f}; CPU times, best of {args.repeat}")
    print(f"| implementation | CPU time for {args.scans} scans | scans/s | cell updates/s | vs C |")
    print("|---|---|---|---|---|")
    for name, t in rows:
        ratio = f"{t / t_c:.2f}x" if t_c else "-"
        print(f"| {name} | {t:.3f} s | {args.scans / t:,.0f} | {upd / t / 1e6:.1f} M | {ratio} |")
    seed_rate = calls / t_seed
    ratio = f"{seed_total / t_c:,.0f}x" if t_c else "-"
    print(f"| seed per-cell Python (extrapolated from {k} scans) | {seed_total:.0f} s | "
          f"{args.scans / seed_total:.1f} | {seed_rate / 1e6:.2f} M | {ratio} |")  # fmt: skip


if __name__ == "__main__":
    main()
