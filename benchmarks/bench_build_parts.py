"""Parts of a build's start and tail (issue 16): each measured alone, alternated, medians.

For ``intel.orig.bag`` from ``../shared/real_logs`` (skipped when absent) and this checkout:

* **handover**: pickling a build's batches for the helper process and unpickling them
  there, as N ranges arrays a batch or stacked into one (``insertion.stacked``), CPU s;
* **helper start**: ``KernelProcess()`` until its kernel is loaded (``start()`` returned),
  with and without ``python -S``: wall, and the helper's CPU;
* **fsync**: the seven temporaries of a map (intel's sizes) fsync'ed one after the other,
  or together on threads (``atomic._fsync_all``), wall;
* **write**: ``BuildResult.write`` of intel's map (after one build in this process), wall
  and CPU of this process (its writer threads included);
* **helper imports**: in a fresh ``python -S`` process each round, as the helper starts:
  ``numpy``, ``numba``, the kernel module, then ``raycast.warm_up`` (numba's registries and
  the cached code), CPU s each;
* **read layers**: the main thread's CPU (``time.thread_time``: not the decompression
  threads') of ``ros1_chunks.bag1_messages`` alone (record bytes), the container's
  ``messages`` (with their streams), the reader's ``events`` (records) and a build's pass
  (open, plan, read, poses) over intel;
* **build process**: ``build_map`` of intel in this process, the ray casting in a helper
  process: CPU of the main thread and of the whole process (its bz2 threads and the
  worker thread that feeds the helper), the helper's not counted.

Run from the project root (``--parts`` picks some)::

    python benchmarks/bench_build_parts.py --rounds 7
    python benchmarks/bench_build_parts.py --rounds 5 --parts helper-imports read-layers \
        build-process
"""

from __future__ import annotations

import argparse
import os
import pickle
import resource
import statistics
import subprocess
import sys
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


_HELPER_IMPORTS = """
import time
t0 = time.process_time()
import numpy
t1 = time.process_time()
import numba
t2 = time.process_time()
from gridmap_cli.core import raycast
t3 = time.process_time()
raycast.warm_up(1)
t4 = time.process_time()
print(t1 - t0, t2 - t1, t3 - t2, t4 - t3)
"""


def helper_imports(rounds: int) -> None:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *sys.path[1:]])  # -S: no site
    runs = []
    for _ in range(rounds):
        done = subprocess.run([sys.executable, "-S", "-c", _HELPER_IMPORTS], env=env,
                              check=True, capture_output=True, text=True)
        runs.append([float(x) for x in done.stdout.split()])
    names = ["numpy", "numba", "kernel module", "warm_up"]
    print("the helper's start in a fresh python -S, CPU s, medians: " + ", ".join(
        f"{name} {median([r[i] for r in runs])}" for i, name in enumerate(names))
        + f"; total {median([sum(r) for r in runs])}")


def read_layers(rounds: int) -> None:
    from bench_poses import read_and_pose

    from gridmap_cli.readers.base import ReadOptions, ReadPlan
    from gridmap_cli.readers.ros1_chunks import bag1_messages
    from gridmap_cli.readers.rosbag_log import Rosbag1Reader

    def layers() -> dict[str, float]:
        got = {}
        with Rosbag1Reader(INTEL, ReadOptions()) as reader:
            plan = ReadPlan(pose_source="tf")
            reader.events(plan)  # the plan set: its topics
            topics = set(reader._plan().all_topics)
            container = reader._opened()
            ids = [c.id for c in container.reader.connections if c.topic in topics]
            for name, work in (("bag1_messages", lambda: bag1_messages(container.reader, ids)),
                               ("messages", lambda: container.messages(topics, None)),
                               ("events", lambda: reader.events(plan))):
                cpu = time.thread_time()
                for _ in work():
                    pass
                got[name] = time.thread_time() - cpu
        got["open, plan, read, poses"] = read_and_pose(INTEL)[0]
        return got

    runs = [layers() for _ in range(rounds)]
    print("the read's layers on intel, main thread CPU s, best of "
          f"{rounds}: " + ", ".join(f"{name} {min(r[name] for r in runs):.3f}"
                                   for name in runs[0]))


def build_process(rounds: int) -> None:
    from gridmap_cli.mapping.kernel_process import start_helper
    from gridmap_cli.mapping.pipeline import build_map

    main_cpu, process_cpu = [], []
    for _ in range(rounds):
        helper = start_helper()
        assert helper is not None, "no helper process could start"
        thread, process = time.thread_time(), time.process_time()
        build_map(INTEL, kernel=helper)
        main_cpu.append(time.thread_time() - thread)
        process_cpu.append(time.process_time() - process)
    print(f"build_map of intel, kernel in a helper: main thread {median(main_cpu)} s, "
          f"whole process {median(process_cpu)} s CPU (medians; best "
          f"{min(main_cpu):.3f} / {min(process_cpu):.3f})")


PARTS: dict[str, Callable[[int], None]] = {
    "handover": handover, "helper-start": helper_start, "fsync": fsyncs, "write": write,
    "helper-imports": helper_imports, "read-layers": read_layers,
    "build-process": build_process,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--parts", nargs="+", choices=list(PARTS), default=list(PARTS))
    args = parser.parse_args()
    if not INTEL.exists():
        print(f"{INTEL} is absent: nothing measured")
        return
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for name in args.parts:
        PARTS[name](args.rounds)
    print(f"load average after:  {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
