"""The first build's wait: ``gridmap build sample_logs/building.csv`` with an empty numba cache.

What the README's "the first build compiles the ray-casting kernel" costs a user: wall time
of the whole command (a fresh process: imports, read, compile, ray-cast, write) with an
empty ``NUMBA_CACHE_DIR`` (**cold**, as after installing), then again with that cache
filled (**cached**), ``--repeat`` times each with a new cache. The load average is printed
with the times: on a shared machine the compile time grows with the load.

Run from the project root::

    python benchmarks/bench_first_build.py --repeat 3
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LOG = ROOT / "sample_logs" / "building.csv"


def timed_build(cache: str, out: Path) -> float:
    """Wall seconds of one ``gridmap build`` in a fresh process using the numba ``cache``."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=str(ROOT))
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "gridmap_cli", "build", str(LOG), "-o", str(out),
                    "-q"], env=env, check=True, cwd=ROOT)
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cold, cached = [], []
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as out:
            cold.append(timed_build(cache, Path(out) / "map"))
            cached.append(timed_build(cache, Path(out) / "map"))
    load = " ".join(f"{v:.2f}" for v in os.getloadavg())
    print(f"{os.cpu_count()} CPUs, load average {load}")
    for label, times in (("cold (empty cache)", cold), ("cached", cached)):
        shown = ", ".join(f"{t:.2f}" for t in times)
        print(f"{label:20s} median {statistics.median(times):.2f} s  ({shown})")


if __name__ == "__main__":
    main()
