"""Peak memory of a large-map build, summed over its whole process tree.

``gridmap build`` may ray-cast in a helper process (and ``--workers`` in a local cluster),
so the peak that matters is the largest sum over the build and all its descendants at one
moment. This script runs the build as a subprocess and samples the tree every
``--interval`` seconds with psutil: the sum of the processes' PSS (proportional set size,
``/proc/PID/smaps_rollup``: a page shared by two processes, such as the grid's shared file
while the helper hands it over or a library both load, counts half in each; this is the
figure the goal is judged by) and, for comparison, the sum of their RSS (which counts such
pages twice). It also reports each process's own high-water mark (VmHWM) as last seen,
and the size of the float32 log-odds array of the map, for the goal of issues 9 and 16:
the tree peaks at no more than 1.5x that array plus 300 MiB.

The default case is issue 9's: a 690 m x 600 m map (13800 x 12000 cells at 0.05 m,
165.6 M cells) from ``sample_logs/building.csv`` with fixed extents. ``--growing LOG``
builds LOG with extents fitted to the data as it streams (the map grows as it goes; the
array is then the final map's, read from the ``.npy`` written): issue 16's case is
``sample_logs/make_outward.py``'s long drive outward. Any further arguments after ``--``
go to ``gridmap build`` (``-- --workers 2``). Run from the project root (Linux only)::

    python benchmarks/bench_memory.py
    python benchmarks/bench_memory.py --size 13800x12000 --kernel thread
    python sample_logs/make_outward.py /tmp/outward.clf
    python benchmarks/bench_memory.py --growing /tmp/outward.clf
    python benchmarks/bench_memory.py --growing FLEET/*.mcap -- --workers 2
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
MIB = 1 << 20


def _children(pid: int) -> list[int]:
    """Children of every thread of ``pid`` (a cluster's workers are started from threads)."""
    found: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            found += [int(p) for p in (task / "children").read_text().split()]
        except OSError:
            continue
    return found


def _tree(pid: int) -> list[int]:
    pids, todo = [], [pid]
    while todo:
        p = todo.pop()
        pids.append(p)
        todo.extend(_children(p))
    return pids


def _pss_rss_kib(pid: int) -> tuple[int, int]:
    """``(PSS, RSS)`` of ``pid`` in KiB (0, 0 once it has gone)."""
    import psutil

    try:
        info = psutil.Process(pid).memory_full_info()
    except (psutil.Error, OSError):
        return 0, 0
    return int(getattr(info, "pss", info.rss)) // 1024, int(info.rss) // 1024


def _role(pid: int, build: int) -> str:
    """What process ``pid`` of the build's tree is, from its command line."""
    if pid == build:
        return "build"
    try:
        command = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return "gone"
    for mark, role in (("serve_stdio", "ray-casting helper"), ("multiprocessing", "worker"),
                       ("resource_tracker", "resource tracker")):
        if mark in command:
            return role
    return command[:40]


def _status_kib(pid: int, key: str) -> int:
    try:
        with open(f"/proc/{pid}/status") as handle:
            for line in handle:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def measure(command: list[str], env: dict[str, str], interval: float) -> dict[str, Any]:
    """Run ``command``; return its wall time, the tree's peak PSS and RSS, each process's HWM."""
    start = time.perf_counter()
    proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    peak_kib = peak_pss_kib = 0
    at_peak: list[tuple[str, float]] = []
    hwm: dict[int, int] = {}
    while proc.poll() is None:
        pids = _tree(proc.pid)
        sizes = [_pss_rss_kib(p) for p in pids]
        if sum(pss for pss, _rss in sizes) > peak_pss_kib:
            peak_pss_kib = sum(pss for pss, _rss in sizes)
            at_peak = [(_role(p, proc.pid), pss / 1024) for p, (pss, _rss) in zip(pids, sizes,
                                                                                strict=True)]
        peak_kib = max(peak_kib, sum(rss for _pss, rss in sizes))
        for p in pids:
            hwm[p] = max(hwm.get(p, 0), _status_kib(p, "VmHWM"))
        time.sleep(interval)
    stderr = proc.stderr.read() if proc.stderr else ""
    if proc.returncode != 0:
        raise SystemExit(f"build failed ({proc.returncode}): {stderr.strip()}")
    return {
        "wall_s": time.perf_counter() - start,
        "tree_peak_mib": peak_kib / 1024,
        "tree_peak_pss_mib": peak_pss_kib / 1024,
        "at_peak": at_peak,
        "process_hwm_mib": sorted((v / 1024 for v in hwm.values()), reverse=True),
    }


def main() -> None:
    """Parse the options, run the build, print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--log", default=str(ROOT / "sample_logs" / "building.csv"))
    parser.add_argument("--growing", nargs="+", metavar="LOG",
                        help="build these logs with fitted extents (the map grows)")
    parser.add_argument("--size", default="13800x12000", help="map size WxH in cells")
    parser.add_argument("--resolution", default="0.05")
    parser.add_argument("--kernel", default="process", choices=("process", "thread", "auto"))
    parser.add_argument("--interval", type=float, default=0.02)
    parser.add_argument("build_args", nargs="*", help="after --: more gridmap build arguments")
    args = parser.parse_args()
    res = float(args.resolution)
    with tempfile.TemporaryDirectory() as out:
        if args.growing:
            logs, extent = args.growing, []
            what = " ".join(Path(p).name for p in logs)
        else:
            width, height = (int(v) for v in args.size.split("x"))
            origin = f"{-width * res / 2:g},{-height * res / 2:g}"
            logs, extent = [args.log], ["--size", args.size, f"--origin={origin}"]
            what = f"{Path(args.log).name} --size {args.size} --origin={origin}"
        command = [sys.executable, "-m", "gridmap_cli", "build", *logs, "-o", f"{out}/big",
                   "-r", args.resolution, *extent, "-q", *args.build_args]
        env = {**os.environ, "GRIDMAP_KERNEL": args.kernel,
               "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
        if args.kernel == "auto":
            env.pop("GRIDMAP_KERNEL")
        figures = measure(command, env, args.interval)
        written = sum(f.stat().st_size for f in Path(out).iterdir())
        import numpy as np

        height, width = np.load(f"{out}/big.npy", mmap_mode="r").shape
    array_mib = width * height * 4 / MIB
    print(f"command: gridmap build {what} -r {args.resolution} "
          f"{' '.join(args.build_args)} (GRIDMAP_KERNEL={args.kernel})")
    print(f"cells: {width} x {height} = {width * height:,}; float32 log-odds array: "
          f"{array_mib:.0f} MiB; goal: tree peak <= {1.5 * array_mib + 300:.0f} MiB")
    print(f"wall: {figures['wall_s']:.1f} s; tree peak PSS: {figures['tree_peak_pss_mib']:.0f} "
          f"MiB ({figures['tree_peak_pss_mib'] / array_mib:.2f}x the array); tree peak RSS: "
          f"{figures['tree_peak_mib']:.0f} MiB; per-process HWM: "
          + ", ".join(f"{v:.0f}" for v in figures["process_hwm_mib"]) + " MiB")
    print("PSS at the peak: " + ", ".join(f"{role} {mib:.0f}" for role, mib in
                                          figures["at_peak"]) + " MiB")
    print(f"files written: {written / MIB:.0f} MiB")


if __name__ == "__main__":
    main()
