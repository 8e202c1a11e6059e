"""Time ``OccupancyGrid.insert_scan`` against the integer-walk C anchor and the C reference.

Issue 9 §5 measures the kernel against the fastest known single-threaded C loop for 2-D
log-odds insertion on this machine: ``../shared/bench/c_reference.c`` (relative to the
repository root), which walks the seed module's 4-connected integer path between cell centres
(a few per cent of its cells differ from our exact traversal; same work), with the
per-scan rule (hits first, stamp array) and clamping. This script:

* generates that anchor's workload with ``../shared/bench/workload.py`` (deterministic:
  1000 scans x 360 beams, ranges 0.5-12 m, 1200 x 1200 cells at 0.05 m, corner at the
  world origin) and builds the anchor as its README says,
  ``gcc -O3 -march=native -ffp-contract=off``, run as ``--variant perscan --clamp``;
* builds the checkout's own C reference, ``c_reference/raycast.c`` (our exact algorithm,
  operation for operation) with ``-O3 -march=native -ffp-contract=off`` and checks its
  log-odds bit for bit against ours (``-ffp-contract=off``: under ``-march=native`` GCC
  otherwise fuses the clipping's ``x0 + t * dx`` into FMAs, six in that file, which round
  differently from numba's separate multiply and add, so clipped beams could get other
  cells (none did on this workload); the anchor's README uses the same flag);
* times ``insert_scan`` called once per scan (Python overhead included) on the same scans,
  with the anchor's model (hit ``log(0.7/0.3)``, miss ``log(0.4/0.6)``, clamp -2 / 3.5,
  ``range_max`` 100 m so that every range is a hit);
* alternates the three, round after round (the machine is shared and noisy), and reports
  per implementation the median and best wall time, and the ratios to the anchor: median
  over median, best over best, and the range of the per-round ratios. The CPU time of our
  run and of the anchor (its process's, minus a one-scan run's: load and set-up) is
  reported too, being less sensitive to other processes taking the CPU.

Without ``../shared/bench`` the anchor part is skipped with a message. Single-threaded.

Run from the repository root::

    python benchmarks/bench_anchor.py               # 9 rounds
    python benchmarks/bench_anchor.py --rounds 15
"""

from __future__ import annotations

import argparse
import ctypes
import json
import math
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from gridmap_cli.core.grid import OccupancyGrid
from gridmap_cli.core.sensor_model import SensorModel

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SHARED = ROOT.parent / "shared" / "bench"
#: flags for both C programs (see the module docstring for -ffp-contract=off)
CFLAGS = ["-O3", "-march=native", "-ffp-contract=off"]
ANCHOR_MODEL = SensorModel(
    hit=math.log(0.7 / 0.3), miss=math.log(0.4 / 0.6), clamp_min=-2.0, clamp_max=3.5
)
RANGE_MAX = 100.0


def compiler() -> tuple[str | None, str]:
    """The C compiler to use and its version line."""
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        return None, "no C compiler"
    out = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout
    return cc, out.splitlines()[0]


def make_workload(tmp: Path, scans: int, beams: int) -> dict[str, object]:
    """Generate the anchor's workload (``.npz`` and the raw file for its C) in ``tmp``."""
    cmd = [sys.executable, str(SHARED / "workload.py"), str(tmp / "w.npz"), "--raw",
           str(tmp / "w.bin"), "-n", str(scans), "-b", str(beams),
           "--resolution", "0.05"]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True)
    z = np.load(tmp / "w.npz")
    return {
        "poses": np.ascontiguousarray(z["poses"], dtype=np.float64),
        "angles": np.ascontiguousarray(z["angles"], dtype=np.float64),
        # float32 in the file; the anchor widens them to double per beam, we do it once
        "ranges": np.ascontiguousarray(z["ranges"], dtype=np.float64),
        "res": float(z["resolution"]),
        "width": int(z["width"]),
        "height": int(z["height"]),
        "raw": tmp / "w.bin",
    }


# --------------------------------------------------------------------------- runs


