"""A map and the drive that made it as one MCAP file, for Foxglove and ``ros2 bag play``.

What the file holds (ROS 2 CDR messages, serialised by rosbags, written by mcap's writer):

==================  =========================  ===============================================
topic               type                       what
==================  =========================  ===============================================
``/map``            nav_msgs/msg/OccupancyGrid the map: -1 unknown, 0..100 as map_server reads
                                               it; resolution, size and origin (yaw included)
                                               from the YAML; frame ``map``
``/diff/appeared``  nav_msgs/msg/OccupancyGrid with a diff: 100 where an obstacle appeared,
``/diff/vanished``                             0 where both maps observed the cell and it did
                                               not, -1 where one of them did not observe it
``/path``           nav_msgs/msg/Path          the build's trajectory, one pose per scan used
``/tf``             tf2_msgs/msg/TFMessage     ``map`` -> base frame at every trajectory pose
                                               (at every scan without a trajectory)
``/tf_static``      tf2_msgs/msg/TFMessage     base frame -> laser frame, the laser's mount
``/scan``           sensor_msgs/msg/LaserScan  the scans at their stamps, in their frame
==================  =========================  ===============================================

The file is what rosbag2's MCAP storage writes, so ``ros2 bag play OUT.mcap`` plays it:
profile ``ros2``, schemas ``ros2msg`` with the full definition text (dependent definitions
after ``====`` lines, as rosbag2 writes them), channels ``cdr`` with the
``offered_qos_profiles`` metadata (the YAML list rosbag2 writes, with the integer policy
values that rosbag2 reads from a bare ``.mcap``, which it takes as metadata version 2). The
grids, the path and the static transforms are offered ``transient_local``, ``reliable``,
keep-last 1, so ``ros2 bag play`` latches them: a subscriber that comes late still gets
``/map``. The latched messages carry the first stamp of the drive (the first trajectory
pose or scan), so they come before everything else; messages are written in stamp order.

A laser mount that changes during a log (a mount on ``/tf`` that moves) cannot be one
static transform: the scans whose mount differs from the first one's are published in a
frame of their own, ``LASER_moving``, with its transform on ``/tf`` at each such scan.
A LaserScan's beams are evenly spaced (``angle_min + i * angle_increment``): a scan whose
beams are not (within :data:`ANGLE_TOLERANCE`) is left out and counted.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.atomic import OutputSet
from gridmap_cli.core.records import IDENTITY_POSE, GridMap, Pose2D, PosedScan
from gridmap_cli.errors import InputError, OutputError
from gridmap_cli.maps.diff import MapDiff

MAP_FRAME = "map"
MAP_TOPIC = "/map"
PATH_TOPIC = "/path"
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
SCAN_TOPIC = "/scan"
APPEARED_TOPIC = "/diff/appeared"
VANISHED_TOPIC = "/diff/vanished"
DEFAULT_BASE_FRAME = "base_link"
DEFAULT_LASER_FRAME = "laser"
MOVING_SUFFIX = "_moving"
ROS_DISTRO = "humble"
"""The distro whose message definitions the schemas hold (the same in every ROS 2 distro
for these types); named in the file's ``rosbag2`` metadata record, as rosbag2 does."""

ANGLE_TOLERANCE = 1e-5
"""Radians a beam may sit off the evenly spaced LaserScan angles (0.1 mm at 10 m)."""
MOUNT_TOLERANCE = 1e-6
"""Metres and radians within which two laser mounts are the same."""
CHANGED = 100
"""The value of a changed cell in the diff grids."""


def _qos_yaml(durability: int, depth: int) -> str:
    """One offered QoS profile as rosbag2 serialises the list (yaml-cpp's block style).

    Policy values are rmw's enums as integers (history 1 keep_last, reliability 1
    reliable, durability 1 transient_local / 2 volatile, liveliness 1 automatic); zero
    durations are rmw's "unspecified" (the default).
    """
    zero = "\n    sec: 0\n    nsec: 0"
    return (
        f"- history: 1\n  depth: {depth}\n  reliability: 1\n  durability: {durability}\n"
        f"  deadline:{zero}\n  lifespan:{zero}\n  liveliness: 1\n"
        f"  liveliness_lease_duration:{zero}\n  avoid_ros_namespace_conventions: false"
    )


