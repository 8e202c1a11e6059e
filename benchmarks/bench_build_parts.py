"""Parts of a build's start and tail (issue 16): each measured alone, alternated, medians.

For ``intel.orig.bag`` from ``../shared/real_logs`` (skipped when absent) and this checkout:

* **handover**: pickling a build's batches for the helper process and unpickling them
  there, as N ranges arrays a batch or stacked into one (``insertion.stacked``), CPU s;
* **helper start**: ``KernelProcess()`` until its kernel is loaded (``start()`` returned),
  with and without ``python -S``: wall, and the helper's CPU;
* **fsync**: the seven temporaries of a map (intel's sizes) fsync'ed one after the other,
  or together on threads (``atomic._fsync_all``), wall;
* **write**: ``BuildResult.write`` of intel's map (after one build in this process), wall
  and CPU of this process (its writer threads included).

Run from the project root::

    python benchmarks/bench_build_parts.py --rounds 7
"""

from __future__ import annotations

import argparse
import os
import pickle
import resource
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
INTEL = ROOT.parent / "shared" / "real_logs" / "ros1_bags" / "intel.orig.bag"


def median(values: list[float]) -> str:
    return f"{statistics.median(values):.3f}"


def handover(rounds: int) -> None:
    from gridmap_cli.core.records import kernel_batch
    from gridmap_cli.mapping.insertion import BATCH_SCANS, stacked
    from gridmap_cli.mapping.pipeline import posed_scans
    from gridmap_cli.mapping.planning import plan_log
    from gridmap_cli.mapping.settings import BuildStats, PoseSettings
    from gridmap_cli.readers.base import ReadOptions
    from gridmap_cli.readers.registry import open_log

    options = ReadOptions()
    with open_log(INTEL, options) as reader:
        posed = list(posed_scans(reader, plan_log(reader, PoseSettings(), options),
                                 BuildStats()))
    batches = [kernel_batch(posed[i : i + BATCH_SCANS])
               for i in range(0, len(posed), BATCH_SCANS)]
    forms: dict[str, Callable[[object], tuple[object, object]]] = {
        "N arrays a batch": lambda b: (b.angles, b.ranges),
        "stacked": lambda b: stacked(b.angles, b.ranges),
    }
    times: dict[str, list[tuple[float, float, float]]] = {name: [] for name in forms}
    for _ in range(rounds):
        for name, form in forms.items():
            start = time.process_time()
            packed = [form(b) for b in batches]
            pack = time.process_time() - start
            start = time.process_time()
            blobs = [pickle.dumps(("insert", (b.poses, a, r), {"range_min": b.range_min,
                                                               "range_max": b.range_max}),
                                  protocol=pickle.HIGHEST_PROTOCOL)
                     for b, (a, r) in zip(batches, packed, strict=True)]
            dumps = time.process_time() - start
            start = time.process_time()
            for blob in blobs:
                pickle.loads(blob)
            times[name].append((pack, dumps, time.process_time() - start))
    print(f"handover of {len(batches)} batches ({len(posed)} scans), CPU s, medians:")
    for name, got in times.items():
        print(f"  {name:<17} pack {median([g[0] for g in got])}  dumps "
              f"{median([g[1] for g in got])}  loads {median([g[2] for g in got])}")


def helper_start(rounds: int) -> None:
    from gridmap_cli.core.grid import OccupancyGrid
    from gridmap_cli.mapping import kernel_process

    real = kernel_process._site_flag
    flags: dict[str, Callable[[], list[str]]] = {"python -S": real, "with site": lambda: []}
    times: dict[str, list[tuple[float, float]]] = {name: [] for name in flags}
    try:
        for _ in range(rounds):
            for name, flag in flags.items():
                kernel_process._site_flag = flag
                before = resource.getrusage(resource.RUSAGE_CHILDREN)
                start = time.perf_counter()
                helper = kernel_process.KernelProcess()
                helper.start(OccupancyGrid.growing(0.05))
                wall = time.perf_counter() - start
                helper.close()
                after = resource.getrusage(resource.RUSAGE_CHILDREN)
                times[name].append((wall, after.ru_utime - before.ru_utime
                                    + after.ru_stime - before.ru_stime))
    finally:
        kernel_process._site_flag = real
    print("helper start until its kernel is loaded, medians:")
    for name, got in times.items():
        print(f"  {name:<10} {median([g[0] for g in got])} s wall, helper CPU "
              f"{median([g[1] for g in got])} s (flag here: {real() or 'none'})")


def fsyncs(rounds: int) -> None:
    from gridmap_cli.atomic import _fsync_all

    sizes = [2_838_000, 420_000, 300, 2_838_000, 5_100_000, 810_000, 1_000]  # intel's files
    times: dict[str, list[float]] = {"one after the other": [], "together": []}
    with tempfile.TemporaryDirectory() as folder:  # /tmp: the same ext4 as /work here
        for r in range(rounds):
            for name in times:
                paths = []
                for i, size in enumerate(sizes):
                    path = Path(folder) / f"{r}.{name[:3]}.{i}"
                    path.write_bytes(os.urandom(size))
                    paths.append(path)
                start = time.perf_counter()
                if name == "together":
                    _fsync_all(paths)
                else:
                    for path in paths:
                        _fsync_all([path])
                times[name].append(time.perf_counter() - start)
    print("fsync of a map's seven files, wall s, medians: " + ", ".join(
        f"{name} {median(got)}" for name, got in times.items()))


def write(rounds: int) -> None:
    from gridmap_cli.mapping.pipeline import build_map

    result = build_map(INTEL, kernel="thread")
    walls, cpus = [], []
    with tempfile.TemporaryDirectory() as folder:
        for i in range(rounds):
            start, cpu = time.perf_counter(), time.process_time()
            result.write(Path(folder) / f"m{i}")
            walls.append(time.perf_counter() - start)
            cpus.append(time.process_time() - cpu)
    print(f"write of intel's map ({result.map.width} x {result.map.height} cells): "
          f"{median(walls)} s wall, {median(cpus)} s CPU (medians)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()
    if not INTEL.exists():
        print(f"{INTEL} is absent: nothing measured")
        return
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    handover(args.rounds)
    helper_start(args.rounds)
    fsyncs(args.rounds)
    write(args.rounds)
    print(f"load average after:  {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
