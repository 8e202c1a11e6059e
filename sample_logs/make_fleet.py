"""Write a simulated fleet: several robots in one warehouse, one MCAP log each.

Deterministic (fixed routes, noise from a fixed seed per robot), written with the same
libraries as ``make_robot_logs.py`` (mcap's Writer, messages serialised by rosbags). For
the parallel-build tests and ``benchmarks/bench_fleet.py``; nothing is committed::

    python sample_logs/make_fleet.py /tmp/fleet            # 6 robots x 300 s
    python sample_logs/make_fleet.py /tmp/fleet --robots 2 --seconds 20

The warehouse is 48 m x 30 m: an outer wall, two blocks of four rack rows (1.2 m deep,
16 m long) with 3.8 m aisles, a row of pillars and an office in the north-west corner.
Robot ``k`` drives its own loop through the aisles at 1 m/s, turning on the spot at the
corners, starting ``k`` metres along it. Each log (``robot_K.mcap``) holds ``/scan``
(LaserScan, 360 beams at 10 Hz, range 12 m, 1 cm noise, frame ``laser``), ``/odom``
(20 Hz), ``/tf`` (``odom -> base_link`` at 20 Hz and ``map -> odom`` at 5 Hz: each
robot's odometry starts at its own start pose, so only ``map`` is shared) and one
``/tf_static`` (``base_link -> laser``, x = 0.25 m). Stamps start at 1.8e9 s.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import simulator  # noqa: E402
from make_robot_logs import _types, write_ros2_mcap  # noqa: E402

T0_NS = 1_800_000_000 * 10**9
SCAN_HZ, ODOM_HZ, MAP_HZ = 10, 20, 5
N_BEAMS, MAX_RANGE, RANGE_MIN, NOISE = 360, 12.0, 0.05, 0.01
MOUNT_X = 0.25
SPEED, TURN_RATE = 1.0, 1.0  # m/s, rad/s


def _box(x0: float, y0: float, x1: float, y1: float) -> list[tuple[float, float, float, float]]:
    return [(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)]


def warehouse() -> np.ndarray:
    """The wall segments ``(x1, y1, x2, y2)`` of the warehouse, metres."""
    walls = _box(0.0, 0.0, 48.0, 30.0)
    for x0 in (6.0, 26.0):  # two blocks of rack rows
        for y0 in (6.0, 11.0, 16.0, 21.0):
            walls += _box(x0, y0, x0 + 16.0, y0 + 1.2)
    for x in range(4, 46, 6):  # pillars along the south aisle
        walls += _box(x - 0.2, 3.0, x + 0.2, 3.4)
    walls += [(0.0, 25.0, 4.0, 25.0), (5.0, 25.0, 8.0, 25.0), (8.0, 25.0, 8.0, 30.0)]  # office
    return np.asarray(walls, dtype=np.float64)


# Loops through the aisles (closed: the last point joins the first).
ROUTES: list[list[tuple[float, float]]] = [
    [(3.0, 1.5), (45.0, 1.5), (45.0, 9.1), (3.0, 9.1)],
    [(24.0, 4.5), (24.0, 28.0), (44.0, 28.0), (44.0, 4.5)],
    [(3.0, 14.1), (23.5, 14.1), (23.5, 19.1), (3.0, 19.1)],
    [(25.0, 9.1), (45.0, 9.1), (45.0, 24.1), (25.0, 24.1)],
    [(2.0, 4.5), (2.0, 23.0), (23.5, 23.0), (23.5, 4.5)],
    [(10.0, 27.5), (46.0, 27.5), (46.0, 19.1), (24.0, 19.1), (24.0, 27.5)],
    [(3.0, 9.1), (23.5, 9.1), (23.5, 24.1), (3.0, 24.1)],
    [(25.0, 1.5), (46.0, 1.5), (46.0, 14.1), (25.0, 14.1)],
]


def poses(route: list[tuple[float, float]], start_m: float, times_s: np.ndarray) -> np.ndarray:
    """``(N, 3)`` poses ``x, y, yaw`` at ``times_s`` on the loop (drive, turn on the spot)."""
    legs = []  # (duration, x0, y0, yaw0, kind, length or turn)
    pts = [*route, route[0]]
    for (x0, y0), (x1, y1), (x2, y2) in zip(pts[:-1], pts[1:], [*pts[2:], pts[1]], strict=True):
        heading = math.atan2(y1 - y0, x1 - x0)
        nxt = math.atan2(y2 - y1, x2 - x1)
        turn = (nxt - heading + math.pi) % (2 * math.pi) - math.pi
        length = math.hypot(x1 - x0, y1 - y0)
        legs.append((length / SPEED, x0, y0, heading, "drive", length))
        legs.append((abs(turn) / TURN_RATE, x1, y1, heading, "turn", turn))
    period = sum(leg[0] for leg in legs)
    out = np.empty((len(times_s), 3))
    for i, t in enumerate((times_s + start_m / SPEED) % period):
        for duration, x0, y0, yaw0, kind, amount in legs:
            if t <= duration:
                f = t / duration if duration else 0.0
                if kind == "drive":
                    out[i] = (x0 + f * amount * math.cos(yaw0), y0 + f * amount * math.sin(yaw0),
                              yaw0)
                else:
                    out[i] = (x0, y0, yaw0 + f * amount)
                break
            t -= duration
    out[:, 2] = (out[:, 2] + math.pi) % (2 * math.pi) - math.pi
    return out


def _relative(origin: np.ndarray, pose: np.ndarray) -> tuple[float, float, float]:
    """``pose`` in the frame of ``origin`` (both ``x, y, yaw``)."""
    dx, dy = pose[0] - origin[0], pose[1] - origin[1]
    c, s = math.cos(origin[2]), math.sin(origin[2])
    return (c * dx + s * dy, -s * dx + c * dy, float(pose[2] - origin[2]))


def messages(store, robot: int, seconds: float):
    """Yield ``(topic, msgtype, log_time_ns, message)`` of one robot in log-time order."""
    t = store.types
    walls = warehouse()
    route = ROUTES[robot % len(ROUTES)]
    rng = np.random.default_rng(1000 + robot)

    def header(ns: int, frame: str):
        stamp = t["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        return t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def transform(ns: int, parent: str, child: str, x: float, y: float, yaw: float):
        return t["geometry_msgs/msg/TransformStamped"](
            header=header(ns, parent), child_frame_id=child,
            transform=t["geometry_msgs/msg/Transform"](
                translation=t["geometry_msgs/msg/Vector3"](x=x, y=y, z=0.0),
                rotation=t["geometry_msgs/msg/Quaternion"](
                    x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))))

    def tf(*args):
        return t["tf2_msgs/msg/TFMessage"](transforms=[transform(*args)])

    start = poses(route, robot, np.zeros(1))[0]
    out = [("/tf_static", "tf2_msgs/msg/TFMessage", T0_NS,
            tf(T0_NS, "base_link", "laser", MOUNT_X, 0.0, 0.0))]
    for hz, kind in ((MAP_HZ, "map"), (ODOM_HZ, "odom"), (SCAN_HZ, "scan")):
        steps = np.arange(int(seconds * hz) + 1)
        times = steps / hz
        track = poses(route, robot, times)
        angles = simulator.scan_angles(N_BEAMS)
        for k, pose in zip(steps, track, strict=True):
            ns = T0_NS + int(k) * 10**9 // hz
            if kind == "map":
                out.append(("/tf", "tf2_msgs/msg/TFMessage", ns,
                            tf(ns, "map", "odom", float(start[0]), float(start[1]),
                               float(start[2]))))
            elif kind == "odom":
                x, y, yaw = _relative(start, pose)
                out.append(("/tf", "tf2_msgs/msg/TFMessage", ns,
                            tf(ns, "odom", "base_link", x, y, yaw)))
            else:
                lx = pose[0] + MOUNT_X * math.cos(pose[2])
                ly = pose[1] + MOUNT_X * math.sin(pose[2])
                ranges = simulator.cast(lx, ly, pose[2], angles, MAX_RANGE, walls)
                ranges = np.where(np.isfinite(ranges),
                                  ranges + rng.normal(0.0, NOISE, ranges.shape), ranges)
                out.append(("/scan", "sensor_msgs/msg/LaserScan", ns + 2_000_000,
                            t["sensor_msgs/msg/LaserScan"](
                                header=header(ns, "laser"), angle_min=float(angles[0]),
                                angle_max=float(angles[-1]),
                                angle_increment=2 * math.pi / N_BEAMS, time_increment=0.0,
                                scan_time=1.0 / SCAN_HZ, range_min=RANGE_MIN,
                                range_max=MAX_RANGE, ranges=ranges.astype(np.float32),
                                intensities=np.zeros(0, dtype=np.float32))))
    out.sort(key=lambda m: m[2])
    yield from out


def write_robot(path: Path, store, robot: int, seconds: float) -> None:
    """Write one robot's log as a bare MCAP (``ros2`` profile, zstd chunks)."""
    write_ros2_mcap(path, store, messages(store, robot, seconds), "make_fleet.py", 1 << 20)


def main(argv: list[str] | None = None) -> list[Path]:
    """Write the fleet; returns the paths written."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--robots", type=int, default=6)
    parser.add_argument("--seconds", type=float, default=300.0)
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    _ros1, ros2 = _types()
    paths = []
    for robot in range(args.robots):
        path = args.out / f"robot_{robot}.mcap"
        write_robot(path, ros2, robot, args.seconds)
        paths.append(path)
        print(f"wrote {path} ({path.stat().st_size} bytes)")
    return paths


if __name__ == "__main__":
    main()