def run_ours(w: dict) -> tuple[float, float, OccupancyGrid]:
    """``insert_scan`` once per scan on a fresh grid: (wall s, CPU s, grid)."""
    g = OccupancyGrid.from_origin(w["width"], w["height"], w["res"], (0.0, 0.0),
                                  model=ANCHOR_MODEL)  # fmt: skip
    poses, angles, ranges = w["poses"], w["angles"], w["ranges"]
    c0, t0 = time.thread_time(), time.perf_counter()
    for p, r in zip(poses, ranges, strict=True):
        g.insert_scan(p, angles, r, range_max=RANGE_MAX)
    return time.perf_counter() - t0, time.thread_time() - c0, g


def child_cpu(cmd: list[str]) -> tuple[float, str]:
    """Run ``cmd``; return the CPU time it used (user + system) and its stdout."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime), out


def run_anchor(exe: Path, w: dict) -> tuple[float, float]:
    """One run of the anchor: (its own wall time of the insertion loop, CPU s net of set-up)."""
    cmd = [str(exe), str(w["raw"]), "--variant", "perscan", "--clamp", "--repeat", "1"]
    cpu, out = child_cpu(cmd)
    cpu_setup, _ = child_cpu([*cmd, "--scans", "1"])
    return float(json.loads(out)["times"][0]), cpu - cpu_setup


def build_reference(cc: str, tmp: Path) -> Callable:
    """Build ``c_reference/raycast.c`` as a shared library; return its ``insert_scans``."""
    so = tmp / "raycast_ref.so"
    subprocess.run([cc, *CFLAGS, "-shared", "-fPIC", "-o", str(so),
                    str(HERE / "c_reference" / "raycast.c"), "-lm"], check=True)  # fmt: skip
    f = ctypes.CDLL(str(so)).insert_scans
    p, i64, dbl = ctypes.c_void_p, ctypes.c_int64, ctypes.c_double
    f.argtypes = [p, p, i64, i64, i64, p, i64, p, p, p, p, p, dbl, dbl, dbl, dbl, i64, i64,
                  dbl, dbl, dbl, dbl, p]  # fmt: skip
    f.restype = i64
    return f


def run_reference(f: Callable, w: dict) -> tuple[float, float, np.ndarray]:
    """The checkout's C reference on all scans in one call: (wall s, CPU s, log-odds)."""
    n, b = w["ranges"].shape
    lo = np.full((w["height"], w["width"]), np.nan, dtype=np.float32)
    mark = np.zeros(lo.shape, dtype=np.uint16)
    offsets = np.arange(n + 1, dtype=np.int64) * b
    angles = np.ascontiguousarray(np.tile(w["angles"], n))
    ranges = np.ascontiguousarray(w["ranges"].reshape(-1))
    rmin, rmax = np.zeros(n), np.full(n, RANGE_MAX)
    counts = np.zeros(6, dtype=np.int64)
    m = ANCHOR_MODEL
    ptr = lambda a: a.ctypes.data  # noqa: E731
    c0, t0 = time.thread_time(), time.perf_counter()
    f(ptr(lo), ptr(mark), lo.shape[0], lo.shape[1], 0, ptr(w["poses"]), n, ptr(offsets),
      ptr(angles), ptr(ranges), ptr(rmin), ptr(rmax), -1.0, 0.0, 0.0, w["res"], 0, 0,
      m.hit, m.miss, m.clamp_min, m.clamp_max, ptr(counts))  # fmt: skip
    return time.perf_counter() - t0, time.thread_time() - c0, lo


# --------------------------------------------------------------------------- report