LATCHED_QOS = _qos_yaml(durability=1, depth=1)
"""transient_local, reliable, keep_last 1: the map, the path, the static transforms."""
STREAM_QOS = _qos_yaml(durability=2, depth=10)
"""volatile, reliable, keep_last 10: transforms and scans."""

_TYPES = {
    MAP_TOPIC: "nav_msgs/msg/OccupancyGrid",
    APPEARED_TOPIC: "nav_msgs/msg/OccupancyGrid",
    VANISHED_TOPIC: "nav_msgs/msg/OccupancyGrid",
    PATH_TOPIC: "nav_msgs/msg/Path",
    TF_TOPIC: "tf2_msgs/msg/TFMessage",
    TF_STATIC_TOPIC: "tf2_msgs/msg/TFMessage",
    SCAN_TOPIC: "sensor_msgs/msg/LaserScan",
}
_LATCHED = {MAP_TOPIC, APPEARED_TOPIC, VANISHED_TOPIC, PATH_TOPIC, TF_STATIC_TOPIC}


@dataclass(frozen=True)
class ExportGrid:
    """A grid to publish: its topic, cells (row 0 = lowest y) and the origin's yaw."""

    topic: str
    map: GridMap
    yaw: float = 0.0


def diff_grids(changes: MapDiff, yaw: float = 0.0) -> list[ExportGrid]:
    """``/diff/appeared`` and ``/diff/vanished`` on the new map's cells.

    100 where the obstacle appeared (vanished) by the change rule of
    :mod:`~gridmap_cli.maps.diff` (isolated cells already dropped), 0 where both maps
    observed the cell and it did not change so, -1 where one map did not observe it.
    """
    compared = changes.compared
    if compared is None:  # a MapDiff made by hand: every cell counts as compared
        compared = np.ones(changes.appeared.shape, dtype=bool)
    grids = []
    for topic, mask in ((APPEARED_TOPIC, changes.appeared), (VANISHED_TOPIC, changes.vanished)):
        cells = np.where(compared, np.int8(0), np.int8(-1)).astype(np.int8)
        cells[mask] = CHANGED
        grid = GridMap(cells, changes.new.resolution, changes.new.origin)
        grids.append(ExportGrid(topic, grid, yaw))
    return grids


@dataclass
class ExportSummary:
    """What an export wrote: messages per topic, scans left out and why, the first stamp."""

    path: Path
    messages: dict[str, int] = field(default_factory=dict)
    start_ns: int = 0
    end_ns: int = 0
    uneven_scans: int = 0
    moving_mount_scans: int = 0
    off_trajectory_scans: int = 0
    laser_frames: list[str] = field(default_factory=list)

    def count(self, topic: str) -> None:
        """Count one message on ``topic``."""
        self.messages[topic] = self.messages.get(topic, 0) + 1


def laser_angles(angles: NDArray[np.float64]) -> tuple[float, float] | None:
    """``(angle_min, angle_increment)`` of evenly spaced beams, or None when they are not."""
    count = len(angles)
    if count == 0:
        return 0.0, 0.0
    first = float(angles[0])
    if count == 1:
        return first, 0.0
    increment = (float(angles[-1]) - first) / (count - 1)
    fitted = first + increment * np.arange(count)
    if not np.all(np.abs(angles - fitted) <= ANGLE_TOLERANCE):
        return None
    return first, increment


def ros_time(stamp_ns: int, where: str = "") -> tuple[int, int]:
    """``(sec, nanosec)`` of builtin_interfaces/Time for a stamp in nanoseconds.

    Raises:
        InputError: the stamp is before 1970 or from 2038 on (``where`` names its record),
            which neither a ROS 2 time (int32 seconds) nor an MCAP log time can hold.
    """
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    if not 0 <= sec < 2**31:
        raise InputError(f"{where or 'a message'}: stamp {stamp_ns / 1e9:.9f} s is outside "
                         "1970-2038, which ROS 2 times (int32 seconds) and MCAP log times "
                         "cannot hold")
    return sec, nanosec


