"""Serial vs parallel builds: a simulated fleet and intel.orig.bag in windows.

Generates the fleet (``sample_logs/make_fleet.py``: 6 robots x 300 s, MCAP) into a temporary
folder, then times, interleaved, ``gridmap build LOGS`` and ``gridmap build LOGS --workers 2``
as fresh processes (cluster start-up and shut-down counted), and reports the ratio and the
agreement of the maps (cells observed in either map in the same free/occupied/unknown
class). Run from the repository root::

    python benchmarks/bench_fleet.py --repeat 3
    python benchmarks/bench_fleet.py --robots 6 --seconds 300 --repeat 3 --workers 2
    python benchmarks/bench_fleet.py --breakdown 6   # decoding vs ray casting, per log

``--breakdown N`` measures, in this process, N rounds on one fleet log each: the CPU time
of a part with the kernel call skipped (decoding, pose resolution, beam classification:
D), the kernel's own CPU time in a serial build (K) and in a part (three planes), and
the best a parallel build on two cores can do against the serial one,
(D + K) / (2 max(D, K)): the serial build decodes on one core while it ray-casts on the
other, two workers do both.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
INTEL = ROOT.parent / "shared" / "real_logs" / "ros1_bags" / "intel.orig.bag"


def build(logs: list[Path], prefix: Path, extra: list[str]) -> float:
    """Wall time of one ``gridmap build`` in a fresh process."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "gridmap_cli", "build", *map(str, logs), "-q",
                    "-o", str(prefix), *extra], check=True, env=env, cwd=ROOT)
    return time.perf_counter() - start


def agreement(a: Path, b: Path) -> float:
    def classes(path: Path) -> np.ndarray:
        g = np.load(path)
        return np.where(g < 0, -1, np.where(g >= 65, 1, np.where(g <= 25, 0, 2)))

    ca, cb = classes(a), classes(b)
    if ca.shape != cb.shape:
        return float("nan")
    seen = (ca >= 0) | (cb >= 0)
    return float((ca == cb)[seen].mean())


def compare(name: str, logs: list[Path], out: Path, repeat: int, workers: int) -> None:
    serial, parallel = [], []
    for _ in range(repeat):  # interleaved: the machine's load moves both alike
        serial.append(build(logs, out / "serial", []))
        parallel.append(build(logs, out / "parallel", ["--workers", str(workers)]))
    ratios = sorted(p / s for p, s in zip(parallel, serial, strict=True))
    print(f"{name}: serial {min(serial):.2f}-{max(serial):.2f} s, --workers {workers} "
          f"{min(parallel):.2f}-{max(parallel):.2f} s, ratio {ratios[0]:.2f}-{ratios[-1]:.2f}x "
          f"(best-of {min(parallel) / min(serial):.2f}x); agreement "
          f"{100 * agreement(out / 'serial.npy', out / 'parallel.npy'):.3f} %")


def breakdown(fleet: list[Path], rounds: int) -> None:
    """Decoding against ray casting per log (see the module docstring)."""
    os.environ["GRIDMAP_KERNEL"] = "thread"
    from gridmap_cli.core import raycast
    from gridmap_cli.mapping.parts import BuildJob, Part, run_part
    from gridmap_cli.mapping.pipeline import build_map

    kernel = raycast.insert_beams_stacked
    spent = [0.0]

    def timed(*args):
        start = time.thread_time()
        result = kernel(*args)
        spent[0] += time.thread_time() - start
        return result

    def skipped(planes, mark, scan_id, sensors, *args):
        return scan_id + sensors.shape[0], 0, 0

    inline = BuildJob(kernel="inline")
    build_map(fleet[0])  # kernels loaded, readers imported
    run_part(Part(0, fleet[0]), inline)
    for k in range(rounds):
        log = fleet[1 + k % (len(fleet) - 1)]
        raycast.insert_beams_stacked = skipped
        start = time.process_time()
        run_part(Part(0, log), inline)
        decode = time.process_time() - start
        raycast.insert_beams_stacked = timed
        spent[0] = 0.0
        build_map(log)
        one = spent[0]
        spent[0] = 0.0
        run_part(Part(0, log), inline)
        three = spent[0]
        raycast.insert_beams_stacked = kernel
        print(f"{log.name}: D {decode:.2f} s, K {one:.2f} s (three planes {three:.2f} s), "
              f"(D + K) / (2 max(D, K)) = {(decode + one) / (2 * max(decode, one)):.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=6)
    parser.add_argument("--seconds", type=float, default=300.0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--breakdown", type=int, default=0, metavar="N",
                        help="N rounds of decoding vs ray casting per log, instead of the builds")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        sys.path.insert(0, str(ROOT / "sample_logs"))
        import make_fleet

        fleet = make_fleet.main([str(out / "fleet"), "--robots", str(args.robots),
                                 "--seconds", str(args.seconds)])
        if args.breakdown:
            breakdown(fleet, args.breakdown)
            return
        compare(f"fleet ({args.robots} x {args.seconds:g} s MCAP)", fleet, out, args.repeat,
                args.workers)
        if INTEL.is_file():
            compare("intel.orig.bag (in windows)", [INTEL], out, args.repeat, args.workers)


if __name__ == "__main__":
    main()
