"""Decoded ROS and Foxglove messages to records (readers.ros_messages.convert)."""

from __future__ import annotations

import math
from types import SimpleNamespace as NS

import numpy as np
import pytest

from gridmap_cli.core.records import PoseStamped, Scan, TransformStamped
from gridmap_cli.errors import InputError
from gridmap_cli.readers import message_types as mt
from gridmap_cli.readers import ros_messages as rm
from gridmap_cli.readers.foxglove_messages import scan_origin_frame


def header(sec: int, nsec: int, frame: str) -> NS:
    return NS(stamp=NS(sec=sec, nanosec=nsec), frame_id=frame)


def laser(n: int = 5, angle_min: float = -1.0, inc: float = 0.5) -> NS:
    return NS(
        header=header(12, 345, "laser"),
        angle_min=angle_min,
        angle_max=angle_min + inc * (n - 1),
        angle_increment=inc,
        range_min=0.1,
        range_max=30.0,
        ranges=np.arange(n, dtype=np.float32) + 0.5,
    )


def vec(x=0.0, y=0.0, z=0.0) -> NS:
    return NS(x=x, y=y, z=z)


def quat(x=0.0, y=0.0, z=0.0, w=1.0) -> NS:
    return NS(x=x, y=y, z=z, w=w)


def test_laser_scan_angles_from_min_and_increment() -> None:
    (scan,) = rm.convert(mt.LASER_SCAN, laser(5, -1.0, 0.5), "/scan", "x.bag: /scan message 1")
    assert isinstance(scan, Scan)
    np.testing.assert_allclose(scan.angles, [-1.0, -0.5, 0.0, 0.5, 1.0])
    np.testing.assert_array_equal(scan.ranges, [0.5, 1.5, 2.5, 3.5, 4.5])
    assert scan.ranges.dtype == np.float64 and scan.angles.dtype == np.float64
    assert scan.stamp_ns == 12_000_000_345
    assert (scan.range_min, scan.range_max) == (pytest.approx(0.1), 30.0)
    assert scan.frame_id == "laser" and scan.topic == "/scan"
    assert scan.where == "x.bag: /scan message 1" and scan.pose is None


def test_laser_scan_keeps_nan_inf_and_copies() -> None:
    msg = laser(3)
    msg.ranges = np.array([math.inf, math.nan, 0.0], dtype=np.float32)
    (scan,) = rm.convert(mt.LASER_SCAN, msg, "/scan", "w")
    assert math.isinf(scan.ranges[0]) and math.isnan(scan.ranges[1]) and scan.ranges[2] == 0
    msg.ranges[2] = 5
    assert scan.ranges[2] == 0


def test_odometry_and_pose_messages() -> None:
    pose = NS(position=vec(1, 2, 3), orientation=quat(0, 0, 0.6, 0.8))
    odom = NS(header=header(1, 2, "odom"), child_frame_id="base_link", pose=NS(pose=pose))
    (p,) = rm.convert(mt.ODOMETRY, odom, "/odom", "w")
    assert isinstance(p, PoseStamped)
    assert (p.stamp_ns, p.frame_id, p.child_frame) == (1_000_000_002, "odom", "base_link")
    assert p.transform.translation == (1, 2, 3) and p.transform.rotation == (0, 0, 0.6, 0.8)
    (q,) = rm.convert(mt.POSE_STAMPED, NS(header=header(1, 0, "map"), pose=pose), "/p", "w")
    assert (q.frame_id, q.child_frame, q.topic) == ("map", "", "/p")
    (c,) = rm.convert(
        mt.POSE_COV_STAMPED, NS(header=header(1, 0, "map"), pose=NS(pose=pose)), "/amcl", "w"
    )
    assert c.child_frame == "" and c.transform.translation == (1, 2, 3)


def tf_msg(*items: tuple[str, str, float]) -> NS:
    return NS(
        transforms=[
            NS(
                header=header(3, 0, parent),
                child_frame_id=child,
                transform=NS(translation=vec(x), rotation=quat()),
            )
            for parent, child, x in items
        ]
    )


def test_tf_message_static_flag_and_slashes_kept() -> None:
    msg = tf_msg(("/odom", "/base_link", 1.0), ("base_link", "laser", 0.2))
    dyn = rm.convert(mt.TF_MESSAGE, msg, "/tf", "b.bag: /tf message 4")
    assert all(isinstance(t, TransformStamped) and not t.static for t in dyn)
    assert (dyn[0].parent, dyn[0].child) == ("/odom", "/base_link")
    assert dyn[1].where == "b.bag: /tf message 4 transform 2"
    static = rm.convert(mt.TF_MESSAGE, msg, "/tf_static", "w")
    assert all(t.static for t in static)
    assert rm.convert(mt.TF1_MESSAGE, msg, "/robot/tf_static", "w")[0].static