class _Messages:
    """Makes the ROS 2 messages and their CDR bytes (rosbags' Humble typestore)."""

    def __init__(self) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.store = get_typestore(Stores.ROS2_HUMBLE)
        self.t = self.store.types

    def cdr(self, msg: Any, topic: str) -> bytes:
        return bytes(self.store.serialize_cdr(msg, _TYPES[topic]))

    def definition(self, msgtype: str) -> bytes:
        text, _digest = self.store.generate_msgdef(msgtype, ros_version=2)
        return text.encode("utf-8")

    def header(self, stamp_ns: int, frame: str) -> Any:
        sec, nanosec = ros_time(stamp_ns)
        return self.t["std_msgs/msg/Header"](
            stamp=self.t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
            frame_id=frame)

    def pose(self, x: float, y: float, yaw: float) -> Any:
        t = self.t
        return t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0)))

    def grid(self, grid: ExportGrid, stamp_ns: int) -> Any:
        t, m = self.t, grid.map
        sec, nanosec = ros_time(stamp_ns)
        info = t["nav_msgs/msg/MapMetaData"](
            map_load_time=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
            resolution=float(m.resolution), width=m.width, height=m.height,
            origin=self.pose(m.origin[0], m.origin[1], grid.yaw))
        data = np.ascontiguousarray(m.occupancy, dtype=np.int8).reshape(-1)
        return t["nav_msgs/msg/OccupancyGrid"](header=self.header(stamp_ns, MAP_FRAME),
                                              info=info, data=data)

    def path(self, stamps: NDArray[np.int64], poses: NDArray[np.float64], stamp_ns: int) -> Any:
        pose_stamped = self.t["geometry_msgs/msg/PoseStamped"]
        return self.t["nav_msgs/msg/Path"](
            header=self.header(stamp_ns, MAP_FRAME),
            poses=[pose_stamped(header=self.header(int(s), MAP_FRAME), pose=self.pose(*p))
                   for s, p in zip(stamps.tolist(), poses.tolist(), strict=True)])

    def transform(self, stamp_ns: int, parent: str, child: str, pose: Pose2D) -> Any:
        t = self.t
        return t["geometry_msgs/msg/TransformStamped"](
            header=self.header(stamp_ns, parent), child_frame_id=child,
            transform=t["geometry_msgs/msg/Transform"](
                translation=t["geometry_msgs/msg/Vector3"](x=float(pose.x), y=float(pose.y),
                                                           z=0.0),
                rotation=t["geometry_msgs/msg/Quaternion"](
                    x=0.0, y=0.0, z=math.sin(pose.yaw / 2.0), w=math.cos(pose.yaw / 2.0))))

    def tf(self, transforms: list[Any]) -> Any:
        return self.t["tf2_msgs/msg/TFMessage"](transforms=transforms)

    def scan(self, posed: PosedScan, frame: str, angle_min: float, increment: float) -> Any:
        count = len(posed.ranges)
        return self.t["sensor_msgs/msg/LaserScan"](
            header=self.header(posed.stamp_ns, frame), angle_min=angle_min,
            angle_max=angle_min + increment * max(count - 1, 0), angle_increment=increment,
            time_increment=0.0, scan_time=0.0, range_min=float(posed.range_min),
            range_max=float(posed.range_max),
            ranges=np.asarray(posed.ranges, dtype=np.float32),
            intensities=np.zeros(0, dtype=np.float32))


