"""Decoding against the decompression floor (issue 16): ROS 1 (and, from decmcap, MCAP).

For ``intel.orig.bag`` from ``../shared/real_logs`` (skipped when absent), measured in one
run, interleaved (round after round of every figure), best of ``--repeat``:

* **floor**: bz2-decompressing every chunk of the bag, one thread, in this process (the
  compressed bytes read beforehand);
* **rosbags raw**: rosbags' ``Reader.messages()`` over every connection, no deserialising;
* **gridmap read**: ``Rosbag1Reader.events()`` of the build's topics (a TF build: scans
  and transforms), to records, in this process (imports already loaded);
* **read + poses**: the same read with each scan's pose resolved (the TF buffer), as a
  build's pass over the log, in this process, without ray casting;
* **build**: ``python -m gridmap_cli build intel.orig.bag`` in a fresh process, as a user
  runs it (wall, and CPU seconds of the process tree: user + system of it and its helper);

then the goal's ratio, build / floor (wall), and the same with CPU seconds. The machine is
shared: the load average is printed before and after. ``--timeline`` prints then the
timeline of one more build of intel.orig.bag (``build_timeline.py``: when the helper is
ready, the first and the last batch cast, the map written). Run from the project root::

    python benchmarks/bench_decode.py --repeat 5 [--before /work/main] [--timeline]
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
INTEL = ROOT.parent / "shared" / "real_logs" / "ros1_bags" / "intel.orig.bag"

Figure = tuple[float, float]
"""(wall seconds, CPU seconds)."""


def timed(work: Callable[[], object]) -> Figure:
    """Wall and CPU seconds (every thread of this process) of ``work()``."""
    wall, cpu = time.perf_counter(), time.process_time()
    work()
    return time.perf_counter() - wall, time.process_time() - cpu


def chunk_bytes(path: Path) -> list[tuple[Callable[[bytes], bytes], bytes]]:
    """Each chunk's decompressor and compressed bytes, read from the file."""
    from rosbags.rosbag1 import Reader

    with Reader(path) as reader, path.open("rb") as stream:
        out = []
        for chunk in reader.chunks.values():
            stream.seek(chunk.datapos)
            out.append((chunk.decompressor, stream.read(chunk.datasize)))
        return out


def floor(chunks: list[tuple[Callable[[bytes], bytes], bytes]]) -> Figure:
    """Decompress every chunk in one thread."""
    return timed(lambda: [decompress(data) for decompress, data in chunks])


def rosbags_raw(path: Path) -> Figure:
    """rosbags' raw message iteration, every connection."""
    from rosbags.rosbag1 import Reader

    def work() -> None:
        with Reader(path) as reader:
            for _ in reader.messages():
                pass

    return timed(work)


def gridmap_read(path: Path) -> Figure:
    """gridmap's read of a TF build's topics, to records."""
    from gridmap_cli.readers.base import ReadPlan
    from gridmap_cli.readers.rosbag_log import Rosbag1Reader

    def work() -> None:
        with Rosbag1Reader(path) as reader:
            for _ in reader.events(ReadPlan(pose_source="tf")):
                pass

    return timed(work)


def gridmap_posed(path: Path) -> Figure:
    """gridmap's read with the poses resolved (TF buffer), as a build's pass: no ray casting."""
    from gridmap_cli.mapping.pipeline import posed_scans
    from gridmap_cli.mapping.planning import plan_log
    from gridmap_cli.mapping.settings import BuildStats, PoseSettings
    from gridmap_cli.readers.base import ReadOptions
    from gridmap_cli.readers.registry import open_log

    def work() -> None:
        options = ReadOptions()
        with open_log(path, options) as reader:
            for _ in posed_scans(reader, plan_log(reader, PoseSettings(), options),
                                 BuildStats()):
                pass

    return timed(work)


def build(path: Path, out: str, code: Path | None = None) -> Figure:
    """``gridmap build`` in a fresh process: wall, and CPU of its process tree.

    ``code``: the project tree to run (its ``gridmap_cli`` first on PYTHONPATH), else this one.
    ``PYTHONDONTWRITEBYTECODE`` is dropped, as in ``bench_fixed_cost.py``: the warm-up build
    writes the tree's ``.pyc`` files, as an installed package has them (a tree without them
    compiles some 65 modules in each of the build's two processes, about 0.15 s of CPU each).
    """
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPATH"] = str(code or ROOT)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "gridmap_cli", "build", "--quiet", str(path),
                    "-o", out], check=True, env=env)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def ros1_figures(repeat: int, before: Path | None = None) -> dict[str, Figure]:
    """Best (wall, CPU) of each ROS 1 figure over ``repeat`` interleaved rounds.

    ``before``: another project tree (say, main's) whose build is measured in the same rounds.
    """
    chunks = chunk_bytes(INTEL)
    runs: dict[str, list[Figure]] = {"floor": [], "rosbags raw": [], "gridmap read": [],
                                     "read + poses": [], "build": []}
    if before is not None:
        runs["build (before)"] = []
    with tempfile.TemporaryDirectory() as tmp:
        build(INTEL, f"{tmp}/warm")  # the kernel's compile cache filled, files cached
        if before is not None:
            build(INTEL, f"{tmp}/warm", before)
        for _ in range(repeat):
            runs["floor"].append(floor(chunks))
            runs["rosbags raw"].append(rosbags_raw(INTEL))
            runs["gridmap read"].append(gridmap_read(INTEL))
            runs["read + poses"].append(gridmap_posed(INTEL))
            runs["build"].append(build(INTEL, f"{tmp}/intel"))
            if before is not None:
                runs["build (before)"].append(build(INTEL, f"{tmp}/before", before))
    return {name: (min(r[0] for r in got), min(r[1] for r in got)) for name, got in runs.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--before", type=Path, default=None,
                        help="another project tree (e.g. /work/main) whose build is measured "
                             "in the same rounds")
    parser.add_argument("--timeline", action="store_true",
                        help="then print the timeline of one more build (build_timeline.py)")
    args = parser.parse_args()
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if INTEL.exists():
        figures = ros1_figures(args.repeat, args.before)
        print(f"{INTEL.name}, best of {args.repeat} interleaved rounds:")
        for name, (wall, cpu) in figures.items():
            print(f"  {name:<14} {wall:6.2f} s wall  {cpu:6.2f} s CPU")
        (fw, fc), (bw, bc) = figures["floor"], figures["build"]
        print(f"  build / floor  {bw / fw:6.2f}x wall  {bc / fc:6.2f}x CPU   (goal: 2x)")
        if "build (before)" in figures:
            ow, oc = figures["build (before)"]
            print(f"  before / floor {ow / fw:6.2f}x wall  {oc / fc:6.2f}x CPU")
    else:
        print(f"{INTEL} is absent: nothing measured")
    print(f"load average after:  {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if args.timeline and INTEL.exists():
        from build_timeline import run

        with tempfile.TemporaryDirectory() as tmp:
            print(f"timeline of one build of {INTEL.name}:")
            print(run([str(INTEL), "-o", f"{tmp}/intel", "-q"]), end="")


if __name__ == "__main__":
    main()
