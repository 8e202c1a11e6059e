"""Whole-build benchmark: ``gridmap build`` against merely decoding the log.

Measures, each in a fresh subprocess (so peak RSS is the run's own):

* ``decode``: iterating and deserialising the scan and pose messages of a bag with
  rosbags alone (what any Python tool must pay at least);
* ``build``: ``gridmap build`` of the same bag, end to end (read, resolve poses, ray-cast,
  write the map files);

for ``intel.orig.bag`` from ``../shared/real_logs`` (skipped when absent), and ``build``
for every bundled sample log. Reports wall time (best of ``--repeat``) and peak RSS.

Run from the project root::

    python benchmarks/bench_build.py --repeat 3
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT.parent / "shared" / "real_logs"

DECODE = r"""
import sys
from pathlib import Path
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
path = Path(sys.argv[1])
wanted = {"sensor_msgs/msg/LaserScan", "nav_msgs/msg/Odometry", "tf2_msgs/msg/TFMessage"}
n = 0
with AnyReader([path], default_typestore=get_typestore(Stores.ROS1_NOETIC)) as reader:
    conns = [c for c in reader.connections if c.msgtype in wanted]
    for conn, _t, raw in reader.messages(connections=conns):
        reader.deserialize(raw, conn.msgtype)
        n += 1
print(n)
"""


def run(argv: list[str]) -> tuple[float, int]:
    """Run ``argv`` in a subprocess; return (seconds, peak RSS in KiB of that child)."""
    start = time.perf_counter()
    child = subprocess.Popen(argv, stdout=subprocess.DEVNULL)
    _pid, status, usage = os.wait4(child.pid, 0)
    seconds = time.perf_counter() - start
    if status != 0:
        raise SystemExit(f"failed ({status}): {' '.join(argv)}")
    return seconds, usage.ru_maxrss


def best(argv: list[str], repeat: int) -> tuple[float, int]:
    """Best wall time of ``repeat`` runs and the peak RSS seen."""
    times, peaks = [], []
    for _ in range(repeat):
        seconds, peak = run(argv)
        times.append(seconds)
        peaks.append(peak)
    return min(times), max(peaks)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    gridmap = [sys.executable, "-m", "gridmap_cli", "build", "--quiet"]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        # Warm the kernel's compile cache once, so no run pays numba's compilation.
        subprocess.run([*gridmap, str(ROOT / "sample_logs" / "building.csv"), "-o",
                        f"{tmp}/warm"], check=True)
        intel = REAL / "ros1_bags" / "intel.orig.bag"
        if intel.exists():
            dec = best([sys.executable, "-c", DECODE, str(intel)], args.repeat)
            bld = best([*gridmap, str(intel), "-o", f"{tmp}/intel"], args.repeat)
            rows.append(("intel.orig.bag: rosbags decode only", *dec))
            rows.append(("intel.orig.bag: gridmap build", *bld))
            rows.append(("intel.orig.bag: build / decode", bld[0] / dec[0], 0))
        for sample in sorted((ROOT / "sample_logs").iterdir()):
            if sample.name.startswith("building") and sample.suffix != ".py":
                res = best([*gridmap, str(sample), "-o", f"{tmp}/{sample.stem}"], args.repeat)
                rows.append((f"sample {sample.name}: gridmap build", *res))
    width = max(len(r[0]) for r in rows)
    for name, value, peak in rows:
        if "/" in name.split(":")[-1]:
            print(f"{name:<{width}}  {value:6.2f}x")
        else:
            print(f"{name:<{width}}  {value:6.2f} s  peak RSS {peak / 1024:6.1f} MiB")
    print(json.dumps({r[0]: [round(r[1], 4), r[2]] for r in rows}), file=sys.stderr)


if __name__ == "__main__":
    main()