class _File:
    """The MCAP writer: a channel per topic, registered with its schema on first use."""

    def __init__(self, stream: Any, messages: _Messages, summary: ExportSummary) -> None:
        from mcap.writer import CompressionType, Writer

        from gridmap_cli import __version__

        self.messages, self.summary = messages, summary
        self.writer = Writer(stream, compression=CompressionType.ZSTD)
        self.writer.start(profile="ros2", library=f"gridmap {__version__}")
        self.channels: dict[str, int] = {}
        self.schemas: dict[str, int] = {}

    def write(self, topic: str, stamp_ns: int, msg: Any) -> None:
        channel = self.channels.get(topic)
        if channel is None:
            msgtype = _TYPES[topic]
            if msgtype not in self.schemas:
                self.schemas[msgtype] = self.writer.register_schema(
                    msgtype, "ros2msg", self.messages.definition(msgtype))
            qos = LATCHED_QOS if topic in _LATCHED else STREAM_QOS
            channel = self.channels[topic] = self.writer.register_channel(
                topic, "cdr", self.schemas[msgtype], {"offered_qos_profiles": qos})
        self.writer.add_message(channel, stamp_ns, self.messages.cdr(msg, topic), stamp_ns)
        self.summary.count(topic)
        self.summary.end_ns = max(self.summary.end_ns, stamp_ns)

    def finish(self) -> None:
        self.writer.add_metadata("rosbag2", {"ROS_DISTRO": ROS_DISTRO})
        self.writer.finish()


def export_mcap(
    target: Path,
    grids: Sequence[ExportGrid],
    *,
    trajectory: Sequence[tuple[int, Pose2D]] | None = None,
    scans: Iterable[tuple[PosedScan, str]] | None = None,
    base_frame: str = DEFAULT_BASE_FRAME,
    trajectory_name: str = "the trajectory",
) -> ExportSummary:
    """Write ``target`` (an MCAP file) atomically: all of it, or nothing and the old file kept.

    Args:
        target: the file to write (replaced only once complete).
        grids: the grids (the map first), published once, latched, at the first stamp.
        trajectory: ``(stamp_ns, base pose)`` of the build, in the map frame: ``/path``
            and ``/tf``; None when the map has no trajectory.
        scans: ``(posed scan, sensor frame)`` in stamp order (``''`` when the log names no
            frame): ``/scan``, and ``/tf_static`` for the mounts (``/tf`` too when there
            is no trajectory). Read as they come: one scan is held at a time.
        base_frame: the robot frame of ``/tf`` and the mounts.
        trajectory_name: how messages name the trajectory (its file).

    Raises:
        OutputError: the file cannot be written.
        InputError: a stamp is not a ROS 2 time (before 1970, or from 2038 on).
        GridmapError: whatever reading ``scans`` raises (nothing is written then).
    """
    summary = ExportSummary(Path(target))
    messages = _Messages()
    stamps, poses = _trajectory_arrays(trajectory)
    for stamp in stamps[:1].tolist() + stamps[-1:].tolist():
        ros_time(stamp, trajectory_name)
    scan_iter = iter(scans) if scans is not None else iter(())
    first_scan = next(scan_iter, None)
    firsts = [int(stamps[0])] if len(stamps) else []
    if first_scan is not None:
        firsts.append(first_scan[0].stamp_ns)
    summary.start_ns = summary.end_ns = min(firsts) if firsts else 0
    replay = _Replay(messages, base_frame, stamps, poses, summary)
    with OutputSet() as out:
        tmp = out.stage(target)
        try:
            with open(tmp, "wb") as stream:
                mcap = _File(stream, messages, summary)
                for grid in grids:
                    mcap.write(grid.topic, summary.start_ns, messages.grid(grid, summary.start_ns))
                if trajectory is not None:
                    mcap.write(PATH_TOPIC, summary.start_ns,
                               messages.path(stamps, poses, summary.start_ns))
                scans_in_order = itertools.chain([first_scan] if first_scan else [], scan_iter)
                for topic, stamp_ns, msg in replay.messages(scans_in_order,
                                                            with_tf=trajectory is None):
                    mcap.write(topic, stamp_ns, msg)
                mcap.finish()
        except OutputError:
            raise
        except OSError as err:
            raise OutputError(f"{target}: cannot write: {err.strerror or err}") from err
    return summary


