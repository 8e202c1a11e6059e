"""Write the ROS-style samples of the simulated building run, with the libraries' own writers.

Outputs (next to this file), all the same run of 60 scans x 360 beams at 4 Hz:

* ``building.mcap``: bare MCAP, ``ros2`` profile, CDR messages with embedded ``ros2msg``
  schemas, zstd chunks (mcap's Writer; messages serialized by rosbags).
* ``building.bag``: ROS 1 bag v2.0 with lz4 chunks (rosbags' ROS 1 Writer).
* ``building_ros2/``: rosbag2 directory, sqlite3 storage (rosbags' ROS 2 Writer).

Topics: ``/scan`` (sensor_msgs/LaserScan, frame ``laser``, 360 beams from -pi, range_max 8 m,
``inf`` for no return), ``/odom`` (nav_msgs/Odometry ``odom`` -> ``base_link``), ``/tf``
(``odom`` -> ``base_link``) and one latched ``/tf_static`` (``base_link`` -> ``laser``,
x = +0.2 m, yaw 0). The beams are cast from the *laser* pose (the base pose composed with
the mount), so a map built without applying ``/tf_static`` is visibly smeared.

Header stamps are the simulator's exact stamps; log (receive) times equal them for odometry
and TF and are 5 ms later for scans. Run: ``python sample_logs/make_robot_logs.py``.
"""

from __future__ import annotations

import math
import shutil
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import simulator  # noqa: E402

N_SCANS = 60
N_BEAMS = 360
MAX_RANGE = 8.0
RANGE_MIN = 0.05
MOUNT_X = 0.2
SCAN_LATENCY_NS = 5_000_000


def _types():
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ros2 = get_typestore(Stores.ROS2_HUMBLE)
    ros1 = get_typestore(Stores.EMPTY)
    ros1.register(get_typestore(Stores.ROS1_NOETIC).fielddefs)
    ros1.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                     "tf2_msgs/msg/TFMessage"))
    return ros1, ros2


def _quat(yaw: float):
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


def messages(store, ros1: bool):
    """Yield ``(topic, msgtype, log_time_ns, message)`` in log-time order."""
    t = store.types

    def header(ns: int, frame: str):
        stamp = t["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        if ros1:
            return t["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)
        return t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def vec(x: float, y: float, z: float = 0.0):
        return t["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)

    def quat(yaw: float):
        qx, qy, qz, qw = _quat(yaw)
        return t["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw)

    def tf(ns: int, parent: str, child: str, x: float, y: float, yaw: float):
        return t["tf2_msgs/msg/TFMessage"](transforms=[t["geometry_msgs/msg/TransformStamped"](
            header=header(ns, parent), child_frame_id=child,
            transform=t["geometry_msgs/msg/Transform"](translation=vec(x, y), rotation=quat(yaw)),
        )])

    angles = simulator.scan_angles(N_BEAMS)
    increment = 2.0 * math.pi / N_BEAMS
    poses = simulator.trajectory(N_SCANS)
    t0 = simulator.stamp_ns(poses[0][0])
    yield "/tf_static", "tf2_msgs/msg/TFMessage", t0, tf(t0, "base_link", "laser", MOUNT_X,
                                                         0.0, 0.0)
    zero36 = np.zeros(36, dtype=np.float64)
    for time_s, x, y, yaw in poses:
        ns = simulator.stamp_ns(time_s)
        lx, ly = x + MOUNT_X * math.cos(yaw), y + MOUNT_X * math.sin(yaw)
        ranges = simulator.cast(lx, ly, yaw, angles, MAX_RANGE).astype(np.float32)
        odom = t["nav_msgs/msg/Odometry"](
            header=header(ns, "odom"), child_frame_id="base_link",
            pose=t["geometry_msgs/msg/PoseWithCovariance"](
                pose=t["geometry_msgs/msg/Pose"](
                    position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=quat(yaw)),
                covariance=zero36),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](
                twist=t["geometry_msgs/msg/Twist"](linear=vec(0.0, 0.0), angular=vec(0.0, 0.0)),
                covariance=zero36),
        )
        yield "/odom", "nav_msgs/msg/Odometry", ns, odom
        yield "/tf", "tf2_msgs/msg/TFMessage", ns, tf(ns, "odom", "base_link", x, y, yaw)
        scan = t["sensor_msgs/msg/LaserScan"](
            header=header(ns, "laser"), angle_min=float(angles[0]),
            angle_max=float(angles[-1]), angle_increment=increment, time_increment=0.0,
            scan_time=0.25, range_min=RANGE_MIN, range_max=MAX_RANGE, ranges=ranges,
            intensities=np.zeros(0, dtype=np.float32),
        )
        yield "/scan", "sensor_msgs/msg/LaserScan", ns + SCAN_LATENCY_NS, scan


def _ordered(store, ros1: bool):
    return sorted(messages(store, ros1), key=lambda m: m[2])


def write_mcap(path: Path, ros2) -> None:
    path.unlink(missing_ok=True)
    write_ros2_mcap(path, ros2, _ordered(ros2, ros1=False), "make_robot_logs.py", 256 * 1024)


def write_ros2_mcap(path: Path, store, records, script: str, chunk_size: int) -> None:
    """Write ``(topic, msgtype, log_time, msg)`` records as a bare MCAP (``ros2`` profile,
    CDR messages with ``ros2msg`` schemas, zstd chunks), with mcap's own writer."""
    from mcap.writer import CompressionType, Writer

    with path.open("wb") as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD, chunk_size=chunk_size)
        writer.start(profile="ros2", library=f"gridmap sample_logs/{script}")
        channels: dict[str, int] = {}
        for topic, msgtype, log_time, msg in records:
            if topic not in channels:
                text, _ = store.generate_msgdef(msgtype, ros_version=2)
                schema = writer.register_schema(msgtype, "ros2msg", text.encode())
                channels[topic] = writer.register_channel(topic, "cdr", schema)
            writer.add_message(channels[topic], log_time, store.serialize_cdr(msg, msgtype),
                               log_time)
        writer.finish()


def write_bag1(path: Path, ros1) -> None:
    from rosbags.rosbag1 import Writer

    path.unlink(missing_ok=True)
    writer = Writer(path)
    writer.set_compression(Writer.CompressionFormat.LZ4)
    with writer:
        conns = {}
        for topic, msgtype, log_time, msg in _ordered(ros1, ros1=True):
            if topic not in conns:
                latching = 1 if topic == "/tf_static" else None
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ros1,
                                                     latching=latching)
            writer.write(conns[topic], log_time, ros1.serialize_ros1(msg, msgtype))


def write_bag2(path: Path, ros2) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer

    if path.exists():
        shutil.rmtree(path)
    with Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        conns = {}
        for topic, msgtype, log_time, msg in _ordered(ros2, ros1=False):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ros2)
            writer.write(conns[topic], log_time, ros2.serialize_cdr(msg, msgtype))


def main(out: Path = HERE) -> None:
    ros1, ros2 = _types()
    write_mcap(out / "building.mcap", ros2)
    write_bag1(out / "building.bag", ros1)
    write_bag2(out / "building_ros2", ros2)
    for name in ("building.mcap", "building.bag", "building_ros2"):
        target = out / name
        size = sum(p.stat().st_size for p in target.rglob("*")) if target.is_dir() else (
            target.stat().st_size)
        print(f"wrote {target} ({size} bytes)")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE)
