"""Which topics the container readers decode (readers.topic_choice)."""

from __future__ import annotations

import pytest

from gridmap_cli.errors import InputError
from gridmap_cli.readers import message_types as mt
from gridmap_cli.readers.base import ReadOptions, ReadPlan
from gridmap_cli.readers.topic_choice import select_topics

TYPES = {
    "/scan": mt.LASER_SCAN,
    "/odom": mt.ODOMETRY,
    "/tf": mt.TF_MESSAGE,
    "/tf_static": mt.TF_MESSAGE,
    "/cmd_vel": "geometry_msgs/msg/Twist",
}


def test_select_topics_single_scan_and_odom() -> None:
    plan = select_topics("x.bag", TYPES, ReadOptions())
    assert plan.scan_topics == ["/scan"]
    assert plan.tf_topics == ["/tf", "/tf_static"]
    assert plan.pose_topics == ["/odom"]
    tf_only = ReadPlan(pose_source="tf")
    assert select_topics("x.bag", TYPES, ReadOptions(), tf_only).pose_topics == []


def test_select_topics_several_scans() -> None:
    types = {**TYPES, "/scan2": mt.LASER_SCAN, "/fox": mt.FOX_SCAN}
    with pytest.raises(InputError, match=r"several laser scan topics \(/fox, /scan, /scan2\)"):
        select_topics("x.bag", types, ReadOptions())
    plan = select_topics("x.bag", types, ReadOptions(scan_topics=("/scan2", "/scan")))
    assert plan.scan_topics == ["/scan2", "/scan"]


def test_select_topics_missing_or_wrong() -> None:
    with pytest.raises(InputError, match=r"/nope is not in the log; scan topics present: /scan"):
        select_topics("x.bag", TYPES, ReadOptions(scan_topics=("/nope",)))
    with pytest.raises(InputError, match="is nav_msgs/msg/Odometry, not a laser scan"):
        select_topics("x.bag", TYPES, ReadOptions(scan_topics=("/odom",)))
    with pytest.raises(InputError, match="no LaserScan topic"):
        select_topics("x.bag", {"/odom": mt.ODOMETRY}, ReadOptions())
    with pytest.raises(InputError, match="pose topic /p is not in the log"):
        select_topics("x.bag", TYPES, ReadOptions(), ReadPlan(odom_topic="/p"))


def test_select_topics_several_odometry_topics_picks_none() -> None:
    types = {**TYPES, "/odom2": mt.ODOMETRY}
    plan = select_topics("x.bag", types, ReadOptions())
    assert plan.pose_topics == [] and "several odometry topics" in plan.notes[0]
    chosen = ReadPlan(odom_topic="/odom2")
    assert select_topics("x.bag", types, ReadOptions(), chosen).pose_topics == [
        "/odom2"
    ]


