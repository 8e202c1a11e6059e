"""Benchmark pose correction on the five raw Freiburg benchmark bags (issue 13).

Reads each bag through gridmap's own readers and pose resolution (the same
``open_log`` -> ``plan_log`` -> ``resolver.resolve`` chain as ``gridmap build``), runs
:func:`gridmap_cli.slam.correct_trajectory` and scores the trajectory against the Freiburg
relations (Kümmerle et al. 2009): for each relation ``t1 t2 x y z roll pitch yaw``, the
trajectory is interpolated at both stamps, the relative pose is compared with the
relation's, and the mean ± std of the translational and absolute rotational differences
are reported in the frame the log's relations are in (``RELATIONS_FRAME``), and in the
other one where the laser sits away from the base. The frame is the data's, measured with
two estimators that share nothing (the raw odometry and the corrected trajectory): the
fr079 relations fit the laser (4 cm ahead of the base) better at every span, the
fr-clinic relations (its log is ROBOTLASER1, which carries the robot's pose beside the
laser's) the base; intel, aces and mit-csail mount the laser at the base (one frame).

    python benchmarks/bench_correct.py                # all five, corrected and raw odometry
    python benchmarks/bench_correct.py intel aces     # some of them
    python benchmarks/bench_correct.py --raw-only     # only the odometry (checks the metric)
    python benchmarks/bench_correct.py intel --write /tmp/traj   # and keep the trajectory
    python benchmarks/bench_correct.py intel --set sigma=0.03    # a variation of a default
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from gridmap_cli.slam.settings import CorrectionSettings

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT.parent / "shared" / "real_logs"

#: log name -> (bag file, relations file)
LOGS = {
    "intel": ("intel.orig.bag", "intel.relations"),
    "aces": ("aces.orig.bag", "aces.relations"),
    "fr079": ("fr079.orig.bag", "fr079.relations"),
    "mit-csail": ("mit-csail.orig.bag", "mit-csail.relations"),
    "fr-clinic": ("fr-clinic_robotlaser.orig.bag", "fr-clinic.relations"),
}

#: the frame each log's relations are in (measured, see the module docstring)
RELATIONS_FRAME = {"fr079": "laser", "fr-clinic": "base"}

#: Hess et al. 2016, Table II: Cartographer trans mean, std (m), rot mean, std (deg), wall (s)
PUBLISHED = {
    "intel": (0.0229, 0.0239, 0.453, 1.335, 179),
    "aces": (0.0375, 0.0426, 0.373, 0.469, 41),
    "fr079": (0.0452, 0.0354, 0.538, 0.718, 62),
    "mit-csail": (0.0319, 0.0363, 0.369, 0.365, 35),
    "fr-clinic": (0.1078, 0.1943, 0.747, 2.047, 10),
}

#: gridmap's raw-odometry replay as issue 13 quotes it (trans mean, std; rot mean, std)
TODAY = {
    "intel": (7.378, 14.345, 39.32, 53.69),
    "aces": (0.549, 2.681, 2.22, 6.17),
    "fr079": (6.504, 13.664, 30.25, 45.54),
    "mit-csail": (1.681, 5.292, 5.07, 8.24),
    "fr-clinic": (0.611, 2.522, 0.64, 2.15),
}


def posed_scans(path: Path) -> Iterator:
    """The bag's scans with their resolved poses, exactly as ``gridmap build`` gets them."""
    from gridmap_cli.mapping.pipeline import posed_scans as log_pass
    from gridmap_cli.mapping.planning import plan_log
    from gridmap_cli.mapping.settings import BuildStats, PoseSettings
    from gridmap_cli.readers.base import ReadOptions
    from gridmap_cli.readers.registry import open_log

    options = ReadOptions()
    with open_log(path, options, None) as reader:
        yield from log_pass(reader, plan_log(reader, PoseSettings(), options), BuildStats())


def read_relations(path: Path) -> np.ndarray:
    """``(n, 4)`` rows ``t1 t2 dx dy dyaw`` ... as float64: t1, t2 (s), x, y, yaw."""
    rows = []
    for line in path.read_text().splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        f = line.split()
        rows.append((float(f[0]), float(f[1]), float(f[2]), float(f[3]), float(f[7])))
    return np.asarray(rows, dtype=np.float64)


