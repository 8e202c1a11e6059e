"""The records that flow from the readers to the core.

A reader turns any log format into a time-ordered stream of :data:`LogEvent` items:
scans (:class:`Scan`), frame transforms (:class:`TransformStamped`, from ``/tf`` and
``/tf_static`` or their Foxglove equivalents) and pose samples (:class:`PoseStamped`, from
odometry or pose topics). The pose resolver turns that stream into :class:`PosedScan`
records, which the grid inserts. Conventions everywhere: REP 103 frames (x forward,
y left, yaw counter-clockwise), angles in radians, lengths in metres, time in integer
nanoseconds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import MISSING, dataclass, fields
from typing import NamedTuple, TypeVar

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.geometry import GridGeometry

FloatArray = NDArray[np.float64]

_T = TypeVar("_T")


def _slot_init(cls: type[_T]) -> type[_T]:
    """Give a frozen, slotted dataclass an ``__init__`` that fills its slots directly.

    What the dataclass's own ``__init__`` does (the same parameters, defaults and order),
    through each slot's descriptor instead of ``object.__setattr__`` per field: 40 % less
    time a record, and a build makes four records a scan and two a transform. The class
    stays frozen (assigning a field still raises), its equality, hash and repr unchanged.
    """
    names, params, lines = {}, [], []
    for field in fields(cls):  # type: ignore[arg-type]
        names[f"_set_{field.name}"] = getattr(cls, field.name).__set__
        if field.default is MISSING:
            params.append(field.name)
        else:
            names[f"_default_{field.name}"] = field.default
            params.append(f"{field.name}=_default_{field.name}")
        lines.append(f"    _set_{field.name}(self, {field.name})")
    exec(f"def __init__(self, {', '.join(params)}):\n" + "\n".join(lines), names)
    init = names["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__doc__ = cls.__init__.__doc__
    cls.__init__ = init  # type: ignore[method-assign]
    return cls


@_slot_init
@dataclass(frozen=True, slots=True)
class Pose2D:
    """A planar pose: position in metres, heading ``yaw`` in radians (counter-clockwise)."""

    x: float
    y: float
    yaw: float

    def compose(self, other: Pose2D) -> Pose2D:
        """Return ``self ∘ other``: ``other`` expressed in ``self``'s frame, moved to the world.

        With ``self`` the robot pose in the world and ``other`` the sensor mount on the
        robot, the result is the sensor pose in the world.
        """
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return Pose2D(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            wrap_angle(self.yaw + other.yaw),
        )

    def inverse(self) -> Pose2D:
        """Return the pose that undoes this one: ``p.compose(p.inverse())`` is the identity."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return Pose2D(-(c * self.x + s * self.y), s * self.x - c * self.y, wrap_angle(-self.yaw))


IDENTITY_POSE = Pose2D(0.0, 0.0, 0.0)


