"""Peak memory of a large-map build, summed over its whole process tree.

``gridmap build`` may ray-cast in a helper process, so the peak that matters is the largest
sum of the resident sets of the build and all its descendants at one moment. This script
runs the build as a subprocess and samples ``/proc/*/status`` (VmRSS) of the tree every
``--interval`` seconds; it also reports each process's own high-water mark (VmHWM) as it
last saw it, and the size of the float32 log-odds array of the map, for the goal of issue 9
§4: the tree peaks at no more than 1.5x that array plus 300 MiB.

The default case is the issue's: a 690 m x 600 m map (13800 x 12000 cells at 0.05 m,
165.6 M cells) from ``sample_logs/building.csv`` with fixed extents. Run from the project
root (Linux only)::

    python benchmarks/bench_memory.py
    python benchmarks/bench_memory.py --size 13800x12000 --kernel thread
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MIB = 1 << 20


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as handle:
            return [int(p) for p in handle.read().split()]
    except OSError:
        return []


def _tree(pid: int) -> list[int]:
    pids, todo = [], [pid]
    while todo:
        p = todo.pop()
        pids.append(p)
        todo.extend(_children(p))
    return pids


def _status_kib(pid: int, key: str) -> int:
    try:
        with open(f"/proc/{pid}/status") as handle:
            for line in handle:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def measure(command: list[str], env: dict[str, str], interval: float) -> dict[str, float]:
    """Run ``command``; return its wall time, the tree's peak RSS and each process's HWM."""
    start = time.perf_counter()
    proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    peak_kib = 0
    hwm: dict[int, int] = {}
    while proc.poll() is None:
        pids = _tree(proc.pid)
        peak_kib = max(peak_kib, sum(_status_kib(p, "VmRSS") for p in pids))
        for p in pids:
            hwm[p] = max(hwm.get(p, 0), _status_kib(p, "VmHWM"))
        time.sleep(interval)
    stderr = proc.stderr.read() if proc.stderr else ""
    if proc.returncode != 0:
        raise SystemExit(f"build failed ({proc.returncode}): {stderr.strip()}")
    return {
        "wall_s": time.perf_counter() - start,
        "tree_peak_mib": peak_kib / 1024,
        "process_hwm_mib": sorted((v / 1024 for v in hwm.values()), reverse=True),
    }


def main() -> None:
    """Parse the options, run the build, print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--log", default=str(ROOT / "sample_logs" / "building.csv"))
    parser.add_argument("--size", default="13800x12000", help="map size WxH in cells")
    parser.add_argument("--resolution", default="0.05")
    parser.add_argument("--kernel", default="process", choices=("process", "thread"))
    parser.add_argument("--interval", type=float, default=0.02)
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    res = float(args.resolution)
    origin = f"{-width * res / 2:g},{-height * res / 2:g}"
    with tempfile.TemporaryDirectory() as out:
        command = [sys.executable, "-m", "gridmap_cli", "build", args.log, "-o",
                   f"{out}/big", "-r", args.resolution, "--size", args.size,
                   f"--origin={origin}", "-q"]
        env = {**os.environ, "GRIDMAP_KERNEL": args.kernel,
               "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
        figures = measure(command, env, args.interval)
        written = sum(f.stat().st_size for f in Path(out).iterdir())
    array_mib = width * height * 4 / MIB
    print(f"command: gridmap build {Path(args.log).name} -r {args.resolution} "
          f"--size {args.size} --origin={origin} (GRIDMAP_KERNEL={args.kernel})")
    print(f"cells: {width * height:,}; float32 log-odds array: {array_mib:.0f} MiB; "
          f"goal: tree peak <= {1.5 * array_mib + 300:.0f} MiB")
    print(f"wall: {figures['wall_s']:.1f} s; tree peak RSS: {figures['tree_peak_mib']:.0f} MiB "
          f"({figures['tree_peak_mib'] / array_mib:.2f}x the array); per-process HWM: "
          + ", ".join(f"{v:.0f}" for v in figures["process_hwm_mib"]) + " MiB")
    print(f"files written: {written / MIB:.0f} MiB")


if __name__ == "__main__":
    main()
