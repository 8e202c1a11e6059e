"""The ROS and Foxglove message types gridmap reads, by kind, and how their names are spelled.

Type names are kept in ROS 2 form (``pkg/msg/Name``; :func:`normalize_msgtype` turns ROS 1
``pkg/Name`` into it); Foxglove schemas keep their own names (``foxglove.LaserScan``).
"""

from __future__ import annotations

LASER_SCAN = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
TF1_MESSAGE = "tf/msg/tfMessage"
FOX_SCAN = "foxglove.LaserScan"
FOX_TRANSFORM = "foxglove.FrameTransform"
FOX_TRANSFORMS = "foxglove.FrameTransforms"
FOX_POSE = "foxglove.PoseInFrame"
FOX_POSES = "foxglove.PosesInFrame"

SCAN_TYPES = frozenset({LASER_SCAN, FOX_SCAN})
ODOM_TYPES = frozenset({ODOMETRY})
POSE_TYPES = frozenset({ODOMETRY, POSE_STAMPED, POSE_COV_STAMPED, FOX_POSE, FOX_POSES})
TF_TYPES = frozenset({TF_MESSAGE, TF1_MESSAGE, FOX_TRANSFORM, FOX_TRANSFORMS})

#: Message types whose definitions the readers must be able to decode (all ROS ones).
ROS_TYPES = frozenset({LASER_SCAN, ODOMETRY, POSE_STAMPED, POSE_COV_STAMPED, TF_MESSAGE,
                       TF1_MESSAGE})


def normalize_msgtype(name: str) -> str:
    """Return a ROS type name in ROS 2 form (``pkg/msg/Name``); other names unchanged."""
    if "/" in name:
        parts = name.split("/")
        if len(parts) == 2:
            return f"{parts[0]}/msg/{parts[1]}"
    return name


def is_static_topic(topic: str) -> bool:
    """Whether transforms on ``topic`` are static (``/tf_static`` and namespaced variants)."""
    return topic.rstrip("/").endswith("tf_static")