def fox_ts(sec: int, nsec: int) -> dict:
    return {"sec": sec, "nsec": nsec}


def test_foxglove_laser_scan_identity_pose() -> None:
    msg = {
        "timestamp": fox_ts(5, 7),
        "frame_id": "laser",
        "pose": {"position": {"x": 0, "y": 0, "z": 0},
                 "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}},
        "start_angle": -1.0,
        "end_angle": 1.0,
        "ranges": [1.0, None, 3.0, 4.0, 5.0],
    }
    (scan,) = rm.convert(mt.FOX_SCAN, msg, "/scan", "w")
    np.testing.assert_allclose(scan.angles, [-1.0, -0.5, 0.0, 0.5, 1.0])
    assert math.isnan(scan.ranges[1])
    assert scan.frame_id == "laser" and scan.stamp_ns == 5_000_000_007
    assert (scan.range_min, scan.range_max) == (0.0, math.inf)


def test_foxglove_laser_scan_with_pose_emits_transform_to_synthetic_frame() -> None:
    msg = {
        "timestamp": fox_ts(5, 0),
        "frame_id": "map",
        "pose": {"position": {"x": 2, "y": 3, "z": 0},
                 "orientation": {"x": 0, "y": 0, "z": 0.7071, "w": 0.7071}},
        "start_angle": 0.0,
        "end_angle": 0.0,
        "ranges": [1.0],
    }
    tf, scan = rm.convert(mt.FOX_SCAN, msg, "/fox/scan", "w")
    assert isinstance(tf, TransformStamped) and isinstance(scan, Scan)
    assert tf.parent == "map" and tf.child == scan.frame_id == scan_origin_frame("map",
                                                                                   "/fox/scan")
    assert tf.stamp_ns == scan.stamp_ns and not tf.static
    assert tf.transform.translation == (2, 3, 0)
    np.testing.assert_array_equal(scan.angles, [0.0])


def test_foxglove_transforms_and_poses() -> None:
    item = {"timestamp": fox_ts(1, 0), "parent_frame_id": "odom", "child_frame_id": "base",
            "translation": {"x": 1, "y": 0, "z": 0}, "rotation": {"x": 0, "y": 0, "z": 0, "w": 1}}
    (one,) = rm.convert(mt.FOX_TRANSFORM, item, "/tf", "w")
    assert (one.parent, one.child, one.static) == ("odom", "base", False)
    two = rm.convert(mt.FOX_TRANSFORMS, {"transforms": [item, item]}, "/tf_static", "w")
    assert len(two) == 2 and all(t.static for t in two)
    pose = {"position": {"x": 1, "y": 2, "z": 0}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}
    (p,) = rm.convert(mt.FOX_POSE, {"timestamp": fox_ts(2, 0), "frame_id": "map", "pose": pose},
                      "/pose", "w")
    assert (p.frame_id, p.child_frame, p.stamp_ns) == ("map", "", 2_000_000_000)
    (q,) = rm.convert(mt.FOX_POSES, {"timestamp": fox_ts(2, 0), "frame_id": "map",
                                     "poses": [pose]}, "/poses", "w")
    assert q.transform.translation == (1, 2, 0)
    with pytest.raises(InputError, match="path"):
        rm.convert(mt.FOX_POSES, {"timestamp": fox_ts(2, 0), "frame_id": "map",
                                  "poses": [pose, pose]}, "/poses", "w")


def test_malformed_messages_raise_input_error_with_where() -> None:
    with pytest.raises(InputError, match=r"f.mcap: /scan message 3: malformed foxglove.LaserScan"):
        rm.convert(mt.FOX_SCAN, {"frame_id": "x"}, "/scan", "f.mcap: /scan message 3")
    with pytest.raises(InputError, match="malformed sensor_msgs/msg/LaserScan"):
        rm.convert(mt.LASER_SCAN, NS(header=None), "/scan", "w")


def test_normalize_msgtype() -> None:
    assert mt.normalize_msgtype("sensor_msgs/LaserScan") == mt.LASER_SCAN
    assert mt.normalize_msgtype(mt.LASER_SCAN) == mt.LASER_SCAN
    assert mt.normalize_msgtype("foxglove.LaserScan") == "foxglove.LaserScan"
