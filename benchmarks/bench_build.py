"""Whole-build benchmark: ``gridmap build`` against merely decoding the log.

Measures, for ``intel.orig.bag`` from ``../shared/real_logs`` (skipped when absent):

* **cold**, each run a fresh process, as a user runs it (best of ``--repeat``, with peak
  RSS): ``decode`` = a Python process that iterates and deserialises the bag's scan and
  pose messages (LaserScan, Odometry, TFMessage) with rosbags' AnyReader; ``build`` =
  ``python -m gridmap_cli build`` of the same bag, end to end (read, resolve poses,
  ray-cast, write the map files). The build ray-casts in a helper process; its peak RSS
  is the larger of the two processes', and one more run reports each;
* **warm**, in this process after one warm-up run (imports and the kernel's compiled code
  loaded): the same decode loop against ``gridmap_cli.mapping.pipeline.build_map`` (no files
  written): what a longer log costs per second of decoding;

and ``build`` (cold) for every bundled sample log.

Run from the project root::

    python benchmarks/bench_build.py --repeat 5
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
INTEL = ROOT.parent / "shared" / "real_logs" / "ros1_bags" / "intel.orig.bag"
WANTED = ("sensor_msgs/msg/LaserScan", "nav_msgs/msg/Odometry", "tf2_msgs/msg/TFMessage")

DECODE = r"""
import sys
from pathlib import Path
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
wanted = {"sensor_msgs/msg/LaserScan", "nav_msgs/msg/Odometry", "tf2_msgs/msg/TFMessage"}
with AnyReader([Path(sys.argv[1])], default_typestore=get_typestore(Stores.ROS1_NOETIC)) as r:
    conns = [c for c in r.connections if c.msgtype in wanted]
    for conn, _t, raw in r.messages(connections=conns):
        r.deserialize(raw, conn.msgtype)
"""


# ``gridmap build ARGS`` in this interpreter, then the peak RSS (KiB) of the build's own
# process and of its children (the ray-casting helper, when it ran one), on stdout.
SPLIT_RSS = r"""
import resource, sys
from gridmap_cli.cli.main import cli
cli.main(sys.argv[1:], prog_name="gridmap", standalone_mode=False)
own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
helper = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
print(own, helper)
"""


def split_rss(args: list[str]) -> tuple[int, int]:
    """Peak RSS in KiB of a build's own process and of its helper process (0: none)."""
    out = subprocess.run([sys.executable, "-c", SPLIT_RSS, *args], check=True,
                         capture_output=True, text=True).stdout.split()
    return int(out[-2]), int(out[-1])


def run(argv: list[str]) -> tuple[float, int]:
    """Run ``argv`` in a subprocess; return (seconds, peak RSS in KiB of that child)."""
    start = time.perf_counter()
    child = subprocess.Popen(argv, stdout=subprocess.DEVNULL)
    _pid, status, usage = os.wait4(child.pid, 0)
    seconds = time.perf_counter() - start
    if status != 0:
        raise SystemExit(f"failed ({status}): {' '.join(argv)}")
    return seconds, usage.ru_maxrss


def best_cold(argv: list[str], repeat: int) -> tuple[float, int]:
    """Best wall time of ``repeat`` fresh processes, and the largest peak RSS seen."""
    runs = [run(argv) for _ in range(repeat)]
    return min(r[0] for r in runs), max(r[1] for r in runs)


def best_warm(work: Callable[[], object], repeat: int) -> float:
    """Best wall time of ``repeat`` calls in this process, after one warm-up call."""
    work()
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        work()
        times.append(time.perf_counter() - start)
    return min(times)


def decode_in_process(path: Path) -> int:
    """The decode loop of DECODE, in this process; returns the messages decoded."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    count = 0
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS1_NOETIC)) as reader:
        conns = [c for c in reader.connections if c.msgtype in WANTED]
        for conn, _t, raw in reader.messages(connections=conns):
            reader.deserialize(raw, conn.msgtype)
            count += 1
    return count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    gridmap = [sys.executable, "-m", "gridmap_cli", "build", "--quiet"]
    with tempfile.TemporaryDirectory() as tmp:
        # Fill the kernel's compile cache once, so no run pays numba's compilation.
        run([*gridmap, str(ROOT / "sample_logs" / "building.csv"), "-o", f"{tmp}/warm"])
        # Cold runs first: a child forked from a process that has loaded numba would
        # report the parent's memory as its own peak RSS.
        samples = [
            (sample.name, best_cold([*gridmap, str(sample), "-o", f"{tmp}/s"], args.repeat))
            for sample in sorted((ROOT / "sample_logs").iterdir())
            if sample.name.startswith("building") or sample.name == "seed_robot.json"
        ]
        if INTEL.exists():
            dec, dec_rss = best_cold([sys.executable, "-c", DECODE, str(INTEL)], args.repeat)
            bld, bld_rss = best_cold([*gridmap, str(INTEL), "-o", f"{tmp}/intel"], args.repeat)
            own_rss, helper_rss = split_rss(["build", "--quiet", str(INTEL), "-o", f"{tmp}/m"])
            from gridmap_cli.mapping.pipeline import build_map

            warm_dec = best_warm(lambda: decode_in_process(INTEL), args.repeat)
            warm_bld = best_warm(lambda: build_map([INTEL]), args.repeat)
            print(f"{INTEL.name} ({decode_in_process(INTEL)} scan and pose messages)")
            print(f"  cold  rosbags decode only  {dec:6.2f} s   peak RSS {dec_rss / 1024:6.1f} MiB")
            print(f"  cold  gridmap build        {bld:6.2f} s   peak RSS {bld_rss / 1024:6.1f} MiB")
            print(f"  cold  build / decode       {bld / dec:6.2f}x")
            print(f"  cold  build peak RSS: its own process {own_rss / 1024:.1f} MiB, "
                  f"its ray-casting helper {helper_rss / 1024:.1f} MiB")
            print(f"  warm  rosbags decode only  {warm_dec:6.2f} s")
            print(f"  warm  build_map            {warm_bld:6.2f} s")
            print(f"  warm  build / decode       {warm_bld / warm_dec:6.2f}x")
        print("bundled samples, cold gridmap build:")
        for name, (secs, rss) in samples:
            print(f"  {name:<18} {secs:6.2f} s   peak RSS {rss / 1024:6.1f} MiB")

if __name__ == "__main__":
    main()