def summary(name: str, wall: list[float], cpu: list[float], anchor: list[float] | None,
            anchor_cpu: list[float] | None) -> str:  # fmt: skip
    """One table row: median / best wall, median / best CPU, ratios to the anchor."""
    wall_a, cpu_a = np.array(wall), np.array(cpu)
    row = (f"| {name} | {np.median(wall_a):.3f} / {wall_a.min():.3f} s | "
           f"{np.median(cpu_a):.3f} / {cpu_a.min():.3f} s |")  # fmt: skip
    if anchor is None or anchor_cpu is None:
        return row + " - | - | - |"
    an, ac = np.array(anchor), np.array(anchor_cpu)
    per_round = wall_a / an
    return row + (
        f" {np.median(wall_a) / np.median(an):.2f}x / {wall_a.min() / an.min():.2f}x |"
        f" {per_round.min():.2f}x-{per_round.max():.2f}x |"
        f" {np.median(cpu_a) / np.median(ac):.2f}x / {cpu_a.min() / ac.min():.2f}x |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=9, help="interleaved rounds (default 9)")
    ap.add_argument("--scans", type=int, default=1000)
    ap.add_argument("--beams", type=int, default=360)
    args = ap.parse_args()

    cc, cc_version = compiler()
    numba_version = __import__("numba").__version__
    print(f"python {platform.python_version()}, numpy {np.__version__}, numba {numba_version}, "
          f"{platform.machine()}, {os.cpu_count()} CPUs; {cc_version}")  # fmt: skip
    if not (SHARED / "c_reference.c").is_file() or not (SHARED / "workload.py").is_file():
        print(f"anchor skipped: {SHARED} has no c_reference.c / workload.py; "
              "nothing to compare with (bench_kernel.py has the other comparisons)")  # fmt: skip
        return
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        w = make_workload(tmp, args.scans, args.beams)
        print(f"workload: {SHARED / 'workload.py'} -n {args.scans} -b {args.beams} "
              f"--resolution 0.05: grid {w['width']} x {w['height']} at {w['res']} m")  # fmt: skip
        anchor = ref = None
        if cc is None:
            print("C skipped: no C compiler")
        else:
            anchor = tmp / "c_reference"
            subprocess.run([cc, *CFLAGS, "-o", str(anchor), str(SHARED / "c_reference.c"),
                            "-lm"], check=True)  # fmt: skip
            ref = build_reference(cc, tmp)
            flags = " ".join(CFLAGS)
            print(f"anchor: {SHARED / 'c_reference.c'} built with `{cc} {flags}`, run as "
                  "--variant perscan --clamp (its kernel 'fast')")  # fmt: skip
            print(f"C reference: c_reference/raycast.c built with `{cc} {flags} -shared`")

        _, _, g = run_ours(w)  # warm-up: loads the kernel from numba's cache
        cells = int(np.count_nonzero(~np.isnan(g.log_odds)))
        print(f"insert_scan: {cells} cells observed")
        if ref is not None:
            _, _, lo_c = run_reference(ref, w)
            same = np.array_equal(lo_c.view(np.uint32), g.log_odds.view(np.uint32))
            print(f"C reference log-odds bit for bit equal to insert_scan's: {same}")
            if not same:
                raise SystemExit("the C reference and the kernel disagree")

        rows: dict[str, tuple[list[float], list[float]]] = {
            "anchor": ([], []), "ours": ([], []), "ref": ([], [])
        }  # fmt: skip
        for _ in range(args.rounds):
            if anchor is not None:
                wall, cpu = run_anchor(anchor, w)
                rows["anchor"][0].append(wall)
                rows["anchor"][1].append(cpu)
            wall, cpu, _ = run_ours(w)
            rows["ours"][0].append(wall)
            rows["ours"][1].append(cpu)
            if ref is not None:
                wall, cpu, _ = run_reference(ref, w)
                rows["ref"][0].append(wall)
                rows["ref"][1].append(cpu)

    a_wall, a_cpu = rows["anchor"] if anchor is not None else (None, None)
    print()
    print(f"{args.rounds} interleaved rounds, {args.scans} scans x {args.beams} beams; "
          f"load average now {os.getloadavg()[0]:.1f}")  # fmt: skip
    print("| implementation | wall, median / best | CPU, median / best | "
          "wall vs anchor, median / best | per round | CPU vs anchor, median / best |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    print(summary("`OccupancyGrid.insert_scan`, one call per scan", *rows["ours"], a_wall, a_cpu))
    if ref is not None:
        print(summary("C reference (`raycast.c`, exact traversal, one call)", *rows["ref"],
                      a_wall, a_cpu))  # fmt: skip
    if anchor is not None:
        print(summary("anchor (`c_reference.c`, integer walk)", *rows["anchor"], a_wall, a_cpu))


if __name__ == "__main__":
    main()
