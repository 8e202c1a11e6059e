"""Write ``building.clf``, a small CARMEN log of the simulated building.

    python sample_logs/make_carmen_sample.py            # into sample_logs/
    python sample_logs/make_carmen_sample.py --out DIR  # elsewhere (tests compare the bytes)

Content (deterministic: running it again gives a byte-identical file):

- comment and ``PARAM`` lines as CARMEN's logger writes them (``robot_frontlaser_offset
  0.1``, ``robot_front_laser_max 8.0``);
- 120 ``FLASER 181`` lines: a front laser (180 degree field of view, -90..+90 degrees in
  1 degree steps, CARMEN's convention for 181 beams, which the ROS convention agrees with)
  mounted 0.1 m ahead of the robot centre. The first pose of each line is the laser pose,
  the second the robot (odometry) pose; ranges in metres with 3 decimals, cast from the
  rounded laser pose; no return (nothing within the 8 m range, or the open exterior door)
  written as 81.91, as SICK lasers report it;
- an ``ODOM`` line (robot pose, velocities 0) before each scan;
- timestamps ``ipc_ts`` = the simulator's ``t`` (1700000000 + 0.25 i s), host ``sim``,
  ``logger_ts`` = seconds since the first scan.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from sample_logs.simulator import cast, trajectory  # noqa: E402

HERE = Path(__file__).resolve().parent
N_SCANS = 120
N_BEAMS = 181
MAX_RANGE = 8.0
NO_RETURN = "81.91"
LASER_OFFSET = 0.1  # metres ahead of the robot centre


def _f(value: float, digits: int) -> str:
    text = f"{value:.{digits}f}"
    if text.lstrip("-").strip("0.") == "":
        text = text.lstrip("-")
    return text


def carmen_text() -> str:
    """Return the whole log as text."""
    angles = np.deg2rad(-90.0 + np.arange(N_BEAMS, dtype=np.float64))
    lines = [
        "# CARMEN Logfile",
        "# file format is one message per line",
        "# message_name [message contents] ipc_timestamp ipc_hostname logger_timestamp",
        "# message formats defined: PARAM SYNC ODOM FLASER RLASER",
        "# simulated building of gridmap's sample_logs (make_carmen_sample.py)",
        f"PARAM robot_frontlaser_offset {LASER_OFFSET} sim 0.000000",
        "PARAM robot_rearlaser_offset 0.0 sim 0.000000",
        f"PARAM robot_front_laser_max {MAX_RANGE} sim 0.000000",
    ]
    poses = trajectory(N_SCANS)
    t0 = poses[0][0]
    for t, x, y, yaw in poses:
        rx, ry, ryaw = (float(_f(v, 6)) for v in (x, y, yaw))
        lx = float(_f(rx + LASER_OFFSET * math.cos(ryaw), 6))
        ly = float(_f(ry + LASER_OFFSET * math.sin(ryaw), 6))
        ranges = cast(lx, ly, ryaw, angles, MAX_RANGE)
        stamp = f"{t:.6f} sim {t - t0:.6f}"
        robot = f"{_f(rx, 6)} {_f(ry, 6)} {_f(ryaw, 6)}"
        laser = f"{_f(lx, 6)} {_f(ly, 6)} {_f(ryaw, 6)}"
        lines.append(f"ODOM {robot} 0.000000 0.000000 0.000000 {stamp}")
        readings = " ".join(NO_RETURN if math.isinf(r) else _f(float(r), 3) for r in ranges)
        lines.append(f"FLASER {N_BEAMS} {readings} {laser} {robot} {stamp}")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=HERE, help="output folder")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "building.clf"
    path.write_bytes(carmen_text().encode("ascii"))
    print(f"wrote {path} ({path.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