def wrap_angle(angle: float) -> float:
    """Wrap an angle to ``[-pi, pi)``."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@_slot_init
@dataclass(frozen=True, slots=True)
class Transform3D:
    """A rigid 3-D transform: translation in metres and a unit quaternion ``(x, y, z, w)``.

    The math on it (composition, inversion, interpolation, projection to the plane) lives
    in :mod:`gridmap_cli.core.transform3d`; this is only the value.
    """

    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]


@_slot_init
@dataclass(frozen=True, slots=True, eq=False)
class Scan:
    """One laser scan as a log recorded it, before its pose is resolved.

    Attributes:
        stamp_ns: acquisition time in integer nanoseconds (the message header stamp for
            ROS logs; for logs with unreliable stamps, whatever the file says).
        angles: bearing of each beam in radians, relative to the heading of the frame the
            scan is measured in (``frame_id``, or the inline ``pose``), counter-clockwise.
        ranges: measured range of each beam in metres, as recorded: NaN, +/-inf, zeros and
            out-of-limit readings are kept; the sensor model decides what they mean.
        range_min: the sensor's minimum valid range (m); readings below it are dropped.
        range_max: the sensor's maximum range (m); readings at or beyond it never hit.
        frame_id: the sensor frame, for TF lookup ('' when the pose is inline).
        pose: planar pose, at ``stamp_ns``, of the frame the beams are measured in, when
            the log carries it inline (CSV, JSON, CARMEN); ``None`` for logs whose
            poses come from TF, odometry or a trajectory.
        topic: the topic or channel the scan came from ('' for single-stream logs).
        where: where the record is, for messages: ``"run.csv: line 12"``, ``"x.bag: /scan #3"``.
    """

    stamp_ns: int
    angles: FloatArray
    ranges: FloatArray
    range_min: float = 0.0
    range_max: float = math.inf
    frame_id: str = ""
    pose: Pose2D | None = None
    topic: str = ""
    where: str = ""


@_slot_init
@dataclass(frozen=True, slots=True)
class TransformStamped:
    """A transform ``parent -> child`` at ``stamp_ns``: the pose of ``child`` in ``parent``.

    ``static`` marks ``/tf_static`` (and Foxglove transforms on a static channel): valid at
    all times. Frame names are kept as recorded; consumers strip a leading ``/``.
    """

    stamp_ns: int
    parent: str
    child: str
    transform: Transform3D
    static: bool = False
    where: str = ""


@_slot_init
@dataclass(frozen=True, slots=True)
class PoseStamped:
    """A pose sample from an odometry or pose topic (or a trajectory file).

    ``transform`` is the pose of ``child_frame`` (the robot base, '' when the message does
    not say, e.g. geometry_msgs/PoseStamped) in ``frame_id`` (the fixed frame).
    """

    stamp_ns: int
    frame_id: str
    child_frame: str
    transform: Transform3D
    topic: str = ""
    where: str = ""


LogEvent = Scan | TransformStamped | PoseStamped


@_slot_init
@dataclass(frozen=True, slots=True, eq=False)
class PosedScan:
    """A scan with its pose resolved: what the grid inserts.

    Attributes:
        scan: the scan as the log recorded it (stamp, ranges, limits, topic, where).
        sensor_pose: planar pose of the sensor in the map frame at ``scan.stamp_ns``.
        base_pose: planar pose of the robot base in the map frame (what the trajectory
            file records; equals ``sensor_pose`` when the log knows no mount).
        mirrored: the sensor is mounted upside down: its bearings turn the other way
            (:attr:`angles`).
    """

    scan: Scan
    sensor_pose: Pose2D
    base_pose: Pose2D
    mirrored: bool = False

    @property
    def angles(self) -> FloatArray:
        """Beam bearings relative to ``sensor_pose.yaw`` (negated when :attr:`mirrored`)."""
        return np.negative(self.scan.angles) if self.mirrored else self.scan.angles


class KernelBatch(NamedTuple):
    """Posed scans as the kernel takes them (``OccupancyGrid.insert_scans``'s arguments)."""

    poses: FloatArray  # (N, 3) sensor x, y, yaw
    angles: list[FloatArray]
    ranges: list[FloatArray]
    range_min: FloatArray
    range_max: FloatArray


def kernel_batch(scans: Sequence[PosedScan], min_range: float | None = None,
                 max_range: float | None = None) -> KernelBatch:
    """The kernel's arrays for ``scans``, with the user's range limits where given.

    Without a user limit each scan keeps the log's own; NaN in a log means no limit
    (0 and +inf). The values are gathered in lists and made arrays once (the same
    float64s as written into the arrays a scan at a time, at less than half the cost).
    """
    flat: list[float] = []
    lows, highs = [], []
    for posed in scans:
        pose, scan = posed.sensor_pose, posed.scan
        flat += (pose.x, pose.y, pose.yaw)
        lows.append(_limit(min_range, scan.range_min, 0.0))
        highs.append(_limit(max_range, scan.range_max, math.inf))
    poses = np.array(flat, dtype=np.float64).reshape(len(scans), 3)
    return KernelBatch(poses, [s.angles for s in scans], [s.scan.ranges for s in scans],
                       np.array(lows, dtype=np.float64), np.array(highs, dtype=np.float64))


def _limit(user: float | None, logged: float, no_limit: float) -> float:
    """The user's range limit when given, else the log's (NaN in a log means no limit)."""
    if user is not None:
        return user
    return no_limit if math.isnan(logged) else logged


MAX_CELLS_PER_SIDE = 32767
"""Nav2's limit on map width and height (``nav2_map_server`` refuses larger maps)."""

@dataclass(frozen=True, slots=True, eq=False)
class GridMap:
    """A finished map, as writers write it and ``query``/``render``/``info`` read it.

    Attributes:
        occupancy: int8 array of shape ``(height, width)``, indexed ``[row, col]``, values
            -1 (unknown) or 0..100 (percent occupied, the nav_msgs/OccupancyGrid encoding);
            row 0 is the lowest y (as in OccupancyGrid data, not as in the image).
        resolution: metres per cell.
        origin: world ``(x, y)`` of the lower-left corner of cell ``(0, 0)`` (the YAML
            ``origin``); cell ``(col, row)`` covers ``[x0 + col*res, x0 + (col+1)*res)``.
            Resolution, origin and size together are the map's :attr:`geometry`.
        log_odds: the float32 log-odds behind ``occupancy`` (NaN = never observed), when
            known (maps built by gridmap); ``None`` for maps read from images.
    """

    occupancy: NDArray[np.int8]
    resolution: float
    origin: tuple[float, float]
    log_odds: NDArray[np.float32] | None = None

    @property
    def height(self) -> int:
        """Rows (cells along y)."""
        return int(self.occupancy.shape[0])

    @property
    def width(self) -> int:
        """Columns (cells along x)."""
        return int(self.occupancy.shape[1])

    @property
    def geometry(self) -> GridGeometry:
        """Where the map's cells lie in the world (anchored at :attr:`origin`)."""
        return GridGeometry.from_origin(self.resolution, self.origin, self.width, self.height)

    def world_to_cell(self, x: float, y: float) -> tuple[int, int]:
        """Return ``(col, row)`` of the cell holding world ``(x, y)`` (floor; may be outside)."""
        return self.geometry.cell(x, y)

    def contains(self, col: int, row: int) -> bool:
        """Whether ``(col, row)`` is a cell of this map."""
        return self.geometry.contains(col, row)
