"""A build's first pass over a small container log, in fresh processes: open, describe, read.

What a build's main thread spends on a log (any format) before and while the ray-casting
thread loads numba (``bench_fixed_cost.py --stages``: on a small log the two run side by side and
share the GIL, so this CPU adds to the build's wall time): the readers imported and the
log opened (rosbags, mcap and their YAML, sqlite and compression modules imported on the
first open), ``describe()`` (the topics, the peek at the first TF messages and scan) and
the read of the build's topics to records. Each figure is the main thread's CPU seconds
(``time.thread_time``) in a fresh interpreter (numpy imported first, as a build has), the
median of ``--rounds``, checkouts interleaved run after run. Run from the project root::

    git archive main | tar -x -C /tmp/base      # main, as a plain tree
    python benchmarks/bench_log_open.py --checkout main=/tmp/base --checkout this=. \\
        --rounds 7 sample_logs/building_ros2 ../shared/real_logs/ros2_bags/*
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import sys, time
from pathlib import Path
import numpy
start = time.thread_time()
import gridmap_cli
assert gridmap_cli.__file__.startswith(sys.argv[2]), gridmap_cli.__file__
from gridmap_cli.readers.base import ReadOptions
from gridmap_cli.readers.registry import open_log
with open_log(Path(sys.argv[1]), ReadOptions(), None) as reader:
    opened = time.thread_time()
    reader.describe()
    described = time.thread_time()
    for _ in reader.events():
        pass
    read = time.thread_time()
print(opened - start, described - opened, read - described, read - start)
"""
PARTS = ("open", "describe", "read", "total")


def run(log: Path, tree: Path) -> list[float]:
    """The four figures of one fresh process (from /tmp: no checkout on ``sys.path[0]``)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPATH"] = str(tree)
    out = subprocess.run([sys.executable, "-c", CHILD, str(log), str(tree)], env=env,
                         cwd="/tmp", capture_output=True, text=True, check=True).stdout
    return [float(x) for x in out.split()]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("logs", nargs="+", type=Path)
    parser.add_argument("--checkout", action="append", default=[], metavar="NAME=PATH",
                        help="a checkout to measure (repeat; default: this one)")
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()
    trees = dict(c.split("=", 1) for c in args.checkout) or {"this": str(ROOT)}
    trees = {name: Path(path).resolve() for name, path in trees.items()}
    logs = [log.resolve() for log in args.logs]
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    runs: dict[tuple[Path, str], list[list[float]]] = {}
    for _ in range(args.rounds):
        for log in logs:
            for name, tree in trees.items():
                runs.setdefault((log, name), []).append(run(log, tree))
    print(f"load average after:  {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"main-thread CPU seconds, median of {args.rounds} fresh processes: "
          + " / ".join(PARTS))
    print("| log | " + " | ".join(trees) + " |")
    print("|---|" + "---|" * len(trees))
    for log in logs:
        cells = []
        for name in trees:
            columns = zip(*runs[(log, name)], strict=True)
            cells.append(" / ".join(f"{statistics.median(c):.3f}" for c in columns))
        print(f"| {log.name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