def interpolate(stamps_s: np.ndarray, x: np.ndarray, y: np.ndarray, yaw: np.ndarray,
                t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The trajectory at times ``t``: linear in position, shortest-arc in yaw (clamped ends)."""
    i = np.clip(np.searchsorted(stamps_s, t), 1, len(stamps_s) - 1)
    t0, t1 = stamps_s[i - 1], stamps_s[i]
    w = np.clip((t - t0) / np.maximum(t1 - t0, 1e-12), 0.0, 1.0)
    dyaw = np.angle(np.exp(1j * (yaw[i] - yaw[i - 1])))
    return (x[i - 1] + w * (x[i] - x[i - 1]), y[i - 1] + w * (y[i] - y[i - 1]),
            yaw[i - 1] + w * dyaw)


def relation_errors(stamps_s: np.ndarray, x: np.ndarray, y: np.ndarray, yaw: np.ndarray,
                    relations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translational (m) and absolute rotational (deg) error of each relation.

    The estimate's relative pose ``d = p1^-1 p2`` is compared with the relation's ``r``
    by ``e = r^-1 d`` (Cartographer's ``cartographer_compute_relations_metrics``):
    ``|e.t|`` and ``|e.yaw|``.
    """
    x1, y1, a1 = interpolate(stamps_s, x, y, yaw, relations[:, 0])
    x2, y2, a2 = interpolate(stamps_s, x, y, yaw, relations[:, 1])
    c, s = np.cos(a1), np.sin(a1)
    dx, dy = c * (x2 - x1) + s * (y2 - y1), -s * (x2 - x1) + c * (y2 - y1)
    da = a2 - a1
    rx, ry, ra = relations[:, 2], relations[:, 3], relations[:, 4]
    c, s = np.cos(ra), np.sin(ra)
    ex, ey = c * (dx - rx) + s * (dy - ry), -s * (dx - rx) + c * (dy - ry)
    ea = np.angle(np.exp(1j * (da - ra)))
    return np.hypot(ex, ey), np.degrees(np.abs(ea))


def laser_frame(x, y, yaw, mount) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The base trajectory moved to the sensor: ``base ∘ mount``."""
    mx, my, myaw = mount
    c, s = np.cos(yaw), np.sin(yaw)
    return x + c * mx - s * my, y + s * mx + c * my, yaw + myaw


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("logs", nargs="*", default=list(LOGS))
    parser.add_argument("--raw-only", action="store_true", help="score only the odometry")
    parser.add_argument("--write", type=Path, metavar="DIR",
                        help="write DIR/NAME.trajectory.csv (for gridmap build --trajectory)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="override a CorrectionSettings default (repeatable)")
    args = parser.parse_args()
    overrides = {}
    for item in args.set:
        key, _, value = item.partition("=")
        overrides[key] = type(getattr(CorrectionSettings(), key))(float(value))
    if not REAL.is_dir():
        print(f"{REAL} is absent", file=sys.stderr)
        return 1
    rows = []
    for name in args.logs:
        bag, rel = LOGS[name]
        relations = read_relations(REAL / "relations" / rel)
        started = time.perf_counter()
        cpu0 = time.process_time()
        odometry = []
        mount = (0.0, 0.0, 0.0)
        result = None
        if args.raw_only:
            for scan in posed_scans(REAL / "ros1_bags" / bag):
                odometry.append((scan.scan.stamp_ns, scan.base_pose.x, scan.base_pose.y,
                                 scan.base_pose.yaw))
                m = scan.base_pose.inverse().compose(scan.sensor_pose)
                mount = (m.x, m.y, m.yaw)
        else:
            from gridmap_cli.slam import correct_trajectory

            def tap(scans, odometry=odometry):
                nonlocal mount
                for scan in scans:
                    odometry.append((scan.scan.stamp_ns, scan.base_pose.x, scan.base_pose.y,
                                     scan.base_pose.yaw))
                    m = scan.base_pose.inverse().compose(scan.sensor_pose)
                    mount = (m.x, m.y, m.yaw)
                    yield scan

            result = correct_trajectory(tap(posed_scans(REAL / "ros1_bags" / bag)),
                                        settings=CorrectionSettings(**overrides))
        wall = time.perf_counter() - started
        cpu = time.process_time() - cpu0
        odo = np.asarray(odometry, dtype=np.float64)
        stamps = odo[:, 0] / 1e9
        variants = [("odometry", odo[:, 1], odo[:, 2], odo[:, 3])]
        if result is not None:
            p = result.poses
            variants.append(("corrected", p.x, p.y, p.yaw))
            if args.write is not None:
                from gridmap_cli.core.records import Pose2D
                from gridmap_cli.trajectories import write_trajectory_csv

                args.write.mkdir(parents=True, exist_ok=True)
                poses = zip(p.stamp_ns, p.x, p.y, p.yaw, strict=True)
                write_trajectory_csv(args.write / f"{name}.trajectory.csv",
                                     ((int(t), Pose2D(float(x), float(y), float(a)))
                                      for t, x, y, a in poses))
        for label, x, y, yaw in variants:
            frames = [("base", x, y, yaw)]
            if math.hypot(mount[0], mount[1]) > 1e-9 or abs(mount[2]) > 1e-9:
                frames.append(("laser", *laser_frame(x, y, yaw, mount)))
                own = RELATIONS_FRAME.get(name, "base")
                frames.sort(key=lambda f, own=own: f[0] != own)  # the relations' frame first
                frames = [(f"{f[0]}{' (relations)' if f[0] == own else ''}", *f[1:])
                          for f in frames]
            for frame, fx, fy, fyaw in frames:
                et, er = relation_errors(stamps, fx, fy, fyaw, relations)
                rows.append((name, label, frame, et.mean(), et.std(), er.mean(), er.std(),
                             wall if label == "corrected" else float("nan"),
                             cpu if label == "corrected" else float("nan")))
        if result is not None:
            st = result.stats
            print(f"{name}: {st.summary()}", file=sys.stderr)
            for w in st.warnings:
                print(f"  warning: {w}", file=sys.stderr)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print("| log | poses | frame | trans (m) | rot (deg) | ratio trans / rot | wall (s) | "
          "CPU (s) | Cartographer trans / rot / wall | today (odometry) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, label, frame, tm, ts, rm, rs, wall, cpu in rows:
        pub, today = PUBLISHED[name], TODAY[name]
        wall_s = "" if math.isnan(wall) else f"{wall:.1f}"
        cpu_s = "" if math.isnan(cpu) else f"{cpu:.1f}"
        print(f"| {name} | {label} | {frame} | {tm:.4f} ± {ts:.4f} | {rm:.3f} ± {rs:.3f} | "
              f"{tm / pub[0]:.2f} / {rm / pub[2]:.2f} | {wall_s} | {cpu_s} | "
              f"{pub[0]:.4f} / {pub[2]:.3f} / {pub[4]} | {today[0]:.3f} / {today[2]:.2f} |")
    print(f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}", file=sys.stderr)
    print(f"peak RSS {peak:.0f} MiB", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
