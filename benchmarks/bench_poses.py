"""Pose resolution alone (issue 16): the resolver's CPU on a log's events, read beforehand.

For ``intel.orig.bag`` from ``../shared/real_logs``: the build's events (a TF build: scans
and transforms) are read to a list first, then a fresh resolver of the build's plan poses
them, best of ``--repeat`` (CPU seconds of this process), so the figure holds no reading,
no decompression threads and no ray casting. Then a build's whole pass (open, plan, read,
poses: ``bench_decode.py``'s "read + poses"), best of ``--repeat``: the main thread's CPU
seconds (not the decompression threads') and the wall time. With ``--before TREE``
[``--before TREE``...] each tree is measured in its own fresh process, alternately, round
after round (the machine is shared: compare figures of the same run only). From the root::

    python benchmarks/bench_poses.py --rounds 3 --before /work/main
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
INTEL = ROOT.parent / "shared" / "real_logs" / "ros1_bags" / "intel.orig.bag"


def read_and_pose(path: Path) -> tuple[float, float]:
    """(main thread CPU, wall) of a build's pass over the log: open, plan, read, poses.

    ``bench_decode.py``'s "read + poses"; the main thread's CPU (``time.thread_time``)
    leaves out the decompression threads' and is what a loaded machine inflates least.
    """
    from gridmap_cli.mapping.pipeline import posed_scans
    from gridmap_cli.mapping.planning import plan_log
    from gridmap_cli.mapping.settings import BuildStats, PoseSettings
    from gridmap_cli.readers.base import ReadOptions
    from gridmap_cli.readers.registry import open_log

    cpu, wall = time.thread_time(), time.perf_counter()
    options = ReadOptions()
    with open_log(path, options) as reader:
        for _ in posed_scans(reader, plan_log(reader, PoseSettings(), options), BuildStats()):
            pass
    return time.thread_time() - cpu, time.perf_counter() - wall


def measure(path: Path, repeat: int) -> tuple[float, float, int, float, float]:
    """(read CPU, best resolver CPU, posed scans, best read + poses main thread CPU and
    wall) of one log, in this process."""
    from gridmap_cli.mapping.planning import plan_log
    from gridmap_cli.mapping.settings import PoseSettings
    from gridmap_cli.readers.base import ReadOptions
    from gridmap_cli.readers.registry import open_log

    options = ReadOptions()
    with open_log(path, options) as reader:
        plan = plan_log(reader, PoseSettings(), options)
        cpu = time.process_time()
        events = list(reader.events(plan.read))
        read = time.process_time() - cpu
    best, posed = float("inf"), 0
    for _ in range(repeat):
        resolver = plan.resolver()
        cpu = time.process_time()
        posed = sum(1 for _ in resolver.resolve(events))
        best = min(best, time.process_time() - cpu)
    del events
    passes = [read_and_pose(path) for _ in range(repeat)]
    return read, best, posed, min(p[0] for p in passes), min(p[1] for p in passes)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--repeat", type=int, default=5, help="resolver runs per process")
    parser.add_argument("--before", type=Path, action="append", default=[])
    parser.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if not INTEL.exists():
        print(f"skipped: {INTEL} is absent")
        return
    if args.one:  # a child: this tree, one process
        read, best, posed, pass_cpu, pass_wall = measure(INTEL, args.repeat)
        print(f"{read:.3f} {best:.3f} {posed} {pass_cpu:.3f} {pass_wall:.3f}")
        return
    trees = [ROOT, *args.before]
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    results: dict[Path, list[tuple[float, ...]]] = {tree: [] for tree in trees}
    for _ in range(args.rounds):
        for tree in trees:
            done = subprocess.run(
                [sys.executable, str(Path(__file__).resolve()), "--one", "--repeat",
                 str(args.repeat)],
                env={**os.environ, "PYTHONPATH": str(tree)}, capture_output=True, text=True,
                check=True,
            )
            read, best, posed, pass_cpu, pass_wall = done.stdout.split()
            results[tree].append((float(read), float(best), float(pass_cpu), float(pass_wall)))
    print(f"{INTEL.name}, {posed} scans posed; CPU seconds, best of {args.repeat} per "
          f"process, each of {args.rounds} rounds:")
    for tree, runs in results.items():
        poses = ", ".join(f"{r[1]:.3f}" for r in runs)
        reads = ", ".join(f"{r[0]:.2f}" for r in runs)
        passes = ", ".join(f"{r[2]:.3f}" for r in runs)
        walls = ", ".join(f"{r[3]:.2f}" for r in runs)
        print(f"  {tree}: poses {poses} s (read {reads} s); read + poses, main thread "
              f"{passes} s CPU ({walls} s wall)")
    print(f"load average after:  {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
