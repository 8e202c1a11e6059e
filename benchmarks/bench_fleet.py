"""Serial vs parallel builds: a simulated fleet and intel.orig.bag in windows.

Generates the fleet (``sample_logs/make_fleet.py``: 6 robots x 300 s, MCAP) into a temporary
folder, then times, interleaved, ``gridmap build LOGS`` and ``gridmap build LOGS --workers 2``
as fresh processes (cluster start-up and shut-down counted), and reports the ratio and the
agreement of the maps (cells observed in either map in the same free/occupied/unknown
class). Run from the repository root::

    python benchmarks/bench_fleet.py --repeat 3
    python benchmarks/bench_fleet.py --robots 6 --seconds 300 --repeat 3 --workers 2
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=6)
    parser.add_argument("--seconds", type=float, default=300.0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        sys.path.insert(0, str(ROOT / "sample_logs"))
        import make_fleet

        fleet = make_fleet.main([str(out / "fleet"), "--robots", str(args.robots),
                                 "--seconds", str(args.seconds)])
        compare(f"fleet ({args.robots} x {args.seconds:g} s MCAP)", fleet, out, args.repeat,
                args.workers)
        if INTEL.is_file():
            compare("intel.orig.bag (in windows)", [INTEL], out, args.repeat, args.workers)


if __name__ == "__main__":
    main()