def _trajectory_arrays(
    trajectory: Sequence[tuple[int, Pose2D]] | None,
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """The trajectory as stamps and ``(x, y, yaw)`` rows, sorted by stamp (stable)."""
    if not trajectory:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
    stamps = np.array([stamp for stamp, _pose in trajectory], dtype=np.int64)
    poses = np.array([(p.x, p.y, p.yaw) for _stamp, p in trajectory], dtype=np.float64)
    order = np.argsort(stamps, kind="stable")
    return stamps[order], poses[order]


class _Replay:
    """The stream after the latched messages: ``/tf`` and the scans, merged by stamp."""

    def __init__(self, messages: _Messages, base_frame: str, stamps: NDArray[np.int64],
                 poses: NDArray[np.float64], summary: ExportSummary) -> None:
        self.m, self.base, self.summary = messages, base_frame, summary
        self.stamps, self.poses = stamps, poses
        self.mounts: dict[str, Pose2D] = {}

    def messages(self, scans: Iterable[tuple[PosedScan, str]],
                 with_tf: bool) -> Iterator[tuple[str, int, Any]]:
        """``(topic, stamp, message)`` in stamp order (a transform before a scan it places)."""
        trajectory = ((int(s), 0, i, None) for i, s in enumerate(self.stamps.tolist()))
        keyed = ((posed.stamp_ns, 1, 0, (posed, frame)) for posed, frame in scans)
        for stamp, _kind, index, item in heapq.merge(trajectory, keyed,
                                                     key=lambda e: (e[0], e[1])):
            if item is None:
                x, y, yaw = self.poses[index].tolist()
                yield TF_TOPIC, stamp, self.m.tf([self.m.transform(
                    stamp, MAP_FRAME, self.base, Pose2D(x, y, yaw))])
            else:
                yield from self._scan(*item, with_tf=with_tf)

    def _scan(self, posed: PosedScan, frame_id: str,
              with_tf: bool) -> Iterator[tuple[str, int, Any]]:
        geometry = laser_angles(posed.angles)
        if geometry is None:
            self.summary.uneven_scans += 1
            return
        stamp = posed.stamp_ns
        ros_time(stamp, posed.where or "a scan")
        self._check_on_trajectory(posed)
        if with_tf:
            yield TF_TOPIC, stamp, self.m.tf([self.m.transform(
                stamp, MAP_FRAME, self.base, posed.base_pose)])
        mount = posed.base_pose.inverse().compose(posed.sensor_pose)
        frame = frame_id.lstrip("/") or DEFAULT_LASER_FRAME
        if frame == self.base:
            frame += "_sensor"  # a mount between two frames of one name cannot be published
        if frame in self.mounts:
            if not _same(mount, self.mounts[frame]):
                self.summary.moving_mount_scans += 1
                frame += MOVING_SUFFIX
                yield TF_TOPIC, stamp, self.m.tf([
                    self.m.transform(stamp, self.base, frame, mount)])
        elif _same(mount, IDENTITY_POSE):
            frame = self.base  # the scan is measured in the base frame itself
        else:
            self.mounts[frame] = mount
            self.summary.laser_frames.append(frame)
            # as tf2's static broadcaster: every message holds all the static mounts
            yield TF_STATIC_TOPIC, stamp, self.m.tf([
                self.m.transform(stamp, self.base, name, pose)
                for name, pose in self.mounts.items()])
        yield SCAN_TOPIC, stamp, self.m.scan(posed, frame, *geometry)

    def _check_on_trajectory(self, posed: PosedScan) -> None:
        """Count a scan whose base pose is not the trajectory's at its stamp."""
        if not len(self.stamps):
            return
        low = int(np.searchsorted(self.stamps, posed.stamp_ns, side="left"))
        high = int(np.searchsorted(self.stamps, posed.stamp_ns, side="right"))
        if not any(_same(posed.base_pose, Pose2D(*self.poses[i].tolist()))
                   for i in range(low, high)):
            self.summary.off_trajectory_scans += 1


def _same(a: Pose2D, b: Pose2D) -> bool:
    """Whether two planar poses agree within :data:`MOUNT_TOLERANCE`."""
    dyaw = (a.yaw - b.yaw + math.pi) % (2.0 * math.pi) - math.pi
    return (abs(a.x - b.x) <= MOUNT_TOLERANCE and abs(a.y - b.y) <= MOUNT_TOLERANCE
            and abs(dyaw) <= MOUNT_TOLERANCE)
