"""Write ``outward.clf``: a CARMEN log of a long drive outward, whose map grows as it goes.

For the memory of growing maps (issue 16, ``benchmarks/bench_memory.py --growing``):
:func:`simulator.outward_drive`'s straight corridor from world ``(0, 0)`` to 650 m x 600 m,
a scan every 0.25 m (3,540 scans), so a build at 0.05 m grows its grid all the way to
about 13,300 x 12,300 cells (164 M). Nothing is committed; the log is 5 MB::

    python sample_logs/make_outward.py /tmp/outward.clf
    python sample_logs/make_outward.py /tmp/small.clf --extent 60x40

Lines as ``make_carmen_sample.py`` writes them: ``FLASER 181`` (a front laser, -90..+90
degrees, mounted at the robot centre, range 12 m, no return written as 81.91), ranges
with 3 decimals cast exactly from the rounded pose, an ``ODOM`` line before each scan.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from sample_logs.simulator import cast, outward_drive, walls_near  # noqa: E402

N_BEAMS = 181
MAX_RANGE = 12.0
NO_RETURN = "81.91"


def carmen_lines(extent_m: tuple[float, float], step_m: float) -> list[str]:
    """The log's lines (deterministic)."""
    walls, poses = outward_drive(extent_m, step_m)
    angles = np.deg2rad(-90.0 + np.arange(N_BEAMS, dtype=np.float64))
    lines = [
        "# CARMEN Logfile",
        "# simulated outward drive of gridmap's sample_logs (make_outward.py)",
        "PARAM robot_frontlaser_offset 0.0 sim 0.000000",
        f"PARAM robot_front_laser_max {MAX_RANGE} sim 0.000000",
    ]
    t0 = poses[0][0]
    for t, x, y, yaw in poses:
        rx, ry, ryaw = (float(f"{v:.6f}") for v in (x, y, yaw))
        ranges = cast(rx, ry, ryaw, angles, MAX_RANGE, walls_near(walls, rx, ry, MAX_RANGE))
        stamp = f"{t:.6f} sim {t - t0:.6f}"
        pose = f"{rx:.6f} {ry:.6f} {ryaw:.6f}"
        readings = " ".join(NO_RETURN if np.isinf(r) else f"{r:.3f}" for r in ranges)
        lines.append(f"ODOM {pose} 0.000000 0.000000 0.000000 {stamp}")
        lines.append(f"FLASER {N_BEAMS} {readings} {pose} {pose} {stamp}")
    return lines


def main(argv: list[str] | None = None) -> int:
    """Write the log to the path given."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="the .clf file to write")
    parser.add_argument("--extent", default="650x600", help="where the drive ends, XxY m")
    parser.add_argument("--step", type=float, default=0.25, help="metres between scans")
    args = parser.parse_args(argv)
    ex, ey = (float(v) for v in args.extent.split("x"))
    text = "\n".join(carmen_lines((ex, ey), args.step)) + "\n"
    args.out.write_bytes(text.encode("ascii"))
    print(f"wrote {args.out} ({args.out.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
